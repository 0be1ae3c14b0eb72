"""What the closed loop drives: the twin through its API, or eq. 1 itself as a 1-DoF plant.

``TwinPlant``: the moment tau (N m) becomes the twin's command A = tau / gamma (bar).
``OneDofPlant``: M(x1) x2' = -(C + D) x2 - R(x1) - z + tau with M, C, D, R of a model and z the
twin's own hysteresis element on one joint, integrated by RK4 under a zero-order hold of tau.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar, cast

import numpy as np
from srm.control.baseline import DynamicsModel, ModelTables
from srm.twin.hysteresis import HysteresisElement, make_element


@dataclass(frozen=True)
class Sample:
    """One measurement: time (s), tip angle x1 (rad), rate x2 (rad/s)."""

    t: float
    x1: float
    x2: float


class Plant(Protocol):
    """What the loop drives: ``reset``/``step(tau)`` -> measurement; truth for evaluation only."""

    rate: float  # Hz, one step = one control period
    tau_limit: float  # N m, |tau| the actuator can apply

    def reset(self) -> Sample: ...
    def step(self, tau: float) -> Sample: ...
    def truth(self) -> tuple[float, float]: ...  # (true x1 (rad), true z (N m)), never for control


def bouc_wen(
    k_z: float, *, A: float = 1.0, beta: float = 0.5, gamma: float = 0.5, n: float = 1.0
) -> HysteresisElement:
    """The twin's Bouc-Wen element on one joint with the classic parameters (eq. 1c):

        z = k_z w,  dw/dx1 = A - |w|^n (gamma + beta sgn(dx1 w)),  |w| <= (A / (beta + gamma))^(1/n)

    i.e. the element's k_h = k_z, yield rotation q_y = 1 rad, b0 = gamma, b1 = beta, b2..b6 = 0.
    """
    row = [k_z, 1.0, A, n, gamma, beta, 0.0, 0.0, 0.0, 0.0, 0.0]
    return make_element("bouc_wen", np.array([row], dtype=float))


class OneDofPlant:
    """Eq. 1 on one joint, RK4 at ``substeps`` per control period.

    The plant's M, C, D, R are those of ``model`` (so a controller given the same model has perfect
    model knowledge). ``hysteresis`` is a one-joint element of ``srm.twin.hysteresis`` (e.g.
    ``bouc_wen``); like the twin, it is advanced along the angle's path after every substep and its
    moment z is held over the next one. ``lag`` (s) adds a first-order actuator lag; ``noise``
    (rad) Gaussian noise on the measured x1 (x2 is measured exactly unless ``rate_noise`` > 0,
    rad/s).
    """

    def __init__(
        self,
        model: DynamicsModel,
        *,
        hysteresis: HysteresisElement | None = None,
        rate: float = 25.0,
        substeps: int = 40,
        tau_limit: float = math.inf,
        lag: float = 0.0,
        noise: float = 0.0,
        rate_noise: float = 0.0,
        x0: tuple[float, float] | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        if not rate > 0 or substeps < 1 or not tau_limit > 0 or lag < 0:
            raise ValueError(
                "OneDofPlant needs rate > 0, substeps >= 1, tau_limit > 0, lag >= 0, got "
                f"{rate}, {substeps}, {tau_limit}, {lag}"
            )
        if (noise > 0 or rate_noise > 0) and rng is None:
            raise ValueError("OneDofPlant with measurement noise needs an rng (numpy Generator)")
        if hysteresis is not None and hysteresis.njoint != 1:
            raise ValueError(f"OneDofPlant needs a one-joint element, got {hysteresis.njoint}")
        self.tables = ModelTables.from_model(model)
        self.hysteresis = hysteresis
        self.rate = float(rate)
        self.substeps = int(substeps)
        self.h = 1.0 / (self.rate * self.substeps)
        self.tau_limit = float(tau_limit)
        self.lag = float(lag)
        self.noise, self.rate_noise = float(noise), float(rate_noise)
        self.rng = rng
        self.x0 = x0 if x0 is not None else (self.rest_angle(), 0.0)
        self.reset()

    def rest_angle(self) -> float:
        """x1 (rad) with R(x1) = 0: the unactuated, hysteresis-free rest (bisection on +-pi)."""
        lo, hi = -math.pi, math.pi
        f = lambda x: self.tables.terms(x, 0.0)[1]  # noqa: E731
        flo = f(lo)
        if flo * f(hi) > 0:
            return 0.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if (f(mid) > 0) == (flo > 0):
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def reset(self) -> Sample:
        self.x1, self.x2 = float(self.x0[0]), float(self.x0[1])
        self.tau_act = 0.0  # N m, the lagged actuator moment
        self.k = 0
        self._q = np.array([self.x1])
        if self.hysteresis is not None:
            self._state = self.hysteresis.reset(self._q)  # virgin: no hysteretic memory
        self._z = 0.0
        return self._measure()

    def z(self) -> float:
        """The hysteretic moment z (N m) acting now."""
        return self._z

    def truth(self) -> tuple[float, float]:
        return self.x1, self._z

    def _measure(self) -> Sample:
        x1, x2 = self.x1, self.x2
        if self.noise > 0:
            assert self.rng is not None  # __init__ requires an rng whenever noise > 0
            x1 += self.noise * float(self.rng.standard_normal())
        if self.rate_noise > 0:
            assert self.rng is not None  # __init__ requires an rng whenever rate_noise > 0
            x2 += self.rate_noise * float(self.rng.standard_normal())
        return Sample(self.k / self.rate, x1, x2)

    def _f(self, x1: float, x2: float, ta: float, z: float, tau: float) -> tuple[float, ...]:
        m, h = self.tables.terms(x1, x2)
        dta = (tau - ta) / self.lag if self.lag > 0 else 0.0
        applied = ta if self.lag > 0 else tau
        return x2, (applied - z - h) / m, dta

    def step(self, tau: float) -> Sample:
        """Hold tau (N m, clipped to +-tau_limit) for one period; RK4 substeps; then measure."""
        tau = max(-self.tau_limit, min(self.tau_limit, float(tau)))
        s = (self.x1, self.x2, self.tau_act)
        h = self.h
        el = self.hysteresis
        for _ in range(self.substeps):
            z = self._z
            k1 = self._f(*s, z, tau)
            # mypy cannot count a star-unpacked generator (three items here): call-arg ignores.
            k2 = self._f(  # type: ignore[call-arg]
                *(a + 0.5 * h * b for a, b in zip(s, k1, strict=True)), z, tau
            )
            k3 = self._f(  # type: ignore[call-arg]
                *(a + 0.5 * h * b for a, b in zip(s, k2, strict=True)), z, tau
            )
            k4 = self._f(  # type: ignore[call-arg]
                *(a + h * b for a, b in zip(s, k3, strict=True)), z, tau
            )
            s = cast(  # three items, one per state (x1, x2, tau_act)
                "tuple[float, float, float]",
                tuple(
                    a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                    for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
                ),
            )
            if el is not None:
                self._q[0] = s[0]
                el.advance(self._state, self._q)
                self._z = float(el.restoring_moment(self._state)[0])
        self.x1, self.x2, self.tau_act = s
        self.k += 1
        return self._measure()


SampleT = TypeVar("SampleT", Sample, "Sample2D")


class _TwinDriver(Generic[SampleT]):
    """A twin through its API, one axis or two: what ``TwinPlant`` and ``TwinPlant2D`` share. The
    moment tau becomes the subclass' ``command`` (clipped to +-command_limit bar per axis,
    divided by the lab's gain gamma); the twin's measurement and truth are read through."""

    _sample: Callable[[float, Any, Any], SampleT]  # Sample or Sample2D (t, x1, x2)

    def __init__(self, twin: object, command_limit: float | None) -> None:
        """``command_limit`` (bar, every axis) defaults to params.pneumatics.command_limit (eq.
        3-4's 2 bar)."""
        self.twin = twin
        p = twin.params  # type: ignore[attr-defined]
        self.rate = float(p.sensor.rate)
        limit = p.pneumatics.command_limit if command_limit is None else float(command_limit)
        if not limit > 0:
            raise ValueError(f"command_limit must be > 0 bar, got {limit}")
        self.command_limit = float(limit)

    def command(self, tau: Any) -> Any:
        raise NotImplementedError

    def reset(self) -> SampleT:
        m = self.twin.reset()  # type: ignore[attr-defined]
        return self._sample(m.t, m.x1, m.x2)

    def step(self, tau: Any) -> SampleT:
        m = self.twin.step(self.command(tau))  # type: ignore[attr-defined]
        return self._sample(m.t, m.x1, m.x2)

    def truth(self) -> tuple[Any, Any]:
        tr = self.twin.truth()  # type: ignore[attr-defined]
        return tr.x1, tr.z_true


class TwinPlant(_TwinDriver[Sample]):
    """The twin through its API: tau (N m) -> command A = tau / gamma (bar), clipped to a limit."""

    _sample = Sample

    def __init__(
        self, twin: object, *, command_limit: float | None = None, gamma: float | None = None
    ) -> None:
        """``command_limit`` (bar) defaults to params.pneumatics.command_limit (eq. 3-4's 2 bar).

        ``gamma`` (N m/bar) is the lab's gain, what it converts moments to commands with: the
        design value of its drawing. It defaults to the twin's nominal gain (its parameters'
        ``pneumatic_gain``; the plant's moment carries the ballooning gamma(p) on top). A study on
        a perturbed twin passes the nominal robot's gain, never the drawn twin's."""
        super().__init__(twin, command_limit)
        self.gamma = float(twin.gamma) if gamma is None else float(gamma)  # type: ignore[attr-defined]
        if not self.gamma > 0:
            raise ValueError(f"gamma must be > 0 N m/bar, got {self.gamma}")
        self.tau_limit = self.gamma * self.command_limit

    def command(self, tau: float) -> float:
        """The command A (bar) for the moment tau (N m): clipped, divided by gamma."""
        return max(-self.tau_limit, min(self.tau_limit, float(tau))) / self.gamma


# --- about two axes: the 2-DoF twin (srm.twin.twin.Twin2D) --------------------------------------
@dataclass(frozen=True)
class Sample2D:
    """One measurement of the 2-DoF plant: time (s), tip angles x1 = (theta_a, theta_b) (rad),
    their rates x2 (rad/s), each (2,)."""

    t: float
    x1: np.ndarray
    x2: np.ndarray


class Plant2D(Protocol):
    """What the 2-D loop drives: ``reset``/``step(tau (2,))`` -> measurement; truth for scoring
    only. ``tau_limit`` (2,): |tau_i| each axis' actuator can apply (N m)."""

    rate: float  # Hz, one step = one control period
    tau_limit: np.ndarray  # N m, (2,)

    def reset(self) -> Sample2D: ...
    def step(self, tau: np.ndarray) -> Sample2D: ...
    def truth(self) -> tuple[np.ndarray, np.ndarray]: ...  # (true x1 (2,) rad, true z (2,) N m)


def _two_positive(name: str, value: object, unit: str) -> np.ndarray:
    """A number (both axes) or two, each finite and > 0, as (2,)."""
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(2, float(v))
    if v.shape != (2,) or not np.all(np.isfinite(v)) or not np.all(v > 0):
        raise ValueError(
            f"{name} must be a finite number > 0 {unit} or two of them (axes a, b), got {value!r}"
        )
    return v


class TwinPlant2D(_TwinDriver[Sample2D]):
    """The 2-DoF twin (``Twin2D``) through its API: tau (2,) (N m) -> the command (A_a, A_b) =
    (tau_a / gamma_a, tau_b / gamma_b) (bar), each axis clipped to +-command_limit as
    ``TwinPlant`` clips the planar command (the box of eq. 3-4's [-2, 2] bar per axis; the twin's
    groups then saturate where the allocation asks more than the regulators' range)."""

    _sample = Sample2D

    def __init__(
        self, twin: object, *, command_limit: float | None = None, gamma: object | None = None
    ) -> None:
        """``command_limit`` (bar, both axes) defaults to params.pneumatics.command_limit.

        ``gamma`` (N m/bar, a number or one per axis) is the lab's gain, as ``TwinPlant``'s: it
        defaults to the twin's nominal gain per axis (``Twin2D.gamma``)."""
        twin_gamma = getattr(twin, "gamma", None)
        if twin_gamma is None or np.shape(twin_gamma) != (2,):
            raise ValueError(
                f"TwinPlant2D needs a 2-DoF twin (Twin2D, gamma per axis (2,)), got "
                f"{type(twin).__name__} with gamma {twin_gamma!r}; a planar Twin: TwinPlant"
            )
        super().__init__(twin, command_limit)
        self.gamma = _two_positive("gamma", twin_gamma if gamma is None else gamma, "N m/bar")
        self.tau_limit = self.gamma * self.command_limit
        # the planar TwinPlant's arithmetic per axis, in Python floats
        self._lim = (float(self.tau_limit[0]), float(self.tau_limit[1]))
        self._gam = (float(self.gamma[0]), float(self.gamma[1]))

    def command(self, tau: np.ndarray) -> np.ndarray:
        """The command (A_a, A_b) (bar) for the moments tau (2,): clipped, divided by gamma."""
        out = np.empty(2)
        for i in (0, 1):
            lim = self._lim[i]
            out[i] = max(-lim, min(lim, float(tau[i]))) / self._gam[i]
        return out


class PairPlant2D:
    """Two planar plants (``Plant``) as the axes of an uncoupled 2-DoF plant: axis i is driven
    with tau_i and measured as itself (e.g. two ``OneDofPlant``: eq. 1 per axis). The 2-D loop on
    it runs each axis' planar loop."""

    def __init__(self, a: Plant, b: Plant) -> None:
        if a is b:
            raise ValueError("PairPlant2D needs two plant objects (one state each), got one twice")
        if not math.isclose(a.rate, b.rate):
            raise ValueError(f"the axes' plants must share one rate, got {a.rate} and {b.rate} Hz")
        self.a, self.b = a, b
        self.rate = float(a.rate)
        self.tau_limit = np.array([a.tau_limit, b.tau_limit], dtype=float)

    @staticmethod
    def _join(ma: Sample, mb: Sample) -> Sample2D:
        return Sample2D(ma.t, np.array([ma.x1, mb.x1]), np.array([ma.x2, mb.x2]))

    def reset(self) -> Sample2D:
        return self._join(self.a.reset(), self.b.reset())

    def step(self, tau: np.ndarray) -> Sample2D:
        return self._join(self.a.step(float(tau[0])), self.b.step(float(tau[1])))

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        (xa, za), (xb, zb) = self.a.truth(), self.b.truth()
        return np.array([xa, xb]), np.array([za, zb])
