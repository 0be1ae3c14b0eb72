"""Training loop (seeded, masked loss, learns a hysteresis loop) and ``srm train`` on the twin."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from srm.learn.dataset import load_dataset
from srm.learn.estimator import EstimatorConfig, Normalisation, load_checkpoint
from srm.learn.targets import nrmse
from srm.learn.train import TrainConfig, evaluate, plot_loss, train_estimator

RATE = 25.0


def _play(x: np.ndarray, r: float) -> np.ndarray:
    """A play (backlash) operator of half-width r along the last axis: a rate-independent loop."""
    out = np.empty_like(x)
    y = np.zeros(x.shape[:-1])
    for k in range(x.shape[-1]):
        y = np.clip(y, x[..., k] - r, x[..., k] + r)
        out[..., k] = y
    return out


def _synthetic_runs(seed: int, runs: int = 4, n: int = 1500):
    """x1 a random smooth walk (rad), x2 its rate, z = 1e-3 (x1 - play(x1)) N m: hysteretic."""
    rng = np.random.default_rng(seed)
    steps = rng.standard_normal((runs, n))
    kernel = np.exp(-np.arange(60) / 15.0)
    x1 = np.stack([np.convolve(s, kernel)[:n] for s in steps]) * 0.05
    x2 = np.gradient(x1, 1 / RATE, axis=1)
    z = 1e-3 * (x1 - _play(x1, 0.15))
    feats = np.stack([x1, x2], axis=-1)
    f = feats.reshape(-1, 2)
    norm = Normalisation(("x1", "x2"), tuple(f.mean(0)), tuple(f.std(0)))
    return feats, z, norm


SMALL = TrainConfig(epochs=40, batch_size=8, window=200, warmup=20, seed=3)


def test_training_is_reproducible_and_seeded():
    feats, z, norm = _synthetic_runs(0)
    a = train_estimator(feats, z, normalisation=norm, train=SMALL, progress=False)
    b = train_estimator(feats, z, normalisation=norm, train=SMALL, progress=False)
    c = train_estimator(
        feats,
        z,
        normalisation=norm,
        train=TrainConfig(**{**SMALL.to_dict(), "seed": 4}),
        progress=False,
    )
    np.testing.assert_array_equal(a.losses, b.losses)
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k])
    assert not np.array_equal(a.losses, c.losses)


def test_masked_samples_do_not_count():
    feats, z, norm = _synthetic_runs(1)
    weight = np.ones_like(z)
    weight[:, 300:500] = 0.0
    garbage = z.copy()
    garbage[:, 300:500] = 1.0  # 1000x the signal, where the weight is 0
    a = train_estimator(feats, z, weight=weight, normalisation=norm, train=SMALL, progress=False)
    b = train_estimator(
        feats, garbage, weight=weight, normalisation=norm, train=SMALL, progress=False
    )
    np.testing.assert_allclose(a.losses, b.losses, rtol=1e-6)


def test_learns_a_rate_independent_loop_better_than_a_constant():
    feats, z, norm = _synthetic_runs(2, runs=6)
    cfg = TrainConfig(epochs=400, batch_size=16, window=300, warmup=30, lr=2e-2, seed=0)
    res = train_estimator(feats[:5], z[:5], normalisation=norm, train=cfg, progress=False)
    assert res.losses[-20:].mean() < 0.2 * res.losses[:20].mean()
    held = evaluate(res.model, feats[5:], z[5:], warmup=30)
    assert held < 0.5  # the best constant predictor scores 1
    ref = z[5:, 30:]
    assert nrmse(np.full_like(ref, ref.mean()), ref) == pytest.approx(1.0)  # the constant's score


def test_train_rejects_bad_shapes():
    feats, z, norm = _synthetic_runs(0, runs=2, n=300)
    with pytest.raises(ValueError, match="target"):
        train_estimator(feats, z[:, :-1], normalisation=norm, train=SMALL, progress=False)
    with pytest.raises(ValueError, match="window"):
        train_estimator(feats[:, :100], z[:, :100], normalisation=norm, train=SMALL, progress=False)
    with pytest.raises(ValueError, match="warmup"):
        TrainConfig(window=100, warmup=100)


def test_loss_curve_png(tmp_path):
    path = plot_loss(np.geomspace(10, 0.1, 50), tmp_path / "loss.png", title="t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- srm train on the twin -----------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """``srm identify`` and ``srm train`` with the default profile and seed, trained for 1500 of
    Table I's 5000 epochs (to keep the suite under 15 minutes on 2 cores): the criteria are about
    the default data and network, so they are tested on those. The trade-off study's 5-unit
    networks reach within 10-35% of 5000 epochs' validation NRMSE by 1000-2500 epochs; at 1500
    the criteria hold here as at 5000 (seed 0, against z_true_rel: 0.44 and 0.30 on each
    network's own band, 0.51 and 0.73 on the other's; the threshold is 0.5). ``srm reproduce
    --quick`` covers the quick profile end to end."""
    from srm.experiments.cli import main

    out = tmp_path_factory.mktemp("train")
    assert main(["identify", "--out", str(out), "--seed", "0", "--no-progress"]) == 0
    ident = out / "identification.json"
    args = ["train", "--out", str(out), "--seed", "0", "--plant", str(ident), "--epochs", "1500"]
    assert main(args) == 0
    return out, json.loads((out / "training.json").read_text())


@pytest.mark.slow
def test_srm_train_writes_its_files(trained):
    out, report = trained
    for band in ("low_omega", "high_omega"):
        assert (out / "estimators" / f"{band}.pt").exists()
        assert (out / "estimators" / f"{band}_loss.png").exists()
        assert (out / "data" / f"{band}.npz").exists() and (out / "data" / f"{band}.json").exists()
        row = report["estimators"][band]
        assert set(row["validation"]) == {"low_omega", "high_omega"}
        for cell in row["validation"].values():
            assert {"vs_z_star", "vs_z_true", "vs_z_true_rel"} <= set(cell)
        assert row["epochs"] == report["profile"]["epochs"] and row["wall_time_s"] > 0
        assert np.isfinite(row["final_loss"])
        assert np.isfinite(report["nrmse_z_star_vs_z_true"][band])
        ckpt = load_checkpoint(out / "estimators" / f"{band}.pt", config=EstimatorConfig())
        assert ckpt.band == band and ckpt.metrics["validation"] == row["validation"]
        ds = load_dataset(out / "data" / band, band=band, params_digest=report["params_digest"])
        assert len(set(ds.twin_seeds)) == ds.n_runs  # independent runs
        assert ds.held_out == tuple(report["data"][band]["held_out"])


@pytest.mark.slow
def test_filtered_eq5_resolves_both_bands(trained):
    """After a step the rod's first mode rings, which the printed eq. 5 turns into hat K times
    the ringing; sines excite little ringing. So the filtered form must help on the step data
    far more than on the sine data, never hurt, and beat a constant predictor on both (NRMSE
    against z_true_rel, the part of z that eq. 5 can see beside hat R)."""
    _, report = trained
    rec = {band: report["data"][band]["reconstruction"] for band in ("low_omega", "high_omega")}
    gain = {b: r["paper_form_vs_z_true_rel"] / r["vs_z_true_rel"] for b, r in rec.items()}
    assert gain["low_omega"] > gain["high_omega"] >= 1.0, gain
    for band, r in rec.items():
        assert r["vs_z_true_rel"] < 1.0, (band, r)


@pytest.mark.slow
@pytest.mark.parametrize("band", ["low_omega", "high_omega"])
def test_each_estimator_beats_a_constant_on_held_out_runs_of_its_band(trained, band):
    """Held-out runs of the estimator's own band: NRMSE against the true hysteresis at least 50%
    below the best constant predictor's 1. The truth is z_true_rel, z_true less the part that
    the static identification puts into hat R (srm.learn.targets.BranchCentre)."""
    _, report = trained
    assert report["estimators"][band]["validation"][band]["vs_z_true_rel"] < 0.5


@pytest.mark.slow
def test_each_estimator_is_the_better_one_on_its_own_band(trained):
    """The premise of the multi-modal design (paper IV.B), against z_true_rel."""
    _, report = trained
    bands = ("low_omega", "high_omega")
    for band in bands:
        nrmse = {b: report["estimators"][b]["validation"][band]["vs_z_true_rel"] for b in bands}
        assert nrmse[band] == min(nrmse.values()), (band, nrmse)
        assert report["estimators"][band]["best_in_own_band"] == (
            nrmse[band] == min(nrmse.values())
        )


@pytest.mark.slow
def test_high_omega_estimator_beats_a_constant_even_against_the_raw_z_true(trained):
    """On sines z saturates over most of each cycle, so little of it is branch-centred and even
    the element's raw moment is recovered (on steps it is not: see training.json)."""
    _, report = trained
    assert report["estimators"]["high_omega"]["validation"]["high_omega"]["vs_z_true"] < 0.5
