"""The twin parameters a static-map calibration may move, and what a static map determines.

A loop in pressure fixes gamma/EI, mu g/EI and the dimensionless shape (s2, s3, the Bouc-Wen
ratio and yield curvature), not E, the gain and the density apart: scaling the three (and the
damping with the density) by one factor leaves the twin's motion unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from srm.sysid.measured_map import INPUT_KINDS
from srm.twin.params import SRMParams


@dataclass(frozen=True)
class FitParameter:
    """A parameter of models/srm.toml the fit may move, with its bounds and scale."""

    section: str
    name: str
    lower: float
    upper: float
    scale: float  # typical magnitude: the solver's unit is max(|initial|, scale) (see calibrate)
    unit: str = "-"

    def get(self, params: SRMParams) -> float:
        return float(getattr(getattr(params, self.section), self.name))


FIT_PARAMETERS: dict[str, FitParameter] = {
    p.name: p
    for p in (
        FitParameter("material", "youngs_modulus", 3.0e4, 3.0e6, 1.0e5, "Pa"),
        FitParameter("pneumatics", "gain_efficiency", 0.1, 2.0, 0.5),
        FitParameter("material", "density", 200.0, 5000.0, 500.0, "kg/m^3"),
        FitParameter("material", "stiffness_quadratic", -0.8, 0.8, 0.05),
        FitParameter("material", "stiffness_cubic", 0.0, 5.0, 0.1),
        FitParameter("hysteresis", "stiffness_ratio", 0.01, 0.9, 0.1),
        FitParameter("hysteresis", "yield_curvature", 0.2, 100.0, 1.0, "1/m"),
    )
}

# The stiffness parameter that is held at its prior, by input kind (see the module docstring).
UNSEPARABLE = {"command": "youngs_modulus", "moment": "gain_efficiency"}


def default_free_parameters(input_kind: str) -> tuple[str, ...]:
    """The identifiable set for a loop in pressure (E held) or in moment (gain drops out)."""
    if input_kind not in INPUT_KINDS:
        raise ValueError(f"input_kind must be one of {INPUT_KINDS}, got {input_kind!r}")
    return tuple(n for n in FIT_PARAMETERS if n != UNSEPARABLE[input_kind])


def with_values(params: SRMParams, names: Sequence[str], values: Sequence[float]) -> SRMParams:
    """A copy of ``params`` with the named fit parameters set to ``values``."""
    sections: dict[str, dict[str, float]] = {}
    for name, v in zip(names, values, strict=True):
        fp = FIT_PARAMETERS[name]
        sections.setdefault(fp.section, {})[fp.name] = float(v)
    return params.replace(**sections)


def candidate_params(
    initial: SRMParams,
    names: Sequence[str],
    values: Sequence[float],
    *,
    damping_follows_density: bool = True,
) -> SRMParams:
    """``initial`` with the fit parameters set; the damping scaled with the density.

    A free decay identifies the damping relative to the inertia (paper II.C.1: hat D = 2 sigma
    hat M, hat M from the nominal density), so a candidate that changes the density keeps the
    decay rate, D / rho, of ``initial``. It also makes the E-gain-density degeneracy exact in the
    sweep's dynamics too: scaling E, gain, density and damping by one factor scales every force
    and the inertia alike, so the twin moves identically, ringing and all.
    """
    params = with_values(initial, names, values)
    if damping_follows_density and "density" in names:
        ratio = params.material.density / initial.material.density
        params = params.replace(material={"damping": initial.material.damping * ratio})
    return params


def scale_together(params: SRMParams, factor: float) -> SRMParams:
    """E, the pneumatic gain, the density and the damping all times ``factor``: every force and
    the inertia scale alike, so the twin moves exactly as before (the degeneracy above)."""
    m = params.material
    return params.replace(
        material={
            "youngs_modulus": factor * m.youngs_modulus,
            "density": factor * m.density,
            "damping": factor * m.damping,
        },
        pneumatics={"gain_efficiency": factor * params.pneumatics.gain_efficiency},
    )


def static_map_invariants(params: SRMParams) -> dict[str, float]:
    """What a static map in pressure determines: gamma/EI, mu g/EI and the dimensionless shape."""
    ei = params.bending_stiffness
    return {
        "gamma/EI": params.pneumatic_gain / ei,  # 1/(bar m): curvature per bar
        "mu g/EI": params.mass_per_length * params.mounting.gravity / ei,  # 1/m^3
        "stiffness_quadratic": params.material.stiffness_quadratic,
        "stiffness_cubic": params.material.stiffness_cubic,
        "stiffness_ratio": params.hysteresis.stiffness_ratio,
        "yield_curvature": params.hysteresis.yield_curvature,  # 1/m
    }
