"""The EM tip sensor: x1 from the tip site's orientation, x2 by a causal filtered derivative.

The planar twin reads one tip angle (``tip_angle_from_axis``); the 2-DoF twin (dof = 2) two, the
tip frame's swing about the hinge axes a and b (``tip_angles_from_frame``), each through its own
channel (``EMSensor2D``: the planar ``EMSensor`` per axis, with its own noise stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """What the lab sees at one sample: time (s), tip angle x1 (rad), its rate x2 (rad/s)."""

    t: float
    x1: float
    x2: float


@dataclass(frozen=True)
class Measurement2D:
    """What the lab sees of the 2-DoF twin at one sample: time (s), the tip angles x1 = (theta_a,
    theta_b) (rad) and their rates x2 (rad/s), read-only (2,) arrays (a frozen record)."""

    t: float
    x1: np.ndarray
    x2: np.ndarray

    def __eq__(self, other: object) -> bool:
        """Bit for bit, as the planar ``Measurement``'s == (the generated one would compare the
        arrays elementwise, which has no truth value)."""
        if not isinstance(other, Measurement2D):
            return NotImplemented
        return (
            self.t == other.t
            and np.array_equal(self.x1, other.x1)
            and np.array_equal(self.x2, other.x2)
        )


def tip_angle_from_axis(x_axis: np.ndarray) -> float:
    """Bending angle of the tip frame in the vertical plane from its x axis (world frame)."""
    return math.atan2(float(x_axis[2]), float(x_axis[0]))


def tip_angles_from_axis(x_axis: np.ndarray) -> np.ndarray:
    """The 2-DoF twin's tip angles (theta_a, theta_b) (rad) from the tip frame's x axis t (world
    frame = the clamp's frame, whose x is the straight rod's axis x^), (3,) or (..., 3) -> (2,) or
    (..., 2).

    The reading is the rotation vector of the swing, the least rotation that takes x^ to t,

        theta = atan2(|x^ x t|, x^ . t),   (theta_a, theta_b) = theta n,   n = x^ x t / |x^ x t|,

    in components along the hinge axes a = -y and b = -z (``srm.twin.mjcf.AXIS_A``, ``AXIS_B``):
    theta_a = theta t_z / s, theta_b = -theta t_y / s, s = hypot(t_y, t_z). So a positive hinge
    angle about a (the tip lifts, +z) reads a positive theta_a and one about b (the tip swings to
    -y) a positive theta_b; bent in the vertical plane alone (t_y = 0) theta_a is exactly the
    planar ``tip_angle_from_axis`` (for scalar input). No singularity at straight: for small
    angles (theta_a, theta_b) ~ (t_z, -t_y), the section components of t rotated by 90 degrees,
    and t = x^ reads exactly (0, 0). Singular only at t = -x^ (bent by pi, plane undefined: read
    as (pi, 0)). Twist about the rod axis is not seen (one axis fixes only the swing): a frame
    R = R_swing R_twist(x^) reads as R_swing.

    A scalar (3,) axis is read with ``math`` (as the planar sensor); (..., 3) with numpy, which may
    differ from it in the last bit.
    """
    t = np.asarray(x_axis, dtype=float)
    if t.shape[-1:] != (3,):
        raise ValueError(f"x_axis: shape {t.shape}, expected (3,) or (..., 3)")
    if t.ndim == 1:
        tx, ty, tz = float(t[0]), float(t[1]), float(t[2])
        s = math.hypot(ty, tz)
        theta = math.atan2(s, tx)
        if s == 0.0:  # straight (or bent by pi): the direction is a's
            return np.array([theta, 0.0])
        # theta * (t_z / s), not (theta / s) * t_z: in one plane t_z / s is exactly +-1.
        return np.array([theta * (tz / s), theta * (-ty / s)])
    perp = np.hypot(t[..., 1], t[..., 2])
    angle = np.arctan2(perp, t[..., 0])
    bent = perp > 0.0
    safe = np.where(bent, perp, 1.0)
    return np.stack(
        [
            angle * np.where(bent, t[..., 2] / safe, 1.0),
            angle * np.where(bent, -t[..., 1] / safe, 0.0),
        ],
        axis=-1,
    )


def tip_angles_from_frame(xmat: np.ndarray) -> np.ndarray:
    """(theta_a, theta_b) (rad) of the 2-DoF twin from the tip frame's rotation matrix: MuJoCo's
    row-major (9,) (``data.site_xmat[tip]``) or (3, 3), or a stack of either, (..., 9) or
    (..., 3, 3). Reads its x axis (the matrix's first column) with ``tip_angles_from_axis``: the
    swing's rotation vector along a = -y and b = -z.

    Against the joint sums x1 = (sum q_a, sum q_b) on a constant-curvature shape (N equal hinge
    pairs R_a(theta_a / N) R_b(theta_b / N)) the reading errs by the pairs' universal-joint twist:
    the tip's rotation vector is N log(R_a R_b) = theta_a a + theta_b b + tau x^ + O(theta^3 / N^2)
    with tau = theta_a theta_b / (2 N) = theta^2 sin(2 psi) / (4 N) (psi the bending plane from a
    towards b; the rotation vector tilts off the plane's normal by tau / theta = theta sin(2 psi)
    / (4 N)). Dropping the twist rotates the swing in the section by tau / 2, so

        reading - x1 = (tau / 2) (-theta_b, theta_a)
                       - (theta_a theta_b / (12 N^2)) (theta_b, theta_a) + O(theta^5 / N),

    a bending-plane error of theta^2 sin(2 psi) / (8 N) (towards b for theta_a theta_b > 0) and a
    magnitude error of -theta^3 sin^2(2 psi) / (24 N^2); none in a plane of a hinge axis (psi = 0,
    90 degrees), where the pair is a plain hinge. (The remainder stays below 0.03 theta^5 / N for
    theta <= 2.5 rad, N >= 2; tests/twin/test_reduction2d.py checks the expansion.)
    """
    m = np.asarray(xmat, dtype=float)
    if m.shape[-1:] == (9,):
        return tip_angles_from_axis(m[..., 0::3])
    if m.shape[-2:] == (3, 3):
        return tip_angles_from_axis(m[..., :, 0])
    raise ValueError(f"xmat: shape {m.shape}, expected (..., 9) or (..., 3, 3)")


class EMSensor:
    """Sampled tip angle with Gaussian noise and a causal dirty derivative for x2 (paper II.A.2).

    x2_k = alpha x2_{k-1} + (1 - alpha) (x1_k - x1_{k-1}) / T with alpha = exp(-2 pi f_c T): a
    first-order high-pass/differentiator with corner f_c, exact for ramps, causal for real time.
    """

    def __init__(self, *, rate: float, noise: float, cutoff: float, rng: np.random.Generator):
        self.period = 1.0 / rate
        self.noise = noise
        self.alpha = math.exp(-2.0 * math.pi * cutoff * self.period)
        self.rng = rng
        self.x1 = 0.0
        self.x2 = 0.0

    def reset(self, angle: float) -> None:
        self.x1 = angle + self.noise * self.rng.standard_normal()
        self.x2 = 0.0

    def sample(self, angle: float) -> tuple[float, float]:
        x1 = angle + self.noise * self.rng.standard_normal()
        self.x2 = self.alpha * self.x2 + (1.0 - self.alpha) * (x1 - self.x1) / self.period
        self.x1 = x1
        return x1, self.x2

    def get_state(self) -> tuple[float, float]:
        return self.x1, self.x2

    def set_state(self, state: tuple[float, float]) -> None:
        self.x1, self.x2 = state


def _frozen(a: float, b: float) -> np.ndarray:
    out = np.array([a, b])
    out.flags.writeable = False
    return out


class EMSensor2D:
    """The EM sensor on both axes of the 2-DoF twin: one ``EMSensor`` per axis (x1 its reading,
    x2 its dirty derivative), each with its own noise stream, so that the a channel is the planar
    sensor's arithmetic exactly and the b channel's noise is independent of it."""

    def __init__(
        self,
        *,
        rate: float,
        noise: float,
        cutoff: float,
        rngs: tuple[np.random.Generator, np.random.Generator],
    ) -> None:
        self.axes = tuple(EMSensor(rate=rate, noise=noise, cutoff=cutoff, rng=r) for r in rngs)
        self.period = self.axes[0].period

    @property
    def x1(self) -> np.ndarray:
        return _frozen(self.axes[0].x1, self.axes[1].x1)

    @property
    def x2(self) -> np.ndarray:
        return _frozen(self.axes[0].x2, self.axes[1].x2)

    def reset(self, angles: np.ndarray) -> None:
        for sensor, angle in zip(self.axes, angles, strict=True):
            sensor.reset(float(angle))

    def sample(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x1, x2), read-only (2,) arrays, for the tip angles (theta_a, theta_b) (rad)."""
        (a1, a2), (b1, b2) = (s.sample(float(x)) for s, x in zip(self.axes, angles, strict=True))
        return _frozen(a1, b1), _frozen(a2, b2)

    def get_state(self) -> tuple[tuple[float, float], ...]:
        return tuple(s.get_state() for s in self.axes)

    def set_state(self, state: tuple[tuple[float, float], ...]) -> None:
        for sensor, part in zip(self.axes, state, strict=True):
            sensor.set_state(part)
