"""``srm track``: the paper's tracking experiments (Section V, Tables II and III, Figs. 3-7).

Every scheme runs on the same combined reference (a step segment, then a sine segment) against a
fresh twin with the same seed; the controllers see only the sensor's x1, x2 and the identified
plant model. The tables hold the paper's measurement: RMSE of the sensor's x1 against the reference
as commanded (raw steps, as its Figs. 4-6 draw them). Beside them, ``secondary`` holds the two that
each change one thing: the twin's true x1 against the command, and the sensor's x1 against the
smoothed reference the law tracks.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from srm.control.baseline import BaselineController, BaselineGains
from srm.control.classifier import W_L
from srm.control.controller import TrackingController, make_controller
from srm.control.estimators import Estimator, OracleEstimator
from srm.control.loop import ClosedLoopResult, run_closed_loop
from srm.control.multimodal import FrequencyAwareEstimator, multi_band_estimator
from srm.control.plants import TwinPlant
from srm.control.references import CombinedConfig, Reference, combined_reference
from srm.experiments import files
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.progress import header, snapshot, stage, summary
from srm.learn.targets import BranchCentre, nrmse
from srm.sysid.plant import PlantModel
from srm.twin.atomic import atomic_write_json, atomic_write_text
from srm.twin.params import SRMParams
from srm.twin.twin import Twin

# The paper's Tables II and III (RMSE of x1 - r1, rad) and its headline reductions.
PAPER: dict[str, dict[str, Any]] = {
    "ki_4": {
        "baseline": {"step": 1.500e-1, "sine": 6.33e-2, "all": 1.148e-1},
        "low_omega": {"step": 1.498e-1, "sine": 5.40e-2, "all": 1.133e-1},
        "high_omega": {"step": 1.794e-1, "sine": 3.91e-2, "all": 1.310e-1},
        "multi_modal": {"step": 1.509e-1, "sine": 3.41e-2, "all": 1.094e-1},
    },
    "ki_10": {
        "baseline": {"step": 1.658e-1, "sine": 5.76e-2, "all": 1.239e-1},
        "low_omega": {"step": 1.486e-1, "sine": 4.56e-2, "all": 1.099e-1},
        "high_omega": {"step": 2.054e-1, "sine": 1.365e-1, "all": 1.704e-1},
    },
    "reductions": {
        "multi_modal_vs_baseline_sine_ki_4": 0.461,
        "multi_modal_vs_baseline_sine_ki_10": 0.408,
    },
}
RUNS = (
    ("ki_4", 4.0, ("baseline", "low_omega", "high_omega", "multi_modal")),
    ("ki_10", 10.0, ("baseline", "low_omega", "high_omega")),
)
SEGMENTS = ("step", "sine", "all")
STEP_CLOSE = 0.10  # a "comparable" step RMSE: within 10% of the baseline's (paper: 0.6% apart)


@dataclass(frozen=True)
class TrackConfig:
    """What the experiments run on; recorded in results.json."""

    control_rate: float  # Hz, the sensor and control rate of the loop
    quick: bool
    seed: int

    def reference(self) -> Reference:
        if self.quick:
            cfg = CombinedConfig(
                step_levels=(0.4, -0.3, 0.0),
                dwell=6.0,
                sine_frequencies=(1.0 / 6.0,),
                sine_periods=3,
            )
        else:
            cfg = CombinedConfig()
        return combined_reference(cfg, rate=self.control_rate)


# Beyond the paper's four schemes (control.controller.SCHEMES): the evaluation's variants and
# ablations. The oracles read the twin's truth: they are references, never a lab's scheme.
VARIANTS: dict[str, str] = {
    "multi_modal_causal": "multi-modal with the causal STFT classifier (paper footnote 1)",
    "multi_modal_realtime": "multi-modal with the real-time detector (classifier.detect_modes)",
    "baseline_lyapunov": "the baseline with Theorem 1's s = B^T P e (Q = I), not e2 + 100 e1",
    "mixed": "one LSTM of the same size trained on both bands' data together",
    "oracle": "hat z = the quasi-static residual of the model on the true state, "
    "tau_true - hat R(x1) - hat D x2, read now (no delay)",
    "oracle_element": "hat z = the true hysteretic element's recoverable moment, "
    "z_true - z_c(true x1) (hysteresis only: no creep, no gain or model error)",
    "multi_band": "one LSTM per band of a bands table, blended by (B1) over the real-time "
    "detector's band (control.multimodal.multi_band_estimator, tau_b = 0.5 s)",
    "frequency_aware": "one LSTM of the same size reading the real-time detector's frequency "
    "f_ref beside x1, x2, trained on every band's data (control.multimodal)",
}


# The multi-modal variants' classifiers (control.multimodal.CLASSIFIERS).
VARIANT_CLASSIFIER = {"multi_modal_causal": "causal", "multi_modal_realtime": "realtime"}


def run_scheme(
    params: SRMParams,
    plant_model: PlantModel,
    scheme: str,
    k_i: float,
    reference: Reference,
    estimators: dict[str, Estimator],
    *,
    seed: int,
    plant_cls: type[TwinPlant] = TwinPlant,
    centre: BranchCentre | None = None,
    bands: tuple[str, ...] = (),
    edges: tuple[float, ...] = (),
) -> tuple[ClosedLoopResult, TwinPlant]:
    """One closed-loop run on a fresh twin; returns the result and the plant (for recordings).

    ``scheme``: one of control.controller.SCHEMES or of VARIANTS ("oracle_element" needs
    ``centre``, the identification's BranchCentre; "mixed" an estimator of that name;
    "multi_band" one per name in ``bands``, a bands table's in order, with its ``edges`` (Hz);
    "frequency_aware" an estimator of that name, its f_ref threshold ``edges[0]``)."""
    twin = Twin(params, seed=seed)
    plant = plant_cls(twin)
    gains = BaselineGains(k_I=k_i, sliding="lyapunov" if scheme == "baseline_lyapunov" else "paper")
    controller: TrackingController
    if scheme in ("mixed", "oracle", "oracle_element", "multi_band", "frequency_aware"):
        law = BaselineController(plant_model, gains, rate=reference.rate)
        needs = {"mixed": ("mixed",), "multi_band": bands, "frequency_aware": (scheme,)}
        for name in needs.get(scheme, ()):  # the oracles read the twin, not an estimator
            if name not in estimators:
                raise ValueError(
                    f"scheme {scheme!r} needs an estimator {name!r}; given {sorted(estimators)}"
                )
        if scheme == "mixed":
            est: Estimator = estimators["mixed"]
        elif scheme == "multi_band":
            if len(edges) != len(bands) - 1:
                raise ValueError(f"scheme 'multi_band': {len(bands)} bands need as many edges - 1")
            est = multi_band_estimator([estimators[b] for b in bands], reference, edges=edges)
        elif scheme == "frequency_aware":
            net = estimators["frequency_aware"]
            est = FrequencyAwareEstimator.from_reference(
                getattr(net, "streaming", net), reference, threshold=edges[0] if edges else W_L
            )
        elif scheme == "oracle":
            est = OracleEstimator(lambda: _residual(plant, plant_model))
        else:
            if centre is None:
                raise ValueError("scheme 'oracle_element' needs the identification's centre")
            est = OracleEstimator(lambda: _recoverable(plant, centre))
        controller = TrackingController(law, est, name=scheme)
    else:
        controller = make_controller(
            "multi_modal" if scheme.startswith("multi_modal") else scheme.removesuffix("_lyapunov"),
            plant_model,
            gains=gains,
            rate=reference.rate,
            estimators=estimators,
            reference=reference,
            classifier=VARIANT_CLASSIFIER.get(scheme, "offline"),
        )
        controller.name = scheme
    return run_closed_loop(plant, controller, reference), plant


def _residual(plant: TwinPlant, model: PlantModel) -> float:
    """tau_true - hat R(x1) - hat D x2 on the twin's true state now (N m): the moment the law's
    model leaves unexplained at quasi-static speed, which eq. 5's target z* approximates from
    measurements (hysteresis, creep, the gain's ballooning and hat R's error together)."""
    tr = plant.twin.truth()  # type: ignore[attr-defined]
    return float(tr.tau - float(np.asarray(model.R(tr.x1))) - model.D * tr.x2)


def _recoverable(plant: TwinPlant, centre: BranchCentre) -> float:
    """z_true - z_c(true x1) now (N m): what eq. 5's target approximates (the oracle's hat z)."""
    x1, z = plant.truth()
    return float(z - float(np.asarray(centre(np.asarray([x1])))[0]))


SECONDARY = ("rmse_true_x1", "rmse_smoothed_reference")  # ClosedLoopResult.scores, after "rmse"


def rmse_row(result: ClosedLoopResult, score: str = "rmse") -> dict[str, float]:
    """One ``ClosedLoopResult.scores`` entry per segment (inf for a diverged run)."""
    if result.diverged:
        return {seg: math.inf for seg in SEGMENTS}
    return {seg: result.scores(None if seg == "all" else seg)[score] for seg in SEGMENTS}


def run_status(result: ClosedLoopResult) -> dict[str, Any]:
    """How a run ended, for results.json: diverged (and when), samples run, actuator saturation."""
    return {
        "diverged": bool(result.diverged),
        "stopped_at_s": float(result.t[-1]) if result.diverged and result.t.size else None,
        "samples": int(result.t.size),
        "saturated_fraction": result.saturated_fraction,
    }


# The finding statuses: a finding is "reproduced" or "not reproduced" only when every number it
# compares was measured (finite, from a run that completed); otherwise it "failed", with why.
REPRODUCED, NOT_REPRODUCED, FAILED = "reproduced", "not reproduced", "failed"
Cell = tuple[str, str, str]  # (table, scheme, segment)


# The paper's findings, each a conjunction of comparisons "a < factor x b" between cells
# (table, scheme, segment) of Tables II-III: one definition for one seed (``findings``) and for a
# paired test over seeds (srm.experiments.evaluate).
Comparison = tuple[Cell, Cell, float]
FINDINGS: tuple[tuple[str, tuple[Comparison, ...]], ...] = (
    (
        "multi-modal (k_I = 4) cuts the sine RMSE below the baseline's, at k_I = 4",
        ((("ki_4", "multi_modal", "sine"), ("ki_4", "baseline", "sine"), 1.0),),
    ),
    (
        "multi-modal (k_I = 4) cuts the sine RMSE below the baseline's, at k_I = 10",
        ((("ki_4", "multi_modal", "sine"), ("ki_10", "baseline", "sine"), 1.0),),
    ),
    (
        f"multi-modal keeps the step RMSE within {STEP_CLOSE:.0%} of the baseline's (k_I = 4)",
        ((("ki_4", "multi_modal", "step"), ("ki_4", "baseline", "step"), 1.0 + STEP_CLOSE),),
    ),
    (
        "the high-omega scheme degrades step tracking against the baseline (k_I = 4 and 10)",
        (
            (("ki_4", "baseline", "step"), ("ki_4", "high_omega", "step"), 1.0),
            (("ki_10", "baseline", "step"), ("ki_10", "high_omega", "step"), 1.0),
        ),
    ),
    (
        "the low-omega scheme beats the baseline on both segments (k_I = 4)",
        (
            (("ki_4", "low_omega", "step"), ("ki_4", "baseline", "step"), 1.0),
            (("ki_4", "low_omega", "sine"), ("ki_4", "baseline", "sine"), 1.0),
        ),
    ),
    (
        "the waterbed: raising k_I from 4 to 10 helps the baseline's sines and hurts its steps",
        (
            (("ki_10", "baseline", "sine"), ("ki_4", "baseline", "sine"), 1.0),
            (("ki_4", "baseline", "step"), ("ki_10", "baseline", "step"), 1.0),
        ),
    ),
    (
        "the high-omega scheme degrades sines at k_I = 10 (against itself at 4 and the baseline)",
        (
            (("ki_4", "high_omega", "sine"), ("ki_10", "high_omega", "sine"), 1.0),
            (("ki_10", "baseline", "sine"), ("ki_10", "high_omega", "sine"), 1.0),
        ),
    ),
)


def finding_cells(comparisons: tuple[Comparison, ...]) -> tuple[Cell, ...]:
    """The cells a finding compares, each once, in order."""
    out: list[Cell] = []
    for a, b, _ in comparisons:
        out += [c for c in (a, b) if c not in out]
    return tuple(out)


def _finding(
    text: str,
    comparisons: tuple[Comparison, ...],
    tables: dict[str, dict[str, dict[str, float]]],
    runs: dict[str, dict[str, dict[str, Any]]] | None,
) -> dict[str, Any]:
    cells = finding_cells(comparisons)
    why = []
    for key, scheme, seg in cells:
        label = f"{key}/{scheme}"
        status = (runs or {}).get(key, {}).get(scheme)
        if status is not None and status["diverged"]:
            when = status.get("stopped_at_s")
            at = f" at t = {when:.2f} s" if when is not None else ""
            msg = f"{label} diverged{at}"
        elif not math.isfinite(v := tables[key][scheme][seg]):
            msg = f"{label} {seg} RMSE is {v} (not measured)"
        else:
            continue
        if msg not in why:
            why.append(msg)
    out: dict[str, Any] = {"finding": text}
    if why:
        out |= {"reproduced": False, "status": FAILED, "why": "; ".join(why)}
    else:
        value = lambda c: tables[c[0]][c[1]][c[2]]  # noqa: E731
        ok = all(value(a) < factor * value(b) for a, b, factor in comparisons)
        out |= {"reproduced": ok, "status": REPRODUCED if ok else NOT_REPRODUCED}
    out["depends_on"] = [f"{k}/{s}/{g}" for k, s, g in cells]
    return out


def findings(
    tables: dict[str, dict[str, dict[str, float]]],
    runs: dict[str, dict[str, dict[str, Any]]] | None = None,
) -> list[dict[str, Any]]:
    """The paper's findings (FINDINGS), each with whether the twin reproduces it: ``status``
    "reproduced", "not reproduced", or "failed" (with ``why``) where a number it compares is not
    finite or its run diverged (``runs``: ``run_status`` per table and scheme); ``reproduced`` is
    True only for "reproduced"."""
    return [_finding(text, comps, tables, runs) for text, comps in FINDINGS]


def reduction(new: float, base: float) -> float:
    measured = math.isfinite(new) and math.isfinite(base) and base != 0
    return 1.0 - new / base if measured else math.nan


def _cell(value: float | None, status: dict[str, Any] | None) -> str:
    """A table value as measured, or why there is none (results.json holds null for both)."""
    if value is not None and math.isfinite(value):
        return f"{value:.3e}"
    return "diverged" if status is not None and status["diverged"] else "not measured"


MEASUREMENT = {
    "rmse": "the sensor's x1 against the reference as commanded (raw steps): the paper's",
    "rmse_true_x1": "the twin's true x1 against the commanded reference",
    "rmse_smoothed_reference": "the sensor's x1 against the smoothed reference the law tracks",
}


def results_markdown(results: dict[str, Any]) -> str:
    runs = results.get("runs", {})
    lines = [
        "# Tracking RMSE (rad) on the twin, beside the paper",
        "",
        f"Every table's RMSE is {MEASUREMENT['rmse']} measurement. The secondary table of each "
        f"k_I gives {MEASUREMENT['rmse_true_x1']}, and {MEASUREMENT['rmse_smoothed_reference']} "
        "(a quintic blend of 0.5 s per step, sines faded in).",
        "",
    ]
    for key, ki, schemes in RUNS:
        lines += [
            f"## k_I = {ki:g} (paper Table {'II' if key == 'ki_4' else 'III'})",
            "",
            "| segment | " + " | ".join(f"{s} (twin / paper)" for s in schemes) + " |",
            "| --- |" + " --- |" * len(schemes),
        ]
        for seg in SEGMENTS:
            cells = [
                f"{_cell(results['tables'][key][s][seg], runs.get(key, {}).get(s))} / "
                f"{PAPER[key][s][seg]:.3e}"
                for s in schemes
            ]
            lines.append(f"| {seg} | " + " | ".join(cells) + " |")
        lines.append("")
        sec = results.get("secondary")
        if sec:
            lines += [
                "Secondary: true x1 against the command / sensor x1 against the smoothed "
                "reference.",
                "",
                "| segment | " + " | ".join(schemes) + " |",
                "| --- |" + " --- |" * len(schemes),
            ]
            for seg in SEGMENTS:
                cells = [
                    " / ".join(
                        _cell(sec[score][key][s][seg], runs.get(key, {}).get(s))
                        for score in SECONDARY
                    )
                    for s in schemes
                ]
                lines.append(f"| {seg} | " + " | ".join(cells) + " |")
            lines.append("")
    # Only what did not run cleanly is listed: a diverged run and actuator saturation.
    notes = []
    for key, by in runs.items():
        for scheme, st in by.items():
            if st["diverged"]:
                at = st.get("stopped_at_s")
                when = f" at t = {at:.2f} s" if at is not None else ""
                notes.append(
                    f"- {key}/{scheme}: DIVERGED{when}, stopped after {st['samples']} samples"
                )
            elif st["saturated_fraction"] > 0:
                notes.append(
                    f"- {key}/{scheme}: the actuator saturated on "
                    f"{st['saturated_fraction']:.1%} of the samples"
                )
    if notes:
        lines += ["## Runs that diverged or saturated", "", *notes, ""]
    red = results["reductions"]
    lines += [
        "## Multi-modal sine RMSE reduction against the baseline",
        "",
        "| against | twin | paper |",
        "| --- | --- | --- |",
    ]
    for k in ("ki_4", "ki_10"):
        name = f"multi_modal_vs_baseline_sine_{k}"
        v = red[name]
        twin = f"{v:.1%}" if v is not None and math.isfinite(v) else "failed (not measured)"
        lines.append(
            f"| baseline {k.replace('ki_', 'k_I = ')} | {twin} | {PAPER['reductions'][name]:.1%} |"
        )
    lines += ["", "## The paper's findings on the twin", ""]
    for f in results["findings"]:
        status = f.get("status", REPRODUCED if f["reproduced"] else NOT_REPRODUCED)
        if status == FAILED:
            lines.append(f"- [ ] {f['finding']}: FAILED ({f['why']})")
        else:
            word = "reproduced" if status == REPRODUCED else "NOT reproduced"
            lines.append(f"- [{'x' if status == REPRODUCED else ' '}] {f['finding']}: {word}")
    est = results["estimators"]
    lines += [
        "",
        "## Estimators on the test trajectory (NRMSE of hat z against the twin's truth)",
        "",
        "Against z_true_rel (z_true less its branch-centred part, which hat R holds) and, in",
        "brackets, against the raw z_true.",
        "",
    ]
    for band, row in est.items():
        st = runs.get("ki_4", {}).get(band)
        rel, raw = row["nrmse_vs_true_z_rel"], row["nrmse_vs_true_z"]
        if st is not None and st["diverged"]:
            lines.append(f"- {band}: failed (its k_I = 4 run diverged)")
        elif all(v is not None and math.isfinite(v) for v in (rel, raw)):
            lines.append(f"- {band}: {rel:.3f} ({raw:.3f})")
        else:
            lines.append(f"- {band}: not measured (z_true is constant or not finite)")
    cfg = results["config"]
    lines += [
        "",
        f"Control rate {cfg['control_rate']:g} Hz, seed {cfg['seed']}, "
        f"{'quick' if cfg['quick'] else 'default'} profile, wall time {cfg['wall_s']:.0f} s.",
    ]
    return "\n".join(lines) + "\n"


def estimate_nrmse(z_hat: np.ndarray, z_true: np.ndarray) -> float:
    """srm.learn.targets.nrmse of an estimate, NaN where the true z is constant (no hysteresis)."""
    return nrmse(z_hat, z_true) if np.std(z_true) > 0 else math.nan


def run_tracking(
    params: SRMParams,
    out_dir: Path,
    *,
    quick: bool,
    seed: int,
    record: bool = True,
) -> dict[str, Any]:
    """Run every scheme, write results.json, results.md, the figures and the recording.

    The plant model, and the branch centre that z_true_rel is measured against, come from
    DIR/identification.json (refused when made with other parameters)."""
    from srm.experiments import figures
    from tqdm import tqdm

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    # DIR's stages must come from these parameters and this profile (--quick or not).
    remedy = f"srm reproduce --out {out_dir}{' --quick' if quick else ''}"
    plant, centre = files.load_identification(out_dir, params, quick=quick, remedy=remedy)
    # The loop runs at the sensor rate: the plant was identified and the LSTMs trained at it
    # (another rate is another parameter file, run through the whole pipeline).
    rate = params.sensor.rate
    cfg = TrackConfig(control_rate=rate, quick=quick, seed=seed)
    reference = cfg.reference()
    estimators = files.load_estimators(out_dir, params, quick=quick, remedy=remedy)
    from srm.experiments.record import RecordingPlant, record_run

    runs: dict[str, dict[str, ClosedLoopResult]] = {}
    recorded: tuple[ClosedLoopResult, RecordingPlant] | None = None
    jobs = [(key, ki, s) for key, ki, schemes in RUNS for s in schemes]
    header(
        f"track (paper V, Tables II-III, {'quick' if quick else 'default'} profile): "
        f"{len(jobs)} closed-loop runs of {reference.n / rate:g} s"
    )
    for key, ki, scheme in tqdm(jobs, desc="track", unit="run"):
        keep = record and key == "ki_4" and scheme == "multi_modal"
        result, loop_plant = run_scheme(
            params,
            plant,
            scheme,
            ki,
            reference,
            estimators,
            seed=seed,
            plant_cls=RecordingPlant if keep else TwinPlant,
        )
        runs.setdefault(key, {})[scheme] = result
        if keep:
            # keep: run_scheme built the plant with plant_cls=RecordingPlant
            recorded = (result, cast(RecordingPlant, loop_plant))
    tables = {key: {s: rmse_row(r) for s, r in by.items()} for key, by in runs.items()}
    secondary = {
        score: {key: {s: rmse_row(r, score) for s, r in by.items()} for key, by in runs.items()}
        for score in SECONDARY
    }
    statuses = {key: {s: run_status(r) for s, r in by.items()} for key, by in runs.items()}
    red = {
        f"multi_modal_vs_baseline_sine_{k}": reduction(
            tables["ki_4"]["multi_modal"]["sine"], tables[k]["baseline"]["sine"]
        )
        for k in ("ki_4", "ki_10")
    }
    # Against the part of z an estimator trained on eq. 5 can recover (BranchCentre) too.
    est_rows = {}
    for band in ("low_omega", "high_omega"):
        res = runs["ki_4"][band]
        est_rows[band] = {
            "nrmse_vs_true_z": estimate_nrmse(res.z_hat, res.z_true),
            "nrmse_vs_true_z_rel": estimate_nrmse(res.z_hat, res.z_true - centre(res.x1_true)),
        }
    results: dict[str, Any] = {
        "tables": tables,
        "secondary": secondary,
        "measurement": MEASUREMENT,
        "estimators": est_rows,
        "reductions": red,
        "findings": findings(tables, statuses),
        "diverged": [f"{k}/{s}" for k, by in runs.items() for s, r in by.items() if r.diverged],
        "runs": statuses,
        "paper": PAPER,
        "config": {
            "control_rate": rate,
            "quick": quick,
            "seed": seed,
            "params_digest": params.digest(),
            "reference_samples": reference.n,
            "segments": {s.name: [s.start, s.stop] for s in reference.segments},
            "wall_s": 0.0,
        },
    }
    results["config"]["wall_s"] = time.perf_counter() - t0
    # The tables first: a figure or the recording failing later leaves them complete.
    atomic_write_json(out_dir / files.RESULTS_JSON, _finite(results))
    md = results_markdown(results)
    atomic_write_text(out_dir / files.RESULTS_MD, md)
    with stage("track: figures (paper Figs. 3-7)"):
        figures.tracking_figures(out_dir, runs, reference, centre)
    if recorded is not None:
        result, loop_plant = recorded
        with stage(f"track: the rerun recording of ki_4/multi_modal, {out_dir / files.RECORDING}"):
            record_run(
                out_dir / files.RECORDING,
                model=cast(Twin, loop_plant.twin).model,
                result=result,
                history=loop_plant.history(),
                gamma=loop_plant.gamma,
                reference=reference,
            )
    return results


def headlines(results: dict[str, Any]) -> list[str]:
    """One line per headline number of results.json: the multi-modal sine RMSE reductions
    (twin and paper), each finding's status, and the runs that diverged."""
    lines = []
    for k in ("ki_4", "ki_10"):
        name = f"multi_modal_vs_baseline_sine_{k}"
        v = results["reductions"][name]
        twin = f"{v:.1%}" if v is not None and math.isfinite(v) else "failed (not measured)"
        lines.append(
            f"multi-modal sine RMSE reduction against the baseline at "
            f"{k.replace('ki_', 'k_I = ')}: {twin} (paper {PAPER['reductions'][name]:.1%})"
        )
    for f in results["findings"]:
        status = f.get("status", REPRODUCED if f["reproduced"] else NOT_REPRODUCED)
        why = f" ({f['why']})" if status == FAILED else ""
        lines.append(f"[{status}] {f['finding']}{why}")
    if results["diverged"]:
        lines.append(f"diverged: {', '.join(results['diverged'])}")
    return lines


def _finite(obj: Any) -> Any:
    """JSON has no infinity: a diverged run's RMSE is written as null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = Path(args.out)
    params = load_common_params(args)
    before = snapshot(out)
    results = run_tracking(params, out, quick=args.quick, seed=args.seed)
    summary(
        "track",
        out,
        before,
        elapsed=time.perf_counter() - t0,
        headlines=[*headlines(results), f"the tables: {out / files.RESULTS_MD}"],
    )
    return 0
