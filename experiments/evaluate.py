"""``srm evaluate``: the paper's evaluation as a reviewer would run it.

K seeds, each the whole pipeline with its own draws (identification, excitation data, network
initialisation, sensor noise); every cell a mean with a 95% interval; every paper finding a paired
test across seeds (srm.experiments.intervals); a reference suite beyond the paper's trajectory;
the causal classifier beside the offline one; the ablations (one LSTM on both bands' data, the
high-omega estimator alone, an oracle ceiling, no estimator) and Theorem 1's own law.

The tasks are a sweep: ``experiments/studies/evaluation.toml`` on the sweep engine (content-keyed,
resumable, local or on a cluster), so ``srm sweep experiments/studies/evaluation.toml`` computes
the same tasks; this module adds the statistics, ``evaluation.json``, ``evaluation.md`` and the
figures. The score is the paper's measurement (the sensor's x1 against the reference as
commanded); the true-x1 and smoothed-reference scores stand beside it.
"""

from __future__ import annotations

import argparse
import math
import time
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from srm.experiments import intervals as st
from srm.experiments import sweep
from srm.experiments.cli import add_profile
from srm.experiments.progress import snapshot, stage, summary
from srm.experiments.track import FINDINGS, MEASUREMENT, PAPER, VARIANTS, finding_cells
from srm.twin.atomic import atomic_write_json, atomic_write_text

SPEC = Path(__file__).resolve().parent / "studies" / "evaluation.toml"
EVALUATION_JSON = "evaluation.json"
EVALUATION_MD = "evaluation.md"
FORMAT = "srm-evaluation/1"
SCORES = ("rmse", "rmse_true_x1", "rmse_smoothed_reference")  # ClosedLoopResult.scores
TABLE_KI = {"ki_4": 4.0, "ki_10": 10.0}  # the paper's Tables II and III
SUITE_KI = 4.0  # the suite, the ablations and the robustness draws run at the paper's k_I = 4
ABLATIONS = (
    "baseline",  # no estimator: integral action only
    "high_omega",  # the high-omega estimator alone
    "mixed",
    "multi_modal",
    "multi_modal_causal",
    "multi_modal_realtime",
    "multi_band",
    "frequency_aware",
    "oracle",
    "oracle_element",
    "baseline_lyapunov",
)
DEFAULT_SEEDS = 5


# ------------------------------------------------------------------------------------------------
# The spec


def evaluation_spec(
    seeds: int = DEFAULT_SEEDS,
    *,
    quick: bool = False,
    profile: str = "lab",
    params: str | None = None,
    sets: Sequence[str] = (),
    path: str | Path = SPEC,
) -> sweep.Spec:
    """The evaluation's sweep spec with seeds 0..K-1 and the twin of ``profile``/``params``."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 2 <= seeds <= 100:
        raise ValueError(
            f"--seeds must be an integer in [2, 100] (an interval needs 2), got {seeds}"
        )
    path = Path(path)
    raw = tomllib.loads(path.read_text())
    raw["seeds"] = list(range(seeds))
    raw["profile"] = profile
    if params is not None:
        raw["params"] = str(Path(params).resolve())
    if sets:
        raw["set"] = list(sets)
    over = raw.get("quick", {})
    over.pop("seeds", None)  # --seeds decides, with --quick too
    return sweep.parse_spec(raw, path=path, quick=quick)


# ------------------------------------------------------------------------------------------------
# From the table of task rows to the statistics


def _ki_key(k_i: float) -> str:
    return f"ki_{k_i:g}"


class Cells:
    """Seed-ordered values of every evaluate row: (reference, scheme, k_i, column) -> [v per seed].

    A row that failed or is missing, or a diverged run, gives None for its seed: never dropped."""

    def __init__(self, table_rows: Iterable[dict[str, Any]], seeds: Sequence[int]) -> None:
        self.seeds = tuple(seeds)
        self.rows: dict[tuple[str, str, float, int], dict[str, Any]] = {}
        self.meta: dict[str, dict[str, Any]] = {}
        self.perturbed: list[dict[str, Any]] = []  # the robustness draws, kept apart
        for r in table_rows:
            if r.get("kind") != "evaluate":
                continue
            if r.get("perturbation"):
                self.perturbed.append(r)
                continue
            key = (r["reference"], r["scheme"], float(r["k_i"]), int(r["seed"]))
            self.rows[key] = r
            self.meta.setdefault(r["reference"], {"family": r["family"]})
            if r.get("frequency_hz") is not None:
                self.meta[r["reference"]]["frequency_hz"] = float(r["frequency_hz"])

    def values(self, reference: str, scheme: str, k_i: float, column: str) -> list[float | None]:
        out: list[float | None] = []
        for seed in self.seeds:
            r = self.rows.get((reference, scheme, float(k_i), seed))
            ok = r is not None and r.get("status") == "ok" and not r.get("diverged")
            v = r.get(column) if ok and r is not None else None
            out.append(None if v is None or not math.isfinite(float(v)) else float(v))
        return out

    def has(self, reference: str, scheme: str, k_i: float) -> bool:
        return any((reference, scheme, float(k_i), s) in self.rows for s in self.seeds)

    def references(self, family: str | None = None) -> list[str]:
        return [n for n, m in self.meta.items() if family is None or m["family"] == family]

    def schemes(self) -> list[str]:
        found = {k[1] for k in self.rows}
        return [s for s in sweep.SCHEME_BANDS if s in found]

    def health(self) -> dict[str, dict[str, Any]]:
        """Per scheme: runs, diverged, failed (a task error), mean saturated fraction."""
        out: dict[str, dict[str, Any]] = {}
        for (_, scheme, _, _), r in self.rows.items():
            h = out.setdefault(scheme, {"runs": 0, "diverged": 0, "failed": 0, "saturated": []})
            h["runs"] += 1
            if r.get("status") != "ok":
                h["failed"] += 1
            elif r.get("diverged"):
                h["diverged"] += 1
            if r.get("saturated_fraction") is not None:
                h["saturated"].append(float(r["saturated_fraction"]))
        for h in out.values():
            sat = h.pop("saturated")
            h["mean_saturated_fraction"] = float(np.mean(sat)) if sat else None
        return out


def _column(score: str, segment: str) -> str:
    return score if segment == "all" else f"{score}_{segment}"


def _segments(cells: Cells, reference: str) -> list[str]:
    cols = {c for r in cells.rows.values() if r["reference"] == reference for c in r}
    return ["all"] + [s for s in ("step", "sine") if f"rmse_{s}" in cols]


def _family_mean(cells: Cells, refs: Sequence[str], scheme: str, k_i: float) -> list[float | None]:
    """Per seed, the mean RMSE over a family's references (None if any of them is missing)."""
    per_ref = [cells.values(ref, scheme, k_i, "rmse") for ref in refs]
    out: list[float | None] = []
    for j in range(len(cells.seeds)):
        vs = [p[j] for p in per_ref]
        got = [v for v in vs if v is not None]
        out.append(float(np.mean(got)) if len(got) == len(vs) else None)
    return out


def summarise(spec: sweep.Spec, table_rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """evaluation.json from the sweep's task rows (pure: the statistics of what was measured)."""
    cells = Cells(table_rows, spec.seeds)
    combined = cells.references("combined")
    paper_ref = combined[0] if combined else None
    out: dict[str, Any] = {
        "format": FORMAT,
        "measurement": MEASUREMENT,
        "statistics": {
            "level": st.LEVEL,
            "interval": "Student t over seeds: mean +- t(0.975, n - 1) s / sqrt(n)",
            "findings": "paired t interval of a - factor b over seeds; reproduced when it lies "
            "below 0, contradicted when above, not resolved when it contains 0; any non-finite "
            "value fails it",
        },
        "seeds": list(spec.seeds),
        "profile": spec.profile,
        "params_digest": spec.base_params().digest(),
        "quick": spec.quick,
        "paper_reference": paper_ref,
    }
    # Every cell
    out["cells"] = [
        {
            "reference": ref,
            "family": cells.meta[ref]["family"],
            "scheme": scheme,
            "k_i": k_i,
            "segment": seg,
            "score": score,
            "values": cells.values(ref, scheme, k_i, _column(score, seg)),
            **st.mean_interval(cells.values(ref, scheme, k_i, _column(score, seg))).to_dict(),
        }
        for (ref, scheme, k_i) in sorted({k[:3] for k in cells.rows})
        for seg in _segments(cells, ref)
        for score in SCORES
    ]
    # The paper's Tables II-III on its trajectory
    tables: dict[str, Any] = {}
    if paper_ref is not None:
        for key, k_i in TABLE_KI.items():
            for scheme in cells.schemes():
                if not cells.has(paper_ref, scheme, k_i):
                    continue
                tables.setdefault(key, {})[scheme] = {
                    seg: {
                        score: st.mean_interval(
                            cells.values(paper_ref, scheme, k_i, _column(score, seg))
                        ).to_dict()
                        for score in SCORES
                    }
                    for seg in ("step", "sine", "all")
                }
    out["tables"] = tables

    # The paper's findings, paired over seeds (no paper trajectory: every value not measured)
    def paper(cell: tuple[str, str, str]) -> list[float | None]:
        key, scheme, seg = cell
        if paper_ref is None:
            return [None] * len(spec.seeds)
        return cells.values(paper_ref, scheme, TABLE_KI[key], _column("rmse", seg))

    found = []
    for text, comparisons in FINDINGS:
        comps = []
        for a, b, factor in comparisons:
            c = st.paired_less(paper(a), paper(b), factor=factor)
            comps.append({"a": "/".join(a), "b": "/".join(b), "factor": factor, **c.to_dict()})
        status = st.combine([c["status"] for c in comps])
        found.append(
            {
                "finding": text,
                "status": status,
                "reproduced": status == st.REPRODUCED,
                "comparisons": comps,
                "depends_on": ["/".join(c) for c in finding_cells(comparisons)],
            }
        )
    out["findings"] = found
    # The reference suite: per family, per scheme, at the paper's k_I = 4
    families: dict[str, Any] = {}
    for family in dict.fromkeys(m["family"] for m in cells.meta.values()):
        if family == "combined":
            continue
        refs = cells.references(family)
        by_scheme = {}
        for scheme in cells.schemes():
            if not all(cells.has(r, scheme, SUITE_KI) for r in refs):
                continue
            vals = _family_mean(cells, refs, scheme, SUITE_KI)
            entry = {"rmse": st.mean_interval(vals).to_dict()}
            if scheme != "multi_modal" and all(cells.has(r, "multi_modal", SUITE_KI) for r in refs):
                mm = _family_mean(cells, refs, "multi_modal", SUITE_KI)
                entry["minus_multi_modal"] = st.paired_less(vals, mm).to_dict()
            by_scheme[scheme] = entry
        families[family] = {"references": refs, "schemes": by_scheme}
    out["families"] = families
    # RMSE against the sine frequency, and the bandwidth each scheme tracks within the bound
    bound = spec.evaluate["bound"]
    sines = sorted(cells.references("sine"), key=lambda r: cells.meta[r]["frequency_hz"])
    freq: dict[str, Any] = {}
    for scheme in cells.schemes():
        pts = [
            {
                "frequency_hz": cells.meta[r]["frequency_hz"],
                **st.mean_interval(cells.values(r, scheme, SUITE_KI, "rmse")).to_dict(),
            }
            for r in sines
            if cells.has(r, scheme, SUITE_KI)
        ]
        if not pts:
            continue
        tracked = None
        for p in pts:  # the highest frequency up to which every mean stays below the bound
            if p["mean"] is None or p["mean"] >= bound:
                break
            tracked = p["frequency_hz"]
        freq[scheme] = {"points": pts, "bandwidth_hz": tracked}
    out["frequency"] = {"bound": bound, "schemes": freq}
    # Ablations on the paper's trajectory at k_I = 4, each against the multi-modal scheme
    abl: dict[str, Any] = {}
    if paper_ref is not None:
        for scheme in ABLATIONS:
            if not cells.has(paper_ref, scheme, SUITE_KI):
                continue
            row = {}
            for seg in ("step", "sine", "all"):
                v = cells.values(paper_ref, scheme, SUITE_KI, _column("rmse", seg))
                mm = cells.values(paper_ref, "multi_modal", SUITE_KI, _column("rmse", seg))
                row[seg] = {
                    "rmse": st.mean_interval(v).to_dict(),
                    "minus_multi_modal": None
                    if scheme == "multi_modal"
                    else st.paired_less(v, mm).to_dict(),
                }
            abl[scheme] = {"what": _what(scheme), "segments": row}
    out["ablations"] = abl
    out["robustness"] = _robustness(cells)
    out["health"] = cells.health()
    return out


def _what(scheme: str) -> str:
    base = {
        "baseline": "no estimator: the baseline law's integral action only",
        "low_omega": "the low-omega LSTM alone",
        "high_omega": "the high-omega LSTM alone",
        "multi_modal": "the paper's multi-modal switch, offline STFT classifier",
    }
    return base.get(scheme) or VARIANTS.get(scheme, scheme)


def _robustness(cells: Cells) -> dict[str, Any]:
    """Per perturbation group and scheme: the RMSE over every (seed, draw), diverged counted."""
    groups: dict[str, dict[str, list[float | None]]] = {}
    saturated: dict[tuple[str, str], int] = {}
    for r in cells.perturbed:
        group, scheme = r["perturbation"], r["scheme"]
        if (r.get("saturated_fraction") or 0.0) > 0.0:
            saturated[group, scheme] = saturated.get((group, scheme), 0) + 1
        v = None
        if r.get("status") == "ok" and not r.get("diverged") and r.get("rmse") is not None:
            v = float(r["rmse"])
        groups.setdefault(group, {}).setdefault(scheme, []).append(v)
    out: dict[str, Any] = {}
    for group, by in groups.items():
        out[group] = {}
        for scheme, vs in by.items():
            ok = np.array([v for v in vs if v is not None])
            out[group][scheme] = {
                "runs": len(vs),
                "not_finished": sum(v is None for v in vs),
                "saturated": saturated.get((group, scheme), 0),  # runs that hit the limit
                "median": float(np.median(ok)) if ok.size else None,
                "p10": float(np.percentile(ok, 10)) if ok.size else None,
                "p90": float(np.percentile(ok, 90)) if ok.size else None,
                "values": vs,
            }
    return out


# ------------------------------------------------------------------------------------------------
# Stability and classifier facts that need no closed-loop run


def theorem1_sliding(k_P: float, k_D: float, Q: Sequence[float] = (1.0, 0.0, 0.0, 1.0)) -> dict:
    """Theorem 1's s = B^T P e = p12 e1 + p22 e2 for ``Q`` (row-major), and its e1 weight bound.

    From A^T P + P A + Q = 0 with A = [[0, 1], [-k_P, -k_D]]: p12 = q11 / (2 k_P) and
    p22 = (2 p12 + q22) / (2 k_D), so p12 / p22 = 2 k_D p12 / (2 p12 + q22) < k_D for every
    Q > 0 (q22 > 0). The paper's s = e2 + 100 e1 has weight 100: with k_D = 1 no Q > 0 gives it.
    """
    from srm.control.baseline import lyapunov_P

    p = lyapunov_P(k_P, k_D, np.reshape(np.asarray(Q, float), (2, 2)))
    return {
        "k_P": float(k_P),
        "k_D": float(k_D),
        "Q": [float(q) for q in Q],
        "P": p.tolist(),
        "s_weights": [float(p[1, 0]), float(p[1, 1])],
        "e1_weight_ratio": float(p[1, 0] / p[1, 1]),
        "ratio_bound": float(k_D),
        "paper_ratio": 100.0,
        "paper_form_possible": 100.0 < float(k_D),
    }


# The three classifiers of control.multimodal.CLASSIFIERS, as classification_delay and
# suite_mislabel_rates name them.
CLASSIFIER_METHODS = {
    "offline": ("stft", False),
    "causal": ("stft", True),
    "realtime": ("desa", True),
}


def classifier_delays(rate: float) -> dict[str, Any]:
    """Each classifier's worst switching delays (s, footnote 1) and its mislabelled fraction of
    the samples of control.classifier.mislabel_suite (references labelled by construction)."""
    from srm.control.classifier import classification_delay, suite_mislabel_rates

    out = {}
    for name, (method, causal) in CLASSIFIER_METHODS.items():
        d = classification_delay(rate=rate, causal=causal, method=method)
        rates = suite_mislabel_rates(rate=rate, method=method, causal=causal)
        out[name] = {
            "step_to_sine_s": d.step_to_sine,
            "sine_to_step_s": d.sine_to_step,
            "mislabelled": rates["overall"],
        }
    return out


# ------------------------------------------------------------------------------------------------
# The report


def _iv(d: dict[str, Any] | None, fmt: str = ".4f") -> str:
    return "-" if d is None else st.interval_text(d, fmt)


# A comparison that is not a paper finding ("a < b" against the multi-modal scheme) says which
# side is lower, not whether the paper is reproduced.
SIDE = {st.REPRODUCED: "lower", st.CONTRADICTED: "higher", st.NOT_RESOLVED: "not resolved"}


def _diff(c: dict[str, Any] | None, *, finding: bool = True) -> str:
    if c is None:
        return "-"
    word = c["status"] if finding else SIDE.get(c["status"], c["status"])
    return f"{_iv(c['difference'], '+.4f')} ({word})"


def lead(ev: dict[str, Any]) -> str:
    """One paragraph: what holds and what does not (from the findings and the suite)."""
    f = ev["findings"]
    by = {
        s: [x["finding"] for x in f if x["status"] == s]
        for s in (st.REPRODUCED, st.CONTRADICTED, st.NOT_RESOLVED, st.FAILED)
    }
    n = len(ev["seeds"])
    parts = [
        f"Over {n} seeds on the {ev['profile']} twin, scored as the paper scores (the sensor's "
        f"x1 against the commanded reference), {len(by[st.REPRODUCED])} of {len(f)} of the "
        "paper's findings are reproduced (the 95% paired interval excludes zero in the paper's "
        f"direction), {len(by[st.CONTRADICTED])} are contradicted (it excludes zero the other "
        f"way), {len(by[st.NOT_RESOLVED])} are not resolved and {len(by[st.FAILED])} failed."
    ]
    if by[st.REPRODUCED]:
        parts.append("Reproduced: " + "; ".join(by[st.REPRODUCED]) + ".")
    if by[st.CONTRADICTED]:
        parts.append("Contradicted: " + "; ".join(by[st.CONTRADICTED]) + ".")
    wins = []
    for family, fam in ev["families"].items():
        means = {
            s: e["rmse"]["mean"]
            for s, e in fam["schemes"].items()
            if e["rmse"]["mean"] is not None and not s.startswith("oracle")
        }
        if means:
            wins.append(f"{family}: {min(means, key=means.__getitem__)}")
    if wins:
        parts.append(
            "Lowest mean RMSE per reference family (oracle aside): " + ", ".join(wins) + "."
        )
    return " ".join(parts)


def evaluation_markdown(ev: dict[str, Any]) -> str:
    lines = [
        "# Evaluation on the twin",
        "",
        lead(ev),
        "",
        f"Every cell is the mean over seeds {ev['seeds']} with its {st.LEVEL:.0%} t interval, "
        f"of {MEASUREMENT['rmse']} measurement (rad). {ev['statistics']['findings'].capitalize()}."
        f" Profile `{ev['profile']}`{' (quick)' if ev['quick'] else ''}, parameters "
        f"{ev['params_digest']}.",
        "",
    ]
    for key, by in ev["tables"].items():
        schemes = list(by)
        lines += [
            f"## The paper's trajectory, k_I = {TABLE_KI[key]:g} (paper Table "
            f"{'II' if key == 'ki_4' else 'III'}; reference `{ev['paper_reference']}`)",
            "",
            "| scheme | step | sine | all | paper step / sine / all |",
            "| --- | --- | --- | --- | --- |",
        ]
        for s in schemes:
            p = PAPER.get(key, {}).get(s)
            paper = " / ".join(f"{p[g]:.3f}" for g in ("step", "sine", "all")) if p else "-"
            cells = [_iv(by[s][g]["rmse"]) for g in ("step", "sine", "all")]
            lines.append(f"| {s} | " + " | ".join(cells) + f" | {paper} |")
        lines += [
            "",
            "Secondary, all samples: true x1 against the command / sensor x1 against the smoothed "
            "reference.",
            "",
            "| scheme | true x1 | smoothed reference |",
            "| --- | --- | --- |",
        ]
        for s in schemes:
            a = by[s]["all"]
            lines.append(
                f"| {s} | {_iv(a['rmse_true_x1'])} | {_iv(a['rmse_smoothed_reference'])} |"
            )
        lines.append("")
    lines += ["## The paper's findings, paired over seeds", ""]
    for x in ev["findings"]:
        mark = "x" if x["status"] == st.REPRODUCED else " "
        lines.append(f"- [{mark}] {x['finding']}: **{x['status']}**")
        for c in x["comparisons"]:
            lines.append(f"  - {c['a']} - {c['factor']:g} x {c['b']}: {_diff(c)}")
    lines.append("")
    if ev["families"]:
        lines += [
            f"## The reference suite (k_I = {SUITE_KI:g}): mean RMSE per family",
            "",
            "Each family's RMSE is the mean over its references, per seed; in brackets the "
            "paired difference against the multi-modal scheme.",
            "",
        ]
        schemes = list(dict.fromkeys(s for f in ev["families"].values() for s in f["schemes"]))
        lines += ["| family | " + " | ".join(schemes) + " |", "| --- |" + " --- |" * len(schemes)]
        for family, fam in ev["families"].items():
            row = []
            for s in schemes:
                e = fam["schemes"].get(s)
                if e is None:
                    row.append("-")
                    continue
                d = e.get("minus_multi_modal")
                extra = f" ({_iv(d['difference'], '+.3f')})" if d else ""
                row.append(_iv(e["rmse"], ".3f") + extra)
            lines.append(f"| {family} | " + " | ".join(row) + " |")
        lines += [
            "",
            "References: "
            + "; ".join(f"{fam}: {', '.join(f['references'])}" for fam, f in ev["families"].items())
            + ".",
            "",
        ]
    fr = ev["frequency"]
    if fr["schemes"]:
        lines += [
            f"## Tracked bandwidth (sines, RMSE below {fr['bound']:g} rad)",
            "",
            "| scheme | bandwidth (Hz) |",
            "| --- | --- |",
        ]
        for s, e in fr["schemes"].items():
            bw = e["bandwidth_hz"]
            lines.append(f"| {s} | {'none' if bw is None else f'{bw:g}'} |")
        lines.append("")
    if ev["ablations"]:
        lines += [
            f"## Ablations on the paper's trajectory (k_I = {SUITE_KI:g})",
            "",
            "| scheme | what | all | minus multi-modal (all) |",
            "| --- | --- | --- | --- |",
        ]
        for s, a in ev["ablations"].items():
            seg = a["segments"]["all"]
            lines.append(
                f"| {s} | {a['what']} | {_iv(seg['rmse'])} | "
                f"{_diff(seg['minus_multi_modal'], finding=False)} |"
            )
        lines.append("")
    cl = ev.get("classifier")
    if cl:
        lines += [
            "## The classifiers (footnote 1): worst switching delay, mislabelled samples",
            "",
            "Offline: the paper's STFT, centred window; causal: the same STFT over the past 8 s; "
            "realtime: `detect_modes` (the reference's instantaneous frequency by DESA, a dwell "
            "past the step blend). Mislabelled: the fraction of the samples of "
            "`mislabel_suite` (steps held 2-20 s, sines of 0.05-0.3 Hz, alternating blocks, "
            "the paper's trajectory) given the wrong mode.",
            "",
            "| classifier | step to sine (s) | sine to step (s) | mislabelled |",
            "| --- | --- | --- | --- |",
            *(
                f"| {k} | {v['step_to_sine_s']:.2f} | {v['sine_to_step_s']:.2f} | "
                + (f"{v['mislabelled']:.3f} |" if "mislabelled" in v else "- |")
                for k, v in cl.items()
            ),
            "",
        ]
    th = ev.get("theorem1")
    if th:
        lines += [
            "## Theorem 1's sliding variable",
            "",
            "Theorem 1 takes s = B^T P e with A^T P + P A + Q = 0, Q > 0. With A = [[0, 1], "
            "[-k_P, -k_D]], p12 = q11 / (2 k_P) and p22 = (2 p12 + q22) / (2 k_D), so the weight "
            "of e1 relative to e2 is p12 / p22 = 2 k_D p12 / (2 p12 + q22) < k_D for every Q > 0. "
            f"At the paper's k_D = {th['k_D']:g} it is below {th['ratio_bound']:g}: the "
            f"experiments' s = e2 + 100 e1 is not of the theorem's form for any Q > 0, so the "
            "theorem does not cover the experiments as run. With Q = I, s = "
            f"{th['s_weights'][0]:.3g} e1 + {th['s_weights'][1]:.3g} e2 (ratio "
            f"{th['e1_weight_ratio']:.2g}); that law is the `baseline_lyapunov` row above.",
            "",
        ]
    if ev["robustness"]:
        lines += ["## Robustness on perturbed twins (estimators from the nominal twin)", ""]
        for group, by in ev["robustness"].items():
            lines += [
                f"### {group}",
                "",
                "| scheme | runs | not finished | saturated | median [p10, p90] |",
                "| --- | --- | --- | --- | --- |",
            ]
            for s, e in by.items():
                med = (
                    "-"
                    if e["median"] is None
                    else f"{e['median']:.4f} [{e['p10']:.4f}, {e['p90']:.4f}]"
                )
                lines.append(
                    f"| {s} | {e['runs']} | {e['not_finished']} | {e['saturated']} | {med} |"
                )
            lines.append("")
    lines += [
        "## Runs",
        "",
        "| scheme | runs | diverged | failed | mean saturated |",
        "| --- | --- | --- | --- | --- |",
    ]
    for s, h in ev["health"].items():
        sat = h["mean_saturated_fraction"]
        lines.append(
            f"| {s} | {h['runs']} | {h['diverged']} | {h['failed']} | "
            f"{'-' if sat is None else f'{sat:.1%}'} |"
        )
    return "\n".join(lines) + "\n"


def evaluation_figures(ev: dict[str, Any], out: Path) -> list[Path]:
    """Bars with intervals per scheme and family; RMSE against frequency; robustness spreads."""
    plt = sweep._plt()
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    paths = []
    fams = ev["families"]
    if ev["tables"].get("ki_4"):
        fams = {
            "paper trajectory": {
                "schemes": {s: {"rmse": v["all"]["rmse"]} for s, v in ev["tables"]["ki_4"].items()}
            }
        } | fams
    if fams:
        schemes = list(dict.fromkeys(s for f in fams.values() for s in f["schemes"]))
        fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(fams) + 2), 4.0))
        width = 0.8 / max(1, len(schemes))
        for j, s in enumerate(schemes):
            xs, ys, lo, hi = [], [], [], []
            for i, f in enumerate(fams.values()):
                e = f["schemes"].get(s)
                if e is None or not e["rmse"]["finite"]:
                    continue
                xs.append(i + (j - (len(schemes) - 1) / 2) * width)
                ys.append(e["rmse"]["mean"])
                lo.append(e["rmse"]["mean"] - e["rmse"]["lo"])
                hi.append(e["rmse"]["hi"] - e["rmse"]["mean"])
            ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=s)
        ax.set_xticks(range(len(fams)), list(fams), rotation=20)
        ax.set_ylabel("RMSE (rad), mean and 95% interval")
        ax.set_title(f"sensor x1 against the command, {len(ev['seeds'])} seeds (k_I = 4)")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        paths.append(sweep._save(fig, figs / "evaluation_families.png"))
    fr = ev["frequency"]["schemes"]
    if fr:
        fig, ax = plt.subplots(figsize=(6.5, 4.0))
        for s, e in fr.items():
            pts = [p for p in e["points"] if p["finite"]]
            if not pts:
                continue
            f = [p["frequency_hz"] for p in pts]
            ax.errorbar(
                f,
                [p["mean"] for p in pts],
                yerr=[[p["mean"] - p["lo"] for p in pts], [p["hi"] - p["mean"] for p in pts]],
                marker="o",
                capsize=2,
                label=s,
            )
        ax.axhline(ev["frequency"]["bound"], color="k", lw=0.8, ls="--", label="bound")
        ax.set_xscale("log")
        ticks = sorted({p["frequency_hz"] for e in fr.values() for p in e["points"]})
        ax.set_xticks(ticks, [f"{f:g}" for f in ticks], fontsize=7)
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel("sine frequency (Hz)")
        ax.set_ylabel("RMSE (rad), mean and 95% interval")
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(sweep._save(fig, figs / "evaluation_frequency.png"))
    rob = ev["robustness"]
    if rob:
        fig, axes = plt.subplots(1, len(rob), figsize=(3.2 * len(rob) + 1, 3.6), squeeze=False)
        for ax, (group, by) in zip(axes[0], rob.items(), strict=True):
            names = list(by)
            data = [[v for v in by[s]["values"] if v is not None] or [math.nan] for s in names]
            ax.boxplot(data)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=45, fontsize=7)
            ax.set_title(group, fontsize=9)
        axes[0][0].set_ylabel("RMSE (rad)")
        fig.tight_layout()
        paths.append(sweep._save(fig, figs / "evaluation_robustness.png"))
    return paths


def run_evaluation(
    spec: sweep.Spec,
    out_dir: str | Path,
    *,
    cluster: str = "local",
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Compute what is missing on the sweep engine, then write evaluation.json, .md, figures."""
    out = Path(out_dir)
    graph = sweep.build_graph(spec)
    run = sweep.run_sweep(
        spec, out, cluster=cluster, workers=workers, progress=progress, graph=graph
    )
    with stage("evaluate: statistics, evaluation.json, evaluation.md, figures"):
        ev = summarise(spec, sweep.rows(graph, out))
        rate = spec.base_params().sensor.rate
        ev["classifier"] = classifier_delays(rate)
        from srm.control.baseline import BaselineGains

        g = BaselineGains()
        ev["theorem1"] = theorem1_sliding(g.k_P, g.k_D, g.Q)
        ev["tasks"] = {
            "computed": len(run.computed),
            "reused": len(run.reused),
            "failed": len(run.failed),
            "wall_s": run.wall_s,
        }
        atomic_write_json(out / EVALUATION_JSON, ev)
        atomic_write_text(out / EVALUATION_MD, evaluation_markdown(ev))
        evaluation_figures(ev, out)
    return ev


# ------------------------------------------------------------------------------------------------
# The command


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument(
        "--seeds",
        type=int,
        default=DEFAULT_SEEDS,
        help=f"seeds 0..K-1, each the whole pipeline (default {DEFAULT_SEEDS})",
    )
    parser.add_argument("--quick", action="store_true", help="small profile for tests")
    add_profile(parser)
    parser.add_argument("--params", default=None, help="parameter file (default models/srm.toml)")
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="K=V",
        help="override one parameter, e.g. --set material.youngs_modulus=4.5e5",
    )
    parser.add_argument(
        "--cluster", default="local", help="local (default), tcp://HOST:8786 or slurm, as srm sweep"
    )
    parser.add_argument("--workers", type=int, default=None, help="local: worker processes")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    spec = evaluation_spec(
        args.seeds, quick=args.quick, profile=args.profile, params=args.params, sets=args.sets
    )
    out = Path(args.out)
    before = snapshot(out)
    ev = run_evaluation(
        spec, out, cluster=args.cluster, workers=args.workers, progress=not args.no_progress
    )
    counts = {
        s: sum(f["status"] == s for f in ev["findings"])
        for s in (st.REPRODUCED, st.CONTRADICTED, st.NOT_RESOLVED, st.FAILED)
    }
    summary(
        "evaluate",
        out,
        before,
        elapsed=time.perf_counter() - t0,
        headlines=[
            ", ".join(f"{n} {s}" for s, n in counts.items()) + " of the paper's findings",
            f"the report: {out / EVALUATION_MD}",
        ],
    )
    return 1 if ev["tasks"]["failed"] else 0
