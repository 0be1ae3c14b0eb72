"""``srm train``: open-loop data, eq. 5 targets and the low/high-omega LSTM estimators (paper III).

Writes into DIR: ``data/<band>.npz|.json`` (the data sets), ``estimators/<band>.pt`` (checkpoints),
``estimators/<band>_loss.png`` (loss curves) and ``training.json`` (per estimator: final loss,
validation NRMSE against z*, z_true and z_true_rel on held-out runs of both bands, epochs, wall
time; per band: NRMSE(z*, z_true) and the reconstruction's other figures). NRMSE = RMSE /
std(reference), so the best constant predictor scores 1. z_true_rel is z_true less the part the
static identification puts into hat R (``BranchCentre``, from the identification's truth), the
hysteresis that eq. 5 and the estimators can recover. Without ``--plant``, ``srm identify`` runs
first.
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from srm.experiments import files
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.identify import run_identification
from srm.experiments.progress import header, snapshot, stage, summary
from srm.learn.dataset import BANDS, Dataset, generate_dataset, save_dataset
from srm.learn.estimator import EstimatorConfig, Normalisation, save_checkpoint
from srm.learn.targets import nrmse, reconstruct_hysteresis
from srm.learn.train import (
    TrainConfig,
    evaluate,
    plot_loss,
    train_estimator,
    train_estimator_2d,
)
from srm.twin.atomic import atomic_write_json
from srm.twin.params import SRMParams


@dataclass(frozen=True)
class Profile:
    """How much data and training: the default (paper-sized) and the quick test profile."""

    n_runs: int  # independent open-loop runs per band (each its own twin seed)
    n_held_out: int  # of which held out for validation
    duration: float  # s of robot time per run
    epochs: int
    window: int  # samples per training window
    batch_size: int
    warmup: int  # samples per window (and per held-out run) left out of the loss / metrics
    lr: float  # Adam initial learning rate (cosine decay to 5%)

    def train_config(self, seed: int) -> TrainConfig:
        """The optimiser settings of this profile, seeded."""
        return TrainConfig(
            epochs=self.epochs,
            batch_size=self.batch_size,
            window=self.window,
            warmup=self.warmup,
            lr=self.lr,
            seed=seed,
        )


# Default: 5 x 4 min = 20 min of training data per band (about 300 step redraws, 300 sine half
# periods), plus 2 x 4 min held out; 5000 epochs of 60 windows of 20 s (Table I).
DEFAULT = Profile(
    n_runs=7,
    n_held_out=2,
    duration=240.0,
    epochs=5000,
    window=500,
    batch_size=60,
    warmup=50,
    lr=1e-2,
)
# Quick: 2 x 90 s training runs and 1 held out per band, 800 shorter epochs at a higher rate.
QUICK = Profile(
    n_runs=3,
    n_held_out=1,
    duration=90.0,
    epochs=800,
    window=250,
    batch_size=30,
    warmup=50,
    lr=2e-2,
)
EQ5_FORM = "filtered"  # reconstruct_hysteresis: the printed form rings at 25 Hz
# Samples; the paper's 10 (0.4 s at 25 Hz) smooths each eq. 3 step over 0.4 s. Chosen once on the
# default twin's training runs by NRMSE(z*, z_true_rel), filtered form, windows 2..14: steps
# 1.53 0.61 0.40 0.37 0.49 0.50 0.44, sines 0.064 0.046 0.043 0.043 0.046 0.049 0.052; 8 is best
# on both (the box's sidelobe at the rod's 4.8 Hz mode is 0.21 of its gain; noise stays low).
EQ5_WINDOW = 8


def train_job(job: dict[str, Any]) -> dict[str, Any]:
    """One estimator, planar or (``job["dof"]`` 2) 2-D (picklable in and out, for a worker
    process)."""
    trainer = train_estimator_2d if job.get("dof", 1) == 2 else train_estimator
    res = trainer(
        job["features"],
        job["target"],
        weight=job.get("weight"),
        normalisation=job["normalisation"],
        config=job["config"],
        train=job["train"],
        progress=job.get("progress", False),
        desc=job["band"],
        position=job.get("position", 0),
    )
    return {
        "state_dict": res.model.state_dict(),
        "losses": res.losses,
        "wall_time": res.wall_time,
        "device": res.device,
    }


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_PARENT_POLL_S = 0.5  # the portable fallback's period: a worker outlives its parent by this much


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL_S)
    os._exit(128 + signal.SIGTERM)


def _worker_init(parent: int, pdeathsig: bool) -> None:
    """Runs first in each training worker: die with the parent, leave Ctrl-C to the parent.

    A worker trains for minutes and then blocks forever on its result pipe once the parent is
    gone, so it must not outlive it, however the parent dies (SIGKILL included). Linux: the
    kernel sends SIGTERM when the parent exits (PR_SET_PDEATHSIG). Elsewhere, if prctl fails, or
    when the pool was started outside the main thread (PR_SET_PDEATHSIG fires when the creating
    *thread* exits, which would kill healthy workers): a daemon thread polls the parent pid.
    Nothing here touches the training computation.
    """
    # Ctrl-C goes to the whole foreground process group; the parent stops the workers itself,
    # and a KeyboardInterrupt here would only print a second traceback per worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    armed = False
    if pdeathsig and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    # The parent may have died before prctl armed the signal: then no one will send it.
    if os.getppid() != parent:
        os._exit(128 + signal.SIGTERM)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the running workers, now (not after training).

    ProcessPoolExecutor has no public way to kill its workers before Python 3.14
    (terminate_workers); ``_processes`` is its pid -> Process map.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=5.0)


_T = TypeVar("_T")
_R = TypeVar("_R")


def run_in_workers(fn: Callable[[_T], _R], items: Sequence[_T]) -> list[_R]:
    """``[fn(x) for x in items]``, one spawned worker process per item, results in item order.

    The workers die with this process (see ``_worker_init``). On any exception here, Ctrl-C
    (KeyboardInterrupt) or SIGTERM turned into an exception (``srm`` does that), the workers are
    terminated before the exception propagates, instead of training on to the end.
    """
    ctx = multiprocessing.get_context("spawn")
    # Workers are spawned on submit, from this thread (Python 3.11+ with "spawn").
    pdeathsig = threading.current_thread() is threading.main_thread()
    pool = ProcessPoolExecutor(
        len(items), mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(), pdeathsig)
    )
    try:
        results = list(pool.map(fn, items))
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown(wait=True)
    return results


def held_out_validation(
    model: Any, data: dict[str, Any], *, warmup: int, refs: tuple[str, ...]
) -> dict[str, dict[str, float]]:
    """NRMSE of ``model`` on every data set's held-out runs (whole runs from a zero state, less
    ``warmup`` samples) against each of ``refs`` (the data set's z arrays), per data set."""
    out = {}
    for name, ds in data.items():
        held = list(ds.held_out)
        feats = ds.features(model.config.features, ds.held_out)
        out[name] = {
            f"vs_{ref}": evaluate(model, feats, getattr(ds, ref)[held], warmup=warmup)
            for ref in refs
        }
    return out


def final_loss(losses: np.ndarray) -> float:
    """The mean loss of the last 1% of epochs (at least one)."""
    return float(np.mean(losses[-max(1, len(losses) // 100) :]))


def _run_jobs(jobs: list[dict[str, Any]], *, parallel: bool) -> list[dict[str, Any]]:
    if not parallel:
        return [train_job(j) for j in jobs]
    return run_in_workers(train_job, jobs)


def run_training(
    params: SRMParams,
    out_dir: str | Path,
    *,
    identification: str | Path | None,
    quick: bool,
    seed: int,
    epochs: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Generate both bands' data, train both estimators, write every file; returns training.json.

    ``identification``: an ``srm identify`` JSON for the plant model (and the branch centre that
    z_true_rel is measured against); None: run ``srm identify`` first (DIR/identification.json).
    The two estimators train side by side in two processes (one thread each) when there are 2
    cores and no GPU.
    """
    import torch
    from srm.learn.estimator import LSTMEstimator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prof = QUICK if quick else DEFAULT
    if epochs is not None:
        if epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {epochs}")
        prof = Profile(**{**asdict(prof), "epochs": epochs})
    t_start = time.perf_counter()
    if identification is None:
        run_identification(params, out, quick=quick, seed=seed)
        identification = out / files.IDENTIFICATION
    plant, centre = files.load_identification(out, params, path=identification)
    plant_source = str(identification)

    data: dict[str, Dataset] = {}
    t0 = time.perf_counter()
    profile = "quick" if quick else "default"
    for band in BANDS:
        header(
            f"train (paper III, {profile} profile): {band} data, {prof.n_runs} open-loop runs "
            f"of {prof.duration:g} s ({BANDS[band]})"
        )
        data[band] = generate_dataset(
            params,
            plant,
            centre=centre,
            band=band,
            eq5_form=EQ5_FORM,
            eq5_window=EQ5_WINDOW,
            n_runs=prof.n_runs,
            n_held_out=prof.n_held_out,
            duration=prof.duration,
            seed=seed,
            progress=progress,
        )
        save_dataset(data[band], out / files.DATA_DIR / band)
    data_wall = time.perf_counter() - t0

    config = EstimatorConfig()  # Table I
    train_cfg = prof.train_config(seed)
    jobs: list[dict[str, Any]] = []
    for position, (band, ds) in enumerate(data.items()):
        runs = list(ds.train_runs)
        jobs.append(
            {
                "band": band,
                "features": ds.features(config.features, ds.train_runs),
                "target": ds.z_star[runs],
                # The printed eq. 5 is garbage in the step transients; the filtered form is not.
                "weight": None
                if EQ5_FORM == "filtered"
                else (~ds.transient_mask()[runs]).astype(np.float32),
                "normalisation": Normalisation.from_dict(ds.normalisation),
                "config": config,
                "train": train_cfg,
                "progress": progress,
                "position": position,
            }
        )
    parallel = not torch.cuda.is_available() and (os.cpu_count() or 1) >= 2
    t0 = time.perf_counter()
    side = "side by side in 2 processes" if parallel else "one after the other"
    with stage(
        f"train: the {' and '.join(BANDS)} LSTM estimators (Table I), {prof.epochs} epochs, {side}"
    ):
        results = _run_jobs(jobs, parallel=parallel)
    train_wall = time.perf_counter() - t0
    header("train: validation on held-out runs, checkpoints, loss curves, training.json")

    report: dict[str, Any] = {
        "seed": seed,
        "quick": quick,
        "params_digest": params.digest(),
        "plant_source": plant_source,
        "plant": plant.to_dict(),
        "profile": asdict(prof),
        "train_config": train_cfg.to_dict(),
        "estimator_config": config.to_dict(),
        "definitions": {
            "nrmse": "RMSE(hat z, ref) / std(ref): the best constant predictor scores 1",
            "epoch": (
                f"one Adam step on one mini-batch of {prof.batch_size} random windows of "
                f"{prof.window} samples; the first {prof.warmup} samples of a window are warm-up"
            ),
            "z_true_rel": (
                "z_true - z_c(x1): the true hysteresis moment less its branch-centred part, "
                "which the static identification puts into hat R (srm.learn.targets.BranchCentre)"
            ),
            "eq5_form": (
                f"{EQ5_FORM}, window {EQ5_WINDOW} samples: every term of eq. 5 through the "
                "derivative's moving-average window (srm.learn.targets.reconstruct_hysteresis); "
                "paper_form_*: eq. 5 as printed with the paper's 10-sample window"
            ),
            "validation": f"held-out runs, whole runs from a zero LSTM state, less {prof.warmup}",
            "final_loss": "mean loss of the last 1% of epochs, (1e4 z / N m)^2",
            "loss_mask": (
                "none: every sample counts"
                if EQ5_FORM == "filtered"
                else "step transients (5 samples before to 20 after each redraw) excluded"
            ),
        },
        "data": {},
        "nrmse_z_star_vs_z_true": {},
        "estimators": {},
        "wall_time_s": {"data": data_wall, "training_both": train_wall},
        "parallel_training": parallel,
    }
    for band, ds in data.items():
        rec = ds.reconstruction_report()
        # The printed form of eq. 5 on the same data, for comparison.
        printed = reconstruct_hysteresis(
            ds.x1, ds.x2, ds.tau_applied, plant, rate=ds.rate, form="paper"
        )  # with the paper's 10-sample window
        rec["paper_form_vs_z_true"] = nrmse(printed, ds.z_true)
        rec["paper_form_vs_z_true_rel"] = nrmse(printed, ds.z_true_rel)
        report["nrmse_z_star_vs_z_true"][band] = rec["vs_z_true"]
        report["data"][band] = {
            "file": f"data/{band}.npz",
            "excitation": BANDS[band],
            "n_runs": ds.n_runs,
            "held_out": list(ds.held_out),
            "duration_per_run_s": ds.n_samples / ds.rate,
            "training_time_s": len(ds.train_runs) * ds.n_samples / ds.rate,
            "twin_seeds": list(ds.twin_seeds),
            "reconstruction": rec,
        }

    for job, res in zip(jobs, results, strict=True):
        band = job["band"]
        model = LSTMEstimator(config, job["normalisation"])
        model.load_state_dict(res["state_dict"])
        model.eval()
        validation = held_out_validation(
            model, data, warmup=prof.warmup, refs=("z_star", "z_true", "z_true_rel")
        )
        losses = res["losses"]
        metrics = {
            "final_loss": final_loss(losses),
            "last_loss": float(losses[-1]),
            "epochs": prof.epochs,
            "wall_time_s": res["wall_time"],
            "s_per_epoch": res["wall_time"] / prof.epochs,
            "device": res["device"],
            "validation": validation,
            "nrmse_vs_true_z": validation[band]["vs_z_true"],
            "nrmse_vs_true_z_rel": validation[band]["vs_z_true_rel"],
        }
        ckpt = save_checkpoint(
            files.checkpoint_path(out, band),
            model,
            band=band,
            train_config=train_cfg.to_dict(),
            metrics=metrics,
            params_digest=params.digest(),
        )
        png = plot_loss(
            losses,
            out / files.ESTIMATORS_DIR / f"{band}_loss.png",
            title=f"{band} ({BANDS[band]} data)",
        )
        report["estimators"][band] = {
            **metrics,
            "checkpoint": str(ckpt.relative_to(out)),
            "loss_curve": str(png.relative_to(out)),
        }
    # The multi-modal design's premise: each estimator is the better one on its own band.
    for band in BANDS:
        for ref, key in (("vs_z_true_rel", "best_in_own_band"), ("vs_z_true", "best_vs_z_true")):
            own = report["estimators"][band]["validation"][band][ref]
            others = [report["estimators"][b]["validation"][band][ref] for b in BANDS]
            report["estimators"][band][key] = bool(own <= min(others))
    report["wall_time_s"]["total"] = time.perf_counter() - t_start
    atomic_write_json(out / files.TRAINING, report)
    return report


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument(
        "--plant",
        default=None,
        help="DIR/identification.json from srm identify (default: run srm identify first)",
    )
    parser.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")


def headlines(report: dict[str, Any]) -> list[str]:
    """One line per headline number of training.json: each estimator's held-out NRMSE on its
    own band, and each band's eq. 5 reconstruction."""
    lines = []
    for band, row in report["estimators"].items():
        v = row["validation"][band]
        lines.append(
            f"{band} estimator: NRMSE {v['vs_z_true_rel']:.3f} vs z_true_rel "
            f"({v['vs_z_true']:.3f} vs z_true) on held-out {band} runs, {row['epochs']} epochs "
            f"in {row['wall_time_s']:.0f} s"
        )
    for band, value in report["nrmse_z_star_vs_z_true"].items():
        lines.append(f"{band} data: NRMSE(z*, z_true) = {value:.3f}")
    return lines


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    params = load_common_params(args)
    before = snapshot(args.out)
    report = run_training(
        params,
        args.out,
        identification=args.plant,
        quick=args.quick,
        seed=args.seed,
        epochs=args.epochs,
    )
    summary(
        "train",
        args.out,
        before,
        elapsed=time.perf_counter() - t_start,
        headlines=headlines(report),
    )
    return 0
