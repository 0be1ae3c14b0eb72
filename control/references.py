"""Reference trajectories r1, r2 = r1', r3 = r1'' (paper Assumption 2), sampled at the control rate.

Steps are piecewise constant levels joined by a quintic (minimum-jerk) blend
``b(u) = 10 u^3 - 15 u^4 + 6 u^5`` over ``blend`` seconds (u = (t - t_switch) / blend), so r1, r2
and r3 are continuous and r3 is bounded by 5.77 |jump| / blend^2 (Assumption 2 needs r3 essentially
bounded; a raw step has none). Sines carry their exact derivatives; a sine that starts from rest is
faded in by the same quintic envelope so that r2 and r3 stay continuous. The combined test
trajectory of the experiments (paper Fig. 6) is a step segment followed by a sine segment; its
``segments`` give the sample ranges over which the per-segment RMSEs of Tables II-III are taken.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np

DEFAULT_RATE = 25.0  # Hz; the sensor rate of the paper (IV.B) and of models/srm.toml
DEFAULT_BLEND = 0.5  # s; quintic step blend: 12.5 samples at 25 Hz, peak r3 = 23 |jump| rad/s^2


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _samples(duration: float, rate: float) -> int:
    n = round(duration * rate)
    if abs(n - duration * rate) > 1e-6 * max(1.0, n):
        raise ValueError(
            f"duration x rate must be a whole number of samples, got {duration} s x {rate} Hz"
        )
    if n < 1:
        raise ValueError(f"a reference needs at least one sample, got {duration} s x {rate} Hz")
    return n


def quintic_blend(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b(u), b'(u), b''(u) of the minimum-jerk blend 10u^3 - 15u^4 + 6u^5, clamped to [0, 1]."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    b = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    db = 30.0 * u**2 * (1.0 - u) ** 2
    ddb = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return b, db, ddb


@dataclass(frozen=True)
class Segment:
    """A named sample range [start, stop) of a reference (e.g. "step", "sine")."""

    name: str
    start: int
    stop: int

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.stop:
            raise ValueError(
                f"segment {self.name!r} needs 0 <= start < stop, got [{self.start}, {self.stop})"
            )

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


@dataclass(frozen=True)
class Reference:
    """r1 (rad), r2 (rad/s), r3 (rad/s^2) at samples t_k = k / rate; arrays of shape (n,)."""

    rate: float  # Hz, the control rate the reference is sampled at
    r1: np.ndarray  # rad
    r2: np.ndarray  # rad/s
    r3: np.ndarray  # rad/s^2
    segments: tuple[Segment, ...] = field(default=())
    # rad, the reference as commanded (raw steps, sines without their fade-in): what the paper's
    # RMSE is taken against (its Figs. 4-6 draw raw steps); None: r1 itself
    commanded: np.ndarray | None = None

    def __post_init__(self) -> None:
        _positive("Reference.rate", self.rate)
        arrays = {}
        for name in ("r1", "r2", "r3"):
            a = np.array(getattr(self, name), dtype=float)  # a private copy
            if a.ndim != 1 or a.size == 0:
                raise ValueError(f"Reference.{name} must be a non-empty 1-D array, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"Reference.{name} must be finite")
            a.flags.writeable = False
            arrays[name] = a
        if not arrays["r1"].shape == arrays["r2"].shape == arrays["r3"].shape:
            raise ValueError(
                "Reference r1, r2, r3 must share one shape, got "
                f"{arrays['r1'].shape}, {arrays['r2'].shape}, {arrays['r3'].shape}"
            )
        if self.commanded is None:
            arrays["commanded"] = arrays["r1"]
        else:
            a = np.array(self.commanded, dtype=float)
            if a.shape != arrays["r1"].shape or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"Reference.commanded must be finite with shape {arrays['r1'].shape}, "
                    f"got {a.shape}"
                )
            a.flags.writeable = False
            arrays["commanded"] = a
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        n = arrays["r1"].size
        for seg in self.segments:
            if seg.stop > n:
                raise ValueError(f"segment {seg.name!r} ends at {seg.stop} > {n} samples")
        object.__setattr__(self, "segments", tuple(self.segments))

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.r1.size

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return 1.0 / self.rate

    @property
    def t(self) -> np.ndarray:
        """Sample times (s), shape (n,)."""
        return np.arange(self.n) / self.rate

    @property
    def duration(self) -> float:
        return self.n / self.rate

    def segment(self, name: str) -> slice:
        """The sample range of the named segment (the first with that name)."""
        for seg in self.segments:
            if seg.name == name:
                return seg.slice
        raise KeyError(f"no segment {name!r}; segments: {[s.name for s in self.segments]}")

    def rmse(self, x1: np.ndarray, segment: str | None = None, *, commanded: bool = True) -> float:
        """RMSE (rad) of x1 against the commanded reference (``commanded=False``: against the
        smoothed r1) over the whole reference or one named segment (Tables II-III)."""
        x1 = np.asarray(x1, dtype=float)
        if x1.shape != self.r1.shape:
            raise ValueError(f"x1 must have shape {self.r1.shape}, got {x1.shape}")
        sel = slice(None) if segment in (None, "all") else self.segment(segment)
        target = cast(np.ndarray, self.commanded) if commanded else self.r1
        e = x1[sel] - target[sel]
        return float(np.sqrt(np.mean(e**2)))


def step_reference(
    levels: Sequence[float],
    *,
    dwell: float | Sequence[float],
    rate: float = DEFAULT_RATE,
    blend: float = DEFAULT_BLEND,
    initial: float = 0.0,
    name: str = "step",
) -> Reference:
    """Piecewise-constant set points held ``dwell`` s each, joined by quintic blends (Assumption 2).

    The reference starts at ``initial`` (rad); level i is approached from the previous one over
    [t_i, t_i + blend] with t_i the sum of the earlier dwells, and held to t_i + dwell_i.
    """
    rate = _positive("rate", rate)
    blend = _positive("blend", blend)
    levels = [float(v) for v in levels]
    if not levels or not all(math.isfinite(v) for v in levels):
        raise ValueError(f"levels must be a non-empty sequence of finite angles, got {levels!r}")
    # np.ndim tells scalar from sequence; mypy cannot narrow on it, hence the casts (no-ops).
    dwells = (
        [float(cast(float, dwell))] * len(levels)
        if np.ndim(dwell) == 0
        else [float(d) for d in cast(Sequence[float], dwell)]
    )
    if len(dwells) != len(levels):
        raise ValueError(f"dwell must be a scalar or one per level, got {len(dwells)} dwells")
    for d in dwells:
        _positive("dwell", d)
        if d < blend:
            raise ValueError(f"dwell must be >= blend = {blend} s, got {d}")
    n = _samples(sum(dwells), rate)
    t = np.arange(n) / rate
    r1 = np.full(n, float(initial))
    r2 = np.zeros(n)
    r3 = np.zeros(n)
    raw = np.full(n, float(initial))
    prev, t_switch = float(initial), 0.0
    for level, d in zip(levels, dwells, strict=True):
        b, db, ddb = quintic_blend((t - t_switch) / blend)
        jump = level - prev
        r1 += jump * b
        r2 += jump * db / blend
        r3 += jump * ddb / blend**2
        raw[t >= t_switch - 0.5 / rate] = level  # the sample nearest the switch commands it
        prev, t_switch = level, t_switch + d
    return Reference(rate, r1, r2, r3, (Segment(name, 0, n),), commanded=raw)


def sine_reference(
    amplitude: float,
    frequency: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    offset: float = 0.0,
    phase: float = 0.0,
    fade_in: float = 0.0,
    name: str = "sine",
) -> Reference:
    """r1 = offset + A w(t) sin(2 pi f t + phase), exact r2 and r3; w: quintic fade-in (0: none)."""
    rate = _positive("rate", rate)
    frequency = _positive("frequency", frequency)
    if not math.isfinite(amplitude):
        raise ValueError(f"amplitude must be finite, got {amplitude!r}")
    if frequency >= rate / 2:
        raise ValueError(f"frequency must be < rate/2 = {rate / 2} Hz, got {frequency}")
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    w0 = 2.0 * math.pi * frequency
    s, c = np.sin(w0 * t + phase), np.cos(w0 * t + phase)
    if fade_in > 0:
        w, dw, ddw = quintic_blend(t / fade_in)
        dw, ddw = dw / fade_in, ddw / fade_in**2
    elif fade_in == 0:
        w, dw, ddw = np.ones(n), np.zeros(n), np.zeros(n)
    else:
        raise ValueError(f"fade_in must be >= 0 s, got {fade_in}")
    r1 = offset + amplitude * w * s
    r2 = amplitude * (dw * s + w * w0 * c)
    r3 = amplitude * (ddw * s + 2.0 * dw * w0 * c - w * w0**2 * s)
    raw = offset + amplitude * s  # the fade-in is the controller's, not the command's
    return Reference(rate, r1, r2, r3, (Segment(name, 0, n),), commanded=raw)


def concatenate(*refs: Reference) -> Reference:
    """Join references end to end (same rate); segments are shifted, equal names merged if adjacent.

    Continuity across a joint is the caller's design (e.g. a step ending at the sine's offset and a
    faded-in sine), not enforced here.
    """
    if not refs:
        raise ValueError("concatenate needs at least one reference")
    rate = refs[0].rate
    if any(r.rate != rate for r in refs):
        raise ValueError(f"all references must share one rate, got {[r.rate for r in refs]}")
    segments: list[Segment] = []
    start = 0
    for ref in refs:
        for seg in ref.segments:
            s = Segment(seg.name, seg.start + start, seg.stop + start)
            if segments and segments[-1].name == s.name and segments[-1].stop == s.start:
                s = Segment(s.name, segments[-1].start, s.stop)
                segments[-1] = s
            else:
                segments.append(s)
        start += ref.n
    return Reference(
        rate,
        np.concatenate([r.r1 for r in refs]),
        np.concatenate([r.r2 for r in refs]),
        np.concatenate([r.r3 for r in refs]),
        tuple(segments),
        commanded=np.concatenate([cast(np.ndarray, r.commanded) for r in refs]),
    )


@dataclass(frozen=True)
class CombinedConfig:
    """The combined test trajectory of the experiments (paper Fig. 6): steps, then sines.

    Step levels within +-0.8 rad, 10 s dwell (the paper's 201-sample STFT window classifies a step
    sequence as low-omega only for dwells of about 8 s or more). Sines in the high band
    0.1..0.167 Hz of the training data (eq. 4), at frequencies >= 0.13 Hz so that the paper's 8 s
    window classifies every sample as high-omega (at 0.125 Hz it misses about 20 %); 1/7 and 1/6 Hz
    have whole-sample periods at 25, 40, 50, 100, ... Hz, so every block ends exactly where the next
    begins. The sine
    segment starts from the last level 0 with a quintic fade-in over its first half period; each
    later frequency starts at an upward zero crossing with amplitude A_k = A_0 f_0 / f_k, so r2
    (= 2 pi A f there) and r3 (= 0 there) are continuous.
    """

    step_levels: tuple[float, ...] = (0.4, -0.3, 0.7, -0.6, 0.3, 0.0)  # rad
    dwell: float = 10.0  # s per level
    blend: float = DEFAULT_BLEND  # s, quintic step blend
    sine_amplitude: float = 0.6  # rad, of the first sine frequency
    sine_frequencies: tuple[float, ...] = (1.0 / 7.0, 1.0 / 6.0)  # Hz (0.143, 0.167), eq. 4 band
    sine_periods: int = 5  # whole periods per frequency

    def __post_init__(self) -> None:
        if not self.step_levels or self.step_levels[-1] != 0.0:
            raise ValueError(
                f"step_levels must end at 0 rad (the sine's offset), got {self.step_levels}"
            )
        if not self.sine_frequencies or self.sine_periods < 1:
            raise ValueError(
                "sine_frequencies must be non-empty and sine_periods >= 1, got "
                f"{self.sine_frequencies}, {self.sine_periods}"
            )


def combined_reference(
    config: CombinedConfig | None = None, *, rate: float = DEFAULT_RATE
) -> Reference:
    """The experiments' test trajectory: a "step" segment then a "sine" segment (paper Fig. 6).

    With the defaults: "step" over [0, 60) s, "sine" over [60, 125) s (5 periods at 1/7 Hz, then
    5 at 1/6 Hz); at 25 Hz samples 0..1499 and 1500..3124. Sine blocks are rounded to whole samples.
    """
    cfg = config if config is not None else CombinedConfig()
    steps = step_reference(cfg.step_levels, dwell=cfg.dwell, rate=rate, blend=cfg.blend)
    blocks = []
    f0 = cfg.sine_frequencies[0]
    for k, f in enumerate(cfg.sine_frequencies):
        n = max(1, round(cfg.sine_periods / f * rate))
        blocks.append(
            sine_reference(
                cfg.sine_amplitude * f0 / f,
                f,
                duration=n / rate,
                rate=rate,
                fade_in=0.5 / f if k == 0 else 0.0,
            )
        )
    return concatenate(steps, *blocks)
