"""``srm record``: a rerun recording of the twin under closed-loop control -> DIR/recording.rrd.

The twin tracks a short combined reference (a step segment, then a sine segment, paper Fig. 6)
under one of the paper's schemes (eq. 6-7 with hat z from none, one LSTM or the multi-modal switch),
with the identified plant model from DIR/identification.json (``srm identify``; refused, as by
``srm track``, when missing or made from other parameters or another profile). The loop sees
only measurements; the twin's truth (joint angles, pressures, z_true, the CC residual) is read
beside it for the recording alone.

``record_run`` turns any closed-loop run on the twin into a recording; ``srm reproduce`` uses it.
``record_run_2d`` runs the 2-D loop on a fresh 2-DoF twin (``Twin2D``, through ``RecordingPlant2D``)
and records it (``write_recording_2d``).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
from srm.control.baseline import BaselineGains
from srm.control.classifier import MODE_NAMES, WINDOW, stft_dominant_frequency
from srm.control.controller import SCHEMES, TrackingController2D, make_controller
from srm.control.estimators import Estimator
from srm.control.loop import (
    ClosedLoopResult,
    ClosedLoopResult2D,
    run_closed_loop,
    run_closed_loop_2d,
)
from srm.control.plants import TwinPlant, TwinPlant2D
from srm.control.references import CombinedConfig, Reference, Reference2D, combined_reference
from srm.experiments import files
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.files import BANDS
from srm.experiments.progress import header, snapshot, summary
from srm.experiments.recording import APPLICATION_ID, write_recording, write_recording_2d
from srm.sysid.plant import PlantModel
from srm.twin.params import SRMParams
from tqdm import tqdm

# A short combined reference: steps held 10 s (the paper's 8 s STFT window calls shorter dwells
# high-omega), then whole sine periods at 1/7 and 1/6 Hz (eq. 4's high band): 56 s (33 s quick).
RECORD_REFERENCE = CombinedConfig(step_levels=(0.4, -0.3, 0.0), dwell=10.0, sine_periods=2)
QUICK_REFERENCE = CombinedConfig(step_levels=(0.4, 0.0), dwell=10.0, sine_periods=1)


def record_reference(*, quick: bool = False, rate: float = 25.0) -> Reference:
    """The short combined reference of ``srm record`` (a "step" then a "sine" segment)."""
    return combined_reference(QUICK_REFERENCE if quick else RECORD_REFERENCE, rate=rate)


@dataclass(frozen=True)
class TwinHistory:
    """The twin's truth at every control sample of a run (evaluation and recordings only).

    Per-axis quantities are (T,) for the planar twin and (T, 2) (axes a, b) for the 2-DoF one."""

    t: np.ndarray  # s, (T,)
    qpos: np.ndarray  # rad, (T, nq) hinge angles
    x1_true: np.ndarray  # rad, (T,) or (T, 2)
    z_true: np.ndarray  # N m, (T,) or (T, 2) eq. 1b
    pressures: np.ndarray  # bar, (T, 3) group pressures after the regulator lag
    cc_residual: np.ndarray  # rad, (T,)

    @classmethod
    def from_truths(cls, truths: Sequence[Any]) -> TwinHistory:
        """Stack ``twin.Truth`` (or ``Truth2D``) records (one per sample, in order)."""
        if not truths:
            raise ValueError("TwinHistory needs at least one Truth, got none")
        return cls(
            t=np.array([tr.t for tr in truths], dtype=float),
            qpos=np.array([tr.qpos for tr in truths], dtype=float),
            x1_true=np.array([tr.x1 for tr in truths], dtype=float),
            z_true=np.array([tr.z_true for tr in truths], dtype=float),
            pressures=np.array([tr.pressures for tr in truths], dtype=float),
            cc_residual=np.array([tr.cc_residual for tr in truths], dtype=float),
        )


class _TruthLog:
    """Keeps the twin's full Truth of every sample the loop reads truth at (a mixin before a
    ``TwinPlant`` or ``TwinPlant2D``).

    The loops read ``plant.truth()`` once per sample k, before stepping; the Truth is keyed by
    the twin's sample index, so extra reads of the same sample change nothing.
    """

    twin: Any

    def reset(self) -> Any:
        self._truths: dict[int, Any] = {}
        return super().reset()  # type: ignore[misc]

    def truth(self) -> tuple[Any, Any]:
        tr = self.twin.truth()
        self._truths[int(self.twin.sample_index)] = tr
        return tr.x1, tr.z_true

    def history(self) -> TwinHistory:
        """The recorded truths in sample order; they must cover samples 0..T-1 without a gap."""
        keys = sorted(self._truths)
        if keys != list(range(len(keys))):
            raise ValueError(f"truth was not read at every sample 0..{len(keys) - 1}")
        return TwinHistory.from_truths([self._truths[k] for k in keys])


class RecordingPlant(_TruthLog, TwinPlant):
    """``TwinPlant`` that keeps the twin's full Truth of every sample the loop reads truth at
    (``history()``: qpos, pressures, z_true, ... per sample)."""


class RecordingPlant2D(_TruthLog, TwinPlant2D):
    """``TwinPlant2D`` that keeps the 2-DoF twin's full Truth2D of every sample the loop reads
    truth at (``history()``: qpos, pressures, z_true (T, 2), ... per sample)."""


def reference_spectrogram(
    reference: Reference, *, n: int | None = None, f_max: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(freqs (F,), times (K,), power (F, K)) of r1 by the classifier's STFT (paper IV.B, Fig. 3).

    None if the reference is shorter than the classifier's window; ``n`` keeps the first n samples.
    """
    if reference.n < WINDOW:
        return None
    stft = stft_dominant_frequency(reference.r1, rate=reference.rate, f_max=f_max)
    n = reference.n if n is None else int(n)
    return stft.freqs, stft.t[:n], (stft.magnitude[:n] ** 2).T


def mode_labels(result: ClosedLoopResult | ClosedLoopResult2D) -> list[str]:
    """Per-sample mode names: the classifier's for multi-modal runs, else the scheme's name."""
    return [MODE_NAMES[m] if m >= 0 else result.scheme for m in result.mode.tolist()]


def record_run(
    path: str | Path,
    *,
    model: mujoco.MjModel,
    result: ClosedLoopResult,
    history: TwinHistory,
    gamma: float,
    reference: Reference | None = None,
    z_hat: Mapping[str, np.ndarray] | None = None,
    spawn: bool = False,
    live: Callable[[Any], rr.RecordingStream] | None = None,
    info: Mapping[str, Any] | None = None,
) -> Path:
    """Write the recording of one closed-loop run on the twin (eq. 6-7 tracking, paper Figs. 3-6).

    ``history`` is the twin's truth at the run's samples (``RecordingPlant.history()``), ``gamma``
    (N m/bar) turns the applied moment into the command A, ``reference`` adds its spectrogram, and
    ``z_hat`` (name -> (T,) N m) replaces the run's own hat z, named after its scheme; ``spawn``
    and ``live`` are ``write_recording``'s (open a viewer on the file; a further live stream).
    """
    n = result.t.size
    if history.t.shape != (n,) or not np.allclose(history.t, result.t, atol=1e-9):
        raise ValueError(
            f"history must hold the run's {n} samples at its times, got {history.t.size} samples"
        )
    if not gamma > 0:
        raise ValueError(f"gamma must be > 0 N m/bar, got {gamma!r}")
    z = dict(z_hat) if z_hat is not None else {result.scheme: result.z_hat}
    rmse = {seg.name: result.rmse(seg.name) for seg in result.segments if seg.start < n}
    notes = {
        "scheme": result.scheme,
        "diverged": result.diverged,
        **{f"RMSE {k} (rad)": f"{v:.4g}" for k, v in rmse.items()},
        **dict(info or {}),
    }
    return write_recording(
        path,
        model=model,
        t=result.t,
        qpos=history.qpos,
        x1=result.x1,
        r1=result.r1,
        z_true=history.z_true,
        z_hat=z,
        pressures=history.pressures,
        mode=np.array(mode_labels(result)),
        cc_residual=history.cc_residual,
        spectrogram=None if reference is None else reference_spectrogram(reference, n=n),
        command=result.tau_applied / gamma,
        x1_true=history.x1_true,
        info=notes,
        spawn=spawn,
        live=live,
    )


def _rmse_note(result: ClosedLoopResult2D, segment: str) -> str:
    """The tip-angle distance's RMSE (sensor x1 against the command) and each axis', as text."""
    a, b = result.rmse_axes(segment)
    return f"{result.rmse(segment):.4g} (a {a:.4g}, b {b:.4g})"


def record_run_2d(
    path: str | Path,
    params: SRMParams,
    controller: TrackingController2D,
    reference: Reference2D,
    *,
    seed: int,
    approximate_2d: bool = True,
    info: Mapping[str, Any] | None = None,
    command_limit: float | None = None,
    spawn: bool = False,
    live: Callable[[Any], rr.RecordingStream] | None = None,
) -> ClosedLoopResult2D:
    """Run ``controller`` along ``reference`` on a fresh ``Twin2D(params, seed, approximate_2d)``
    (``run_closed_loop_2d`` through a ``RecordingPlant2D``) and write its recording to ``path``
    (``write_recording_2d``: the rod in 3D, the tip-angle plane, per-axis histories).

    ``command_limit`` (bar) is ``TwinPlant2D``'s; ``info`` is added to the recording's note;
    ``spawn`` and ``live`` are ``write_recording``'s. Returns the run's result.
    """
    from srm.twin.twin import Twin2D  # the twin's build is only needed here, as in ``run``

    twin = Twin2D(params, seed=seed, approximate_2d=approximate_2d)
    plant = RecordingPlant2D(twin, command_limit=command_limit)
    result = run_closed_loop_2d(plant, controller, reference)
    history = plant.history()
    n = result.t.size
    names = dict.fromkeys(seg.name for seg in result.segments if seg.start < n)
    notes = {
        "scheme": result.scheme,
        "reference": reference.name or "(unnamed)",
        "seed": seed,
        "approximate_2d": approximate_2d,
        "diverged": result.diverged,
        **{f"RMSE {k} (rad)": _rmse_note(result, k) for k in ("all", *names)},
        **dict(info or {}),
    }
    modes = result.mode
    write_recording_2d(
        path,
        model=twin.model,
        t=result.t,
        qpos=history.qpos,
        x1=result.x1,
        r1=result.r1,
        z_true=history.z_true,
        z_hat={result.scheme: result.z_hat},
        pressures=history.pressures,
        cc_residual=history.cc_residual,
        # a multi-modal estimator's active mode (>= 0) where one ran, else none to show
        mode=np.array(mode_labels(result)) if np.any(modes >= 0) else None,
        command=result.tau_applied / plant.gamma,
        x1_true=history.x1_true,
        info=notes,
        spawn=spawn,
        live=live,
    )
    return result


# --- srm record ---------------------------------------------------------------------------------
def plant_model(out_dir: Path, params: SRMParams, *, quick: bool) -> PlantModel:
    """The identified hat M, C, D, R of DIR/identification.json, refused (like ``srm track``)
    when missing (run ``srm identify --out DIR`` first) or made from other parameters or with
    another profile."""
    plant, _ = files.load_identification(out_dir, params, quick=quick)
    return plant


def estimators_for(
    out_dir: Path, scheme: str, params: SRMParams, *, quick: bool | None = None
) -> dict[str, Estimator]:
    """The LSTM estimators a scheme needs, from DIR/estimators/<name>.pt (``srm train``), refused
    when trained from other parameters or, given ``quick``, with another profile."""
    needed = {"baseline": (), "multi_modal": BANDS}.get(scheme, (scheme,))
    return files.load_estimators(out_dir, params, bands=needed, quick=quick)


LIVE_OPTIONS = ("connect", "serve", "stdout")  # rerun's script options that stream live
WEB_VIEWER_URL = "http://localhost:9090"  # rr.serve_web_viewer's default port


def configure(parser: argparse.ArgumentParser) -> None:
    """srm record's options: the common ones, the scheme, and rerun's standard script options.

    ``rr.script_add_args`` gives ``--save PATH``, ``--connect [--url URL]``, ``--serve``,
    ``--stdout`` and ``--headless``. The .rrd file is written in every mode (atomically, to
    ``--save PATH`` or DIR/recording.rrd); ``--connect``/``--serve``/``--stdout`` also stream the
    same data and blueprint through ``rr.script_setup``; ``--serve`` (alias ``--serve-web``) keeps
    the browser viewer up until Ctrl-C. ``--spawn`` opens the native viewer on the file.
    """
    add_common(parser)
    parser.add_argument(
        "--scheme", choices=SCHEMES, default="baseline", help="controller (default baseline)"
    )
    parser.add_argument(
        "--k-i", type=float, default=4.0, help="integral gain k_I of eq. 7a (paper: 4 or 10)"
    )
    group = parser.add_argument_group(
        "rerun script options",
        f"the .rrd is written in every mode (to --save PATH, default DIR/{files.RECORDING}); "
        "--connect, --serve and --stdout also stream it live",
    )
    rr.script_add_args(group)  # type: ignore[arg-type]  # an argument group takes add_argument
    group.add_argument(
        "--serve-web",
        dest="serve",
        action="store_true",
        help=f"the same as --serve: a web viewer at {WEB_VIEWER_URL} (no GPU needed), until Ctrl-C",
    )
    group.add_argument(
        "--spawn", action="store_true", help="open the native rerun viewer on the written file"
    )


def live_stream(args: argparse.Namespace) -> Callable[[Any], rr.RecordingStream] | None:
    """``rr.script_setup`` for --connect/--serve/--stdout (called with the blueprint), else None."""
    if not any(getattr(args, k, False) for k in LIVE_OPTIONS):
        return None

    def setup(blueprint: Any) -> rr.RecordingStream:
        return rr.script_setup(args, APPLICATION_ID, default_blueprint=blueprint)

    return setup


def _rerun_script(
    job: Callable[[argparse.Namespace], int],
) -> Callable[[argparse.Namespace], int]:
    """Around ``run``: with --stdout, Python's prints go to stderr (stdout carries the .rrd
    stream); after the job, ``rr.script_teardown`` (--serve: serve until Ctrl-C), then the live
    stream is closed."""

    @functools.wraps(job)
    def wrapper(args: argparse.Namespace) -> int:
        to_stderr = getattr(args, "stdout", False)
        with contextlib.redirect_stdout(sys.stderr) if to_stderr else contextlib.nullcontext():
            status = job(args)
            if status == 0 and getattr(args, "serve", False):
                print(f"serving the web viewer at {WEB_VIEWER_URL}; Ctrl-C stops it")
            if status == 0:
                rr.script_teardown(args)
            if any(getattr(args, k, False) for k in LIVE_OPTIONS):
                rr.disconnect()  # closes the live stream (--stdout: its footer) within the job
        return status

    return wrapper


@_rerun_script
def run(args: argparse.Namespace) -> int:
    from srm.twin.twin import Twin

    t0 = time.perf_counter()
    params = load_common_params(args)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = snapshot(out_dir)
    # First: a missing or mismatched estimator fails at once; then the plant model (srm identify).
    estimators = estimators_for(out_dir, args.scheme, params, quick=args.quick)
    model = plant_model(out_dir, params, quick=args.quick)
    twin = Twin(params=params, seed=args.seed)
    plant = _ProgressPlant(twin)
    reference = record_reference(quick=args.quick, rate=plant.rate)
    controller = make_controller(
        args.scheme,
        model,
        gains=BaselineGains(k_I=args.k_i),
        rate=plant.rate,
        estimators=estimators,
        reference=reference,
    )
    header(
        f"record: {args.scheme}, k_I = {args.k_i:g}, on a {reference.n / plant.rate:g} s "
        "combined reference (paper Fig. 6)"
    )
    with tqdm(total=reference.n, desc="record", unit="sample", mininterval=0.5) as plant.bar:
        result = run_closed_loop(plant, controller, reference)
    header("record: writing the recording")
    path = record_run(
        Path(args.save) if args.save else out_dir / files.RECORDING,
        model=twin.model,
        result=result,
        history=plant.history(),
        gamma=plant.gamma,
        reference=reference,
        spawn=args.spawn,
        live=live_stream(args),
        info={"k_I": args.k_i, "seed": args.seed, "params_digest": params.digest()},
    )
    names = dict.fromkeys(s.name for s in reference.segments)
    rmse = ", ".join(f"{name} {result.rmse(name):.4f}" for name in names)
    status = " (diverged: stopped early)" if result.diverged else ""
    summary(
        "record",
        out_dir,
        before,
        elapsed=time.perf_counter() - t0,
        extra_files=[path],
        headlines=[
            f"{args.scheme}, k_I = {args.k_i:g}: RMSE of the sensor x1 against the command "
            f"(rad): {rmse}{status}",
            f"{path}: {path.stat().st_size / 1e6:.2f} MB; open it with: rerun {path}",
        ],
    )
    return 0


class _ProgressPlant(RecordingPlant):
    """``RecordingPlant`` that ticks a progress bar once per step (the run is untouched)."""

    bar: Any = None  # a tqdm bar, set for the run

    def step(self, tau: float) -> Any:
        sample = super().step(tau)
        if self.bar is not None:
            self.bar.update(1)
        return sample
