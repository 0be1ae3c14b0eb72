"""``srm evaluate``: the quick profile end to end on a 2-worker LocalCluster, findings that a value
not measured can never make "reproduced", and Theorem 1's sliding-variable condition."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from srm.experiments import evaluate, intervals
from srm.experiments.cli import main
from srm.experiments.track import FINDINGS


def _rows(spec, value, *, diverged=frozenset(), failed=frozenset()):
    """Synthetic task rows of the paper trajectory: value(scheme, k_i, segment, seed) -> RMSE."""
    rows = []
    for seed in spec.seeds:
        for scheme in ("baseline", "low_omega", "high_omega", "multi_modal"):
            for k_i in (4.0, 10.0):
                row = {
                    "kind": "evaluate",
                    "status": "failed" if (scheme, seed) in failed else "ok",
                    "reference": "paper",
                    "family": "combined",
                    "scheme": scheme,
                    "k_i": k_i,
                    "seed": seed,
                    "diverged": (scheme, seed) in diverged,
                    "saturated_fraction": 0.0,
                }
                for score in evaluate.SCORES:
                    for seg in ("all", "step", "sine"):
                        col = score if seg == "all" else f"{score}_{seg}"
                        row[col] = None if row["diverged"] else value(scheme, k_i, seg, seed)
                rows.append(row)
    return rows


def _paper_like(scheme, k_i, seg, seed):
    # every paper finding holds by a wide margin, with a little seed-to-seed noise
    base = {"step": 0.150, "sine": 0.060, "all": 0.110}[seg] * (1 + 0.01 * seed)
    table = {
        ("baseline", 4.0): {"step": 1.0, "sine": 1.0},
        ("baseline", 10.0): {"step": 1.1, "sine": 0.9},
        ("low_omega", 4.0): {"step": 0.95, "sine": 0.85},
        ("high_omega", 4.0): {"step": 1.2, "sine": 0.6},
        ("high_omega", 10.0): {"step": 1.3, "sine": 2.0},
        ("multi_modal", 4.0): {"step": 1.0, "sine": 0.5},
    }.get((scheme, k_i), {"step": 1.0, "sine": 1.0})
    return base * table.get(seg, 1.0)


def test_paper_like_numbers_reproduce_every_finding():
    spec = evaluate.evaluation_spec(4, quick=True)
    ev = evaluate.summarise(spec, _rows(spec, _paper_like))
    assert [f["status"] for f in ev["findings"]] == [intervals.REPRODUCED] * len(FINDINGS)
    assert ev["tables"]["ki_4"]["multi_modal"]["sine"]["rmse"]["finite"]


@pytest.mark.parametrize("bad", ["diverged", "failed", "nan", "inf"])
def test_a_value_not_measured_is_never_reproduced(bad):
    spec = evaluate.evaluation_spec(4, quick=True)
    one = {("multi_modal", 2)}

    def value(scheme, k_i, seg, seed):
        v = _paper_like(scheme, k_i, seg, seed)
        if (scheme, seed) in one and bad in ("nan", "inf"):
            return math.nan if bad == "nan" else math.inf
        return v

    rows = _rows(
        spec,
        value,
        diverged=one if bad == "diverged" else frozenset(),
        failed=one if bad == "failed" else frozenset(),
    )
    ev = evaluate.summarise(spec, rows)
    for f in ev["findings"]:
        uses_mm = any("multi_modal" in d for d in f["depends_on"])
        assert f["status"] == (intervals.FAILED if uses_mm else intervals.REPRODUCED)
        assert f["reproduced"] is (not uses_mm)
    md = evaluate.evaluation_markdown(ev)
    assert "**failed**" in md and "nan" not in md and "inf" not in md


def test_theorem1_cannot_give_the_papers_sliding_variable():
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = rng.normal(size=(2, 2))
        q = m @ m.T + 1e-6 * np.eye(2)
        for k_d in (0.5, 1.0, 3.0):
            th = evaluate.theorem1_sliding(1.0e3, k_d, q.ravel().tolist())
            assert 0 < th["e1_weight_ratio"] < k_d
    # approached from below as q22 -> 0 with q11 large (p12 / p22 -> k_D)
    th = evaluate.theorem1_sliding(1.0e3, 1.0, [1.0e6, 0.0, 0.0, 1.0e-6])
    assert th["e1_weight_ratio"] == pytest.approx(1.0, rel=1e-6)
    assert not evaluate.theorem1_sliding(1.0e3, 1.0)["paper_form_possible"]


def test_bad_seed_counts_are_refused():
    for k in (1, 0, 101):
        with pytest.raises(ValueError, match=r"--seeds must be an integer in \[2, 100\]"):
            evaluate.evaluation_spec(k)


@pytest.mark.slow
def test_the_quick_evaluation_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "ev"
    args = ["evaluate", "--quick", "--seeds", "2", "--out", str(out), "--no-progress"]
    rc = main([*args, "--workers", "2"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert f"{out / 'tasks'}/ (" in printed and "result.json" not in printed  # counted, not listed
    ev = json.loads((out / evaluate.EVALUATION_JSON).read_text())
    assert ev["format"] == evaluate.FORMAT and ev["seeds"] == [0, 1]
    assert set(ev["tables"]) == {"ki_4", "ki_10"}
    assert set(ev["tables"]["ki_4"]) >= {*evaluate.ABLATIONS, "low_omega"}
    allowed = {intervals.REPRODUCED, intervals.CONTRADICTED, intervals.NOT_RESOLVED}
    assert len(ev["findings"]) == len(FINDINGS)
    assert all(f["status"] in allowed for f in ev["findings"])  # everything ran and is finite
    assert set(ev["families"]) == {"sine", "random"}
    assert set(ev["robustness"]) == {
        "stiffness",
        "gain",
        "mass",
        "delays",
        "loop_width",
        "together",
    }
    assert (
        ev["classifier"]["causal"]["step_to_sine_s"] > ev["classifier"]["offline"]["step_to_sine_s"]
    )
    # The oracle is the ceiling: with the true recoverable hysteresis it beats no estimator on
    # every seed, and the sensor's noise and latency cost every scheme against the true angle.
    cells = {(c["scheme"], c["k_i"], c["segment"], c["score"]): c for c in ev["cells"]}
    oracle = cells["oracle", 4.0, "all", "rmse"]["values"]
    base = cells["baseline", 4.0, "all", "rmse"]["values"]
    assert all(o < b for o, b in zip(oracle, base, strict=True))
    md = (out / evaluate.EVALUATION_MD).read_text()
    assert md.startswith("# Evaluation on the twin\n\nOver 2 seeds on the lab twin")
    for name in ("evaluation_families", "evaluation_frequency", "evaluation_robustness"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 0
    # a rerun computes nothing and writes the same numbers
    before = (out / evaluate.EVALUATION_JSON).read_text()
    assert main([*args, "--workers", "1"]) == 0
    again = json.loads((out / evaluate.EVALUATION_JSON).read_text())
    assert again["tasks"]["computed"] == 0
    assert again["cells"] == json.loads(before)["cells"]


def test_robustness_counts_the_runs_that_did_not_finish_or_saturated():
    spec = evaluate.evaluation_spec(2, quick=True)
    rows = _rows(spec, _paper_like)
    for draw, (diverged, sat, rmse) in enumerate(
        [(False, 0.0, 0.12), (True, 0.3, None), (False, 0.05, 0.14), (False, 0.0, 0.10)]
    ):
        rows.append(
            {
                "kind": "evaluate",
                "status": "ok",
                "reference": "paper",
                "family": "combined",
                "scheme": "multi_modal",
                "k_i": 4.0,
                "seed": draw % 2,
                "perturbation": "stiffness",
                "draw": draw // 2,
                "diverged": diverged,
                "saturated_fraction": sat,
                "rmse": rmse,
            }
        )
    ev = evaluate.summarise(spec, rows)
    rob = ev["robustness"]["stiffness"]["multi_modal"]
    assert (rob["runs"], rob["not_finished"], rob["saturated"]) == (4, 1, 2)
    assert rob["median"] == pytest.approx(0.12)
    # the draws stay out of the nominal cells
    nominal = ev["tables"]["ki_4"]["multi_modal"]["all"]["rmse"]
    assert nominal["mean"] == pytest.approx(
        np.mean([_paper_like("multi_modal", 4.0, "all", s) for s in (0, 1)])
    )
