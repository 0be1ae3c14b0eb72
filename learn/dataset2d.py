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

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from srm.learn.bands import Band, is_band_name
from srm.learn.dataset import _paths, _sha256, as_band
from srm.learn.excitation import EXCITATION_KINDS_2D, excitation_2d
from srm.learn.targets import (
    EQ5_FORMS,
    MA_WINDOW,
    BranchCentre,
    Plant2D,
    nrmse,
    reconstruct_hysteresis_2d,
)
from srm.twin.atomic import FileCheck, atomic_write, atomic_write_json, is_sha256, seal_json

FORMAT = "srm-lstm-dataset-2d/1"
AXES = ("a", "b")
RUN_ARRAYS = ("command", "tau", "x1", "x2", "z_star", "z_true", "z_true_rel", "tau_true")
# What an estimator may read, in SI units, per axis: x1 (rad), x2 (rad/s), tau (N m, the moment
# applied over the previous sample).
FEATURES_2D = ("x1_a", "x1_b", "x2_a", "x2_b", "tau_a", "tau_b")
TRUTH_ARRAYS = ("x1", "x2", "x1_true", "z_true", "tau_true")  # recorded per sample, (n, 2)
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
    words = [int(seed), as_band(band).index, 2, EXCITATION_KINDS_2D.index(kind)]
    root = np.random.SeedSequence(words)
    return [
        cast(tuple[int, int], tuple(int(v) for v in child.generate_state(2)))
        for child in root.spawn(n_runs)
    ]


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
    out = {k: np.empty((n_samples, 2)) for k in TRUTH_ARRAYS}
    m = twin.reset()
    for k in range(n_samples):
        truth = twin.truth()
        out["x1"][k], out["x2"][k], out["x1_true"][k] = m.x1, m.x2, truth.x1
        out["z_true"][k], out["tau_true"][k] = truth.z_true, truth.tau
        m = twin.step(command[k])
    gamma = np.asarray(twin.gamma, dtype=float)
    out["command"] = command
    out["tau"] = gamma * command
    out["gamma"] = gamma.copy()
    return out


def applied_moment_2d(tau: np.ndarray) -> np.ndarray:
    """tau_{k-1} along the samples axis of (..., samples, 2) (0 at k = 0)."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros_like(tau)
    out[..., 1:, :] = tau[..., :-1, :]
    return out


# ---------------------------------------------------------------------------------------------
# The data set


@dataclass(frozen=True)
class Dataset2D:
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "gamma", tuple(float(g) for g in self.gamma))
        if len(self.gamma) != 2 or not all(math.isfinite(g) and g > 0 for g in self.gamma):
            raise ValueError(f"gamma must be two numbers > 0 (N m/bar), got {self.gamma!r}")
        if self.kind not in EXCITATION_KINDS_2D:
            raise ValueError(f"kind must be one of {EXCITATION_KINDS_2D}, got {self.kind!r}")
        if self.excitation not in ("step", "sine"):
            raise ValueError(f"excitation must be 'step' or 'sine', got {self.excitation!r}")
        if self.eq5_form not in EQ5_FORMS:
            raise ValueError(f"eq5_form must be one of {EQ5_FORMS}, got {self.eq5_form!r}")
        w = self.eq5_window
        if not (isinstance(w, int) and w >= 2 and w % 2 == 0):
            raise ValueError(f"eq5_window must be an even integer >= 2, got {w!r}")
        shape = self.x1.shape
        if len(shape) != 3 or shape[0] < 1 or shape[1] < 2 or shape[2] != 2:
            raise ValueError(f"runs must be (runs >= 1, samples >= 2, 2), got {shape}")
        for name in RUN_ARRAYS:
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        for name in ("twin_seeds", "excitation_seeds"):
            if len(getattr(self, name)) != shape[0]:
                raise ValueError(f"{name} needs {shape[0]} entries, got {len(getattr(self, name))}")
        if any(not 0 <= i < shape[0] for i in self.held_out) or len(self.held_out) >= shape[0]:
            raise ValueError(
                f"held_out must name run indices in [0, {shape[0]}) and leave one for training, "
                f"got {self.held_out}"
            )
        if not self.normalisation:
            object.__setattr__(self, "normalisation", self._normalisation())

    @property
    def n_runs(self) -> int:
        return self.x1.shape[0]

    @property
    def n_samples(self) -> int:
        return self.x1.shape[1]

    @property
    def t(self) -> np.ndarray:
        """Sample times (s), (samples,)."""
        return np.arange(self.n_samples) / self.rate

    @property
    def train_runs(self) -> tuple[int, ...]:
        return tuple(i for i in range(self.n_runs) if i not in self.held_out)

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

    def transient_mask(
        self, *, before: int = MA_WINDOW // 2, after: int = 2 * MA_WINDOW
    ) -> np.ndarray:
        """True (runs, samples) within ``before`` samples ahead of and ``after`` behind a jump of
        the command on either axis (eq. 3's redraws; eq. 4's sines have none)."""
        mask = np.zeros(self.command.shape[:2], dtype=bool)
        if self.excitation != "step":
            return mask
        runs, ks = np.nonzero(np.any(np.diff(self.command, axis=1) != 0, axis=-1))
        ks = ks + 1  # the first sample of the new value
        for d in range(-before, after):
            mask[runs, np.clip(ks + d, 0, self.n_samples - 1)] = True
        return mask

    def _normalisation(self) -> dict[str, Any]:
        f = self.features(FEATURES_2D, self.train_runs).reshape(-1, len(FEATURES_2D))
        std = f.std(axis=0)
        std = np.where(std > 0, std, 1.0)
        return {
            "features": list(FEATURES_2D),
            "mean": [float(v) for v in f.mean(axis=0)],
            "std": [float(v) for v in std],
            "response_scale": 1.0e4,  # Table I
            "source": "z-score over the training runs; response 1e4 z (N m) per axis",
        }

    def reconstruction_report(self, runs: tuple[int, ...] | None = None) -> dict[str, float]:
        """Per axis, NRMSE(z*, z_true) and NRMSE(z*, z_true_rel) over ``runs`` (default all), on
        all samples and outside the step transients ("vs_z_true_a" .. "vs_z_true_rel_settled_b")."""
        rows = list(range(self.n_runs)) if runs is None else list(runs)
        keep = ~self.transient_mask()[rows]
        out: dict[str, float] = {}
        for i, axis in enumerate(AXES):
            zs = self.z_star[rows][..., i]
            for name in ("z_true", "z_true_rel"):
                ref = getattr(self, name)[rows][..., i]
                out[f"vs_{name}_{axis}"] = nrmse(zs, ref)
                out[f"vs_{name}_settled_{axis}"] = nrmse(zs[keep], ref[keep])
        out["settled_fraction"] = float(keep.mean())
        return out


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
    if not (n_runs >= 2 and 1 <= n_held_out < n_runs):
        raise ValueError(
            f"need n_runs >= 2 and 1 <= n_held_out < n_runs, got {n_runs}, {n_held_out}"
        )
    rate = params.sensor.rate
    n_samples = round(duration * rate)
    if n_samples < 2 * MA_WINDOW:
        raise ValueError(f"duration must give >= {2 * MA_WINDOW} samples, got {duration} s")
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
    arrays: dict[str, Any] = {
        k: np.stack([r[k] for r in runs]) for k in ("command", "tau", "x1", "x2", "z_true")
    }
    arrays["tau_true"] = np.stack([r["tau_true"] for r in runs])
    arrays["z_star"] = reconstruct_hysteresis_2d(
        arrays["x1"],
        arrays["x2"],
        applied_moment_2d(arrays["tau"]),
        plant,
        rate=rate,
        window=eq5_window,
        form=eq5_form,
    )
    x1_true = np.stack([r["x1_true"] for r in runs])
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
        twin_seeds=tuple(s[0] for s in seeds),
        excitation_seeds=tuple(s[1] for s in seeds),
        held_out=tuple(range(n_runs - n_held_out, n_runs)),
        plant=plant.to_dict() if hasattr(plant, "to_dict") else {"type": type(plant).__name__},
        params_digest=params.digest(),
        branch_centre=centres is not None,
        eq5_form=eq5_form,
        eq5_window=eq5_window,
        **arrays,
    )


# ---------------------------------------------------------------------------------------------
# Files: DIR/<name>.npz (arrays, allow_pickle=False) + DIR/<name>.json (metadata), as the planar
# data set's (``srm.learn.dataset.save_dataset``): the JSON holds the npz's sha256 and its own
# content digest over everything else.


def save_dataset_2d(ds: Dataset2D, path: str | Path) -> tuple[Path, Path]:
    """Write ``path``.npz and ``path``.json atomically (arrays first, then the sealed JSON)."""
    npz, meta_path = _paths(path)
    arrays: dict[str, Any] = {name: np.ascontiguousarray(getattr(ds, name)) for name in RUN_ARRAYS}
    arrays["t"] = ds.t
    atomic_write(npz, lambda tmp: np.savez(tmp, **arrays))  # numeric arrays: no pickles
    meta = {
        "format": FORMAT,
        "band": ds.band,
        "kind": ds.kind,
        "excitation": ds.excitation,
        "rate": ds.rate,
        "gamma": list(ds.gamma),
        "n_runs": ds.n_runs,
        "n_samples": ds.n_samples,
        "duration_per_run_s": ds.n_samples / ds.rate,
        "twin_seeds": list(ds.twin_seeds),
        "excitation_seeds": list(ds.excitation_seeds),
        "held_out": list(ds.held_out),
        "normalisation": ds.normalisation,
        "plant": ds.plant,
        "params_digest": ds.params_digest,
        "branch_centre": ds.branch_centre,
        "reconstruction": {
            "eq": 5,
            "vector_form": True,
            "form": ds.eq5_form,
            "moving_average_window": ds.eq5_window,
            "tau": "gamma o A_{k-1}, the moment held over [t_{k-1}, t_k)",
            "nrmse": ds.reconstruction_report(),
        },
        "arrays": {name: list(a.shape) for name, a in arrays.items()},
        "npz_sha256": _sha256(npz),
    }
    atomic_write_json(meta_path, seal_json(meta))
    return npz, meta_path


def _check_meta(meta: dict[str, Any], check: FileCheck) -> dict[str, Any]:
    """The metadata's fields, type and range checked (after its digest matched)."""
    band = check.string(check.get(meta, "band"), "band")
    if not is_band_name(band):
        raise check.error("band", band, "a band name (lower-case letters, digits and '_')")
    check.string(check.get(meta, "kind"), "kind", EXCITATION_KINDS_2D)
    check.string(check.get(meta, "excitation"), "excitation", ("step", "sine"))
    check.number(check.get(meta, "rate"), "rate", lo=0.0, lo_open=True)
    for v in check.numbers(check.get(meta, "gamma"), "gamma", length=2):
        if not v > 0:
            raise check.error("gamma", meta["gamma"], "two numbers > 0 (N m/bar)")
    n_runs = check.integer(check.get(meta, "n_runs"), "n_runs", lo=1)
    check.integer(check.get(meta, "n_samples"), "n_samples", lo=2)
    for name in ("twin_seeds", "excitation_seeds"):
        check.integers(check.get(meta, name), name, length=n_runs)
    check.integers(check.get(meta, "held_out"), "held_out")
    norm = check.mapping(check.get(meta, "normalisation"), "normalisation")
    if norm:  # empty: the Dataset2D computes it again from the runs
        check.mapping(norm, "normalisation", ("features", "mean", "std"))
        n = len(check.strings(norm["features"], "normalisation.features", FEATURES_2D))
        check.numbers(norm["mean"], "normalisation.mean", length=n)
        check.numbers(norm["std"], "normalisation.std", length=n, lo=0.0, lo_open=True)
    check.mapping(check.get(meta, "plant"), "plant")
    check.string(check.get(meta, "params_digest"), "params_digest")
    if not isinstance(check.get(meta, "branch_centre"), bool):
        raise check.error("branch_centre", meta["branch_centre"], "true or false")
    rec = check.mapping(check.get(meta, "reconstruction"), "reconstruction")
    check.string(check.get(rec, "form", "reconstruction.form"), "reconstruction.form", EQ5_FORMS)
    check.integer(
        check.get(rec, "moving_average_window", "reconstruction.moving_average_window"),
        "reconstruction.moving_average_window",
        lo=2,
    )
    shapes = check.mapping(check.get(meta, "arrays"), "arrays", (*RUN_ARRAYS, "t"))
    for name, shape in shapes.items():
        check.integers(shape, f"arrays.{name}")
    if not is_sha256(check.get(meta, "npz_sha256")):
        raise check.error("npz_sha256", meta["npz_sha256"], "64 lower-case hex digits")
    return meta


def load_dataset_2d(
    path: str | Path, *, band: str | None = None, params_digest: str | None = None
) -> Dataset2D:
    """Read a data set written by ``save_dataset_2d``, with the planar ``load_dataset``'s checks:
    the JSON's content digest, its fields, the npz's sha256, the arrays' shapes and finiteness;
    fail clearly when ``band`` / ``params_digest`` are given and differ."""
    npz, meta_path = _paths(path)
    for p in (npz, meta_path):
        if not p.exists():
            raise FileNotFoundError(f"data set file missing: {p}")
    check = FileCheck(meta_path, _REMEDY)
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_path}: not valid JSON (truncated?): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"{meta_path}: expected format {FORMAT!r}, got {got!r}")
    meta = _check_meta(check.verify_digest(meta), check)
    if band is not None and meta["band"] != band:
        raise ValueError(f"{meta_path}: expected band {band!r}, got {meta['band']!r}")
    if params_digest is not None and meta["params_digest"] != params_digest:
        raise ValueError(
            f"{meta_path}: generated with parameters {meta['params_digest']}, expected "
            f"{params_digest}; {_REMEDY}"
        )
    digest = _sha256(npz)
    if digest != meta["npz_sha256"]:
        raise ValueError(
            f"{npz}: contents do not match {meta_path.name} (sha256 {digest[:12]}... vs "
            f"{meta['npz_sha256'][:12]}...): truncated, or from another run; {_REMEDY}"
        )
    try:
        with np.load(npz, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as exc:
        raise ValueError(f"{npz}: unreadable data file ({exc})") from None
    expected = {k: tuple(v) for k, v in meta["arrays"].items()}
    for name in (*RUN_ARRAYS, "t"):
        if name not in arrays:
            raise ValueError(f"{npz}: missing array {name!r}")
        a = arrays[name]
        if a.shape != expected.get(name):
            raise ValueError(
                f"{npz}: array {name!r} has shape {a.shape}, metadata says {expected.get(name)}"
            )
        if a.dtype.kind != "f" or not np.isfinite(a).all():
            raise ValueError(
                f"{npz}: array {name!r} must hold finite floats, got dtype {a.dtype} with "
                f"{int(a.size - np.isfinite(a).sum())} non-finite values"
            )
    shape = (meta["n_runs"], meta["n_samples"], 2)
    if arrays["x1"].shape != shape:
        raise ValueError(f"{npz}: runs have shape {arrays['x1'].shape}, metadata says {shape}")
    if not math.isclose(float(arrays["t"][1] - arrays["t"][0]), 1.0 / meta["rate"]):
        raise ValueError(f"{npz}: sample times do not match rate {meta['rate']} Hz")
    try:
        return Dataset2D(
            band=meta["band"],
            kind=meta["kind"],
            excitation=meta["excitation"],
            rate=float(meta["rate"]),
            gamma=(float(meta["gamma"][0]), float(meta["gamma"][1])),
            twin_seeds=tuple(meta["twin_seeds"]),
            excitation_seeds=tuple(meta["excitation_seeds"]),
            held_out=tuple(meta["held_out"]),
            plant=meta["plant"],
            params_digest=meta["params_digest"],
            branch_centre=meta["branch_centre"],
            normalisation=meta["normalisation"],
            eq5_form=meta["reconstruction"]["form"],
            eq5_window=int(meta["reconstruction"]["moving_average_window"]),
            **{name: arrays[name] for name in RUN_ARRAYS},
        )
    except ValueError as exc:  # the Dataset2D's own cross-field checks (held_out, window...)
        raise ValueError(f"{meta_path}: {exc}; {_REMEDY}") from None
