"""The baseline inverse-dynamics law (paper eq. 6a-6b) with its compensation term (eq. 7a-7c).

    a   = -k^T e + r3 + eta                                          (6a)
    tau = hat M(x1) a + hat C(x1, x2) x2 + hat D x2 + hat R(x1) + hat z   (6b)
    xi' = proj_rho1(xi, k_I s),  kappa = rho2 s / max(|s|, eps),  eta = -xi - kappa   (7a-7c)

with e = [x1 - r1, x2 - r2]. The sliding variable s is either the paper's experimental choice
s = e2 + lambda e1 (lambda = 100 1/s, Section V; the default) or s = B^T P e with P = P^T > 0 the
solution of A^T P + P A + Q = 0, A = [[0, 1], [-k_P, -k_D]], B = [0, 1]^T.

Discretisation at the control rate f (dt = 1/f): the law uses xi_k, then the projection integrator
advances by forward Euler and clips, xi_{k+1} = clip(xi_k + dt k_I s_k, -rho1, rho1). That is the
exact discrete projection onto [-rho1, rho1]: it freezes xi at a bound while k_I s pushes outwards
(eq. 7a's first two cases), moves it inwards otherwise, and keeps |xi| <= rho1 for any input.

The hot path works on Python floats: hat M and hat C are tabulated once from the model on a uniform
grid (linear interpolation; for a ``PlantModel`` the grid holds every node of its own M table, so
the interpolant is the model's) and hat R is eq. 2 itself (``ModelTables``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import scipy.linalg

SlidingChoice = Literal["paper", "lyapunov"]
DEFAULT_EPS = 1.0e-2  # rad/s: the boundary layer of kappa (7b), not given in the paper; see below


class DynamicsModel(Protocol):
    """hat M, hat C, hat D, hat R (a ``PlantModel``, or a twin's true reduction)."""

    def M(self, x1: Any) -> Any: ...
    def C(self, x1: Any, x2: Any) -> Any: ...
    def R(self, x1: Any) -> Any: ...
    @property
    def D(self) -> float: ...


def _check_positive(owner: str, name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{owner}.{name} must be a number > 0, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.{name} must be finite and > 0 (paper IV.A), got {value!r}")


@dataclass(frozen=True)
class BaselineGains:
    """Gains of eq. 6-7; defaults are the paper's Section V settings (k_I = 4 of {4, 10}).

    eps is not given in the paper: 1e-2 rad/s makes kappa a sign function outside a thin boundary
    layer (the sensor noise alone moves the paper's s by about 100 x 1.7 mrad = 0.17 rad/s), and
    kappa's size rho2 = 1 rad/s^2 is small beside k_P |e1|, so its chattering is harmless.
    """

    k_P: float = 1.0e3  # 1/s^2, proportional gain
    k_D: float = 1.0  # 1/s, derivative gain
    k_I: float = 4.0  # integral gain of the projection integrator (7a); the paper uses 4 and 10
    rho1: float = 1.0e3  # rad/s^2, bound on |xi| (7a)
    rho2: float = 1.0  # rad/s^2, size of the localised high-gain action kappa (7b)
    eps: float = DEFAULT_EPS  # units of s (rad/s for the paper's s), boundary layer of (7b)
    sliding: SlidingChoice = "paper"  # "paper": s = e2 + s_lambda e1; "lyapunov": s = B^T P e
    s_lambda: float = 100.0  # 1/s, the paper's s = e2 + 100 e1 (Section V)
    Q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)  # row-major Q = Q^T > 0

    def __post_init__(self) -> None:
        for name in ("k_P", "k_D", "k_I", "rho1", "rho2", "eps", "s_lambda"):
            _check_positive("BaselineGains", name, getattr(self, name))
        if self.sliding not in ("paper", "lyapunov"):
            raise ValueError(
                f"BaselineGains.sliding must be 'paper' or 'lyapunov', got {self.sliding!r}"
            )
        q = np.asarray(self.Q, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise ValueError(f"BaselineGains.Q must be 4 finite numbers (row-major), got {self.Q}")
        q = q.reshape(2, 2)
        if not np.allclose(q, q.T) or np.linalg.eigvalsh(q).min() <= 0:
            raise ValueError(f"BaselineGains.Q must be symmetric positive definite, got {self.Q}")

    @property
    def s_weights(self) -> tuple[float, float]:
        """(w1, w2) with s = w1 e1 + w2 e2: (lambda, 1) or the second row of P (B^T P)."""
        if self.sliding == "paper":
            return float(self.s_lambda), 1.0
        p = lyapunov_P(self.k_P, self.k_D, np.reshape(self.Q, (2, 2)))
        return float(p[1, 0]), float(p[1, 1])


def error_matrix(k_P: float, k_D: float) -> np.ndarray:
    """A = [[0, 1], [-k_P, -k_D]] of the nominal error dynamics e' = A e (paper IV.A)."""
    return np.array([[0.0, 1.0], [-float(k_P), -float(k_D)]])


def lyapunov_P(k_P: float, k_D: float, Q: np.ndarray | None = None) -> np.ndarray:
    """P = P^T > 0 solving A^T P + P A + Q = 0 (paper IV.A); Q defaults to the identity."""
    for name, v in (("k_P", k_P), ("k_D", k_D)):
        _check_positive("lyapunov_P", name, v)
    q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    a = error_matrix(k_P, k_D)
    # scipy solves A X + X A^H = Q; with A -> A^T and Q -> -Q this is A^T P + P A = -Q.
    p = scipy.linalg.solve_continuous_lyapunov(a.T, -q)
    return 0.5 * (p + p.T)


def project(xi: float, increment: float, rho1: float) -> float:
    """Eq. 7a over one step: xi + increment clipped to [-rho1, rho1] (the discrete projection)."""
    v = xi + increment
    return rho1 if v > rho1 else (-rho1 if v < -rho1 else v)


def kappa(s: float, rho2: float, eps: float) -> float:
    """Eq. 7b: kappa = rho2 s / max(|s|, eps)."""
    return rho2 * s / max(abs(s), eps)


@dataclass(frozen=True)
class ModelTables:
    """hat M(x1), hat C(x1, 1) on a uniform grid, hat D, and hat R: eq. 2 or tabulated.

    hat R is the model's ``restorative.at`` (``srm.sysid``'s RestorativeMap: eq. 2 in plain floats)
    where it has one; a model without eq. 2 (e.g. the twin's true reduction) is tabulated.
    """

    x_min: float  # rad
    inv_h: float  # 1/rad
    m: tuple[float, ...] = field(repr=False)  # kg m^2
    c: tuple[float, ...] = field(repr=False)  # N m s^2/rad^2: C(x1, x2) = c(x1) x2
    d: float  # N m s/rad
    r_at: Callable[[float], float] | None = field(default=None, repr=False)  # N m, eq. 2
    r_table: tuple[float, ...] | None = field(default=None, repr=False)  # N m, R without eq. 2

    @classmethod
    def from_model(
        cls, model: DynamicsModel, *, x1_max: float = math.pi, points: int = 2881
    ) -> ModelTables:
        """Tabulate ``model`` over [-x1_max, x1_max] (2881 points: 4 per node of PlantModel's M)."""
        grid = np.linspace(-x1_max, x1_max, points)
        m = np.asarray(model.M(grid), dtype=float).reshape(points)
        c = np.asarray(model.C(grid, np.ones_like(grid)), dtype=float).reshape(points)
        restorative = getattr(model, "restorative", None)
        r_at = getattr(restorative, "at", None)
        if restorative is not None and r_at is None:
            raise TypeError(
                f"hat R of {type(model).__name__} has no .at(x1): eq. 2 is evaluated by "
                "srm.sysid's RestorativeMap"
            )
        r_table = None
        if r_at is None:
            r_table = tuple(np.asarray(model.R(grid), dtype=float).reshape(points).tolist())
        return cls(
            x_min=float(grid[0]),
            inv_h=float((points - 1) / (grid[-1] - grid[0])),
            m=tuple(m.tolist()),
            c=tuple(c.tolist()),
            d=float(model.D),
            r_at=r_at,
            r_table=r_table,
        )

    def _locate(self, x1: float) -> tuple[int, float]:
        u = (x1 - self.x_min) * self.inv_h
        last = len(self.m) - 1
        if u <= 0.0:
            return 0, 0.0
        if u >= last:
            return last - 1, 1.0
        i = int(u)
        return i, u - i

    def terms(self, x1: float, x2: float) -> tuple[float, float]:
        """(hat M(x1), hat C(x1, x2) x2 + hat D x2 + hat R(x1)) as floats (eq. 6b)."""
        i, w = self._locate(x1)
        m, c = self.m, self.c
        mm = m[i] + w * (m[i + 1] - m[i])
        cc = c[i] + w * (c[i + 1] - c[i])
        if self.r_at is not None:
            r = self.r_at(x1)
        else:
            rt = self.r_table
            r = rt[i] + w * (rt[i + 1] - rt[i])  # type: ignore[index]
        return mm, (cc * x2 + self.d) * x2 + r


class BaselineController:
    """Stateful eq. 6-7 law at a fixed control rate: ``step`` -> actuation moment tau (N m)."""

    def __init__(
        self,
        model: DynamicsModel,
        gains: BaselineGains | None = None,
        *,
        rate: float = 25.0,
        exact: bool = False,
        tables: ModelTables | None = None,
    ) -> None:
        """``exact``: evaluate the model's own methods each step (slow; the reference path).

        ``tables``: ``ModelTables.from_model(model)`` made once and shared between controllers.
        """
        self.gains = gains if gains is not None else BaselineGains()
        _check_positive("BaselineController", "rate", rate)
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.model = model
        self.exact = bool(exact)
        self.tables = tables if tables is not None else ModelTables.from_model(model)
        g = self.gains
        self._w1, self._w2 = g.s_weights
        self._kp, self._kd = float(g.k_P), float(g.k_D)
        self._dt_ki = self.dt * float(g.k_I)
        self._rho1, self._rho2, self._eps = float(g.rho1), float(g.rho2), float(g.eps)
        self.reset()

    def reset(self) -> None:
        """xi = 0 and cleared diagnostics."""
        self.xi = 0.0  # rad/s^2, the projection integrator's state (7a)
        self.s = 0.0
        self.kappa = 0.0
        self.a = 0.0

    def _terms(self, x1: float, x2: float) -> tuple[float, float]:
        if not self.exact:
            return self.tables.terms(x1, x2)
        md = self.model
        m = float(np.asarray(md.M(x1)))
        h = float(np.asarray(md.C(x1, x2))) * x2 + float(md.D) * x2 + float(np.asarray(md.R(x1)))
        return m, h

    def step(
        self, x1: float, x2: float, r1: float, r2: float, r3: float, z_hat: float = 0.0
    ) -> float:
        """Eq. 6a-6b with eta from 7a-7c; advances xi by one period."""
        e1 = x1 - r1
        e2 = x2 - r2
        s = self._w1 * e1 + self._w2 * e2
        xi = self.xi
        k = kappa(s, self._rho2, self._eps)
        a = -self._kp * e1 - self._kd * e2 + r3 - xi - k  # 6a with eta = -xi - kappa (7c)
        m, h = self._terms(x1, x2)
        tau = m * a + h + z_hat  # 6b
        self.xi = project(xi, self._dt_ki * s, self._rho1)
        self.s, self.kappa, self.a = s, k, a
        return tau
