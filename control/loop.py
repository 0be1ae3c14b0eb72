"""Run a controller against a plant at the control rate and return the time histories.

Per sample k: measure (x1_k, x2_k); tau_k from the controller (hat z_k from x1_k, x2_k and
tau_{k-1}, then eq. 6); clip to the actuator range; hold tau_k over [t_k, t_{k+1}].

``run_closed_loop_2d`` is the same loop about both axes of the 2-DoF twin (x1, x2, tau (2,) each),
scored per axis and as the tip-angle distance sqrt(mean |x1 - r1|^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from srm.control.controller import TrackingController, TrackingController2D
from srm.control.multimodal import MultiModalEstimator
from srm.control.plants import Plant, Plant2D
from srm.control.references import Reference, Reference2D, segment_mask
from srm.twin.twin import SimulationDiverged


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
    r1_commanded: np.ndarray | None = None  # rad, the reference as commanded; None: r1

    @property
    def error(self) -> np.ndarray:
        """Tracking error e1 = x1_true - r1 (rad), against the smoothed reference the law uses."""
        return self.x1_true - self.r1

    def rmse(
        self, segment: str | None = None, *, measured: bool = True, commanded: bool = True
    ) -> float:
        """RMSE (rad) over a named segment (None/"all": all). The defaults are the paper's
        measurement: the sensor's x1 against the reference as commanded (raw steps);
        ``measured=False`` takes the twin's true x1, ``commanded=False`` the smoothed r1."""
        x = self.x1 if measured else self.x1_true
        r = self.r1_commanded if commanded and self.r1_commanded is not None else self.r1
        sel = segment_mask(self.segments, x.size, segment)  # every segment of that name
        e = x[sel] - r[sel]
        return float(np.sqrt(np.mean(e**2)))

    def scores(self, segment: str | None = None) -> dict[str, float]:
        """The primary RMSE (sensor x1 against the command) and, beside it, the two that each
        change one thing: the true x1 against the command, the sensor x1 against the smoothed
        reference (rad)."""
        return {
            "rmse": self.rmse(segment),
            "rmse_true_x1": self.rmse(segment, measured=False),
            "rmse_smoothed_reference": self.rmse(segment, commanded=False),
        }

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

    Stops early with ``diverged=True`` if |x1| exceeds ``abort_angle`` (rad), tau is non-finite,
    or the plant raises ``SimulationDiverged`` (the twin then holds its last good state).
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
        tau = controller.step(m.x1, m.x2, r1[k], r2[k], r3[k], tau_prev)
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
        except SimulationDiverged:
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
        r1_commanded=None if reference.commanded is None else reference.commanded[cut].copy(),
    )


@dataclass(frozen=True)
class ClosedLoopResult2D:
    """Time histories of one closed-loop run about both axes: (n,) for t, (n, 2) for the rest
    (column 0 axis a, column 1 axis b); ``diverged`` if it stopped early."""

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
    tau_applied: np.ndarray  # N m, after the actuator limits
    xi: np.ndarray  # rad/s^2, integrator states used at the sample
    s: np.ndarray  # sliding variables
    diverged: bool = False
    segments: tuple = field(default=())
    r1_commanded: np.ndarray | None = None  # rad, the reference as commanded; None: r1

    @property
    def error(self) -> np.ndarray:
        """Tracking errors e1 = x1_true - r1 (rad), (n, 2), against the smoothed reference."""
        return self.x1_true - self.r1

    def rmse(
        self,
        segment: str | None = None,
        *,
        measured: bool = True,
        commanded: bool = True,
        axis: int | None = None,
    ) -> float:
        """RMSE (rad) over a named segment (None/"all": all). ``axis`` None: the tip-angle
        distance sqrt(mean(|x1 - r1|^2)) (|.| the 2-norm: the hypot of the axes' RMSEs); 0 or 1:
        that axis. The defaults are the paper's measurement, as ``ClosedLoopResult.rmse``: the
        sensor's x1 against the reference as commanded; ``measured=False`` takes the twin's true
        x1, ``commanded=False`` the smoothed r1."""
        if axis not in (None, 0, 1):
            raise ValueError(f"axis must be None (the 2-norm), 0 (a) or 1 (b), got {axis!r}")
        x = self.x1 if measured else self.x1_true
        r = self.r1_commanded if commanded and self.r1_commanded is not None else self.r1
        sel = segment_mask(self.segments, x.shape[0], segment)
        e = x[sel] - r[sel]
        sq = np.sum(e**2, axis=1) if axis is None else e[:, axis] ** 2
        return float(np.sqrt(np.mean(sq)))

    def rmse_axes(self, segment: str | None = None, **kw: bool) -> tuple[float, float]:
        """(RMSE about a, RMSE about b) (rad); keywords as ``rmse``."""
        return self.rmse(segment, axis=0, **kw), self.rmse(segment, axis=1, **kw)

    def scores(self, segment: str | None = None) -> dict[str, float]:
        """The primary RMSE (the 2-norm, sensor x1 against the command), each axis', and the
        two variants of ``ClosedLoopResult.scores`` (true x1; smoothed reference), rad."""
        a, b = self.rmse_axes(segment)
        return {
            "rmse": self.rmse(segment),
            "rmse_a": a,
            "rmse_b": b,
            "rmse_true_x1": self.rmse(segment, measured=False),
            "rmse_smoothed_reference": self.rmse(segment, commanded=False),
        }

    @property
    def saturated_fraction(self) -> float:
        """The fraction of samples at which either axis' moment was clipped."""
        if not self.tau.size:
            return 0.0
        return float(np.mean(np.any(self.tau != self.tau_applied, axis=1)))

    @property
    def saturated_fraction_axes(self) -> tuple[float, float]:
        """The fraction of samples at which each axis' moment was clipped (a, b)."""
        if not self.tau.size:
            return 0.0, 0.0
        clipped = np.mean(self.tau != self.tau_applied, axis=0)
        return float(clipped[0]), float(clipped[1])


def run_closed_loop_2d(
    plant: Plant2D,
    controller: TrackingController2D,
    reference: Reference2D,
    *,
    abort_angle: float = math.pi,
) -> ClosedLoopResult2D:
    """Drive the 2-DoF ``plant`` with ``controller`` along ``reference`` (one sample per control
    period): ``run_closed_loop`` about both axes, each axis' moment clipped to its
    +-tau_limit with the planar loop's arithmetic.

    Stops early with ``diverged=True`` if the true bending angle |x1| (the 2-norm) exceeds
    ``abort_angle`` (rad), tau is non-finite, or the plant raises ``SimulationDiverged``.
    """
    if not math.isclose(plant.rate, reference.rate) or not math.isclose(
        controller.rate, reference.rate
    ):
        raise ValueError(
            f"plant ({plant.rate} Hz), controller ({controller.rate} Hz) and reference "
            f"({reference.rate} Hz) must share one rate"
        )
    n = reference.n
    keys = ("x1", "x2", "x1t", "zt", "zh", "tau", "ta", "xi", "s")
    cols = {k: np.full((n, 2), np.nan) for k in keys}
    times = np.full(n, np.nan)
    lim_a, lim_b = (float(v) for v in np.broadcast_to(plant.tau_limit, (2,)))
    controller.reset()
    m = plant.reset()
    tau_prev = np.zeros(2)
    diverged = False
    base = controller.baseline
    done = 0
    for k in range(n):
        xi = base.xi
        tau = controller.step(
            m.x1, m.x2, reference.r1[k], reference.r2[k], reference.r3[k], tau_prev
        )
        x1t, zt = plant.truth()
        ta, tb = float(tau[0]), float(tau[1])
        applied = np.array([max(-lim_a, min(lim_a, ta)), max(-lim_b, min(lim_b, tb))])
        times[k] = k / reference.rate
        cols["x1"][k], cols["x2"][k] = m.x1, m.x2
        cols["x1t"][k], cols["zt"][k], cols["zh"][k] = x1t, zt, controller.z_hat
        cols["tau"][k], cols["ta"][k], cols["xi"][k], cols["s"][k] = tau, applied, xi, base.s
        done = k + 1
        bend = math.hypot(float(x1t[0]), float(x1t[1]))
        if not (math.isfinite(ta) and math.isfinite(tb)) or bend > abort_angle:
            diverged = True
            break
        try:
            m = plant.step(applied)
        except SimulationDiverged:
            diverged = True
            break
        tau_prev = applied
    cut = slice(0, done)
    commanded = reference.commanded
    return ClosedLoopResult2D(
        scheme=controller.name,
        rate=reference.rate,
        t=times[cut],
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
        diverged=diverged,
        segments=reference.segments,
        r1_commanded=None if commanded is None else commanded[cut].copy(),
    )
