"""Open-loop excitation signals for the training data (paper III.B, eq. 3 steps and eq. 4 sines).

Both return the signed pressure command A in bar, one value per sample; the actuation moment is
tau = gamma A (gamma in N m/bar, ``Twin.gamma``). Every random draw comes from the ``rng`` given.
``excitation_2d`` lifts them onto the 2-DoF command (A_a, A_b): per axis, or in rotating planes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


def _check_common(n: int, rate: float, amplitude: float) -> None:
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise ValueError(f"n must be an integer >= 1 (samples), got {n!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be > 0 bar, got {amplitude!r}")


def step_excitation(
    n: int,
    *,
    rate: float,
    rng: np.random.Generator,
    p_update: float = 0.05,
    dwell: float = 3.0,
    amplitude: float = 2.0,
) -> np.ndarray:
    """Eq. 3: piecewise-constant A0(t_k) ~ U[-amplitude, amplitude] (bar), shape (n,).

    A0 is drawn at k = 0 (which counts as an update). At each later sample, once at least ``dwell``
    seconds have passed since the last update, A0 is redrawn with probability ``p_update``.
    """
    _check_common(n, rate, amplitude)
    if not 0.0 < p_update <= 1.0:
        raise ValueError(f"p_update must be in (0, 1], got {p_update!r}")
    if not (math.isfinite(dwell) and dwell >= 0):
        raise ValueError(f"dwell must be >= 0 s, got {dwell!r}")
    dwell_samples = math.ceil(dwell * rate - 1e-9)  # an update at k allows the next at k + this
    out = np.empty(n)
    value = rng.uniform(-amplitude, amplitude)
    last = 0
    for k in range(n):
        if k - last >= dwell_samples and k > 0 and rng.random() < p_update:
            value = rng.uniform(-amplitude, amplitude)
            last = k
        out[k] = value
    return out


@dataclass(frozen=True)
class SineSegments:
    """Half-period segments of eq. 4: segment i is A1_i sin(2 pi w_i (t - start_i)) on
    [start_i, start_i + 1 / (2 w_i)); each starts where the previous ended, at a zero crossing."""

    start: np.ndarray  # s, (m,)
    amplitude: np.ndarray  # bar, (m,), signed
    freq: np.ndarray  # Hz, (m,)

    @property
    def end(self) -> np.ndarray:
        """End time of each segment (s): start + half a period."""
        return self.start + 0.5 / self.freq

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """A(t) (bar) at times t (s); t beyond the last segment is an error."""
        t = np.asarray(t, dtype=float)
        i = self._segment(t)
        return self.amplitude[i] * np.sin(2.0 * np.pi * self.freq[i] * (t - self.start[i]))

    def rate(self, t: np.ndarray) -> np.ndarray:
        """dA/dt (bar/s) at times t (s): A1 2 pi w cos(2 pi w (t - start)) within each segment."""
        t = np.asarray(t, dtype=float)
        i = self._segment(t)
        w = 2.0 * np.pi * self.freq[i]
        return self.amplitude[i] * w * np.cos(w * (t - self.start[i]))

    def _segment(self, t: np.ndarray) -> np.ndarray:
        if t.size and (t.min() < self.start[0] or t.max() >= self.end[-1]):
            raise ValueError(
                f"t must lie in [{self.start[0]}, {self.end[-1]}) s, got [{t.min()}, {t.max()}]"
            )
        return np.searchsorted(self.start, t, side="right") - 1


def sine_segments(
    duration: float,
    *,
    rng: np.random.Generator,
    amplitude: float = 2.0,
    freq_range: tuple[float, float] = (0.1, 0.167),
) -> SineSegments:
    """Eq. 4's random half-period segments covering [0, duration] s.

    A1 ~ U[-amplitude, amplitude] bar and w ~ U[freq_range] Hz, both redrawn each time the current
    sine completes half its period, so that every segment starts and ends at A = 0 (continuous).
    """
    lo, hi = freq_range
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"freq_range must satisfy 0 < low <= high (Hz), got {freq_range!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be > 0 bar, got {amplitude!r}")
    starts, amps, freqs = [], [], []
    t = 0.0
    while t <= duration:
        a = rng.uniform(-amplitude, amplitude)
        w = rng.uniform(lo, hi)
        starts.append(t)
        amps.append(a)
        freqs.append(w)
        t += 0.5 / w
    return SineSegments(start=np.array(starts), amplitude=np.array(amps), freq=np.array(freqs))


def sine_excitation(
    n: int,
    *,
    rate: float,
    rng: np.random.Generator,
    amplitude: float = 2.0,
    freq_range: tuple[float, float] = (0.1, 0.167),
) -> np.ndarray:
    """Eq. 4: A(t_k) = A1 sin(2 pi w (t_k - t_start)) (bar), shape (n,), t_k = k / rate.

    A1 and w are redrawn at each half period (see ``sine_segments``); the phase restarts at each
    redraw, at a zero crossing, which keeps the signal continuous as the paper requires.
    """
    _check_common(n, rate, amplitude)
    t = np.arange(n) / rate
    segments = sine_segments(t[-1], rng=rng, amplitude=amplitude, freq_range=freq_range)
    return segments(t)


EXCITATIONS = {"step": step_excitation, "sine": sine_excitation}


# ---------------------------------------------------------------------------------------------
# 2-DoF excitation: the command (A_a, A_b) (bar) of ``srm.twin.twin.Twin2D``

EXCITATION_KINDS_2D = ("per_axis", "rotating_plane")
_SIGNALS = ("step", "sine")


def _planar(
    signal: str, n: int, rate: float, rng: np.random.Generator, options: dict[str, Any]
) -> np.ndarray:
    if signal == "step":
        return step_excitation(n, rate=rate, rng=rng, **options)
    return sine_excitation(n, rate=rate, rng=rng, **options)


def excitation_2d(
    kind: str,
    n: int,
    *,
    rate: float,
    rng: np.random.Generator,
    signal: str = "step",
    **options: Any,
) -> np.ndarray:
    """The 2-DoF open-loop command (A_a, A_b) (bar), shape (n, 2), from eq. 3 (``signal`` "step")
    or eq. 4 ("sine"); ``options`` are that planar function's (amplitude, p_update, dwell or
    amplitude, freq_range). ``rng`` is split into two independent streams (``rng.spawn(2)``).

    "per_axis": eq. 3 / eq. 4 on each axis, axis a from the first stream, axis b from the second:
    each column is the planar signal of its stream, so |A_i| <= amplitude (a square).

    "rotating_plane": planar excitation in a bending plane that turns. The magnitude A(t) is the
    planar signal of the first stream (signed); the plane's angle psi ~ U[0, pi) (the sign of A
    covers the other half turn, so the direction of A (cos psi, sin psi) is uniform on the circle)
    is drawn from the second stream, once per segment of A: at k = 0 and at every redraw of the
    amplitude (eq. 3: each change of A0, found from the signal, a redraw to the very same double
    being a null event; eq. 4: each half period, where A = 0, so the command stays continuous).
    |A| <= amplitude (a disc).
    """
    if kind not in EXCITATION_KINDS_2D:
        raise ValueError(f"kind must be one of {EXCITATION_KINDS_2D}, got {kind!r}")
    if signal not in _SIGNALS:
        raise ValueError(f"signal must be one of {_SIGNALS} (eq. 3, eq. 4), got {signal!r}")
    first, second = rng.spawn(2)
    if kind == "per_axis":
        a = _planar(signal, n, rate, first, options)
        b = _planar(signal, n, rate, second, options)
        return np.stack([a, b], axis=-1)
    if signal == "step":
        magnitude = step_excitation(n, rate=rate, rng=first, **options)
        segment = np.concatenate([[0], np.cumsum(np.diff(magnitude) != 0)])
    else:
        _check_common(n, rate, options.get("amplitude", 2.0))
        t = np.arange(n) / rate
        segments = sine_segments(t[-1], rng=first, **options)
        magnitude = segments(t)
        segment = np.searchsorted(segments.start, t, side="right") - 1
    psi = second.uniform(0.0, math.pi, int(segment[-1]) + 1)[segment]
    return magnitude[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
