"""The identified 1-DoF plant of paper eq. 1b (hat M, hat C, hat D, hat R) and ``identify``.

``identify`` runs paper II.C on the twin as a black box: the quasi-static loop gives hat R (eq. 2,
``srm.sysid.staircase``), a free decay gives hat D (``srm.sysid.damping``), and hat M, hat C come
from the CC rod of the nominal geometry and mass (``srm.sysid.inertia``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from srm.sysid.damping import DAMPING_METHODS, DampingResult, identify_damping
from srm.sysid.decay import DecayConfig
from srm.sysid.inertia import RodInertia, nominal_inertia
from srm.sysid.signals import BlackBox, default_twin
from srm.sysid.staircase import SweepConfig, SweepResult, fit_loop, static_sweep
from srm.sysid.static_map import RestorativeFit, RestorativeMap
from srm.twin.params import SRMParams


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

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantModel:
        try:
            inertia = RodInertia(**data["inertia"])
            r = data["restorative"]
            restorative = RestorativeMap(a=tuple(r["a"]), b=tuple(r["b"]), c=float(r["c"]))
            damping = float(data["damping"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a plant model: missing or malformed entry {exc}") from None
        if not damping > 0:
            raise ValueError(f"plant model damping must be > 0, got {damping}")
        return cls(inertia=inertia, damping=damping, restorative=restorative)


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
    loop = static_sweep(
        factory(params, seed), sample_rate=params.sensor.rate, config=sweep, progress=progress
    )
    fit = fit_loop(loop)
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
