"""Rerun recordings of the 2-DoF twin under control (``record_run_2d``, ``write_recording_2d``):
a short baseline circle recorded and read back: its entities, the rod's 3D poses against MuJoCo's
forward kinematics, the bending out of axis a's plane, the tip-angle plane, atomicity."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader
from srm.control.baseline import PerAxisModel2D
from srm.control.controller import make_controller_2d
from srm.control.loop import run_closed_loop_2d
from srm.control.references import circle_reference
from srm.experiments import recording
from srm.experiments.record import RecordingPlant2D, record_run_2d
from srm.experiments.recording import write_recording_2d
from srm.sysid.inertia import nominal_inertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap
from srm.twin import names
from srm.twin.params import load_params
from srm.twin.twin import Twin, Twin2D

P = load_params()  # models/srm.toml
K = P.bending_stiffness / P.geometry.length  # N m/rad, E I / L
G0 = P.mass_per_length * P.mounting.gravity * P.geometry.length**2 / 6  # N m, gravity on a
SEED = 3
RADIUS = 0.3  # rad
# One turn of the bending plane (0.2 Hz for 5 s, 125 samples at 25 Hz): the rod swings through
# +-theta_b, i.e. out of axis a's (vertical, x-z) plane to both sides.
REF = circle_reference(RADIUS, 0.2, duration=5.0)
N = REF.n
N_LINKS = P.simulation.n_links


def _linear(offset: float = 0.0) -> PlantModel:
    """The CC rod of models/srm.toml with R = K x1 + offset (tests/control/test_loop2d.py's)."""
    return PlantModel(
        inertia=nominal_inertia(P),
        damping=P.material.damping,
        restorative=RestorativeMap(a=(K, 0, 0, 0, 0), b=(K, 0, 0, 0, 0), c=offset),
    )


def _controller():
    # Gravity's offset on a (its plane holds gravity), none on b.
    return make_controller_2d("baseline", PerAxisModel2D(_linear(G0), _linear()))


@dataclass
class Rrd:
    """A recording read back: per entity, its static components (last value) and its temporal
    ones as (sample indices, values) sorted by sample; the number of blueprints and the views
    (class, origin) of the first."""

    static: dict[str, dict[str, Any]] = field(default_factory=lambda: defaultdict(dict))
    temporal: dict[str, dict[str, tuple[np.ndarray, list]]] = field(default_factory=dict)
    rows: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    blueprints: int = 0
    views: set[tuple[str, str]] = field(default_factory=set)


def _read(path: Path) -> Rrd:
    out = Rrd()
    raw: dict[str, dict[str, tuple[list, list]]] = defaultdict(dict)
    reader = RrdReader(path)
    for ch in reader.stream().to_chunks():
        rb = ch.to_record_batch()
        components = [n for n in rb.schema.names if ":" in n]
        if ch.is_static:
            for c in components:
                out.static[ch.entity_path][c] = rb.column(c).to_pylist()[-1]
            continue
        out.rows[ch.entity_path] += ch.num_rows
        samples = rb.column("sample").to_pylist()
        for c in components:
            k, v = raw[ch.entity_path].setdefault(c, ([], []))
            k += samples
            v += [row[0] for row in rb.column(c).to_pylist()]
    for entity, comps in raw.items():
        out.temporal[entity] = {}
        for c, (k, v) in comps.items():
            order = np.argsort(k, kind="stable")
            out.temporal[entity][c] = (np.asarray(k)[order], [v[i] for i in order])
    blueprints = reader.blueprints()
    out.blueprints = len(blueprints)
    for ch in reader.stream(store=blueprints[0]).to_chunks():
        rb = ch.to_record_batch()
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            kind = rb.column("ViewBlueprint:class_identifier").to_pylist()[-1][0]
            origin = rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
            out.views.add((kind, origin))
    return out


def _values(rrd: Rrd, entity: str, component: str) -> np.ndarray:
    k, v = rrd.temporal[entity][component]
    assert np.array_equal(k, np.arange(N)), entity  # one row per sample, in order
    return np.asarray(v, dtype=float)


@pytest.fixture(scope="module")
def loop():
    """The same run through a ``RecordingPlant2D`` kept here: the twin's truth per sample."""
    twin = Twin2D(P, seed=SEED, approximate_2d=True)
    plant = RecordingPlant2D(twin)
    result = run_closed_loop_2d(plant, _controller(), REF)
    return twin.model, plant, result, plant.history()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """``record_run_2d`` of the baseline circle into a fresh folder: (path, result, read back)."""
    path = tmp_path_factory.mktemp("rec2d") / "recording.rrd"
    result = record_run_2d(path, P, _controller(), REF, seed=SEED, info={"purpose": "test"})
    return path, result, _read(path)


def test_record_run_2d_is_the_2d_loop_on_a_fresh_twin_of_that_seed(loop, recorded):
    _, _, result, history = loop
    _, got, _ = recorded
    assert not got.diverged and got.t.size == N
    for name in ("x1", "x1_true", "z_true", "z_hat", "tau", "tau_applied", "r1"):
        np.testing.assert_array_equal(getattr(got, name), getattr(result, name), err_msg=name)
    # The plant's truth log is the loop's own truth, sample for sample, about both axes.
    assert history.qpos.shape == (N, 2 * N_LINKS) and history.pressures.shape == (N, 3)
    np.testing.assert_array_equal(history.x1_true, result.x1_true)
    np.testing.assert_array_equal(history.z_true, result.z_true)
    # the twin's clock sums its period; the loop's t_k is k / rate (as record_run checks)
    np.testing.assert_allclose(history.t, result.t, rtol=0, atol=1e-9)


def test_every_2d_entity_is_present_with_one_row_per_sample(recorded):
    _, _, rrd = recorded
    per_sample = [f"/world/links/link_{i}" for i in range(1, N_LINKS + 1)]
    per_sample += ["/world/tip", "/tip_angle/tip", "/tip_angle/target", "/plots/cc_residual"]
    for ax in ("a", "b"):
        per_sample += [f"/plots/tracking/{ax}/{s}" for s in ("x1", "r1", "x1_true")]
        per_sample += [f"/plots/hysteresis/{ax}/z_true", f"/plots/hysteresis/{ax}/z_hat/baseline"]
        per_sample += [f"/plots/pressures/command/{ax}"]
    per_sample += [f"/plots/pressures/group_{g}" for g in range(3)]
    for entity in per_sample:
        assert rrd.rows[entity] == N, entity
    assert set(rrd.temporal) == set(per_sample)  # no mode: the baseline runs no classifier
    shapes = [f"/world/links/link_{i}/link_{i}_geom" for i in range(1, N_LINKS + 1)]
    shapes += ["/world", "/world/base", "/world/base/clamp", "/world/base/root_half"]
    shapes += ["/world/tip", "/world/tip_trace", "/info"]
    shapes += [f"/tip_angle/{s}" for s in ("reference", "tip_trace", "axes", "tip", "target")]
    for entity in shapes:
        assert rrd.static[entity], entity
    info = rrd.static["/info"]["TextDocument:text"][0]
    assert "2-DoF" in info and "**purpose**: test" in info and "RMSE all (rad)" in info
    assert rrd.blueprints == 1
    assert {("3D", "world"), ("2D", "tip_angle"), ("TimeSeries", "plots/tracking/b")} <= rrd.views
    assert ("TimeSeries", "plots/hysteresis/a") in rrd.views


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_logged_link_poses_are_forward_kinematics_of_the_logged_qpos(loop, recorded):
    model, _, _, history = loop
    _, _, rrd = recorded
    data = mujoco.MjData(model)
    tip = model.site(names.TIP_SITE).id
    xpos = np.empty((N, model.nbody, 3))
    xquat = np.empty((N, model.nbody, 4))
    tip_pos = np.empty((N, 3))
    for k in range(N):
        data.qpos[:] = history.qpos[k]
        mujoco.mj_kinematics(model, data)
        xpos[k], xquat[k], tip_pos[k] = data.xpos, data.xquat, data.site_xpos[tip]
    for i in range(1, N_LINKS + 1):
        entity = f"/world/links/link_{i}"
        body = model.body(f"link_{i}").id
        pos = _values(rrd, entity, "Transform3D:translation")
        q_xyzw = _values(rrd, entity, "Transform3D:quaternion")
        np.testing.assert_allclose(pos, xpos[:, body], rtol=0, atol=1e-7, err_msg=entity)
        # Rerun stores (x, y, z, w) as float32; q and -q are one rotation.
        dots = np.abs(np.sum(_unit(q_xyzw[:, [3, 0, 1, 2]]) * xquat[:, body], axis=-1))
        assert np.all(dots > 1 - 1e-6), entity
    np.testing.assert_allclose(
        _values(rrd, "/world/tip", "Transform3D:translation"), tip_pos, rtol=0, atol=1e-7
    )
    trace = np.asarray(rrd.static["/world/tip_trace"]["LineStrips3D:strips"][0])
    np.testing.assert_allclose(trace, tip_pos, rtol=0, atol=1e-7)


def test_the_rod_bends_out_of_the_axis_a_plane_around_the_circle(loop, recorded):
    """Axis a's plane is the vertical x-z plane (y = 0), where the planar twin stays; bending
    about b (the hinge axis -z) moves the tip along -y for theta_b > 0. Around the circle the
    recorded tip goes to both sides of that plane, as far as a constant-curvature arc of the
    reached |theta_b| puts it: L (1 - cos theta) / theta ~ L theta / 2 (15 mm at 0.3 rad)."""
    _, _, _, history = loop
    _, _, rrd = recorded
    tip = _values(rrd, "/world/tip", "Transform3D:translation")  # m, (N, 3)
    theta_b = history.x1_true[:, 1]
    assert np.ptp(theta_b) > RADIUS  # the reference did swing the bending plane through b
    y = tip[:, 1] - tip[0, 1]
    length = P.geometry.length
    assert y.max() > 0.2 * length * RADIUS and y.min() < -0.2 * length * RADIUS
    assert np.corrcoef(y, -theta_b)[0, 1] > 0.99  # the sign and phase of the b bending
    # ...and every link leaves the plane with it, one segment apart from the next in 3D
    origins = np.stack(
        [
            _values(rrd, f"/world/links/link_{i}", "Transform3D:translation")
            for i in range(1, N_LINKS + 1)
        ],
        axis=1,
    )  # (N, links, 3)
    assert np.max(np.abs(origins[:, -1, 1])) > 0.1 * length * RADIUS
    gaps = np.linalg.norm(np.diff(origins, axis=1), axis=-1)
    np.testing.assert_allclose(gaps, P.segment_length, rtol=1e-5)


def test_the_tip_angle_view_holds_the_reference_and_the_measured_tip_path(recorded):
    _, result, rrd = recorded
    f32 = np.float32  # rerun's 2D positions are float32: the run's values rounded once
    x1, r1 = result.x1, result.r1
    np.testing.assert_array_equal(
        _values(rrd, "/tip_angle/tip", "Points2D:positions"), x1.astype(f32)
    )
    np.testing.assert_array_equal(
        _values(rrd, "/tip_angle/target", "Points2D:positions"), r1.astype(f32)
    )
    trace = np.asarray(rrd.static["/tip_angle/tip_trace"]["LineStrips2D:strips"][0])
    np.testing.assert_array_equal(trace, x1.astype(f32))
    path = np.asarray(rrd.static["/tip_angle/reference"]["LineStrips2D:strips"][0])
    np.testing.assert_array_equal(path, r1.astype(f32))
    # the per-axis time series are the same histories in full precision
    for i, ax in enumerate(("a", "b")):
        for name, expected in (("x1", x1), ("r1", r1), ("x1_true", result.x1_true)):
            got = _values(rrd, f"/plots/tracking/{ax}/{name}", "Scalars:scalars")
            np.testing.assert_array_equal(got, expected[:, i], err_msg=f"{ax}/{name}")


def test_per_axis_histories_read_back_equal_the_run(loop, recorded):
    _, plant, _, history = loop
    _, result, rrd = recorded
    for i, ax in enumerate(("a", "b")):
        for entity, expected in (
            (f"/plots/hysteresis/{ax}/z_true", history.z_true[:, i]),
            (f"/plots/hysteresis/{ax}/z_hat/baseline", result.z_hat[:, i]),
            (f"/plots/pressures/command/{ax}", result.tau_applied[:, i] / plant.gamma[i]),
        ):
            np.testing.assert_array_equal(_values(rrd, entity, "Scalars:scalars"), expected)
    for g in range(3):
        got = _values(rrd, f"/plots/pressures/group_{g}", "Scalars:scalars")
        np.testing.assert_array_equal(got, history.pressures[:, g])
    np.testing.assert_array_equal(
        _values(rrd, "/plots/cc_residual", "Scalars:scalars"), history.cc_residual
    )
    assert np.ptp(history.pressures, axis=0).min() > 0  # all three groups took part


def _kwargs(loop, **over) -> dict[str, Any]:
    model, _, result, history = loop
    kw = {
        "model": model,
        "t": result.t,
        "qpos": history.qpos,
        "x1": result.x1,
        "r1": result.r1,
        "z_true": history.z_true,
        "z_hat": {"baseline": result.z_hat},
        "pressures": history.pressures,
        "cc_residual": history.cc_residual,
    }
    return kw | over


def test_the_file_is_written_atomically_and_a_failed_write_keeps_the_old_one(
    loop, recorded, tmp_path, monkeypatch
):
    path, _, _ = recorded
    assert [p.name for p in path.parent.iterdir()] == ["recording.rrd"]  # no temporary left
    target = tmp_path / "recording.rrd"
    write_recording_2d(target, **_kwargs(loop))
    before = target.read_bytes()

    def fail(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("simulated failure while logging")

    # fails after the 3D rod and the time series are in the temporary file
    monkeypatch.setattr(recording, "_log_tip_angle", fail)
    with pytest.raises(RuntimeError, match="simulated failure"):
        write_recording_2d(target, **_kwargs(loop))
    with pytest.raises(RuntimeError, match="simulated failure"):
        write_recording_2d(tmp_path / "new.rrd", **_kwargs(loop))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.rrd"]
    assert target.read_bytes() == before


def test_a_given_mode_is_recorded_with_its_state_changes(loop, tmp_path):
    modes = (np.arange(N) >= 40).astype(int)
    path = write_recording_2d(
        tmp_path / "r.rrd", **_kwargs(loop), mode=modes, mode_names=("low_omega", "high_omega")
    )
    rrd = _read(path)
    k, states = rrd.temporal["/states/mode"]["StateChange:state"]
    assert k.tolist() == [0, 40] and states == ["low_omega", "high_omega"]
    np.testing.assert_array_equal(_values(rrd, "/plots/mode", "Scalars:scalars"), modes)
    assert ("StateTimeline", "states/mode") in rrd.views
    assert not any(e.startswith("/plots/pressures/command") for e in rrd.temporal)  # none given


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"x1": np.zeros(N)}, "x1"),
        ({"r1": np.zeros((N, 3))}, "r1"),
        ({"z_hat": {"baseline": np.zeros((N - 1, 2))}}, "z_hat"),
        ({"command": np.zeros(N)}, "command"),
        ({"pressures": np.zeros((N, 2))}, "pressures"),
        ({"qpos": np.zeros((N, N_LINKS))}, "qpos"),  # a planar qpos on the dof = 2 model
        ({"model": Twin(P, seed=0).model}, "qpos"),  # the planar model under the 2-DoF qpos
    ],
)
def test_bad_2d_input_is_refused_by_name(loop, tmp_path, override, message):
    with pytest.raises(ValueError, match=message):
        write_recording_2d(tmp_path / "r.rrd", **_kwargs(loop, **override))
    assert list(tmp_path.iterdir()) == []
