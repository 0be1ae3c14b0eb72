"""``srm reproduce --dof 2``: the paper's pipeline about two bending axes, on the 2-DoF twin.

The planar ``srm reproduce`` about both axes of ``srm.twin.twin.Twin2D``, each stage the planar
one in vector form:

1. identify (``srm.sysid.plant2d.identify_2d``): the paper's staircase and free decay about axis a
   and axis b, and a diagonal staircase for the coupling, on the twin as a black box;
2. data and training: per band, open-loop runs driven by eq. 3 (steps) or eq. 4 (sines) on each
   axis (``excitation_2d("per_axis")``), z* by eq. 5 in vector form with the identified model, and
   one 2-D LSTM per band (10 hidden units: Table I's 5 per axis; it reads both axes, so the vector
   element's coupling is learnable), trained as the planar ones;
3. tracking: the eq. 6-7 law about both axes (Theorem 1's Lyapunov equation per axis) with
   hat z = 0 (baseline), each band's network, and the multi-modal switch, whose one mode for
   both axes comes from the vector reference's spectrum (``classify_modes_2d``: the element is one
   vector element with one state, and the classification must not depend on how the axes are
   named); on circles at four speeds, an ellipse, a figure-eight and steps in rotating planes.

Why per-axis excitation: it is eq. 3-4 as the paper writes them, on each axis, and two
independent sines of different frequencies and phases trace ellipses of every shape and turning
sense, which load the element the way circles and figure-eights do; the rotating-plane
excitation only loads it along straight lines through the origin within each segment.

The epochs: 2000 rather than Table I's 5000, set by the issue's budget (the whole default run in
15 minutes on 2 cores). The planar trade-off study (``experiments/results/tradeoff``) measured what
that costs in the plane: networks of 5 to 20 units gain little between 1000 and 5000 epochs.

Scores: the RMSE (rad) of the sensor's x1 against the reference as commanded, per axis and as the
tip-angle distance sqrt(mean |x1 - r|^2), over the whole run; every scheme meets the same twin
seed on a given reference (paired). The twin's truth scores; it chooses nothing.

Files under DIR (``srm.experiments.files``): identification_2d.json, data_2d/, estimators_2d/,
training_2d.json, results_2d.json, results_2d.md, the figure, the rerun recording and
manifest_2d.json; the planar run's files beside them are not touched. A stage is reused when its
inputs are the same, as in the planar ``srm reproduce``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from srm.experiments import files
from srm.experiments.progress import snapshot, stage, summary
from srm.experiments.stages import load_manifest, run_stage, stage_key, write_manifest
from srm.experiments.train import (
    DEFAULT,
    EQ5_FORM,
    EQ5_WINDOW,
    QUICK,
    Profile,
    final_loss,
    held_out_validation,
    run_in_workers,
    train_job,
)
from srm.twin.atomic import atomic_write, atomic_write_json, seal_json
from srm.twin.params import SRMParams

BANDS_2D = ("low_omega", "high_omega")  # the paper's two (models/bands.toml)
SCHEMES_2D = ("baseline", "low_omega", "high_omega", "multi_modal")
KIND = "per_axis"  # excitation_2d: why, in the module docstring
EPOCHS_2D = 2000  # the budget's, not Table I's 5000 (module docstring)
DEFAULT_2D = replace(DEFAULT, epochs=EPOCHS_2D)
# --quick: the planar quick profile with two runs of 60 s per band and 400 epochs (the suite's
# test of the pipeline, not of what it learns)
QUICK_2D = replace(QUICK, n_runs=2, duration=60.0, epochs=400)
STAGE_OUTPUTS_2D = {
    "identify": (files.IDENTIFICATION_2D,),
    "train": (files.TRAINING_2D, *(f"{files.ESTIMATORS_2D_DIR}/{b}.pt" for b in BANDS_2D)),
}


@dataclass(frozen=True)
class Case2D:
    """One reference of the 2-D suite: how to build it (``srm.control.references``)."""

    name: str
    kind: str  # "circle", "ellipse", "figure_eight" or "rotating_steps"
    options: dict[str, Any]

    def build(self, rate: float) -> Any:
        from srm.control import references as refs

        make: dict[str, Callable[..., Any]] = {
            "circle": refs.circle_reference,
            "ellipse": refs.ellipse_reference,
            "figure_eight": refs.figure_eight_reference,
            "rotating_steps": refs.rotating_steps_reference,
        }
        return make[self.kind](**self.options, rate=rate, name=self.name)


def _duration(frequency: float, periods: float, least: float) -> float:
    """Whole seconds (a whole number of samples at any integer rate), at least ``periods``."""
    return float(max(math.ceil(periods / frequency), least))


def suite_2d(*, quick: bool) -> tuple[Case2D, ...]:
    """The tracking references in tip-angle space, chosen before any run: 0.4 rad (the paper
    trajectory's first step level) circles at 0.05 and 0.08 Hz (below w_l = 0.11 Hz, the step
    band) and 0.15 and 0.3 Hz (the sine band and above), at least 3 periods and 20 s; an ellipse
    0.5 x 0.25 rad tilted 30 degrees at 0.15 Hz; a 0.4 x 0.25 rad figure-eight at 0.1 Hz (0.2 Hz
    across); 0.2-0.5 rad steps in six planes held 5 s each. --quick: one circle, one
    figure-eight, four steps, 10 s each."""
    if quick:
        return (
            Case2D("circle_0.15Hz", "circle", {"radius": 0.4, "frequency": 0.15, "duration": 10.0}),
            Case2D(
                "figure_eight_0.1Hz",
                "figure_eight",
                {"amplitude_a": 0.4, "amplitude_b": 0.25, "frequency": 0.1, "duration": 10.0},
            ),
            Case2D(
                "rotating_steps",
                "rotating_steps",
                {"levels": (0.4, 0.3, 0.5, 0.0), "planes": (0.0, 2.1, 3.5, 0.0), "dwell": 2.5},
            ),
        )
    circles = tuple(
        Case2D(
            f"circle_{f:g}Hz",
            "circle",
            {"radius": 0.4, "frequency": f, "duration": _duration(f, 3, 20.0)},
        )
        for f in (0.05, 0.08, 0.15, 0.3)
    )
    return (
        *circles,
        Case2D(
            "ellipse_0.15Hz",
            "ellipse",
            {
                "semi_a": 0.5,
                "semi_b": 0.25,
                "frequency": 0.15,
                "tilt": math.radians(30.0),
                "duration": 20.0,
            },
        ),
        Case2D(
            "figure_eight_0.1Hz",
            "figure_eight",
            {"amplitude_a": 0.4, "amplitude_b": 0.25, "frequency": 0.1, "duration": 30.0},
        ),
        Case2D(
            "rotating_steps",
            "rotating_steps",
            {
                "levels": (0.4, 0.3, 0.5, 0.2, 0.4, 0.0),
                "planes": tuple(math.radians(d) for d in (0.0, 60.0, 120.0, 200.0, 270.0, 0.0)),
                "dwell": 5.0,
            },
        ),
    )


# --- stages ------------------------------------------------------------------------------------


def run_identification_2d(params: SRMParams, out: Path, *, quick: bool, seed: int) -> Path:
    """``identify_2d`` on the twin -> DIR/identification_2d.json (sealed), with its truth."""
    from srm.sysid.plant2d import identify_2d

    with stage(
        f"identify 2-D (paper II.C about axes a and b, and the diagonal; "
        f"{'50' if quick else '5'} mbar staircase)"
    ):
        ident = identify_2d(params, seed=seed, quick=quick)
    data = {
        "meta": {"params_digest": params.digest(), "seed": seed, "quick": quick},
        **ident.to_dict(),
    }
    return atomic_write_json(out / files.IDENTIFICATION_2D, seal_json(data))


def _data_job_2d(job: dict[str, Any]) -> Any:
    """One band's 2-D data set (picklable in and out, for a worker process)."""
    from srm.learn.dataset2d import generate_dataset_2d

    return generate_dataset_2d(**job)


def run_training_2d(
    params: SRMParams, out: Path, *, quick: bool, seed: int, parallel: bool
) -> dict[str, Any]:
    """Both bands' 2-D data and networks -> data_2d/, estimators_2d/, training_2d.json."""
    from srm.learn.bands import PAPER_BANDS
    from srm.learn.dataset2d import save_dataset_2d
    from srm.learn.estimator import (
        EstimatorConfig2D,
        LSTMEstimator2D,
        Normalisation,
        save_checkpoint,
    )
    from srm.learn.train import plot_loss

    prof: Profile = QUICK_2D if quick else DEFAULT_2D
    plant = files.load_identification_2d(out, params, quick=quick)
    jobs_data = [
        {
            "params": params,
            "plant": plant,
            "band": band,
            "kind": KIND,
            "n_runs": prof.n_runs,
            "n_held_out": prof.n_held_out,
            "duration": prof.duration,
            "seed": seed,
            "eq5_form": EQ5_FORM,
            "eq5_window": EQ5_WINDOW,
        }
        for band in BANDS_2D
    ]
    side = "side by side in 2 processes" if parallel else "one after the other"
    t0 = time.perf_counter()
    with stage(
        f"data 2-D: {', '.join(BANDS_2D)}, {prof.n_runs} open-loop runs of {prof.duration:g} s "
        f"each ({', '.join(PAPER_BANDS[b].excitation for b in BANDS_2D)} on each axis), {side}"
    ):
        made = (
            run_in_workers(_data_job_2d, jobs_data)
            if parallel
            else [_data_job_2d(j) for j in jobs_data]
        )
        data = dict(zip(BANDS_2D, made, strict=True))
        for band, ds in data.items():
            save_dataset_2d(ds, out / files.DATA_2D_DIR / band)
    data_wall = time.perf_counter() - t0
    config = EstimatorConfig2D()
    train_cfg = prof.train_config(seed)
    jobs = [
        {
            "band": band,
            "features": ds.features(config.features, ds.train_runs),
            "target": ds.z_star[list(ds.train_runs)],
            "normalisation": Normalisation.from_dict(ds.normalisation),
            "config": config,
            "train": train_cfg,
            "dof": 2,
        }
        for band, ds in data.items()
    ]
    t0 = time.perf_counter()
    with stage(f"train 2-D: the {' and '.join(BANDS_2D)} networks, {prof.epochs} epochs, {side}"):
        results = run_in_workers(train_job, jobs) if parallel else [train_job(j) for j in jobs]
    train_wall = time.perf_counter() - t0
    report: dict[str, Any] = {
        "seed": seed,
        "quick": quick,
        "params_digest": params.digest(),
        "profile": asdict(prof),
        "excitation_kind": KIND,
        "estimator_config": config.to_dict(),
        "train_config": train_cfg.to_dict(),
        "wall_time_s": {"data": data_wall, "training_both": train_wall},
        "estimators": {},
    }
    for job, res in zip(jobs, results, strict=True):
        band = job["band"]
        model = LSTMEstimator2D(config, job["normalisation"])
        model.load_state_dict(res["state_dict"])
        model.eval()
        validation = held_out_validation(model, data, warmup=prof.warmup, refs=("z_star", "z_true"))
        losses = res["losses"]
        metrics = {
            "final_loss": final_loss(losses),
            "epochs": prof.epochs,
            "wall_time_s": res["wall_time"],
            "validation": validation,
        }
        save_checkpoint(
            files.checkpoint_path_2d(out, band),
            model,
            band=band,
            train_config=train_cfg.to_dict(),
            metrics=metrics,
            params_digest=params.digest(),
        )
        plot_loss(losses, out / files.ESTIMATORS_2D_DIR / f"{band}_loss.png", title=f"2-D {band}")
        report["estimators"][band] = metrics
    atomic_write_json(out / files.TRAINING_2D, report)
    return report


def _track_job(job: dict[str, Any]) -> dict[str, Any]:
    """One closed loop of the suite (picklable in and out, for a worker process)."""
    from srm.control.controller import make_controller_2d
    from srm.control.estimators import LearnedEstimator2D
    from srm.control.loop import run_closed_loop_2d
    from srm.control.plants import TwinPlant2D
    from srm.twin.twin import Twin2D

    params: SRMParams = job["params"]
    case: Case2D = job["case"]
    out = Path(job["out"])
    plant = files.load_identification_2d(out, params, quick=job["quick"])
    reference = case.build(params.sensor.rate)
    # loaded once: each controller resets the estimators it is built with
    estimators = {
        band: LearnedEstimator2D.from_checkpoint(files.checkpoint_path_2d(out, band), name=band)
        for band in BANDS_2D
    }
    out_rows = []
    for scheme in job["schemes"]:
        controller = make_controller_2d(
            scheme,
            plant,
            rate=params.sensor.rate,
            estimators=estimators,
            reference=reference if scheme == "multi_modal" else None,
        )
        twin = Twin2D(params, seed=job["twin_seed"], approximate_2d=True)
        t0 = time.perf_counter()
        res = run_closed_loop_2d(TwinPlant2D(twin), controller, reference)
        out_rows.append(
            {
                "scheme": scheme,
                "reference": case.name,
                "diverged": bool(res.diverged),
                "saturated": list(res.saturated_fraction_axes),
                **res.scores(),
                "wall_s": time.perf_counter() - t0,
                "x1": res.x1,
                "r1": res.r1_commanded if res.r1_commanded is not None else res.r1,
            }
        )
    return {"rows": out_rows}


def run_tracking_2d(
    params: SRMParams, out: Path, *, quick: bool, seed: int, parallel: bool
) -> dict[str, Any]:
    """Every scheme on every reference of ``suite_2d`` -> results_2d.json, .md and the figure."""
    cases = suite_2d(quick=quick)
    jobs = [
        {
            "params": params,
            "case": case,
            "out": str(out),
            "quick": quick,
            "schemes": SCHEMES_2D,
            "twin_seed": seed + 100 + i,  # one seed per reference, shared by the schemes
        }
        for i, case in enumerate(cases)
    ]
    with stage(
        f"track 2-D: {len(SCHEMES_2D)} schemes x {len(cases)} references in tip-angle space"
    ):
        if parallel:  # two workers, each a share of the references
            parts = run_in_workers(_track_many, [jobs[0::2], jobs[1::2]])
            by_ref: dict[str, list[dict[str, Any]]] = {}
            for part in parts:
                for job in part:
                    by_ref[job["rows"][0]["reference"]] = job["rows"]
            rows = [r for case in cases for r in by_ref[case.name]]
        else:
            rows = [r for job in jobs for r in _track_job(job)["rows"]]
    histories = {(r["scheme"], r["reference"]): (r.pop("x1"), r.pop("r1")) for r in rows}
    results = {
        "seed": seed,
        "quick": quick,
        "params_digest": params.digest(),
        "schemes": list(SCHEMES_2D),
        "references": [{"name": c.name, "kind": c.kind, **_plain(c.options)} for c in cases],
        "rows": rows,
        "definitions": {
            "rmse": "sqrt(mean |x1 - r|^2) over the run, x1 the sensor's, r the command (rad)",
            "rmse_a, rmse_b": "the same about one axis (rad)",
        },
    }
    atomic_write_json(out / files.RESULTS_2D_JSON, results)
    atomic_write(out / files.RESULTS_2D_MD, lambda p: Path(p).write_text(results_markdown(results)))
    tracking_figure(out / files.FIG_2D, histories, cases, params.sensor.rate)
    return results


def _track_many(jobs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [_track_job(j) for j in jobs]


def _plain(options: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}


def results_markdown(results: dict[str, Any]) -> str:
    """The tables of results_2d.json: RMSE per scheme and reference, 2-D norm and per axis."""
    refs = [r["name"] for r in results["references"]]
    cell = {(r["scheme"], r["reference"]): r for r in results["rows"]}
    lines = [
        "# 2-DoF tracking in tip-angle space (`srm reproduce --dof 2`)",
        "",
        f"Seed {results['seed']}, {'quick' if results['quick'] else 'default'} profile. RMSE "
        "(rad) of the sensor's (theta_a, theta_b) against the reference as commanded, over the "
        "whole run: the tip-angle distance sqrt(mean |x1 - r|^2), then per axis (a / b). Every "
        "scheme meets the same twin seed on a reference.",
        "",
        "| scheme | " + " | ".join(refs) + " |",
        "|---|" + "---|" * len(refs),
    ]
    for scheme in results["schemes"]:
        vals = []
        for ref in refs:
            r = cell[(scheme, ref)]
            vals.append("diverged" if r["diverged"] else f"{r['rmse']:.3f}")
        lines.append(f"| {scheme} | " + " | ".join(vals) + " |")
    lines += ["", "Per axis (a / b):", "", "| scheme | " + " | ".join(refs) + " |"]
    lines.append("|---|" + "---|" * len(refs))
    for scheme in results["schemes"]:
        vals = [
            f"{cell[(scheme, ref)]['rmse_a']:.3f} / {cell[(scheme, ref)]['rmse_b']:.3f}"
            for ref in refs
        ]
        lines.append(f"| {scheme} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def tracking_figure(
    path: Path,
    histories: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]],
    cases: tuple[Case2D, ...],
    rate: float,
) -> Path:
    """Tip-angle space, one panel per reference: the command, and the sensor paths of the
    baseline, the high-omega network and the multi-modal scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from srm.experiments.figures import save

    n = len(cases)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for ax, case in zip(axes.flat, cases, strict=False):
        x1, r1 = histories[("baseline", case.name)]
        ax.plot(r1[:, 0], r1[:, 1], color="0.5", lw=1.0, label="command")
        ax.plot(x1[:, 0], x1[:, 1], color="C0", lw=0.8, label="baseline")
        for scheme, color in (("high_omega", "C2"), ("multi_modal", "C3")):
            x1s, _ = histories[(scheme, case.name)]
            ax.plot(x1s[:, 0], x1s[:, 1], color=color, lw=0.8, label=scheme.replace("_", "-"))
        ax.set_title(case.name, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(r"$\theta_a$ (rad)")
        ax.set_ylabel(r"$\theta_b$ (rad)")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle("2-DoF tracking in tip-angle space (sensor x1)")
    fig.tight_layout()
    return save(fig, path)


def run_recording_2d(params: SRMParams, out: Path, *, quick: bool, seed: int) -> Path:
    """The multi-modal scheme on the figure-eight, recorded for rerun (DIR/recording_2d.rrd)."""
    from srm.control.controller import make_controller_2d
    from srm.control.estimators import LearnedEstimator2D
    from srm.experiments.record import record_run_2d

    case = next(c for c in suite_2d(quick=quick) if c.kind == "figure_eight")
    reference = case.build(params.sensor.rate)
    plant = files.load_identification_2d(out, params, quick=quick)
    estimators = {
        band: LearnedEstimator2D.from_checkpoint(files.checkpoint_path_2d(out, band), name=band)
        for band in BANDS_2D
    }
    controller = make_controller_2d(
        "multi_modal", plant, rate=params.sensor.rate, estimators=estimators, reference=reference
    )
    path = out / files.RECORDING_2D
    with stage(f"record 2-D: multi-modal on {case.name} -> {path}"):
        record_run_2d(
            path,
            params,
            controller,
            reference,
            seed=seed,
            info={"scheme": "multi_modal", "reference": case.name, "seed": seed},
        )
    return path


def run_reproduce_2d(
    params: SRMParams, out: Path, *, quick: bool, seed: int, force: bool = False
) -> dict[str, Any]:
    """Identify, train and track about two axes (module docstring), reusing unchanged stages."""
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / files.MANIFEST_2D
    remedy = f"rerun with `srm reproduce --dof 2 --force --out {out}`"
    manifest = {} if force else load_manifest(path, STAGE_OUTPUTS_2D, remedy)
    base = {"params": params.digest(), "quick": quick, "seed": seed, "dof": 2}
    parallel = not torch.cuda.is_available() and (os.cpu_count() or 1) >= 2
    timings: dict[str, float] = {}

    key = stage_key("identify", base)
    t0 = time.perf_counter()
    run_stage(
        out,
        path,
        manifest,
        STAGE_OUTPUTS_2D,
        "identify",
        key,
        lambda: run_identification_2d(params, out, quick=quick, seed=seed),
        reused=f"identify 2-D: reusing {out / files.IDENTIFICATION_2D}",
        downstream=("train",),
    )
    timings["identify_s"] = time.perf_counter() - t0

    key = stage_key("train", {**base, "upstream": manifest["identify"]["key"]})
    t0 = time.perf_counter()
    run_stage(
        out,
        path,
        manifest,
        STAGE_OUTPUTS_2D,
        "train",
        key,
        lambda: run_training_2d(params, out, quick=quick, seed=seed, parallel=parallel),
        reused=f"train 2-D: reusing {out / files.ESTIMATORS_2D_DIR}",
    )
    timings["train_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    results = run_tracking_2d(params, out, quick=quick, seed=seed, parallel=parallel)
    timings["track_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_recording_2d(params, out, quick=quick, seed=seed)
    timings["record_s"] = time.perf_counter() - t0
    manifest["timings"] = timings
    write_manifest(path, manifest)
    return results


def headlines(results: dict[str, Any]) -> list[str]:
    """One line per reference: the baseline's and the multi-modal scheme's 2-D RMSE."""
    cell = {(r["scheme"], r["reference"]): r for r in results["rows"]}
    lines = []
    for ref in results["references"]:
        b, m = cell[("baseline", ref["name"])], cell[("multi_modal", ref["name"])]
        lines.append(
            f"{ref['name']}: RMSE {b['rmse']:.3f} rad baseline, {m['rmse']:.3f} rad multi-modal"
        )
    return lines


def run(args: argparse.Namespace) -> int:
    """``srm reproduce --dof 2``."""
    from srm.experiments.cli import load_common_params

    t0 = time.perf_counter()
    params = load_common_params(args)
    out = Path(args.out)
    before = snapshot(out)
    results = run_reproduce_2d(params, out, quick=args.quick, seed=args.seed, force=args.force)
    summary(
        "reproduce --dof 2",
        out,
        before,
        elapsed=time.perf_counter() - t0,
        headlines=[*headlines(results), f"the tables: {out / files.RESULTS_2D_MD}"],
    )
    return 0
