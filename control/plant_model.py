"""The identified 1-DoF plant model (hat M, hat C, hat D, hat R) that controllers and eq. 5 use."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from srm.twin.atomic import atomic_write_text

_QUAD_POINTS = 257  # Simpson nodes along the arc for the CC inertia integral
_TABLE_POINTS = 721  # tabulation of M(x1) over the operating range
_TABLE_RANGE = math.pi  # rad; |x1| beyond this is outside any physical bending of one segment


def _simpson(y: np.ndarray, dx: float, axis: int = -1) -> np.ndarray:
    y = np.moveaxis(y, axis, -1)
    return (
        dx
        / 3.0
        * (y[..., 0] + y[..., -1] + 4 * y[..., 1:-1:2].sum(-1) + 2 * y[..., 2:-1:2].sum(-1))
    )


def cc_inertia(
    x1: np.ndarray, *, mass_per_length: float, length: float, rotary_per_length: float = 0.0
) -> np.ndarray:
    """M(x1) (kg m^2) of a uniform rod bent to constant curvature with tip angle x1 (paper II.B).

    The arc point at s = a L is p(a) = L int_0^a (cos x1 b, sin x1 b) db, so
    dp/dx1 = L int_0^a b (-sin x1 b, cos x1 b) db (no singularity at x1 = 0), and
    M(x1) = mu L^3 int_0^1 |dp/dx1|^2 / L^2 da + rho I L / 3 (the sections' rotary inertia, their
    rotation being x1 a). M(0) = mu L^3 / 20 + rho I L / 3.
    """
    x1 = np.asarray(x1, dtype=float)
    a = np.linspace(0.0, 1.0, _QUAD_POINTS)
    da = a[1] - a[0]
    th = x1[..., None] * a  # (..., na)
    gx = -a * np.sin(th)
    gy = a * np.cos(th)
    # Cumulative trapezoid for the inner integral; the grid is fine enough for 1e-6 relative.
    ix = np.concatenate(
        [np.zeros((*th.shape[:-1], 1)), np.cumsum(0.5 * (gx[..., 1:] + gx[..., :-1]) * da, -1)], -1
    )
    iy = np.concatenate(
        [np.zeros((*th.shape[:-1], 1)), np.cumsum(0.5 * (gy[..., 1:] + gy[..., :-1]) * da, -1)], -1
    )
    m = mass_per_length * length**3 * _simpson(ix**2 + iy**2, da)
    return m + rotary_per_length * length / 3.0


@dataclass(frozen=True)
class RodInertia:
    """CC inertia of a uniform rod of nominal geometry and mass (the paper's ref. [4] route)."""

    mass_per_length: float  # kg/m
    length: float  # m
    rotary_per_length: float = 0.0  # kg m; density x section second moment
    _table: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("mass_per_length", "length"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RodInertia.{name} must be > 0, got {getattr(self, name)}")
        grid = np.linspace(-_TABLE_RANGE, _TABLE_RANGE, _TABLE_POINTS)
        values = cc_inertia(
            grid,
            mass_per_length=self.mass_per_length,
            length=self.length,
            rotary_per_length=self.rotary_per_length,
        )
        object.__setattr__(self, "_table", (grid, values))

    def M(self, x1: np.ndarray | float) -> np.ndarray:
        """hat M(x1) (kg m^2), tabulated and interpolated (it is smooth and even in x1)."""
        grid, values = self._table
        return np.interp(x1, grid, values)

    def dM(self, x1: np.ndarray | float) -> np.ndarray:
        """d hat M / d x1 (kg m^2/rad)."""
        grid, values = self._table
        return np.interp(x1, grid, np.gradient(values, grid))


@dataclass(frozen=True)
class RestorativeMap:
    """hat R(x1): two 5th-order polynomials with one shared constant c (paper eq. 2)."""

    a: tuple[float, ...]  # a1..a5, N m/rad^k, branch x1 <= 0
    b: tuple[float, ...]  # b1..b5, N m/rad^k, branch x1 > 0
    c: float  # N m

    def __post_init__(self) -> None:
        if len(self.a) != 5 or len(self.b) != 5:
            raise ValueError(
                f"expected 5 coefficients per branch, got {len(self.a)} and {len(self.b)}"
            )

    def __call__(self, x1: np.ndarray | float) -> np.ndarray:
        """Eq. 2: a5 x^5 + ... + a1 x + c for x1 <= 0, b5 x^5 + ... + b1 x + c for x1 > 0."""
        x1 = np.asarray(x1, dtype=float)
        neg = np.polyval([*self.a[::-1], 0.0], x1)
        pos = np.polyval([*self.b[::-1], 0.0], x1)
        return np.where(x1 <= 0.0, neg, pos) + self.c


@dataclass(frozen=True)
class PlantModel:
    """The identified 1-DoF model of paper eq. 1b: hat M, hat C, hat D, hat R."""

    inertia: RodInertia
    damping: float  # hat D, N m s/rad
    restorative: RestorativeMap

    def M(self, x1: np.ndarray | float) -> np.ndarray:
        return self.inertia.M(x1)

    def C(self, x1: np.ndarray | float, x2: np.ndarray | float) -> np.ndarray:
        """hat C(x1, x2) (N m s/rad) with C x2 the centrifugal moment: C = dM/dx1 x2 / 2."""
        return 0.5 * self.inertia.dM(x1) * np.asarray(x2, dtype=float)

    @property
    def D(self) -> float:
        return self.damping

    def R(self, x1: np.ndarray | float) -> np.ndarray:
        return self.restorative(x1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "inertia": {
                "mass_per_length": self.inertia.mass_per_length,
                "length": self.inertia.length,
                "rotary_per_length": self.inertia.rotary_per_length,
            },
            "damping": self.damping,
            "restorative": {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in asdict(self.restorative).items()
            },
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantModel:
        try:
            inertia = RodInertia(**data["inertia"])
            r = data["restorative"]
            restorative = RestorativeMap(a=tuple(r["a"]), b=tuple(r["b"]), c=float(r["c"]))
            damping = float(data["damping"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a plant model: missing or malformed entry {exc}") from None
        if not damping > 0:
            raise ValueError(f"plant model damping must be > 0, got {damping}")
        return cls(inertia=inertia, damping=damping, restorative=restorative)

    def save(self, path: str | Path) -> None:
        atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> PlantModel:
        """Load a plant model JSON, or the ``plant`` entry of an identification.json."""
        data = json.loads(Path(path).read_text())
        return cls.from_dict(data.get("plant", data))
