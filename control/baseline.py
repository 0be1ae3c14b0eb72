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
from typing import Any, Literal, Protocol, cast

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


# --- the law about two axes: the 2-DoF twin (srm.twin.twin.Twin2D) ------------------------------
# x1 = (theta_a, theta_b) (rad), x2 their rates; eq. 6-7 per axis,
#
#     a_i = -k_P,i e1_i - k_D,i e2_i + r3_i + eta_i,  eta_i = -xi_i - kappa(s_i)   (6a, 7c)
#     tau = hat M(x1) a + hat C(x1, x2) x2 + hat D x2 + hat R(x1) + hat z          (6b), (2,)
#
# for i = a, b
#
# with hat M, hat C, hat D 2 x 2 and hat R, hat z 2-vectors; s_i, xi_i and kappa_i are the planar
# law's on each axis (7a-7b). Stacked as e = (e1_a, e1_b, e2_a, e2_b), the nominal error system is
# e' = A e with A = [[0, I], [-K_P, -K_D]] (K_P, K_D the 2 x 2 gain matrices, diagonal for per-axis
# gains); Theorem 1's Lyapunov equation is A^T P + P A = -Q with P, Q 4 x 4, and s = B^T P e with
# B = [0, I]^T. With the integrator, (e1, e2, xi) is a 6-state linear system (``integral_error_
# matrix_2d``). For diagonal gains and a Q that couples no axes, both are the planar ones per axis
# (``interleave_axes``).


def interleave_axes(xa: np.ndarray, xb: np.ndarray | None = None) -> np.ndarray:
    """The (2k, 2k) matrix of a stacked 2-axis state (q1_a, q1_b, q2_a, q2_b, ...) that acts as
    ``xa`` (k, k) on the a components and ``xb`` (default ``xa``) on the b components, with no
    coupling: X[2i + j, 2l + j] = x_j[i, l]. The planar A, P, Q of each axis -> the 2-D ones."""
    xa = np.asarray(xa, dtype=float)
    xb = xa if xb is None else np.asarray(xb, dtype=float)
    if xa.ndim != 2 or xa.shape[0] != xa.shape[1] or xb.shape != xa.shape:
        raise ValueError(
            f"interleave_axes needs two square matrices of one shape, got {xa.shape}, {xb.shape}"
        )
    k = xa.shape[0]
    out = np.zeros((2 * k, 2 * k))
    out[0::2, 0::2] = xa
    out[1::2, 1::2] = xb
    return out


def _gain_matrix(owner: str, name: str, value: Any) -> np.ndarray:
    """A gain as a 2 x 2 matrix: a number k -> k I, two numbers -> diag, or a 2 x 2 matrix."""
    g = np.asarray(value, dtype=float)
    finite = bool(np.all(np.isfinite(g)))
    if finite and g.ndim == 0:
        g = float(g) * np.eye(2)
    elif finite and g.shape == (2,):
        g = np.diag(g)
    if not finite or g.shape != (2, 2):
        raise ValueError(
            f"{owner}: {name} must be a finite number, two numbers (per axis) or a 2 x 2 matrix, "
            f"got {value!r}"
        )
    return g


def error_matrix_2d(k_P: Any, k_D: Any) -> np.ndarray:
    """A = [[0, I], [-K_P, -K_D]] (4, 4) of the nominal error dynamics of both axes, e' = A e,
    e = (e1_a, e1_b, e2_a, e2_b) (paper IV.A per axis). k_P, k_D: a number (both axes), two
    numbers (per axis) or 2 x 2 matrices."""
    kp = _gain_matrix("error_matrix_2d", "k_P", k_P)
    kd = _gain_matrix("error_matrix_2d", "k_D", k_D)
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -kp
    a[2:, 2:] = -kd
    return a


def solve_lyapunov(A: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
    """P = P^T > 0 with A^T P + P A = -Q (Q = Q^T > 0, default I): Theorem 1's Lyapunov equation
    for any size of A. ValueError when A is not Hurwitz (then no P > 0 exists) or Q is not
    symmetric positive definite."""
    a = np.asarray(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.all(np.isfinite(a)):
        raise ValueError(f"solve_lyapunov: A must be a finite square matrix, got shape {a.shape}")
    n = a.shape[0]
    q = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    if q.shape != (n, n) or not np.all(np.isfinite(q)):
        raise ValueError(f"solve_lyapunov: Q must be a finite {n} x {n} matrix, got {q.shape}")
    if not np.allclose(q, q.T) or np.linalg.eigvalsh(0.5 * (q + q.T)).min() <= 0:
        raise ValueError("solve_lyapunov: Q must be symmetric positive definite")
    growth = float(np.linalg.eigvals(a).real.max())
    if growth >= 0:
        raise ValueError(
            f"solve_lyapunov: A is not Hurwitz (largest eigenvalue real part {growth:.6g} >= 0 "
            "1/s): the error system is not asymptotically stable, no P > 0 exists"
        )
    # scipy solves A X + X A^H = Q; with A -> A^T and Q -> -Q this is A^T P + P A = -Q.
    p = scipy.linalg.solve_continuous_lyapunov(a.T, -q)
    p = 0.5 * (p + p.T)
    if np.linalg.eigvalsh(p).min() <= 0:  # cannot happen for a Hurwitz A; rounding guard
        raise ValueError("solve_lyapunov: the solution P is not positive definite")
    return p


def lyapunov_P_2d(k_P: Any, k_D: Any, Q: np.ndarray | None = None) -> np.ndarray:
    """P (4, 4) = P^T > 0 solving A^T P + P A + Q = 0 for A = ``error_matrix_2d(k_P, k_D)``, Q
    (4 x 4) defaulting to I: the vector form of ``lyapunov_P`` (paper IV.A, Theorem 1)."""
    return solve_lyapunov(error_matrix_2d(k_P, k_D), Q)


def sliding_matrices_2d(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(W1, W2) (2 x 2 each) with s = B^T P e = W1 e1 + W2 e2, B = [0, I]^T: the vector form of
    ``BaselineGains.s_weights`` for sliding = "lyapunov"."""
    p = np.asarray(P, dtype=float)
    if p.shape != (4, 4):
        raise ValueError(f"sliding_matrices_2d: P must be 4 x 4, got {p.shape}")
    return p[2:, :2].copy(), p[2:, 2:].copy()


def integral_error_matrix(gains: BaselineGains) -> np.ndarray:
    """The 3 x 3 linear error system with the integrator, state (e1, e2, xi) (rad, rad/s, rad/s^2):

        e1' = e2,  e2' = -k_P e1 - k_D e2 - xi,  xi' = k_I s = k_I (w1 e1 + w2 e2)

    i.e. eq. 6-7 on a plant the model knows exactly (hat z = z: x2' = a), with the projection
    (7a) inside its bounds and kappa (7b, bounded by rho2) left out. For the paper's s = e2 +
    lambda e1 its characteristic polynomial is p^3 + k_D p^2 + (k_P + k_I) p + k_I lambda:
    Hurwitz iff k_D (k_P + k_I) > k_I lambda (the paper's k_I = 4 and 10 both are; 10 barely)."""
    w1, w2 = gains.s_weights
    ki = float(gains.k_I)
    return np.array(
        [
            [0.0, 1.0, 0.0],
            [-float(gains.k_P), -float(gains.k_D), -1.0],
            [ki * w1, ki * w2, 0.0],
        ]
    )


def gain_pair(
    gains: BaselineGains | tuple[BaselineGains, BaselineGains] | None,
) -> tuple[BaselineGains, BaselineGains]:
    """(gains about a, gains about b): one ``BaselineGains`` for both axes, a pair, or None (the
    paper's defaults on both)."""
    if gains is None:
        g = BaselineGains()
        return g, g
    if isinstance(gains, BaselineGains):
        return gains, gains
    if (
        isinstance(gains, tuple)
        and len(gains) == 2
        and all(isinstance(g, BaselineGains) for g in gains)
    ):
        return gains[0], gains[1]
    raise ValueError(
        f"gains must be a BaselineGains, a pair (axis a, axis b) of them or None, got {gains!r}"
    )


def integral_error_matrix_2d(
    gains: BaselineGains | tuple[BaselineGains, BaselineGains] | None = None,
) -> np.ndarray:
    """The 6 x 6 linear error system of both axes with the integrators, state (e1, e2, xi) with
    each a 2-vector (a, b): ``integral_error_matrix`` per axis, stacked as ``interleave_axes``
    (e1' = e2, e2' = -K_P e1 - K_D e2 - xi, xi' = K_I (W1 e1 + W2 e2), all 2 x 2 diagonal)."""
    ga, gb = gain_pair(gains)
    return interleave_axes(integral_error_matrix(ga), integral_error_matrix(gb))


class DynamicsModel2D(Protocol):
    """hat M, hat D, hat R (optionally hat C) about both axes, duck-typed: ``M`` a (2, 2) matrix
    (kg m^2) or a callable x1 (2,) -> (2, 2); ``D`` a (2, 2) matrix (N m s/rad; a number or two:
    d I or diag); ``R(x1)`` -> (2,) (N m); ``C(x1, x2)`` -> (2, 2) (N m s/rad) with C x2 the
    centrifugal and Coriolis moment, where the model has one (else 0). ``srm.twin.reduction.
    Reduction2D`` (the 2-DoF twin's true reduction) is one; ``PerAxisModel2D`` another."""

    @property
    def M(self) -> Any: ...
    @property
    def D(self) -> Any: ...
    def R(self, x1: Any) -> Any: ...


@dataclass(frozen=True)
class PerAxisModel2D:
    """Two planar models (``DynamicsModel``) as the axes of a 2-D one, uncoupled:

        hat M(x1) = diag(M_a(theta_a), M_b(theta_b)),  hat C = diag(C_a(theta_a, x2_a), C_b(..)),
        hat D = diag(D_a, D_b),  hat R(x1) = (R_a(theta_a), R_b(theta_b))

    (e.g. axis a with the gravity offset of the planar twin's plane, axis b without). ``b`` None:
    the same model as ``a``. ``BaselineController2D`` runs the planar law on each axis with its
    model's tables (``ModelTables``): with identical axes it is the planar law, bit for bit."""

    a: DynamicsModel
    b: DynamicsModel | None = None

    def __post_init__(self) -> None:
        if self.b is None:
            object.__setattr__(self, "b", self.a)

    @property
    def axes(self) -> tuple[DynamicsModel, DynamicsModel]:
        return self.a, cast(DynamicsModel, self.b)

    def M(self, x1: Any) -> np.ndarray:
        x = _vector2("PerAxisModel2D.M", "x1", x1)
        return np.diag([float(np.asarray(m.M(v))) for m, v in zip(self.axes, x, strict=True)])

    def C(self, x1: Any, x2: Any) -> np.ndarray:
        x, v = _vector2("PerAxisModel2D.C", "x1", x1), _vector2("PerAxisModel2D.C", "x2", x2)
        return np.diag(
            [float(np.asarray(m.C(p, q))) for m, p, q in zip(self.axes, x, v, strict=True)]
        )

    @property
    def D(self) -> np.ndarray:
        return np.diag([float(m.D) for m in self.axes])

    def R(self, x1: Any) -> np.ndarray:
        x = _vector2("PerAxisModel2D.R", "x1", x1)
        return np.array([float(np.asarray(m.R(v))) for m, v in zip(self.axes, x, strict=True)])


def _vector2(owner: str, name: str, value: Any) -> tuple[float, float]:
    """Two finite floats from a 2-vector (a tuple, list or (2,) array)."""
    v = np.asarray(value, dtype=float)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}: {name} must be two finite numbers (a, b), got {value!r}")
    return float(v[0]), float(v[1])


class _UnitModel:
    """hat M = 1, hat C = hat D = hat R = 0: the planar law then returns its a (eq. 6a) as tau."""

    D = 0.0

    def M(self, x1: Any) -> Any:
        return np.ones_like(np.asarray(x1, dtype=float))

    def C(self, x1: Any, x2: Any) -> Any:
        return np.zeros_like(np.asarray(x1, dtype=float))

    def R(self, x1: Any) -> Any:
        return np.zeros_like(np.asarray(x1, dtype=float))


# m = 1 and c = d = r = 0 on a two-node grid: terms() = (1.0, 0.0) exactly, so tau = 1.0 a + 0.0
# + 0.0 = a exactly (eq. 6b with a unit model).
_UNIT_TABLES = ModelTables(
    x_min=-1.0, inv_h=0.5, m=(1.0, 1.0), c=(0.0, 0.0), d=0.0, r_table=(0.0, 0.0)
)


class BaselineController2D:
    """Stateful eq. 6-7 law about both axes at a fixed control rate: ``step`` -> tau (2,) (N m).

    Per axis the planar ``BaselineController`` runs eq. 6a and 7a-7c (the sliding variable, the
    projection integrator, kappa) with that axis' ``BaselineGains``. The model term 6b:

    - a ``PerAxisModel2D``: each axis' planar law with its model, tau_i = M_i a_i + C_i x2_i +
      D_i x2_i + R_i + hat z_i: with identical axes the planar law's numbers, bit for bit;
    - any other ``DynamicsModel2D`` (e.g. the 2-DoF twin's ``Reduction2D``): tau = hat M(x1) a +
      hat C(x1, x2) x2 + hat D x2 + hat R(x1) + hat z with the matrices evaluated at each step,
      a = (a_a, a_b) from each axis' law (the planar law on a unit model, which returns a).
    """

    def __init__(
        self,
        model: DynamicsModel2D | PerAxisModel2D,
        gains: BaselineGains | tuple[BaselineGains, BaselineGains] | None = None,
        *,
        rate: float = 25.0,
        exact: bool = False,
        tables: tuple[ModelTables, ModelTables] | None = None,
    ) -> None:
        """``gains``: one ``BaselineGains`` for both axes or a pair (a, b); None: the paper's.

        ``exact`` (a ``PerAxisModel2D``): each axis evaluates its model's own methods (the planar
        reference path). ``tables``: ``ModelTables.from_model`` of each axis, made once and
        shared between controllers (a ``PerAxisModel2D`` only)."""
        _check_positive("BaselineController2D", "rate", rate)
        self.gains = gain_pair(gains)
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.model = model
        self.per_axis = isinstance(model, PerAxisModel2D)
        if isinstance(model, PerAxisModel2D):
            ma, mb = model.axes
            if tables is None:
                ta = ModelTables.from_model(ma)
                tables = (ta, ta if mb is ma else ModelTables.from_model(mb))
            self.axes = tuple(
                BaselineController(m, g, rate=rate, exact=exact, tables=t)
                for m, g, t in zip(model.axes, self.gains, tables, strict=True)
            )
        else:
            if tables is not None:
                raise ValueError(
                    "BaselineController2D: tables are a PerAxisModel2D's (one per axis); a "
                    f"matrix model ({type(model).__name__}) is evaluated at each step"
                )
            self._check_model(model)
            self._D = _gain_matrix("BaselineController2D", "model.D", model.D)
            self._M_const = None if callable(model.M) else np.asarray(model.M, dtype=float)
            self._C = getattr(model, "C", None)
            unit = _UnitModel()
            self.axes = tuple(
                BaselineController(unit, g, rate=rate, tables=_UNIT_TABLES) for g in self.gains
            )
        self.reset()

    @staticmethod
    def _check_model(model: Any) -> None:
        for attr in ("M", "D", "R"):
            if not hasattr(model, attr):
                raise ValueError(
                    f"BaselineController2D: the model ({type(model).__name__}) has no {attr}; "
                    "it needs M (2 x 2 or x1 -> 2 x 2), D (2 x 2) and R(x1) -> (2,)"
                )
        x0 = np.zeros(2)
        m = np.asarray(model.M(x0) if callable(model.M) else model.M, dtype=float)
        if m.shape != (2, 2) or not np.all(np.isfinite(m)):
            raise ValueError(f"BaselineController2D: model.M must be 2 x 2 finite, got {m.shape}")
        _gain_matrix("BaselineController2D", "model.D", model.D)
        r = np.asarray(model.R(x0), dtype=float)
        if r.shape != (2,) or not np.all(np.isfinite(r)):
            raise ValueError(f"BaselineController2D: model.R(x1) must be (2,), got {r.shape}")

    def reset(self) -> None:
        """xi = 0 on both axes and cleared diagnostics."""
        for ax in self.axes:
            ax.reset()

    @property
    def xi(self) -> np.ndarray:
        """(xi_a, xi_b) (rad/s^2), the projection integrators' states (7a)."""
        return np.array([ax.xi for ax in self.axes])

    @property
    def s(self) -> np.ndarray:
        """(s_a, s_b), the sliding variables of the last step."""
        return np.array([ax.s for ax in self.axes])

    @property
    def kappa(self) -> np.ndarray:
        return np.array([ax.kappa for ax in self.axes])

    @property
    def a(self) -> np.ndarray:
        """(a_a, a_b) (rad/s^2), eq. 6a of the last step."""
        return np.array([ax.a for ax in self.axes])

    def step(self, x1: Any, x2: Any, r1: Any, r2: Any, r3: Any, z_hat: Any = None) -> np.ndarray:
        """Eq. 6a-6b with eta from 7a-7c about both axes; advances xi by one period. Every
        argument is a 2-vector (a, b): x1, r1 (rad), x2, r2 (rad/s), r3 (rad/s^2), hat z (N m;
        None: 0)."""
        za, zb = (0.0, 0.0) if z_hat is None else (float(z_hat[0]), float(z_hat[1]))
        ax_a, ax_b = self.axes
        x1a, x1b = float(x1[0]), float(x1[1])
        x2a, x2b = float(x2[0]), float(x2[1])
        if self.per_axis:
            ta = ax_a.step(x1a, x2a, float(r1[0]), float(r2[0]), float(r3[0]), za)
            tb = ax_b.step(x1b, x2b, float(r1[1]), float(r2[1]), float(r3[1]), zb)
            return np.array([ta, tb])
        aa = ax_a.step(x1a, x2a, float(r1[0]), float(r2[0]), float(r3[0]))
        ab = ax_b.step(x1b, x2b, float(r1[1]), float(r2[1]), float(r3[1]))
        md = self.model
        xv, vv = np.array([x1a, x1b]), np.array([x2a, x2b])
        m = self._M_const if self._M_const is not None else np.asarray(md.M(xv), dtype=float)
        h = self._D @ vv + np.asarray(md.R(xv), dtype=float)
        if self._C is not None:
            h = np.asarray(self._C(xv, vv), dtype=float) @ vv + h
        return m @ np.array([aa, ab]) + h + np.array([za, zb])
