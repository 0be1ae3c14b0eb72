"""The LSTM hysteresis estimator (paper III.A, Table I) and its streaming form for the control loop.

One LSTM layer with 5 hidden units and a linear head maps the feature sequence (x1, x2[, tau]) to
the scaled response 1e4 hat z. The feature normalisation (z-scores from the training data) lives
inside the model as buffers, so the model takes raw features in SI units and a checkpoint never
needs the data to be used. ``StreamingEstimator`` runs the same weights one sample at a time in
plain numpy for the controller; ``TorchStreamingEstimator`` is the ``nn.LSTMCell`` reference step.
The 2-DoF estimator (``LSTMEstimator2D``, ``StreamingEstimator2D``) maps both axes' features to
(hat z_a, hat z_b) with the same layer, scaling and checkpoint fields.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Generic, Self, TypeVar, cast

import numpy as np
import torch
from srm.learn.dataset import FEATURES
from srm.learn.dataset2d import FEATURES_2D
from srm.twin.atomic import DIGEST_FIELD, FileCheck, atomic_write, canonical_json, is_sha256
from torch import nn

CHECKPOINT_FORMAT = "srm-lstm-estimator/1"
# An estimator's inputs: the data set's FEATURES, and "f_ref" (Hz): the reference's real-time
# dominant frequency, which the caller computes (the classifier's ``detect_frequency``: training
# on the excitation command, control on the reference), for the frequency-aware estimator.
INPUTS = (*FEATURES, "f_ref")


@dataclass(frozen=True)
class _NetworkConfig:
    """Table I's network settings as both estimators check and store them: the feature names
    (from the class's ``INPUTS``), the LSTM's hidden units and the response scaling."""

    features: tuple[str, ...]
    hidden_size: int
    response_scale: float
    INPUTS: ClassVar[tuple[str, ...]] = ()  # the names a feature may take

    def __post_init__(self) -> None:
        name = type(self).__name__
        feats = tuple(self.features)
        object.__setattr__(self, "features", feats)
        if not feats or len(set(feats)) != len(feats) or any(f not in self.INPUTS for f in feats):
            raise ValueError(
                f"{name}.features must be distinct names from {self.INPUTS}, got {feats!r}"
            )
        if not (isinstance(self.hidden_size, int) and 1 <= self.hidden_size <= 256):
            raise ValueError(
                f"{name}.hidden_size must be an integer in [1, 256], got {self.hidden_size!r}"
            )
        if not (math.isfinite(self.response_scale) and self.response_scale > 0):
            raise ValueError(f"{name}.response_scale must be > 0, got {self.response_scale!r}")

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "features": list(self.features)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        return cls(**{**data, "features": tuple(data["features"])})


@dataclass(frozen=True)
class EstimatorConfig(_NetworkConfig):
    """Table I network configuration."""

    features: tuple[str, ...] = ("x1", "x2")  # Table I: X1, X2; "tau" adds the input, "f_ref" the
    # reference's dominant frequency (the frequency-aware estimator)
    hidden_size: int = 5  # Table I: 5 hidden units
    response_scale: float = 1.0e4  # Table I: response scaling 10^4 x (network output = 1e4 z / N m)
    INPUTS: ClassVar[tuple[str, ...]] = INPUTS


@dataclass(frozen=True)
class Normalisation:
    """Feature z-scores (from the training runs): the network sees (feature - mean) / std."""

    features: tuple[str, ...]
    mean: tuple[float, ...]  # in each feature's unit
    std: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "features", tuple(self.features))
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        object.__setattr__(self, "std", tuple(float(v) for v in self.std))
        if not len(self.features) == len(self.mean) == len(self.std):
            raise ValueError(
                f"Normalisation needs one mean and std per feature, got {len(self.features)} "
                f"features, {len(self.mean)} means, {len(self.std)} stds"
            )
        if not all(math.isfinite(s) and s > 0 for s in self.std):
            raise ValueError(f"Normalisation.std must be finite and > 0, got {self.std}")

    def select(self, features: tuple[str, ...]) -> Normalisation:
        """The entries of ``features``, in that order."""
        missing = [f for f in features if f not in self.features]
        if missing:
            raise ValueError(f"normalisation has no entry for feature(s) {missing}")
        idx = [self.features.index(f) for f in features]
        return Normalisation(
            tuple(features), tuple(self.mean[i] for i in idx), tuple(self.std[i] for i in idx)
        )

    def to_dict(self) -> dict[str, Any]:
        return {"features": list(self.features), "mean": list(self.mean), "std": list(self.std)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Normalisation:
        return cls(tuple(data["features"]), tuple(data["mean"]), tuple(data["std"]))


_C = TypeVar("_C", bound=_NetworkConfig)


class _LSTMNetwork(nn.Module, Generic[_C]):
    """Table I: sequence input -> 1 LSTM layer -> linear head of ``OUTPUTS`` outputs (the scaled
    response, 1e4 hat z per output). The feature z-scores live inside as buffers."""

    OUTPUTS: ClassVar[int] = 1
    feature_mean: torch.Tensor  # buffers (register_buffer below)
    feature_std: torch.Tensor

    def __init__(self, config: _C, normalisation: Normalisation) -> None:
        super().__init__()
        self.config = config
        self.normalisation = normalisation.select(config.features)
        n = len(config.features)
        self.lstm = nn.LSTM(n, config.hidden_size, num_layers=1, batch_first=True)
        self.head = nn.Linear(config.hidden_size, self.OUTPUTS)
        self.register_buffer("feature_mean", torch.tensor(self.normalisation.mean))
        self.register_buffer("feature_std", torch.tensor(self.normalisation.std))

    def forward(
        self, features: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Raw features (batch, time, n_features) -> scaled response (batch, time, OUTPUTS),
        final (h, c)."""
        x = (features - self.feature_mean) / self.feature_std
        h, state = self.lstm(x, state)
        return self.head(h), state

    @torch.no_grad()
    def predict(self, features: np.ndarray) -> np.ndarray:
        """hat z (N m) for raw features (..., time, n_features) from a zero initial state, in the
        shape of ``forward``'s response less the batch axis where ``features`` has none."""
        p = next(self.parameters())
        x = torch.as_tensor(np.asarray(features), dtype=p.dtype, device=p.device)
        squeeze = x.ndim == 2
        y, _ = self(x[None] if squeeze else x)
        z = (y / self.config.response_scale).cpu().numpy().astype(np.float64)
        return z[0] if squeeze else z


class LSTMEstimator(_LSTMNetwork[EstimatorConfig]):
    """Table I: sequence input -> 1 LSTM layer -> linear head; output 1e4 hat z."""

    def forward(
        self, features: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Raw features (batch, time, n_features) -> scaled response (batch, time), final (h, c)."""
        y, state = super().forward(features, state)
        return y.squeeze(-1), state


# ---------------------------------------------------------------------------------------------
# Streaming inference


_LSTM_WEIGHTS = ("weight_ih", "weight_hh", "bias_ih", "bias_hh")


def _lstm_weights(model: nn.Module) -> dict[str, torch.Tensor]:
    """The single LSTM layer's weight_ih, weight_hh, bias_ih, bias_hh (typed access)."""
    lstm = cast(nn.LSTM, model.lstm)
    return {k: cast(torch.Tensor, getattr(lstm, f"{k}_l0")) for k in _LSTM_WEIGHTS}


def _numpy_weights(model: nn.Module) -> dict[str, np.ndarray]:
    sd = {k: v.detach().cpu().double().numpy() for k, v in model.state_dict().items()}
    return sd


_STEP_SLOTS = ("x1", "x2", "tau", "f_ref")  # the argument order of StreamingEstimator.step


class StreamingEstimator:
    """One sample (x1, x2[, tau][, f_ref]) -> hat z (N m), keeping its own LSTM state; plain numpy.

    The input normalisation and the response scaling are folded into the weights, and the three
    sigmoid gates are computed as 0.5 tanh(x / 2) + 0.5 so that one tanh covers all four gates.
    """

    def __init__(self, model: LSTMEstimator) -> None:
        w = _numpy_weights(model)
        hidden = model.config.hidden_size
        self.config = model.config
        self.features = model.config.features
        mean, std = np.array(model.normalisation.mean), np.array(model.normalisation.std)
        w_ih = w["lstm.weight_ih_l0"] / std  # (4H, F), acting on raw features
        b = w["lstm.bias_ih_l0"] + w["lstm.bias_hh_l0"] - w_ih @ mean
        # step() takes (x1, x2, tau[, f_ref]) in this order whatever the config's feature order:
        # each feature's column goes to its slot, an absent feature's slot has zero weight (the
        # f_ref slot exists only for a network that reads it, so the others keep their sums).
        self._takes_f = "f_ref" in self.features
        n_slots = len(_STEP_SLOTS) - (0 if self._takes_f else 1)
        slots = np.zeros((w_ih.shape[0], n_slots))
        for j, name in enumerate(self.features):
            slots[:, _STEP_SLOTS.index(name)] = w_ih[:, j]
        w_all = np.concatenate([slots, w["lstm.weight_hh_l0"]], axis=1)  # (4H, slots + H)
        gate_scale = np.full(4 * hidden, 0.5)  # PyTorch gate order: i, f, g, o
        gate_scale[2 * hidden : 3 * hidden] = 1.0
        self._w = np.ascontiguousarray(w_all * gate_scale[:, None])
        self._b = b * gate_scale
        self._w_out = w["head.weight"][0] / model.config.response_scale
        self._b_out = float(w["head.bias"][0]) / model.config.response_scale
        self._n_in = n_slots
        self._takes_tau = "tau" in self.features
        self._hidden = hidden
        self._v = np.zeros(self._n_in + hidden)  # [x1, x2, tau, (f_ref,) h]
        self._h = self._v[self._n_in :]  # view: the hidden state
        self._c = np.zeros(hidden)
        self._g = np.empty(4 * hidden)  # tanh of the gate pre-activations
        self._s = np.empty(4 * hidden)  # 0.5 tanh + 0.5: the sigmoid gates
        self._tmp = np.empty(hidden)
        # PyTorch gate order i, f, g, o: views made once, not per step
        self._si, self._sf, self._so = (self._s[k * hidden : (k + 1) * hidden] for k in (0, 1, 3))
        self._gg = self._g[2 * hidden : 3 * hidden]

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> StreamingEstimator:
        return cls(load_checkpoint(path).model)

    def reset(self) -> None:
        """Zero hidden and cell state (the state the batch forward starts from)."""
        self._h[:] = 0.0
        self._c[:] = 0.0

    def step(
        self, x1: float, x2: float, tau: float | None = None, f_ref: float | None = None
    ) -> float:
        """Advance one sample: x1 (rad), x2 (rad/s), tau (N m) and f_ref (Hz), each when a
        feature -> hat z (N m)."""
        v, g, c, tmp = self._v, self._g, self._c, self._tmp
        v[0] = x1
        v[1] = x2
        if self._takes_tau:
            if tau is None:
                raise ValueError("this estimator takes tau as a feature; got tau=None")
            v[2] = tau
        if self._takes_f:
            if f_ref is None:
                raise ValueError("this estimator takes f_ref (Hz) as a feature; got f_ref=None")
            v[3] = f_ref
        np.dot(self._w, v, out=g)
        g += self._b
        np.tanh(g, out=g)
        np.multiply(g, 0.5, out=self._s)
        self._s += 0.5
        c *= self._sf  # c = f c + i g
        np.multiply(self._si, self._gg, out=tmp)
        c += tmp
        np.tanh(c, out=tmp)
        np.multiply(self._so, tmp, out=self._h)  # h = o tanh(c)
        return float(self._w_out @ self._h) + self._b_out

    def run(self, features: np.ndarray) -> np.ndarray:
        """Step through raw features (time, n_features) from the current state -> hat z (time,)."""
        cols = {name: j for j, name in enumerate(self.features)}

        def arg(row: np.ndarray, name: str, absent: float | None) -> float | None:
            return float(row[cols[name]]) if name in cols else absent

        return np.array(
            [
                self.step(
                    cast(float, arg(row, "x1", 0.0)),
                    cast(float, arg(row, "x2", 0.0)),
                    arg(row, "tau", None),
                    arg(row, "f_ref", None),
                )
                for row in np.asarray(features, dtype=float)
            ]
        )


class _TorchCellStep:
    """The reference step with ``torch.nn.LSTMCell`` in float64 (same weights; for the benchmark
    and tests)."""

    def __init__(self, model: _LSTMNetwork[Any]) -> None:
        self.config = model.config
        n, hidden = len(model.config.features), model.config.hidden_size
        self.cell = nn.LSTMCell(n, hidden).double()
        self.head = nn.Linear(hidden, model.OUTPUTS).double()
        with torch.no_grad():
            for name in _LSTM_WEIGHTS:
                getattr(self.cell, name).copy_(getattr(model.lstm, f"{name}_l0"))
            self.head.load_state_dict(model.head.state_dict())
        self.mean = model.feature_mean.detach().double().cpu()
        self.std = model.feature_std.detach().double().cpu()
        self.reset()

    def reset(self) -> None:
        self.state = (torch.zeros(1, self.config.hidden_size, dtype=torch.float64),) * 2


class TorchStreamingEstimator(_TorchCellStep):
    """The planar reference step (``_TorchCellStep``)."""

    @torch.no_grad()
    def step(
        self, x1: float, x2: float, tau: float | None = None, f_ref: float | None = None
    ) -> float:
        given = {"x1": x1, "x2": x2, "tau": tau, "f_ref": f_ref}
        for name in ("tau", "f_ref"):
            if name in self.config.features and given[name] is None:
                raise ValueError(f"this estimator takes {name} as a feature; got {name}=None")
        vals = [given[name] for name in self.config.features]  # the config's feature order
        x = (torch.tensor([vals], dtype=torch.float64) - self.mean) / self.std
        self.state = self.cell(x, self.state)
        return float(self.head(self.state[0])[0, 0]) / self.config.response_scale


# ---------------------------------------------------------------------------------------------
# The 2-DoF estimator: (x1_a, x1_b, x2_a, x2_b[, tau_a, tau_b][, f_ref]) -> (hat z_a, hat z_b)

CHECKPOINT_FORMAT_2D = "srm-lstm-estimator-2d/1"
INPUTS_2D = (*FEATURES_2D, "f_ref")
_STEP_SLOTS_2D = INPUTS_2D  # the argument order of StreamingEstimator2D.step, flattened
_Pair = np.ndarray | tuple[float, float]  # a step's 2-vector argument: (axis a, axis b)


@dataclass(frozen=True)
class EstimatorConfig2D(_NetworkConfig):
    """Table I's network about two axes: one LSTM layer, a linear head with two outputs, the
    response scaled by 1e4 (output = 1e4 (z_a, z_b) / N m).

    ``hidden_size`` 10: Table I's 5 units per axis. Two planar estimators then fit in it exactly,
    block-diagonally (``LSTMEstimator2D.from_planar``), and the cross weights between the blocks
    are the room left for the coupling of the axes (the isotropic element's norm coupling).
    """

    features: tuple[str, ...] = ("x1_a", "x1_b", "x2_a", "x2_b")
    hidden_size: int = 10  # Table I's 5 per axis
    response_scale: float = 1.0e4  # Table I
    INPUTS: ClassVar[tuple[str, ...]] = INPUTS_2D


def _on_axis(feature: str, axis: str) -> str:
    """A planar feature's 2-D name on ``axis`` ("x1" -> "x1_a"); f_ref is shared by the axes."""
    return feature if feature == "f_ref" else f"{feature}_{axis}"


class LSTMEstimator2D(_LSTMNetwork[EstimatorConfig2D]):
    """Table I about two axes: sequence input -> 1 LSTM layer -> linear head; output
    1e4 (hat z_a, hat z_b), (batch, time, 2). The feature z-scores live inside as buffers, as in
    ``LSTMEstimator``."""

    OUTPUTS: ClassVar[int] = 2

    @classmethod
    def from_planar(cls, a: LSTMEstimator, b: LSTMEstimator) -> LSTMEstimator2D:
        """Two planar estimators, one per axis, as one block-diagonal 2-D network: units 0..H_a-1
        of each gate are a's (reading axis a's features), the next H_b are b's, every cross
        weight zero, the head's row i reading block i alone. It computes the two planar networks
        (x1, x2[, tau] of axis a -> hat z_a; of axis b -> hat z_b) in one LSTM, their z-score
        buffers copied as they are; f_ref, where read, is shared. In the dtype of ``a``; same
        response scale required."""
        if a.config.response_scale != b.config.response_scale:
            raise ValueError("from_planar: the two estimators' response scales differ")
        pairs = (("a", a), ("b", b))
        names = [_on_axis(f, axis) for axis, m in pairs for f in m.config.features]
        features = tuple(dict.fromkeys(names))
        means: dict[str, float] = {}
        stds: dict[str, float] = {}
        for axis, m in pairs:
            norm_m = m.normalisation
            for f, mu, sd in zip(norm_m.features, norm_m.mean, norm_m.std, strict=True):
                key = _on_axis(f, axis)
                if key in means and (means[key], stds[key]) != (mu, sd):
                    raise ValueError("from_planar: the two estimators normalise f_ref differently")
                means[key], stds[key] = mu, sd
        ha, hb = a.config.hidden_size, b.config.hidden_size
        config = EstimatorConfig2D(
            features=features, hidden_size=ha + hb, response_scale=a.config.response_scale
        )
        norm = Normalisation(
            features, tuple(means[f] for f in features), tuple(stds[f] for f in features)
        )
        out = cls(config, norm).to(_lstm_weights(a)["weight_ih"].dtype)
        dst = _lstm_weights(out)
        h = ha + hb
        with torch.no_grad():
            for p in out.parameters():
                p.zero_()
            for m, axis, lo, hm in ((a, "a", 0, ha), (b, "b", ha, hb)):
                cols = [features.index(_on_axis(f, axis)) for f in m.config.features]
                out.feature_mean[cols] = m.feature_mean.to(out.feature_mean.dtype)  # as rounded
                out.feature_std[cols] = m.feature_std.to(out.feature_std.dtype)
                dtype = dst["weight_ih"].dtype
                src = {k: v.to(dtype) for k, v in _lstm_weights(m).items()}
                for g in range(4):  # PyTorch gate order i, f, g, o
                    rows = slice(g * h + lo, g * h + lo + hm)
                    own = slice(g * hm, (g + 1) * hm)
                    dst["weight_ih"][rows, cols] = src["weight_ih"][own]
                    dst["weight_hh"][rows, lo : lo + hm] = src["weight_hh"][own]
                    dst["bias_ih"][rows] = src["bias_ih"][own]
                    dst["bias_hh"][rows] = src["bias_hh"][own]
                i = 0 if axis == "a" else 1
                out.head.weight[i, lo : lo + hm] = m.head.weight[0].to(dtype)
                out.head.bias[i] = m.head.bias[0].to(dtype)
        return out.eval()


class StreamingEstimator2D:
    """One sample (x1, x2[, tau][, f_ref]), 2-vectors but f_ref -> (hat z_a, hat z_b) (N m),
    keeping its own LSTM state; plain numpy, the normalisation and response scaling folded into
    the weights as in ``StreamingEstimator``."""

    def __init__(self, model: LSTMEstimator2D) -> None:
        w = _numpy_weights(model)
        self.config = model.config
        self.features = model.config.features
        # The z-scores the network computes with: its buffers (in its dtype), not the exact floats.
        mean, std = w["feature_mean"], w["feature_std"]
        w_ih = w["lstm.weight_ih_l0"] / std  # (4H, F), on raw features
        b = w["lstm.bias_ih_l0"] + w["lstm.bias_hh_l0"] - w_ih @ mean
        slots = np.zeros((w_ih.shape[0], len(_STEP_SLOTS_2D)))
        for j, name in enumerate(self.features):
            slots[:, _STEP_SLOTS_2D.index(name)] = w_ih[:, j]
        self._w = np.concatenate([slots, w["lstm.weight_hh_l0"]], axis=1)  # (4H, 7 + H)
        self._b = b
        self._w_out = w["head.weight"] / model.config.response_scale  # (2, H)
        self._b_out = w["head.bias"] / model.config.response_scale
        self._hidden = model.config.hidden_size
        self._takes_tau = "tau_a" in self.features or "tau_b" in self.features
        self._takes_f = "f_ref" in self.features
        self._v = np.zeros(len(_STEP_SLOTS_2D) + self._hidden)  # [inputs, h]
        self._c = np.zeros(self._hidden)

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> StreamingEstimator2D:
        return cls(load_checkpoint_2d(path).model)

    def reset(self) -> None:
        """Zero hidden and cell state (the state the batch forward starts from)."""
        self._v[len(_STEP_SLOTS_2D) :] = 0.0
        self._c[:] = 0.0

    def step(
        self, x1: _Pair, x2: _Pair, tau: _Pair | None = None, f_ref: float | None = None
    ) -> np.ndarray:
        """Advance one sample: x1 (rad), x2 (rad/s), tau (N m), each (2,), and f_ref (Hz), each
        when read -> (hat z_a, hat z_b) (N m), (2,)."""
        v, h = self._v, self._hidden
        v[0:2] = x1
        v[2:4] = x2
        if self._takes_tau:
            if tau is None:
                raise ValueError("this estimator takes tau as a feature; got tau=None")
            v[4:6] = tau
        if self._takes_f:
            if f_ref is None:
                raise ValueError("this estimator takes f_ref (Hz) as a feature; got f_ref=None")
            v[6] = f_ref
        g = self._w @ v + self._b  # PyTorch gate order i, f, g, o
        i = 0.5 * np.tanh(0.5 * g[:h]) + 0.5
        f = 0.5 * np.tanh(0.5 * g[h : 2 * h]) + 0.5
        o = 0.5 * np.tanh(0.5 * g[3 * h :]) + 0.5
        self._c = f * self._c + i * np.tanh(g[2 * h : 3 * h])
        hidden = o * np.tanh(self._c)
        v[len(_STEP_SLOTS_2D) :] = hidden
        return self._w_out @ hidden + self._b_out

    def run(self, features: np.ndarray) -> np.ndarray:
        """Step through raw features (time, n_features) from the current state -> (time, 2)."""
        cols = {name: j for j, name in enumerate(self.features)}

        def pair(row: np.ndarray, q: str) -> np.ndarray | None:
            names = (f"{q}_a", f"{q}_b")
            if not any(n in cols for n in names):
                return None
            return np.array([row[cols[n]] if n in cols else 0.0 for n in names])

        out = []
        for row in np.asarray(features, dtype=float):
            x1, x2 = pair(row, "x1"), pair(row, "x2")
            f_ref = float(row[cols["f_ref"]]) if "f_ref" in cols else None
            out.append(
                self.step(
                    np.zeros(2) if x1 is None else x1,
                    np.zeros(2) if x2 is None else x2,
                    pair(row, "tau"),
                    f_ref,
                )
            )
        return np.array(out).reshape(-1, 2)


class TorchStreamingEstimator2D(_TorchCellStep):
    """The 2-D reference step (``_TorchCellStep``; for the tests)."""

    @torch.no_grad()
    def step(
        self, x1: _Pair, x2: _Pair, tau: _Pair | None = None, f_ref: float | None = None
    ) -> np.ndarray:
        given: dict[str, float | None] = {"f_ref": f_ref}
        for q, pair in (("x1", x1), ("x2", x2), ("tau", tau)):
            for i, axis in enumerate(("a", "b")):
                given[f"{q}_{axis}"] = None if pair is None else float(pair[i])
        missing = [f for f in self.config.features if given[f] is None]
        if missing:
            raise ValueError(f"this estimator takes {missing} as features; got None")
        x = torch.tensor([[given[f] for f in self.config.features]], dtype=torch.float64)
        self.state = self.cell((x - self.mean) / self.std, self.state)
        return self.head(self.state[0])[0].numpy() / self.config.response_scale


# ---------------------------------------------------------------------------------------------
# Checkpoints: one layout, one writer and one reader for both estimators, told apart by format


_N = TypeVar("_N", bound=_LSTMNetwork[Any])


@dataclass(frozen=True)
class _Trained(Generic[_N]):
    """A trained estimator with everything needed to use it without its data."""

    model: _N
    band: str
    train_config: dict[str, Any]
    metrics: dict[str, Any]
    params_digest: str | None

    @property
    def normalisation(self) -> Normalisation:
        return self.model.normalisation


@dataclass(frozen=True)
class Checkpoint(_Trained[LSTMEstimator]):
    """A trained planar estimator with everything needed to use it without its data."""

    @property
    def config(self) -> EstimatorConfig:
        return self.model.config


@dataclass(frozen=True)
class Checkpoint2D(_Trained[LSTMEstimator2D]):
    """A trained 2-D estimator with everything needed to use it without its data."""

    @property
    def config(self) -> EstimatorConfig2D:
        return self.model.config


_K = TypeVar("_K", bound=_Trained[Any])


@dataclass(frozen=True)
class _Format(Generic[_K]):
    """A checkpoint format: its name, and the classes a file of it is read back into."""

    name: str
    config: type[_NetworkConfig]
    model: type[_LSTMNetwork[Any]]
    checkpoint: type[_K]


_PLANAR = _Format(CHECKPOINT_FORMAT, EstimatorConfig, LSTMEstimator, Checkpoint)
_TWO_AXES = _Format(CHECKPOINT_FORMAT_2D, EstimatorConfig2D, LSTMEstimator2D, Checkpoint2D)
# The payload's fields besides the weights, all covered by the content digest.
_FIELDS = ("format", "config", "normalisation", "band", "train_config", "metrics", "params_digest")
_REMEDY = "retrain it (`srm train`)"
_DTYPES = (torch.float16, torch.float32, torch.float64)


def checkpoint_digest(payload: dict[str, Any]) -> str:
    """sha256 over the payload: the canonical JSON of every field but the weights, then each
    tensor's name, dtype, shape and bytes in name order."""
    state = payload["state_dict"]
    head = {k: payload[k] for k in _FIELDS}
    head["tensors"] = {k: [str(v.dtype), list(v.shape)] for k, v in sorted(state.items())}
    h = hashlib.sha256(canonical_json(head).encode())
    for name in sorted(state):
        h.update(b"\0" + name.encode() + b"\0")
        # The values in C order, whatever strides the file gave the tensor.
        h.update(np.ascontiguousarray(state[name].detach().cpu().numpy()).tobytes())
    return h.hexdigest()


def save_checkpoint(
    path: str | Path,
    model: LSTMEstimator | LSTMEstimator2D,
    *,
    band: str,
    train_config: dict[str, Any],
    metrics: dict[str, Any],
    params_digest: str | None = None,
) -> Path:
    """Write a checkpoint (tensors and plain python types only, loadable with weights_only),
    with its ``content_sha256`` (``checkpoint_digest``) inside, verified on load: a planar
    estimator's in ``CHECKPOINT_FORMAT`` (``load_checkpoint``), a 2-D one's, with the same
    fields, in ``CHECKPOINT_FORMAT_2D`` (``load_checkpoint_2d``)."""
    fmt = _TWO_AXES if isinstance(model, LSTMEstimator2D) else _PLANAR
    payload = {
        "format": fmt.name,
        "config": model.config.to_dict(),
        "normalisation": model.normalisation.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "band": band,
        "train_config": train_config,
        "metrics": metrics,
        "params_digest": params_digest,
    }
    payload[DIGEST_FIELD] = checkpoint_digest(payload)
    return atomic_write(Path(path), lambda tmp: torch.save(payload, tmp))


save_checkpoint_2d = save_checkpoint  # the one writer: the estimator's class picks the format


def _check_payload(payload: dict[str, Any], check: FileCheck, fmt: _Format[Any]) -> None:
    """Types of every field, so that the digest and the model can be built from them."""
    for key in (*_FIELDS, "state_dict", DIGEST_FIELD):
        check.get(payload, key)
    cfg = check.mapping(payload["config"], "config", ("features", "hidden_size", "response_scale"))
    extra = sorted(set(cfg) - {f.name for f in dataclasses.fields(fmt.config)})
    if extra:
        raise check.error("config", extra, "only features, hidden_size, response_scale")
    check.strings(cfg["features"], "config.features", fmt.config.INPUTS)
    check.integer(cfg["hidden_size"], "config.hidden_size", lo=1)
    check.number(cfg["response_scale"], "config.response_scale", lo=0.0, lo_open=True)
    norm = check.mapping(payload["normalisation"], "normalisation", ("features", "mean", "std"))
    n = len(check.strings(norm["features"], "normalisation.features", fmt.config.INPUTS))
    check.numbers(norm["mean"], "normalisation.mean", length=n)
    check.numbers(norm["std"], "normalisation.std", length=n, lo=0.0, lo_open=True)
    state = check.mapping(payload["state_dict"], "state_dict")
    for name, tensor in state.items():
        if not isinstance(tensor, torch.Tensor) or tensor.dtype not in _DTYPES:
            raise check.error(f"state_dict.{name}", tensor, "a float16/32/64 tensor")
    check.string(payload["band"], "band")
    check.mapping(payload["train_config"], "train_config")
    check.mapping(payload["metrics"], "metrics")
    if payload["params_digest"] is not None:
        check.string(payload["params_digest"], "params_digest")
    if not is_sha256(payload[DIGEST_FIELD]):
        raise check.error(DIGEST_FIELD, payload[DIGEST_FIELD], "64 lower-case hex digits")
    try:
        canonical_json({k: payload[k] for k in _FIELDS})
    except (TypeError, ValueError) as exc:  # not plain JSON types (a foreign writer)
        raise check.error("train_config/metrics", str(exc), "plain JSON values") from None


def load_checkpoint(path: str | Path, *, config: EstimatorConfig | None = None) -> Checkpoint:
    """Load a planar estimator's checkpoint, refused unless every field is well formed and its
    content digest matches; with ``config``, fail clearly if the checkpoint was built
    differently."""
    return _load(path, _PLANAR, config)


def load_checkpoint_2d(
    path: str | Path, *, config: EstimatorConfig2D | None = None
) -> Checkpoint2D:
    """``load_checkpoint`` for a 2-D estimator's file (``CHECKPOINT_FORMAT_2D``), the same
    checks."""
    return _load(path, _TWO_AXES, config)


def _load(path: str | Path, fmt: _Format[_K], config: _NetworkConfig | None) -> _K:
    """Read a checkpoint of format ``fmt`` with every check of ``load_checkpoint``."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"estimator checkpoint not found: {path}") from None
    except Exception as exc:  # truncated zip, not a torch file, unpickling refused
        raise ValueError(
            f"{path}: not a readable estimator checkpoint ({exc}); {_REMEDY}"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != fmt.name:
        got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"{path}: expected checkpoint format {fmt.name!r}, got {got!r}; {_REMEDY}")
    check = FileCheck(path, _REMEDY)
    if DIGEST_FIELD not in payload:
        raise ValueError(
            f"{path}: no {DIGEST_FIELD} (its content digest): written by an older version, or "
            f"edited; {_REMEDY}"
        )
    _check_payload(payload, check, fmt)
    # The zip's CRCs are not checked by torch: this digest is what catches a changed byte.
    actual = checkpoint_digest(payload)
    if actual != payload[DIGEST_FIELD]:
        raise ValueError(
            f"{path}: content does not match its {DIGEST_FIELD} (stored "
            f"{payload[DIGEST_FIELD][:12]}..., content {actual[:12]}...): the file was changed "
            f"or corrupted after it was written; {_REMEDY}"
        )
    for name, tensor in payload["state_dict"].items():
        if not torch.isfinite(tensor).all():
            raise check.error(f"state_dict.{name}", "non-finite values", "finite weights")
    try:
        stored = fmt.config.from_dict(payload["config"])
        normalisation = Normalisation.from_dict(payload["normalisation"])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}; {_REMEDY}") from None
    if config is not None and config != stored:
        diffs = [
            f"{f.name}: checkpoint {getattr(stored, f.name)!r} vs requested "
            f"{getattr(config, f.name)!r}"
            for f in dataclasses.fields(fmt.config)
            if getattr(stored, f.name) != getattr(config, f.name)
        ]
        raise ValueError(f"{path}: checkpoint incompatible with the requested config: {diffs}")
    try:
        model = fmt.model(stored, normalisation)
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: weights do not fit config {stored}: {exc}") from None
    model.eval()
    return fmt.checkpoint(
        model=model,
        band=payload["band"],
        train_config=dict(payload["train_config"]),
        metrics=dict(payload["metrics"]),
        params_digest=payload["params_digest"],
    )
