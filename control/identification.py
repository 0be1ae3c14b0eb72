"""Paper II.C on the twin as a black box: hat D, hat R(x1), hat M, hat C from commands and x1 only.

A lab has a pressure command and the EM sensor's tip angle; so does this module. Nothing here reads
the twin's internals (its mass matrix, its hysteresis state, its truth): the twin is driven through
``reset()`` / ``step(command)`` and observed through ``Measurement.x1``.

- Damping (paper II.C.1): a pressure pulse knocks the tip (or a release from a deflected rest),
  sized so that the swing is moderate (``DecayConfig.target_amplitude``: a large swing brings in
  the hysteresis and the stiffening, a small one sinks in the noise); the free decay is recorded
  at a high sensor rate (the 25 Hz EM sensor gives five samples per period of the first bending
  mode, about 5 Hz on the default rod) until its oscillation has sunk into the sensor noise, so
  the record length follows the rod's own frequency and damping. The Hilbert envelope of the
  decay is fitted semi-logarithmically over an automatically chosen window, and the decay rate
  sigma becomes hat D = 2 sigma hat K / omega_n^2, with hat K = d hat R / d x1 at rest from the
  identified static map and omega_n the measured frequency. The textbook 2 sigma hat M (also
  reported) reads the decay as the CC mode's; but the decay is of the rod's first bending mode,
  which is softer than the CC mode (5.0 Hz against sqrt(hat K / hat M) = 6.2 Hz on the default
  twin), and for damping proportional to bending stiffness 2 sigma hat M is low by that
  frequency ratio squared (~0.65), while D / K = 2 sigma / omega_n^2 holds for every mode.
- Restorative moment (paper II.C.2, eq. 2): 5 mbar command steps held until the measured x1 settles,
  ascending then descending over the command range; the mean of the two branches is fitted by
  two 5th-order polynomials with one shared constant c (linear least squares).
- hat M(x1), hat C(x1, x2): the constant-curvature model of a uniform rod (``RodInertia``) of the
  twin's nominal geometry and mass (paper II.B, its ref. [4]).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from scipy.signal import butter, hilbert, sosfiltfilt
from srm.control.plant_model import PlantModel, RestorativeMap, RodInertia
from srm.twin.params import SRMParams


class IdentificationError(ValueError):
    """An identification experiment or fit could not produce a trustworthy estimate."""


class SettlingError(IdentificationError):
    """A held command never reached steady state within the maximum hold time."""


class _Measurement(Protocol):
    t: float
    x1: float


class BlackBox(Protocol):
    """What identification may use of the twin: command in, measured tip angle out."""

    gamma: float  # N m/bar

    def reset(self) -> _Measurement: ...

    def step(self, command: float) -> _Measurement: ...


# ---------------------------------------------------------------------------------------------
# Signal checks and the sensor noise
# ---------------------------------------------------------------------------------------------


def _as_record(name: str, x: Any, *, min_len: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise IdentificationError(f"{name} must be a 1-D record, got shape {arr.shape}")
    if arr.size == 0:
        raise IdentificationError(
            f"{name} is empty: expected a record of at least {min_len} samples"
        )
    if arr.size < min_len:
        raise IdentificationError(
            f"{name} is too short: expected at least {min_len} samples, got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise IdentificationError(
            f"{name} holds {np.count_nonzero(~np.isfinite(arr))} non-finite values"
        )
    return arr


def estimate_noise(x: np.ndarray) -> float:
    """Sensor noise std (rad) from a record at rest: the std of successive differences / sqrt 2.

    Differencing removes a slow drift, so the estimate holds for a record that is still creeping.
    """
    x = _as_record("noise record", x, min_len=3)
    return float(np.std(np.diff(x)) / math.sqrt(2.0))


def noise_at_rest(
    measure: Callable[[float], float], *, samples: int, max_blocks: int = 20, agree: float = 0.25
) -> float:
    """Sensor noise std (rad) with the command at 0, once the start transient has died out.

    Records blocks of ``samples`` until one agrees within ``agree`` (relative) with the block
    before it, and returns the estimate pooled over those two: a decaying transient inflates the
    difference estimate, so it keeps falling until only noise is left. Raises IdentificationError
    after ``max_blocks`` blocks without agreement.
    """
    prev = math.inf
    for _ in range(max_blocks):
        est = estimate_noise(np.array([measure(0.0) for _ in range(samples)]))
        if math.isfinite(prev) and abs(est - prev) <= agree * max(est, prev):
            return math.sqrt(0.5 * (est**2 + prev**2))  # pooled over both blocks
        prev = est
    raise IdentificationError(
        f"the sensor noise at rest did not settle: successive estimates over {samples} samples "
        f"still differed by more than {agree:.0%} after {max_blocks} blocks"
    )


# ---------------------------------------------------------------------------------------------
# Settling detection (a documented steady-state criterion, not a fixed wait)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SettleCriterion:
    """Steady state: the spread (max - min) of the last ``samples`` measured x1 <= ``tolerance``.

    The window may only begin ``skip`` samples after the command changed (the regulators' lag),
    so the held value never averages in the start of the step. ``tolerance`` (rad) is tied to the
    sensor noise by the caller (``factor x noise std``): for white noise of std s the range of 10
    samples averages 3.1 s and exceeds 5 s about 2% of the time, so a factor of 5 settles soon
    after the transient has sunk below the noise.
    """

    samples: int = 10  # samples in the spread window
    tolerance: float = 1e-2  # rad, peak-to-peak
    max_hold: int = 250  # samples; more without settling raises SettlingError
    skip: int = 0  # samples after the command change that the window may not include

    def __post_init__(self) -> None:
        if self.samples < 2:
            raise ValueError(f"SettleCriterion.samples must be >= 2, got {self.samples}")
        if self.skip < 0:
            raise ValueError(f"SettleCriterion.skip must be >= 0, got {self.skip}")
        if not self.tolerance >= 0:
            raise ValueError(f"SettleCriterion.tolerance must be >= 0 rad, got {self.tolerance}")
        if self.max_hold < self.samples + self.skip:
            raise ValueError(
                f"SettleCriterion.max_hold must be >= samples + skip = {self.samples + self.skip}"
                f", got {self.max_hold}"
            )


def is_settled(recent: np.ndarray, tolerance: float) -> bool:
    """True when the spread (max - min) of the record ``recent`` is at most ``tolerance`` (rad)."""
    recent = np.asarray(recent, dtype=float)
    return bool(recent.size > 0 and np.ptp(recent) <= tolerance)


def hold_until_settled(
    measure: Callable[[float], float], command: float, criterion: SettleCriterion
) -> tuple[float, int]:
    """Hold ``command`` (bar) until x1 settles; return (mean x1 of the settled window, samples).

    ``measure(command)`` applies the command for one sensor period and returns the measured x1
    (rad).
    Raises SettlingError, naming the command, the spread reached and the tolerance, when
    ``criterion.max_hold`` samples pass without steady state.
    """
    k = criterion.samples
    buf = np.empty(criterion.max_hold)
    best = math.inf
    for n in range(criterion.max_hold):
        buf[n] = measure(command)
        if n + 1 >= k + criterion.skip:
            window = buf[n + 1 - k : n + 1]
            spread = float(np.ptp(window))
            best = min(best, spread)
            if spread <= criterion.tolerance:
                return float(window.mean()), n + 1
    raise SettlingError(
        f"command {command:+.4f} bar never settled: after {criterion.max_hold} samples the "
        f"smallest spread of {k} successive x1 samples was {best:.3g} rad, above the "
        f"tolerance {criterion.tolerance:.3g} rad (raise the tolerance or the maximum hold)"
    )


# ---------------------------------------------------------------------------------------------
# Damping: Hilbert envelope of a free decay (paper II.C.1)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EnvelopeFit:
    """The semi-log linear fit ln|x_a(t)| = ln A - sigma t of a free decay's Hilbert envelope."""

    sigma: float  # 1/s, decay rate of the envelope
    frequency: float  # Hz, damped oscillation frequency (mean phase rate in the window)
    window: tuple[float, float]  # s, fit window [t0, t1] on the record's time axis
    r2: float  # -, coefficient of determination of the semi-log fit
    amplitude: float  # rad, fitted envelope at t0
    rest: float  # rad, rest angle the oscillation decays to (tail mean)
    floor: float  # rad, noise floor of the envelope (tail median)
    n_samples: int  # samples in the window

    @property
    def damping_ratio(self) -> float:
        """zeta = sigma / omega_n with omega_n^2 = omega_d^2 + sigma^2."""
        wd = 2 * math.pi * self.frequency
        return self.sigma / math.hypot(wd, self.sigma)

    def to_dict(self) -> dict[str, Any]:
        return {
            "sigma": self.sigma,
            "frequency": self.frequency,
            "damping_ratio": self.damping_ratio,
            "window": list(self.window),
            "r2": self.r2,
            "amplitude": self.amplitude,
            "rest": self.rest,
            "floor": self.floor,
            "n_samples": self.n_samples,
        }


def _linfit(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares line y = p0 + p1 t; returns (p0, p1, R^2)."""
    slope, intercept = np.polyfit(t, y, 1)
    res = y - (intercept + slope * t)
    tot = y - y.mean()
    r2 = 1.0 - float(res @ res) / float(tot @ tot) if tot @ tot > 0 else 0.0
    return float(intercept), float(slope), r2


def _analytic(seg: np.ndarray) -> np.ndarray:
    """Analytic signal of ``seg`` (which starts at a crossing of 0) with padded edges.

    The segment is continued before its start by its odd reflection (a smooth continuation of an
    oscillation through 0) and after its end by zeros (rest), so the Hilbert transform's periodic
    wrap-around does not jump and its edge effects stay local.
    """
    n = seg.size
    ext = np.concatenate([-seg[:0:-1], seg, np.zeros(n)])
    return hilbert(ext)[n - 1 : 2 * n - 1]


def dominant_frequency(x: np.ndarray, rate: float) -> float:
    """Frequency (Hz) of the strongest oscillation in ``x`` sampled at ``rate`` (Hz).

    The peak of f x |X(f)| (the spectrum of the rate, which flattens the 1/f spectrum of a drifting
    rest angle or a lagging start) between the lowest frequency with three periods in the record
    and a quarter of the sampling rate.
    """
    y = np.asarray(x, dtype=float) - x[-1]
    spec = np.abs(np.fft.rfft(y, n=8 * y.size))
    freqs = np.fft.rfftfreq(8 * y.size, d=1.0 / rate)
    band = (freqs >= 3.0 * rate / y.size) & (freqs <= rate / 4.0)
    if not np.any(band):
        raise IdentificationError(f"record of {y.size} samples is too short to find a frequency")
    weighted = np.where(band, freqs * spec, 0.0)
    return float(freqs[int(np.argmax(weighted))])


def fit_envelope_decay(
    t: np.ndarray,
    x: np.ndarray,
    *,
    tail_fraction: float = 0.2,
    floor_factor: float = 5.0,
    min_periods: float = 3.0,
    min_decay: float = 1.0,
) -> EnvelopeFit:
    """Decay rate sigma (1/s) of a free oscillation from its Hilbert envelope (paper II.C.1).

    ``t`` and ``x`` (n,) are a uniformly sampled record of the tip angle (s, rad) that ends at rest.

    1. The oscillation frequency f is the spectral peak of the record; the centre line it
       oscillates about (the rest angle, a regulator's lag or a hysteretic creep of the rest) is the
       record low-passed at f/3 forward and backward (zero phase, no delay), and is subtracted.
    2. The envelope |x_a| of the analytic signal (scipy.signal.hilbert) is corrected for the noise's
       mean power: sqrt(|x_a|^2 - 2 s^2), with s the noise std from the differenced tail.
    3. The window ends where the envelope first falls below ``floor_factor`` x its noise floor (the
       median over the last ``tail_fraction`` of the record) and starts after the envelope's peak
       plus the start transient: among starts every half period over the first half of the decay,
       the one whose semi-log linear fit has the highest R^2.
    4. sigma is minus the slope of ln |x_a| over the window.

    The window must span ``min_periods`` periods and ``min_decay`` e-folds, else the record is
    too short (or too noisy) and this raises IdentificationError.
    """
    t = _as_record("time record t", t, min_len=1)
    x = _as_record("tip-angle record x1", x, min_len=1)
    if t.size != x.size:
        raise IdentificationError(f"t and x1 must have equal lengths, got {t.size} and {x.size}")
    min_len = 64
    if x.size < min_len:
        raise IdentificationError(
            f"tip-angle record x1 is too short for the Hilbert envelope fit: expected at least "
            f"{min_len} samples, got {x.size}"
        )
    if np.ptp(x) == 0.0:
        raise IdentificationError(
            f"tip-angle record x1 is constant ({x[0]:.6g} rad): no oscillation to fit"
        )
    dt = np.diff(t)
    if np.any(dt <= 0) or np.ptp(dt) > 1e-6 * dt.mean():
        raise IdentificationError("time record t must be uniformly sampled and increasing")
    h = float(dt.mean())
    if not 0 < tail_fraction < 0.5:
        raise ValueError(f"tail_fraction must be in (0, 0.5), got {tail_fraction}")
    if not floor_factor > 1:
        raise ValueError(f"floor_factor must be > 1, got {floor_factor}")

    rate = 1.0 / h
    n_tail = max(int(tail_fraction * x.size), 8)
    f_osc = dominant_frequency(x, rate)
    sos = butter(4, f_osc / 2.0, fs=rate, output="sos")
    centre = sosfiltfilt(sos, x)
    rest = float(centre[-n_tail:].mean())
    y = x - centre
    noise = float(np.std(np.diff(x[-n_tail:])) / math.sqrt(2.0))

    # Start at the first crossing of the centre line (see _analytic).
    cross = np.nonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))[0] + 1
    if cross.size == 0 or cross[0] >= x.size - 2 * n_tail:
        raise IdentificationError(
            "tip-angle record x1 is too short for the Hilbert fit: it does not oscillate about "
            f"its centre line before its last {n_tail} samples"
        )
    i_c = int(cross[0])
    analytic = np.zeros(x.size, dtype=complex)
    analytic[i_c:] = _analytic(y[i_c:])
    env = np.sqrt(np.maximum(np.abs(analytic) ** 2 - 2.0 * noise**2, 0.0))
    floor = max(float(np.median(np.abs(analytic[-n_tail:]))), 1e-300)
    i_peak = i_c + int(np.argmax(env[i_c : x.size - n_tail]))
    below = np.nonzero(env[i_peak:] < floor_factor * floor)[0]
    i_end = i_peak + int(below[0]) if below.size else x.size - n_tail
    if i_end - i_peak < 4:
        raise IdentificationError(
            f"tip-angle record x1 is too short or too noisy for the Hilbert fit: the envelope "
            f"peak {env[i_peak]:.3g} rad is within {floor_factor} x the floor {floor:.3g} rad of "
            "its tail (the record must end at rest)"
        )

    period = 1.0 / f_osc
    n_periods = (i_end - i_peak) * h / period
    if n_periods < min_periods + 0.5:
        raise IdentificationError(
            f"tip-angle record x1 is too short for the Hilbert fit: {n_periods:.1f} oscillation "
            f"periods above the noise floor, expected at least {min_periods + 0.5} "
            f"(record {x.size} samples, {x.size * h:.3g} s, oscillation {f_osc:.3g} Hz)"
        )
    half = max(round(0.5 * period / h), 1)
    need = math.ceil(min_periods * period / h)

    log_env = np.log(np.maximum(env, 1e-300))
    best: tuple[float, int, float, float] | None = None
    i_start = i_peak + half
    while i_end - i_start >= need and i_start <= i_peak + (i_end - i_peak) // 2:
        ln_a, slope, r2 = _linfit(t[i_start:i_end], log_env[i_start:i_end])
        if best is None or r2 > best[0]:
            best = (r2, i_start, ln_a, slope)
        i_start += half
    if best is None:
        raise IdentificationError(
            f"tip-angle record x1 is too short for the Hilbert fit: the decay above the noise "
            f"floor spans {(i_end - i_peak) * h:.3g} s, expected at least "
            f"{(need + half) * h:.3g} s ({min_periods} periods after the start transient)"
        )
    r2, i0, ln_a, slope = best
    sigma = -slope
    span = t[i_end - 1] - t[i0]
    if not sigma * span >= min_decay:
        raise IdentificationError(
            f"free decay not resolved: the envelope decays by {sigma * span:.3g} e-folds over the "
            f"fit window, expected at least {min_decay} (a longer record, a larger excitation or "
            "less noise)"
        )
    phase = np.unwrap(np.angle(analytic[i0:i_end]))
    _, w_d, _ = _linfit(t[i0:i_end], phase)
    return EnvelopeFit(
        sigma=float(sigma),
        frequency=abs(w_d) / (2 * math.pi),
        window=(float(t[i0]), float(t[i_end - 1])),
        r2=float(r2),
        amplitude=float(math.exp(ln_a - sigma * t[i0])),
        rest=rest,
        floor=floor,
        n_samples=int(i_end - i0),
    )


def damping_from_decay(sigma: float, inertia: float) -> float:
    """hat D = 2 sigma hat M (N m s/rad) of the linearised eq. 1b, M x'' + D x' + K x = 0."""
    if not sigma > 0:
        raise IdentificationError(f"decay rate sigma must be > 0 1/s, got {sigma}")
    if not inertia > 0:
        raise IdentificationError(f"inertia must be > 0 kg m^2, got {inertia}")
    return 2.0 * sigma * inertia


# ---------------------------------------------------------------------------------------------
# Restorative map: piecewise 5th-order polynomials with a shared constant (paper eq. 2)
# ---------------------------------------------------------------------------------------------

ORDER = 5  # paper eq. 2


def _design(x1: np.ndarray) -> np.ndarray:
    """Eq. 2 regressors: [x^1..x^5 on x1 <= 0, x^1..x^5 on x1 > 0, 1]; shape (n, 11)."""
    powers = x1[:, None] ** np.arange(1, ORDER + 1)
    neg = x1 <= 0
    return np.hstack([powers * neg[:, None], powers * ~neg[:, None], np.ones((x1.size, 1))])


@dataclass(frozen=True)
class RestorativeFit:
    """The eq. 2 least-squares fit tau = hat R(x1) and its quality."""

    map: RestorativeMap
    r2: float  # -, on the fitted data
    rms: float  # N m, RMS residual
    x1_range: tuple[float, float]  # rad, range of the fitted x1

    def to_dict(self) -> dict[str, Any]:
        return {
            "a": list(self.map.a),
            "b": list(self.map.b),
            "c": self.map.c,
            "r2": self.r2,
            "rms": self.rms,
            "x1_range": list(self.x1_range),
        }


def fit_restorative(x1: np.ndarray, tau: np.ndarray) -> RestorativeFit:
    """Eq. 2 by linear least squares: tau (N m) = hat R(x1 (rad)), a shared c at x1 = 0.

    Needs at least ORDER + 1 points on each side of x1 = 0 (x1 <= 0 and x1 > 0).
    """
    x1 = _as_record("x1", x1, min_len=1)
    tau = _as_record("tau", tau, min_len=1)
    if x1.size != tau.size:
        raise IdentificationError(f"x1 and tau must have equal lengths, got {x1.size}, {tau.size}")
    n_neg = int(np.count_nonzero(x1 <= 0))
    n_pos = x1.size - n_neg
    if min(n_neg, n_pos) < ORDER + 1:
        raise IdentificationError(
            f"eq. 2 needs at least {ORDER + 1} points with x1 <= 0 and {ORDER + 1} with x1 > 0, "
            f"got {n_neg} and {n_pos} (x1 in [{x1.min():.3g}, {x1.max():.3g}] rad)"
        )
    a_mat = _design(x1)
    scale = np.max(np.abs(a_mat), axis=0)  # column scaling for conditioning
    coef, *_ = np.linalg.lstsq(a_mat / scale, tau, rcond=None)
    coef = coef / scale
    res = tau - a_mat @ coef
    tot = tau - tau.mean()
    r2 = 1.0 - float(res @ res) / float(tot @ tot) if tot @ tot > 0 else 0.0
    rmap = RestorativeMap(
        a=tuple(float(v) for v in coef[:ORDER]),
        b=tuple(float(v) for v in coef[ORDER : 2 * ORDER]),
        c=float(coef[-1]),
    )
    return RestorativeFit(
        map=rmap,
        r2=r2,
        rms=float(np.sqrt(np.mean(res**2))),
        x1_range=(float(x1.min()), float(x1.max())),
    )


# ---------------------------------------------------------------------------------------------
# The experiments on the black box
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepConfig:
    """The quasi-static loop of paper II.C.2 / Fig. 2.

    From reset the command goes to ``command_min`` and settles there (which also wipes the
    hysteretic memory of the start), then steps by ``step`` up to ``command_max`` (the ascending
    branch) and back down to ``command_min`` (the descending branch), each value held until the
    measured x1 settles (``SettleCriterion`` with tolerance ``settle_factor`` x the sensor noise
    std measured over ``noise_samples`` at the start, unless ``tolerance`` is given).
    """

    step: float = 0.005  # bar (5 mbar, paper II.C.2)
    command_min: float = -2.0  # bar
    command_max: float = 2.0  # bar
    settle_samples: int = 10  # samples in the spread window
    settle_skip: int = 3  # samples after each step kept out of the window (2.4 regulator lags)
    settle_factor: float = 5.0  # tolerance / noise std
    tolerance: float | None = None  # rad, peak-to-peak; None: settle_factor x measured noise
    min_tolerance: float = 1e-5  # rad; floor for a noise-free sensor
    max_hold: float = 10.0  # s per command
    noise_samples: int = 50  # samples per block of the noise estimate at rest (noise_at_rest)

    def __post_init__(self) -> None:
        if not self.step > 0:
            raise ValueError(f"SweepConfig.step must be > 0 bar, got {self.step}")
        if not self.command_max > self.command_min:
            raise ValueError(
                f"SweepConfig.command_max must be > command_min, got {self.command_max} <= "
                f"{self.command_min}"
            )
        if self.step > self.command_max - self.command_min:
            raise ValueError(
                f"SweepConfig.step must be <= the command span "
                f"{self.command_max - self.command_min} bar, got {self.step}"
            )
        if self.tolerance is not None and not self.tolerance >= 0:
            raise ValueError(f"SweepConfig.tolerance must be >= 0 rad, got {self.tolerance}")
        if not self.settle_factor > 0:
            raise ValueError(f"SweepConfig.settle_factor must be > 0, got {self.settle_factor}")
        if self.settle_skip < 0:
            raise ValueError(f"SweepConfig.settle_skip must be >= 0, got {self.settle_skip}")
        if self.settle_samples < 2 or self.noise_samples < 3:
            raise ValueError(
                "SweepConfig.settle_samples must be >= 2 and noise_samples >= 3, got "
                f"{self.settle_samples} and {self.noise_samples}"
            )
        if not self.max_hold > 0:
            raise ValueError(f"SweepConfig.max_hold must be > 0 s, got {self.max_hold}")

    def commands(self) -> np.ndarray:
        """The ascending command grid (bar), both ends included."""
        n = math.floor((self.command_max - self.command_min) / self.step + 1e-9)
        grid = self.command_min + self.step * np.arange(n + 1)
        if grid[-1] < self.command_max - 1e-12:
            grid = np.append(grid, self.command_max)
        return grid


@dataclass(frozen=True)
class SweepResult:
    """The identified loop: both branches on one command grid (ascending order), paper Fig. 2."""

    command: np.ndarray  # (n,) bar
    tau: np.ndarray  # (n,) N m, gamma x command
    x1_ascending: np.ndarray  # (n,) rad, settled x1 on the way up
    x1_descending: np.ndarray  # (n,) rad, settled x1 on the way down
    hold_ascending: np.ndarray  # (n,) samples held
    hold_descending: np.ndarray  # (n,) samples held
    noise: float  # rad, sensor noise std measured at rest
    tolerance: float  # rad, settling tolerance used
    sample_rate: float  # Hz

    @property
    def x1_mean(self) -> np.ndarray:
        """The mean of the two branches at each moment (the hysteresis-free static map)."""
        return 0.5 * (self.x1_ascending + self.x1_descending)

    @property
    def branch_gap(self) -> np.ndarray:
        """x1 descending - ascending (rad) at each moment."""
        return self.x1_descending - self.x1_ascending

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command.tolist(),
            "tau": self.tau.tolist(),
            "x1_ascending": self.x1_ascending.tolist(),
            "x1_descending": self.x1_descending.tolist(),
            "x1_mean": self.x1_mean.tolist(),
            "hold_ascending": self.hold_ascending.tolist(),
            "hold_descending": self.hold_descending.tolist(),
            "noise": self.noise,
            "tolerance": self.tolerance,
            "sample_rate": self.sample_rate,
        }


def static_sweep(
    twin: BlackBox,
    *,
    sample_rate: float,
    config: SweepConfig = SweepConfig(),
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Paper II.C.2: the settled x1 (rad) over an ascending then descending command staircase.

    ``sample_rate`` (Hz) is the rate of ``twin.step``; ``progress(n)`` is called after each hold.
    """
    config = config or SweepConfig()
    if not sample_rate > 0:
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate}")
    grid = config.commands()
    max_hold = max(
        math.ceil(config.max_hold * sample_rate), config.settle_samples + config.settle_skip
    )

    def measure(command: float) -> float:
        return float(twin.step(command).x1)

    twin.reset()
    noise = noise_at_rest(measure, samples=config.noise_samples)
    tol = (
        config.tolerance
        if config.tolerance is not None
        else max(config.settle_factor * noise, config.min_tolerance)
    )
    crit = SettleCriterion(
        samples=config.settle_samples, tolerance=tol, max_hold=max_hold, skip=config.settle_skip
    )
    hold_until_settled(measure, float(grid[0]), crit)  # reach the lower end of the loop

    n = grid.size
    x_up, n_up = np.empty(n), np.empty(n, dtype=int)
    x_dn, n_dn = np.empty(n), np.empty(n, dtype=int)
    for i, a in enumerate(grid):
        x_up[i], n_up[i] = hold_until_settled(measure, float(a), crit)
        if progress is not None:
            progress(1)
    # The top of the loop is shared: the descending branch starts from the settled top.
    x_dn[-1], n_dn[-1] = x_up[-1], 0
    for i in range(n - 2, -1, -1):
        x_dn[i], n_dn[i] = hold_until_settled(measure, float(grid[i]), crit)
        if progress is not None:
            progress(1)
    return SweepResult(
        command=grid,
        tau=twin.gamma * grid,
        x1_ascending=x_up,
        x1_descending=x_dn,
        hold_ascending=n_up,
        hold_descending=n_dn,
        noise=noise,
        tolerance=tol,
        sample_rate=sample_rate,
    )


def fit_loop(sweep: SweepResult) -> RestorativeFit:
    """Eq. 2 fitted to the mean of the two branches: x1_mean(tau) on the grid, then tau = R(x1)."""
    return fit_restorative(sweep.x1_mean, sweep.tau)


@dataclass(frozen=True)
class DecayConfig:
    """The free-decay experiment of paper II.C.1 ("manually exciting the manipulator").

    From reset the command is 0 until the sensor noise estimate settles (``noise_at_rest``, which
    waits out the sag under gravity). Then a short pressure pulse of ``pulse_command`` for
    ``pulse_duration`` knocks the tip, the command returns to 0 and x1 is recorded. With
    ``pulse_duration = None`` it is instead a release from a deflected rest: ``pulse_command`` is
    held until x1 settles, then steps to 0.

    The knock is sized, as a lab would, to a moderate swing: the peak |x1 - rest| of the record
    should lie within a factor ``amplitude_tolerance`` of ``target_amplitude``. Otherwise, once
    the tip is back at rest, the pulse is repeated with its command scaled by target / peak
    (|command| <= ``max_command``; beyond that the pulse lengthens, up to half the measured
    period), at most ``max_pulses`` knocks in all; the record closest to the target is kept. A
    large swing brings in the hysteresis and the hyperelastic stiffening and a tiny one sinks in
    the noise; ``target_amplitude = None`` keeps the given pulse.

    The record length follows the decay (``record_time = None``): x1 is recorded until the
    oscillation has sunk into the sensor noise (``floor_reached``: amplitude estimate over the
    last ``floor_periods`` measured periods below ``floor_ratio`` x the noise std, twice in a
    row), then for a tail of ``tail_fraction`` of the whole record at that floor (the envelope
    fit reads its noise floor there), at most ``max_record_time``. A number for ``record_time``
    records that fixed length instead.

    The record is taken at ``sensor_rate`` (a high-speed recording: the first bending mode,
    about 5 Hz on the default rod, needs many samples per period, and the 25 Hz EM sensor gives
    five), rounded to the nearest rate that divides the physics timestep into whole substeps.
    """

    pulse_command: float = 0.5  # bar, the first knock (then scaled to target_amplitude)
    pulse_duration: float | None = 0.04  # s; None: release from a deflected rest
    target_amplitude: float | None = 0.35  # rad, peak swing sought; None: the pulse as given
    amplitude_tolerance: float = 1.5  # -, peak accepted within target / tol .. target x tol
    max_pulses: int = 4  # knocks at most
    max_command: float = 2.0  # bar, |command| of a scaled knock (paper eq. 3-4 range)
    record_time: float | None = None  # s; None: until the noise floor plus a tail (see above)
    max_record_time: float = 30.0  # s, one decay record (and one wait for rest) at most
    floor_ratio: float = 1.0  # -, oscillation amplitude / noise std that counts as at rest
    floor_periods: float = 3.0  # periods of the measured oscillation in the at-rest window
    tail_fraction: float = 0.25  # -, fraction of the record recorded after the floor is reached
    sensor_rate: float = 500.0  # Hz
    settle_samples: int = 50  # samples in the spread window at sensor_rate (release only)
    settle_factor: float = 6.0  # tolerance / noise std (release only)
    max_hold: float = 10.0  # s (release only)
    noise_samples: int = 250  # samples per block of the noise estimate at rest
    floor_factor: float = 5.0  # the fit stops where the envelope falls below this x its floor

    def __post_init__(self) -> None:
        for name in (
            "sensor_rate",
            "max_hold",
            "settle_factor",
            "floor_factor",
            "max_record_time",
            "floor_ratio",
            "floor_periods",
            "max_command",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"DecayConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.record_time is not None and not self.record_time > 0:
            raise ValueError(
                f"DecayConfig.record_time must be > 0 s or None, got {self.record_time}"
            )
        if self.pulse_command == 0:
            raise ValueError("DecayConfig.pulse_command must be non-zero bar, got 0")
        if abs(self.pulse_command) > self.max_command:
            raise ValueError(
                f"DecayConfig.pulse_command must be within +-max_command = {self.max_command} "
                f"bar, got {self.pulse_command}"
            )
        if self.pulse_duration is not None and not self.pulse_duration > 0:
            raise ValueError(
                f"DecayConfig.pulse_duration must be > 0 s or None, got {self.pulse_duration}"
            )
        if self.target_amplitude is not None and not self.target_amplitude > 0:
            raise ValueError(
                f"DecayConfig.target_amplitude must be > 0 rad or None, got {self.target_amplitude}"
            )
        if not self.amplitude_tolerance > 1:
            raise ValueError(
                f"DecayConfig.amplitude_tolerance must be > 1, got {self.amplitude_tolerance}"
            )
        if self.max_pulses < 1:
            raise ValueError(f"DecayConfig.max_pulses must be >= 1, got {self.max_pulses}")
        if not 0 < self.tail_fraction < 0.5:
            raise ValueError(
                f"DecayConfig.tail_fraction must be in (0, 0.5), got {self.tail_fraction}"
            )


def recording_params(params: SRMParams, sensor_rate: float) -> SRMParams:
    """The parameters with the sensor at the rate nearest ``sensor_rate`` (Hz) that divides the
    physics timestep into whole substeps (the high-speed recording of the free decay)."""
    if not sensor_rate > 0:
        raise ValueError(f"sensor_rate must be > 0 Hz, got {sensor_rate}")
    h = params.simulation.timestep
    substeps = max(1, round(1.0 / (h * sensor_rate)))
    rate = 1.0 / (h * substeps)
    cutoff = min(params.sensor.velocity_cutoff, 0.45 * rate)
    return params.replace(sensor={"rate": rate, "velocity_cutoff": cutoff})


def oscillation_amplitude(x: np.ndarray, noise: float) -> float:
    """Amplitude (rad) of the oscillation in a window ``x`` (rad) that spans a few periods.

    A sinusoid of amplitude a adds a^2 / 2 to the variance about the window's least-squares
    line (the line takes out a slow creep of the rest angle), so a = sqrt(2 (var - noise^2)),
    0 once the variance is the noise's (std ``noise``, rad).
    """
    x = _as_record("oscillation window", x, min_len=3)
    n = np.arange(x.size, dtype=float)
    slope, intercept = np.polyfit(n, x, 1)
    var = float(np.mean((x - (intercept + slope * n)) ** 2))
    return math.sqrt(2.0 * max(var - noise**2, 0.0))


def floor_reached(
    x: np.ndarray, rate: float, noise: float, *, ratio: float = 1.0, periods: float = 3.0
) -> bool:
    """True when the last ``periods`` periods of the record ``x`` (rad, at ``rate`` Hz) oscillate
    with an amplitude at most ``ratio`` x the noise std ``noise`` (rad): the decay is over.

    The period is that of the record's dominant frequency (``dominant_frequency``); a record
    shorter than twice the window is never at the floor.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 64:
        return False
    f = dominant_frequency(x, rate)
    window = max(round(periods * rate / f), 32)
    if x.size < 2 * window:
        return False
    return oscillation_amplitude(x[-window:], noise) <= ratio * noise


@dataclass(frozen=True)
class FreeDecay:
    """One recorded free decay and the knock that started it (``record_free_decay``)."""

    t: np.ndarray = field(repr=False)  # (n,) s, from the end of the excitation
    x1: np.ndarray = field(repr=False)  # (n,) rad
    command: float  # bar, of the knock (or the released hold)
    duration: float | None  # s, of the knock; None for a release
    peak: float  # rad, max |x1 - rest| of the record, rest = the mean of its tail
    attempts: int  # knocks made (the kept record is one of them)
    noise: float  # rad, sensor noise std measured at rest before the first knock
    sample_rate: float  # Hz

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "duration": self.duration,
            "peak": self.peak,
            "attempts": self.attempts,
            "noise": self.noise,
            "record_time": float(self.t[-1]) if self.t.size else 0.0,
            "sample_rate": self.sample_rate,
        }


def _record_until_floor(
    measure: Callable[[float], float], noise: float, rate: float, config: DecayConfig, what: str
) -> np.ndarray:
    """x1 at command 0 until ``floor_reached`` twice in a row, then the tail; (n,) rad."""
    max_n = round(config.max_record_time * rate)
    check = max(1, round(0.1 * rate))  # samples between checks (0.1 s)
    xs: list[float] = []
    hits = 0
    while len(xs) < max_n:
        step = min(max(check, len(xs) // 20), max_n - len(xs))
        xs.extend(measure(0.0) for _ in range(step))
        rec = np.asarray(xs)
        if floor_reached(rec, rate, noise, ratio=config.floor_ratio, periods=config.floor_periods):
            hits += 1
            if hits == 2:
                n_tail = math.ceil(len(xs) * config.tail_fraction / (1.0 - config.tail_fraction))
                xs.extend(measure(0.0) for _ in range(n_tail))
                return np.asarray(xs)
        else:
            hits = 0
    rec = np.asarray(xs)
    tail = rec[-max(round(0.5 * rate), 3) :]
    raise IdentificationError(
        f"{what}: the free decay did not sink into the sensor noise within "
        f"DecayConfig.max_record_time = {config.max_record_time} s (oscillation amplitude "
        f"{oscillation_amplitude(tail, noise):.3g} rad over the last 0.5 s, noise std "
        f"{noise:.3g} rad, floor_ratio {config.floor_ratio}); raise max_record_time"
    )


def record_free_decay(
    twin: BlackBox, *, sample_rate: float, config: DecayConfig | None = None
) -> FreeDecay:
    """The free decay of ``DecayConfig``: knocks sized to the target swing, each recorded to rest.

    ``sample_rate`` (Hz) is the rate of ``twin.step``.
    """
    config = config or DecayConfig()
    if not sample_rate > 0:
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate}")
    rate = float(sample_rate)

    def measure(command: float) -> float:
        return float(twin.step(command).x1)

    twin.reset()
    noise = noise_at_rest(measure, samples=config.noise_samples)
    # The sag from the straight reset rings at the mode the knock excites: wait it out, then take
    # the noise from the quiet tail (the first estimate may still hold some of the ringing).
    quiet = _record_until_floor(measure, noise, rate, config, "waiting for rest after reset")
    noise = estimate_noise(quiet[-max(round(config.tail_fraction * quiet.size), 3) :])
    command, duration = float(config.pulse_command), config.pulse_duration
    kept: tuple[float, FreeDecay] | None = None
    for attempt in range(1, config.max_pulses + 1):
        if duration is None:
            crit = SettleCriterion(
                samples=config.settle_samples,
                tolerance=max(config.settle_factor * noise, 1e-6),
                max_hold=max(math.ceil(config.max_hold * rate), config.settle_samples),
            )
            hold_until_settled(measure, command, crit)
        else:
            for _ in range(max(1, round(duration * rate))):
                measure(command)
        what = f"knock {attempt} ({command:+.3g} bar)"
        if config.record_time is None:
            x1 = _record_until_floor(measure, noise, rate, config, what)
        else:
            x1 = np.array([measure(0.0) for _ in range(round(config.record_time * rate))])
        n_tail = max(round(config.tail_fraction * x1.size), 1)
        peak = float(np.max(np.abs(x1 - x1[-n_tail:].mean()))) if x1.size else 0.0
        rec = FreeDecay(
            t=np.arange(1, x1.size + 1) / rate,
            x1=x1,
            command=command,
            duration=duration,
            peak=peak,
            attempts=attempt,
            noise=noise,
            sample_rate=rate,
        )
        target = config.target_amplitude
        if target is None or not peak > 0:
            return rec
        miss = abs(math.log(peak / target))
        if kept is None or miss < kept[0]:
            kept = (miss, rec)
        if miss <= math.log(config.amplitude_tolerance) or attempt == config.max_pulses:
            break
        # Resize the knock: the swing of a short pulse grows with its impulse (command x time);
        # at the command limit the pulse lengthens instead, up to half the measured period.
        want = command * target / peak
        new_command = max(-config.max_command, min(config.max_command, want))
        new_duration = duration
        if duration is not None and abs(want) > config.max_command:
            half_period = 0.5 / dominant_frequency(x1, rate) if x1.size >= 64 else duration
            new_duration = max(
                duration, min(duration * abs(want) / config.max_command, half_period)
            )
        if new_command == command and new_duration == duration:
            break  # the largest knock allowed, and still short of the target
        command, duration = new_command, new_duration
        if config.record_time is not None:  # a fixed record may end before rest: wait it out
            _record_until_floor(measure, noise, rate, config, f"waiting for rest after {what}")
    assert kept is not None
    return replace(kept[1], attempts=attempt)


def restorative_slope(rmap: RestorativeMap, x1: float) -> float:
    """d hat R / d x1 (N m/rad) of eq. 2 at ``x1``: the identified static stiffness there."""
    coef = rmap.a if x1 <= 0 else rmap.b
    return float(sum(k * c * x1 ** (k - 1) for k, c in enumerate(coef, start=1)))


def damping_from_stiffness(sigma: float, frequency: float, stiffness: float) -> float:
    """hat D = 2 sigma hat K / omega_n^2 (N m s/rad), omega_n^2 = (2 pi f_d)^2 + sigma^2.

    The linearised eq. 1b, M x'' + D x' + K x = 0, has sigma = D / 2M and omega_n^2 = K / M, so
    D / K = 2 sigma / omega_n^2 with no inertia in it. For a rod whose damping is proportional to
    its bending stiffness (Kelvin-Voigt silicone; the twin's joint dampers and springs alike) D / K
    is the same for the CC mode and the first bending mode that the decay actually shows, so this
    recovers the CC model's D although the decay is not the CC mode.
    """
    if not sigma > 0 or not frequency > 0 or not stiffness > 0:
        raise IdentificationError(
            "damping_from_stiffness needs sigma > 0 1/s, frequency > 0 Hz and stiffness > 0 "
            f"N m/rad, got {sigma}, {frequency} and {stiffness}"
        )
    return 2.0 * sigma * stiffness / ((2.0 * math.pi * frequency) ** 2 + sigma**2)


DAMPING_METHODS = ("stiffness", "inertia")


@dataclass(frozen=True)
class DampingResult:
    """hat D from a free decay, by both conversions of its decay rate, and the record."""

    damping: float  # hat D, N m s/rad, by ``method``
    method: str  # "stiffness": 2 sigma hat K / omega_n^2; "inertia": 2 sigma hat M
    damping_inertia: float  # N m s/rad, 2 sigma hat M(x_rest) (CC rod inertia)
    damping_stiffness: float | None  # N m s/rad, 2 sigma hat K(x_rest) / omega_n^2
    inertia: float  # kg m^2, hat M at the rest angle
    stiffness: float | None  # N m/rad, d hat R / d x1 at the rest angle
    fit: EnvelopeFit
    sample_rate: float  # Hz of the record
    t: np.ndarray = field(repr=False)  # (n,) s, from the end of the excitation
    x1: np.ndarray = field(repr=False)  # (n,) rad
    excitation: FreeDecay | None = field(default=None, repr=False)  # the knock, if recorded here

    def to_dict(self) -> dict[str, Any]:
        return {
            "damping": self.damping,
            "method": self.method,
            "damping_inertia": self.damping_inertia,
            "damping_stiffness": self.damping_stiffness,
            "inertia": self.inertia,
            "stiffness": self.stiffness,
            "sample_rate": self.sample_rate,
            **self.fit.to_dict(),
            "excitation": self.excitation.to_dict() if self.excitation is not None else None,
        }


def damping_from_record(
    t: np.ndarray,
    x1: np.ndarray,
    inertia: RodInertia,
    restorative: RestorativeMap | None = None,
    *,
    floor_factor: float = 5.0,
) -> DampingResult:
    """Paper II.C.1 on a recorded free decay: envelope fit, then sigma -> hat D.

    With an identified ``restorative`` map hat D is 2 sigma hat K / omega_n^2
    (``damping_from_stiffness``), else 2 sigma hat M(x_rest) (``damping_from_decay``); both are
    reported.
    """
    t = _as_record("time record t", t, min_len=1)
    x1 = _as_record("tip-angle record x1", x1, min_len=1)
    fit = fit_envelope_decay(t, x1, floor_factor=floor_factor)
    m_rest = float(inertia.M(fit.rest))
    d_m = damping_from_decay(fit.sigma, m_rest)
    k_rest = d_k = None
    if restorative is not None:
        k_rest = restorative_slope(restorative, fit.rest)
        d_k = damping_from_stiffness(fit.sigma, fit.frequency, k_rest)
    return DampingResult(
        damping=d_k if d_k is not None else d_m,
        method="stiffness" if d_k is not None else "inertia",
        damping_inertia=d_m,
        damping_stiffness=d_k,
        inertia=m_rest,
        stiffness=k_rest,
        fit=fit,
        sample_rate=float(1.0 / np.mean(np.diff(t))),
        t=t,
        x1=x1,
    )


def identify_damping(
    params: SRMParams,
    inertia: RodInertia,
    restorative: RestorativeMap | None = None,
    *,
    seed: int = 0,
    config: DecayConfig | None = None,
    twin_factory: Callable[[SRMParams, int], BlackBox] | None = None,
) -> DampingResult:
    """Paper II.C.1 on the twin: a free decay recorded at a high rate -> ``damping_from_record``."""
    config = config or DecayConfig()
    rec = recording_params(params, config.sensor_rate)
    twin = (twin_factory or _default_twin)(rec, seed)
    decay = record_free_decay(twin, sample_rate=rec.sensor.rate, config=config)
    res = damping_from_record(
        decay.t, decay.x1, inertia, restorative, floor_factor=config.floor_factor
    )
    return replace(res, excitation=decay)


def nominal_inertia(params: SRMParams) -> RodInertia:
    """hat M from the CC model of a uniform rod of the nominal geometry and mass (paper II.B)."""
    return RodInertia(
        mass_per_length=params.mass_per_length,
        length=params.geometry.length,
        rotary_per_length=params.material.density * params.second_moment,
    )


def _default_twin(params: SRMParams, seed: int) -> BlackBox:
    from srm.twin.twin import Twin  # the twin is only needed when an experiment runs

    return Twin(params=params, seed=seed)


@dataclass(frozen=True)
class Identification:
    """Everything paper II.C identifies, with the experiments' records."""

    plant: PlantModel
    damping: DampingResult
    sweep: SweepResult
    restorative: RestorativeFit


def identify(
    params: SRMParams,
    *,
    seed: int = 0,
    sweep: SweepConfig | None = None,
    decay: DecayConfig | None = None,
    damping_method: str = "stiffness",
    progress: Callable[[int], None] | None = None,
    twin_factory: Callable[[SRMParams, int], BlackBox] | None = None,
) -> Identification:
    """Paper II.C: hat M, hat C (CC rod), hat R (quasi-static loop, eq. 2), hat D (free decay).

    The loop comes first so that hat D can use the identified stiffness (``damping_method``
    "stiffness"; "inertia" uses 2 sigma hat M). Each experiment starts a fresh twin from reset.
    """
    if damping_method not in DAMPING_METHODS:
        raise ValueError(f"damping_method must be one of {DAMPING_METHODS}, got {damping_method!r}")
    factory = twin_factory or _default_twin
    inertia = nominal_inertia(params)
    loop = static_sweep(
        factory(params, seed), sample_rate=params.sensor.rate, config=sweep, progress=progress
    )
    fit = fit_loop(loop)
    damping = identify_damping(
        params,
        inertia,
        fit.map if damping_method == "stiffness" else None,
        seed=seed + 1,
        config=decay,
        twin_factory=factory,
    )
    plant = PlantModel(inertia=inertia, damping=damping.damping, restorative=fit.map)
    return Identification(plant=plant, damping=damping, sweep=loop, restorative=fit)
