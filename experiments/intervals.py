"""What a number in an evaluation table means: means with 95% intervals over seeds; paired tests.

Every seed reruns the whole pipeline (excitation data, network initialisation, sensor noise), so
seeds are independent replicates, and two schemes run with the same seed share its identification,
data and noise: their difference is paired. Intervals are Student t intervals, mean +- t(0.975,
n - 1) s / sqrt(n) (at n = 5, t = 2.776): with a handful of seeds a normal interval would be too
narrow, and a rank test cannot reach 5% at all (Wilcoxon's smallest two-sided p at n = 5 is 0.0625).

A comparison is judged on the paired differences d_s = a_s - factor b_s ("a < factor b"):
- "reproduced": the interval of the mean d lies below zero (the paper's direction);
- "contradicted": it lies above zero (the opposite direction, as surely as "reproduced" would be);
- "not resolved": it contains zero;
- "failed": a value is not finite (a diverged run, a cell not measured) or there are < 2 seeds.
A failed value is never dropped to rescue a comparison: one non-finite seed fails it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

LEVEL = 0.95  # two-sided confidence of every interval
REPRODUCED, CONTRADICTED, NOT_RESOLVED, FAILED = (
    "reproduced",
    "contradicted",
    "not resolved",
    "failed",
)


def t_quantile(n: int, level: float = LEVEL) -> float:
    """Student t quantile t((1 + level) / 2, n - 1) for an interval over n samples."""
    if n < 2:
        raise ValueError(f"an interval needs n >= 2 samples, got {n}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    from scipy.stats import t

    return float(t.ppf(0.5 + level / 2.0, n - 1))


@dataclass(frozen=True)
class Interval:
    """Mean and two-sided t interval of n values; NaNs (``finite`` False) when it is not defined."""

    mean: float
    lo: float
    hi: float
    n: int  # values given
    finite: bool  # every value finite and n >= 2

    def to_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "mean": num(self.mean),
            "lo": num(self.lo),
            "hi": num(self.hi),
            "n": self.n,
            "finite": self.finite,
        }

    def text(self, fmt: str = ".4f") -> str:
        """The mean and interval as "m [lo, hi]", or why there is none."""
        return interval_text(self.to_dict(), fmt)


def interval_text(d: Mapping[str, Any], fmt: str = ".4f") -> str:
    """``Interval.to_dict()`` as "m [lo, hi]", or why there is no interval."""
    if d["finite"]:
        return f"{d['mean']:{fmt}} [{d['lo']:{fmt}}, {d['hi']:{fmt}}]"
    return "n < 2" if d["n"] < 2 else "failed"


def _values(values: Iterable[float | None]) -> np.ndarray:
    return np.array([math.nan if v is None else float(v) for v in values], dtype=float)


def mean_interval(values: Iterable[float | None], level: float = LEVEL) -> Interval:
    """The mean and ``level`` t interval of ``values`` (None counts as not finite)."""
    v = _values(values)
    n = v.size
    if n < 2 or not np.all(np.isfinite(v)):
        mean = float(np.mean(v)) if n and np.all(np.isfinite(v)) else math.nan
        return Interval(mean, math.nan, math.nan, n, False)
    mean = float(np.mean(v))
    half = t_quantile(n, level) * float(np.std(v, ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n, True)


@dataclass(frozen=True)
class Comparison:
    """A paired comparison "a < factor b" over seeds: the interval of d = a - factor b."""

    difference: Interval
    status: str  # REPRODUCED, CONTRADICTED, NOT_RESOLVED or FAILED
    test: str

    def to_dict(self) -> dict[str, Any]:
        return {"difference": self.difference.to_dict(), "status": self.status, "test": self.test}


def paired_less(
    a: Sequence[float | None], b: Sequence[float | None], *, factor: float = 1.0
) -> Comparison:
    """Judge "a < factor b" on seed-paired values (a[s] and b[s] from the same seed)."""
    av, bv = _values(a), _values(b)
    if av.shape != bv.shape:
        raise ValueError(f"paired values need one per seed on both sides, got {av.size}, {bv.size}")
    d = mean_interval((av - factor * bv).tolist())
    test = f"paired t interval ({LEVEL:.0%}, n = {av.size}) of a - {factor:g} b"
    if not d.finite:
        status = FAILED
    elif d.hi < 0:
        status = REPRODUCED
    elif d.lo > 0:
        status = CONTRADICTED
    else:
        status = NOT_RESOLVED
    return Comparison(d, status, test)


def combine(statuses: Sequence[str]) -> str:
    """A finding made of several comparisons: failed if any failed; reproduced only if all are;
    contradicted if any is; else not resolved."""
    if not statuses:
        raise ValueError("a finding needs at least one comparison")
    if FAILED in statuses:
        return FAILED
    if all(s == REPRODUCED for s in statuses):
        return REPRODUCED
    if CONTRADICTED in statuses:
        return CONTRADICTED
    return NOT_RESOLVED
