"""The restorative moment hat R(x1) of paper eq. 2, and its least-squares fit.

    hat R(x1) = a5 x1^5 + ... + a1 x1 + c   for x1 <= 0,
    hat R(x1) = b5 x1^5 + ... + b1 x1 + c   for x1 > 0,

two 5th-order polynomials (N m/rad^k) with one shared constant c (N m), so that hat R is
continuous at 0. Its value, slope and fit live here and nowhere else.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from srm.sysid.signals import IdentificationError, as_record

ORDER = 5  # paper eq. 2


def _horner(coeffs: Sequence[float], x: Any) -> Any:
    """coeffs[0] x^(n-1) + ... + coeffs[-1] by Horner's rule, for a float or an array x.

    The same multiply-add loop as np.polyval, so it gives bitwise the polyval doubles.
    """
    r = 0.0
    for v in coeffs:
        r = r * x + v
    return r


@dataclass(frozen=True)
class RestorativeMap:
    """hat R(x1): two 5th-order polynomials with one shared constant c (paper eq. 2)."""

    a: tuple[float, ...]  # a1..a5, N m/rad^k, branch x1 <= 0
    b: tuple[float, ...]  # b1..b5, N m/rad^k, branch x1 > 0
    c: float  # N m

    def __post_init__(self) -> None:
        if len(self.a) != ORDER or len(self.b) != ORDER:
            raise ValueError(
                f"expected 5 coefficients per branch, got {len(self.a)} and {len(self.b)}"
            )
        # A NaN or inf coefficient makes every model-based torque non-finite: every closed-loop
        # run then diverges, and comparisons of their RMSEs mean nothing. Refused here, where both
        # the fit and identification.json's loader build the map.
        for name, coeffs in (("a", self.a), ("b", self.b), ("c", (self.c,))):
            for k, v in enumerate(coeffs, start=1):
                if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                    label = "c" if name == "c" else f"{name}[{k - 1}] ({name}{k})"
                    raise ValueError(
                        f"restorative map (hat R, eq. 2) coefficient {label} = {v!r} is not "
                        "allowed: it must be a finite number (N m/rad^k), in (-inf, inf)"
                    )

    def _horner_coeffs(self, negative: bool) -> tuple[float, ...]:
        """(a5, ..., a1, c) or (b5, ..., b1, c): highest power first."""
        return (*(self.a if negative else self.b)[::-1], self.c)

    def __call__(self, x1: np.ndarray | float) -> np.ndarray:
        """Eq. 2 (N m) at x1 (rad), vectorised."""
        x1 = np.asarray(x1, dtype=float)
        neg = _horner(self._horner_coeffs(True), x1)
        pos = _horner(self._horner_coeffs(False), x1)
        return np.where(x1 <= 0.0, neg, pos)[()]  # a float64 for a scalar x1, as polyval's

    def at(self, x1: float) -> float:
        """Eq. 2 (N m) at one x1 (rad), in plain Python floats (the controller's hot path)."""
        return float(_horner(self._horner_coeffs(x1 <= 0.0), float(x1)))

    def slope(self, x1: float) -> float:
        """d hat R / d x1 (N m/rad) at ``x1``: the static stiffness there."""
        coef = self.a if x1 <= 0 else self.b
        return float(sum(k * c * x1 ** (k - 1) for k, c in enumerate(coef, start=1)))

    @classmethod
    def fit(cls, x1: np.ndarray, tau: np.ndarray) -> RestorativeFit:
        """Eq. 2 by linear least squares: tau (N m) = hat R(x1 (rad)), a shared c at x1 = 0.

        Needs at least ORDER + 1 points on each side of x1 = 0 (x1 <= 0 and x1 > 0).
        """
        x1 = as_record("x1", x1, min_len=1)
        tau = as_record("tau", tau, min_len=1)
        if x1.size != tau.size:
            raise IdentificationError(
                f"x1 and tau must have equal lengths, got {x1.size}, {tau.size}"
            )
        n_neg = int(np.count_nonzero(x1 <= 0))
        n_pos = x1.size - n_neg
        if min(n_neg, n_pos) < ORDER + 1:
            raise IdentificationError(
                f"eq. 2 needs at least {ORDER + 1} points with x1 <= 0 and {ORDER + 1} with "
                f"x1 > 0, got {n_neg} and {n_pos} (x1 in [{x1.min():.3g}, {x1.max():.3g}] rad)"
            )
        a_mat = _design(x1)
        scale = np.max(np.abs(a_mat), axis=0)  # column scaling for conditioning
        coef, *_ = np.linalg.lstsq(a_mat / scale, tau, rcond=None)
        coef = coef / scale
        res = tau - a_mat @ coef
        tot = tau - tau.mean()
        r2 = 1.0 - float(res @ res) / float(tot @ tot) if tot @ tot > 0 else 0.0
        rmap = cls(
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
