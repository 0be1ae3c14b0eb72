"""Training loop for the LSTM hysteresis estimators (paper III, Table I: Adam, 5000 epochs).

An "epoch" here is one Adam step on one mini-batch of ``batch_size`` windows of ``window`` samples,
each window drawn at random (run and start) from the training runs. The first ``warmup`` samples
of every window only settle the LSTM state from zero and are left out of the loss. With the
defaults (60 windows of 500 samples = 20 s at 25 Hz) one epoch sees 10 min of robot time, and 5000
epochs about 200 passes over 20 min of data.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from srm.learn.estimator import (
    EstimatorConfig,
    EstimatorConfig2D,
    LSTMEstimator,
    LSTMEstimator2D,
    Normalisation,
)
from srm.learn.targets import nrmse
from srm.twin.atomic import atomic_write


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser and batching settings (the paper's solver and epoch count; the rest ours)."""

    epochs: int = 5000  # Table I
    batch_size: int = 60  # windows per mini-batch (= per epoch)
    window: int = 500  # samples per window (20 s at 25 Hz)
    warmup: int = 50  # samples at the start of a window excluded from the loss (2 s)
    lr: float = 1.0e-2  # Adam initial learning rate, decayed by a cosine to lr * lr_final
    lr_final: float = 0.05
    grad_clip: float = 1.0  # max gradient norm
    seed: int = 0
    device: str = "auto"  # "auto" (cuda when present), "cpu" or "cuda"
    threads: int = 1  # torch CPU threads (a 5-unit LSTM runs fastest on one; 0: all cores)

    def __post_init__(self) -> None:
        checks = {
            "epochs": self.epochs >= 1,
            "batch_size": self.batch_size >= 1,
            "window": self.window >= 2,
            "warmup": 0 <= self.warmup < self.window,
            "lr": math.isfinite(self.lr) and self.lr > 0,
            "lr_final": 0 < self.lr_final <= 1,
            "grad_clip": self.grad_clip > 0,
            "threads": self.threads >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"TrainConfig.{name} is out of range, got {getattr(self, name)!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"TrainConfig.device must be auto, cpu or cuda, got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrainResult:
    model: Any  # LSTMEstimator or LSTMEstimator2D, on the CPU, in eval mode
    losses: np.ndarray  # (epochs,) mean squared error in scaled response units (1e4 z)^2
    wall_time: float  # s, the optimisation loop alone
    device: str


def _device(name: str) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def train_estimator(
    features: np.ndarray,
    target: np.ndarray,
    *,
    normalisation: Normalisation,
    config: EstimatorConfig = EstimatorConfig(),  # noqa: B008 (frozen)
    train: TrainConfig = TrainConfig(),
    weight: np.ndarray | None = None,
    progress: bool = True,
    desc: str = "train",
    position: int = 0,
) -> TrainResult:
    """Fit hat z to ``target`` (N m) on runs of ``features`` (runs, samples, n_features).

    ``weight`` (runs, samples), optional: 1 where a sample counts in the loss, 0 where it does not
    (e.g. the step transients of ``Dataset.transient_mask``).

    Seeded and deterministic: the same inputs and ``train.seed`` give the same weights on a device.
    torch's thread count and determinism flag are restored on return.
    """
    return _fit(
        *_checked(features, target, weight, config, train, outputs=()),
        lambda: LSTMEstimator(config, normalisation),
        config.response_scale,
        train,
        {"desc": desc, "position": position, "enabled": progress},
    )


def train_estimator_2d(
    features: np.ndarray,
    target: np.ndarray,
    *,
    normalisation: Normalisation,
    config: EstimatorConfig2D = EstimatorConfig2D(),  # noqa: B008 (frozen)
    train: TrainConfig = TrainConfig(),
    weight: np.ndarray | None = None,
    progress: bool = False,
    desc: str = "train 2-D",
    position: int = 0,
) -> TrainResult:
    """``train_estimator`` for the 2-DoF network: (hat z_a, hat z_b) fitted to ``target``
    (runs, samples, 2) (N m) by the same loop and settings; the loss is the mean over both axes of
    the squared error in 1e4 z. ``weight`` (runs, samples) or (runs, samples, 2)."""
    return _fit(
        *_checked(features, target, weight, config, train, outputs=(2,)),
        lambda: LSTMEstimator2D(config, normalisation),
        config.response_scale,
        train,
        {"desc": desc, "position": position, "enabled": progress},
    )


def _checked(
    features: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray | None,
    config: EstimatorConfig | EstimatorConfig2D,
    train: TrainConfig,
    *,
    outputs: tuple[int, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both trainers' inputs as float32, checked: features (runs, samples, n_features),
    target (runs, samples, *outputs), weight of the target's shape (default ones; with outputs,
    (runs, samples) too, the same for every output), runs no shorter than a window."""
    features = np.asarray(features, dtype=np.float32)
    target = np.asarray(target, dtype=np.float32)
    if features.ndim != 3 or features.shape[2] != len(config.features):
        raise ValueError(
            f"features must be (runs, samples, {len(config.features)}), got {features.shape}"
        )
    shape = (*features.shape[:2], *outputs)
    if target.shape != shape:
        raise ValueError(f"target must be {shape}, got {target.shape}")
    weight = np.ones(shape, np.float32) if weight is None else np.asarray(weight, np.float32)
    allowed = f"{shape}"
    if outputs:
        allowed = f"{shape[:2]} or {shape}"
        if weight.shape == shape[:2]:
            weight = np.repeat(weight[..., None], outputs[0], axis=-1)
    if weight.shape != shape:
        raise ValueError(f"weight must be {allowed}, got {weight.shape}")
    if features.shape[1] < train.window:
        raise ValueError(f"runs have {features.shape[1]} samples, fewer than window={train.window}")
    return features, target, weight


def _fit(
    features: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    make_model: Callable[[], torch.nn.Module],
    response_scale: float,
    train: TrainConfig,
    bar_args: dict[str, Any],
) -> TrainResult:
    """The optimisation loop of both trainers (inputs already checked): the model is made after
    the seed is set, so its initial weights are the seed's. torch's thread count and determinism
    flag are restored on return."""
    device = _device(train.device)
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(train.threads or os.cpu_count() or 1)
    torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")
    try:
        return _loop(features, target, weight, make_model, response_scale, train, device, bar_args)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def _loop(
    features: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    make_model: Callable[[], torch.nn.Module],
    response_scale: float,
    train: TrainConfig,
    device: torch.device,
    bar_args: dict[str, Any],
) -> TrainResult:
    n_runs, n_samples, _ = features.shape
    torch.manual_seed(train.seed)
    rng = np.random.default_rng(train.seed)

    model = make_model().to(device)
    opt = torch.optim.Adam(model.parameters(), lr=train.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=train.epochs, eta_min=train.lr * train.lr_final
    )
    x_all = torch.from_numpy(features).to(device)
    y_all = torch.from_numpy(target * np.float32(response_scale)).to(device)
    w_all = torch.from_numpy(weight).to(device)
    offsets = torch.arange(train.window, device=device)
    losses = np.empty(train.epochs)

    bar = _progress(train.epochs, **bar_args)
    t0 = time.perf_counter()
    for epoch in range(train.epochs):
        runs = torch.from_numpy(rng.integers(0, n_runs, train.batch_size)).to(device)
        starts = rng.integers(0, n_samples - train.window + 1, train.batch_size)
        idx = torch.from_numpy(starts).to(device)[:, None] + offsets  # (batch, window)
        x = x_all[runs[:, None], idx]
        y = y_all[runs[:, None], idx]
        w = w_all[runs[:, None], idx][:, train.warmup :]
        pred, _ = model(x)
        err2 = (pred[:, train.warmup :] - y[:, train.warmup :]) ** 2
        loss = torch.sum(err2 * w) / torch.clamp(torch.sum(w), min=1.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), train.grad_clip)
        opt.step()
        sched.step()
        losses[epoch] = loss.item()
        if bar is not None and (epoch % 25 == 0 or epoch == train.epochs - 1):
            bar.set_postfix(loss=f"{losses[epoch]:.4g}")
            bar.update(epoch + 1 - bar.n)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    return TrainResult(model=model.cpu().eval(), losses=losses, wall_time=wall, device=device.type)


def _progress(total: int, *, desc: str, position: int, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(
        total=total, desc=desc, unit="epoch", leave=False, mininterval=0.5, position=position
    )


def evaluate(
    model: LSTMEstimator | LSTMEstimator2D, features: np.ndarray, ref: np.ndarray, *, warmup: int
) -> float:
    """NRMSE of hat z over whole runs (runs, samples, F) from a zero state, less the first
    ``warmup`` samples of each run."""
    z = model.predict(features)
    return nrmse(z[:, warmup:], np.asarray(ref)[:, warmup:])


def plot_loss(losses: np.ndarray, path: str | Path, *, title: str = "") -> Path:
    """Save the loss curve (log scale) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.semilogy(np.arange(1, len(losses) + 1), losses, lw=0.8)
    ax.set_xlabel("epoch (one mini-batch)")
    ax.set_ylabel("MSE of 1e4 z (N m)^2")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    try:
        return atomic_write(Path(path), lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)
