"""A bands table through the sweep engine, in process: the N-band blend and the frequency-aware
estimator train on their own bands' data, share the paper's where a band is the paper's, and
close the loop; a spec's band that redefines one of the paper's is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from srm.control.multimodal import frequency_feature
from srm.experiments import sweep
from srm.learn.bands import MODELS_DIR, load_bands
from srm.learn.dataset import load_dataset
from srm.learn.estimator import load_checkpoint

FOUR = load_bands(MODELS_DIR / "bands_4.toml")


def _raw(schemes: list[str], bands: object = "bands_4.toml") -> dict:
    return {
        "name": "bands",
        "seeds": [0],
        "identify": {"quick": True},
        "estimator": {
            "hidden_units": 3,
            "epochs": 4,
            "data_minutes": 0.5,
            "run_seconds": 30.0,
            "held_out_runs": 1,
            "window": 200,
            "batch_size": 4,
            "lr": 2e-2,
        },
        "bands": bands,
        "evaluate": {
            "schemes": schemes,
            "bound": 0.1,
            "reference": [{"family": "sine", "frequencies": [0.13], "amplitude": 0.3}],
        },
    }


def _spec(schemes: list[str], bands: object = "bands_4.toml") -> sweep.Spec:
    return sweep.parse_spec(_raw(schemes, bands), path=MODELS_DIR.parent / "study.toml")


def test_the_table_schemes_ask_for_their_bands_and_share_the_papers():
    g = sweep.build_graph(_spec(["multi_band", "frequency_aware"]))
    data = [t for t in g.tasks.values() if t.kind == "data"]
    assert [t.inputs["band"] for t in data] == list(FOUR.names)  # not the paper's high_omega
    assert "band_def" not in data[0].inputs  # low_omega is the paper's: keyed by its name
    assert data[2].inputs["band_def"]["freq_range"] == [0.1, 0.167]  # sine_mid: its own seeds
    trains = {t.inputs["band"]: t for t in g.tasks.values() if t.kind == "train"}
    assert sorted(trains) == sorted([*FOUR.names, "frequency_aware"])
    assert trains["frequency_aware"].inputs["f_threshold"] == FOUR.edges[0]
    assert len(trains["frequency_aware"].deps) == 4
    evals = [t for t in g.tasks.values() if t.kind == "evaluate"]
    assert {tuple(t.inputs["bands"]) for t in evals} == {FOUR.names, ("frequency_aware",)}
    # the paper's low-omega data set is the same task in a spec of the paper's schemes
    paper = sweep.build_graph(_spec(["multi_modal"], bands=None))
    assert data[0].key in paper.tasks
    assert sweep.scheme_bands("multi_band", sweep.PAPER_BANDS) == ("low_omega", "high_omega")


def test_the_frequency_aware_scheme_alone_has_every_band_of_its_table():
    g = sweep.build_graph(_spec(["frequency_aware"]))
    data = [t.inputs["band"] for t in g.tasks.values() if t.kind == "data"]
    assert data == list(FOUR.names)  # the paper's low_omega too, though no network of its own
    trains = [t for t in g.tasks.values() if t.kind == "train"]
    assert [t.inputs["band"] for t in trains] == ["frequency_aware"] and len(trains[0].deps) == 4


def test_a_spec_band_that_redefines_the_papers_is_refused():
    entries = [
        {"name": "low_omega", "excitation": "step", "serves_from": 0.0},
        {"name": "high_omega", "excitation": "sine", "serves_from": 0.2, "freq_range": [0.2, 0.3]},
    ]
    with pytest.raises(ValueError, match=r"bands.high_omega.*the paper's band 'high_omega'"):
        _spec(["multi_band"], bands=entries)
    with pytest.raises(ValueError, match="no such bands table"):
        _spec(["multi_band"], bands="no_such_bands.toml")


@pytest.mark.slow
def test_the_n_band_and_frequency_aware_schemes_close_the_loop(tmp_path):
    spec = _spec(["multi_band", "frequency_aware"])
    g = sweep.build_graph(spec)
    report = sweep.execute_inline(g, tmp_path)
    assert not report.failed, report.failed
    rows = {r["key"]: r for r in sweep.rows(g, tmp_path)}
    evals = [rows[k] for k, t in g.tasks.items() if t.kind == "evaluate"]
    assert {r["scheme"] for r in evals} == {"multi_band", "frequency_aware"}
    assert all(r["status"] == "ok" and math.isfinite(r["rmse"]) for r in evals)
    for key, task in g.tasks.items():
        if task.kind == "train" and task.inputs["band"] == "frequency_aware":
            ckpt = load_checkpoint(sweep.task_dir(tmp_path, key) / "estimator.pt")
            assert ckpt.model.config.features == ("x1", "x2", "f_ref")
        if task.kind == "data" and task.inputs["band"] == "sine_slow":
            ds = load_dataset(sweep.task_dir(tmp_path, key) / "data", band="sine_slow")
            f = frequency_feature(ds.command[0], rate=ds.rate, threshold=FOUR.edges[0])
            assert 0.05 <= np.median(f[f > 0]) <= 0.1  # its command's sines are its own band's
