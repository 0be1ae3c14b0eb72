"""Pneumatic tendon-like actuation: a signed command A (bar) to the chamber-group pressures."""

from __future__ import annotations

import math
import numbers

import numpy as np
from srm.twin.names import GROUP_ANGLES_DEG

GROUP_PROJECTIONS = np.round(np.cos(np.radians(GROUP_ANGLES_DEG)), 12)  # on the bending plane


def command_value(command: object) -> float:
    """A command A (bar) as a float: a finite real number, else TypeError or ValueError.

    ``float()`` alone would take ``"1.5"`` and ``True`` as commands: a string or a boolean is
    a caller's mistake, not a pressure. Python and numpy reals (and 0-d real arrays) are taken.
    """
    value = command
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]  # the numpy scalar inside
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(
            f"pressure command must be a real number (bar), got {command!r} of type "
            f"{type(command).__name__}"
        )
    try:
        a = float(value)
    except (OverflowError, ValueError):  # a huge Fraction or int; the message names it
        raise ValueError(f"pressure command must be finite, got {command!r}") from None
    if not math.isfinite(a):
        raise ValueError(f"pressure command must be finite, got {command!r}")
    return a


def command_to_pressures(command: float, *, pressure_max: float) -> tuple[np.ndarray, bool]:
    """Group pressures (bar) for a signed command A (bar), and whether the regulators saturated.

    A >= 0 pressurises group 0 (underside, projection 1) to A; A < 0 pressurises groups 1 and 2
    (projections -1/2 each) to |A|. Either way the bending moment is gamma A (paper eq. 3-4).
    Commands beyond the regulators' maximum saturate at it, as the hardware does.
    """
    a = command_value(command)
    saturated = abs(a) > pressure_max
    a = max(-pressure_max, min(pressure_max, a))
    pressures = np.zeros(3)
    if a >= 0.0:
        pressures[0] = a
    else:
        pressures[1] = pressures[2] = -a
    return pressures, saturated


def pressures_to_command(pressures: np.ndarray) -> float:
    """The signed command equivalent of group pressures: the moment they make, over gamma."""
    return float(GROUP_PROJECTIONS @ np.asarray(pressures, dtype=float))
