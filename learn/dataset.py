"""Training data for the estimators (paper III.B): open-loop runs of the twin, eq. 5 targets, files.

A run drives a fresh twin open loop with one excitation (eq. 3 steps: low-omega band; eq. 4 sines:
high-omega band) at the sensor rate and records what a lab records (the command A, tau = gamma A,
the sensor's x1, x2). Row k holds the measurement at t_k = k / rate and the command held over
[t_k, t_{k+1}); the state at t_k was driven by tau_{k-1}, so eq. 5 and the "tau" feature use the
moment applied over the previous sample (0 at k = 0).

The target z* is eq. 5 on those signals with an identified plant (``reconstruct_hysteresis``).
Two truths are stored for evaluation only: z_true (eq. 1b) and z_true_rel = z_true - z_c(x1), less
the branch-centred part z_c (``BranchCentre``) that a static identification puts into hat R.
Features are z-scored with the training runs' statistics; the response is scaled by Table I's 1e4.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, TypeVar, cast

import numpy as np
from srm.learn.bands import PAPER_BANDS, Band, is_band_name
from srm.learn.targets import (
    EQ5_FORMS,
    MA_WINDOW,
    BranchCentre,
    applied_moment,
    nrmse,
    reconstruct_hysteresis,
)
from srm.twin.atomic import FileCheck, atomic_write, atomic_write_json, is_sha256, seal_json

FORMAT = "srm-lstm-dataset/1"
BANDS = {b.name: b.excitation for b in PAPER_BANDS}  # the paper's bands -> excitation (IV.B)
RUN_ARRAYS = ("command", "tau", "x1", "x2", "z_star", "z_true", "z_true_rel", "tau_true")
# What an estimator may read, in SI units: x1 (rad), x2 (rad/s), tau (N m, the moment applied
# over the previous sample).
FEATURES = ("x1", "x2", "tau")
TRUTH_ARRAYS = ("x1", "x2", "x1_true", "z_true", "tau_true")  # recorded per sample
_REMEDY = "regenerate the data (`srm train`)"


# ---------------------------------------------------------------------------------------------
# Open-loop runs


def as_band(band: str | Band) -> Band:
    """A ``Band``, or the paper's band of that name (``models/bands.toml``)."""
    return band if isinstance(band, Band) else PAPER_BANDS[band]


def excitation(band: str | Band, n: int, *, rate: float, rng: np.random.Generator) -> np.ndarray:
    """The band's excitation command A (bar), shape (n,): eq. 3 steps or eq. 4 sines."""
    return as_band(band).excite(n, rate=rate, rng=rng)


def run_seeds(seed: int, band: str | Band, n_runs: int) -> list[tuple[int, int]]:
    """(twin seed, excitation seed) per run, independent across runs and bands (the band's index
    in its table is mixed into the seed)."""
    return _spawn_seeds([int(seed), as_band(band).index], n_runs)


def _spawn_seeds(words: list[int], n_runs: int) -> list[tuple[int, int]]:
    """(twin seed, excitation seed) per run: one ``SeedSequence(words)`` spawned per run."""
    root = np.random.SeedSequence(words)
    return [
        cast(tuple[int, int], tuple(int(v) for v in child.generate_state(2)))
        for child in root.spawn(n_runs)
    ]


def simulate_run(
    params: Any, *, band: str | Band, n_samples: int, twin_seed: int, excitation_seed: int
) -> dict[str, np.ndarray]:
    """One open-loop run of a fresh ``Twin(params, seed=twin_seed)``: arrays of shape (n_samples,)
    for command (bar), tau = gamma A (N m), x1 (rad), x2 (rad/s) and the truths x1_true (rad),
    z_true and tau_true (N m, the regulators' actual moment)."""
    from srm.twin.twin import Twin

    twin = Twin(params, seed=twin_seed)
    rate = twin.params.sensor.rate
    command = excitation(band, n_samples, rate=rate, rng=np.random.default_rng(excitation_seed))
    return _record_run(twin, command, float)


def _record_run(
    twin: Any, command: np.ndarray, lift: Callable[[Any], Any]
) -> dict[str, np.ndarray]:
    """Drive ``twin`` open loop from its reset through ``command`` (samples, ...), each row given
    to ``twin.step`` as ``lift(row)``, and record ``TRUTH_ARRAYS`` per sample, "command",
    "tau" = gamma command (N m) and "gamma" (N m/bar), each as the twin gives them."""
    out = {k: np.empty(command.shape) for k in TRUTH_ARRAYS}
    m = twin.reset()
    for k in range(command.shape[0]):
        truth = twin.truth()
        out["x1"][k], out["x2"][k], out["x1_true"][k] = m.x1, m.x2, truth.x1
        out["z_true"][k], out["tau_true"][k] = truth.z_true, truth.tau
        m = twin.step(lift(command[k]))
    gamma = np.array(twin.gamma, dtype=float)
    out["command"] = command
    out["tau"] = gamma * command
    out["gamma"] = gamma
    return out


def simulate_runs_batched(
    params: Any,
    *,
    band: str | Band,
    n_samples: int,
    seeds: list[tuple[int, int]],
    nthread: int = 0,
    progress: bool = False,
) -> list[dict[str, np.ndarray]]:
    """The runs of ``simulate_run``, one per (twin seed, excitation seed), stepped together on a
    ``srm.twin.batch.BatchTwin`` (all cores); run for run the same arrays as ``simulate_run``, bit
    for bit (tests/learn/test_dataset.py)."""
    from srm.twin.batch import BatchTwin

    batch = BatchTwin(params, seeds=[ts for ts, _ in seeds], nthread=nthread)
    rate = params.sensor.rate
    commands = np.stack(
        [excitation(band, n_samples, rate=rate, rng=np.random.default_rng(es)) for _, es in seeds]
    )
    out = {k: np.empty((len(seeds), n_samples)) for k in TRUTH_ARRAYS}
    x1, x2 = batch.reset()
    steps = range(n_samples)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(
            steps,
            desc=f"simulate {as_band(band).name} ({len(seeds)} runs)",
            unit="sample",
            leave=False,
            mininterval=0.5,
        )
    for k in steps:
        out["x1"][:, k], out["x2"][:, k], out["x1_true"][:, k] = x1, x2, batch.truth_x1()
        out["z_true"][:, k], out["tau_true"][:, k] = batch.z_true(), batch.tau()
        x1, x2 = batch.step(commands[:, k])
    return [
        {
            **{key: out[key][i] for key in out},
            "command": commands[i],
            "tau": batch.gamma[i] * commands[i],
            "gamma": np.array(batch.gamma[i]),
        }
        for i in range(len(seeds))
    ]


# ---------------------------------------------------------------------------------------------
# The data set


class DatasetBase:
    """What a data set of open-loop runs is and does whatever its number of axes (``Dataset``;
    ``srm.learn.dataset2d.Dataset2D``): arrays (runs, samples[, axes]) of ``RUN_ARRAYS``, their
    seeds, the held-out runs, the eq. 5 options; its subclass names its ``NORM_FEATURES`` and
    ``AXES`` (none in the plane) and reads its ``features``."""

    NORM_FEATURES: ClassVar[tuple[str, ...]]  # the features the normalisation covers
    NORM_SOURCE: ClassVar[str]  # how the normalisation was made (its "source")
    AXES: ClassVar[tuple[str, ...]] = ()  # the axes of the last array axis; () in the plane
    rate: float  # Hz
    excitation: str
    command: np.ndarray
    x1: np.ndarray
    z_star: np.ndarray
    twin_seeds: tuple[int, ...]
    excitation_seeds: tuple[int, ...]
    held_out: tuple[int, ...]
    plant: dict[str, Any]
    params_digest: str
    normalisation: dict[str, Any]
    eq5_form: str
    eq5_window: int

    def features(self, names: tuple[str, ...], runs: tuple[int, ...] | None = None) -> np.ndarray:
        """Raw features (runs, samples, len(names)): the subclass's own names."""
        raise NotImplementedError

    def _check_runs(self) -> None:
        """The checks of every data set (after its own), and its normalisation where not given."""
        if self.excitation not in ("step", "sine"):
            raise ValueError(f"excitation must be 'step' or 'sine', got {self.excitation!r}")
        if self.eq5_form not in EQ5_FORMS:
            raise ValueError(f"eq5_form must be one of {EQ5_FORMS}, got {self.eq5_form!r}")
        w = self.eq5_window
        if not (isinstance(w, int) and w >= 2 and w % 2 == 0):
            raise ValueError(f"eq5_window must be an even integer >= 2, got {w!r}")
        shape = self.x1.shape
        axes = (len(self.AXES),) if self.AXES else ()
        if len(shape) != 2 + len(axes) or shape[0] < 1 or shape[1] < 2 or shape[2:] != axes:
            dims = ", ".join(["runs >= 1", "samples >= 2", *map(str, axes)])
            raise ValueError(f"runs must be ({dims}), got {shape}")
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

    def transient_mask(
        self, *, before: int = MA_WINDOW // 2, after: int = 2 * MA_WINDOW
    ) -> np.ndarray:
        """True (runs, samples) within ``before`` samples ahead of and ``after`` samples behind a
        jump of the command (on any axis: eq. 3's redraws; eq. 4's sines are continuous and have
        none)."""
        mask = np.zeros(self.command.shape[:2], dtype=bool)
        if self.excitation != "step":
            return mask
        jumps = np.diff(self.command, axis=1) != 0
        runs, ks = np.nonzero(np.any(jumps, axis=-1) if self.AXES else jumps)
        ks = ks + 1  # the first sample of the new value
        for d in range(-before, after):
            mask[runs, np.clip(ks + d, 0, self.n_samples - 1)] = True
        return mask

    def _normalisation(self) -> dict[str, Any]:
        names = self.NORM_FEATURES
        f = self.features(names, self.train_runs).reshape(-1, len(names))
        std = f.std(axis=0)
        std = np.where(std > 0, std, 1.0)
        return {
            "features": list(names),
            "mean": [float(v) for v in f.mean(axis=0)],
            "std": [float(v) for v in std],
            "response_scale": 1.0e4,  # Table I
            "source": self.NORM_SOURCE,
        }

    def reconstruction_report(self, runs: tuple[int, ...] | None = None) -> dict[str, float]:
        """NRMSE(z*, z_true) and NRMSE(z*, z_true_rel) over ``runs`` (default all), on all
        samples and on the samples outside the step transients; per axis where there are axes
        (the keys' suffix "_a", "_b")."""
        rows = list(range(self.n_runs)) if runs is None else list(runs)
        keep = ~self.transient_mask()[rows]
        out: dict[str, float] = {}
        for i, axis in enumerate(self.AXES or ("",)):
            pick = (..., i) if axis else (...,)
            suffix = f"_{axis}" if axis else ""
            zs = self.z_star[rows][pick]
            for name in ("z_true", "z_true_rel"):
                ref = getattr(self, name)[rows][pick]
                out[f"vs_{name}{suffix}"] = nrmse(zs, ref)
                out[f"vs_{name}_settled{suffix}"] = nrmse(zs[keep], ref[keep])
        out["settled_fraction"] = float(keep.mean())
        return out


@dataclass(frozen=True)
class Dataset(DatasetBase):
    """Runs of one band, arrays (runs, samples), with everything needed to use them later."""

    band: str  # the band's name
    rate: float  # Hz
    gamma: float  # N m/bar
    command: np.ndarray  # bar
    tau: np.ndarray  # N m, gamma A
    x1: np.ndarray  # rad (sensor)
    x2: np.ndarray  # rad/s (sensor)
    z_star: np.ndarray  # N m, eq. 5 target
    z_true: np.ndarray  # N m, the twin's truth: evaluation only
    z_true_rel: np.ndarray  # N m, z_true - z_c(true x1) (``BranchCentre``): evaluation only
    tau_true: np.ndarray  # N m, the regulators' actual moment: evaluation only
    twin_seeds: tuple[int, ...]
    excitation_seeds: tuple[int, ...]
    held_out: tuple[int, ...]  # run indices kept out of training
    plant: dict[str, Any]  # the PlantModel used for eq. 5 (PlantModel.to_dict())
    params_digest: str
    normalisation: dict[str, Any] = field(default_factory=dict)  # of the training runs
    eq5_form: str = "filtered"  # ``reconstruct_hysteresis`` form that made z_star
    eq5_window: int = MA_WINDOW  # samples, the moving-average window that made z_star
    excitation: str = ""  # "step" or "sine"; "" = the paper's band of that name

    NORM_FEATURES: ClassVar[tuple[str, ...]] = FEATURES
    NORM_SOURCE: ClassVar[str] = "z-score over the training runs; response 1e4 z (N m)"

    def __post_init__(self) -> None:
        if not self.excitation:
            if self.band not in BANDS:
                raise ValueError(
                    f"band must be one of the paper's {tuple(BANDS)} unless its excitation is "
                    f"given, got {self.band!r}"
                )
            object.__setattr__(self, "excitation", BANDS[self.band])
        self._check_runs()

    def features(self, names: tuple[str, ...], runs: tuple[int, ...] | None = None) -> np.ndarray:
        """Raw features (runs, samples, len(names)); "tau" is the moment applied over the previous
        sample (zero at k = 0), which is what a controller knows when it needs hat z_k."""
        runs = tuple(range(self.n_runs)) if runs is None else tuple(runs)
        cols = []
        for name in names:
            if name == "tau":
                cols.append(self.tau_applied)
            elif name in ("x1", "x2"):
                cols.append(getattr(self, name))
            else:
                raise ValueError(f"unknown feature {name!r}; allowed {FEATURES}")
        return np.stack(cols, axis=-1)[list(runs)]

    @property
    def tau_applied(self) -> np.ndarray:
        """tau_{k-1} (N m): the moment held over the period that ended at t_k (0 at k = 0)."""
        return applied_moment(self.tau)


def generate_dataset(
    params: Any,
    plant: Any,
    *,
    centre: BranchCentre,
    band: str | Band,
    n_runs: int,
    n_held_out: int,
    duration: float,
    seed: int,
    eq5_form: str = "filtered",
    eq5_window: int = MA_WINDOW,
    workers: int | None = None,
    progress: bool = True,
) -> Dataset:
    """Simulate ``n_runs`` independent open-loop runs of ``duration`` s (the last ``n_held_out``
    are held out) and reconstruct z* by eq. 5 with ``plant``. ``centre``: the twin's exact branch
    centre from the identification that made ``plant`` (for z_true_rel). The runs step together
    on one ``BatchTwin``; ``workers``: its threads (default all cores). ``band``: a ``Band``, or
    the name of one of the paper's."""
    band = as_band(band)
    rate, n_samples = _run_samples(params, n_runs, n_held_out, duration)
    seeds = run_seeds(seed, band, n_runs)
    runs = simulate_runs_batched(
        params,
        band=band,
        n_samples=n_samples,
        seeds=seeds,
        nthread=workers or 0,
        progress=progress,
    )
    arrays = _stacked(
        runs,
        lambda x1, x2, tau: reconstruct_hysteresis(
            x1, x2, applied_moment(tau), plant, rate=rate, window=eq5_window, form=eq5_form
        ),
    )
    arrays["z_true_rel"] = arrays["z_true"] - centre(arrays.pop("x1_true"))
    return Dataset(
        band=band.name,
        excitation=band.excitation,
        rate=float(rate),
        gamma=float(runs[0]["gamma"]),
        eq5_form=eq5_form,
        eq5_window=eq5_window,
        **_provenance(params, plant, seeds, n_held_out),
        **arrays,
    )


def _stacked(
    runs: list[dict[str, np.ndarray]],
    eq5: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> dict[str, Any]:
    """The runs' recorded arrays (``_record_run``) stacked (runs, samples, ...), with "z_star":
    ``eq5`` of the stacked x1, x2 and tau (the commanded moment; eq. 5 takes the applied one)."""
    arrays = {k: np.stack([r[k] for r in runs]) for k in (*TRUTH_ARRAYS, "command", "tau")}
    arrays["z_star"] = eq5(arrays["x1"], arrays["x2"], arrays["tau"])
    return arrays


def _run_samples(params: Any, n_runs: int, n_held_out: int, duration: float) -> tuple[float, int]:
    """(rate in Hz, samples per run) for ``n_runs`` runs of ``duration`` s, the last
    ``n_held_out`` held out; refused unless one run is left to train on and each is long enough
    for eq. 5's window."""
    if not (n_runs >= 2 and 1 <= n_held_out < n_runs):
        raise ValueError(
            f"need n_runs >= 2 and 1 <= n_held_out < n_runs, got {n_runs}, {n_held_out}"
        )
    rate = params.sensor.rate
    n_samples = round(duration * rate)
    if n_samples < 2 * MA_WINDOW:
        raise ValueError(f"duration must give >= {2 * MA_WINDOW} samples, got {duration} s")
    return rate, n_samples


def _provenance(
    params: Any, plant: Any, seeds: list[tuple[int, int]], n_held_out: int
) -> dict[str, Any]:
    """A generated data set's seeds, held-out runs (the last ``n_held_out``), plant and the
    parameters' digest, as its fields."""
    n_runs = len(seeds)
    return {
        "twin_seeds": tuple(s[0] for s in seeds),
        "excitation_seeds": tuple(s[1] for s in seeds),
        "held_out": tuple(range(n_runs - n_held_out, n_runs)),
        "plant": plant.to_dict() if hasattr(plant, "to_dict") else {"type": type(plant).__name__},
        "params_digest": params.digest(),
    }


# ---------------------------------------------------------------------------------------------
# Files: DIR/<band>.npz (arrays, allow_pickle=False) + DIR/<band>.json (metadata)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _paths(path: str | Path) -> tuple[Path, Path]:
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".npz", ".json") else path
    return stem.with_suffix(".npz"), stem.with_suffix(".json")


def save_dataset(ds: Dataset, path: str | Path) -> tuple[Path, Path]:
    """Write ``path``.npz and ``path``.json atomically (arrays first; the JSON holds their hash,
    and its own ``content_sha256`` covers everything else in it, the npz hash included)."""
    meta = {
        "format": FORMAT,
        "band": ds.band,
        "excitation": ds.excitation,
        "rate": ds.rate,
        "gamma": ds.gamma,
        **_runs_meta(ds),
        "reconstruction": {
            "eq": 5,
            "form": ds.eq5_form,
            "moving_average_window": ds.eq5_window,
            "tau": "gamma A_{k-1}, the moment held over [t_{k-1}, t_k)",
            "nrmse": ds.reconstruction_report(),
        },
    }
    return _write(ds, path, meta)


def _runs_meta(ds: DatasetBase) -> dict[str, Any]:
    """The metadata of every data set's runs: their count and length, seeds, held-out runs,
    normalisation, plant and the parameters' digest."""
    return {
        "n_runs": ds.n_runs,
        "n_samples": ds.n_samples,
        "duration_per_run_s": ds.n_samples / ds.rate,
        "twin_seeds": list(ds.twin_seeds),
        "excitation_seeds": list(ds.excitation_seeds),
        "held_out": list(ds.held_out),
        "normalisation": ds.normalisation,
        "plant": ds.plant,
        "params_digest": ds.params_digest,
    }


def _write(ds: DatasetBase, path: str | Path, meta: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``path``.npz (``RUN_ARRAYS`` and "t", numeric arrays: no pickles), then
    ``path``.json: ``meta``, the arrays' shapes and the npz's sha256, sealed (``seal_json``)."""
    npz, meta_path = _paths(path)
    arrays: dict[str, Any] = {name: np.ascontiguousarray(getattr(ds, name)) for name in RUN_ARRAYS}
    arrays["t"] = ds.t
    atomic_write(npz, lambda tmp: np.savez(tmp, **arrays))
    meta = {
        **meta,
        "arrays": {name: list(a.shape) for name, a in arrays.items()},
        "npz_sha256": _sha256(npz),
    }
    atomic_write_json(meta_path, seal_json(meta))
    return npz, meta_path


def _check_gamma(meta: dict[str, Any], check: FileCheck) -> None:
    check.number(check.get(meta, "gamma"), "gamma", lo=0.0, lo_open=True)


def _check_meta(
    meta: dict[str, Any],
    check: FileCheck,
    *,
    bands: dict[str, str] = BANDS,
    features: tuple[str, ...] = FEATURES,
    form_required: bool = False,
    own: Callable[[dict[str, Any], FileCheck], None] = _check_gamma,
) -> dict[str, Any]:
    """The metadata's fields, type and range checked (after its digest matched): a band of
    ``bands`` keeps its excitation; ``own`` checks the fields of its kind of data set (the
    plane's: gamma) after the rate; normalisation features from ``features``; the eq. 5 form
    only where ``form_required`` (a planar file may predate it)."""
    band = check.string(check.get(meta, "band"), "band")
    if not is_band_name(band):
        raise check.error("band", band, "a band name (lower-case letters, digits and '_')")
    kinds = (bands[band],) if band in bands else ("step", "sine")  # the paper's keep their own
    check.string(check.get(meta, "excitation"), "excitation", kinds)
    check.number(check.get(meta, "rate"), "rate", lo=0.0, lo_open=True)
    own(meta, check)
    n_runs = check.integer(check.get(meta, "n_runs"), "n_runs", lo=1)
    check.integer(check.get(meta, "n_samples"), "n_samples", lo=2)
    for name in ("twin_seeds", "excitation_seeds"):
        check.integers(check.get(meta, name), name, length=n_runs)
    check.integers(check.get(meta, "held_out"), "held_out")
    norm = check.mapping(check.get(meta, "normalisation"), "normalisation")
    if norm:  # empty: the data set computes it again from the runs
        check.mapping(norm, "normalisation", ("features", "mean", "std"))
        n = len(check.strings(norm["features"], "normalisation.features", features))
        check.numbers(norm["mean"], "normalisation.mean", length=n)
        check.numbers(norm["std"], "normalisation.std", length=n, lo=0.0, lo_open=True)
    check.mapping(check.get(meta, "plant"), "plant")
    check.string(check.get(meta, "params_digest"), "params_digest")
    rec = check.mapping(check.get(meta, "reconstruction"), "reconstruction")
    if form_required or "form" in rec:
        form = check.get(rec, "form", "reconstruction.form")
        check.string(form, "reconstruction.form", EQ5_FORMS)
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


def load_dataset(
    path: str | Path, *, band: str | None = None, params_digest: str | None = None
) -> Dataset:
    """Read a data set written by ``save_dataset``; fail clearly on a truncated, mismatched,
    edited or foreign file, or when ``band`` / ``params_digest`` are given and differ."""
    return _load(path, FORMAT, _check_meta, _dataset_from, band=band, params_digest=params_digest)


_D = TypeVar("_D", bound=DatasetBase)


def _load(
    path: str | Path,
    fmt: str,
    check_meta: Callable[[dict[str, Any], FileCheck], dict[str, Any]],
    build: Callable[[dict[str, Any], dict[str, np.ndarray]], _D],
    *,
    band: str | None,
    params_digest: str | None,
    axes: tuple[int, ...] = (),
    remedy: str = _REMEDY,
) -> _D:
    """Read the files of a data set of format ``fmt``: the JSON's content digest, its fields
    (``check_meta``), ``band`` and ``params_digest`` where given, the npz's sha256, its arrays
    (present, of the shapes the JSON gives, finite floats, runs (runs, samples, *axes), times at
    the rate); then ``build`` the data set from them, its own checks failing clearly too."""
    npz, meta_path = _paths(path)
    for p in (npz, meta_path):
        if not p.exists():
            raise FileNotFoundError(f"data set file missing: {p}")
    check = FileCheck(meta_path, remedy)
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_path}: not valid JSON (truncated?): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"{meta_path}: expected format {fmt!r}, got {got!r}")
    meta = check_meta(check.verify_digest(meta), check)
    if band is not None and meta["band"] != band:
        raise ValueError(f"{meta_path}: expected band {band!r}, got {meta['band']!r}")
    if params_digest is not None and meta["params_digest"] != params_digest:
        raise ValueError(
            f"{meta_path}: generated with parameters {meta['params_digest']}, expected "
            f"{params_digest} (regenerate the data)"
        )
    digest = _sha256(npz)
    if digest != meta["npz_sha256"]:
        raise ValueError(
            f"{npz}: contents do not match {meta_path.name} (sha256 {digest[:12]}... vs "
            f"{meta['npz_sha256'][:12]}...): truncated, or from another run; {remedy}"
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
    shape = (meta["n_runs"], meta["n_samples"], *axes)
    if arrays["x1"].shape != shape:
        raise ValueError(f"{npz}: runs have shape {arrays['x1'].shape}, metadata says {shape}")
    if not math.isclose(float(arrays["t"][1] - arrays["t"][0]), 1.0 / meta["rate"]):
        raise ValueError(f"{npz}: sample times do not match rate {meta['rate']} Hz")
    try:
        return build(meta, arrays)
    except ValueError as exc:  # the data set's own cross-field checks (held_out, eq5_window...)
        raise ValueError(f"{meta_path}: {exc}; {remedy}") from None


def _dataset_from(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Dataset:
    return Dataset(gamma=float(meta["gamma"]), **_stored_fields(meta, arrays))


def _stored_fields(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The fields every data set reads back from its checked metadata and arrays."""
    return {
        "band": meta["band"],
        "excitation": meta["excitation"],
        "rate": float(meta["rate"]),
        "twin_seeds": tuple(meta["twin_seeds"]),
        "excitation_seeds": tuple(meta["excitation_seeds"]),
        "held_out": tuple(meta["held_out"]),
        "plant": meta["plant"],
        "params_digest": meta["params_digest"],
        "normalisation": meta["normalisation"],
        "eq5_form": meta["reconstruction"].get("form", "paper"),
        "eq5_window": int(meta["reconstruction"]["moving_average_window"]),
        **{name: arrays[name] for name in RUN_ARRAYS},
    }
