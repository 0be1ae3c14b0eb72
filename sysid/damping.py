"""Damping hat D from a free decay (paper II.C.1): Hilbert envelope, decay rate, conversion.

The Hilbert envelope of the decay is fitted semi-logarithmically over an automatically chosen
window, and its decay rate sigma (1/s) becomes hat D = 2 sigma hat K / omega_n^2 (N m s/rad), with
hat K = d hat R / d x1 at rest from the identified static map and omega_n the measured frequency.
The textbook 2 sigma hat M (also reported) reads the decay as the CC mode's; but the decay is of
the rod's first bending mode, which is softer than the CC mode (5.0 Hz against
sqrt(hat K / hat M) = 6.2 Hz on the default twin), and for damping proportional to bending
stiffness 2 sigma hat M is low by that frequency ratio squared (~0.65), while
D / K = 2 sigma / omega_n^2 holds for every mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt
from srm.sysid.decay import DecayConfig, FreeDecay, record_free_decay, recording_params
from srm.sysid.inertia import RodInertia
from srm.sysid.signals import (
    BlackBox,
    IdentificationError,
    analytic_signal,
    as_record,
    default_twin,
    dominant_frequency,
    linfit,
)
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import SRMParams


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
    t = as_record("time record t", t, min_len=1)
    x = as_record("tip-angle record x1", x, min_len=1)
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

    # Start at the first crossing of the centre line (see signals.analytic_signal).
    cross = np.nonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))[0] + 1
    if cross.size == 0 or cross[0] >= x.size - 2 * n_tail:
        raise IdentificationError(
            "tip-angle record x1 is too short for the Hilbert fit: it does not oscillate about "
            f"its centre line before its last {n_tail} samples"
        )
    i_c = int(cross[0])
    analytic = np.zeros(x.size, dtype=complex)
    analytic[i_c:] = analytic_signal(y[i_c:])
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
        ln_a, slope, r2 = linfit(t[i_start:i_end], log_env[i_start:i_end])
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
    _, w_d, _ = linfit(t[i0:i_end], phase)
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
    t = as_record("time record t", t, min_len=1)
    x1 = as_record("tip-angle record x1", x1, min_len=1)
    fit = fit_envelope_decay(t, x1, floor_factor=floor_factor)
    m_rest = float(inertia.M(fit.rest))
    d_m = damping_from_decay(fit.sigma, m_rest)
    k_rest = d_k = None
    if restorative is not None:
        k_rest = restorative.slope(fit.rest)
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
    twin = (twin_factory or default_twin)(rec, seed)
    decay = record_free_decay(twin, sample_rate=rec.sensor.rate, config=config)
    res = damping_from_record(
        decay.t, decay.x1, inertia, restorative, floor_factor=config.floor_factor
    )
    return replace(res, excitation=decay)
