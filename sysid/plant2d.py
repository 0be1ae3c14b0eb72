"""The identified 2-DoF plant of the twin bending in any plane (eq. 1b about two axes), and
``identify_2d``.

The 2-DoF twin (``srm.twin.twin.Twin2D``) takes the command (A_a, A_b) (bar) about the hinge axes
a (the planar axis, in the plane of gravity) and b (horizontal bending), and its EM sensor reads
x1 = (theta_a, theta_b) (rad). ``identify_2d`` runs paper II.C on it as a black box, the planar
protocols unchanged, each along one command direction u (``AxisView``: the 2-DoF box seen as the
planar one, command c -> c u, reading u . x1):

- the quasi-static staircase (``srm.sysid.staircase.static_sweep``, paper II.C.2 / Fig. 2) about
  axis a (u = (1, 0)), about axis b (u = (0, 1)) and along the diagonal (u = (1, 1) / sqrt 2);
  eq. 2 (``RestorativeMap``) is fitted per axis to the first two, tau_i = hat R_i(theta_i);
- the free decay (``srm.sysid.damping.identify_damping``, paper II.C.1) per axis, knocked by
  (A, 0) and (0, A): hat D_a, hat D_b by the planar conversion 2 sigma hat K_i / omega_n^2;
- hat M from the constant-curvature (CC) rod of the nominal geometry and mass (paper II.B,
  ``srm.sysid.inertia``), here in the bending plane (``RodInertia2D``);
- the cross-coupling (``Coupling2D``): the settled reading of the other axis under each axis'
  staircase, and the diagonal run against the two per-axis maps' prediction.

The identified model is eq. 1b about both axes, its static and dissipative parts per axis,

    hat M(x1) x2' + hat D x2 + hat R(x1) + z = tau   (the centrifugal hat C x2 not yet identified),
    hat R(x1) = (hat R_a(theta_a), hat R_b(theta_b)),   hat D = diag(hat D_a, hat D_b),
    tau = gamma o (A_a, A_b),

and the coupling is measured and reported, and would be modelled only if significant
(``Coupling2D.significant``: above the noise and large against the hysteresis that the per-axis
eq. 2 misses anyway). It is not, on the twin: without gravity it is the hinge pairs'
universal-joint geometry and the isotropic element's norm coupling, 0.13 x the hysteresis; with
gravity the sag moves under a b staircase, by up to 0.14 rad, mostly through the hysteretic
element, which no static map captures (``Coupling2D`` gives the numbers and what was tried).

The twin's own reduced model (``srm.twin.reduction.Reduction2D``) is sampled afterwards into
``Identification2D.truth``, for scoring only: it never feeds an estimate.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np
from srm.sysid.damping import DAMPING_METHODS, DampingResult, identify_damping
from srm.sysid.decay import DecayConfig
from srm.sysid.inertia import RodInertia, nominal_inertia
from srm.sysid.plant import check_positive, diverged_as_error, rod_from_dict
from srm.sysid.signals import IdentificationError
from srm.sysid.staircase import QUICK_STEP, SweepConfig, SweepResult, fit_loop, static_sweep
from srm.sysid.static_map import RestorativeFit, RestorativeMap
from srm.twin.params import SRMParams
from srm.twin.sensors import Measurement

AXES = ("a", "b")  # the hinge axes a = -y (in the plane of gravity) and b = -z
RUNS = ("a", "b", "diagonal")  # the staircases of identify_2d
_DIAG = math.sqrt(0.5)
DIRECTIONS: dict[str, tuple[float, float]] = {
    "a": (1.0, 0.0),
    "b": (0.0, 1.0),
    "diagonal": (_DIAG, _DIAG),
}
# The seed of each experiment, as an offset to identify_2d's seed. Axis a takes the planar
# identification's (the staircase ``seed``, the decay ``seed + 1``): with A_b = 0 the 2-DoF twin
# is the planar one, noise draws included.
SEED_OFFSETS = {"a": 0, "decay_a": 1, "b": 2, "decay_b": 3, "diagonal": 4}
# A coupling is significant (``Coupling2D.significant``) when it is resolved, above COUPLING_FACTOR
# x the noise of a settled point, and when, added in quadrature to the hysteresis that the
# per-axis eq. 2 leaves out anyway, it would raise the static model's RMS error by more than
# COUPLING_GAIN (5%): above sqrt((1 + 0.05)^2 - 1) = 0.32 x the hysteresis.
COUPLING_FACTOR = 3.0
COUPLING_GAIN = 0.05


# ---------------------------------------------------------------------------------------------
# The black box about two axes, seen along one direction
# ---------------------------------------------------------------------------------------------


class _Measurement2D(Protocol):
    @property
    def t(self) -> float: ...

    @property
    def x1(self) -> np.ndarray: ...


class BlackBox2D(Protocol):
    """What identification may use of the 2-DoF twin: the command (A_a, A_b) (bar) in, the
    measured tip angles (theta_a, theta_b) (rad) out, and the actuators' gain per axis."""

    gamma: np.ndarray  # (2,) N m/bar

    def reset(self) -> _Measurement2D: ...

    def step(self, command: np.ndarray) -> _Measurement2D: ...


def default_twin_2d(params: SRMParams, seed: int, *, approximate_2d: bool = True) -> BlackBox2D:
    """A fresh ``Twin2D`` of ``params``; ``approximate_2d`` as ``Twin2D``'s (the lab's default
    parameters need it: their planar Bouc-Wen has n != 2 and asymmetry)."""
    from srm.twin.twin import Twin2D  # the twin is only needed when an experiment runs

    return cast(BlackBox2D, Twin2D(params, seed=seed, approximate_2d=approximate_2d))


def _direction(direction: Any) -> np.ndarray:
    u = np.asarray(direction, dtype=float)
    if u.shape != (2,) or not np.all(np.isfinite(u)) or abs(math.hypot(*u) - 1.0) > 1e-12:
        raise ValueError(
            f"direction = {direction!r} is not allowed: expected a unit 2-vector (u_a, u_b), "
            "|u| = 1, finite"
        )
    return u


class AxisView:
    """The 2-DoF black box along the unit command direction u: a planar ``BlackBox``.

    ``step(c)`` holds the command c u (bar) for one period and returns the reading u . x1 (rad);
    about an axis (u = (1, 0) or (0, 1)) the command is exactly (c, 0) or (0, c) and the reading
    exactly that axis' x1, so about a the view is the planar twin's box, bit for bit. ``gamma``
    (N m/bar) is the moment along u per bar, u . (gamma o u). Every reading since the last reset
    is logged, both axes (``log``, (n, 2) rad): the staircase's settled windows are read off it.
    """

    def __init__(self, twin: BlackBox2D, direction: Any) -> None:
        self.twin = twin
        self.direction = _direction(direction)
        u = self.direction
        self.across = np.array([-u[1], u[0]])  # u turned by +90 degrees
        axis = [i for i in range(2) if u[i] == 1.0 and u[1 - i] == 0.0]
        self.axis: int | None = axis[0] if axis else None
        g = np.asarray(twin.gamma, dtype=float)
        self.gamma = float(g[self.axis]) if self.axis is not None else float(u @ (g * u))
        self._log: list[np.ndarray] = []

    def along(self, x1: np.ndarray) -> np.ndarray:
        """u . x1 (rad), (..., 2) -> (...): about an axis, that axis' component exactly."""
        x = np.asarray(x1, dtype=float)
        if self.axis is not None:
            return x[..., self.axis]
        return x[..., 0] * self.direction[0] + x[..., 1] * self.direction[1]

    def command(self, c: float) -> np.ndarray:
        """The 2-DoF command of the view's command c (bar): c u, exact zeros off an axis."""
        out = np.zeros(2)
        if self.axis is not None:
            out[self.axis] = c
        else:
            out[:] = c * self.direction
        return out

    @property
    def log(self) -> np.ndarray:
        return np.array(self._log, dtype=float).reshape(-1, 2)

    def reset(self) -> Measurement:
        self._log.clear()
        m = self.twin.reset()
        return Measurement(float(m.t), float(self.along(m.x1)), 0.0)

    def step(self, command: float) -> Measurement:
        m = self.twin.step(self.command(float(command)))
        x1 = np.array(m.x1, dtype=float)
        self._log.append(x1)
        x2 = getattr(m, "x2", None)
        rate = float(self.along(np.asarray(x2, dtype=float))) if x2 is not None else 0.0
        return Measurement(float(m.t), float(self.along(x1)), rate)


# ---------------------------------------------------------------------------------------------
# The CC inertia in the bending plane
# ---------------------------------------------------------------------------------------------

_QUAD_POINTS = 257  # Simpson nodes along the arc
_TABLE_POINTS = 361  # tabulation of M_perp over [0, pi]
_TABLE_RANGE = math.pi  # rad, as srm.sysid.inertia's table


def perpendicular_inertia(theta: np.ndarray, rod: RodInertia) -> np.ndarray:
    """M_perp(theta) (kg m^2): the CC rod's inertia for a turn of its bending plane, per rad^2 of
    tip angle across the plane (x1 = theta n, a turn dpsi of the plane moves x1 by theta dpsi).

    The arc bent by theta in the plane psi turns about the base axis x^ as psi changes: its point
    at s = a L lies r(a) = L (1 - cos theta a) / theta off the axis, and its section turns at
    psi' (x^ - t(a)), t the tangent, of which (cos theta a - 1) about the section's own axis (the
    polar moment 2 rho I of the isotropic section) and sin theta a across it (rho I). So

        M_perp = [mu L int_0^1 r^2 da + rho I L int_0^1 (2 (1 - cos theta a)^2 + sin^2 theta a) da]
                 / theta^2,

    with M_perp(0) = mu L^3 / 20 + rho I L / 3 = M(0): the CC inertia is isotropic at straight.
    """
    th = np.abs(np.asarray(theta, dtype=float))[..., None]
    a = np.linspace(0.0, 1.0, _QUAD_POINTS)
    x = th * a
    # (1 - cos x) / theta = theta a^2 / 2 sinc^2(x / 2) and sin x / theta = a sinc(x): no 0 / 0.
    half = np.sinc(x / (2.0 * math.pi)) ** 2
    r_over = 0.5 * a**2 * half  # r / (L theta)
    one_minus = 0.5 * th * a**2 * half  # (1 - cos x) / theta
    sin_over = a * np.sinc(x / math.pi)  # sin x / theta
    mu, length, rot = rod.mass_per_length, rod.length, rod.rotary_per_length
    integrand = mu * length**3 * r_over**2 + rot * length * (2.0 * one_minus**2 + sin_over**2)
    da = a[1] - a[0]
    simpson = (
        da
        / 3.0
        * (
            integrand[..., 0]
            + integrand[..., -1]
            + 4.0 * integrand[..., 1:-1:2].sum(-1)
            + 2.0 * integrand[..., 2:-1:2].sum(-1)
        )
    )
    return simpson


@dataclass(frozen=True)
class RodInertia2D:
    """hat M(x1) (2, 2) of the CC rod bending in any plane: ``RodInertia`` (the planar CC rod,
    paper II.B) along the bending plane, ``perpendicular_inertia`` across it,

        hat M(x1) = M(theta) n n^T + M_perp(theta) (I - n n^T),   x1 = theta n, |n| = 1,

    (x1 the tip's rotation vector, which the EM sensor reads: the swing of a CC arc in one plane
    is one rotation about that plane's normal). hat M(0) = M(0) I. Along an axis (theta_b = 0)
    hat M is diag(M(theta_a), M_perp(theta_a)): the planar hat M on axis a.
    """

    rod: RodInertia
    _table: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.rod, RodInertia):
            raise ValueError(f"RodInertia2D.rod = {self.rod!r}: expected a RodInertia")
        grid = np.linspace(0.0, _TABLE_RANGE, _TABLE_POINTS)
        object.__setattr__(self, "_table", (grid, perpendicular_inertia(grid, self.rod)))

    def perpendicular(self, theta: np.ndarray | float) -> np.ndarray:
        """M_perp(|theta|) (kg m^2), tabulated and interpolated (smooth and even in theta)."""
        grid, values = self._table
        return np.interp(np.abs(np.asarray(theta, dtype=float)), grid, values)

    def M(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """hat M(x1) (kg m^2), (2,) -> (2, 2) or (..., 2) -> (..., 2, 2)."""
        x = _pairs("x1", x1)
        theta = np.hypot(x[..., 0], x[..., 1])
        m_par = self.rod.M(theta)
        m_perp = self.perpendicular(theta)
        safe = np.where(theta > 0.0, theta, 1.0)[..., None]
        n = np.where(theta[..., None] > 0.0, x / safe, 0.0)
        nn = n[..., :, None] * n[..., None, :]
        eye = np.broadcast_to(np.eye(2), nn.shape)
        return m_perp[..., None, None] * eye + (m_par - m_perp)[..., None, None] * nn


def _pairs(name: str, x: Any) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] != (2,):
        raise ValueError(
            f"{name}: shape {a.shape} is not allowed: expected (2,) or (..., 2), the angles "
            "(theta_a, theta_b) in rad"
        )
    return a


# ---------------------------------------------------------------------------------------------
# The identified model
# ---------------------------------------------------------------------------------------------


def _two(name: str, value: Any) -> tuple[Any, Any]:
    if isinstance(value, str | bytes) or not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError(f"{name} = {value!r} is not allowed: expected two values, (a, b)")
    return value[0], value[1]


@dataclass(frozen=True)
class PlantModel2D:
    """The identified 2-DoF model: eq. 1b per axis, hat M (2, 2) from the CC rod in the bending
    plane, hat D = diag(hat D_a, hat D_b), hat R(x1) = (hat R_a(theta_a), hat R_b(theta_b)) (eq. 2
    per axis), tau = gamma o (A_a, A_b)."""

    inertia: RodInertia2D
    damping: tuple[float, float]  # (hat D_a, hat D_b), N m s/rad
    gamma: tuple[float, float]  # N m/bar per axis
    restorative: tuple[RestorativeMap, RestorativeMap]  # hat R_a, hat R_b (eq. 2)

    def __post_init__(self) -> None:
        if not isinstance(self.inertia, RodInertia2D):
            raise ValueError(f"PlantModel2D.inertia = {self.inertia!r}: expected a RodInertia2D")
        d = _two("PlantModel2D.damping", self.damping)
        g = _two("PlantModel2D.gamma", self.gamma)
        r = _two("PlantModel2D.restorative", self.restorative)
        for axis, dv, gv, rv in zip(AXES, d, g, r, strict=True):
            check_positive(f"PlantModel2D.damping[{axis}] (hat D_{axis})", dv, "N m s/rad")
            check_positive(f"PlantModel2D.gamma[{axis}]", gv, "N m/bar")
            if not isinstance(rv, RestorativeMap):
                raise ValueError(
                    f"PlantModel2D.restorative[{axis}] = {rv!r}: expected a RestorativeMap (eq. 2)"
                )
        object.__setattr__(self, "damping", (float(d[0]), float(d[1])))
        object.__setattr__(self, "gamma", (float(g[0]), float(g[1])))
        object.__setattr__(self, "restorative", (r[0], r[1]))

    def M(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """hat M(x1) (kg m^2), (2,) -> (2, 2) or (..., 2) -> (..., 2, 2)."""
        return self.inertia.M(x1)

    @property
    def D(self) -> np.ndarray:
        """hat D = diag(hat D_a, hat D_b) (N m s/rad), (2, 2)."""
        return np.diag(self.damping)

    def R(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """hat R(x1) = (hat R_a(theta_a), hat R_b(theta_b)) (N m), (2,) or (..., 2) -> same."""
        x = _pairs("x1", x1)
        out = np.empty(x.shape)
        out[..., 0] = self.restorative[0](x[..., 0])
        out[..., 1] = self.restorative[1](x[..., 1])
        return out

    def tau(self, command: np.ndarray | tuple[float, float]) -> np.ndarray:
        """The actuation moment gamma o (A_a, A_b) (N m) of a command (bar), (2,) or (..., 2)."""
        return np.asarray(self.gamma) * _pairs("command", command)

    def to_dict(self) -> dict[str, Any]:
        rod = self.inertia.rod
        return {
            "inertia": {
                "mass_per_length": rod.mass_per_length,
                "length": rod.length,
                "rotary_per_length": rod.rotary_per_length,
            },
            "damping": list(self.damping),
            "gamma": list(self.gamma),
            "restorative": [{"a": list(m.a), "b": list(m.b), "c": m.c} for m in self.restorative],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlantModel2D:
        """The model of ``to_dict``, every value checked: hat D and gamma finite and > 0 per axis,
        the rod finite and > 0, eq. 2's coefficients finite (5 per branch)."""
        if not isinstance(data, Mapping):
            raise ValueError(
                f"not a 2-DoF plant model: expected a mapping, got {type(data).__name__}"
            )
        missing = [k for k in ("inertia", "damping", "gamma", "restorative") if k not in data]
        if missing:
            raise ValueError(f"not a 2-DoF plant model: missing entries {missing}")
        inertia_data = data["inertia"]
        if not isinstance(inertia_data, Mapping):
            raise ValueError(
                f"plant2d.inertia = {inertia_data!r} is not allowed: expected a mapping of "
                "mass_per_length, length, rotary_per_length"
            )
        rod = rod_from_dict(inertia_data, "plant2d.inertia", model="2-DoF plant model")
        maps = []
        for axis, r in zip(AXES, _two("plant2d.restorative", data["restorative"]), strict=True):
            where = f"plant2d.restorative[{axis}]"
            if not isinstance(r, Mapping) or not {"a", "b", "c"} <= set(r):
                raise ValueError(f"{where} = {r!r}: expected a mapping of a, b (lists) and c")
            a, b, c = r["a"], r["b"], r["c"]
            if not isinstance(a, list | tuple) or not isinstance(b, list | tuple):
                raise ValueError(f"{where}: 'a' and 'b' must be lists of 5 coefficients")
            try:
                maps.append(RestorativeMap(a=tuple(a), b=tuple(b), c=c))
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
        try:
            return cls(
                inertia=RodInertia2D(rod),
                damping=_two("plant2d.damping", data["damping"]),
                gamma=_two("plant2d.gamma", data["gamma"]),
                restorative=(maps[0], maps[1]),
            )
        except ValueError as exc:
            raise ValueError(str(exc).replace("PlantModel2D.", "plant2d.")) from None


# ---------------------------------------------------------------------------------------------
# The experiments' records
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Staircase2D:
    """One quasi-static staircase along the command direction u on the 2-DoF twin.

    ``sweep`` is the planar record of the run (its x1 the reading along u, u . x1, its tau the
    moment along u); ``x1_ascending`` and ``x1_descending`` (n, 2) rad are the settled readings
    of both axes over the same windows (the mean of each hold's last ``settle_samples``).
    """

    run: str  # "a", "b" or "diagonal"
    direction: tuple[float, float]
    sweep: SweepResult
    settle_samples: int  # samples averaged per settled point (SweepConfig.settle_samples)
    x1_ascending: np.ndarray = field(repr=False)  # (n, 2) rad
    x1_descending: np.ndarray = field(repr=False)  # (n, 2) rad

    @property
    def x1_mean(self) -> np.ndarray:
        """The mean of the two branches (n, 2) rad: the hysteresis-free static path."""
        return 0.5 * (self.x1_ascending + self.x1_descending)

    @property
    def across(self) -> np.ndarray:
        """The branch mean across u (n,) rad, (-u_b, u_a) . x1: theta_b on axis a's run, -theta_a
        on axis b's."""
        u = self.direction
        return -u[1] * self.x1_mean[:, 0] + u[0] * self.x1_mean[:, 1]

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "direction": list(self.direction),
            "sweep": self.sweep.to_dict(),
            "settle_samples": self.settle_samples,
            "x1_ascending": self.x1_ascending.tolist(),
            "x1_descending": self.x1_descending.tolist(),
        }


def settled_readings(
    sweep: SweepResult, log: np.ndarray, settle_samples: int
) -> tuple[np.ndarray, np.ndarray]:
    """The settled readings (ascending, descending), each (n, 2) rad, of both axes over the
    staircase's own windows: the last ``settle_samples`` of each hold, read off the ``AxisView``
    log of the run (the protocol jumps, so the holds are the log's last samples, in order)."""
    log = np.asarray(log, dtype=float)
    k, n = settle_samples, sweep.command.size
    start = len(log) - int(sweep.hold_ascending.sum()) - int(sweep.hold_descending.sum())
    if start < 0 or k < 1:
        raise IdentificationError(
            f"the log of {len(log)} readings does not hold the staircase's "
            f"{int(sweep.hold_ascending.sum() + sweep.hold_descending.sum())} held samples"
        )
    ends_up = start + np.cumsum(sweep.hold_ascending) - 1
    ends_dn = ends_up[-1] + np.cumsum(sweep.hold_descending[-2::-1])  # commands n-2 .. 0
    windows = np.stack([log[e + 1 - k : e + 1] for e in np.concatenate([ends_up, ends_dn])])
    # Each axis' window contiguous, as the staircase's own buffer: the same summation order, so
    # the reading along an axis is the sweep's x1 bit for bit.
    x = np.stack([np.ascontiguousarray(windows[:, :, i]).mean(axis=1) for i in range(2)], -1)
    up = x[:n]
    down = np.r_[x[n:][::-1], x[n - 1 : n]]
    return up, down


@dataclass(frozen=True)
class AxisIdentification:
    """Paper II.C about one axis: its staircase, eq. 2 fitted to it, and its free decay."""

    axis: str  # "a" or "b"
    staircase: Staircase2D
    restorative: RestorativeFit
    damping: DampingResult
    gamma: float  # N m/bar, the box's gain about the axis

    def to_dict(self) -> dict[str, Any]:
        return {
            "axis": self.axis,
            "gamma": self.gamma,
            "staircase": self.staircase.to_dict(),
            "restorative": self.restorative.to_dict(),
            "damping": self.damping.to_dict(),
        }


def invert_map(rmap: RestorativeMap, x1_range: tuple[float, float], tau: np.ndarray) -> np.ndarray:
    """x1 (rad) with hat R(x1) = tau (N m) on ``x1_range``, by interpolation on a fine table;
    NaN where tau lies outside hat R's values there. IdentificationError if hat R is not
    increasing on the range (a fit that folds over has no inverse)."""
    grid = np.linspace(*x1_range, 4001)
    values = np.asarray(rmap(grid), dtype=float)
    if not np.all(np.diff(values) > 0):
        raise IdentificationError(
            f"hat R is not increasing over the identified range [{x1_range[0]:.3g}, "
            f"{x1_range[1]:.3g}] rad: it has no inverse for the coupling check"
        )
    tau = np.asarray(tau, dtype=float)
    out = np.interp(tau, values, grid)
    return np.where((tau >= values[0]) & (tau <= values[-1]), out, np.nan)


@dataclass(frozen=True)
class Coupling2D:
    """How far the two axes' static maps are coupled on the twin (rad): measured, not modelled.

    - ``cross_a``, ``cross_b``: the settled reading across the run (branch means) under axis a's
      staircase (theta_b) and under axis b's (theta_a), less its value at command 0; RMS and max
      over the set points. Under (A, 0) the b hinges carry exactly no moment (the planar actuation
      meets b coefficients of opposite sign) and gravity (-z) has no b component at theta_b = 0:
      theta_b stays exactly 0 and cross_a is the sensor's noise. Under (0, A) the groups' set
      points (1, 2, 0) A / sqrt 3 cancel on a too, but with gravity on, the sag theta_a moves:
      the CC arc's gravity moment falls by mu g L^2 theta_b^2 / 120 as the rod swings, the chain's
      ballooning (p (1 + c p) per group) loads a by -gamma c A^2 / 3, the hinge pairs'
      universal-joint twist offsets the reading by -theta_a theta_b^2 / (4 N), and the isotropic
      element's yield circle (|z| bounded) squeezes the z_a that held part of the sag as z_b grows.
    - ``diagonal``: the diagonal run's settled readings (branch means, (n, 2)) against the two
      per-axis maps' prediction theta_i = hat R_i^-1(gamma_i A_i); RMS and max of the vector
      difference, and the RMS of its components along and across u. The hinge pairs act like a
      universal joint: the tip's rotation vector tilts off the bending plane's normal by
      theta sin 2 psi / (4 N), and the sensor reads the swing turned across u by
      (theta_a theta_b / (4 N)) (u . x1) = theta^3 / (8 N) at psi = 45 degrees
      (``srm.twin.sensors.tip_angles_from_frame``), none along u; the isotropic element (its
      |z| couples the axes), and with gravity the load, leave the rest.
    - ``resolution``: the noise of a settled branch mean, noise std / sqrt(2 k), k the samples
      averaged (rad); ``hysteresis``: the RMS half branch gap of the two axes' loops (rad), what
      each branch misses the per-axis eq. 2 (the branch mean) by anyway.

    ``significant``: the largest RMS coupling is above ``COUPLING_FACTOR`` x the resolution and
    above sqrt((1 + ``COUPLING_GAIN``)^2 - 1) = 0.32 x the hysteresis: added in quadrature to
    what the per-axis map misses anyway, it would raise its RMS error by more than 5%. Only then
    is a coupled map worth its parameters; the learned part, fed both axes, sees any coupling the
    per-axis map leaves in its residual.

    On the isotropic twin (gravity off, the ideal chain, the n = 2 element; 200 mbar steps,
    tests/sysid/test_identify2d.py) cross_a and cross_b are noise (RMS 1.6 and 0.9 x the
    resolution) and the diagonal's 0.023 rad RMS is 0.13 x the hysteresis: across u 0.018, all
    but 0.004 of it the universal-joint turn, along u 0.014, the element's. On the lab twin
    (default parameters with approximate_2d, the paper's 5 mbar steps) cross_a is noise (3.7e-4
    rad), cross_b 0.061 RMS, 0.14 rad max (the sag of -0.36 rad rises under the b staircase; the
    CC gravity moment explains about 0.03 of it, the ballooning about -0.03 at |A_b| = 2 bar, the
    element's yield circle the rest), the diagonal 0.044 RMS: not significant, at 0.9 x the
    threshold of 0.068 rad. Neither static coupled map tried fits both axes' runs and predicts the
    diagonal (on the 50 mbar run): the CC gravity potential (one parameter, the nominal mu g L^2)
    took the b run's theta_a error from 0.050 to 0.034 rad and the diagonal's from 0.039 to
    0.043; a polynomial q_a(theta_b), q_b(theta_a) added to the maps and fitted to the axis runs
    took the diagonal to 0.025 there, but from 0.023 to 0.025 on the lab twin without gravity.
    """

    cross_a_rms: float
    cross_a_max: float
    cross_b_rms: float
    cross_b_max: float
    diagonal_rms: float
    diagonal_max: float
    diagonal_along_rms: float
    diagonal_across_rms: float
    resolution: float
    hysteresis: float
    prediction: np.ndarray = field(repr=False)  # (n, 2) rad, the diagonal's predicted path

    @property
    def largest(self) -> float:
        """The largest RMS coupling (rad)."""
        return max(self.cross_a_rms, self.cross_b_rms, self.diagonal_rms)

    @property
    def threshold(self) -> float:
        """The coupling (rad) above which it is significant (class docstring)."""
        fraction = math.sqrt((1.0 + COUPLING_GAIN) ** 2 - 1.0)
        return max(COUPLING_FACTOR * self.resolution, fraction * self.hysteresis)

    @property
    def significant(self) -> bool:
        return self.largest > self.threshold

    def to_dict(self) -> dict[str, Any]:
        out = {
            k: getattr(self, k)
            for k in (
                "cross_a_rms", "cross_a_max", "cross_b_rms", "cross_b_max", "diagonal_rms",
                "diagonal_max", "diagonal_along_rms", "diagonal_across_rms", "resolution",
                "hysteresis", "largest", "threshold", "significant",
            )
        }  # fmt: skip
        # None where the prediction is undefined (a moment beyond a map's range): JSON has no NaN
        out["prediction"] = [[v if math.isfinite(v) else None for v in row] for row in
                             self.prediction.tolist()]  # fmt: skip
        return out


def _cross(run: Staircase2D) -> tuple[float, float]:
    across = run.across - np.interp(0.0, run.sweep.command, run.across)
    return float(np.sqrt(np.mean(across**2))), float(np.max(np.abs(across)))


def measure_coupling(
    a: AxisIdentification, b: AxisIdentification, diagonal: Staircase2D, gamma: np.ndarray
) -> Coupling2D:
    """``Coupling2D`` of the two axes' runs and maps and the diagonal run (``gamma`` (2,) N m/bar,
    the box's gain per axis)."""
    ca, cb = _cross(a.staircase), _cross(b.staircase)
    u = np.asarray(diagonal.direction)
    tau = np.asarray(gamma, dtype=float)[None, :] * diagonal.sweep.command[:, None] * u
    pred = np.stack(
        [invert_map(ax.restorative.map, ax.restorative.x1_range, tau[:, i]) for i, ax in
         enumerate((a, b))],
        axis=1,
    )  # fmt: skip
    ok = np.all(np.isfinite(pred), axis=1)
    if np.count_nonzero(ok) < 2:
        raise IdentificationError(
            "the diagonal run's moments lie outside the per-axis maps' identified ranges: widen "
            "the axis staircases (SweepConfig.command_min, command_max)"
        )
    diff = diagonal.x1_mean[ok] - pred[ok]
    along = diff @ u
    across = diff @ np.array([-u[1], u[0]])
    noise = max(r.staircase.sweep.noise for r in (a, b))
    samples = min(r.staircase.settle_samples for r in (a, b))
    gaps = np.r_[a.staircase.sweep.branch_gap, b.staircase.sweep.branch_gap]
    return Coupling2D(
        cross_a_rms=ca[0],
        cross_a_max=ca[1],
        cross_b_rms=cb[0],
        cross_b_max=cb[1],
        diagonal_rms=float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))),
        diagonal_max=float(np.max(np.linalg.norm(diff, axis=1))),
        diagonal_along_rms=float(np.sqrt(np.mean(along**2))),
        diagonal_across_rms=float(np.sqrt(np.mean(across**2))),
        resolution=noise / math.sqrt(2 * samples),
        hysteresis=float(np.sqrt(np.mean((0.5 * gaps) ** 2))),
        prediction=pred,
    )


# ---------------------------------------------------------------------------------------------
# The twin's own model, for scoring
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlantTruth2D:
    """The twin's own reduced model (``srm.twin.reduction.Reduction2D``) where the identification
    ran, sampled after it, for scoring only (never an input to an estimate).

    ``x1`` are the two axis staircases' settled paths (branch means, measured, (n, 2) rad): on b's,
    theta_a is the gravity sag. ``R`` (n, 2) N m and ``M`` (n, 2, 2) kg m^2 are the twin's true
    restorative moment and inertia there; ``D`` (2, 2) and ``M0`` = M(0) (2, 2) its damping and
    inertia at straight, ``gamma`` (2,) its gain per axis.
    """

    D: np.ndarray
    M0: np.ndarray
    gamma: np.ndarray
    x1: tuple[np.ndarray, np.ndarray] = field(repr=False)
    R: tuple[np.ndarray, np.ndarray] = field(repr=False)
    M: tuple[np.ndarray, np.ndarray] = field(repr=False)

    def errors(self, plant: PlantModel2D) -> dict[str, dict[str, float]]:
        """Per axis: hat D_i / D_ii - 1; the RMS and max of hat R_i - R_i along the axis' path over
        the span of its true R_i; the largest |hat M_ii / M_ii - 1| along it."""
        out: dict[str, dict[str, float]] = {}
        for i, axis in enumerate(AXES):
            x, r_true, m_true = self.x1[i], self.R[i][:, i], self.M[i][:, i, i]
            err = np.asarray(plant.restorative[i](x[:, i])) - r_true
            span = float(np.ptp(r_true))
            m_hat = plant.M(x)[:, i, i]
            out[axis] = {
                "D_relative": plant.damping[i] / float(self.D[i, i]) - 1.0,
                "R_rms_of_moment_range": float(np.sqrt(np.mean(err**2)) / span),
                "R_max_of_moment_range": float(np.max(np.abs(err)) / span),
                "M_max_relative": float(np.max(np.abs(m_hat / m_true - 1.0))),
            }
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "D": self.D.tolist(),
            "M0": self.M0.tolist(),
            "gamma": self.gamma.tolist(),
            "x1": [x.tolist() for x in self.x1],
            "R": [r.tolist() for r in self.R],
            "M": [m.tolist() for m in self.M],
        }


def twin_truth(
    reduction: Any, gamma: np.ndarray, paths: tuple[np.ndarray, np.ndarray]
) -> PlantTruth2D:
    """``PlantTruth2D`` from a 2-DoF twin's ``Reduction2D`` along the axes' settled ``paths``."""
    return PlantTruth2D(
        D=np.asarray(reduction.D, dtype=float),
        M0=np.asarray(reduction.M(np.zeros(2)), dtype=float),
        gamma=np.asarray(gamma, dtype=float).copy(),
        x1=(paths[0].copy(), paths[1].copy()),
        R=(np.asarray(reduction.R(paths[0])), np.asarray(reduction.R(paths[1]))),
        M=(np.asarray(reduction.M(paths[0])), np.asarray(reduction.M(paths[1]))),
    )


# ---------------------------------------------------------------------------------------------
# identify_2d
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Identification2D:
    """Everything ``identify_2d`` identifies, with the experiments' records and, for scoring
    only, the twin's own model (``truth``; None where the box has no ``reduction``)."""

    plant: PlantModel2D
    axes: tuple[AxisIdentification, AxisIdentification]  # a, b
    diagonal: Staircase2D
    coupling: Coupling2D
    truth: PlantTruth2D | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "plant": self.plant.to_dict(),
            "axes": {ax.axis: ax.to_dict() for ax in self.axes},
            "diagonal": self.diagonal.to_dict(),
            "coupling": self.coupling.to_dict(),
            "truth": None if self.truth is None else self.truth.to_dict(),
            "errors": None if self.truth is None else self.truth.errors(self.plant),
        }


def run_staircase_2d(
    twin: BlackBox2D,
    run: str,
    *,
    sample_rate: float,
    config: SweepConfig,
    progress: Callable[[int], None] | None = None,
) -> Staircase2D:
    """Paper II.C.2's staircase (``static_sweep``) along ``DIRECTIONS[run]`` on the 2-DoF box, and
    both axes' settled readings over its windows."""
    if run not in RUNS:
        raise ValueError(f"run = {run!r} is not allowed: expected one of {RUNS}")
    view = AxisView(twin, DIRECTIONS[run])
    loop = static_sweep(view, sample_rate=sample_rate, config=config, progress=progress)
    up, down = settled_readings(loop, view.log, config.settle_samples)
    # About an axis the reading is the sweep's x1 bit for bit; along the diagonal u . mean
    # rounds apart from mean(u . x1).
    tol = 0.0 if view.axis is not None else 1e-12
    if not (
        np.allclose(view.along(up), loop.x1_ascending, rtol=0.0, atol=tol)
        and np.allclose(view.along(down), loop.x1_descending, rtol=0.0, atol=tol)
    ):
        raise RuntimeError(f"staircase {run}: the log does not line up with the sweep's holds")
    return Staircase2D(
        run=run,
        direction=DIRECTIONS[run],
        sweep=loop,
        settle_samples=config.settle_samples,
        x1_ascending=up,
        x1_descending=down,
    )


def _check_options(params: Any, seed: Any, damping_method: Any, sweep: Any, decay: Any) -> None:
    if not isinstance(params, SRMParams):
        raise ValueError(f"params = {params!r} is not allowed: expected SRMParams")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed = {seed!r} is not allowed: expected an integer >= 0")
    if damping_method not in DAMPING_METHODS:
        raise ValueError(
            f"damping_method = {damping_method!r} is not allowed: expected one of {DAMPING_METHODS}"
        )
    if sweep is not None and not isinstance(sweep, SweepConfig):
        raise ValueError(f"sweep = {sweep!r} is not allowed: expected a SweepConfig or None")
    if decay is not None and not isinstance(decay, DecayConfig):
        raise ValueError(f"decay = {decay!r} is not allowed: expected a DecayConfig or None")


def _factory(
    twin_factory: Callable[[SRMParams, int], BlackBox2D] | None, approximate_2d: bool
) -> Callable[[SRMParams, int], BlackBox2D]:
    if twin_factory is not None:
        return twin_factory
    return lambda p, s: default_twin_2d(p, s, approximate_2d=approximate_2d)


def identify_axis(
    params: SRMParams,
    axis: str,
    *,
    seed: int = 0,
    sweep: SweepConfig | None = None,
    decay: DecayConfig | None = None,
    damping_method: str = "stiffness",
    approximate_2d: bool = True,
    twin_factory: Callable[[SRMParams, int], BlackBox2D] | None = None,
    progress: Callable[[int], None] | None = None,
) -> AxisIdentification:
    """Paper II.C about one axis of the 2-DoF twin, the planar ``identify``'s experiments along
    ``DIRECTIONS[axis]``: the staircase (``sweep``, default the paper's 5 mbar) on a fresh twin of
    seed ``seed + SEED_OFFSETS[axis]``, eq. 2 fitted to it, then the free decay (``decay``) on one
    of seed ``seed + SEED_OFFSETS["decay_" + axis]``, its hat D by ``damping_method``. About a,
    with A_b = 0, these are the planar ``identify(params, seed=seed)``'s very experiments.
    """
    _check_options(params, seed, damping_method, sweep, decay)
    if axis not in AXES:
        raise ValueError(f"axis = {axis!r} is not allowed: expected one of {AXES}")
    config = sweep or SweepConfig()
    factory = _factory(twin_factory, approximate_2d)
    rod = nominal_inertia(params)
    box = factory(params, int(seed) + SEED_OFFSETS[axis])
    with diverged_as_error(f"the quasi-static staircase about axis {axis} (hat R_{axis})"):
        run = run_staircase_2d(
            box, axis, sample_rate=params.sensor.rate, config=config, progress=progress
        )
    fit = fit_loop(run.sweep)
    u = DIRECTIONS[axis]

    def view_factory(p: SRMParams, s: int) -> AxisView:
        return AxisView(factory(p, s), u)

    with diverged_as_error(f"the free decay about axis {axis} (hat D_{axis})"):
        damping = identify_damping(
            params,
            rod,
            fit.map if damping_method == "stiffness" else None,
            seed=int(seed) + SEED_OFFSETS[f"decay_{axis}"],
            config=decay,
            twin_factory=view_factory,
        )
    gamma = float(np.asarray(box.gamma, dtype=float)[AXES.index(axis)])
    return AxisIdentification(
        axis=axis, staircase=run, restorative=fit, damping=damping, gamma=gamma
    )


def identify_2d(
    params: SRMParams,
    *,
    seed: int = 0,
    quick: bool = False,
    sweep: SweepConfig | None = None,
    decay: DecayConfig | None = None,
    damping_method: str = "stiffness",
    approximate_2d: bool = True,
    twin_factory: Callable[[SRMParams, int], BlackBox2D] | None = None,
    truth: bool = True,
    progress: Callable[[int], None] | None = None,
) -> Identification2D:
    """Paper II.C on the 2-DoF twin as a black box, per axis (module docstring).

    ``identify_axis`` about a, then about b (the staircase, ``sweep``: default the paper's 5 mbar,
    ``quick`` 50 mbar as ``srm identify --quick``; the free decay, ``decay``, its hat D by
    ``damping_method``), then the diagonal staircase, each on a fresh twin from reset
    (``twin_factory(params, seed)``, default ``Twin2D`` with ``approximate_2d``; seeds ``seed +
    SEED_OFFSETS``: axis a's are the planar ``identify``'s), and ``measure_coupling``. The model
    is the per-axis one (``PlantModel2D``). ``progress(1)`` after each hold. ``truth``: sample
    the first box's own ``reduction`` (a ``Twin2D``'s), if it has one, into
    ``Identification2D.truth`` afterwards, for scoring only.

    ValueError for a bad argument; IdentificationError (a ValueError) where an experiment fails
    and TwinDivergedError where the twin diverges, naming the experiment.
    """
    _check_options(params, seed, damping_method, sweep, decay)
    if not isinstance(quick, bool):
        raise ValueError(f"quick = {quick!r} is not allowed: expected True or False")
    if quick and sweep is not None:
        raise ValueError("quick = True and a sweep were both given: pass one (quick is a sweep)")
    config = sweep or (SweepConfig(step=QUICK_STEP) if quick else SweepConfig())
    boxes: list[BlackBox2D] = []  # the first one's reduction is the truth

    def factory(p: SRMParams, s: int) -> BlackBox2D:
        box = _factory(twin_factory, approximate_2d)(p, s)
        boxes.append(box)
        return box

    a, b = (
        identify_axis(
            params, axis, seed=seed, sweep=config, decay=decay, damping_method=damping_method,
            twin_factory=factory, progress=progress,
        )
        for axis in AXES
    )  # fmt: skip
    diag_box = factory(params, int(seed) + SEED_OFFSETS["diagonal"])
    with diverged_as_error("the quasi-static staircase along the diagonal (the coupling)"):
        diagonal = run_staircase_2d(
            diag_box, "diagonal", sample_rate=params.sensor.rate, config=config, progress=progress
        )
    gamma = np.array([a.gamma, b.gamma])
    plant = PlantModel2D(
        inertia=RodInertia2D(nominal_inertia(params)),
        damping=(a.damping.damping, b.damping.damping),
        gamma=(a.gamma, b.gamma),
        restorative=(a.restorative.map, b.restorative.map),
    )
    coupling = measure_coupling(a, b, diagonal, gamma)
    reduction = getattr(boxes[0], "reduction", None) if truth else None
    scored = (
        None
        if reduction is None
        else twin_truth(reduction, gamma, (a.staircase.x1_mean, b.staircase.x1_mean))
    )
    return Identification2D(
        plant=plant, axes=(a, b), diagonal=diagonal, coupling=coupling, truth=scored
    )
