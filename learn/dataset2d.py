"""Training data for the 2-DoF estimators: open-loop runs of ``Twin2D``, eq. 5 as vectors, files.

The planar data (``srm.learn.dataset``) about two axes. A run drives a fresh
``srm.twin.twin.Twin2D`` open loop with one 2-D excitation (``excitation_2d``: a band's eq. 3 steps
or eq. 4 sines per axis, or in rotating bending planes) at the sensor rate and records what a lab
records: the command (A_a, A_b), tau = gamma o A, the sensor's x1, x2 (2-vectors). Row k holds the
measurement at t_k and the command held over [t_k, t_{k+1}), so eq. 5 and the "tau" features use
the moment applied over the previous sample, as in the plane. Runs are stepped one after the other
(there is no batch twin in 2-D).

The target z* is eq. 5 in vector form (``reconstruct_hysteresis_2d``) with an identified
``PlantModel2D``. The truths, for evaluation only: z_true (the element's moment about each axis),
tau_true, and z_true_rel = z_true - z_c(x1_true) per axis where a branch centre is given per axis
(``BranchCentre``), else z_true itself. Arrays are (runs, samples, 2), axes a, b last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from srm.learn.bands import Band
from srm.learn.dataset import RUN_ARRAYS as RUN_ARRAYS  # the planar names, each (..., 2) here
from srm.learn.dataset import (
    DatasetBase,
    _check_meta,
    _load,
    _provenance,
    _record_run,
    _run_samples,
    _runs_meta,
    _spawn_seeds,
    _stacked,
    _stored_fields,
    _write,
    as_band,
)
from srm.learn.excitation import EXCITATION_KINDS_2D, excitation_2d
from srm.learn.targets import (
    MA_WINDOW,
    BranchCentre,
    Plant2D,
    reconstruct_hysteresis_2d,
)
from srm.twin.atomic import FileCheck

FORMAT = "srm-lstm-dataset-2d/1"
AXES = ("a", "b")
# What an estimator may read, in SI units, per axis: x1 (rad), x2 (rad/s), tau (N m, the moment
# applied over the previous sample).
FEATURES_2D = ("x1_a", "x1_b", "x2_a", "x2_b", "tau_a", "tau_b")
_REMEDY = "regenerate the data (generate_dataset_2d)"


# ---------------------------------------------------------------------------------------------
# Open-loop runs


def band_excitation_2d(
    band: str | Band, kind: str, n: int, *, rate: float, rng: np.random.Generator
) -> np.ndarray:
    """The band's excitation (eq. 3 steps or eq. 4 sines, its amplitude and its options) lifted to
    the 2-DoF command by ``excitation_2d(kind)`` (bar), shape (n, 2)."""
    b = as_band(band)
    options: dict[str, Any] = {"amplitude": b.amplitude}
    if b.excitation == "step":
        options.update(p_update=b.p_update, dwell=b.dwell)
    else:
        options.update(freq_range=b.freq_range)
    return excitation_2d(kind, n, rate=rate, rng=rng, signal=b.excitation, **options)


def run_seeds_2d(seed: int, band: str | Band, kind: str, n_runs: int) -> list[tuple[int, int]]:
    """(twin seed, excitation seed) per run, as ``srm.learn.dataset.run_seeds`` derives them (one
    ``SeedSequence`` spawned per run) from the words (seed, band index, 2, kind index): the dof
    word 2 keeps them apart from the planar runs (whose [seed, index] a trailing word 0 would
    repeat) and the kind's index from the other kind's."""
    if kind not in EXCITATION_KINDS_2D:
        raise ValueError(f"kind must be one of {EXCITATION_KINDS_2D}, got {kind!r}")
    return _spawn_seeds(
        [int(seed), as_band(band).index, 2, EXCITATION_KINDS_2D.index(kind)], n_runs
    )


def simulate_run_2d(
    params: Any,
    *,
    band: str | Band,
    kind: str,
    n_samples: int,
    twin_seed: int,
    excitation_seed: int,
    approximate_2d: bool = True,
) -> dict[str, np.ndarray]:
    """One open-loop run of a fresh ``Twin2D(params, seed=twin_seed)``: arrays (n_samples, 2) of
    command (bar), tau = gamma o A (N m), x1 (rad), x2 (rad/s) and the truths x1_true (rad),
    z_true and tau_true (N m); "gamma" (2,) N m/bar."""
    from srm.twin.twin import Twin2D

    twin = Twin2D(params, seed=twin_seed, approximate_2d=approximate_2d)
    rate = twin.params.sensor.rate
    command = band_excitation_2d(
        band, kind, n_samples, rate=rate, rng=np.random.default_rng(excitation_seed)
    )
    return _record_run(twin, command, lambda row: row)


def applied_moment_2d(tau: np.ndarray) -> np.ndarray:
    """tau_{k-1} along the samples axis of (..., samples, 2) (0 at k = 0)."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros_like(tau)
    out[..., 1:, :] = tau[..., :-1, :]
    return out


# ---------------------------------------------------------------------------------------------
# The data set


@dataclass(frozen=True)
class Dataset2D(DatasetBase):
    """Runs of one band and 2-D excitation kind, arrays (runs, samples, 2), and their provenance."""

    band: str  # the band's name (its eq. 3 / eq. 4 excitation and options)
    kind: str  # ``excitation_2d`` kind: "per_axis" or "rotating_plane"
    excitation: str  # the band's planar signal: "step" (eq. 3) or "sine" (eq. 4)
    rate: float  # Hz
    gamma: tuple[float, float]  # N m/bar per axis
    command: np.ndarray  # bar
    tau: np.ndarray  # N m, gamma o A
    x1: np.ndarray  # rad (sensor)
    x2: np.ndarray  # rad/s (sensor)
    z_star: np.ndarray  # N m, eq. 5 in vector form
    z_true: np.ndarray  # N m, the twin's truth: evaluation only
    z_true_rel: np.ndarray  # N m, z_true - z_c(true x1) per axis (or z_true): evaluation only
    tau_true: np.ndarray  # N m, the regulators' actual moment: evaluation only
    twin_seeds: tuple[int, ...]
    excitation_seeds: tuple[int, ...]
    held_out: tuple[int, ...]  # run indices kept out of training
    plant: dict[str, Any]  # the PlantModel2D used for eq. 5 (PlantModel2D.to_dict())
    params_digest: str
    branch_centre: bool = False  # whether z_true_rel is less a branch centre per axis
    normalisation: dict[str, Any] = field(default_factory=dict)  # of the training runs
    eq5_form: str = "filtered"
    eq5_window: int = MA_WINDOW

    NORM_FEATURES: ClassVar[tuple[str, ...]] = FEATURES_2D
    NORM_SOURCE: ClassVar[str] = "z-score over the training runs; response 1e4 z (N m) per axis"
    AXES: ClassVar[tuple[str, ...]] = AXES

    def __post_init__(self) -> None:
        object.__setattr__(self, "gamma", tuple(float(g) for g in self.gamma))
        if len(self.gamma) != 2 or not all(math.isfinite(g) and g > 0 for g in self.gamma):
            raise ValueError(f"gamma must be two numbers > 0 (N m/bar), got {self.gamma!r}")
        if self.kind not in EXCITATION_KINDS_2D:
            raise ValueError(f"kind must be one of {EXCITATION_KINDS_2D}, got {self.kind!r}")
        self._check_runs()

    @property
    def tau_applied(self) -> np.ndarray:
        """tau_{k-1} (N m), (runs, samples, 2): the moment held over the period ending at t_k."""
        return applied_moment_2d(self.tau)

    def features(self, names: tuple[str, ...], runs: tuple[int, ...] | None = None) -> np.ndarray:
        """Raw features (runs, samples, len(names)) from ``FEATURES_2D`` ("x1_a" ... "tau_b";
        tau the applied moment, zero at k = 0)."""
        runs = tuple(range(self.n_runs)) if runs is None else tuple(runs)
        cols = []
        for name in names:
            if name not in FEATURES_2D:
                raise ValueError(f"unknown feature {name!r}; allowed {FEATURES_2D}")
            quantity, axis = name.rsplit("_", 1)
            source = self.tau_applied if quantity == "tau" else getattr(self, quantity)
            cols.append(source[..., AXES.index(axis)])
        return np.stack(cols, axis=-1)[list(runs)]


def generate_dataset_2d(
    params: Any,
    plant: Plant2D,
    *,
    band: str | Band,
    kind: str,
    n_runs: int,
    n_held_out: int,
    duration: float,
    seed: int,
    centres: tuple[BranchCentre, BranchCentre] | None = None,
    eq5_form: str = "filtered",
    eq5_window: int = MA_WINDOW,
    approximate_2d: bool = True,
    progress: bool = False,
) -> Dataset2D:
    """Simulate ``n_runs`` open-loop runs of ``duration`` s on ``Twin2D`` (one after another; the
    last ``n_held_out`` held out) and reconstruct z* by eq. 5 in vector form with ``plant`` (a
    ``PlantModel2D``). ``centres``: the twin's branch centre per axis (z_true_rel), if known."""
    band = as_band(band)
    rate, n_samples = _run_samples(params, n_runs, n_held_out, duration)
    seeds = run_seeds_2d(seed, band, kind, n_runs)
    iterator: Any = seeds
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(seeds, desc=f"simulate 2-D {band.name} {kind}", unit="run", leave=False)
    runs = [
        simulate_run_2d(
            params,
            band=band,
            kind=kind,
            n_samples=n_samples,
            twin_seed=ts,
            excitation_seed=es,
            approximate_2d=approximate_2d,
        )
        for ts, es in iterator
    ]
    arrays = _stacked(
        runs,
        lambda x1, x2, tau: reconstruct_hysteresis_2d(
            x1, x2, applied_moment_2d(tau), plant, rate=rate, window=eq5_window, form=eq5_form
        ),
    )
    x1_true = arrays.pop("x1_true")
    rel = arrays["z_true"].copy()
    if centres is not None:
        for i, centre in enumerate(centres):
            rel[..., i] -= centre(x1_true[..., i])
    arrays["z_true_rel"] = rel
    gamma = runs[0]["gamma"]
    return Dataset2D(
        band=band.name,
        kind=kind,
        excitation=band.excitation,
        rate=float(rate),
        gamma=(float(gamma[0]), float(gamma[1])),
        branch_centre=centres is not None,
        eq5_form=eq5_form,
        eq5_window=eq5_window,
        **_provenance(params, plant, seeds, n_held_out),
        **arrays,
    )


# ---------------------------------------------------------------------------------------------
# Files: DIR/<name>.npz (arrays, allow_pickle=False) + DIR/<name>.json (metadata), as the planar
# data set's (``srm.learn.dataset.save_dataset``): the JSON holds the npz's sha256 and its own
# content digest over everything else.


def save_dataset_2d(ds: Dataset2D, path: str | Path) -> tuple[Path, Path]:
    """Write ``path``.npz and ``path``.json atomically (arrays first, then the sealed JSON)."""
    meta = {
        "format": FORMAT,
        "band": ds.band,
        "kind": ds.kind,
        "excitation": ds.excitation,
        "rate": ds.rate,
        "gamma": list(ds.gamma),
        **_runs_meta(ds),
        "branch_centre": ds.branch_centre,
        "reconstruction": {
            "eq": 5,
            "vector_form": True,
            "form": ds.eq5_form,
            "moving_average_window": ds.eq5_window,
            "tau": "gamma o A_{k-1}, the moment held over [t_{k-1}, t_k)",
            "nrmse": ds.reconstruction_report(),
        },
    }
    return _write(ds, path, meta)


def _check_own(meta: dict[str, Any], check: FileCheck) -> None:
    """The 2-D data set's own fields: its excitation kind, gamma per axis, branch centre."""
    check.string(check.get(meta, "kind"), "kind", EXCITATION_KINDS_2D)
    for v in check.numbers(check.get(meta, "gamma"), "gamma", length=2):
        if not v > 0:
            raise check.error("gamma", meta["gamma"], "two numbers > 0 (N m/bar)")
    if not isinstance(check.get(meta, "branch_centre"), bool):
        raise check.error("branch_centre", meta["branch_centre"], "true or false")


def _check_meta_2d(meta: dict[str, Any], check: FileCheck) -> dict[str, Any]:
    """The planar metadata checks with the 2-D fields, features and a required eq. 5 form."""
    return _check_meta(
        meta, check, bands={}, features=FEATURES_2D, form_required=True, own=_check_own
    )


def _dataset_2d_from(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Dataset2D:
    return Dataset2D(
        kind=meta["kind"],
        gamma=(float(meta["gamma"][0]), float(meta["gamma"][1])),
        branch_centre=meta["branch_centre"],
        **_stored_fields(meta, arrays),
    )


def load_dataset_2d(
    path: str | Path, *, band: str | None = None, params_digest: str | None = None
) -> Dataset2D:
    """Read a data set written by ``save_dataset_2d``, with the planar ``load_dataset``'s checks:
    the JSON's content digest, its fields, the npz's sha256, the arrays' shapes and finiteness;
    fail clearly when ``band`` / ``params_digest`` are given and differ."""
    return _load(
        path,
        FORMAT,
        _check_meta_2d,
        _dataset_2d_from,
        band=band,
        params_digest=params_digest,
        axes=(2,),
        remedy=_REMEDY,
    )
