"""Signal tools of the identification: record checks, sensor noise, settling, spectra, envelopes.

The twin is a black box here (``BlackBox``): a command in (bar), the measured tip angle x1 (rad)
out at the sensor rate. Nothing reads its internals, so the same tools serve a lab's records.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.signal import hilbert
from srm.twin.params import SRMParams


class IdentificationError(ValueError):
    """An identification experiment or fit could not produce a trustworthy estimate."""


class SettlingError(IdentificationError):
    """A held command never reached steady state within the maximum hold time."""


class _Measurement(Protocol):
    # read-only, so a frozen record (srm.twin.sensors.Measurement) matches
    @property
    def t(self) -> float: ...

    @property
    def x1(self) -> float: ...


class BlackBox(Protocol):
    """What identification may use of the twin: command in, measured tip angle out."""

    gamma: float  # N m/bar

    def reset(self) -> _Measurement: ...

    def step(self, command: float) -> _Measurement: ...


def default_twin(params: SRMParams, seed: int) -> BlackBox:
    """A fresh twin of ``params``, the black box an experiment drives."""
    from srm.twin.twin import Twin  # the twin is only needed when an experiment runs

    return Twin(params=params, seed=seed)


# ---------------------------------------------------------------------------------------------
# Signal checks and the sensor noise
# ---------------------------------------------------------------------------------------------


def as_record(name: str, x: Any, *, min_len: int = 2) -> np.ndarray:
    """``x`` as a finite 1-D float record of at least ``min_len`` samples, else an
    IdentificationError that names the record ``name`` and what is wrong with it."""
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
    x = as_record("noise record", x, min_len=3)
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


def settle(
    measure: Callable[[np.ndarray], np.ndarray], command: np.ndarray, criterion: SettleCriterion
) -> tuple[np.ndarray, int]:
    """Hold ``command`` (nsim,) bar until every simulation's x1 has settled.

    ``measure(command)`` applies the commands for one sensor period and returns the measured x1
    (nsim,) rad. Returns the mean x1 of the settled window (nsim,) and the samples held. Raises
    SettlingError, naming the command, the spread reached and the tolerance, when
    ``criterion.max_hold`` samples pass without steady state.
    """
    command = np.asarray(command, dtype=float)
    k = criterion.samples
    buf = np.empty((criterion.max_hold, command.size))
    best = math.inf
    worst = 0
    for n in range(criterion.max_hold):
        buf[n] = measure(command)
        if n + 1 >= k + criterion.skip:
            window = buf[n + 1 - k : n + 1]
            spreads = np.ptp(window, axis=0)
            worst = int(np.argmax(spreads))
            spread = float(spreads[worst])
            best = min(best, spread)
            if spread <= criterion.tolerance:
                return window.mean(axis=0), n + 1
    which = f" (simulation {worst})" if command.size > 1 else ""
    raise SettlingError(
        f"command {command[worst]:+.4f} bar{which} never settled: after {criterion.max_hold} "
        f"samples the smallest spread of {k} successive x1 samples was {best:.3g} rad, above the "
        f"tolerance {criterion.tolerance:.3g} rad (raise the tolerance or the maximum hold)"
    )


def hold_until_settled(
    measure: Callable[[float], float], command: float, criterion: SettleCriterion
) -> tuple[float, int]:
    """Hold ``command`` (bar) until x1 settles; return (mean x1 of the settled window, samples).

    ``measure(command)`` applies the command for one sensor period and returns the measured x1
    (rad). ``settle`` for one simulation.
    """
    x, n = settle(lambda u: np.array([measure(float(u[0]))]), np.array([command]), criterion)
    return float(x[0]), n


# ---------------------------------------------------------------------------------------------
# Spectra and envelopes
# ---------------------------------------------------------------------------------------------


def linfit(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares line y = p0 + p1 t; returns (p0, p1, R^2)."""
    slope, intercept = np.polyfit(t, y, 1)
    res = y - (intercept + slope * t)
    tot = y - y.mean()
    r2 = 1.0 - float(res @ res) / float(tot @ tot) if tot @ tot > 0 else 0.0
    return float(intercept), float(slope), r2


def analytic_signal(seg: np.ndarray) -> np.ndarray:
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


def oscillation_amplitude(x: np.ndarray, noise: float) -> float:
    """Amplitude (rad) of the oscillation in a window ``x`` (rad) that spans a few periods.

    A sinusoid of amplitude a adds a^2 / 2 to the variance about the window's least-squares
    line (the line takes out a slow creep of the rest angle), so a = sqrt(2 (var - noise^2)),
    0 once the variance is the noise's (std ``noise``, rad).
    """
    x = as_record("oscillation window", x, min_len=3)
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
