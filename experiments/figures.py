"""The paper's figures, drawn from the twin's runs (matplotlib, Agg, headless)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch
from srm.control.classifier import MODE_NAMES, W_L, stft_dominant_frequency
from srm.control.loop import ClosedLoopResult
from srm.control.references import Reference
from srm.twin.atomic import atomic_write

COLORS = {
    "baseline": "tab:gray",
    "low_omega": "tab:blue",
    "high_omega": "tab:orange",
    "multi_modal": "tab:green",
    "baseline_ki10": "tab:purple",  # Fig. 6's second baseline (``_relabel``)
}


def save(fig: plt.Figure, path: Path) -> Path:
    path = atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)
    return path


def _segment_lines(ax: plt.Axes, reference: Reference) -> None:
    for seg in reference.segments[1:]:
        ax.axvline(seg.start / reference.rate, color="k", lw=0.6, ls=":")


def _mode_spans(ax: plt.Axes, t: np.ndarray, mode: np.ndarray) -> None:
    """Shade each run of the classifier's mode (``ClosedLoopResult.mode``: 0 low, 1 high omega)."""
    mode = np.asarray(mode)
    if mode.size == 0:
        return
    starts = np.flatnonzero(np.r_[True, mode[1:] != mode[:-1]])
    ends = np.r_[starts[1:], mode.size]
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    for a, b in zip(starts, ends, strict=True):
        if mode[a] >= 0:
            color = COLORS[MODE_NAMES[mode[a]]]
            ax.axvspan(t[a], t[b - 1] + dt, color=color, alpha=0.08, lw=0, zorder=0)


def fig3_classifier(path: Path, reference: Reference) -> Path:
    """Reference, its STFT spectrogram and the chosen mode over time (paper Fig. 3)."""
    stft = stft_dominant_frequency(reference.r1, rate=reference.rate, f_max=0.5)
    t = stft.t
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, reference.r1, "k", lw=1)
    axes[0].set_ylabel(r"$r_1$ (rad)")
    axes[0].set_title("Reference, its STFT spectrum and the classifier's mode (paper Fig. 3)")
    mesh = axes[1].pcolormesh(t, stft.freqs, stft.magnitude.T, shading="auto", cmap="viridis")
    axes[1].plot(t, stft.dominant, "w", lw=1, label="dominant frequency")
    axes[1].axhline(W_L, color="r", lw=1, ls="--", label=rf"$\omega_l$ = {W_L} Hz")
    axes[1].set_ylabel("frequency (Hz)")
    axes[1].legend(loc="upper left", fontsize=8)
    # The colourbar sits outside the panel so that the three panels keep one time axis.
    cax = axes[1].inset_axes((1.01, 0.0, 0.015, 1.0))
    fig.colorbar(mesh, cax=cax).set_label("|STFT of $r_1$| (rad)", fontsize=8)
    modes = (stft.dominant >= W_L).astype(int)
    axes[2].step(t, modes, "k", where="post")
    axes[2].set_yticks([0, 1], MODE_NAMES)
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        _segment_lines(ax, reference)
    fig.tight_layout()
    return save(fig, path)


def time_histories(
    path: Path,
    runs: Mapping[str, ClosedLoopResult],
    reference: Reference,
    title: str,
    *,
    modes_of: str | None = None,
) -> Path:
    """x1 against r1, the tracking error and the actuation moment of several runs (Figs. 4-6).

    ``modes_of`` names a multi-modal run of ``runs`` whose classifier mode shades the panels.
    """
    fig, axes = plt.subplots(3, 1, figsize=(10, 8.4), sharex=True)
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
    handles, labels = axes[0].get_legend_handles_labels()
    if modes_of is not None:
        res = runs[modes_of]
        for ax in axes:
            _mode_spans(ax, res.t, res.mode)
        for m in sorted(set(res.mode.tolist()) - {-1}):
            handles.append(Patch(color=COLORS[MODE_NAMES[m]], alpha=0.15))
            labels.append(f"{modes_of}: {MODE_NAMES[m]} mode")
    fig.suptitle(title)
    # Above the panels: the legend covers no curve.
    axes[0].legend(
        handles,
        labels,
        loc="lower left",
        bbox_to_anchor=(0.0, 1.0),
        fontsize=8,
        ncol=min(len(labels), 4 if modes_of is None else 3),
        frameon=False,
    )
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
    fig, axes = plt.subplots(len(runs), 1, figsize=(12, 2.6 * len(runs)), sharex=True)
    for ax, (label, res) in zip(np.atleast_1d(axes), runs.items(), strict=True):
        color = COLORS.get(res.scheme)
        ax.plot(res.t, res.z_true * 1e3, "0.6", lw=0.8, label="z_true (twin)")
        if centre is not None:
            rel = res.z_true - centre(res.x1_true)
            ax.plot(res.t, rel * 1e3, "k", lw=1.0, label="z_true_rel (twin)")
        ax.plot(res.t, res.z_hat * 1e3, lw=1.0, color=color, label=f"hat z, {label}")
        ax.set_ylabel("z (mN m)")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the panel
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
            modes_of="multi-modal k_I = 4",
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
