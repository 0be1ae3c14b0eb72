"""Training data for the estimators (paper III.B): open-loop runs of the twin, eq. 5 targets, files.

Each run drives a fresh twin open loop with one excitation (eq. 3 steps for the low-omega band, eq.
4 sines for the high-omega band) at the sensor rate and records what a lab records (t, the command
A, tau = gamma A, the sensor's x1 and x2) plus the twin's true hysteresis moment z_true, which is
stored for evaluation only. The training target z* is reconstructed from the lab signals and an
identified ``PlantModel`` by eq. 5.

Sample alignment: row k holds the measurement at t_k = k / rate and the command A_k that is then
held over [t_k, t_{k+1}) (eq. 3's zero-order hold), tau_k = gamma A_k. The state measured at t_k
was driven by the moment held over [t_{k-1}, t_k), so eq. 5 at t_k uses tau_{k-1} = gamma A_{k-1}
(0 at k = 0), the same "applied" moment a controller knows at sample k (the "tau" feature).

Two evaluation-only truths are stored: z_true, the twin's hysteresis moment of eq. 1b, and
z_true_rel = z_true + R(x1) - hat R(x1), the same moment measured against the identified hat R
instead of the twin's true R. A static identification of R absorbs the branch-averaged part of
the hysteretic moment into hat R, so z* (and any estimator trained on it) can only approach
z_true_rel; z_true_rel is also what eq. 6b's hat z has to supply next to hat R.

In step data the first samples after each redraw of A0 are transients that 25 Hz sampling does not
resolve (the rod rings near 13 Hz and the regulators lag): z* is dominated there by the commanded
tau jump and the smeared acceleration. ``transient_mask`` marks them so training can leave them out.

Normalisation (paper: "the z* sequences are normalized"): features are z-scored with the mean and
standard deviation of the training runs (stored with the data and copied into each checkpoint);
the response is scaled by Table I's 1e4 (z in N m is 1e-4..1e-3 here, so 1e4 z is of order one).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from experiments.io import atomic_write, atomic_write_json
from learn.excitation import sine_excitation, step_excitation

FORMAT = "srm-lstm-dataset/1"
BANDS = {"low_omega": "step", "high_omega": "sine"}  # band -> excitation (paper IV.B)
_BAND_INDEX = {"low_omega": 0, "high_omega": 1}  # mixed into the seeds so bands are independent
RUN_ARRAYS = ("command", "tau", "x1", "x2", "z_star", "z_true", "z_true_rel", "tau_true")
FEATURE_NAMES = ("x1", "x2", "tau")  # tau as a feature: the moment applied over the last sample
MA_WINDOW = 10  # samples; paper III.B: moving-average window of the filtered differentiation


class Plant(Protocol):
    """What eq. 5 needs: hat M, hat C, hat D, hat R (``control.plant_model.PlantModel``)."""

    def M(self, x1: np.ndarray) -> np.ndarray: ...
    def C(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray: ...
    @property
    def D(self) -> float: ...
    def R(self, x1: np.ndarray) -> np.ndarray: ...


# ---------------------------------------------------------------------------------------------
# Eq. 5


def filtered_derivative(x: np.ndarray, *, rate: float, window: int = MA_WINDOW) -> np.ndarray:
    """Non-causal derivative along the last axis: the centred moving average of ``window`` first
    differences, (x[k + w/2] - x[k - w/2]) / (w / rate); zero phase. Near the ends the window
    shrinks symmetrically (to a central difference, and a one-sided one at the very ends)."""
    x = np.asarray(x, dtype=float)
    if not (isinstance(window, int) and window >= 2 and window % 2 == 0):
        raise ValueError(f"window must be an even integer >= 2 samples, got {window!r}")
    n = x.shape[-1]
    if n < 2:
        raise ValueError(f"need at least 2 samples to differentiate, got {n}")
    k = np.arange(n)
    half = np.minimum(window // 2, np.minimum(k, n - 1 - k))
    lo = np.where(half > 0, k - half, k)
    hi = np.where(half > 0, k + half, k)
    lo[0], hi[0] = 0, 1
    lo[-1], hi[-1] = n - 2, n - 1
    return (x[..., hi] - x[..., lo]) * rate / (hi - lo)


def reconstruct_hysteresis(
    x1: np.ndarray,
    x2: np.ndarray,
    tau: np.ndarray,
    plant: Plant,
    *,
    rate: float,
    window: int = MA_WINDOW,
) -> np.ndarray:
    """Eq. 5: z* = tau - hat M(x1) hat x2' - hat C(x1, x2) x2 - hat D x2 - hat R(x1) (N m).

    x1 (rad), x2 (rad/s), tau (N m): arrays (..., samples) at ``rate`` Hz; hat x2' by
    ``filtered_derivative`` (the paper's non-causal moving-average differentiation).
    """
    x1, x2, tau = (np.asarray(a, dtype=float) for a in (x1, x2, tau))
    if not x1.shape == x2.shape == tau.shape:
        raise ValueError(f"x1, x2, tau must share a shape, got {x1.shape}, {x2.shape}, {tau.shape}")
    acc = filtered_derivative(x2, rate=rate, window=window)
    return tau - plant.M(x1) * acc - plant.C(x1, x2) * x2 - plant.D * x2 - plant.R(x1)


def nrmse(pred: np.ndarray, ref: np.ndarray) -> float:
    """RMSE(pred, ref) / std(ref): 1 for the best constant predictor (the mean of ref), 0 exact."""
    pred, ref = np.asarray(pred, dtype=float).ravel(), np.asarray(ref, dtype=float).ravel()
    if pred.shape != ref.shape or ref.size < 2:
        raise ValueError(f"nrmse needs equal shapes of >= 2 samples, got {pred.shape}, {ref.shape}")
    scale = float(np.std(ref))
    if scale == 0:
        raise ValueError("nrmse: the reference is constant (std 0)")
    return float(np.sqrt(np.mean((pred - ref) ** 2)) / scale)


# ---------------------------------------------------------------------------------------------
# Open-loop runs


def excitation(
    band: str, n: int, *, rate: float, rng: np.random.Generator, amplitude: float = 2.0
) -> np.ndarray:
    """The band's excitation command A (bar), shape (n,): eq. 3 steps or eq. 4 sines."""
    if band not in BANDS:
        raise ValueError(f"band must be one of {tuple(BANDS)}, got {band!r}")
    fn = step_excitation if BANDS[band] == "step" else sine_excitation
    return fn(n, rate=rate, rng=rng, amplitude=amplitude)


def run_seeds(seed: int, band: str, n_runs: int) -> list[tuple[int, int]]:
    """(twin seed, excitation seed) per run, independent across runs and bands."""
    root = np.random.SeedSequence([int(seed), _BAND_INDEX[band]])
    return [tuple(int(v) for v in child.generate_state(2)) for child in root.spawn(n_runs)]


def simulate_run(
    params: Any, *, band: str, n_samples: int, twin_seed: int, excitation_seed: int
) -> dict[str, np.ndarray]:
    """One open-loop run of a fresh ``Twin(params, seed=twin_seed)``: arrays of shape (n_samples,)
    for command (bar), tau = gamma A (N m), x1 (rad), x2 (rad/s) and the truths z_true and
    tau_true (N m, the regulators' actual moment)."""
    from twin.twin import Twin

    twin = Twin(params, seed=twin_seed)
    rate = twin.params.sensor.rate
    command = excitation(band, n_samples, rate=rate, rng=np.random.default_rng(excitation_seed))
    out = {k: np.empty(n_samples) for k in ("x1", "x2", "z_true", "tau_true")}
    m = twin.reset()
    for k in range(n_samples):
        truth = twin.truth()
        out["x1"][k], out["x2"][k] = m.x1, m.x2
        out["z_true"][k], out["tau_true"][k] = truth.z_true, truth.tau
        m = twin.step(float(command[k]))
    out["command"] = command
    out["tau"] = twin.gamma * command
    out["gamma"] = np.array(twin.gamma)
    return out


def applied_moment(tau: np.ndarray) -> np.ndarray:
    """tau_{k-1} along the last axis (0 at k = 0): the moment that acted up to sample k."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros_like(tau)
    out[..., 1:] = tau[..., :-1]
    return out


def true_restorative(params: Any, x1: np.ndarray, *, points: int = 401) -> np.ndarray:
    """The twin's true R(x1) (N m; ``Twin.reduction.R``), tabulated over the range of x1 and
    interpolated. Evaluation only."""
    from twin.twin import Twin

    x1 = np.asarray(x1, dtype=float)
    lo, hi = float(x1.min()), float(x1.max())
    grid = np.linspace(lo - 0.05, hi + 0.05, points)
    return np.interp(x1, grid, Twin(params).reduction.R(grid))


def simulate_runs_batched(
    params: Any,
    *,
    band: str,
    n_samples: int,
    seeds: list[tuple[int, int]],
    nthread: int = 0,
    progress: bool = False,
) -> list[dict[str, np.ndarray]]:
    """The runs of ``simulate_run``, one per (twin seed, excitation seed), stepped together on a
    ``twin.batch.BatchTwin`` (all cores); run for run the same arrays as ``simulate_run``, bit
    for bit (tests/learn/test_dataset.py)."""
    from twin.batch import BatchTwin

    batch = BatchTwin(params, seeds=[ts for ts, _ in seeds], nthread=nthread)
    rate = params.sensor.rate
    commands = np.stack(
        [excitation(band, n_samples, rate=rate, rng=np.random.default_rng(es)) for _, es in seeds]
    )
    out = {k: np.empty((len(seeds), n_samples)) for k in ("x1", "x2", "z_true", "tau_true")}
    x1, x2 = batch.reset()
    steps = range(n_samples)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(
            steps,
            desc=f"simulate {band} ({len(seeds)} runs)",
            unit="sample",
            leave=False,
            mininterval=0.5,
        )
    for k in steps:
        out["x1"][:, k], out["x2"][:, k] = x1, x2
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


@dataclass(frozen=True)
class Dataset:
    """Runs of one band, arrays (runs, samples), with everything needed to use them later."""

    band: str
    rate: float  # Hz
    gamma: float  # N m/bar
    command: np.ndarray  # bar
    tau: np.ndarray  # N m, gamma A
    x1: np.ndarray  # rad (sensor)
    x2: np.ndarray  # rad/s (sensor)
    z_star: np.ndarray  # N m, eq. 5 target
    z_true: np.ndarray  # N m, the twin's truth: evaluation only
    z_true_rel: np.ndarray  # N m, z_true + R(x1) - hat R(x1): evaluation only
    tau_true: np.ndarray  # N m, the regulators' actual moment: evaluation only
    twin_seeds: tuple[int, ...]
    excitation_seeds: tuple[int, ...]
    held_out: tuple[int, ...]  # run indices kept out of training
    plant: dict[str, Any]  # the PlantModel used for eq. 5 (PlantModel.to_dict())
    params_digest: str
    normalisation: dict[str, Any] = field(default_factory=dict)  # of the training runs

    def __post_init__(self) -> None:
        if self.band not in BANDS:
            raise ValueError(f"band must be one of {tuple(BANDS)}, got {self.band!r}")
        shape = self.x1.shape
        if len(shape) != 2 or shape[0] < 1 or shape[1] < 2:
            raise ValueError(f"runs must be (runs >= 1, samples >= 2), got {shape}")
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
                raise ValueError(f"unknown feature {name!r}; allowed {FEATURE_NAMES}")
        return np.stack(cols, axis=-1)[list(runs)]

    @property
    def tau_applied(self) -> np.ndarray:
        """tau_{k-1} (N m): the moment held over the period that ended at t_k (0 at k = 0)."""
        return applied_moment(self.tau)

    def transient_mask(
        self, *, before: int = MA_WINDOW // 2, after: int = 2 * MA_WINDOW
    ) -> np.ndarray:
        """True (runs, samples) within ``before`` samples ahead of and ``after`` samples behind a
        jump of the command (eq. 3's redraws; eq. 4's sines are continuous and have none)."""
        mask = np.zeros(self.command.shape, dtype=bool)
        if BANDS[self.band] != "step":
            return mask
        runs, ks = np.nonzero(np.diff(self.command, axis=1) != 0)
        ks = ks + 1  # the first sample of the new value
        for d in range(-before, after):
            mask[runs, np.clip(ks + d, 0, self.n_samples - 1)] = True
        return mask

    def _normalisation(self) -> dict[str, Any]:
        f = self.features(FEATURE_NAMES, self.train_runs).reshape(-1, len(FEATURE_NAMES))
        std = f.std(axis=0)
        std = np.where(std > 0, std, 1.0)
        return {
            "features": list(FEATURE_NAMES),
            "mean": [float(v) for v in f.mean(axis=0)],
            "std": [float(v) for v in std],
            "response_scale": 1.0e4,  # Table I
            "source": "z-score over the training runs; response 1e4 z (N m)",
        }

    def reconstruction_report(self, runs: tuple[int, ...] | None = None) -> dict[str, float]:
        """NRMSE(z*, z_true) and NRMSE(z*, z_true_rel) over ``runs`` (default all), on all
        samples and on the samples outside the step transients."""
        runs = list(range(self.n_runs)) if runs is None else list(runs)
        keep = ~self.transient_mask()[runs]
        zs = self.z_star[runs]
        out = {}
        for name in ("z_true", "z_true_rel"):
            ref = getattr(self, name)[runs]
            out[f"vs_{name}"] = nrmse(zs, ref)
            out[f"vs_{name}_settled"] = nrmse(zs[keep], ref[keep])
        out["settled_fraction"] = float(keep.mean())
        return out


def generate_dataset(
    params: Any,
    plant: Any,
    *,
    band: str,
    n_runs: int,
    n_held_out: int,
    duration: float,
    seed: int,
    workers: int | None = None,
    progress: bool = True,
) -> Dataset:
    """Simulate ``n_runs`` independent open-loop runs of ``duration`` s (the last ``n_held_out``
    are held out) and reconstruct z* by eq. 5 with ``plant``. The runs step together on one
    ``BatchTwin``; ``workers``: its threads (default all cores)."""
    if band not in BANDS:
        raise ValueError(f"band must be one of {tuple(BANDS)}, got {band!r}")
    if not (n_runs >= 2 and 1 <= n_held_out < n_runs):
        raise ValueError(
            f"need n_runs >= 2 and 1 <= n_held_out < n_runs, got {n_runs}, {n_held_out}"
        )
    rate = params.sensor.rate
    n_samples = round(duration * rate)
    if n_samples < 2 * MA_WINDOW:
        raise ValueError(f"duration must give >= {2 * MA_WINDOW} samples, got {duration} s")
    seeds = run_seeds(seed, band, n_runs)
    runs = simulate_runs_batched(
        params,
        band=band,
        n_samples=n_samples,
        seeds=seeds,
        nthread=workers or 0,
        progress=progress,
    )
    arrays = {k: np.stack([r[k] for r in runs]) for k in ("command", "tau", "x1", "x2")}
    arrays["z_true"] = np.stack([r["z_true"] for r in runs])
    arrays["tau_true"] = np.stack([r["tau_true"] for r in runs])
    arrays["z_star"] = reconstruct_hysteresis(
        arrays["x1"], arrays["x2"], applied_moment(arrays["tau"]), plant, rate=rate
    )
    r_true = true_restorative(params, arrays["x1"])
    arrays["z_true_rel"] = arrays["z_true"] + r_true - plant.R(arrays["x1"])
    return Dataset(
        band=band,
        rate=float(rate),
        gamma=float(runs[0]["gamma"]),
        twin_seeds=tuple(s[0] for s in seeds),
        excitation_seeds=tuple(s[1] for s in seeds),
        held_out=tuple(range(n_runs - n_held_out, n_runs)),
        plant=plant.to_dict() if hasattr(plant, "to_dict") else {"type": type(plant).__name__},
        params_digest=params.digest(),
        **arrays,
    )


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
    """Write ``path``.npz and ``path``.json atomically (arrays first; the JSON holds their hash)."""
    npz, meta_path = _paths(path)
    arrays = {name: np.ascontiguousarray(getattr(ds, name)) for name in RUN_ARRAYS}
    arrays["t"] = ds.t
    atomic_write(npz, lambda tmp: np.savez(tmp, **arrays))  # numeric arrays: no pickles
    meta = {
        "format": FORMAT,
        "band": ds.band,
        "excitation": BANDS[ds.band],
        "rate": ds.rate,
        "gamma": ds.gamma,
        "n_runs": ds.n_runs,
        "n_samples": ds.n_samples,
        "duration_per_run_s": ds.n_samples / ds.rate,
        "twin_seeds": list(ds.twin_seeds),
        "excitation_seeds": list(ds.excitation_seeds),
        "held_out": list(ds.held_out),
        "normalisation": ds.normalisation,
        "plant": ds.plant,
        "params_digest": ds.params_digest,
        "reconstruction": {
            "eq": 5,
            "moving_average_window": MA_WINDOW,
            "tau": "gamma A_{k-1}, the moment held over [t_{k-1}, t_k)",
            "nrmse": ds.reconstruction_report(),
        },
        "arrays": {name: list(a.shape) for name, a in arrays.items()},
        "npz_sha256": _sha256(npz),
    }
    atomic_write_json(meta_path, meta)
    return npz, meta_path


def load_dataset(
    path: str | Path, *, band: str | None = None, params_digest: str | None = None
) -> Dataset:
    """Read a data set written by ``save_dataset``; fail clearly on a truncated, mismatched or
    foreign file, or when ``band`` / ``params_digest`` are given and differ."""
    npz, meta_path = _paths(path)
    for p in (npz, meta_path):
        if not p.exists():
            raise FileNotFoundError(f"data set file missing: {p}")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_path}: not valid JSON (truncated?): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"{meta_path}: expected format {FORMAT!r}, got {got!r}")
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
            f"{meta['npz_sha256'][:12]}...): truncated, or from another run"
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
        if arrays[name].shape != expected.get(name):
            raise ValueError(
                f"{npz}: array {name!r} has shape {arrays[name].shape}, metadata says "
                f"{expected.get(name)}"
            )
    shape = (meta["n_runs"], meta["n_samples"])
    if arrays["x1"].shape != shape:
        raise ValueError(f"{npz}: runs have shape {arrays['x1'].shape}, metadata says {shape}")
    if not math.isclose(float(arrays["t"][1] - arrays["t"][0]), 1.0 / meta["rate"]):
        raise ValueError(f"{npz}: sample times do not match rate {meta['rate']} Hz")
    return Dataset(
        band=meta["band"],
        rate=float(meta["rate"]),
        gamma=float(meta["gamma"]),
        twin_seeds=tuple(meta["twin_seeds"]),
        excitation_seeds=tuple(meta["excitation_seeds"]),
        held_out=tuple(meta["held_out"]),
        plant=meta["plant"],
        params_digest=meta["params_digest"],
        normalisation=meta["normalisation"],
        **{name: arrays[name] for name in RUN_ARRAYS},
    )
