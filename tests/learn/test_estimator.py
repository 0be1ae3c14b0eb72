"""The Table I network: streaming numpy step == torch batch forward, checkpoints, configs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from srm.learn.estimator import (
    EstimatorConfig,
    LSTMEstimator,
    Normalisation,
    StreamingEstimator,
    TorchStreamingEstimator,
    load_checkpoint,
    save_checkpoint,
)

NORM = Normalisation(("x1", "x2", "tau"), (0.1, 0.0, 1e-3), (0.5, 2.0, 5e-3))


def _model(features=("x1", "x2"), seed=0) -> LSTMEstimator:
    torch.manual_seed(seed)
    model = LSTMEstimator(EstimatorConfig(features=features), NORM)
    with torch.no_grad():  # weights of a trained size, not the tiny default init
        for p in model.parameters():
            p.mul_(3.0)
    return model.eval()


def _inputs(n: int, n_features: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, n_features)) * np.array(NORM.std[:n_features])
    return x + np.array(NORM.mean[:n_features])


def test_table1_shape():
    model = _model()
    assert model.lstm.num_layers == 1 and model.lstm.hidden_size == 5
    assert model.head.out_features == 1
    assert model.config.response_scale == 1e4


@pytest.mark.parametrize("features", [("x1", "x2"), ("x1", "x2", "tau")])
def test_streaming_matches_batch_forward(features):
    model = _model(features).double()
    x = _inputs(800, len(features))
    batch = model.predict(x)  # N m
    stream = StreamingEstimator(model)
    got = np.array([stream.step(*row) for row in x])
    scale = model.config.response_scale
    np.testing.assert_allclose(got * scale, batch * scale, rtol=0, atol=1e-6)  # in 1e4 z units
    assert np.std(batch * scale) > 0.1  # the comparison is not between two near-zero signals
    ref = TorchStreamingEstimator(model)
    torch_steps = np.array([ref.step(*row) for row in x[:200]])
    np.testing.assert_allclose(got[:200] * scale, torch_steps * scale, rtol=0, atol=1e-6)


def test_streaming_reset_restarts_from_zero_state():
    model = _model().double()
    x = _inputs(300, 2)
    stream = StreamingEstimator(model)
    first = stream.run(x)
    second = stream.run(x)  # continues from the state left by the first pass
    assert not np.allclose(first[:20], second[:20])
    stream.reset()
    np.testing.assert_array_equal(stream.run(x), first)


def test_streaming_needs_tau_when_it_is_a_feature():
    stream = StreamingEstimator(_model(("x1", "x2", "tau")))
    assert stream.features == ("x1", "x2", "tau")
    with pytest.raises(ValueError, match="tau"):
        stream.step(0.1, 0.0)


def test_checkpoint_round_trip(tmp_path):
    model = _model()
    path = save_checkpoint(
        tmp_path / "est" / "low_omega.pt",
        model,
        band="low_omega",
        train_config={"epochs": 10, "seed": 3},
        metrics={"final_loss": 0.5, "validation": {"low_omega": {"vs_z_true": 0.3}}},
        params_digest="abc",
    )
    raw = torch.load(path, weights_only=True)  # plain types and tensors only
    assert raw["config"]["features"] == ["x1", "x2"]
    ckpt = load_checkpoint(path, config=EstimatorConfig())
    assert ckpt.band == "low_omega" and ckpt.params_digest == "abc"
    assert ckpt.train_config["seed"] == 3
    assert ckpt.metrics["validation"]["low_omega"]["vs_z_true"] == 0.3
    assert ckpt.normalisation == NORM.select(("x1", "x2"))
    x = _inputs(200, 2)
    np.testing.assert_array_equal(ckpt.model.predict(x), model.predict(x))
    stream = StreamingEstimator.from_checkpoint(path)
    np.testing.assert_allclose(stream.run(x), model.double().predict(x), atol=1e-10)


def test_incompatible_config_fails_clearly(tmp_path):
    path = save_checkpoint(
        tmp_path / "m.pt", _model(), band="low_omega", train_config={}, metrics={}
    )
    with pytest.raises(ValueError, match="hidden_size"):
        load_checkpoint(path, config=EstimatorConfig(hidden_size=10))
    with pytest.raises(ValueError, match="features"):
        load_checkpoint(path, config=EstimatorConfig(features=("x1", "x2", "tau")))


def test_corrupt_or_foreign_checkpoint_fails_clearly(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", _model(), band="b", train_config={}, metrics={})
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        load_checkpoint(tmp_path / "cut.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="format"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")


def test_weights_that_do_not_fit_fail_clearly(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", _model(), band="b", train_config={}, metrics={})
    raw = torch.load(path, weights_only=True)
    raw["config"]["hidden_size"] = 7  # the stored weights are for 5 units
    torch.save(raw, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="do not fit"):
        load_checkpoint(tmp_path / "bad.pt")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"features": ("x1", "speed")}, "features"),
        ({"features": ()}, "features"),
        ({"hidden_size": 0}, "hidden_size"),
        ({"response_scale": -1.0}, "response_scale"),
    ],
)
def test_config_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        EstimatorConfig(**kwargs)


def test_normalisation_validation():
    with pytest.raises(ValueError, match="std"):
        Normalisation(("x1",), (0.0,), (0.0,))
    with pytest.raises(ValueError, match="no entry"):
        Normalisation(("x1",), (0.0,), (1.0,)).select(("x1", "x2"))


@pytest.mark.parametrize("features", [("x2", "x1"), ("x1", "tau"), ("tau", "x2", "x1")])
def test_streaming_equals_batch_for_any_feature_order(features):
    """step() takes (x1, x2, tau) whatever order the config lists the features in."""
    torch.manual_seed(0)
    config = EstimatorConfig(features=features)
    norm = Normalisation(features, (0.1,) * len(features), (2.0,) * len(features))
    model = LSTMEstimator(config, norm).double().eval()
    rng = np.random.default_rng(0)
    raw = {
        "x1": rng.standard_normal(80),
        "x2": rng.standard_normal(80),
        "tau": rng.standard_normal(80),
    }
    feats = np.stack([raw[f] for f in features], axis=1)
    batch = model.predict(feats)
    fast, ref = StreamingEstimator(model), TorchStreamingEstimator(model)
    got = np.array([fast.step(raw["x1"][k], raw["x2"][k], raw["tau"][k]) for k in range(80)])
    via_torch = np.array([ref.step(raw["x1"][k], raw["x2"][k], raw["tau"][k]) for k in range(80)])
    fast.reset()
    np.testing.assert_allclose(got, batch, atol=1e-9)
    np.testing.assert_allclose(via_torch, batch, atol=1e-9)
    np.testing.assert_allclose(fast.run(feats), batch, atol=1e-9)
