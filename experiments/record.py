"""``srm record``: a rerun recording of the twin under closed-loop control -> DIR/recording.rrd.

The twin tracks a short combined reference (a step segment, then a sine segment, paper Fig. 6)
under one of the paper's schemes (eq. 6-7 with hat z from none, one LSTM or the multi-modal switch),
with the identified plant model from DIR/identification.json (identified here if it is missing or
was made from other parameters). The loop sees only measurements; the twin's truth (joint angles,
pressures, z_true, the CC residual) is read beside it for the recording alone.

``record_run`` turns any closed-loop run on the twin into a recording; ``srm reproduce`` uses it.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from srm.control.baseline import BaselineGains
from srm.control.classifier import MODE_NAMES, WINDOW, stft_dominant_frequency
from srm.control.controller import SCHEMES, make_controller
from srm.control.estimators import Estimator
from srm.control.loop import ClosedLoopResult, run_closed_loop
from srm.control.plants import TwinPlant
from srm.control.references import CombinedConfig, Reference, combined_reference
from srm.experiments import files
from srm.experiments.cli import add_common
from srm.experiments.files import BANDS
from srm.experiments.recording import write_recording
from srm.sysid.plant import PlantModel
from srm.twin.params import SRMParams, load_params

# A short combined reference: steps held 10 s (the paper's 8 s STFT window calls shorter dwells
# high-omega), then whole sine periods at 1/7 and 1/6 Hz (eq. 4's high band): 56 s (33 s quick).
RECORD_REFERENCE = CombinedConfig(step_levels=(0.4, -0.3, 0.0), dwell=10.0, sine_periods=2)
QUICK_REFERENCE = CombinedConfig(step_levels=(0.4, 0.0), dwell=10.0, sine_periods=1)


def record_reference(*, quick: bool = False, rate: float = 25.0) -> Reference:
    """The short combined reference of ``srm record`` (a "step" then a "sine" segment)."""
    return combined_reference(QUICK_REFERENCE if quick else RECORD_REFERENCE, rate=rate)


@dataclass(frozen=True)
class TwinHistory:
    """The twin's truth at every control sample of a run (evaluation and recordings only)."""

    t: np.ndarray  # s, (T,)
    qpos: np.ndarray  # rad, (T, nq) hinge angles
    x1_true: np.ndarray  # rad, (T,)
    z_true: np.ndarray  # N m, (T,) eq. 1b
    pressures: np.ndarray  # bar, (T, 3) group pressures after the regulator lag
    cc_residual: np.ndarray  # rad, (T,)

    @classmethod
    def from_truths(cls, truths: Sequence[Any]) -> TwinHistory:
        """Stack ``twin.Truth`` records (one per sample, in order)."""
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


class RecordingPlant(TwinPlant):
    """``TwinPlant`` that keeps the twin's full Truth of every sample the loop reads truth at.

    ``run_closed_loop`` reads ``plant.truth()`` once per sample k, before stepping; the Truth is
    keyed by the twin's sample index, so extra reads of the same sample change nothing.
    """

    def reset(self):
        self._truths: dict[int, Any] = {}
        return super().reset()

    def truth(self) -> tuple[float, float]:
        tr = self.twin.truth()  # type: ignore[attr-defined]
        self._truths[int(self.twin.sample_index)] = tr  # type: ignore[attr-defined]
        return tr.x1, tr.z_true

    def history(self) -> TwinHistory:
        """The recorded truths in sample order; they must cover samples 0..T-1 without a gap."""
        keys = sorted(self._truths)
        if keys != list(range(len(keys))):
            raise ValueError(f"truth was not read at every sample 0..{len(keys) - 1}")
        return TwinHistory.from_truths([self._truths[k] for k in keys])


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


def mode_labels(result: ClosedLoopResult) -> list[str]:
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
    info: Mapping[str, Any] | None = None,
) -> Path:
    """Write the recording of one closed-loop run on the twin (eq. 6-7 tracking, paper Figs. 3-6).

    ``history`` is the twin's truth at the run's samples (``RecordingPlant.history()``), ``gamma``
    (N m/bar) turns the applied moment into the command A, ``reference`` adds its spectrogram, and
    ``z_hat`` (name -> (T,) N m) replaces the run's own hat z, named after its scheme.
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
    )


# --- srm record ---------------------------------------------------------------------------------
def plant_model(out_dir: Path, params: SRMParams, *, quick: bool, seed: int) -> PlantModel:
    """The identified hat M, C, D, R of DIR/identification.json, identified here first when the
    file is missing or was made from other parameters."""
    if (out_dir / files.IDENTIFICATION).exists():
        try:
            plant, _ = files.load_identification(out_dir, params)
        except ValueError as exc:
            print(f"{exc}; identifying again")
        else:
            print(f"reusing the plant model of {out_dir / files.IDENTIFICATION}")
            return plant
    from srm.experiments.identify import run_identification

    model = run_identification(params, out_dir, quick=quick, seed=seed, progress=False)
    print(f"wrote {out_dir / files.IDENTIFICATION}")
    return model


def estimators_for(out_dir: Path, scheme: str, params: SRMParams) -> dict[str, Estimator]:
    """The LSTM estimators a scheme needs, from DIR/estimators/<name>.pt (``srm train``)."""
    needed = {"baseline": (), "multi_modal": BANDS}.get(scheme, (scheme,))
    return files.load_estimators(out_dir, params, bands=needed)


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument(
        "--scheme", choices=SCHEMES, default="baseline", help="controller (default baseline)"
    )
    parser.add_argument(
        "--k-i", type=float, default=4.0, help="integral gain k_I of eq. 7a (paper: 4 or 10)"
    )
    parser.add_argument(
        "--save",
        default=None,
        metavar="PATH",
        help=f"where to write the .rrd (default DIR/{files.RECORDING}); headless (rerun --save)",
    )
    parser.add_argument(
        "--spawn", action="store_true", help="also open the rerun viewer (where one exists)"
    )


def run(args: argparse.Namespace) -> int:
    from srm.twin.twin import Twin

    params = load_params(args.params)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    # First: a missing or mismatched estimator fails at once.
    estimators = estimators_for(out_dir, args.scheme, params)
    model = plant_model(out_dir, params, quick=args.quick, seed=args.seed)
    twin = Twin(params=params, seed=args.seed)
    plant = RecordingPlant(twin)
    reference = record_reference(quick=args.quick, rate=plant.rate)
    controller = make_controller(
        args.scheme,
        model,
        gains=BaselineGains(k_I=args.k_i),
        rate=plant.rate,
        estimators=estimators,
        reference=reference,
    )
    result = run_closed_loop(plant, controller, reference)
    path = record_run(
        Path(args.save) if args.save else out_dir / files.RECORDING,
        model=twin.model,
        result=result,
        history=plant.history(),
        gamma=plant.gamma,
        reference=reference,
        spawn=args.spawn,
        info={"k_I": args.k_i, "seed": args.seed, "params_digest": params.digest()},
    )
    rmse = ", ".join(f"{s.name} {result.rmse(s.name):.4f}" for s in reference.segments)
    status = " (diverged: stopped early)" if result.diverged else ""
    print(f"{args.scheme}, k_I = {args.k_i:g}: RMSE of x1 - r1 (rad): {rmse}{status}")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB); open it with: rerun {path}")
    return 0
