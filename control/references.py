"""Reference trajectories r1, r2 = r1', r3 = r1'' (paper Assumption 2), sampled at the control rate.

Steps are piecewise constant levels joined by a quintic (minimum-jerk) blend
``b(u) = 10 u^3 - 15 u^4 + 6 u^5`` over ``blend`` seconds (u = (t - t_switch) / blend), so r1, r2
and r3 are continuous and r3 is bounded by 5.77 |jump| / blend^2 (Assumption 2 needs r3 essentially
bounded; a raw step has none). Sines carry their exact derivatives; a sine that starts from rest is
faded in by the same quintic envelope so that r2 and r3 stay continuous. The combined test
trajectory of the experiments (paper Fig. 6) is a step segment followed by a sine segment; its
``segments`` give the sample ranges over which the per-segment RMSEs of Tables II-III are taken.

``Reference2D`` is the same for the tip angles (theta_a, theta_b) of the 2-DoF twin, (n, 2) arrays:
circles, ellipses, the 1:2 figure eight, steps in rotating bending planes, and any planar reference
lifted onto a fixed bending plane (``lift_reference``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, TypeVar, cast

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


def _finite(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _nonnegative(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0 s, got {value!r}")
    return float(value)


def _below_nyquist(name: str, frequency: float, rate: float) -> float:
    frequency = _positive(name, frequency)
    if frequency >= rate / 2:
        raise ValueError(f"{name} must be < rate/2 = {rate / 2} Hz, got {frequency}")
    return frequency


def _quintic_integral(u: np.ndarray) -> np.ndarray:
    """Q(u) = int_0^u b: 0 for u <= 0, u^4 (5/2 - 3u + u^2) on [0, 1], u - 1/2 for u >= 1."""
    u = np.asarray(u, dtype=float)
    v = np.clip(u, 0.0, 1.0)
    return np.where(u >= 1.0, u - 0.5, v**4 * (2.5 - 3.0 * v + v**2))


def _envelope(
    t: np.ndarray, fade_in: float, fade_out: float, end: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w, w', w'' of w(t) = b(t / fade_in) b((end - t) / fade_out); a zero fade is w = 1."""
    n = t.size
    w, dw, ddw = np.ones(n), np.zeros(n), np.zeros(n)
    if fade_in > 0:
        w, dw, ddw = quintic_blend(t / fade_in)
        dw, ddw = dw / fade_in, ddw / fade_in**2
    if fade_out > 0:
        v, dv, ddv = quintic_blend((end - t) / fade_out)
        dv, ddv = -dv / fade_out, ddv / fade_out**2
        w, dw, ddw = w * v, dw * v + w * dv, ddw * v + 2.0 * dw * dv + w * ddv
    return w, dw, ddw


def _modulate(
    x: tuple[np.ndarray, np.ndarray, np.ndarray], w: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(w x), (w x)', (w x)'' from x, x', x'' and w, w', w'' (Leibniz)."""
    return (
        w[0] * x[0],
        w[1] * x[0] + w[0] * x[1],
        w[2] * x[0] + 2.0 * w[1] * x[1] + w[0] * x[2],
    )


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


def segment_mask(segments: Sequence[Segment], n: int, name: str | None = None) -> np.ndarray:
    """Boolean (n,) mask of every segment called ``name`` (None/"all": every sample); a segment
    reaching past n (a run stopped early) is cut at n."""
    if name in (None, "all"):
        return np.ones(n, dtype=bool)
    found = [seg for seg in segments if seg.name == name]
    if not found:
        raise KeyError(f"no segment {name!r}; segments: {[s.name for s in segments]}")
    m = np.zeros(n, dtype=bool)
    for seg in found:
        m[seg.slice] = True
    return m


@dataclass(frozen=True)
class _Sampled:
    """What ``Reference`` and ``Reference2D`` share: r1, r2, r3 at t_k = k / rate (axis 0 the
    samples), their named segments, the commanded reference, the checks and the RMSE's errors."""

    rate: float  # Hz, the control rate the reference is sampled at
    r1: np.ndarray  # rad
    r2: np.ndarray  # rad/s
    r3: np.ndarray  # rad/s^2
    segments: tuple[Segment, ...] = field(default=())
    # rad, the reference as commanded (raw steps, sines without their fade-in): what the paper's
    # RMSE is taken against (its Figs. 4-6 draw raw steps); None: r1 itself
    commanded: np.ndarray | None = None

    _owner: ClassVar[str]  # the class name the errors give
    _width: ClassVar[int | None]  # None: (n,) arrays; 2: (n, 2)

    def __post_init__(self) -> None:
        owner = self._owner
        _positive(f"{owner}.rate", self.rate)
        arrays = {name: self._array(name, getattr(self, name)) for name in ("r1", "r2", "r3")}
        if not arrays["r1"].shape == arrays["r2"].shape == arrays["r3"].shape:
            raise ValueError(
                f"{owner} r1, r2, r3 must share one shape, got "
                f"{arrays['r1'].shape}, {arrays['r2'].shape}, {arrays['r3'].shape}"
            )
        if self.commanded is None:
            arrays["commanded"] = arrays["r1"]
        else:
            a = np.array(self.commanded, dtype=float)
            if a.shape != arrays["r1"].shape or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"{owner}.commanded must be finite with shape {arrays['r1'].shape}, "
                    f"got {a.shape}"
                )
            a.flags.writeable = False
            arrays["commanded"] = a
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        n = arrays["r1"].shape[0]
        for seg in self.segments:
            if seg.stop > n:
                raise ValueError(f"segment {seg.name!r} ends at {seg.stop} > {n} samples")
        object.__setattr__(self, "segments", tuple(self.segments))

    def _array(self, name: str, value: object) -> np.ndarray:
        """A private, read-only, finite copy of r1, r2 or r3: (n,) or (n, width), n >= 1."""
        a = np.array(value, dtype=float)  # a private copy
        width = self._width
        if width is None:
            shaped, kind = a.ndim == 1 and a.size > 0, "1-D"
        else:
            shaped, kind = a.ndim == 2 and a.shape[0] > 0 and a.shape[1] == width, f"(n, {width})"
        if not shaped:
            raise ValueError(
                f"{self._owner}.{name} must be a non-empty {kind} array, got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{self._owner}.{name} must be finite")
        a.flags.writeable = False
        return a

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.r1.shape[0]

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
        """The sample range of the one segment with that name (several: use ``mask``)."""
        found = [seg for seg in self.segments if seg.name == name]
        if not found:
            raise KeyError(f"no segment {name!r}; segments: {[s.name for s in self.segments]}")
        if len(found) > 1:
            raise ValueError(
                f"segment {name!r} occurs {len(found)} times; use {self._owner}.mask({name!r}) "
                f"for all of them or {self._owner}.segments for each"
            )
        return found[0].slice

    def mask(self, name: str | None = None) -> np.ndarray:
        """Boolean (n,) mask of every segment with that name (None/"all": every sample)."""
        return segment_mask(self.segments, self.n, name)

    def _errors(self, x1: np.ndarray, segment: str | None, commanded: bool) -> np.ndarray:
        """x1 - the commanded reference (``commanded=False``: the smoothed r1) over the samples
        of ``segment`` (``rmse``'s errors)."""
        x1 = np.asarray(x1, dtype=float)
        if x1.shape != self.r1.shape:
            raise ValueError(f"x1 must have shape {self.r1.shape}, got {x1.shape}")
        sel = self.mask(segment)
        target = cast(np.ndarray, self.commanded) if commanded else self.r1
        return x1[sel] - target[sel]


def rms_error(e: np.ndarray, axis: int | None = None) -> float:
    """sqrt(mean |e_k|^2) (rad) over the samples k of errors ``e``: (n,), or (n, 2) (axes a, b)
    with |.| the 2-norm (``axis`` None: the tip-angle distance) or one column (``axis`` 0: a,
    1: b)."""
    if e.ndim == 1:
        return float(np.sqrt(np.mean(e**2)))
    if axis not in (None, 0, 1):
        raise ValueError(f"axis must be None (the 2-norm), 0 (a) or 1 (b), got {axis!r}")
    sq = np.sum(e**2, axis=1) if axis is None else e[:, axis] ** 2
    return float(np.sqrt(np.mean(sq)))


@dataclass(frozen=True)
class Reference(_Sampled):
    """r1 (rad), r2 (rad/s), r3 (rad/s^2) at samples t_k = k / rate; arrays of shape (n,)."""

    _owner = "Reference"
    _width = None

    def rmse(self, x1: np.ndarray, segment: str | None = None, *, commanded: bool = True) -> float:
        """RMSE (rad) of x1 against the commanded reference (``commanded=False``: against the
        smoothed r1) over the whole reference or all segments of one name (Tables II-III)."""
        return rms_error(self._errors(x1, segment, commanded))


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
    fade_out: float = 0.0,
    name: str = "sine",
) -> Reference:
    """r1 = offset + A w(t) sin(2 pi f t + phase), exact r2 and r3; w: quintic fade-in (0: none).

    ``fade_out`` > 0 multiplies w by b((duration - t) / fade_out): r1 - offset, r2 and r3 reach 0
    at t = duration, the first sample after this reference (where a following block starts).
    """
    rate = _positive("rate", rate)
    frequency = _below_nyquist("frequency", frequency, rate)
    amplitude = _finite("amplitude", amplitude)
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    w0 = 2.0 * math.pi * frequency
    s, c = np.sin(w0 * t + phase), np.cos(w0 * t + phase)
    fade_in = _nonnegative("fade_in", fade_in)
    w, dw, ddw = _envelope(t, fade_in, _nonnegative("fade_out", fade_out), n / rate)
    r1 = offset + amplitude * w * s
    r2 = amplitude * (dw * s + w * w0 * c)
    r3 = amplitude * (ddw * s + 2.0 * dw * w0 * c - w * w0**2 * s)
    raw = offset + amplitude * s  # the fade-in is the controller's, not the command's
    return Reference(rate, r1, r2, r3, (Segment(name, 0, n),), commanded=raw)


SampledT = TypeVar("SampledT", bound=_Sampled)


def preview_reference(reference: SampledT, seconds: float) -> SampledT:
    """The reference the law tracks, advanced by ``seconds`` of preview: r_i(t_k + d) for r1, r2,
    r3 (d rounded to whole samples; past the end, the last sample held), with the commanded
    reference and the segments unchanged, so the RMSE is still taken against what was commanded.
    A lab that knows its reference in advance (as the paper's offline classifier assumes) can
    give its loop this lead over its own response time; it needs no model of the plant."""
    d = _nonnegative("preview", seconds)
    m = round(d * reference.rate)
    n = reference.r1.shape[0]
    idx = np.minimum(np.arange(n) + m, n - 1)
    return dataclasses.replace(
        reference,
        r1=reference.r1[idx],
        r2=reference.r2[idx],
        r3=reference.r3[idx],
        commanded=reference.commanded,
    )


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
    segment starts from the last level 0 with a quintic fade-in over ``blend`` (the steps' blend:
    the score is taken against the un-faded command, so the smoothing is as short as Assumption 2
    allows, and the same for every jump of the command); each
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
                fade_in=cfg.blend if k == 0 else 0.0,
            )
        )
    return concatenate(steps, *blocks)


def chirp_reference(
    amplitude: float,
    f0: float,
    f1: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    fade_in: float = 0.0,
    offset: float = 0.0,
    name: str = "chirp",
) -> Reference:
    """r1 = offset + A w(t) sin(phi), phi = 2 pi (f0 t + (f1 - f0) t^2 / (2 T)), T = duration.

    The instantaneous frequency phi' / (2 pi) = f0 + (f1 - f0) t / T sweeps f0 -> f1 linearly; r2
    and r3 are exact (phi'' = 2 pi (f1 - f0) / T and the fade-in w's derivatives included). The
    command is the un-faded chirp.
    """
    rate = _positive("rate", rate)
    f0 = _below_nyquist("f0", f0, rate)
    f1 = _below_nyquist("f1", f1, rate)
    amplitude = _finite("amplitude", amplitude)
    offset = _finite("offset", offset)
    duration = _positive("duration", duration)
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    phi = 2.0 * math.pi * (f0 * t + (f1 - f0) * t**2 / (2.0 * duration))
    om = 2.0 * math.pi * (f0 + (f1 - f0) * t / duration)  # phi'
    al = 2.0 * math.pi * (f1 - f0) / duration  # phi''
    s, c = np.sin(phi), np.cos(phi)
    x = (amplitude * s, amplitude * om * c, amplitude * (al * c - om**2 * s))
    w = _envelope(t, _nonnegative("fade_in", fade_in), 0.0, n / rate)
    r1, r2, r3 = _modulate(x, w)
    return Reference(rate, offset + r1, r2, r3, (Segment(name, 0, n),), commanded=offset + x[0])


# The triangle's default corner: a tenth of the period (a fifth of the half period), at least 4
# samples. Rounding a corner over c seconds costs (5/8) A f c of peak (A/16 at P/10) and asks for a
# peak r3 of 30 A f^2 / kappa at c = kappa P/2 (150 A f^2, about 3.8x a same-amplitude sine's
# (2 pi f)^2 A): corners stay sharp next to the sines the schemes are tuned on, while r3 stays
# bounded (Assumption 2) and is spread over at least 4 control samples so the discrete law sees a
# resolved pulse rather than a one-sample kick.
TRIANGLE_CORNER_FRACTION = 0.2  # of the half period
TRIANGLE_CORNER_SAMPLES = 4


def triangle_reference(
    amplitude: float,
    frequency: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    corner: float | None = None,
    offset: float = 0.0,
    name: str = "triangle",
) -> Reference:
    """Triangle wave from offset going up, peaks offset +- A, slope +-4 A f; corners rounded.

    The command is the raw triangle. In r1 the slope r2 switches between +-4 A f through a quintic
    blend over ``corner`` s centred on each corner (r1 its exact integral; |r3| <= 15 A f / corner
    there, 15.5 A f / corner in the start), so r1 stays (5/8) A f corner inside each raw peak and
    equals the command elsewhere. At t = 0 the slope rises from 0 over the first ``corner`` s as
    r2 = 4 A f (b + b'/2)(t / corner), whose integral meets the raw ramp at t = corner (r2 peaks at
    1.55 x 4 A f there). ``corner`` None: max(period / 10, 4 samples).
    """
    rate = _positive("rate", rate)
    frequency = _below_nyquist("frequency", frequency, rate)
    amplitude = _finite("amplitude", amplitude)
    offset = _finite("offset", offset)
    duration = _positive("duration", duration)
    half = 0.5 / frequency
    if corner is None:
        corner = max(TRIANGLE_CORNER_FRACTION * half, TRIANGLE_CORNER_SAMPLES / rate)
    corner = _positive("corner", corner)
    if corner >= half:
        raise ValueError(
            f"corner must be < half period = {half} s (frequency {frequency} Hz), got {corner}"
        )
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    slope = 4.0 * amplitude * frequency
    # Corner j at t_j = (j + 1/2) / (2 f): peak offset + (-1)^j A, slope (-1)^j S -> -(-1)^j S.
    # Each sample belongs to its nearest corner; corner blends do not overlap (corner < half).
    j = np.maximum(np.rint(2.0 * frequency * t - 0.5), 0.0)
    t_j = (j + 0.5) * half
    sign = 1.0 - 2.0 * (j % 2)
    before = sign * slope
    jump = -2.0 * before
    dt = t - t_j
    u = dt / corner + 0.5
    b, db, _ = quintic_blend(u)
    raw = offset + sign * amplitude + before * dt + jump * np.maximum(dt, 0.0)
    r1 = offset + sign * amplitude + before * dt + jump * corner * _quintic_integral(u)
    r2 = before + jump * b
    r3 = jump * db / corner
    # The start: slope 0 -> S as S (b + b'/2)(t / corner), int_0^1 (b + b'/2) = 1, in place of S.
    start = t < corner
    u0 = t[start] / corner
    b0, db0, ddb0 = quintic_blend(u0)
    r1[start] += slope * corner * (_quintic_integral(u0) + 0.5 * b0 - u0)
    r2[start] += slope * (b0 + 0.5 * db0 - 1.0)
    r3[start] += slope * (db0 + 0.5 * ddb0) / corner
    return Reference(rate, r1, r2, r3, (Segment(name, 0, n),), commanded=raw)


def random_reference(
    rms: float,
    f_lo: float,
    f_hi: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    seed: int,
    fade_in: float | None = None,
    offset: float = 0.0,
    name: str = "random",
) -> Reference:
    """r1 = offset + w(t) a sum_k sin(2 pi k t / T + theta_k), f_lo <= k / T <= f_hi, T = duration.

    Equal amplitudes a = rms sqrt(2 / K) over the K grid frequencies in the band make the un-faded
    signal's RMS over the duration exactly ``rms`` (the sines are orthogonal on the sample grid);
    phases theta_k ~ U[0, 2 pi) from ``np.random.default_rng(seed)``; r2, r3 exact (by inverse
    FFT of the line spectrum). The command is the un-faded signal. ``fade_in`` None: one period of
    the lowest grid frequency f_min: the envelope then adds at most 1.9 f_min x and 5.8 f_min^2 x
    to r2 and r3, below the slowest line's own 2 pi f_min x and (2 pi f_min)^2 x.
    """
    rate = _positive("rate", rate)
    rms = _positive("rms", rms)
    f_lo = _positive("f_lo", f_lo)
    f_hi = _below_nyquist("f_hi", f_hi, rate)
    if f_lo > f_hi:
        raise ValueError(f"f_lo must be <= f_hi = {f_hi} Hz, got {f_lo}")
    offset = _finite("offset", offset)
    duration = _positive("duration", duration)
    if not (isinstance(seed, int | np.integer) and not isinstance(seed, bool) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    n = _samples(duration, rate)
    period = n / rate  # T, exact on the grid
    k = np.arange(math.ceil(f_lo * period - 1e-9), math.floor(f_hi * period + 1e-9) + 1)
    k = k[(k >= 1) & (2 * k < n)]
    if k.size == 0:
        raise ValueError(
            f"f_lo..f_hi = {f_lo}..{f_hi} Hz holds no multiple of 1/duration = {1 / period} Hz; "
            "widen the band or lengthen the duration"
        )
    theta = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, k.size)
    a = rms * math.sqrt(2.0 / k.size)
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    spectrum[k] = 0.5 * n * a * np.exp(1j * (theta - 0.5 * math.pi))  # irfft -> a sin(...)
    om = 2.0 * math.pi * k / period
    x = []
    for factor in (1.0, 1j * om, -(om**2)):
        line = np.zeros_like(spectrum)
        line[k] = spectrum[k] * factor
        x.append(np.fft.irfft(line, n))
    t = np.arange(n) / rate
    fade = period / k[0] if fade_in is None else _nonnegative("fade_in", fade_in)
    r1, r2, r3 = _modulate((x[0], x[1], x[2]), _envelope(t, fade, 0.0, period))
    return Reference(rate, offset + r1, r2, r3, (Segment(name, 0, n),), commanded=offset + x[0])


def blocks_reference(
    levels: Sequence[float],
    frequencies: Sequence[float],
    *,
    block: float,
    amplitude: float,
    rate: float = DEFAULT_RATE,
    blend: float = DEFAULT_BLEND,
    fade: float | None = None,
    initial: float = 0.0,
    step_name: str = "step",
    sine_name: str = "sine",
) -> Reference:
    """Alternating blocks: hold levels[i] for ``block`` s, then a sine of A around it, i = 0, 1, ...

    Step block i is ``step_reference`` from the previous level (``initial`` first); sine block i is
    ``sine_reference`` at frequencies[i] with offset levels[i] over the whole number of periods
    nearest ``block`` s (at least one; rounded to whole samples), faded in and out over ``fade`` s
    (None: half a period, so the fade's r3 of at most 23 A f^2 stays below the sine's
    (2 pi f)^2 A = 39 A f^2). It ends at rest on its offset, where the next step starts: r1, r2, r3
    are continuous at every joint. Segments alternate ``step_name``, ``sine_name`` (repeated
    names: select all blocks of a kind with ``Reference.mask``).
    """
    rate = _positive("rate", rate)
    block = _positive("block", block)
    amplitude = _finite("amplitude", amplitude)
    initial = _finite("initial", initial)
    levels = [float(v) for v in levels]
    if not levels or not all(math.isfinite(v) for v in levels):
        raise ValueError(f"levels must be a non-empty sequence of finite angles, got {levels!r}")
    freqs = [float(f) for f in frequencies]
    if len(freqs) != len(levels):
        raise ValueError(f"frequencies must give one per level ({len(levels)}), got {len(freqs)}")
    for i, f in enumerate(freqs):
        _below_nyquist(f"frequencies[{i}]", f, rate)
    if fade is not None:
        _nonnegative("fade", fade)
    if step_name == sine_name:
        raise ValueError(f"step_name and sine_name must differ, got {step_name!r} twice")
    refs = []
    prev = initial
    for level, f in zip(levels, freqs, strict=True):
        refs.append(
            step_reference(
                [level], dwell=block, rate=rate, blend=blend, initial=prev, name=step_name
            )
        )
        periods = max(1, math.floor(block * f + 0.5))  # nearest, ties up
        n = max(1, round(periods / f * rate))
        fd = 0.5 / f if fade is None else fade
        refs.append(
            sine_reference(
                amplitude,
                f,
                duration=n / rate,
                rate=rate,
                offset=level,
                fade_in=fd,
                fade_out=fd,
                name=sine_name,
            )
        )
        prev = level
    return concatenate(*refs)


# --- 2-D references: the tip angles (theta_a, theta_b) of the 2-DoF twin ------------------------
# The 2-DoF twin (srm.twin.twin.Twin2D) bends in any plane; its x1 = (theta_a, theta_b) are the tip
# angles about the hinge axes a (the planar axis, in the plane of gravity) and b. A reference in
# tip-angle space is two planar ones side by side: r1, r2, r3 of shape (n, 2), column 0 about a,
# column 1 about b, with the planar conventions (exact derivatives, quintic blends and fades, a
# ``commanded`` reference without the fades that the RMSE is taken against).


def _direction(name: str, plane: float) -> np.ndarray:
    """(cos phi, sin phi): the unit vector of the bending plane at angle phi (rad) from axis a."""
    phi = _finite(name, plane)
    return np.array([math.cos(phi), math.sin(phi)])


def _point(name: str, value: object) -> np.ndarray:
    """Two finite angles (rad), (2,)."""
    try:
        p = np.array(value, dtype=float)
    except (TypeError, ValueError):
        p = np.array([np.nan])
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be two finite angles (theta_a, theta_b) rad, got {value!r}")
    return p


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Reference2D(_Sampled):
    """r1 (rad), r2 (rad/s), r3 (rad/s^2) of the tip angles (theta_a, theta_b) at t_k = k / rate;
    arrays of shape (n, 2), column 0 about axis a, column 1 about axis b (paper Assumption 2 per
    axis). ``commanded``: the reference as commanded (raw steps, curves without their fade-in),
    what the RMSE is taken against; None: r1 itself."""

    name: str = ""

    _owner = "Reference2D"
    _width = 2

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"Reference2D.name must be a string, got {self.name!r}")
        super().__post_init__()

    @classmethod
    def from_axes(cls, a: Reference, b: Reference, *, name: str = "") -> Reference2D:
        """Two planar references side by side: ``a`` about axis a, ``b`` about axis b (same rate
        and length); the segments are ``a``'s."""
        if a.rate != b.rate or a.n != b.n:
            raise ValueError(
                f"the axes' references must share rate and length, got {a.rate} Hz x {a.n} and "
                f"{b.rate} Hz x {b.n}"
            )
        return cls(
            a.rate,
            np.stack([a.r1, b.r1], axis=1),
            np.stack([a.r2, b.r2], axis=1),
            np.stack([a.r3, b.r3], axis=1),
            a.segments,
            commanded=np.stack([cast(np.ndarray, a.commanded), cast(np.ndarray, b.commanded)], 1),
            name=name,
        )

    def axis(self, i: int) -> Reference:
        """The planar reference of one axis (0: a, 1: b), with this reference's segments."""
        if i not in (0, 1):
            raise ValueError(f"axis must be 0 (a) or 1 (b), got {i!r}")
        return Reference(
            self.rate,
            self.r1[:, i],
            self.r2[:, i],
            self.r3[:, i],
            self.segments,
            commanded=cast(np.ndarray, self.commanded)[:, i],
        )

    def rmse(
        self,
        x1: np.ndarray,
        segment: str | None = None,
        *,
        commanded: bool = True,
        axis: int | None = None,
    ) -> float:
        """RMSE (rad) of x1 (n, 2) against the commanded reference (``commanded=False``: the
        smoothed r1) over the whole reference or all segments of one name. ``axis`` None: the
        tip-angle distance sqrt(mean |x1 - r|^2) (|.| the 2-norm); 0 or 1: that axis alone."""
        return rms_error(self._errors(x1, segment, commanded), axis)


def lift_reference(reference: Reference, plane: float = 0.0, *, name: str = "") -> Reference2D:
    """A planar reference along the fixed bending plane at angle ``plane`` (rad) from axis a:
    r_k (cos phi, sin phi) for r1, r2, r3 and the command. At phi = 0 axis a carries the planar
    reference bit for bit (cos 0 = 1, sin 0 = 0 exactly) and axis b zero."""
    u = _direction("plane", plane)
    return Reference2D(
        reference.rate,
        np.outer(reference.r1, u),
        np.outer(reference.r2, u),
        np.outer(reference.r3, u),
        reference.segments,
        commanded=np.outer(cast(np.ndarray, reference.commanded), u),
        name=name,
    )


def ellipse_reference(
    semi_a: float,
    semi_b: float,
    frequency: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    tilt: float = 0.0,
    center: tuple[float, float] = (0.0, 0.0),
    phase: float = 0.0,
    fade_in: float = DEFAULT_BLEND,
    fade_out: float = 0.0,
    name: str = "ellipse",
) -> Reference2D:
    """r1 = c + w(t) Rot(tilt) (A cos(psi), B sin(psi)), psi = 2 pi f t + phase, exact r2, r3.

    A = ``semi_a``, B = ``semi_b`` (rad; a negative B runs the ellipse clockwise, from a towards
    -b), c = ``center``; w is the planar sines' quintic envelope b(t / fade_in) b((T - t) /
    fade_out) (a zero fade: none), so the ellipse grows from rest at c (r1 = c, r2 = r3 = 0 at
    t = 0) over ``fade_in`` s. The command is the un-faded ellipse (as the planar sines': the fade
    is the controller's): at t = 0 it jumps from c to the ellipse like a raw step.
    """
    rate = _positive("rate", rate)
    frequency = _below_nyquist("frequency", frequency, rate)
    semi_a, semi_b = _finite("semi_a", semi_a), _finite("semi_b", semi_b)
    if semi_a == 0.0 and semi_b == 0.0:
        raise ValueError("semi_a and semi_b must not both be 0 rad (an ellipse of one point)")
    rot = _rotation(_finite("tilt", tilt))
    phase = _finite("phase", phase)
    c = _point("center", center)
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    w0 = 2.0 * math.pi * frequency
    cs, sn = np.cos(w0 * t + phase), np.sin(w0 * t + phase)
    # the curve in its own axes, then turned by the tilt: x, x', x'' (n, 2)
    x = np.stack([semi_a * cs, semi_b * sn], axis=1) @ rot.T
    dx = np.stack([-semi_a * w0 * sn, semi_b * w0 * cs], axis=1) @ rot.T
    ddx = -(w0**2) * x
    w, dw, ddw = _envelope(
        t, _nonnegative("fade_in", fade_in), _nonnegative("fade_out", fade_out), n / rate
    )
    r1, r2, r3 = _modulate((x, dx, ddx), (w[:, None], dw[:, None], ddw[:, None]))
    return Reference2D(rate, c + r1, r2, r3, (Segment(name, 0, n),), commanded=c + x, name=name)


def circle_reference(
    radius: float,
    frequency: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    center: tuple[float, float] = (0.0, 0.0),
    phase: float = 0.0,
    clockwise: bool = False,
    fade_in: float = DEFAULT_BLEND,
    fade_out: float = 0.0,
    name: str = "circle",
) -> Reference2D:
    """The tip-angle circle theta_a = R w cos(psi), theta_b = R w sin(psi) (``clockwise``: -R w
    sin), psi = 2 pi f t + phase, about ``center``: the bending angle |theta| = R w, the bending
    plane turning at f. Faded in from rest over ``fade_in`` s by the planar sines' quintic
    envelope w (``ellipse_reference`` with A = B = R); the command is the un-faded circle."""
    radius = _positive("radius", radius)
    return ellipse_reference(
        radius,
        -radius if clockwise else radius,
        frequency,
        duration=duration,
        rate=rate,
        center=center,
        phase=phase,
        fade_in=fade_in,
        fade_out=fade_out,
        name=name,
    )


def figure_eight_reference(
    amplitude_a: float,
    amplitude_b: float,
    frequency: float,
    *,
    duration: float,
    rate: float = DEFAULT_RATE,
    tilt: float = 0.0,
    fade_in: float = DEFAULT_BLEND,
    fade_out: float = 0.0,
    name: str = "figure_eight",
) -> Reference2D:
    """The 1:2 Lissajous figure eight r1 = w(t) Rot(tilt) (A sin(psi), B sin(2 psi)), psi =
    2 pi f t, exact r2, r3: f along the (tilted) a axis, 2 f across it (2 f < rate / 2). It
    starts at the origin, as does its command (the un-faded curve), so the fade-in (the planar
    sines' quintic envelope) only smooths the start's rate."""
    rate = _positive("rate", rate)
    frequency = _below_nyquist("frequency", frequency, rate)
    _below_nyquist("2 x frequency (axis b of the figure eight)", 2.0 * frequency, rate)
    amplitude_a = _finite("amplitude_a", amplitude_a)
    amplitude_b = _finite("amplitude_b", amplitude_b)
    rot = _rotation(_finite("tilt", tilt))
    n = _samples(duration, rate)
    t = np.arange(n) / rate
    w0 = 2.0 * math.pi * frequency
    s1, c1 = np.sin(w0 * t), np.cos(w0 * t)
    s2, c2 = np.sin(2.0 * w0 * t), np.cos(2.0 * w0 * t)
    a, b = amplitude_a, amplitude_b
    x = np.stack([a * s1, b * s2], axis=1) @ rot.T
    dx = np.stack([a * w0 * c1, 2.0 * b * w0 * c2], axis=1) @ rot.T
    ddx = np.stack([-a * w0**2 * s1, -4.0 * b * w0**2 * s2], axis=1) @ rot.T
    w, dw, ddw = _envelope(
        t, _nonnegative("fade_in", fade_in), _nonnegative("fade_out", fade_out), n / rate
    )
    r1, r2, r3 = _modulate((x, dx, ddx), (w[:, None], dw[:, None], ddw[:, None]))
    return Reference2D(rate, r1, r2, r3, (Segment(name, 0, n),), commanded=x, name=name)


def rotating_steps_reference(
    levels: Sequence[float],
    planes: Sequence[float],
    *,
    dwell: float | Sequence[float],
    rate: float = DEFAULT_RATE,
    blend: float = DEFAULT_BLEND,
    initial: tuple[float, float] = (0.0, 0.0),
    name: str = "step",
) -> Reference2D:
    """Set points p_i = levels[i] (cos planes[i], sin planes[i]) (bending angle ``levels[i]`` rad
    in the plane at ``planes[i]`` rad from axis a), held ``dwell`` s each, joined by the planar
    steps' quintic blend: r1 = p_{i-1} + (p_i - p_{i-1}) b((t - t_i) / blend), a straight line in
    tip-angle space. Each axis is ``step_reference`` of its components, the command the raw
    steps."""
    levels = [float(v) for v in levels]
    if not levels or not all(math.isfinite(v) for v in levels):
        raise ValueError(f"levels must be a non-empty sequence of finite angles, got {levels!r}")
    if np.ndim(planes) != 1 or len(planes) != len(levels):
        raise ValueError(
            f"planes must give one plane angle (rad) per level ({len(levels)}), got {planes!r}"
        )
    dirs = [_direction(f"planes[{i}]", p) for i, p in enumerate(planes)]
    start = _point("initial", initial).tolist()
    axes = [
        step_reference(
            [lv * d[i] for lv, d in zip(levels, dirs, strict=True)],
            dwell=dwell,
            rate=rate,
            blend=blend,
            initial=start[i],
            name=name,
        )
        for i in (0, 1)
    ]
    return Reference2D.from_axes(axes[0], axes[1], name=name)


def concatenate_2d(*refs: Reference2D) -> Reference2D:
    """``concatenate`` for 2-D references: end to end (same rate), segments shifted, equal names
    merged if adjacent; the name is the first's."""
    if not refs:
        raise ValueError("concatenate_2d needs at least one reference")
    joined = [concatenate(*(r.axis(i) for r in refs)) for i in (0, 1)]
    return Reference2D.from_axes(joined[0], joined[1], name=refs[0].name)
