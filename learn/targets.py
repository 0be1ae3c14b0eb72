"""Eq. 5 training targets and the truth they are scored against.

z* = tau - hat M(x1) hat x2' - hat C(x1, x2) x2 - hat D x2 - hat R(x1) (paper eq. 5), with hat x2'
the non-causal moving-average derivative of III.B. ``BranchCentre`` is the part of the twin's
hysteresis moment that a static identification puts into hat R, so z_true - z_c(x1) is what z*
and an estimator can recover; the twin alone knows it, and it only scores.
``reconstruct_hysteresis_2d`` is eq. 5 in vector form for the 2-DoF twin (hat M a 2 x 2 matrix).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

MA_WINDOW = 10  # samples; paper III.B: moving-average window of the filtered differentiation


class Plant(Protocol):
    """What eq. 5 needs: hat M, hat C, hat D, hat R (an identified ``PlantModel``)."""

    def M(self, x1: np.ndarray) -> np.ndarray: ...
    def C(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray: ...
    @property
    def D(self) -> float: ...
    def R(self, x1: np.ndarray) -> np.ndarray: ...


def _window(n: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample spans [lo, hi] of the centred window at each of n samples, shrunk symmetrically
    near the ends (to one interval at the very ends)."""
    if not (isinstance(window, int) and window >= 2 and window % 2 == 0):
        raise ValueError(f"window must be an even integer >= 2 samples, got {window!r}")
    if n < 2:
        raise ValueError(f"need at least 2 samples, got {n}")
    k = np.arange(n)
    half = np.minimum(window // 2, np.minimum(k, n - 1 - k))
    lo = np.where(half > 0, k - half, k)
    hi = np.where(half > 0, k + half, k)
    lo[0], hi[0] = 0, 1
    lo[-1], hi[-1] = n - 2, n - 1
    return lo, hi


def filtered_derivative(x: np.ndarray, *, rate: float, window: int = MA_WINDOW) -> np.ndarray:
    """Non-causal derivative along the last axis: the centred moving average of ``window`` first
    differences, (x[k + w/2] - x[k - w/2]) / (w / rate); zero phase. Near the ends the window
    shrinks symmetrically (to a central difference, and a one-sided one at the very ends)."""
    x = np.asarray(x, dtype=float)
    lo, hi = _window(x.shape[-1], window)
    return (x[..., hi] - x[..., lo]) * rate / (hi - lo)


def window_mean(x: np.ndarray, *, window: int = MA_WINDOW) -> np.ndarray:
    """The mean of x over the same spans as ``filtered_derivative`` (trapezoid rule), along the
    last axis. ``filtered_derivative`` of x is exactly the span mean of x', so this is the
    matching zero-phase filter for the other terms of eq. 5."""
    x = np.asarray(x, dtype=float)
    lo, hi = _window(x.shape[-1], window)
    cum = np.zeros(x.shape)
    cum[..., 1:] = np.cumsum(0.5 * (x[..., 1:] + x[..., :-1]), axis=-1)
    return (cum[..., hi] - cum[..., lo]) / (hi - lo)


EQ5_FORMS = ("filtered", "paper")


def reconstruct_hysteresis(
    x1: np.ndarray,
    x2: np.ndarray,
    tau: np.ndarray,
    plant: Plant,
    *,
    rate: float,
    window: int = MA_WINDOW,
    form: str = "paper",
) -> np.ndarray:
    """Eq. 5: z* = tau - hat M(x1) hat x2' - hat C(x1, x2) x2 - hat D x2 - hat R(x1) (N m).

    x1 (rad), x2 (rad/s), tau (N m): arrays (..., samples) at ``rate`` Hz; hat x2' by
    ``filtered_derivative`` (the paper's non-causal moving-average differentiation).

    ``form`` "paper": the other terms as sampled (eq. 5 as printed). "filtered": the other terms
    through ``window_mean``, the mean over the span the derivative averages over, so every term
    of the balance is seen through one filter and z* estimates the span mean of z (the trapezoid
    rule treats the held tau_(k-1) as sampled: the regulator lag smooths each step over about
    half a sample). At 25 Hz this matters: after a step the rod's first mode (about 5 Hz) rings,
    the moving-average derivative removes the ringing from hat M hat x2' but hat R(x1) keeps it,
    and the printed form leaves hat K times the ringing in z*, ten times the hysteresis moment on
    the default twin.
    """
    x1, x2, tau = _eq5_inputs(x1, x2, tau, form)
    acc = filtered_derivative(x2, rate=rate, window=window)
    rest = tau - plant.C(x1, x2) * x2 - plant.D * x2 - plant.R(x1)
    if form == "filtered":
        rest = window_mean(rest, window=window)
    return rest - plant.M(x1) * acc


def _eq5_inputs(
    x1: np.ndarray, x2: np.ndarray, tau: np.ndarray, form: str, *, axes: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 5's signals as float arrays, refused unless ``form`` is one of ``EQ5_FORMS`` and they
    share a shape: (..., samples), or (..., samples, axes) where ``axes`` is given."""
    if form not in EQ5_FORMS:
        raise ValueError(f"form must be one of {EQ5_FORMS}, got {form!r}")
    x1, x2, tau = (np.asarray(a, dtype=float) for a in (x1, x2, tau))
    same = x1.shape == x2.shape == tau.shape
    if not same or (axes and (x1.shape[-1:] != (axes,) or x1.ndim < 2)):
        shape = f" (..., samples, {axes})" if axes else ""
        raise ValueError(
            f"x1, x2, tau must share a shape{shape}, got {x1.shape}, {x2.shape}, {tau.shape}"
        )
    return x1, x2, tau


class Plant2D(Protocol):
    """What eq. 5 in vector form needs (an identified ``srm.sysid.plant2d.PlantModel2D``): hat M(x1)
    (..., 2, 2), hat D (2, 2), hat R(x1) (..., 2). A plant may also have hat C(x1, x2) (..., 2, 2),
    with hat C x2 the centrifugal moment; ``PlantModel2D`` does not (not identified in 2-D)."""

    def M(self, x1: np.ndarray) -> np.ndarray: ...
    @property
    def D(self) -> np.ndarray: ...
    def R(self, x1: np.ndarray) -> np.ndarray: ...


def _matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a (..., 2, 2) or (2, 2) times v (..., 2) -> (..., 2)."""
    return (np.asarray(a, dtype=float) @ v[..., None])[..., 0]


def _along_time(f: Any, x: np.ndarray, **kwargs: Any) -> np.ndarray:
    """``f`` of a planar signal along the time axis of x (..., samples, 2), each axis alone."""
    return np.moveaxis(f(np.moveaxis(x, -1, -2), **kwargs), -2, -1)


def reconstruct_hysteresis_2d(
    x1: np.ndarray,
    x2: np.ndarray,
    tau: np.ndarray,
    plant: Plant2D,
    *,
    rate: float,
    window: int = MA_WINDOW,
    form: str = "paper",
) -> np.ndarray:
    """Eq. 5 in vector form (N m): z* = tau - hat M(x1) hat x2' [- hat C(x1, x2) x2] - hat D x2
    - hat R(x1), arrays (..., samples, 2) (axes a, b last) at ``rate`` Hz: x1 (rad), x2 (rad/s),
    tau (N m).

    Each axis goes through the planar ``reconstruct_hysteresis``'s filters: hat x2' is its
    ``filtered_derivative`` along time, and ``form`` "filtered" takes every other term through
    ``window_mean`` (see there). With a diagonal model each axis' z* is the planar eq. 5 of that
    axis' model, bit for bit (tests/learn/test_dataset2d.py); hat C x2 enters where the plant has C.
    """
    x1, x2, tau = _eq5_inputs(x1, x2, tau, form, axes=2)
    acc = _along_time(filtered_derivative, x2, rate=rate, window=window)
    rest = tau
    centrifugal = getattr(plant, "C", None)
    if centrifugal is not None:
        rest = rest - _matvec(centrifugal(x1, x2), x2)
    rest = rest - _matvec(plant.D, x2) - plant.R(x1)
    if form == "filtered":
        rest = _along_time(window_mean, rest, window=window)
    return rest - _matvec(plant.M(x1), acc)


def nrmse(pred: np.ndarray, ref: np.ndarray) -> float:
    """RMSE(pred, ref) / std(ref): 1 for the best constant predictor (the mean of ref), 0 exact."""
    pred, ref = np.asarray(pred, dtype=float).ravel(), np.asarray(ref, dtype=float).ravel()
    if pred.shape != ref.shape or ref.size < 2:
        raise ValueError(f"nrmse needs equal shapes of >= 2 samples, got {pred.shape}, {ref.shape}")
    scale = float(np.std(ref))
    if scale == 0:
        raise ValueError("nrmse: the reference is constant (std 0)")
    return float(np.sqrt(np.mean((pred - ref) ** 2)) / scale)


def applied_moment(tau: np.ndarray) -> np.ndarray:
    """tau_{k-1} along the last axis (0 at k = 0): the moment that acted up to sample k."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros_like(tau)
    out[..., 1:] = tau[..., :-1]
    return out


@dataclass(frozen=True)
class BranchCentre:
    """The branch-centred part of the twin's hysteresis moment, z_c(x1) (N m). Evaluation only.

    Paper II.C.2 identifies hat R from the centre of the quasi-static loop (the mean x1 of the two
    branches at each moment). The hysteretic element's moment has a single-valued part along that
    centre (inside its yield range it is stiff like a spring), and that part lands in hat R: no
    static map can tell it from the rod's elasticity. ``z_c`` is it, measured on the twin's true
    state during the identification's own staircase (``srm identify`` writes it):
    at each command, the mean of z_true on the two branches against their mean true x1.
    ``z_true - z_c(x1)`` is then the hysteresis that eq. 5 and the estimators can recover.

    The loop depends on the path: a slow continuous ramp gives branch centres up to 4.6e-4 N m
    away from the staircase's on the default twin (the Bouc-Wen element drifts under the small
    reversals of each step's ringing), so the table must come from hat R's own staircase.
    """

    x1: np.ndarray  # rad, strictly increasing
    z: np.ndarray  # N m

    def __post_init__(self) -> None:
        x1, z = np.asarray(self.x1, float), np.asarray(self.z, float)
        if x1.ndim != 1 or x1.shape != z.shape or x1.size < 2:
            raise ValueError(
                "BranchCentre needs two 1-D tables x1, z of the same length >= 2, got shapes "
                f"{x1.shape}, {z.shape}"
            )
        # A NaN or inf entry makes z_c, and every z_true_rel score against it, non-finite.
        for name, v in (("x1", x1), ("z", z)):
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size:
                raise ValueError(
                    f"BranchCentre.{name}[{bad[0]}] = {float(v[bad[0]])!r} is not allowed: every "
                    f"entry must be finite ({'rad' if name == 'x1' else 'N m'})"
                )
        step = np.diff(x1)
        if not np.all(step > 0):
            k = int(np.flatnonzero(~(step > 0))[0])
            raise ValueError(
                f"BranchCentre.x1 must increase strictly, got x1[{k}] = {float(x1[k])!r} then "
                f"x1[{k + 1}] = {float(x1[k + 1])!r}"
            )
        object.__setattr__(self, "x1", x1)
        object.__setattr__(self, "z", z)

    def to_dict(self) -> dict[str, list[float]]:
        return {"x1": self.x1.tolist(), "z": self.z.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BranchCentre:
        try:
            x1, z = data["x1"], data["z"]
            if not isinstance(x1, list | tuple) or not isinstance(z, list | tuple):
                raise TypeError("'x1' and 'z' must be lists of numbers")
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*x1, *z)):
                raise TypeError("'x1' and 'z' must hold numbers only")
            return cls(x1=np.asarray(x1, float), z=np.asarray(z, float))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a branch centre table: missing or malformed {exc}") from None

    def __call__(self, x1: np.ndarray) -> np.ndarray:
        """z_c(x1) (N m); held at the end values beyond the loop (where z has saturated)."""
        return np.interp(np.asarray(x1, dtype=float), self.x1, self.z)
