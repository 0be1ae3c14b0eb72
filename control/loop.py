"""Run a controller against a plant at the control rate and return the time histories.

Per sample k: measure (x1_k, x2_k); tau_k from the controller (hat z_k from x1_k, x2_k and
tau_{k-1}, then eq. 6); clip to the actuator range; hold tau_k over [t_k, t_{k+1}].

``run_closed_loop_2d`` is the same loop about both axes of the 2-DoF twin (x1, x2, tau (2,) each),
scored per axis and as the tip-angle distance sqrt(mean |x1 - r1|^2). Both run one loop
(``_drive``); what differs is the actuator limit and the abort test, one axis or two.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from srm.control.controller import TrackingController, TrackingController2D
from srm.control.multimodal import MultiModalEstimator
from srm.control.plants import Plant, Plant2D
from srm.control.references import Reference, Reference2D, rms_error, segment_mask
from srm.twin.twin import SimulationDiverged


@dataclass(frozen=True)
class _LoopHistories:
    """The time histories of one closed-loop run, (n,) per axis: (n,) for the planar loop, (n, 2)
    about both axes (column 0 axis a, column 1 axis b; t and mode (n,) always); ``diverged`` if
    it stopped early."""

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

    def _errors(self, segment: str | None, measured: bool, commanded: bool) -> np.ndarray:
        """x1 - r over a named segment (None/"all": all): the sensor's x1 (``measured=False``:
        the twin's true x1) against the reference as commanded (``commanded=False``: the
        smoothed r1)."""
        x = self.x1 if measured else self.x1_true
        r = self.r1_commanded if commanded and self.r1_commanded is not None else self.r1
        sel = segment_mask(self.segments, x.shape[0], segment)  # every segment of that name
        return x[sel] - r[sel]

    @property
    def saturated_fraction(self) -> float:
        """The fraction of samples at which the moment (either axis') was clipped."""
        if not self.tau.size:
            return 0.0
        clipped = self.tau != self.tau_applied
        return float(np.mean(clipped if clipped.ndim == 1 else np.any(clipped, axis=1)))


@dataclass(frozen=True)
class ClosedLoopResult(_LoopHistories):
    """Time histories (n,) of one closed-loop run; ``diverged`` if it stopped early."""

    def rmse(
        self, segment: str | None = None, *, measured: bool = True, commanded: bool = True
    ) -> float:
        """RMSE (rad) over a named segment (None/"all": all). The defaults are the paper's
        measurement: the sensor's x1 against the reference as commanded (raw steps);
        ``measured=False`` takes the twin's true x1, ``commanded=False`` the smoothed r1."""
        return rms_error(self._errors(segment, measured, commanded))

    def scores(self, segment: str | None = None) -> dict[str, float]:
        """The primary RMSE (sensor x1 against the command) and, beside it, the two that each
        change one thing: the true x1 against the command, the sensor x1 against the smoothed
        reference (rad)."""
        return {
            "rmse": self.rmse(segment),
            "rmse_true_x1": self.rmse(segment, measured=False),
            "rmse_smoothed_reference": self.rmse(segment, commanded=False),
        }


def _clip(tau: float, limit: float) -> float:
    """tau (N m) clipped to +-limit, the actuator's range."""
    return max(-limit, min(limit, tau))


def _drive(
    plant: Any,
    controller: Any,
    reference: Reference | Reference2D,
    clip: Callable[[Any], Any],
    stop: Callable[[Any, Any], bool],
    tau0: Any,
) -> dict[str, Any]:
    """The loop of ``run_closed_loop`` and ``run_closed_loop_2d``: per sample the controller's
    tau, ``clip(tau)`` applied and held over the period, until ``stop(tau, true x1)`` or the
    plant raises ``SimulationDiverged``; the histories as the result's fields. ``tau0``: the
    moment before the first sample (0 about each axis)."""
    if not math.isclose(plant.rate, reference.rate) or not math.isclose(
        controller.rate, reference.rate
    ):
        raise ValueError(
            f"plant ({plant.rate} Hz), controller ({controller.rate} Hz) and reference "
            f"({reference.rate} Hz) must share one rate"
        )
    n = reference.n
    shape = reference.r1.shape  # (n,) or (n, 2)
    keys = ("x1", "x2", "x1_true", "z_true", "z_hat", "tau", "tau_applied", "xi", "s")
    cols = {k: np.full(shape, np.nan) for k in keys}  # the result's fields of that name
    times = np.full(n, np.nan)
    mode = np.full(n, -1, dtype=np.int8)
    # Python floats per sample on one axis, (2,) rows on two
    r1, r2, r3 = (
        r.tolist() if r.ndim == 1 else list(r) for r in (reference.r1, reference.r2, reference.r3)
    )
    controller.reset()
    m = plant.reset()
    tau_prev = tau0
    diverged = False
    est = controller.estimator
    base = controller.baseline
    done = 0
    for k in range(n):
        times[k] = k / reference.rate
        xi = base.xi
        tau = controller.step(m.x1, m.x2, r1[k], r2[k], r3[k], tau_prev)
        x1t, zt = plant.truth()
        applied = clip(tau)
        cols["x1"][k], cols["x2"][k] = m.x1, m.x2
        cols["x1_true"][k], cols["z_true"][k], cols["z_hat"][k] = x1t, zt, controller.z_hat
        cols["tau"][k], cols["tau_applied"][k] = tau, applied
        cols["xi"][k], cols["s"][k] = xi, base.s
        if isinstance(est, MultiModalEstimator):
            mode[k] = est.active
        done = k + 1
        if stop(tau, x1t):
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
    return {
        "scheme": controller.name,
        "rate": reference.rate,
        "t": times[cut],
        "r1": reference.r1[cut].copy(),
        **{k: v[cut] for k, v in cols.items()},
        "mode": mode[cut],
        "diverged": diverged,
        "segments": reference.segments,
        "r1_commanded": None if commanded is None else commanded[cut].copy(),
    }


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
    lim = plant.tau_limit

    def stop(tau: float, x1t: float) -> bool:
        return not math.isfinite(tau) or abs(x1t) > abort_angle

    return ClosedLoopResult(
        **_drive(plant, controller, reference, lambda tau: _clip(tau, lim), stop, 0.0)
    )


@dataclass(frozen=True)
class ClosedLoopResult2D(_LoopHistories):
    """Time histories of one closed-loop run about both axes: (n,) for t and mode, (n, 2) for the
    rest (column 0 axis a, column 1 axis b); ``diverged`` if it stopped early."""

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
        return rms_error(self._errors(segment, measured, commanded), axis)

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
    lim_a, lim_b = (float(v) for v in np.broadcast_to(plant.tau_limit, (2,)))

    def clip(tau: np.ndarray) -> np.ndarray:
        return np.array([_clip(float(tau[0]), lim_a), _clip(float(tau[1]), lim_b)])

    def stop(tau: np.ndarray, x1t: np.ndarray) -> bool:
        finite = math.isfinite(float(tau[0])) and math.isfinite(float(tau[1]))
        return not finite or math.hypot(float(x1t[0]), float(x1t[1])) > abort_angle

    return ClosedLoopResult2D(**_drive(plant, controller, reference, clip, stop, np.zeros(2)))
