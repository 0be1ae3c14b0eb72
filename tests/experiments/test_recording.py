"""Rerun recordings: every entity read back with its rows, the 3D chain's geometry, atomicity."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from srm.experiments import files
from srm.experiments.recording import save_recording, write_recording
from srm.twin.params import load_params
from srm.twin.twin import Twin

N_SAMPLES = 100  # 4 s of twin data at 25 Hz
F_PEAKS = (0.05, 0.15)  # Hz, the synthetic spectrogram's peak in the first / second half
F_MAX = 0.4  # Hz, the recording's crop of the spectrogram


@pytest.fixture(scope="module")
def run():
    """The twin driven open loop by a 0.5 Hz sine command: truth at every sample k."""
    twin = Twin(seed=0)
    m = twin.reset()
    rows = []
    for k in range(N_SAMPLES):
        a = 1.5 * np.sin(2 * np.pi * 0.5 * k * twin.period)
        tr = twin.truth()
        rows.append((tr.t, m.x1, tr.x1, tr.z_true, tr.qpos, tr.pressures, tr.cc_residual, a))
        m = twin.step(a)
    t, x1, x1_true, z, qpos, p, cc, a = (np.array(c) for c in zip(*rows, strict=True))
    half = N_SAMPLES // 2
    freqs = np.arange(0.0, 2.0, 0.0025)  # Hz, beyond the recording's 1 Hz crop
    peak = np.where(np.arange(N_SAMPLES) < half, F_PEAKS[0], F_PEAKS[1])
    power = np.exp(-(((freqs[:, None] - peak[None, :]) / 0.02) ** 2))  # (F, K)
    return {
        "model": twin.model,
        "ds": twin.params.segment_length,
        "t": t,
        "qpos": qpos,
        "x1": x1,
        "r1": 0.5 * np.sin(2 * np.pi * 0.5 * t),
        "x1_true": x1_true,
        "z_true": z,
        "z_hat": {"low_omega": 0.8 * z, "high_omega": 1.1 * z},
        "pressures": p,
        "mode": np.where(np.arange(N_SAMPLES) < half, "low_omega", "high_omega"),
        "cc_residual": cc,
        "command": a,
        "spectrogram": (freqs, t, power),
    }


def _kwargs(run, **over):
    keys = ("model", "t", "qpos", "x1", "r1", "z_true", "z_hat", "pressures", "mode")
    kw = {k: run[k] for k in (*keys, "cc_residual", "spectrogram")}
    kw.update(over)
    return kw


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    out = write_recording(
        path,
        **_kwargs(run),
        command=run["command"],
        x1_true=run["x1_true"],
        spectrogram_f_max=F_MAX,
    )
    assert out == path
    return path


def _rows(path: Path) -> tuple[Counter, Counter]:
    temporal, static = Counter(), Counter()
    for ch in RrdReader(path).stream().to_chunks():
        (static if ch.is_static else temporal)[ch.entity_path] += ch.num_rows
    return temporal, static


def _column(path: Path, entity: str, component: str) -> tuple[np.ndarray, list]:
    """(sample indices, values) of one component over time, sorted by sample."""
    samples, values = [], []
    for ch in RrdReader(path).stream().to_chunks():
        if ch.entity_path != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        if component not in rb.schema.names:
            continue
        samples += rb.column("sample").to_pylist()
        values += [v[0] for v in rb.column(component).to_pylist()]
    order = np.argsort(samples, kind="stable")
    return np.asarray(samples)[order], [values[i] for i in order]


def _static(path: Path, entity: str, component: str):
    for ch in RrdReader(path).stream().to_chunks():
        rb = ch.to_record_batch()
        if ch.entity_path == entity and ch.is_static and component in rb.schema.names:
            return rb.column(component).to_pylist()[-1][0]
    raise KeyError(f"{entity}:{component} not found")


def test_every_entity_is_present_with_one_row_per_sample(run, rrd):
    temporal, static = _rows(rrd)
    n = N_SAMPLES
    n_links = run["qpos"].shape[1]
    per_sample = [f"/world/links/link_{i}" for i in range(1, n_links + 1)]
    per_sample += ["/world/tip", "/plots/tracking/x1", "/plots/tracking/r1"]
    per_sample += ["/plots/tracking/x1_true", "/plots/hysteresis/z_true"]
    per_sample += ["/plots/hysteresis/z_hat/low_omega", "/plots/hysteresis/z_hat/high_omega"]
    per_sample += [f"/plots/pressures/group_{g}" for g in range(3)] + ["/plots/pressures/command"]
    per_sample += ["/plots/mode", "/plots/cc_residual", "/spectrogram/dominant_hz"]
    for entity in per_sample:
        assert temporal[entity] == n, entity
    assert temporal["/states/mode"] == 2  # one state change per mode run
    assert set(temporal) == {*per_sample, "/states/mode"}
    shapes = [f"/world/links/link_{i}/link_{i}_geom" for i in range(1, n_links + 1)]
    shapes += ["/world/base", "/world/base/clamp", "/world/base/root_half", "/world/tip"]
    shapes += ["/world/tip_trace", "/spectrogram/power", "/info", "/world"]
    for entity in shapes:
        assert static[entity] >= 1, entity
    assert len(RrdReader(rrd).blueprints()) == 1


def test_both_time_lines_carry_the_sample_index_and_simulated_time(run, rrd):
    for ch in RrdReader(rrd).stream().to_chunks():
        if ch.is_static:
            continue
        assert set(ch.timeline_names) == {"sample", "time"}, ch.entity_path
        rb = ch.to_record_batch()
        k = np.asarray(rb.column("sample").to_pylist())
        t_ns = rb.column("time").cast(pa.int64()).to_numpy()
        assert np.allclose(t_ns * 1e-9, run["t"][k], atol=1e-9), ch.entity_path


def test_series_read_back_equal_the_inputs(run, rrd):
    for entity, expected in [
        ("/plots/tracking/x1", run["x1"]),
        ("/plots/hysteresis/z_true", run["z_true"]),
        ("/plots/hysteresis/z_hat/high_omega", run["z_hat"]["high_omega"]),
        ("/plots/pressures/group_1", run["pressures"][:, 1]),
        ("/plots/cc_residual", run["cc_residual"]),
    ]:
        k, values = _column(rrd, entity, "Scalars:scalars")
        assert np.array_equal(k, np.arange(N_SAMPLES))
        assert np.allclose(values, expected, rtol=0, atol=1e-12), entity
    k, states = _column(rrd, "/states/mode", "StateChange:state")
    assert k.tolist() == [0, N_SAMPLES // 2] and states == ["low_omega", "high_omega"]


def _rotate_x_axis(q_xyzw: np.ndarray) -> np.ndarray:
    """The image of the frame's x axis under rotation q (x, y, z, w)."""
    x, y, z, w = q_xyzw.T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)


def test_tip_frame_turns_by_the_tip_angle_and_links_keep_their_length(run, rrd):
    # The planar chain's tip angle is the sum of its hinge angles (the CC reduction's x1); the
    # recorded tip frame must show it, and consecutive link origins stay one segment apart.
    _, q = _column(rrd, "/world/tip", "Transform3D:quaternion")
    axis = _rotate_x_axis(np.asarray(q, dtype=float))
    angle = np.arctan2(axis[:, 2], axis[:, 0])  # positive lifts the tip (+z)
    assert np.max(np.abs(angle - run["x1_true"])) < 1e-5
    assert np.ptp(run["x1_true"]) > 0.2  # the run did bend the rod
    origins = np.stack(
        [
            np.asarray(_column(rrd, f"/world/links/link_{i}", "Transform3D:translation")[1])
            for i in range(1, run["qpos"].shape[1] + 1)
        ],
        axis=1,
    )  # (T, N, 3)
    gaps = np.linalg.norm(np.diff(origins, axis=1), axis=-1)
    assert np.allclose(gaps, run["ds"], rtol=1e-5)


def test_spectrogram_is_cropped_and_its_dominant_frequency_follows_the_peak(run, rrd):
    freqs = run["spectrogram"][0]
    tensor = _static(rrd, "/spectrogram/power", "Tensor:data")
    kept = freqs[freqs <= F_MAX]
    assert tensor["shape"] == [kept.size, N_SAMPLES]
    assert tensor["names"] == ["frequency", "time"]
    db = np.asarray(tensor["buffer"]).reshape(tensor["shape"])
    assert db.max() == pytest.approx(0.0) and db.min() >= -60.0
    half = N_SAMPLES // 2
    assert np.allclose(kept[np.argmax(db, axis=0)], np.repeat(F_PEAKS, half))  # row i = freqs[i]
    _, dominant = _column(rrd, "/spectrogram/dominant_hz", "Scalars:scalars")
    assert np.allclose(dominant[:half], F_PEAKS[0]) and np.allclose(dominant[half:], F_PEAKS[1])


def test_long_spectrograms_are_decimated_in_time(run, tmp_path):
    path = write_recording(tmp_path / "r.rrd", **_kwargs(run), spectrogram_max_columns=7)
    tensor = _static(path, "/spectrogram/power", "Tensor:data")
    assert tensor["shape"][1] <= 7
    assert _rows(path)[0]["/spectrogram/dominant_hz"] == tensor["shape"][1]


def test_integer_modes_are_labelled_and_a_missing_spectrogram_is_left_out(run, tmp_path):
    modes = (np.arange(N_SAMPLES) >= 30).astype(int)
    path = write_recording(
        tmp_path / "r.rrd",
        **_kwargs(run, mode=modes, spectrogram=None, z_hat={}),
        mode_names=("low_omega", "high_omega"),
    )
    temporal, static = _rows(path)
    assert "/spectrogram/power" not in static and "/spectrogram/dominant_hz" not in temporal
    assert not any(e.startswith("/plots/hysteresis/z_hat") for e in temporal)
    k, states = _column(path, "/states/mode", "StateChange:state")
    assert k.tolist() == [0, 30] and states == ["low_omega", "high_omega"]
    _, codes = _column(path, "/plots/mode", "Scalars:scalars")
    assert np.array_equal(codes, modes)


def test_failed_write_leaves_no_partial_file_and_keeps_the_old_one(run, tmp_path):
    path = tmp_path / "recording.rrd"
    write_recording(path, **_kwargs(run))
    before = path.read_bytes()

    def log_then_fail(rec: rr.RecordingStream) -> None:
        rec.send_columns(
            "plots/x",
            indexes=[rr.TimeColumn("sample", sequence=np.arange(10))],
            columns=rr.Scalars.columns(scalars=np.arange(10.0)),
        )
        raise RuntimeError("simulated failure while writing")

    with pytest.raises(RuntimeError, match="simulated failure"):
        save_recording(path, log_then_fail)
    with pytest.raises(RuntimeError):
        save_recording(tmp_path / "new.rrd", log_then_fail)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.rrd"]
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"pressures": np.zeros((N_SAMPLES, 2))}, "pressures"),
        ({"x1": np.zeros(N_SAMPLES - 1)}, "x1"),
        ({"qpos": np.zeros((N_SAMPLES, 3))}, "qpos"),
        ({"mode": np.zeros(N_SAMPLES, dtype=float)}, "mode"),
        ({"spectrogram": (np.arange(5.0), np.arange(3.0), np.ones((3, 5)))}, "power"),
    ],
)
def test_bad_input_is_refused_by_name(run, tmp_path, override, message):
    with pytest.raises(ValueError, match=message):
        write_recording(tmp_path / "r.rrd", **_kwargs(run, **override))
    assert list(tmp_path.iterdir()) == []


# --- srm record and record_run on the twin under closed-loop control ---------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """``srm identify --quick``, then ``srm record --quick``, into a fresh DIR (about 5 s)."""
    from srm.experiments.cli import main

    out = tmp_path_factory.mktemp("record")
    assert main(["identify", "--out", str(out), "--quick", "--seed", "3", "--no-progress"]) == 0
    assert main(["record", "--out", str(out), "--quick", "--seed", "3"]) == 0
    return out


def test_srm_record_writes_a_recording_of_the_whole_reference(recorded):
    from srm.experiments.record import record_reference

    n = record_reference(quick=True).n
    path = recorded / "recording.rrd"
    temporal, static = _rows(path)
    for entity in ("/world/links/link_1", "/world/tip", "/plots/tracking/x1", "/plots/mode"):
        assert temporal[entity] == n, entity
    assert temporal["/plots/hysteresis/z_hat/baseline"] == n
    assert temporal["/states/mode"] == 1  # the baseline has one mode throughout
    assert static["/spectrogram/power"] == 1
    assert (recorded / "identification.json").exists()
    assert sorted(p.name for p in recorded.iterdir() if p.name.startswith(".")) == []


def test_srm_record_refuses_a_scheme_without_its_estimators(tmp_path, capsys):
    from srm.experiments.cli import main

    assert main(["record", "--out", str(tmp_path), "--quick", "--scheme", "multi_modal"]) == 2
    assert "estimators/low_omega.pt" in capsys.readouterr().err
    assert not (tmp_path / "recording.rrd").exists()


def test_record_run_of_a_multi_modal_loop_shows_the_classifier_switch(recorded, tmp_path):
    from srm.control.classifier import WINDOW
    from srm.control.controller import make_controller
    from srm.control.estimators import ZeroEstimator
    from srm.control.loop import run_closed_loop
    from srm.experiments.record import RecordingPlant, record_reference, record_run

    twin = Twin(seed=3)
    plant = RecordingPlant(twin)
    ref = record_reference(quick=True)
    est = {"low_omega": ZeroEstimator(), "high_omega": ZeroEstimator()}
    controller = make_controller(
        "multi_modal",
        files.load_identification(recorded, load_params())[0],
        estimators=est,
        reference=ref,
    )
    result = run_closed_loop(plant, controller, ref)
    history = plant.history()
    # The plant's truth log is the loop's own truth, sample for sample.
    assert np.array_equal(history.x1_true, result.x1_true)
    assert np.array_equal(history.z_true, result.z_true)
    path = record_run(
        tmp_path / "r.rrd",
        model=twin.model,
        result=result,
        history=history,
        gamma=plant.gamma,
        reference=ref,
    )
    k, states = _column(path, "/states/mode", "StateChange:state")
    assert states[0] == "low_omega" and states[-1] == "high_omega"
    boundary = ref.segment("sine").start
    switch = k[states.index("high_omega")]
    assert abs(switch - boundary) <= WINDOW // 2  # within the classifier's half window
    _, command = _column(path, "/plots/pressures/command", "Scalars:scalars")
    assert np.allclose(command, result.tau_applied / plant.gamma)
    assert np.max(np.abs(command)) <= twin.params.pneumatics.command_limit + 1e-12


# --- srm record's rerun script options (rr.script_add_args) ------------------------------------
def test_record_takes_reruns_standard_script_options(tmp_path):
    from srm.experiments.cli import build_parser

    parser = build_parser(only="record")
    args = parser.parse_args(["record", "--out", str(tmp_path)])
    for option in ("save", "connect", "serve", "url", "stdout", "headless", "spawn"):
        assert hasattr(args, option), option
    assert args.save is None and not (args.serve or args.connect or args.stdout)
    argv = ["record", "--out", str(tmp_path), "--save", "x.rrd", "--serve", "--url", "u"]
    args = parser.parse_args(argv)
    assert (args.save, args.serve, args.url) == ("x.rrd", True, "u")
    assert parser.parse_args(["record", "--out", str(tmp_path), "--serve-web"]).serve
    assert parser.parse_args(["record", "--out", str(tmp_path), "--stdout"]).stdout


def test_record_save_writes_that_path_and_stdout_streams_the_same_recording(
    recorded, tmp_path, capfdbinary
):
    from srm.experiments.cli import main
    from srm.experiments.record import record_reference

    n = record_reference(quick=True).n
    default = recorded / "recording.rrd"
    before = default.stat().st_mtime_ns
    saved = tmp_path / "x.rrd"
    argv = ["record", "--out", str(recorded), "--quick", "--seed", "3", "--save", str(saved)]
    assert main([*argv, "--stdout"]) == 0
    out = capfdbinary.readouterr()
    assert default.stat().st_mtime_ns == before  # --save X writes X, not DIR/recording.rrd
    assert b"open it with" in out.err and b"open it with" not in out.out  # prints: to stderr
    streamed = tmp_path / "stdout.rrd"
    streamed.write_bytes(out.out)
    for path in (saved, streamed):
        temporal, _ = _rows(path)
        assert temporal["/plots/tracking/x1"] == n, path
        assert len(RrdReader(path).blueprints()) == 1, path
