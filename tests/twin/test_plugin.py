"""The native plugin srm.hysteresis against the Python element, in MuJoCo's own tools.

Each test builds its own small hinge chain (stiffness, damping, gravity, discrete integrator, 1 ms)
and drives it with a slow sinusoidal joint torque through qfrc_applied. The tests that need the
plugin skip, with the reason, where it cannot be built.
"""

from __future__ import annotations

import copy
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import mujoco
import mujoco.batch
import mujoco.rollout
import numpy as np
import pytest
from srm.twin import plugin
from srm.twin.hysteresis import make_element
from srm.twin.native import build as native_build

ROOT = Path(__file__).resolve().parents[2]
H = 1e-3  # s, timestep
LINK = 0.05  # m, link length
MASS = 0.01  # kg per link
STIFFNESS = 0.5  # N m/rad per joint
DAMPING = 5e-4  # N m s/rad per joint
FREQ = 0.5  # Hz, excitation
AMPLITUDE = 0.06  # N m at the root joint
STEPS_10S = 10_000  # 10 s at 1 ms
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
APPLIED = mujoco.mjtState.mjSTATE_QFRC_APPLIED


def chain_spec(
    n: int = 5, *, integrator=mujoco.mjtIntegrator.mjINT_DISCRETE, gravity: bool = True
) -> mujoco.MjSpec:
    """A horizontal chain of n hinged cylinders bending in the x-z plane (under gravity)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = H
    spec.option.integrator = integrator
    if not gravity:
        spec.option.gravity = [0.0, 0.0, 0.0]
    parent = spec.worldbody.add_body(name="base")
    for i in range(n):
        body = parent.add_body(name=f"link_{i}", pos=[LINK if i else 0.0, 0.0, 0.0])
        body.add_joint(
            name=f"hinge_{i}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, -1.0, 0.0],
            stiffness=[STIFFNESS, 0.0, 0.0],
            damping=[DAMPING, 0.0, 0.0],
        )
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[0.0, 0.0, 0.0, LINK, 0.0, 0.0],
            size=[0.008, 0.0, 0.0],
            mass=MASS,
        )
        parent = body
    return spec


def joint_names(n: int = 5) -> list[str]:
    return [f"hinge_{i}" for i in range(n)]


def bouc_wen_rows(n: int = 5, *, exponent: float = 1.0, seed: int = 7) -> np.ndarray:
    """Asymmetric Bouc-Wen rows (k_h q_y A n b0..b6), varied per joint."""
    base = np.array([0.3, 0.05, 1.0, exponent, 0.5, 0.5, 0.1, 0.05, 0.1, 0.05, 0.02])
    rows = np.tile(base, (n, 1)) * np.random.default_rng(seed).uniform(0.8, 1.2, (n, base.size))
    rows[:, 3] = exponent
    return rows


def prandtl_rows(n: int = 5) -> np.ndarray:
    """k_h, 4 thresholds (rad), 4 weights per joint."""
    row = [0.3, 0.01, 0.03, 0.06, 0.12, 0.4, 0.3, 0.2, 0.1]
    return np.tile(np.array(row), (n, 1)) * np.linspace(1.0, 1.3, n)[:, None]


def prandtl_rows_9(n: int = 5) -> np.ndarray:
    """9 stop operators per joint: numpy sums them pairwise (8 accumulators), as the plugin does."""
    r = 0.005 * 1.5 ** np.arange(9)
    w = np.linspace(0.3, 0.02, 9)
    return np.tile(np.concatenate([[0.3], r, w]), (n, 1))


CASES = {
    "bouc_wen": ("bouc_wen", bouc_wen_rows()),
    "bouc_wen_n1.7": ("bouc_wen", bouc_wen_rows(exponent=1.7)),
    "prandtl_ishlinskii": ("prandtl_ishlinskii", prandtl_rows()),
    "prandtl_ishlinskii_9": ("prandtl_ishlinskii", prandtl_rows_9()),
}


def excitation(nstep: int, nv: int = 5, scale: float = 1.0) -> np.ndarray:
    """(nstep, nv) joint torques (N m): a sine, faded in over one period, tapering to the tip."""
    t = np.arange(nstep) * H
    fade = np.where(t < 1 / FREQ, 0.5 * (1 - np.cos(np.pi * FREQ * t)), 1.0)
    taper = np.linspace(1.0, 0.4, nv)
    return scale * AMPLITUDE * (fade * np.sin(2 * np.pi * FREQ * t))[:, None] * taper


def plugin_model(type_name: str, rows: np.ndarray, **chain) -> mujoco.MjModel:
    spec = chain_spec(len(rows), **chain)
    plugin.declare_plugin(spec, type_name, joint_names(len(rows)), rows)
    return spec.compile()


def run_plugin(model: mujoco.MjModel, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """qpos after each step, and the element state at each step's start (njoint x nstate)."""
    data = mujoco.MjData(model)
    view = plugin.state_view(model, data)
    qs, states = np.empty_like(tau), np.empty((len(tau), *view.shape))
    for k in range(len(tau)):
        states[k] = view
        data.qfrc_applied[:] = tau[k]
        mujoco.mj_step(model, data)
        qs[k] = data.qpos
    return qs, states


def run_python(
    type_name: str, rows: np.ndarray, tau: np.ndarray, *, via: str = "applied"
) -> tuple[np.ndarray, np.ndarray]:
    """The reference: the Python element's advance then compute, before each mj_step.

    via="applied": its torque joins qfrc_applied (the twin's way); via="passive": an
    mjcb_passive callback adds it to qfrc_passive, where the plugin adds its own.
    """
    model = chain_spec(len(rows)).compile()
    data = mujoco.MjData(model)
    element = make_element(type_name, rows)
    qadr, dadr = plugin.addresses(model, joint_names(len(rows)))
    state = element.reset(data.qpos[qadr])
    qs, states = np.empty_like(tau), np.empty((len(tau), *state.shape))

    def passive(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        q = d.qpos[qadr]
        element.advance(state, q)
        d.qfrc_passive[dadr] += element.compute(state, q, d.qvel[dadr])

    if via == "passive":
        mujoco.set_mjcb_passive(passive)
    try:
        for k in range(len(tau)):
            data.qfrc_applied[:] = tau[k]
            if via == "applied":
                q = data.qpos[qadr]
                element.advance(state, q)
                data.qfrc_applied[dadr] += element.compute(state, q, data.qvel[dadr])
            mujoco.mj_step(model, data)
            states[k] = state  # advanced to this step's starting angles
            qs[k] = data.qpos
    finally:
        mujoco.set_mjcb_passive(None)
    return qs, states


def state_slice(model: mujoco.MjModel, spec: int, component: int) -> slice:
    """Where one mjtState component lies in a state vector of ``spec`` (components in bit order)."""
    start = sum(
        mujoco.mj_stateSize(model, 1 << b)
        for b in range(int(component).bit_length() - 1)
        if int(spec) & (1 << b)
    )
    return slice(start, start + mujoco.mj_stateSize(model, int(component)))


def external_work_per_cycle(qpos: np.ndarray, tau: np.ndarray) -> float:
    """Sum over joints of the loop integral of applied torque over angle, last full cycle (J)."""
    period = round(1.0 / (FREQ * H))
    q, t = qpos[-period - 1 :], tau[-period - 1 :]
    return float(np.sum(0.5 * (t[1:] + t[:-1]) * np.diff(q, axis=0)))


def hysteresis_loop_area(qpos: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Per joint, the loop integral of the hysteretic moment z over angle, last full cycle (J)."""
    period = round(1.0 / (FREQ * H))
    q, zz = qpos[-period - 1 :], z[-period - 1 :]
    return np.sum(0.5 * (zz[1:] + zz[:-1]) * np.diff(q, axis=0), axis=0)


# --- agreement with the Python element --------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_plugin_trajectory_equals_python_element_over_10s(native, case):
    type_name, rows = CASES[case]
    tau = excitation(STEPS_10S)
    q_plugin, s_plugin = run_plugin(plugin_model(type_name, rows), tau)
    q_python, s_python = run_python(type_name, rows, tau)
    dq = np.max(np.abs(q_plugin - q_python))
    ds = np.max(np.abs(s_plugin - s_python))
    print(f"{case}: max |dq| = {dq:.3g} rad, max |dstate| = {ds:.3g} over 10 s")
    assert dq <= 1e-10
    assert ds <= 1e-10
    # the element does something: without it the chain moves differently
    q_bare, _ = run_python(type_name, _null_rows(type_name, rows), tau)
    assert np.max(np.abs(q_plugin - q_bare)) > 1e-2


def _null_rows(type_name: str, rows: np.ndarray) -> np.ndarray:
    """Rows of the same type whose element exerts no moment (k_h = 0)."""
    null = rows.copy()
    null[:, 0] = 0.0
    return null


@pytest.mark.parametrize("case", ["bouc_wen", "prandtl_ishlinskii", "prandtl_ishlinskii_9"])
def test_plugin_is_bit_identical_where_the_torque_is_summed_alike(native, case):
    # The residual of the test above is the summation order of the forces only: the Python
    # element's torque added to qfrc_passive (where the plugin adds) gives the same bits. (Bouc-Wen
    # with n != 1 is left out: numpy's vectorised pow differs from libm's by an ulp.)
    type_name, rows = CASES[case]
    tau = excitation(3000)
    q_plugin, s_plugin = run_plugin(plugin_model(type_name, rows), tau)
    q_python, s_python = run_python(type_name, rows, tau, via="passive")
    assert np.array_equal(q_plugin, q_python)
    assert np.array_equal(s_plugin, s_python)


def test_forward_is_pure_and_rk4_commits_at_the_integrated_angles(native):
    type_name, rows = CASES["bouc_wen"]
    model = plugin_model(type_name, rows)
    tau = excitation(400)
    plain, with_forward = mujoco.MjData(model), mujoco.MjData(model)
    for k in range(len(tau)):
        plain.qfrc_applied[:] = with_forward.qfrc_applied[:] = tau[k]
        mujoco.mj_step(model, plain)
        before = with_forward.plugin_state.copy()
        for _ in range(3):
            mujoco.mj_forward(model, with_forward)
        assert np.array_equal(with_forward.plugin_state, before)
        mujoco.mj_step(model, with_forward)
    assert np.array_equal(plain.qpos, with_forward.qpos)
    assert np.array_equal(plain.plugin_state, with_forward.plugin_state)

    # RK4 evaluates the passive force at 4 stage positions; the state follows the final angles
    rk4 = plugin_model(type_name, rows, integrator=mujoco.mjtIntegrator.mjINT_RK4)
    data = mujoco.MjData(rk4)
    view = plugin.state_view(rk4, data)
    for k in range(len(tau)):
        data.qfrc_applied[:] = tau[k]
        mujoco.mj_step(rk4, data)
        assert np.array_equal(view[:, -1], data.qpos)
    assert np.max(np.abs(view[:, 0])) > 0.1  # hysteretic variable u has moved


# --- state: save/restore, copy ----------------------------------------------------------------
def test_get_set_state_continues_bit_identically(native):
    type_name, rows = CASES["prandtl_ishlinskii"]
    model = plugin_model(type_name, rows)
    data = mujoco.MjData(model)
    tau = excitation(1200)
    for k in range(600):
        data.qfrc_applied[:] = tau[k]
        mujoco.mj_step(model, data)
    saved = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, saved, FULL)
    assert np.any(saved[state_slice(model, FULL, mujoco.mjtState.mjSTATE_PLUGIN)] != 0)
    copied = copy.copy(data)  # mj_copyData: the plugin's copy callback

    def continue_from(d: mujoco.MjData) -> np.ndarray:
        out = []
        for k in range(600, 1200):
            d.qfrc_applied[:] = tau[k]
            mujoco.mj_step(model, d)
            out.append(np.concatenate([d.qpos, d.plugin_state]))
        return np.array(out)

    first = continue_from(data)
    restored = mujoco.MjData(model)
    mujoco.mj_setState(model, restored, saved, FULL)
    assert np.array_equal(continue_from(restored), first)
    assert np.array_equal(continue_from(copied), first)
    # the hysteresis memory is in the state: a virgin element continues differently
    virgin = mujoco.MjData(model)
    mujoco.mj_setState(model, virgin, saved, FULL)
    plugin.reset_state(model, virgin)
    assert np.max(np.abs(continue_from(virgin)[:, :5] - first[:, :5])) > 1e-3


# --- MuJoCo's tools: rollout and batch --------------------------------------------------------
LOOP_STEPS = 6000  # three periods: faded in over the first, the loops measured on the last


def test_rollout_shows_the_hysteresis_loop(native):
    type_name, rows = CASES["bouc_wen"]
    tau = excitation(LOOP_STEPS)
    spec = chain_spec(gravity=False)  # at rest in equilibrium: the cycles close
    plugin.declare_plugin(spec, type_name, joint_names(), rows)
    model = spec.compile()
    bare = chain_spec(gravity=False).compile()
    work = {}
    for key, m in (("plugin", model), ("bare", bare)):
        d = mujoco.MjData(m)
        initial = np.empty(mujoco.mj_stateSize(m, FULL))
        mujoco.mj_getState(m, d, initial, FULL)
        states, _ = mujoco.rollout.rollout(m, d, initial, tau[None], control_spec=APPLIED)
        qpos = states[0][:, state_slice(m, FULL, mujoco.mjtState.mjSTATE_QPOS)]
        work[key] = external_work_per_cycle(qpos, tau)
        if key == "plugin":
            pstate = states[0][:, state_slice(m, FULL, mujoco.mjtState.mjSTATE_PLUGIN)]
            z = make_element(type_name, rows).restoring_moment(pstate.reshape(LOOP_STEPS, 5, 2))
            loops = hysteresis_loop_area(qpos, z)
            assert np.array_equal(qpos, run_plugin(model, tau)[0])  # rollout = mj_step loop
    print(f"rollout: loop areas {loops} J; external work per cycle {work}")
    assert np.all(loops > 0)  # each joint's moment-angle loop encloses dissipated energy
    # the applied torque pays for the loops: without the plugin only the dampers take work
    assert work["plugin"] - work["bare"] > 0.5 * loops.sum()
    assert work["plugin"] > 5 * work["bare"] > 0


def test_batch_shows_the_hysteresis_loop_per_simulation(native):
    type_name, rows = CASES["prandtl_ishlinskii"]
    scales = np.array([0.5, 1.0, 1.5])
    tau = np.stack([excitation(LOOP_STEPS, scale=s) for s in scales])
    model = plugin_model(type_name, rows, gravity=False)
    bare_model = chain_spec(gravity=False).compile()
    out = {}
    for key, m in (("plugin", model), ("bare", bare_model)):
        batch = mujoco.batch.Batch(m, nsim=len(scales), nthread=2)
        batch.reset()
        record = ("qpos", "plugin_state") if key == "plugin" else ("qpos",)
        out[key] = batch.rollout(LOOP_STEPS, control=tau, control_spec=APPLIED, record=record)
    qpos = out["plugin"]["qpos"]
    assert np.array_equal(qpos[1], run_plugin(model, tau[1])[0])  # as mj_step runs it
    element = make_element(type_name, rows)
    loops = [
        hysteresis_loop_area(qpos[i], element.restoring_moment(ps.reshape(LOOP_STEPS, 5, 5)))
        for i, ps in enumerate(out["plugin"]["plugin_state"])
    ]
    work = [external_work_per_cycle(qpos[i], tau[i]) for i in range(len(scales))]
    bare = [external_work_per_cycle(out["bare"]["qpos"][i], tau[i]) for i in range(len(scales))]
    print(f"batch: loop areas {[a.sum() for a in loops]} J, work {work} J, bare {bare} J")
    for i in range(len(scales)):
        assert np.all(loops[i] > 0)
        assert work[i] - bare[i] > 0.5 * loops[i].sum()
    assert loops[0].sum() < loops[1].sum() < loops[2].sum()  # larger cycles, larger loops


# --- declaring, reading, stripping ------------------------------------------------------------
def test_declaration_round_trips_through_spec_model_and_xml(native):
    type_name, rows = CASES["bouc_wen"]
    spec = chain_spec()
    plugin.declare_plugin(spec, type_name, joint_names(), rows)
    model = spec.compile()
    xml = spec.to_xml()
    for source in (spec, model, xml, mujoco.MjModel.from_xml_string(xml)):
        got = plugin.read_declaration(source)
        assert got.type_name == type_name
        assert got.joint_names == joint_names()
        assert np.array_equal(got.rows, rows)  # exact: the config carries repr() of each float
    assert model.body_plugin[model.body("link_0").id] == 0  # on the first joint's body

    # the text path declares the same model, and needs no plugin
    bare = chain_spec()
    bare.compile()
    bare_xml = bare.to_xml()
    text = plugin.declare_plugin_xml(bare_xml, type_name, joint_names(), rows)
    from_text = mujoco.MjModel.from_xml_string(text)
    from_spec_xml = mujoco.MjModel.from_xml_string(xml)  # both with the XML's 6-digit geometry
    assert bytes(from_text.plugin_attr) == bytes(model.plugin_attr)
    tau = excitation(500)
    assert np.array_equal(run_plugin(from_text, tau)[0], run_plugin(from_spec_xml, tau)[0])

    # stripping gives the bare chain back, the declaration kept for the Python element
    stripped = mujoco.MjModel.from_xml_string(plugin.strip_plugin_xml(text))
    assert stripped.nplugin == 0 and not plugin.has_native_instance(stripped)
    kept = plugin.read_declaration(stripped)
    assert kept.type_name == type_name and np.array_equal(kept.rows, rows)
    got = plugin.strip_plugin(spec)
    assert got.type_name == type_name and np.array_equal(got.rows, rows)
    assert plugin.read_declaration(spec) is None
    m_spec = spec.compile()
    assert m_spec.nplugin == 0 and np.all(m_spec.body_plugin == -1)
    q = {}
    for key, m in (("stripped", stripped), ("bare", mujoco.MjModel.from_xml_string(bare_xml))):
        d = mujoco.MjData(m)
        q[key] = []
        for k in range(len(tau)):
            d.qfrc_applied[:] = tau[k]
            mujoco.mj_step(m, d)
            q[key].append(d.qpos.copy())
    assert np.array_equal(np.array(q["stripped"]), np.array(q["bare"]))


def test_compile_xml_picks_the_path(native):
    type_name, rows = CASES["bouc_wen"]
    bare = chain_spec()
    bare.compile()
    xml = plugin.declare_plugin_xml(bare.to_xml(), type_name, joint_names(), rows)
    on = plugin.compile_xml(xml)
    off = plugin.compile_xml(xml, native=False)
    assert on.native and on.model.nplugin == 1
    assert not off.native and off.model.nplugin == 0
    for compiled in (on, off):
        assert compiled.declaration.type_name == type_name
        assert np.array_equal(compiled.declaration.rows, rows)
    plain = plugin.compile_xml(bare.to_xml())
    assert plain.declaration is None and not plain.native


def test_declare_rejects_inconsistent_input():
    spec = chain_spec()
    rows = CASES["bouc_wen"][1]
    with pytest.raises(ValueError, match="one row per joint"):
        plugin.declare_plugin(spec, "bouc_wen", joint_names()[:4], rows)
    with pytest.raises(ValueError, match="no joint 'nope'"):
        plugin.declare_plugin(spec, "bouc_wen", [*joint_names()[:4], "nope"], rows)
    with pytest.raises(ValueError, match="expected params of shape"):
        plugin.declare_plugin(spec, "bouc_wen", joint_names(), rows[:, :10])
    with pytest.raises(ValueError, match="unknown hysteresis element type"):
        plugin.declare_plugin(spec, "preisach", joint_names(), rows)
    plugin.declare_plugin(spec, "bouc_wen", joint_names(), rows)
    with pytest.raises(ValueError, match="already declares"):
        plugin.declare_plugin(spec, "bouc_wen", joint_names(), rows)


ONE_ROW = "1 0.05 1 1 0.5 0.5 0 0 0.1 0.05 0"
TWO_ROWS = f"{ONE_ROW} {ONE_ROW}"


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"type": "preisach"}, "type = 'preisach', expected"),
        ({"joints": "hinge_0 nope", "params": TWO_ROWS}, "no joint named 'nope'"),
        ({"joints": "hinge_0 hinge_0", "params": TWO_ROWS}, "listed twice"),
        ({"params": "1 0.05 1 1 0.5 0.5 0 0 0.1 0.05"}, "10 params per joint, expected 11"),
        (
            {"params": "1 0.05 1 1 0.5 oops 0 0 0.1 0.05 0"},
            "entry 5 = 'oops' is not a decimal number",
        ),
        ({"params": "1 0 1 1 0.5 0.5 0 0 0.1 0.05 0"}, "q_y = 0"),
        ({"type": "prandtl_ishlinskii", "params": "1 -0.1 0.5"}, "threshold 0 = -0.1"),
    ],
)
def test_the_engine_reports_a_bad_configuration(native, config, message):
    spec = chain_spec(1)
    spec.activate_plugin(plugin.PLUGIN_NAME)
    instance = spec.add_plugin(name="h", plugin_name=plugin.PLUGIN_NAME)
    instance.config = {
        "type": "bouc_wen",
        "joints": "hinge_0",
        "params": "1 0.05 1 1 0.5 0.5 0 0 0.1 0.05 0",
        **config,
    }
    with pytest.raises(ValueError, match=message):
        spec.compile()


def _bw(**entries: str) -> str:
    """ONE_ROW with some of its entries (by name: k_h, q_y, A, n, b0..b6) replaced, twice."""
    names = ("k_h", "q_y", "A", "n", "b0", "b1", "b2", "b3", "b4", "b5", "b6")
    row = [entries.get(k, v) for k, v in zip(names, ONE_ROW.split(), strict=True)]
    return " ".join(row * 2)


def _pi(row: str) -> dict[str, str]:
    return {"type": "prandtl_ishlinskii", "params": f"{row} {row}"}


# The shared corpus: each configuration is refused by the C plugin's init (with the message) and
# by the Python reader (read_declaration, ValueError). The rules are the Python element's
# (twin/hysteresis.py, twin/plugin.py _parse_config); the C init enforces the same.
BAD_CONFIGS = {
    "unknown type": ({"type": "preisach"}, "type = 'preisach', expected"),
    "unknown joint": ({"joints": "hinge_0 nope", "params": TWO_ROWS}, "no joint named 'nope'"),
    "joint twice": ({"joints": "hinge_0 hinge_0"}, "'hinge_0' is listed twice"),
    "no joints": ({"joints": "  "}, "joints is empty"),
    "no params": ({"params": " "}, "params has 0 numbers"),
    "params count": (
        {"joints": "hinge_0", "params": "1 0.05 1 1 0.5 0.5 0 0 0.1 0.05"},
        "10 params per joint, expected 11",
    ),
    "uneven rows": ({"joints": "hinge_0 hinge_1", "params": ONE_ROW}, "11 numbers for 2 joints"),
    "pi even count": (_pi("1 0.1"), "prandtl_ishlinskii: 2 params per joint"),
    "pi no operator": (_pi("1"), "prandtl_ishlinskii: 1 params per joint"),
    "non-numeric": ({"params": _bw(b1="x2")}, "entry 5 = 'x2' is not a decimal"),
    "hex float": ({"params": _bw(A="0x1p3")}, "entry 2 = '0x1p3' is not a decimal"),
    "hex integer": ({"params": _bw(k_h="0x10")}, "entry 0 = '0x10' is not a decimal"),
    "nan": ({"params": _bw(b0="nan")}, "entry 4 = 'nan' is not a decimal"),
    "nan payload": ({"params": _bw(b0="nan(0x1)")}, "entry 4 = 'nan(0x1)' is not a decimal"),
    "inf": ({"params": _bw(b1="inf")}, "entry 5 = 'inf' is not a decimal"),
    "infinity": ({"params": _bw(b1="-Infinity")}, "entry 5 = '-Infinity' is not a decimal"),
    "overflow": ({"params": _bw(b1="1e999")}, "entry 5 = '1e999', expected a finite number"),
    "underscore": ({"params": _bw(A="1_0")}, "entry 2 = '1_0' is not a decimal"),
    "non-ascii digit": ({"params": _bw(A="\u0661")}, "entry 2 = "),
    "non-ascii space": ({"params": _bw(A="1\u00a00")}, "entry 2 = "),
    "bare exponent": ({"params": _bw(A="1e")}, "entry 2 = '1e' is not a decimal"),
    "lone point": ({"params": _bw(A=".")}, "entry 2 = '.' is not a decimal"),
    "double sign": ({"params": _bw(A="+-1")}, "entry 2 = '+-1' is not a decimal"),
    "k_h negative": ({"params": _bw(k_h="-1")}, "joint 0 has k_h = -1, expected k_h >= 0"),
    "pi k_h negative": (_pi("-0.3 0.1 0.5"), "joint 0 has k_h = -0.29999999999999999"),
    "q_y zero": ({"params": _bw(q_y="0")}, "joint 0 has q_y = 0, expected a normal positive"),
    "q_y negative": ({"params": _bw(q_y="-0.05")}, "q_y = -0.050000000000000003, expected"),
    "q_y subnormal": ({"params": _bw(q_y="1e-320")}, "q_y = 9.9998886718268301e-321"),
    "q_y underflow": ({"params": _bw(q_y="1e-400")}, "joint 0 has q_y = 0, expected"),
    "n zero": ({"params": _bw(n="0")}, "joint 0 has n = 0, expected n > 0"),
    "n negative": ({"params": _bw(n="-1")}, "joint 0 has n = -1, expected n > 0"),
    "threshold": (
        {"type": "prandtl_ishlinskii", "joints": "hinge_0", "params": "1 0 0.5"},
        "threshold 0 = 0, expected > 0",
    ),
    "threshold negative": (_pi("1 0.1 -0.2 0.5 0.5"), "threshold 1 = -0.2, expected > 0"),
}

# Edge values both paths accept (the rules' boundaries), with finite forces.
GOOD_CONFIGS = {
    "k_h zero": {"params": _bw(k_h="0")},
    "k_h negative zero": {"params": _bw(k_h="-0.0")},
    "q_y smallest normal": {"params": _bw(q_y="2.2250738585072014e-308", k_h="0")},
    "q_y negative exponent": {"params": _bw(q_y="5E-2")},
    "n small": {"params": _bw(n="1e-300")},
    "signs and points": {"params": _bw(k_h="+1.", q_y=".05", b6="-0")},
    "pi negative weight": _pi("1 0.1 -0.5"),
    "padded": {"type": " bouc_wen\t", "joints": "\nhinge_0  hinge_1 ", "params": f" {TWO_ROWS}\n"},
}


def _chain_xml(config: dict[str, str]) -> str:
    spec = chain_spec(2)
    spec.compile()
    xml = spec.to_xml()
    good = plugin.declare_plugin_xml(xml, "bouc_wen", joint_names(2), bouc_wen_rows(2))
    declared = plugin.read_declaration(good)
    full = {
        "type": declared.type_name,
        "joints": " ".join(declared.joint_names),
        "params": f"{ONE_ROW} {ONE_ROW}",
        **config,
    }
    for key in plugin.ATTRIBUTES:
        good = re.sub(rf'(<config key="{key}" value=")[^"]*"', rf'\g<1>{full[key]}"', good)
    return good


@pytest.mark.parametrize("case", BAD_CONFIGS)
def test_python_reader_refuses_the_bad_configurations(case):
    config, _ = BAD_CONFIGS[case]
    if case == "unknown joint":
        pytest.skip("the XML text alone does not say which joints the model has")
    with pytest.raises(ValueError):
        plugin.read_declaration(_chain_xml(config))


@pytest.mark.parametrize("case", BAD_CONFIGS)
def test_a_bad_configuration_fails_the_xml_compile_cleanly(native, case):
    config, message = BAD_CONFIGS[case]
    with pytest.raises(ValueError, match=re.escape(message)) as caught:
        mujoco.MjModel.from_xml_string(_chain_xml(config))
    assert f"{plugin.PLUGIN_NAME} instance 0" in str(caught.value)
    # the process goes on: a good configuration compiles and steps
    model = mujoco.MjModel.from_xml_string(_chain_xml({}))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=10)
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("case", GOOD_CONFIGS)
def test_both_paths_accept_the_boundary_configurations(native, case):
    xml = _chain_xml(GOOD_CONFIGS[case])
    declaration = plugin.read_declaration(xml)
    make_element(declaration.type_name, declaration.rows)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=20)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qfrc_passive))


# Parameter rows the Python element refuses (make_element), as the C init refuses their text.
BAD_ROWS = {
    "n zero": ("bouc_wen", [1, 0.05, 1, 0, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "n negative": ("bouc_wen", [1, 0.05, 1, -1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "q_y subnormal": ("bouc_wen", [1, 1e-320, 1, 1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "q_y negative": ("bouc_wen", [1, -0.05, 1, 1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "q_y zero": ("bouc_wen", [1, 0.0, 1, 1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "k_h negative": ("bouc_wen", [-1, 0.05, 1, 1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "nan": ("bouc_wen", [1, 0.05, 1, 1, np.nan, 0.5, 0, 0, 0.1, 0.05, 0]),
    "inf": ("bouc_wen", [1, 0.05, np.inf, 1, 0.5, 0.5, 0, 0, 0.1, 0.05, 0]),
    "count": ("bouc_wen", [1, 0.05, 1, 1, 0.5, 0.5, 0, 0, 0.1, 0.05]),
    "pi count": ("prandtl_ishlinskii", [1, 0.1, 0.5, 0.5]),
    "pi k_h negative": ("prandtl_ishlinskii", [-1, 0.1, 0.5]),
    "pi threshold": ("prandtl_ishlinskii", [1, -0.1, 0.5]),
    "unknown type": ("preisach", [1, 0.05, 1]),
}


@pytest.mark.parametrize("case", BAD_ROWS)
def test_bad_rows_are_refused_by_the_element_and_by_the_plugin(case):
    type_name, row = BAD_ROWS[case]
    rows = np.array([row, row], dtype=float)
    with pytest.raises(ValueError):
        make_element(type_name, rows)
    # the same rows as config text (repr: every digit, 'nan'/'inf' as Python writes them)
    config = {"type": type_name, "params": " ".join(repr(float(x)) for x in rows.ravel())}
    with pytest.raises(ValueError):
        plugin.read_declaration(_chain_xml(config))
    if plugin.load():
        with pytest.raises(ValueError, match=f"{plugin.PLUGIN_NAME} instance 0"):
            mujoco.MjModel.from_xml_string(_chain_xml(config))


def _python_passive(
    model: mujoco.MjModel, type_name: str, names: list[str], rows: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """qpos after each step of a plugin-free model with the Python element in qfrc_passive."""
    data = mujoco.MjData(model)
    element = make_element(type_name, rows)
    qadr, dadr = plugin.addresses(model, names)
    state = element.reset(data.qpos[qadr])

    def passive(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        q = d.qpos[qadr]
        element.advance(state, q)
        d.qfrc_passive[dadr] += element.compute(state, q, d.qvel[dadr])

    qs = np.empty((len(tau), model.nq))
    mujoco.set_mjcb_passive(passive)
    try:
        for k in range(len(tau)):
            data.qfrc_applied[:] = tau[k]
            mujoco.mj_step(model, data)
            qs[k] = data.qpos
    finally:
        mujoco.set_mjcb_passive(None)
    return qs


def test_two_models_in_one_process_each_step_with_their_own_configuration(native):
    # other joint counts, types and addresses: B's element joints sit behind a slide joint
    spec_a = chain_spec(3)
    spec_b = chain_spec(6)
    base = spec_b.body("base")
    base.add_joint(name="slider", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], stiffness=[1.0])
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], mass=MASS)
    cases = {
        "a": (spec_a, "bouc_wen", joint_names(3), bouc_wen_rows(3)),
        "b": (spec_b, "prandtl_ishlinskii", joint_names(6)[1:], prandtl_rows(5)),
    }
    models, datas, taus, bare = {}, {}, {}, {}
    for key, (spec, type_name, names, rows) in cases.items():
        bare[key] = spec.compile()
        with_plugin = spec.copy()
        plugin.declare_plugin(with_plugin, type_name, names, rows)
        models[key] = with_plugin.compile()
        datas[key] = mujoco.MjData(models[key])
        taus[key] = excitation(1500, models[key].nv)
    assert models["a"].jnt_qposadr[0] != models["b"].jnt_qposadr[models["b"].joint("hinge_1").id]
    qs = {key: np.empty((1500, models[key].nq)) for key in cases}
    for k in range(1500):  # interleaved: neither model's data sees the other's configuration
        for key in cases:
            datas[key].qfrc_applied[:] = taus[key][k]
            mujoco.mj_step(models[key], datas[key])
            qs[key][k] = datas[key].qpos
    for key, (_, type_name, names, rows) in cases.items():
        reference = _python_passive(bare[key], type_name, names, rows, taus[key])
        assert np.array_equal(qs[key], reference), key


def test_batch_on_models_of_other_parameters_uses_each_models_own(native):
    # mujoco.batch with set_models runs one mjData (nthread=1) on all three models in turn
    type_name, rows = CASES["prandtl_ishlinskii"]
    scales = [1.0, 0.5, 2.0]
    models = [plugin_model(type_name, rows * [[s] + [1.0] * (rows.shape[1] - 1)]) for s in scales]
    tau = np.stack([excitation(600) for _ in scales])
    batch = mujoco.batch.Batch(models[0], nsim=len(models), nthread=1)
    batch.set_models(models)
    batch.reset()
    out = batch.rollout(600, control=tau, control_spec=APPLIED, record=("qpos",))
    for i, model in enumerate(models):
        assert np.array_equal(out["qpos"][i], run_plugin(model, tau[i])[0]), i
    assert not np.array_equal(out["qpos"][1], out["qpos"][2])


# --- building and falling back ----------------------------------------------------------------
def test_the_build_is_stamped_and_refused_when_stale(native, tmp_path, monkeypatch):
    built = native_build.build(tmp_path)
    assert built == tmp_path / native_build.library_name()
    mtime = built.stat().st_mtime_ns
    assert native_build.build(tmp_path) == built and built.stat().st_mtime_ns == mtime
    stamp = native_build.read_stamp(tmp_path)
    assert stamp["mujoco"] == mujoco.__version__
    assert native_build.problem(mujoco.__version__, tmp_path) is None
    assert "built against mujoco" in native_build.problem("0.0.0", tmp_path)
    # linked by soname only: nothing points into the (temporary) environment it was built in
    if sys.platform.startswith("linux"):
        dynamic = subprocess.run(["readelf", "-d", str(built)], capture_output=True, text=True)
        if dynamic.returncode == 0:
            assert "RPATH" not in dynamic.stdout and "RUNPATH" not in dynamic.stdout
            assert f"[{native_build.mujoco_library().name}]" in dynamic.stdout
    changed = tmp_path / "srm_hysteresis.c"
    changed.write_text(native_build.SOURCE.read_text() + "\n// changed\n")
    monkeypatch.setattr(native_build, "SOURCE", changed)
    assert "changed after" in native_build.problem(mujoco.__version__, tmp_path)
    assert "no plugin library" in native_build.problem(mujoco.__version__, tmp_path / "none")


def _run_python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_without_the_plugin_the_xml_still_serves_the_python_element(tmp_path):
    # a fresh process where no library was built: load() falls back, with one warning
    type_name, rows = CASES["bouc_wen"]
    bare = chain_spec()
    bare.compile()
    xml = plugin.declare_plugin_xml(bare.to_xml(), type_name, joint_names(), rows)
    (tmp_path / "chain.xml").write_text(xml)
    code = f"""
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # with the project installed, import mujoco already tries the plugin (entry point)
            import mujoco, numpy as np
            from srm.twin import plugin
            print("loaded", plugin.load(), plugin.load())
        xml = open({str(tmp_path / "chain.xml")!r}).read()
        print("warnings", len(caught), caught[0].message if caught else "")
        try:
            mujoco.MjModel.from_xml_string(xml)
            print("parsed with the plugin declared")
        except ValueError:
            print("unparsable as declared")
        model = mujoco.MjModel.from_xml_string(plugin.strip_plugin_xml(xml))
        decl = plugin.read_declaration(xml)
        print("fallback", model.nplugin, decl.type_name, decl.rows.shape)
        print("exact", np.array_equal(decl.rows, np.array({rows.tolist()!r})))
    """
    # no library in the (empty) library directory, and no compiler: load() must not build
    env = {"PATH": str(tmp_path), "CC": "", "SRM_NATIVE_DIR": str(tmp_path / "none")}
    result = _run_python(code, env)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "loaded False False" in out
    assert "warnings 1" in out and "no plugin library was built" in out and "gcc" in out
    assert "unparsable as declared" in out
    assert "fallback 0 bouc_wen (5, 11)" in out
    assert "exact True" in out

    disabled = _run_python(
        "from twin import plugin; print(plugin.load(), plugin.unavailable_reason())",
        {"SRM_NATIVE_PLUGIN": "0"},
    )
    assert disabled.stdout.startswith("False disabled by SRM_NATIVE_PLUGIN=0"), disabled.stderr


def test_the_installed_library_loads_in_a_fresh_process_without_a_compiler(native, tmp_path):
    # the library built at install time, outside the checkout, with no compiler on PATH
    code = "import mujoco, srm.twin.plugin as p; print(p.load(), p.library_path())"
    result = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={**os.environ, "PATH": str(tmp_path), "CC": "/nonexistent"},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("True "), result.stdout + result.stderr
    assert result.stdout.split()[1] == plugin.library_path()


def test_a_library_of_another_mujoco_version_is_refused_once(native, tmp_path):
    directory = tmp_path / "lib"
    directory.mkdir()
    name = native_build.library_name()
    (directory / name).write_bytes(Path(plugin.library_path()).read_bytes())
    stamp = {**native_build.read_stamp(Path(plugin.library_path()).parent), "mujoco": "3.0.0"}
    (directory / native_build.STAMP_NAME).write_text(json.dumps(stamp))
    code = "import mujoco, srm.twin.plugin as p; print(p.load(), p.load(), p.library_path())"
    result = _run_python(code, {"SRM_NATIVE_DIR": str(directory)})
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False False None"
    assert result.stderr.count("unavailable") == 1, result.stderr
    assert f"built against mujoco 3.0.0, this is mujoco {mujoco.__version__}" in result.stderr


def test_an_installed_entry_point_registers_the_plugin_on_import_mujoco(native, tmp_path):
    """``pip install`` registers pyproject's ``mujoco.plugins`` entry point, so a bare
    ``import mujoco`` (``python -m mujoco.viewer --mjcf=...``) loads the plugin."""
    import importlib.metadata
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    value = declared["mujoco.plugins"]["srm_hysteresis"]
    installed = {e.name: e.value for e in importlib.metadata.entry_points(group="mujoco.plugins")}
    assert installed.get("srm_hysteresis") == value
    type_name, rows = CASES["bouc_wen"]
    spec = chain_spec()
    plugin.declare_plugin(spec, type_name, joint_names(), rows)
    spec.compile()
    (tmp_path / "chain.xml").write_text(spec.to_xml())
    code = f"""
        import mujoco  # nothing else: the entry point loads the plugin
        model = mujoco.MjModel.from_xml_string(open({str(tmp_path / "chain.xml")!r}).read())
        print("nplugin", model.nplugin)
    """
    result = _run_python(code, {})
    assert result.returncode == 0, result.stderr
    assert "nplugin 1" in result.stdout


@pytest.mark.parametrize("first", ["srm.twin.plugin", "srm.twin.hysteresis", "srm.twin.twin"])
def test_importing_the_package_first_loads_the_plugin_without_a_warning(native, first):
    """The entry point runs while the first import is still importing mujoco: it must not
    re-enter that half-imported module."""
    code = f"""
        import warnings
        warnings.simplefilter("error")
        import {first}
        from srm.twin import plugin
        print("loaded", plugin.is_loaded())
    """
    result = _run_python(code, {})
    assert result.returncode == 0, result.stderr
    assert "loaded True" in result.stdout
    assert "entry point" not in result.stderr


# --- cost (measured by srm bench, not asserted) ----------------------------------------------
@pytest.mark.parametrize("nlink", [5, 20])
def test_measure_step_overhead(native, nlink, record_property):
    from srm.experiments.bench import measure_overhead

    type_name, rows = "bouc_wen", bouc_wen_rows(nlink)
    result = measure_overhead(
        chain_spec(nlink), type_name, joint_names(nlink), rows, nstep=200, repeat=2
    )
    print(
        f"{nlink} links: bare {result.bare_us:.2f} us/step, plugin {result.plugin_us:.2f} us "
        f"(ratio {result.plugin_ratio:.3f}), Python element {result.python_us:.2f} us "
        f"(ratio {result.python_ratio:.2f})"
    )
    record_property(f"overhead_{nlink}_links", result._asdict())
    assert all(np.isfinite(v) and v > 0 for v in result)
