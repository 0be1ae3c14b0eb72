"""The paper's figures, drawn from the twin's runs (matplotlib, Agg, headless)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from srm.control.classifier import MODE_NAMES, W_L, stft_dominant_frequency
from srm.control.loop import ClosedLoopResult
from srm.control.references import Reference
from srm.twin.atomic import atomic_write

COLORS = {
    "baseline": "tab:gray",
    "low_omega": "tab:blue",
    "high_omega": "tab:orange",
    "multi_modal": "tab:green",
}


def save(fig: plt.Figure, path: Path) -> Path:
    path = atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)
    return path


def _segment_lines(ax: plt.Axes, reference: Reference) -> None:
    for seg in reference.segments[1:]:
        ax.axvline(seg.start / reference.rate, color="k", lw=0.6, ls=":")


def fig3_classifier(path: Path, reference: Reference) -> Path:
    """Reference, its STFT spectrogram and the chosen mode over time (paper Fig. 3)."""
    stft = stft_dominant_frequency(reference.r1, rate=reference.rate, f_max=0.5)
    t = stft.t
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, reference.r1, "k", lw=1)
    axes[0].set_ylabel("r1 (rad)")
    axes[0].set_title("Reference, its STFT spectrum and the classifier's mode (paper Fig. 3)")
    axes[1].pcolormesh(t, stft.freqs, stft.magnitude.T, shading="auto", cmap="viridis")
    axes[1].plot(t, stft.dominant, "w", lw=1, label="dominant frequency")
    axes[1].axhline(W_L, color="r", lw=1, ls="--", label=f"w_l = {W_L} Hz")
    axes[1].set_ylabel("frequency (Hz)")
    axes[1].legend(loc="upper left", fontsize=8)
    modes = (stft.dominant >= W_L).astype(int)
    axes[2].step(t, modes, "k", where="post")
    axes[2].set_yticks([0, 1], MODE_NAMES)
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        _segment_lines(ax, reference)
    fig.tight_layout()
    return save(fig, path)


def time_histories(
    path: Path, runs: Mapping[str, ClosedLoopResult], reference: Reference, title: str
) -> Path:
    """x1 against r1, the tracking error and the actuation moment of several runs (Figs. 4-6)."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    t = np.arange(reference.n) / reference.rate
    axes[0].plot(t, reference.r1, "k--", lw=1, label="r1")
    for label, res in runs.items():
        color = COLORS.get(res.scheme, None)
        axes[0].plot(res.t, res.x1_true, lw=1, label=label, color=color)
        axes[1].plot(res.t, res.error, lw=1, label=label, color=color)
        axes[2].plot(res.t, res.tau_applied * 1e3, lw=0.8, label=label, color=color)
    axes[0].set_ylabel("x1 (rad)")
    axes[1].set_ylabel("x1 - r1 (rad)")
    axes[2].set_ylabel("tau (mN m)")
    axes[2].set_xlabel("t (s)")
    axes[0].set_title(title)
    axes[0].legend(loc="upper right", fontsize=8, ncol=5)
    for ax in axes:
        _segment_lines(ax, reference)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path)


def fig7_z_estimates(
    path: Path,
    runs: Mapping[str, ClosedLoopResult],
    reference: Reference,
    centre: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Path:
    """z_true against each hat z on the test trajectory: what the paper could not measure.

    Each scheme's run has its own trajectory and so its own true z: one panel per run, its hat z
    against its own true z, and (given ``centre``, ``srm.learn.targets.BranchCentre``) against
    z_true_rel = z_true - z_c(x1), the part an estimator trained on eq. 5 can recover.
    """
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.6 * len(runs)), sharex=True)
    for ax, (label, res) in zip(np.atleast_1d(axes), runs.items(), strict=True):
        color = COLORS.get(res.scheme)
        ax.plot(res.t, res.z_true * 1e3, "0.6", lw=0.8, label="z_true (twin)")
        if centre is not None:
            rel = res.z_true - centre(res.x1_true)
            ax.plot(res.t, rel * 1e3, "k", lw=1.0, label="z_true_rel (twin)")
        ax.plot(res.t, res.z_hat * 1e3, lw=1.0, color=color, label=f"hat z, {label}")
        ax.set_ylabel("z (mN m)")
        ax.legend(fontsize=8, loc="upper right", ncol=2)
        ax.grid(alpha=0.3)
        _segment_lines(ax, reference)
    ax = np.atleast_1d(axes)[-1]
    ax.set_xlabel("t (s)")
    np.atleast_1d(axes)[0].set_title(
        "Hysteresis moment: the twin's truth against each estimate, per run (k_I = 4)"
    )
    fig.tight_layout()
    return save(fig, path)


def tracking_figures(
    out_dir: Path,
    runs: Mapping[str, Mapping[str, ClosedLoopResult]],
    reference: Reference,
    centre: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[Path]:
    out_dir = Path(out_dir)
    k4, k10 = runs["ki_4"], runs["ki_10"]
    single = ("baseline", "low_omega", "high_omega")
    return [
        fig3_classifier(out_dir / "fig3_classifier.png", reference),
        time_histories(
            out_dir / "fig4_single_modal_ki4.png",
            {s: k4[s] for s in single},
            reference,
            "Single-modal schemes, k_I = 4 (paper Fig. 4)",
        ),
        time_histories(
            out_dir / "fig5_single_modal_ki10.png",
            {s: k10[s] for s in single},
            reference,
            "Single-modal schemes, k_I = 10 (paper Fig. 5)",
        ),
        time_histories(
            out_dir / "fig6_multi_modal.png",
            {
                "baseline k_I = 4": k4["baseline"],
                "baseline k_I = 10": _relabel(k10["baseline"]),
                "multi-modal k_I = 4": k4["multi_modal"],
            },
            reference,
            "Baseline (k_I = 4, 10) and multi-modal (k_I = 4) (paper Fig. 6)",
        ),
        fig7_z_estimates(
            out_dir / "fig7_z_estimates.png",
            {s: k4[s] for s in ("low_omega", "high_omega", "multi_modal")},
            reference,
            centre,
        ),
    ]


def _relabel(res: ClosedLoopResult) -> ClosedLoopResult:
    """The same run drawn in another colour (k_I = 10 beside k_I = 4)."""
    import dataclasses

    return dataclasses.replace(res, scheme="baseline_ki10")
