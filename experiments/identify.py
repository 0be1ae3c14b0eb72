"""``srm identify``: paper II.C on the twin as a black box -> DIR/identification.json and Fig. 2.

The identification sees only commands and the sensor's x1 (``srm.sysid``). The twin's own 1-DoF
quantities (``Reduction``) are sampled afterwards into the ``truth`` entry, beside the estimates,
so a reader sees the identification error; they never feed the estimates.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from srm.experiments import files
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.progress import header, snapshot, stage, summary
from srm.learn.targets import BranchCentre
from srm.sysid.decay import DecayConfig
from srm.sysid.plant import Identification, PlantModel, identify
from srm.sysid.staircase import QUICK_STEP, SweepConfig, SweepResult
from srm.twin.atomic import atomic_write, atomic_write_json
from srm.twin.params import SRMParams

TRUTH_POINTS = 101  # samples of the true R(x1), M(x1) over the identified range


def sweep_config(*, quick: bool) -> SweepConfig:
    """The paper's 5 mbar staircase, or 50 mbar for --quick."""
    return SweepConfig(step=QUICK_STEP) if quick else SweepConfig()


class _TruthRecorder:
    """The identification's twin with a log of (measured x1, true x1, z_true) per sample. What
    the identification sees (``reset``, ``step``, ``gamma``) is the twin's own, untouched."""

    def __init__(self, twin: Any) -> None:
        self.twin = twin
        self.gamma = twin.gamma
        self.log: list[tuple[float, float, float]] = []

    def reset(self) -> Any:
        self.log.clear()
        return self.twin.reset()

    def step(self, command: float) -> Any:
        m = self.twin.step(command)
        t = self.twin.truth()
        self.log.append((m.x1, t.x1, t.z_true))
        return m


def branch_centre_from_log(loop: SweepResult, log: np.ndarray, sweep: SweepConfig) -> BranchCentre:
    """``BranchCentre`` from the staircase ``loop`` and the ``_TruthRecorder`` log of the twin it
    ran on, read over the same settled windows that give the identified x1."""
    log = np.asarray(log, dtype=float)
    k, n = sweep.settle_samples, loop.command.size
    # The branches' holds are the last samples of the log; each result is its last k samples.
    ends_up = len(log) - loop.hold_ascending.sum() - loop.hold_descending.sum()
    ends_up += np.cumsum(loop.hold_ascending) - 1
    ends_dn = ends_up[-1] + np.cumsum(loop.hold_descending[-2::-1])  # commands n-2 .. 0
    windows = np.stack([log[e + 1 - k : e + 1] for e in np.concatenate([ends_up, ends_dn])])
    measured = windows[:, :, 0].mean(axis=1)
    if not np.array_equal(measured, np.r_[loop.x1_ascending, loop.x1_descending[-2::-1]]):
        raise RuntimeError("branch centre: the truth log does not line up with the sweep's holds")
    x1, z = windows[:, :, 1].mean(axis=1), windows[:, :, 2].mean(axis=1)
    top = n - 1  # shared by both branches
    x_mean = 0.5 * (x1[:n] + np.r_[x1[n:][::-1], x1[top]])
    z_mean = 0.5 * (z[:n] + np.r_[z[n:][::-1], z[top]])
    return BranchCentre(x1=x_mean, z=z_mean)


def _truth(
    params: SRMParams, idn: Identification, seed: int, centre: BranchCentre
) -> dict[str, Any]:
    """The twin's own D, R(x1), M(x1) over the identified range and the exact branch centre of
    the identified loop, with the estimates beside them."""
    from srm.twin.twin import Twin  # evaluation only, after the identification is complete

    red = Twin(params=params, seed=seed).reduction
    lo, hi = idn.restorative.x1_range
    x1 = np.linspace(lo, hi, TRUTH_POINTS)
    r_true = np.asarray(red.R(x1), dtype=float)
    m_true = np.asarray(red.M(x1), dtype=float)
    r_hat = np.asarray(idn.plant.R(x1), dtype=float)
    m_hat = np.asarray(idn.plant.M(x1), dtype=float)
    tau = idn.sweep.tau
    span = float(tau.max() - tau.min())
    d_true = float(red.D)
    return {
        "branch_centre": centre.to_dict(),
        "D": d_true,
        "x1": x1.tolist(),
        "R": r_true.tolist(),
        "M": m_true.tolist(),
        "hat_R": r_hat.tolist(),
        "hat_M": m_hat.tolist(),
        "errors": {
            "D_relative": idn.plant.D / d_true - 1.0,
            "D_inertia_route_relative": idn.damping.damping_inertia / d_true - 1.0,
            "R_rms_of_moment_range": float(np.sqrt(np.mean((r_hat - r_true) ** 2)) / span),
            "R_max_of_moment_range": float(np.max(np.abs(r_hat - r_true)) / span),
            "M_max_relative": float(np.max(np.abs(m_hat / m_true - 1.0))),
        },
    }


def _figure(idn: Identification, truth: dict[str, Any], path: Path) -> None:
    """Paper Fig. 2: bending angle vs actuation moment, both branches and the fitted hat R."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sw = idn.sweep
    lo, hi = idn.restorative.x1_range
    xg = np.linspace(lo, hi, 400)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.plot(sw.tau * 1e3, sw.x1_ascending, ".", ms=3, color="tab:blue", label="ascending")
    ax.plot(sw.tau * 1e3, sw.x1_descending, ".", ms=3, color="tab:red", label="descending")
    ax.plot(sw.tau * 1e3, sw.x1_mean, "-", lw=0.8, color="0.4", label="mean of the branches")
    ax.plot(np.asarray(idn.plant.R(xg)) * 1e3, xg, "-", lw=1.8, color="k", label=r"fitted $\hat R$")
    ax.plot(
        np.asarray(truth["R"]) * 1e3,
        truth["x1"],
        "--",
        lw=1.0,
        color="tab:green",
        label="twin's true R (evaluation)",
    )
    ax.set_xlabel(r"actuation moment $\tau$ (mN m)")
    ax.set_ylabel(r"bending angle $x_1$ (rad)")
    ax.set_title("Hysteresis loop (paper Fig. 2)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=8)
    # The loop is a few hundredths of a rad wide on an axis of about 2 rad: a zoomed inset on the
    # part where the branches are farthest apart shows them separate.
    tau = sw.tau * 1e3
    gap = np.abs(np.asarray(sw.x1_descending) - np.asarray(sw.x1_ascending))
    i = int(np.argmax(gap))
    half_w = 0.04 * float(np.ptp(tau))  # mN m: the inset spans 8 % of the moment range
    sel = np.abs(tau - tau[i]) <= half_w
    ys = np.concatenate([sw.x1_ascending[sel], sw.x1_descending[sel]])
    pad = 0.1 * float(np.ptp(ys)) + 1e-6
    inset = ax.inset_axes((0.6, 0.07, 0.37, 0.36))
    inset.plot(tau, sw.x1_ascending, ".-", ms=3, lw=0.6, color="tab:blue")
    inset.plot(tau, sw.x1_descending, ".-", ms=3, lw=0.6, color="tab:red")
    inset.plot(tau, sw.x1_mean, "-", lw=0.8, color="0.4")
    inset.plot(np.asarray(idn.plant.R(xg)) * 1e3, xg, "-", lw=1.2, color="k")
    inset.set_xlim(tau[i] - half_w, tau[i] + half_w)
    inset.set_ylim(float(ys.min()) - pad, float(ys.max()) + pad)
    inset.tick_params(labelsize=7)
    inset.grid(True, lw=0.3)
    inset.set_title(f"zoom: widest gap {gap[i]:.3f} rad", fontsize=7)
    ax.indicate_inset_zoom(inset, edgecolor="0.3")
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    finally:
        plt.close(fig)


def run_identification(
    params: SRMParams,
    out_dir: str | Path,
    *,
    quick: bool = False,
    seed: int = 0,
    sweep: SweepConfig | None = None,
    decay: DecayConfig | None = None,
    progress: bool = True,
) -> PlantModel:
    """Identify the plant on the twin (paper II.C), write DIR/identification.json and Fig. 2.

    Everything is measured and fitted before anything is written, and the JSON is written last
    and atomically: on an error no result file appears. ``sweep``/``decay`` override the profile.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    sweep = sweep or sweep_config(quick=quick)
    decay = decay or DecayConfig()
    n_holds = 2 * sweep.commands().size - 1
    t0 = time.perf_counter()
    recorders: list[_TruthRecorder] = []

    def recording_twin(p: SRMParams, s: int) -> _TruthRecorder:
        from srm.twin.twin import Twin

        recorders.append(_TruthRecorder(Twin(params=p, seed=s)))
        return recorders[-1]

    profile = "quick" if quick else "default"
    with (
        stage(
            f"identify (paper II.C, {profile} profile): static sweep of {n_holds} holds "
            f"({sweep.step * 1e3:g} mbar steps), free decay"
        ),
        tqdm(total=n_holds, desc="static sweep", unit="hold", disable=not progress) as bar,
    ):
        idn = identify(
            params,
            seed=seed,
            sweep=sweep,
            decay=decay,
            progress=bar.update,
            twin_factory=recording_twin,
        )
    wall = time.perf_counter() - t0
    # The first twin ran the staircase; its truth log gives the loop's exact branch centre.
    header("identify: the twin's truth beside the estimates, Fig. 2, identification.json")
    centre = branch_centre_from_log(idn.sweep, np.asarray(recorders[0].log), sweep)
    truth = _truth(params, idn, seed, centre)

    fit, dmp = idn.restorative, idn.damping
    result = {
        "damping": idn.plant.D,
        "restorative": {"a": list(fit.map.a), "b": list(fit.map.b), "c": fit.map.c},
        "r2": {"restorative": fit.r2, "damping": dmp.fit.r2},
        "plant": idn.plant.to_dict(),
        "loop": idn.sweep.to_dict(),
        "restorative_fit": fit.to_dict(),
        "damping_fit": dmp.to_dict(),
        "decay_record": {"t": dmp.t.tolist(), "x1": dmp.x1.tolist()},
        "truth": truth,
        "config": {
            "sweep": {k: getattr(sweep, k) for k in sweep.__dataclass_fields__},
            "decay": {k: getattr(decay, k) for k in decay.__dataclass_fields__},
        },
        "meta": {
            "seed": seed,
            "quick": quick,
            "hysteresis": params.hysteresis.type,
            "params_digest": params.digest(),
            "wall_s": wall,
        },
    }
    _figure(idn, truth, out_dir / files.FIG_LOOP)
    # The digest is added last, over the file's parsed content; the numbers are unchanged.
    atomic_write_json(out_dir / files.IDENTIFICATION, files.seal_identification(result))
    return idn.plant


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar on the static sweep"
    )


def headlines(out_dir: str | Path) -> list[str]:
    """One line per headline number of DIR/identification.json (the estimates' errors)."""
    import json

    data = json.loads((Path(out_dir) / files.IDENTIFICATION).read_text())
    err = data["truth"]["errors"]
    return [
        f"hat D = {data['damping']:.4g} N m s/rad ({err['D_relative']:+.1%} against the twin's D)",
        f"hat R: c = {data['restorative']['c']:.4g} N m, RMS error "
        f"{err['R_rms_of_moment_range']:.2%} of the moment range "
        f"(R^2 {data['r2']['restorative']:.4f})",
        f"hat M: max error {err['M_max_relative']:.2%}",
    ]


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    params = load_common_params(args)
    out = Path(args.out)
    before = snapshot(out)
    run_identification(params, out, quick=args.quick, seed=args.seed, progress=not args.no_progress)
    summary("identify", out, before, elapsed=time.perf_counter() - t0, headlines=headlines(out))
    return 0
