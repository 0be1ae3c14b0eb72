"""The Table I network: streaming numpy step == torch batch forward, checkpoints, configs."""

from __future__ import annotations

import struct
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from srm.learn.estimator import (
    Checkpoint,
    EstimatorConfig,
    LSTMEstimator,
    Normalisation,
    StreamingEstimator,
    TorchStreamingEstimator,
    checkpoint_digest,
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
    raw["content_sha256"] = checkpoint_digest(raw)  # a consistent file, made wrongly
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


# --- integrity: the content digest and the field checks of a checkpoint ------------------------


def _small_checkpoint(path: Path) -> Path:
    return save_checkpoint(
        path,
        _model(),
        band="low_omega",
        train_config={"epochs": 3, "seed": 1},
        metrics={"final_loss": 0.25},
        params_digest="abc",
    )


def _same(a: Checkpoint, b: Checkpoint) -> bool:
    """Every field and every tensor (dtype, shape, values) equal."""
    sa, sb = a.model.state_dict(), b.model.state_dict()
    return (
        (a.band, a.train_config, a.metrics, a.params_digest, a.config, a.normalisation)
        == (b.band, b.train_config, b.metrics, b.params_digest, b.config, b.normalisation)
        and sa.keys() == sb.keys()
        and all(sa[k].dtype == sb[k].dtype and torch.equal(sa[k], sb[k]) for k in sa)
    )


def _tensor_bytes(data: bytes) -> set[int]:
    """Byte positions of the tensor records (``<archive>/data/<n>``) in a torch zip file."""
    import io

    out: set[int] = set()
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        for info in z.infolist():
            if "/data/" in info.filename:
                n, m = struct.unpack("<HH", data[info.header_offset + 26 : info.header_offset + 30])
                start = info.header_offset + 30 + n + m
                out.update(range(start, start + info.file_size))
    return out


def _flip_all(tmp_path: Path, choose) -> tuple[int, int]:
    """Flip one bit at each position ``choose(data, weight_bytes)`` picks: every flip is refused
    with a ValueError naming the file, or (in bytes that do not carry the payload) loads an
    identical checkpoint; a flip in the weights' bytes never loads. Returns (refused,
    unchanged) counts."""
    path = _small_checkpoint(tmp_path / "m.pt")
    data, ref = path.read_bytes(), load_checkpoint(path)
    weights = _tensor_bytes(data)
    assert len(weights) > 700  # the 5-unit LSTM and head: 190 float32 plus the buffers
    positions = [int(p) for p in choose(data, sorted(weights))]
    flipped = tmp_path / "flipped.pt"
    refused = unchanged = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch's own notes on odd pickles
        for pos in positions:
            damaged = bytearray(data)
            damaged[pos] ^= 1 << (pos % 8)
            flipped.write_bytes(damaged)
            try:
                ckpt = load_checkpoint(flipped)
            except ValueError as exc:
                assert str(flipped) in str(exc) and "srm train" in str(exc), str(exc)
                refused += 1
                continue
            assert pos not in weights, f"a flipped bit at {pos} (weights) was accepted"
            assert _same(ckpt, ref), f"a flipped bit at {pos} loaded a different checkpoint"
            unchanged += 1
    return refused, unchanged


def test_a_flipped_bit_in_a_checkpoint_is_refused(tmp_path):
    """A sample of 400 positions, half in the weights, half over the whole file."""
    rng = np.random.default_rng(0)

    def choose(data, weights):
        return [*rng.choice(weights, 200, replace=False), *rng.choice(len(data), 200)]

    refused, unchanged = _flip_all(tmp_path, choose)
    assert refused >= 200 and refused + unchanged == 400


@pytest.mark.slow
def test_every_flipped_byte_of_a_checkpoint_is_refused_or_harmless(tmp_path):
    """Every byte position of a small model's file (about 4.7 kB, 10-20 s)."""
    n = len(_small_checkpoint(tmp_path / "m.pt").read_bytes())
    refused, unchanged = _flip_all(tmp_path, lambda data, weights: range(len(data)))
    assert refused + unchanged == n and refused > n // 3


def test_a_checkpoint_with_an_edited_weight_is_refused(tmp_path):
    path = _small_checkpoint(tmp_path / "m.pt")
    raw = torch.load(path, weights_only=True)
    raw["state_dict"]["head.bias"] += 1e-7  # a valid file, but not the one that was written
    torch.save(raw, path)
    with pytest.raises(ValueError, match="content does not match its content_sha256"):
        load_checkpoint(path)


def test_an_edited_metric_in_a_checkpoint_is_refused(tmp_path):
    path = _small_checkpoint(tmp_path / "m.pt")
    raw = torch.load(path, weights_only=True)
    raw["metrics"]["final_loss"] = 0.125
    torch.save(raw, path)
    with pytest.raises(ValueError, match="content does not match"):
        load_checkpoint(path)


def test_a_checkpoint_without_a_digest_is_refused(tmp_path):
    path = _small_checkpoint(tmp_path / "m.pt")
    raw = torch.load(path, weights_only=True)
    del raw["content_sha256"]
    torch.save(raw, path)
    with pytest.raises(ValueError, match=r"no content_sha256.*srm train"):
        load_checkpoint(path)


def _edited(path: Path, edit, *, reseal: bool = True) -> Path:
    raw = torch.load(path, weights_only=True)
    edit(raw)
    if reseal:  # consistent with its digest where the digest can still be computed
        try:
            raw["content_sha256"] = checkpoint_digest(raw)
        except Exception:
            pass
    torch.save(raw, path)
    return path


def test_a_checkpoint_missing_config_is_refused(tmp_path):
    path = _edited(_small_checkpoint(tmp_path / "m.pt"), lambda raw: raw.pop("config"))
    with pytest.raises(ValueError, match=r"field 'config' is missing; retrain it \(`srm train`\)"):
        load_checkpoint(path)


def test_a_checkpoint_with_a_string_state_dict_is_refused(tmp_path):
    def edit(raw):
        raw["state_dict"] = "weights"

    path = _edited(_small_checkpoint(tmp_path / "m.pt"), edit)
    with pytest.raises(ValueError, match="field 'state_dict' is 'weights', expected an object"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("config", ["x1", "x2"], "field 'config' is"),
        ("normalisation", None, "field 'normalisation' is None"),
        ("band", 3, "field 'band' is 3, expected a string"),
        ("train_config", "epochs=3", "field 'train_config'"),
        ("metrics", [0.25], "field 'metrics'"),
        ("params_digest", 7, "field 'params_digest' is 7"),
        ("content_sha256", "not-hex", "field 'content_sha256'"),
        ("config.hidden_size", "5", "field 'config.hidden_size' is '5', expected an integer"),
        ("config.hidden_size", True, "field 'config.hidden_size' is True"),
        ("config.features", "x1", "field 'config.features' is 'x1', expected a list"),
        ("config.features", ["x1", "speed"], r"field 'config.features\[1\]' is 'speed'"),
        ("config.response_scale", float("nan"), "field 'config.response_scale' is nan"),
        ("config.extra", 1, "field 'config' is \\['extra'\\]"),
        ("normalisation.std", [0.5, -2.0], r"normalisation.std\[1\]' is -2.0"),
        ("normalisation.mean", [0.1], "field 'normalisation.mean' is"),
        ("state_dict.head.bias", "0.1", "field 'state_dict.head.bias' is '0.1'"),
        ("state_dict.head.bias", torch.tensor([1]), "expected a float16/32/64 tensor"),
    ],
)
def test_checkpoint_fields_of_the_wrong_type_are_refused(tmp_path, field, value, message):
    def edit(raw):
        head, _, rest = field.partition(".")
        if rest:
            raw[head][rest] = value
        else:
            raw[head] = value

    path = _edited(_small_checkpoint(tmp_path / "m.pt"), edit, reseal=field != "content_sha256")
    with pytest.raises(ValueError, match=message) as err:
        load_checkpoint(path)
    assert str(path) in str(err.value)


def test_a_checkpoint_with_non_finite_weights_is_refused(tmp_path):
    def edit(raw):
        raw["state_dict"]["lstm.weight_hh_l0"][0, 0] = float("inf")

    path = _edited(_small_checkpoint(tmp_path / "m.pt"), edit)
    with pytest.raises(ValueError, match=r"state_dict.lstm.weight_hh_l0.*finite weights"):
        load_checkpoint(path)


def test_a_checkpoint_that_is_not_a_mapping_is_refused(tmp_path):
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(ValueError, match="format"):
        load_checkpoint(tmp_path / "list.pt")


def test_the_checkpoint_digest_covers_dtype_and_shape():
    payload = torch.load(_small_checkpoint_bytes(), weights_only=True)
    base = checkpoint_digest(payload)
    w = payload["state_dict"]["head.weight"]
    assert checkpoint_digest({**payload, "state_dict": {**payload["state_dict"],
        "head.weight": w.reshape(-1)}}) != base  # fmt: skip
    assert checkpoint_digest({**payload, "state_dict": {**payload["state_dict"],
        "head.weight": w.view(torch.int32).view(torch.float32)}}) == base  # fmt: skip


def _small_checkpoint_bytes():
    import io
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return io.BytesIO(_small_checkpoint(Path(d) / "m.pt").read_bytes())
