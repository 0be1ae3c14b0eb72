"""Run a controller against a plant at the control rate and return the time histories.

Plants: the twin through its API (``TwinPlant``: the moment tau becomes the command A = tau / gamma
in bar) or ``OneDofPlant``, eq. 1 itself: a 1-DoF model (hat M, hat C, hat D, hat R from a
``PlantModel``) with a Bouc-Wen hysteresis moment z, integrated by RK4 under a zero-order hold.

Timing per sample k: measure (x1_k, x2_k); hat z_k from (x1_k, x2_k, tau_{k-1}); tau_k by eq. 6;
clip to the actuator range; hold tau_k over [t_k, t_{k+1}].
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.linalg
from srm.control.baseline import BaselineController, BaselineGains, DynamicsModel, ModelTables
from srm.control.estimators import Estimator, OracleEstimator, ZeroEstimator
from srm.control.multimodal import MultiModalEstimator
from srm.control.references import Reference
from srm.twin.twin import SimulationDiverged

SCHEMES = ("baseline", "low_omega", "high_omega", "multi_modal")  # the paper's four (Section V)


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


# ---------------------------------------------------------------------------------------------
# The controller: baseline law + a hat z source


class TrackingController:
    """Eq. 6-7 with hat z from ``estimator`` (zero: baseline; LSTM; multi-modal; test oracle)."""

    def __init__(
        self, baseline: BaselineController, estimator: Estimator, *, name: str = ""
    ) -> None:
        self.baseline = baseline
        self.estimator = estimator
        self.name = name or estimator.name
        self.rate = baseline.rate
        self.reset()

    def reset(self) -> None:
        self.baseline.reset()
        self.estimator.reset()
        self.z_hat = 0.0

    def step(
        self, t: float, x1: float, x2: float, r1: float, r2: float, r3: float, tau_prev: float
    ) -> float:
        """tau_k (N m) from sample k's measurement, reference and the previous applied moment."""
        z = self.estimator.step(x1, x2, tau_prev)
        self.z_hat = z
        return self.baseline.step(t, x1, x2, r1, r2, r3, z)


def make_controller(
    scheme: str,
    model: DynamicsModel,
    *,
    gains: BaselineGains | None = None,
    rate: float = 25.0,
    estimators: Mapping[str, Estimator] | None = None,
    reference: Reference | None = None,
    causal: bool = False,
) -> TrackingController:
    """One of SCHEMES: "baseline", "low_omega", "high_omega" (single LSTM) or "multi_modal".

    ``estimators`` maps "low_omega"/"high_omega" to estimators; "multi_modal" also needs the
    ``reference`` to classify (offline by default, ``causal=True`` for the online variant).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    est = dict(estimators or {})
    base = BaselineController(model, gains, rate=rate)

    def need(name: str) -> Estimator:
        if name not in est:
            raise ValueError(f"scheme {scheme!r} needs an estimator {name!r}; given {sorted(est)}")
        return est[name]

    if scheme == "baseline":
        z: Estimator = ZeroEstimator()
    elif scheme in ("low_omega", "high_omega"):
        z = need(scheme)
    else:
        if reference is None:
            raise ValueError("scheme 'multi_modal' needs the reference to classify")
        if reference.rate != rate:
            raise ValueError(f"reference rate {reference.rate} Hz != control rate {rate} Hz")
        z = MultiModalEstimator.from_reference(
            need("low_omega"), need("high_omega"), reference, causal=causal
        )
    return TrackingController(base, z, name=scheme)


# ---------------------------------------------------------------------------------------------
# Plants


@dataclass(frozen=True)
class BoucWen:
    """z = k_z w, w' = A x2 - beta |x2| |w|^(n-1) w - gamma x2 |w|^n (classic Bouc-Wen, eq. 1c)."""

    k_z: float  # N m/rad, hysteretic stiffness
    A: float = 1.0
    beta: float = 0.5
    gamma: float = 0.5
    n: float = 1.0

    def __post_init__(self) -> None:
        if not (self.k_z >= 0 and self.A > 0 and self.n >= 1 and self.beta + self.gamma > 0):
            raise ValueError(
                "BoucWen needs k_z >= 0, A > 0, n >= 1, beta + gamma > 0, got "
                f"k_z={self.k_z}, A={self.A}, n={self.n}, beta={self.beta}, gamma={self.gamma}"
            )

    @property
    def w_max(self) -> float:
        """rad, the bound |w| <= (A / (beta + gamma))^(1/n) of the loop."""
        return (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)

    def rate(self, w: float, x2: float) -> float:
        """w' (rad/s)."""
        aw = abs(w)
        pw = aw ** (self.n - 1.0)
        return self.A * x2 - self.beta * abs(x2) * pw * w - self.gamma * x2 * pw * aw


class OneDofPlant:
    """Eq. 1: M(x1) x2' = -(C + D) x2 - R(x1) - z + tau, z by Bouc-Wen; RK4 at ``substeps``/period.

    The plant's M, C, D, R are those of ``model`` (so a controller given the same model has perfect
    model knowledge). ``lag`` (s) adds a first-order actuator lag; ``noise`` (rad) Gaussian noise on
    the measured x1 (x2 is measured exactly unless ``rate_noise`` > 0, rad/s).
    """

    def __init__(
        self,
        model: DynamicsModel,
        *,
        hysteresis: BoucWen | None = None,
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
        self.w = 0.0  # Bouc-Wen state (rad): virgin
        self.tau_act = 0.0  # N m, the lagged actuator moment
        self.k = 0
        return self._measure()

    def z(self) -> float:
        return self.hysteresis.k_z * self.w if self.hysteresis is not None else 0.0

    def truth(self) -> tuple[float, float]:
        return self.x1, self.z()

    def _measure(self) -> Sample:
        x1, x2 = self.x1, self.x2
        if self.noise > 0:
            x1 += self.noise * float(self.rng.standard_normal())
        if self.rate_noise > 0:
            x2 += self.rate_noise * float(self.rng.standard_normal())
        return Sample(self.k / self.rate, x1, x2)

    def _f(self, x1: float, x2: float, w: float, ta: float, tau: float) -> tuple[float, ...]:
        m, h = self.tables.terms(x1, x2)
        bw = self.hysteresis
        z = bw.k_z * w if bw is not None else 0.0
        dw = bw.rate(w, x2) if bw is not None else 0.0
        dta = (tau - ta) / self.lag if self.lag > 0 else 0.0
        applied = ta if self.lag > 0 else tau
        return x2, (applied - z - h) / m, dw, dta

    def step(self, tau: float) -> Sample:
        """Hold tau (N m, clipped to +-tau_limit) for one period; RK4 substeps; then measure."""
        tau = max(-self.tau_limit, min(self.tau_limit, float(tau)))
        s = (self.x1, self.x2, self.w, self.tau_act)
        h = self.h
        for _ in range(self.substeps):
            k1 = self._f(*s, tau)
            k2 = self._f(*(a + 0.5 * h * b for a, b in zip(s, k1, strict=True)), tau)
            k3 = self._f(*(a + 0.5 * h * b for a, b in zip(s, k2, strict=True)), tau)
            k4 = self._f(*(a + h * b for a, b in zip(s, k3, strict=True)), tau)
            s = tuple(
                a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
            )
        self.x1, self.x2, self.w, self.tau_act = s
        self.k += 1
        return self._measure()


class TwinPlant:
    """The twin through its API: tau (N m) -> command A = tau / gamma (bar), clipped to a limit."""

    def __init__(self, twin: object, *, command_limit: float | None = None) -> None:
        """``command_limit`` (bar) defaults to params.pneumatics.command_limit (eq. 3-4's 2 bar)."""
        self.twin = twin
        p = twin.params  # type: ignore[attr-defined]
        self.rate = float(p.sensor.rate)
        limit = p.pneumatics.command_limit if command_limit is None else float(command_limit)
        if not limit > 0:
            raise ValueError(f"command_limit must be > 0 bar, got {limit}")
        self.gamma = float(twin.gamma)  # type: ignore[attr-defined]
        self.tau_limit = self.gamma * limit

    def reset(self) -> Sample:
        m = self.twin.reset()  # type: ignore[attr-defined]
        return Sample(m.t, m.x1, m.x2)

    def step(self, tau: float) -> Sample:
        a = max(-self.tau_limit, min(self.tau_limit, float(tau))) / self.gamma
        m = self.twin.step(a)  # type: ignore[attr-defined]
        return Sample(m.t, m.x1, m.x2)

    def truth(self) -> tuple[float, float]:
        tr = self.twin.truth()  # type: ignore[attr-defined]
        return tr.x1, tr.z_true


def oracle_for(plant: Plant) -> OracleEstimator:
    """TEST ONLY: an oracle hat z reading the plant's true z at the current sample."""
    return OracleEstimator(lambda: plant.truth()[1])


# ---------------------------------------------------------------------------------------------
# The loop


@dataclass(frozen=True)
class ClosedLoopResult:
    """Time histories (n,) of one closed-loop run; ``diverged`` if it stopped early."""

    scheme: str
    rate: float  # Hz
    t: np.ndarray  # s
    r1: np.ndarray  # rad
    x1: np.ndarray  # rad, measured
    x2: np.ndarray  # rad/s, measured
    x1_true: np.ndarray  # rad
    z_true: np.ndarray  # N m
    z_hat: np.ndarray  # N m
    tau: np.ndarray  # N m, the law's output
    tau_applied: np.ndarray  # N m, after the actuator limit
    xi: np.ndarray  # rad/s^2, integrator state used at the sample
    s: np.ndarray  # sliding variable
    mode: np.ndarray  # active mode (-1 for single-modal schemes)
    diverged: bool = False
    segments: tuple = field(default=())

    @property
    def error(self) -> np.ndarray:
        """Tracking error e1 = x1_true - r1 (rad)."""
        return self.x1_true - self.r1

    def rmse(self, segment: str | None = None, *, measured: bool = False) -> float:
        """RMSE (rad) of x1 - r1 over a named segment of the reference (None/"all": all)."""
        x = self.x1 if measured else self.x1_true
        sel = slice(None)
        if segment not in (None, "all"):
            match = [s for s in self.segments if s.name == segment]
            if not match:
                raise KeyError(f"no segment {segment!r}")
            sel = match[0].slice
        e = x[sel] - self.r1[sel]
        return float(np.sqrt(np.mean(e**2)))

    @property
    def saturated_fraction(self) -> float:
        return float(np.mean(self.tau != self.tau_applied)) if self.tau.size else 0.0


def run_closed_loop(
    plant: Plant,
    controller: TrackingController,
    reference: Reference,
    *,
    abort_angle: float = math.pi,
) -> ClosedLoopResult:
    """Drive ``plant`` with ``controller`` along ``reference`` (one sample per control period).

    Stops early with ``diverged=True`` if |x1| exceeds ``abort_angle`` (rad) or tau is non-finite.
    """
    if not math.isclose(plant.rate, reference.rate) or not math.isclose(
        controller.rate, reference.rate
    ):
        raise ValueError(
            f"plant ({plant.rate} Hz), controller ({controller.rate} Hz) and reference "
            f"({reference.rate} Hz) must share one rate"
        )
    n = reference.n
    cols = {k: np.full(n, np.nan) for k in ("t", "x1", "x2", "x1t", "zt", "zh", "tau", "ta", "xi")}
    cols["s"] = np.full(n, np.nan)
    mode = np.full(n, -1, dtype=np.int8)
    r1, r2, r3 = reference.r1.tolist(), reference.r2.tolist(), reference.r3.tolist()
    lim = plant.tau_limit
    controller.reset()
    m = plant.reset()
    tau_prev = 0.0
    diverged = False
    est = controller.estimator
    base = controller.baseline
    done = 0
    for k in range(n):
        t = k / reference.rate
        xi = base.xi
        tau = controller.step(t, m.x1, m.x2, r1[k], r2[k], r3[k], tau_prev)
        x1t, zt = plant.truth()
        applied = max(-lim, min(lim, tau))
        cols["t"][k], cols["x1"][k], cols["x2"][k] = t, m.x1, m.x2
        cols["x1t"][k], cols["zt"][k], cols["zh"][k] = x1t, zt, controller.z_hat
        cols["tau"][k], cols["ta"][k], cols["xi"][k], cols["s"][k] = tau, applied, xi, base.s
        if isinstance(est, MultiModalEstimator):
            mode[k] = est.active
        done = k + 1
        if not math.isfinite(tau) or abs(x1t) > abort_angle:
            diverged = True
            break
        try:
            m = plant.step(applied)
        except SimulationDiverged:  # the twin restored its last good state: end the run here
            diverged = True
            break
        tau_prev = applied
    cut = slice(0, done)
    return ClosedLoopResult(
        scheme=controller.name,
        rate=reference.rate,
        t=cols["t"][cut],
        r1=reference.r1[cut].copy(),
        x1=cols["x1"][cut],
        x2=cols["x2"][cut],
        x1_true=cols["x1t"][cut],
        z_true=cols["zt"][cut],
        z_hat=cols["zh"][cut],
        tau=cols["tau"][cut],
        tau_applied=cols["ta"][cut],
        xi=cols["xi"][cut],
        s=cols["s"][cut],
        mode=mode[cut],
        diverged=diverged,
        segments=reference.segments,
    )


# ---------------------------------------------------------------------------------------------
# Are the paper's gains stable at the sensor rate? (issue 5, item 5)


@dataclass(frozen=True)
class StabilityCheck:
    """A set-point hold on the twin under the baseline law: does the error contract or grow?"""

    rate: float  # Hz, control = sensor rate
    k_I: float
    scheme: str  # "baseline" (hat z = 0) or "oracle" (hat z = true z: perfect knowledge)
    stable: bool
    early_max_error: float  # rad, max |e1| over the second quarter of the hold
    late_max_error: float  # rad, max |e1| over the last quarter
    saturated_fraction: float
    diverged: bool


def setpoint_stability_on_twin(
    rate: float,
    *,
    params: object | None = None,
    k_I: float = 4.0,
    level: float = 0.3,
    hold: float = 20.0,
    oracle: bool = False,
    seed: int = 0,
    contraction: float = 0.8,
    band: float = 0.02,
) -> StabilityCheck:
    """Paper gains (Section V) holding a set point on a noise-free twin sensed at ``rate`` Hz.

    The twin is built with ``params.replace(sensor={"rate": rate, "angle_noise": 0})`` (noise off
    so that only the loop's own dynamics show); the controller uses the twin's true CC reduction
    as its model (perfect identification: the stability of the gains, not of a model error) and
    hat z = 0 (baseline) or the true z (``oracle``, test/diagnostic only). Stable: the run
    finishes and max |e1| over the last quarter is below ``contraction`` x that over the second
    quarter, or inside the settling band ``band`` x |level| (converged; 2 %: the usual settling
    band). The band, not a contraction, decides once the loop has converged early: kappa (eq. 7b,
    a relay of size rho2 once |s| > eps) sampled at the control rate leaves a bounded limit cycle
    of about 1-2 mrad on the default twin, which no longer shrinks.
    """
    from srm.twin.params import load_params
    from srm.twin.twin import SimulationDiverged, Twin

    base = params if params is not None else load_params()
    p = base.replace(sensor={"rate": float(rate), "angle_noise": 0.0})  # type: ignore[attr-defined]
    twin = Twin(p, seed=seed)
    plant = TwinPlant(twin)
    ref = _step_hold(level, hold, rate)
    est: Estimator = oracle_for(plant) if oracle else ZeroEstimator()
    ctl = TrackingController(
        BaselineController(twin.reduction, BaselineGains(k_I=k_I), rate=rate), est
    )
    try:
        res = run_closed_loop(plant, ctl, ref)
        diverged = res.diverged
    except SimulationDiverged:
        diverged, res = True, None
    name = "oracle" if oracle else "baseline"
    if diverged or res is None:
        return StabilityCheck(float(rate), k_I, name, False, math.inf, math.inf, 1.0, True)
    e = np.abs(res.error)
    q = e.size // 4
    early, late = float(e[q : 2 * q].max()), float(e[3 * q :].max())
    stable = late < contraction * early or late < band * abs(level)
    return StabilityCheck(
        float(rate), k_I, name, bool(stable), early, late, res.saturated_fraction, False
    )


def _step_hold(level: float, hold: float, rate: float) -> Reference:
    from srm.control.references import step_reference

    return step_reference([level], dwell=hold, rate=rate)


def lowest_stable_rate(
    rates: tuple[float, ...] = (10.0, 12.5, 20.0, 25.0, 40.0, 50.0, 100.0, 200.0, 500.0, 1000.0),
    **kwargs: object,
) -> tuple[float | None, tuple[StabilityCheck, ...]]:
    """The lowest of ``rates`` (Hz, each with 1/(rate x timestep) whole) at which the paper's gains
    hold a set point stably on the twin, for k_I = 4 and 10, baseline and oracle alike; and all
    the checks made."""
    checks = []
    found = None
    for rate in sorted(rates):
        here = [
            setpoint_stability_on_twin(rate, k_I=k_i, oracle=o, **kwargs)  # type: ignore[arg-type]
            for k_i in (4.0, 10.0)
            for o in (False, True)
        ]
        checks.extend(here)
        if found is None and all(c.stable for c in here):
            found = rate
    return found, tuple(checks)


def linearised_loop_spectral_radius(
    rate: float,
    *,
    inertia: float,
    stiffness: float,
    damping: float,
    regulator_lag: float = 0.0,
    velocity_cutoff: float | None = None,
    gains: BaselineGains | None = None,
    model_stiffness: float | None = None,
    model_inertia: float | None = None,
) -> float:
    """Largest |eigenvalue| of the sampled loop: 1-DoF M x'' + D x' + K x = tau_act, a first-order
    regulator lag tau_act' = (tau - tau_act) / lag, ZOH at ``rate``, x2 by the twin's causal dirty
    derivative (corner ``velocity_cutoff`` Hz; None: the exact rate), and eq. 6-7 with the paper's
    s = e2 + lambda e1 (kappa left out: it is bounded by rho2). < 1: locally stable.

    hat M, hat K default to the plant's (perfect knowledge); hysteresis is left out (linear).
    """
    g = gains if gains is not None else BaselineGains()
    m, k, d = float(inertia), float(stiffness), float(damping)
    km = k if model_stiffness is None else float(model_stiffness)
    mm = m if model_inertia is None else float(model_inertia)
    dt = 1.0 / float(rate)
    if regulator_lag > 0:
        ac = np.array([[0, 1, 0], [-k / m, -d / m, 1 / m], [0, 0, -1 / regulator_lag]])
        bc = np.array([[0.0], [0.0], [1 / regulator_lag]])
    else:
        ac = np.array([[0, 1], [-k / m, -d / m]])
        bc = np.array([[0.0], [1 / m]])
    n = ac.shape[0]
    big = scipy.linalg.expm(np.block([[ac, bc], [np.zeros((1, n + 1))]]) * dt)
    ad, bd = big[:n, :n], big[:n, n:]
    # state: [plant (n), x1 at k-1, x2 estimate at k-1, xi]
    size = n + 3
    x1row = np.zeros(size)
    x1row[0] = 1.0
    if velocity_cutoff is None:
        vrow = np.zeros(size)
        vrow[1] = 1.0
    else:
        alpha = math.exp(-2.0 * math.pi * float(velocity_cutoff) * dt)
        vrow = np.zeros(size)
        vrow[0], vrow[n], vrow[n + 1] = (1 - alpha) / dt, -(1 - alpha) / dt, alpha
    xirow = np.zeros(size)
    xirow[n + 2] = 1.0
    w1, w2 = g.s_weights
    urow = mm * (-g.k_P * x1row - g.k_D * vrow - xirow) + d * vrow + km * x1row
    a = np.zeros((size, size))
    a[:n] = bd @ urow[None, :]
    a[:n, :n] += ad
    a[n] = x1row
    a[n + 1] = vrow
    a[n + 2] = xirow + dt * g.k_I * (w1 * x1row + w2 * vrow)
    return float(np.abs(np.linalg.eigvals(a)).max())


@dataclass(frozen=True)
class RateFinding:
    """The measured answer to "are the paper's gains stable on the twin at 25 Hz?"."""

    stable_at_sensor_rate: bool
    sensor_rate: float  # Hz
    lowest_stable_rate_tested: float  # Hz
    rates_tested: tuple[float, ...]  # Hz
    recommended_control_rate: float  # Hz, the experiments' default
    spectral_radius_25hz: float  # of the linearised loop with the default parameters
    note: str


def paper_gains_rate_finding() -> RateFinding:
    """The finding for models/srm.toml (measured with ``lowest_stable_rate`` on the twin).

    Re-measured on the 100 mm rod (E = 5e5 Pa, hysteretic stiffness 0.25 E I, 20 ms regulators).
    With k_P = 1e3, k_D = 1, rho1 = 1e3, rho2 = 1, s = e2 + 100 e1 and k_I = 4 or 10, a 0.3 rad set
    point held for 20 s on the noise-free twin is held at every tested rate (10, 12.5, 20, 25,
    50 Hz), baseline and oracle alike. At 25 Hz, k_I = 4: max |e1| 0.011 rad over 5-10 s ->
    0.0013 rad over 15-20 s with hat z = 0; with the oracle 5e-4 -> 1.5e-3 rad, and k_I = 10
    2.7e-3 -> 2.3e-3 rad (baseline). Those last errors no longer shrink: the loop has converged
    within about 5 s into a bounded limit cycle of 1-2 mrad that kappa (eq. 7b, a relay of size
    rho2 sampled at 25 Hz) keeps up; with kappa switched off (rho2 -> 0) the same runs contract
    to below 1e-5 rad (oracle) and at 0.986 per sample (baseline). Hence the 2 % settling band of
    ``setpoint_stability_on_twin``. On the combined reference (paper Fig. 6), with the twin's true
    reduction as the model, the paper's law runs bounded without saturating: baseline RMSE
    0.085 rad (k_I = 4) and 0.066 rad (k_I = 10), the oracle 0.030 and 0.027 rad, max |tau|
    0.0141 N m of the 0.0149 N m limit; likewise with a 5 or 50 ms regulator lag instead of 20.

    The feedback now matters: K/M = 1.49e3 1/s^2 (K = E I / L = 0.0129 N m/rad, M = 8.67e-6
    kg m^2) is of the order of k_P = 1e3 (on the 60 mm rod K/M = 7e3 made the feedback moment
    small beside the cancelled R(x1)). The linearised sampled loop has spectral radius 0.984 at
    25 Hz (0.984 with no regulator lag, 0.983 with 50 ms; 0.959 at 10 Hz, 0.992 at 50 Hz), set by
    the slow integral pole (time constant about 2.4 s); the rod's own pair near 38.7 rad/s sits at
    |z| = 0.75. It loses stability for model errors: hat K > 1.66 K (the over-cancelled spring,
    (hat K - K) / M, outweighs k_P: net negative stiffness) or hat M > 1.63 M (the feedback, scaled
    by hat M / M, drives the 38.7 rad/s pair out of the unit circle; on the 60 mm rod it took
    hat M > 20 M). The experiments keep the sensor rate, 25 Hz, as the control rate.
    """
    return RateFinding(
        stable_at_sensor_rate=True,
        sensor_rate=25.0,
        lowest_stable_rate_tested=10.0,
        rates_tested=(10.0, 12.5, 20.0, 25.0, 50.0),
        recommended_control_rate=25.0,
        spectral_radius_25hz=0.984,
        note=(
            "paper gains hold a set point on the twin at the 25 Hz sensor rate (into a 1-2 mrad "
            "kappa limit cycle); unstable for hat K > 1.66 K or hat M > 1.63 M; no higher rate "
            "needed"
        ),
    )


def time_controller_step(
    controller: TrackingController, reference: Reference, *, repeats: int = 5
) -> float:
    """Wall time of one control step (us, best of ``repeats`` passes over ``reference``).

    Fed the reference plus a 0.01 rad offset as the measurement, so every branch of the law runs;
    for ``srm bench`` (measured, never asserted).
    """
    r1, r2, r3 = reference.r1.tolist(), reference.r2.tolist(), reference.r3.tolist()
    x1 = [v + 0.01 for v in r1]
    dt = 1.0 / reference.rate
    best = math.inf
    for _ in range(max(1, repeats)):
        controller.reset()
        step = controller.step
        t0 = time.perf_counter()
        for k in range(reference.n):
            step(k * dt, x1[k], r2[k], r1[k], r2[k], r3[k], 1e-3)
        best = min(best, (time.perf_counter() - t0) / reference.n)
    return best * 1e6
