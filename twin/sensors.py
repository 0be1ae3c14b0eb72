"""The EM tip sensor: x1 from the tip site's orientation, x2 by a causal filtered derivative."""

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


def tip_angle_from_axis(x_axis: np.ndarray) -> float:
    """Bending angle of the tip frame in the vertical plane from its x axis (world frame)."""
    return math.atan2(float(x_axis[2]), float(x_axis[0]))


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
