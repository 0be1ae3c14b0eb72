"""hat M(x1) and its slope: the constant-curvature (CC) inertia of a uniform rod (paper II.B).

The paper takes hat M and hat C from the CC model of its ref. [4], not from an experiment: a
uniform rod of the nominal geometry and mass bent to the tip angle x1. hat C x2 is then the
centrifugal moment dM/dx1 x2^2 / 2 (``srm.sysid.plant.PlantModel.C``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from srm.twin.params import SRMParams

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
        # hat M must be a finite positive inertia, or eq. 6 divides by nothing and every model
        # torque is non-finite; a finite input can still overflow L^3 (checked on the table).
        units = {"mass_per_length": "kg/m", "length": "m", "rotary_per_length": "kg m"}
        for name, unit in units.items():
            v = getattr(self, name)
            positive = name != "rotary_per_length"
            ok = (
                not isinstance(v, bool)
                and isinstance(v, numbers.Real)
                and math.isfinite(v)
                and (cast(float, v) > 0 if positive else cast(float, v) >= 0)
            )
            if not ok:
                allowed = "(0, inf)" if positive else "[0, inf)"
                raise ValueError(
                    f"RodInertia.{name} = {v!r} is out of range: allowed a finite number in "
                    f"{allowed} {unit}"
                )
        grid = np.linspace(-_TABLE_RANGE, _TABLE_RANGE, _TABLE_POINTS)
        values = cc_inertia(
            grid,
            mass_per_length=self.mass_per_length,
            length=self.length,
            rotary_per_length=self.rotary_per_length,
        )
        if not np.all(np.isfinite(values)) or not np.all(values > 0):
            raise ValueError(
                f"RodInertia: hat M(x1) = mu L^3 (...) is not a finite positive inertia for "
                f"mass_per_length = {self.mass_per_length!r} kg/m, length = {self.length!r} m, "
                f"rotary_per_length = {self.rotary_per_length!r} kg m (allowed: finite, > 0)"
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


def nominal_inertia(params: SRMParams) -> RodInertia:
    """hat M from the CC model of a uniform rod of the nominal geometry and mass (paper II.B)."""
    return RodInertia(
        mass_per_length=params.mass_per_length,
        length=params.geometry.length,
        rotary_per_length=params.material.density * params.second_moment,
    )
