"""The 2-DoF Table I network: numpy streaming step == torch LSTMCell, block-diagonal equivalence
with two planar networks, checkpoints, and training with a 2-output target."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from srm.learn.estimator import (
    EstimatorConfig,
    EstimatorConfig2D,
    LSTMEstimator,
    LSTMEstimator2D,
    Normalisation,
    StreamingEstimator,
    StreamingEstimator2D,
    TorchStreamingEstimator2D,
    load_checkpoint,
    load_checkpoint_2d,
    save_checkpoint,
    save_checkpoint_2d,
)
from srm.learn.train import TrainConfig, train_estimator_2d

NAMES = ("x1_a", "x1_b", "x2_a", "x2_b", "tau_a", "tau_b", "f_ref")
NORM = Normalisation(
    NAMES, (0.1, -0.05, 0.0, 0.01, 1e-3, -2e-3, 0.2), (0.5, 0.4, 2.0, 1.5, 5e-3, 4e-3, 0.1)
)
PLANAR_NORM = Normalisation(("x1", "x2", "tau"), (0.1, 0.0, 1e-3), (0.5, 2.0, 5e-3))


def _model(features=NAMES[:4], seed=0, hidden=10) -> LSTMEstimator2D:
    torch.manual_seed(seed)
    model = LSTMEstimator2D(EstimatorConfig2D(features=features, hidden_size=hidden), NORM)
    with torch.no_grad():  # weights of a trained size, not the tiny default init
        for p in model.parameters():
            p.mul_(3.0)
    return model.eval()


def _inputs(n: int, names=NAMES, seed: int = 1) -> np.ndarray:
    norm = NORM.select(tuple(names))
    x = np.random.default_rng(seed).standard_normal((n, len(names)))
    return x * np.array(norm.std) + np.array(norm.mean)


def _step_args(row: np.ndarray, names) -> tuple:
    v = dict(zip(names, row, strict=True))

    def pair(q):
        return np.array([v.get(f"{q}_a", 0.0), v.get(f"{q}_b", 0.0)])

    tau = pair("tau") if "tau_a" in v or "tau_b" in v else None
    return pair("x1"), pair("x2"), tau, v.get("f_ref")


def test_table1_about_two_axes():
    model = _model()
    assert model.config.hidden_size == 10 and model.lstm.num_layers == 1
    assert model.lstm.input_size == 4 and model.head.out_features == 2
    assert model.config.response_scale == 1e4
    assert EstimatorConfig2D().features == ("x1_a", "x1_b", "x2_a", "x2_b")
    y = model.predict(_inputs(50, NAMES[:4]))
    assert y.shape == (50, 2)


@pytest.mark.parametrize(
    "features",
    [NAMES[:4], NAMES[:6], ("f_ref", "x2_b", "x1_a", "tau_b")],
    ids=["x", "x_tau", "shuffled_f_ref"],
)
def test_streaming_step_matches_torch_lstm_cell_and_the_batch_forward(features):
    model = _model(features).double()
    x = _inputs(400, features)
    stream, ref = StreamingEstimator2D(model), TorchStreamingEstimator2D(model)
    scale = model.config.response_scale
    got = np.array([stream.step(*_step_args(row, features)) for row in x])
    cell = np.array([ref.step(*_step_args(row, features)) for row in x])
    assert got.shape == (400, 2) and np.std(got * scale) > 0.1  # not two near-zero signals
    np.testing.assert_allclose(got * scale, cell * scale, rtol=0, atol=1e-12)  # in 1e4 z
    np.testing.assert_allclose(got * scale, model.predict(x) * scale, rtol=0, atol=1e-12)
    stream.reset()
    np.testing.assert_array_equal(stream.run(x), got)


def test_streaming_needs_tau_and_f_ref_when_read():
    stream = StreamingEstimator2D(_model(("x1_a", "x1_b", "tau_a", "f_ref")))
    with pytest.raises(ValueError, match="tau"):
        stream.step((0.1, 0.0), (0.0, 0.0), None, 0.1)
    with pytest.raises(ValueError, match="f_ref"):
        stream.step((0.1, 0.0), (0.0, 0.0), (0.0, 0.0))


def _planar(features, seed) -> LSTMEstimator:
    """A planar network built in float64 (its z-score buffers exact, as the numpy step's)."""
    torch.manual_seed(seed)
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        model = LSTMEstimator(EstimatorConfig(features=features), PLANAR_NORM)
    finally:
        torch.set_default_dtype(default)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(3.0)
    return model.eval()


@pytest.mark.parametrize("features", [("x1", "x2"), ("x2", "tau", "x1")])
def test_block_diagonal_network_is_two_planar_networks(features):
    a, b = _planar(features, 1), _planar(("x1", "x2"), 2)
    both = LSTMEstimator2D.from_planar(a, b)
    assert both.config.hidden_size == 10  # the default: Table I's 5 per axis
    names = both.config.features
    x = _inputs(300, names)
    col = {n: j for j, n in enumerate(names)}
    xa = x[:, [col[f"{f}_a"] for f in a.config.features]]
    xb = x[:, [col[f"{f}_b"] for f in b.config.features]]
    z = both.predict(x)
    np.testing.assert_allclose(z[:, 0] * 1e4, a.predict(xa) * 1e4, rtol=0, atol=1e-12)
    np.testing.assert_allclose(z[:, 1] * 1e4, b.predict(xb) * 1e4, rtol=0, atol=1e-12)
    # the numpy steps agree too: one 2-D step is two planar ones
    got = StreamingEstimator2D(both).run(x)
    np.testing.assert_allclose(got[:, 0] * 1e4, StreamingEstimator(a).run(xa) * 1e4, atol=1e-12)
    np.testing.assert_allclose(got[:, 1] * 1e4, StreamingEstimator(b).run(xb) * 1e4, atol=1e-12)


def test_zeroed_cross_weights_decouple_the_axes_exactly():
    """A 2-D network whose cross weights (axis a's units <-> b's inputs and units) are zero: hat
    z_a does not move when only axis b's inputs do, bit for bit."""
    model = _model().double()
    feats = model.config.features
    with torch.no_grad():
        lstm = model.lstm
        for g in range(4):
            ra, rb = slice(10 * g, 10 * g + 5), slice(10 * g + 5, 10 * g + 10)
            lstm.weight_ih_l0[ra, [feats.index("x1_b"), feats.index("x2_b")]] = 0.0
            lstm.weight_ih_l0[rb, [feats.index("x1_a"), feats.index("x2_a")]] = 0.0
            lstm.weight_hh_l0[ra, 5:] = 0.0
            lstm.weight_hh_l0[rb, :5] = 0.0
        model.head.weight[0, 5:] = 0.0
        model.head.weight[1, :5] = 0.0
    x = _inputs(200, feats)
    y = x.copy()
    y[:, [feats.index("x1_b"), feats.index("x2_b")]] *= -0.7
    za, zb = model.predict(x), model.predict(y)
    np.testing.assert_array_equal(za[:, 0], zb[:, 0])
    assert not np.allclose(za[:, 1], zb[:, 1])


def test_checkpoint_round_trip(tmp_path):
    model = _model(NAMES[:6])
    path = save_checkpoint_2d(
        tmp_path / "est" / "low_omega_2d.pt",
        model,
        band="low_omega",
        train_config={"epochs": 3},
        metrics={"final_loss": 0.5},
        params_digest="abc",
    )
    ckpt = load_checkpoint_2d(path, config=EstimatorConfig2D(features=NAMES[:6]))
    assert (ckpt.band, ckpt.params_digest) == ("low_omega", "abc")
    assert ckpt.metrics == {"final_loss": 0.5}
    x = _inputs(120, NAMES[:6])
    np.testing.assert_array_equal(ckpt.model.predict(x), model.predict(x))
    stream = StreamingEstimator2D.from_checkpoint(path)
    np.testing.assert_allclose(stream.run(x), model.double().predict(x), rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="hidden_size"):
        load_checkpoint_2d(path, config=EstimatorConfig2D(features=NAMES[:6], hidden_size=5))
    with pytest.raises(ValueError, match="expected checkpoint format"):
        load_checkpoint(path)  # the planar loader refuses a 2-D file, and the other way round
    planar = save_checkpoint(
        tmp_path / "p.pt", _planar(("x1", "x2"), 0), band="b", train_config={}, metrics={}
    )
    with pytest.raises(ValueError, match="expected checkpoint format"):
        load_checkpoint_2d(planar)


def test_a_damaged_checkpoint_is_refused(tmp_path):
    path = save_checkpoint_2d(tmp_path / "m.pt", _model(), band="b", train_config={}, metrics={})
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["head.bias"][0] += 1e-3
    torch.save(payload, tmp_path / "w.pt")
    with pytest.raises(ValueError, match="content does not match"):
        load_checkpoint_2d(tmp_path / "w.pt")
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        load_checkpoint_2d(tmp_path / "cut.pt")


# --- training ----------------------------------------------------------------------------------


def _toy(runs=4, n=200, seed=0):
    """Features (x1, x2 per axis) and a coupled rate-independent loop per axis as the target."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 25.0
    w = rng.uniform(0.3, 1.0, (runs, 1, 2))
    x1 = 0.5 * np.sin(2 * np.pi * w * t[:, None] * 0.3 + rng.uniform(0, 6, (runs, 1, 2)))
    x2 = np.gradient(x1, 1 / 25.0, axis=1)
    z = np.zeros_like(x1)
    for k in range(1, n):
        dx = x1[:, k] - x1[:, k - 1]
        z[:, k] = z[:, k - 1] + 1e-3 * dx - 3.0 * np.abs(dx) * z[:, k - 1]
    z[..., 0] += 0.3 * z[..., 1]
    feats = np.stack([x1[..., 0], x1[..., 1], x2[..., 0], x2[..., 1]], axis=-1)
    norm = Normalisation(NAMES[:4], feats.reshape(-1, 4).mean(0), feats.reshape(-1, 4).std(0))
    return feats, z, norm


SMALL = TrainConfig(epochs=40, batch_size=4, window=60, warmup=5, lr=2e-2, seed=3, device="cpu")


def test_training_is_seeded_and_learns():
    feats, z, norm = _toy()
    first = train_estimator_2d(feats, z, normalisation=norm, train=SMALL)
    again = train_estimator_2d(feats, z, normalisation=norm, train=SMALL)
    assert first.losses.shape == (40,) and first.device == "cpu"
    np.testing.assert_array_equal(first.losses, again.losses)
    for p, q in zip(first.model.parameters(), again.model.parameters(), strict=True):
        assert torch.equal(p, q)
    assert np.mean(first.losses[-5:]) < 0.5 * np.mean(first.losses[:5])
    assert first.model.predict(feats).shape == z.shape


def test_weights_mask_samples_per_axis():
    feats, z, norm = _toy()
    w = np.ones(z.shape)
    w[..., 1] = 0.0  # only axis a counts: axis b's target may be anything
    wild = z.copy()
    wild[..., 1] = 1e3
    cfg = TrainConfig(**{**SMALL.to_dict(), "epochs": 5})
    a = train_estimator_2d(feats, z, normalisation=norm, train=cfg, weight=w)
    b = train_estimator_2d(feats, wild, normalisation=norm, train=cfg, weight=w)
    np.testing.assert_array_equal(a.losses, b.losses)
    two = train_estimator_2d(feats, z, normalisation=norm, train=cfg, weight=np.ones(z.shape[:2]))
    one = train_estimator_2d(feats, z, normalisation=norm, train=cfg)
    np.testing.assert_array_equal(two.losses, one.losses)


def test_training_rejects_bad_shapes():
    feats, z, norm = _toy(runs=2, n=80)
    with pytest.raises(ValueError, match="target must be"):
        train_estimator_2d(feats, z[..., 0], normalisation=norm, train=SMALL)
    with pytest.raises(ValueError, match="features must be"):
        train_estimator_2d(feats[..., :3], z, normalisation=norm, train=SMALL)
    with pytest.raises(ValueError, match="weight must be"):
        train_estimator_2d(feats, z, normalisation=norm, train=SMALL, weight=np.ones(3))
    with pytest.raises(ValueError, match="fewer than window"):
        cfg = TrainConfig(**{**SMALL.to_dict(), "window": 100})
        train_estimator_2d(feats, z, normalisation=norm, train=cfg)
