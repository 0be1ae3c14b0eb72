"""The twin on the native plugin against the twin on the Python element."""

from __future__ import annotations

import mujoco
import mujoco.batch
import mujoco.rollout
import numpy as np
import pytest
from srm.twin import plugin
from srm.twin.mjcf import DEFAULT_XML_PATH
from srm.twin.params import load_params
from srm.twin.twin import Twin

pytestmark = pytest.mark.usefixtures("native")


def cyclic(seconds: float, rate: float) -> np.ndarray:
    t = np.arange(int(seconds * rate)) / rate
    return 2.0 * np.sin(2 * np.pi * 0.5 * t) + 0.5 * np.sin(2 * np.pi * 1.3 * t)


@pytest.mark.parametrize("kind", ["bouc_wen", "prandtl_ishlinskii"])
def test_plugin_and_python_element_agree_over_ten_seconds(kind):
    params = load_params().replace(hysteresis={"type": kind}, sensor={"angle_noise": 0.0})
    a, b = Twin(params, native=True), Twin(params, native=False)
    assert a.native and not b.native
    worst_q = worst_z = 0.0
    for command in cyclic(10.0, params.sensor.rate):
        a.step(command)
        b.step(command)
        worst_q = max(worst_q, float(np.max(np.abs(a.data.qpos - b.data.qpos))))
        worst_z = max(worst_z, abs(a.truth().z_true - b.truth().z_true))
    # The plugin adds its torque to qfrc_passive, the Python element to qfrc_applied: MuJoCo sums
    # them in another order, so the two agree to rounding, not bit for bit.
    assert worst_q < 1e-10
    assert worst_z < 1e-10 * np.max(np.abs(a.hysteresis_restoring())) + 1e-15


def loop_area(x: np.ndarray, y: np.ndarray) -> float:
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_rollout_and_batch_on_the_committed_xml_show_the_loop():
    """mujoco.rollout and mujoco.batch on models/srm.xml alone are hysteretic."""
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_XML_PATH))
    stripped = mujoco.MjModel.from_xml_string(plugin.strip_plugin_xml(DEFAULT_XML_PATH.read_text()))
    h = model.opt.timestep
    t = np.arange(int(20.0 / h)) * h
    a = 2.0 * np.sin(2 * np.pi * 0.1 * t)  # bar, two slow cycles (quasi-static: 10 s each)
    ctrl = np.zeros((1, t.size, model.nu))
    ctrl[0, :, 0] = np.maximum(a, 0.0)
    ctrl[0, :, 1] = ctrl[0, :, 2] = np.maximum(-a, 0.0)

    def tip_loop(m: mujoco.MjModel) -> float:
        data = mujoco.MjData(m)
        state0 = np.empty((1, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        mujoco.mj_getState(m, data, state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        states, _ = mujoco.rollout.rollout(m, data, state0, ctrl)
        qpos = states[0, :, 1 : 1 + m.nq]  # FULLPHYSICS starts with time, then qpos
        half = t.size // 2  # the second cycle: past the virgin curve
        return loop_area(a[half:], qpos[half:].sum(axis=1))

    with_plugin, without = tip_loop(model), tip_loop(stripped)
    assert abs(with_plugin) > 3 * abs(without)

    batch = mujoco.batch.Batch(model, 2, nthread=2)
    qpos = batch.bind("qpos")
    ctrl_b = batch.bind("ctrl")
    x1 = []
    for k in range(t.size // 10):
        ctrl_b[:] = ctrl[0, 10 * k]
        batch.step(nstep=10)
        x1.append(qpos.sum(axis=1).copy())
    x1 = np.asarray(x1)
    half = x1.shape[0] // 2
    area = loop_area(a[::10][half : x1.shape[0]], x1[half:, 0])
    assert abs(area) > 3 * abs(without)
    assert np.array_equal(x1[:, 0], x1[:, 1])  # deterministic across the batch
