"""The identified 1-DoF plant of paper eq. 1b (hat M, hat C, hat D, hat R) and ``identify``.

``identify`` runs paper II.C on the twin as a black box: the quasi-static loop gives hat R (eq. 2,
``srm.sysid.staircase``), a free decay gives hat D (``srm.sysid.damping``), and hat M, hat C come
from the CC rod of the nominal geometry and mass (``srm.sysid.inertia``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any, cast

import numpy as np
from srm.sysid.damping import DAMPING_METHODS, DampingResult, identify_damping
from srm.sysid.decay import DecayConfig
from srm.sysid.inertia import RodInertia, nominal_inertia
from srm.sysid.signals import BlackBox, IdentificationError, default_twin
from srm.sysid.staircase import SweepConfig, SweepResult, fit_loop, static_sweep
from srm.sysid.static_map import RestorativeFit, RestorativeMap
from srm.twin.params import SRMParams
from srm.twin.twin import SimulationDiverged


@dataclass(frozen=True)
class PlantModel:
    """The identified 1-DoF model of paper eq. 1b: hat M, hat C, hat D, hat R."""

    inertia: RodInertia
    damping: float  # hat D, N m s/rad
    restorative: RestorativeMap

    def M(self, x1: np.ndarray | float) -> np.ndarray:
        return self.inertia.M(x1)

    def C(self, x1: np.ndarray | float, x2: np.ndarray | float) -> np.ndarray:
        """hat C(x1, x2) (N m s/rad) with C x2 the centrifugal moment: C = dM/dx1 x2 / 2."""
        return 0.5 * self.inertia.dM(x1) * np.asarray(x2, dtype=float)

    @property
    def D(self) -> float:
        return self.damping

    def R(self, x1: np.ndarray | float) -> np.ndarray:
        return self.restorative(x1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "inertia": {
                "mass_per_length": self.inertia.mass_per_length,
                "length": self.inertia.length,
                "rotary_per_length": self.inertia.rotary_per_length,
            },
            "damping": self.damping,
            "restorative": {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in asdict(self.restorative).items()
            },
        }

    def __post_init__(self) -> None:
        _check_damping(self.damping)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantModel:
        """The plant model of ``to_dict`` (identification.json's ``plant``), every value checked:
        hat D finite and > 0, hat M's rod finite and > 0, hat R's coefficients finite."""
        if not isinstance(data, dict):
            raise ValueError(f"not a plant model: expected a mapping, got {type(data).__name__}")
        try:
            inertia_data, r = data["inertia"], data["restorative"]
            damping = data["damping"]
            if not isinstance(inertia_data, dict) or not isinstance(r, dict):
                raise TypeError("'inertia' and 'restorative' must be mappings")
            a, b, c = r["a"], r["b"], r["c"]
            if not isinstance(a, list | tuple) or not isinstance(b, list | tuple):
                raise TypeError("'restorative.a' and 'restorative.b' must be lists")
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a plant model: missing or malformed entry {exc}") from None
        _check_damping(damping)
        inertia = rod_from_dict(inertia_data, "plant.inertia", model="plant model")
        try:
            _check_number("plant.restorative.c", c)
            restorative = RestorativeMap(a=tuple(a), b=tuple(b), c=float(c))
        except ValueError as exc:
            raise ValueError(f"plant.restorative: {exc}") from None
        return cls(inertia=inertia, damping=float(damping), restorative=restorative)


def rod_from_dict(data: Mapping[str, Any], where: str, *, model: str) -> RodInertia:
    """The CC rod (``RodInertia``) of a plant model's inertia entry ``where``, every value
    checked; ValueError naming the entry (and the ``model`` it is not, where it is malformed)."""
    try:
        return RodInertia(**data)
    except TypeError as exc:
        raise ValueError(f"not a {model}: malformed {where} ({exc})") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _check_number(name: str, value: Any) -> None:
    """A real, finite number (JSON's NaN and Infinity parse to floats, strings are refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not allowed: it must be a finite number")


def check_positive(name: str, value: Any, unit: str) -> float:
    """A real, finite number > 0 (bools and strings refused), as a float; ValueError naming
    ``name`` and the allowed range in ``unit`` otherwise."""
    ok = (
        not isinstance(value, bool)
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
        and cast(float, value) > 0
    )
    if not ok:
        raise ValueError(
            f"{name} = {value!r} is out of range: allowed a finite number in (0, inf) {unit}"
        )
    return float(value)


def _check_damping(value: Any) -> None:
    # hat D enters eq. 6 and eq. 5 in every sample: an infinite or non-positive one makes every
    # closed-loop torque meaningless (the paper's D is identified > 0 from a decay).
    check_positive("plant.damping (hat D)", value, "N m s/rad")


class TwinDivergedError(IdentificationError):
    """The twin diverged during an identification experiment: its parameters, not the
    identification, need a look (a ValueError, so ``srm identify`` prints it as an error)."""


# What makes the twin's physics diverge, in the order worth checking.
DIVERGENCE_SUSPECTS = (
    "simulation.timestep",
    "the hysteresis parameters (hysteresis.yield_curvature, bw_A, bw_n, bw_beta, "
    "pi_thresholds, pi_weights, stiffness_ratio)",
    "the stiffness (material.youngs_modulus, stiffness_quadratic, stiffness_cubic)",
)


@contextmanager
def diverged_as_error(experiment: str) -> Iterator[None]:
    """Turn the twin's SimulationDiverged in ``experiment`` into one clear error that names it,
    when, and what to check; the traceback of a diverged physics step says none of that."""
    try:
        yield
    except SimulationDiverged as exc:
        raise TwinDivergedError(
            f"the twin diverged during {experiment} at t = {exc.time:.4f} s after its reset "
            f"({str(exc).split('; restored')[0]}). Check {', '.join(DIVERGENCE_SUSPECTS[:-1])} and "
            f"{DIVERGENCE_SUSPECTS[-1]} in the parameter file."
        ) from None


@dataclass(frozen=True)
class Identification:
    """Everything paper II.C identifies, with the experiments' records."""

    plant: PlantModel
    damping: DampingResult
    sweep: SweepResult
    restorative: RestorativeFit


def identify(
    params: SRMParams,
    *,
    seed: int = 0,
    sweep: SweepConfig | None = None,
    decay: DecayConfig | None = None,
    damping_method: str = "stiffness",
    progress: Callable[[int], None] | None = None,
    twin_factory: Callable[[SRMParams, int], BlackBox] | None = None,
) -> Identification:
    """Paper II.C: hat M, hat C (CC rod), hat R (quasi-static loop, eq. 2), hat D (free decay).

    The loop comes first so that hat D can use the identified stiffness (``damping_method``
    "stiffness"; "inertia" uses 2 sigma hat M). Each experiment starts a fresh twin from reset.
    """
    if damping_method not in DAMPING_METHODS:
        raise ValueError(f"damping_method must be one of {DAMPING_METHODS}, got {damping_method!r}")
    factory = twin_factory or default_twin
    inertia = nominal_inertia(params)
    with diverged_as_error("the quasi-static staircase (hat R, paper II.C.2)"):
        loop = static_sweep(
            factory(params, seed), sample_rate=params.sensor.rate, config=sweep, progress=progress
        )
    fit = fit_loop(loop)
    with diverged_as_error("the free decay (hat D, paper II.C.1)"):
        damping = identify_damping(
            params,
            inertia,
            fit.map if damping_method == "stiffness" else None,
            seed=seed + 1,
            config=decay,
            twin_factory=factory,
        )
    plant = PlantModel(inertia=inertia, damping=damping.damping, restorative=fit.map)
    return Identification(plant=plant, damping=damping, sweep=loop, restorative=fit)
