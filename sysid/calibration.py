"""Calibrate the twin's static map (paper II.C.2, Fig. 2) to a measured quasi-static loop.

The physical parameters that shape the static map in the MJCF are fitted until the twin's own
loop matches the measured one (``srm.sysid.measured_map``):

- ``simulate_static_map``: the staircase (``srm.sysid.staircase``) run on the twin for many
  candidate parameter sets at once (``BatchTwin``), replaying the lab's protocol (ramps, holds),
  on which the loop depends.
- ``calibrate``: bounded least squares (``scipy.optimize.least_squares``, trust-region reflective)
  of the misfit of both branches, from the initial guess of ``models/srm.toml``; the Jacobian's
  finite-difference columns run as one batch.

What a static map can and cannot tell apart. At rest every hinge balances
``(EI/ds)(q + s2 N q^2 + s3 N^2 q^3) + k_h q_y u + g_i(q) = gamma A`` with ``k_h = ratio EI/ds``,
``q_y = kappa_y ds`` and the gravity moment ``g_i`` proportional to the density. Dividing by EI
leaves ``gamma/EI``, ``rho/E``, s2, s3, ratio and kappa_y: scaling E, the pneumatic gain and the
density by one factor leaves the map in pressure unchanged. With the damping scaled too (a free
decay identifies it relative to the inertia, paper II.C.1, so candidates keep its ratio to the
density) every force and the inertia scale alike and even the sweep's dynamics are unchanged. So
with a pressure input E is held at its prior and gain_efficiency and density absorb E's error
(their ratios to E are what is identified); with a moment input the gain drops out instead and E
and the density are fitted.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from scipy.optimize import least_squares
from srm.sysid.fit_parameters import (
    FIT_PARAMETERS,
    UNSEPARABLE,
    candidate_params,
    default_free_parameters,
    static_map_invariants,
)
from srm.sysid.measured_map import BRANCHES, StaticMap, StaticMapError
from srm.sysid.staircase import SweepProtocol, run_staircase
from srm.twin.atomic import atomic_write_json, atomic_write_text
from srm.twin.params import DEFAULT_PARAMS_PATH, SRMParams, to_dict


def _batch_twin(params: Sequence[SRMParams], seeds: Sequence[int], nthread: int):
    from srm.twin.batch import BatchTwin  # the physics is only needed when a sweep runs

    return BatchTwin(list(params), seeds=list(seeds), nthread=nthread)


def simulate_static_map(
    params: Sequence[SRMParams],
    smap: StaticMap,
    *,
    protocol: SweepProtocol | None = None,
    noise: bool = False,
    seeds: Sequence[int] | None = None,
    timing_gain: float | None = None,
    nthread: int = 1,
) -> np.ndarray:
    """x1 (rad) of the loop ``smap`` played on one twin per parameter set: (nsim, n_total).

    Every simulation runs the same staircase in one ``BatchTwin``, on one timeline. A loop in
    moment becomes each twin's own commands tau / gamma, and its ramps are timed by the moments,
    |d tau| / (ramp_rate x ``timing_gain``) (N m/bar; default the first twin's gain), so that every
    candidate sees the same moment history whatever its gain (the loop depends on the timing).
    ``noise=False`` switches the sensor noise off, so the map is a smooth, deterministic function
    of the parameters (finite-difference Jacobians need that).
    """
    protocol = protocol or smap.protocol or SweepProtocol()
    params = [p if noise else p.replace(sensor={"angle_noise": 0.0}) for p in params]
    if not params:
        raise ValueError("simulate_static_map needs at least one parameter set")
    seeds = list(seeds) if seeds is not None else [0] * len(params)
    commands = np.stack([smap.commands(p.pneumatic_gain) for p in params], axis=1)  # (n, nsim)
    pmax = np.array([p.pneumatics.pressure_max for p in params])
    over = np.abs(commands) > pmax
    if np.any(over):
        i, j = np.argwhere(over)[0]
        raise StaticMapError(
            f"the loop needs a command of {commands[i, j]:+.4g} bar at point {i} for a twin of "
            f"gain {params[j].pneumatic_gain:.4g} N m/bar, beyond its regulators' "
            f"{pmax[j]:.4g} bar (pneumatics.pressure_max)"
        )
    g_t = timing_gain if timing_gain is not None else params[0].pneumatic_gain
    timing = smap.commands(g_t)  # (n,) bar: the set points that time the ramps
    rate = params[0].sensor.rate
    holds = np.concatenate(
        [
            b.hold if b.hold is not None else np.full(b.x1.size, protocol.hold_samples(rate))
            for b in smap.branches
        ]
    )
    bt = _batch_twin(params, seeds, nthread)
    bt.reset()
    x1, _ = run_staircase(
        lambda u: bt.step(u)[0], commands, protocol, rate=rate, timing=timing, holds=holds
    )
    return x1


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------


def residuals(simulated: np.ndarray, smap: StaticMap) -> np.ndarray:
    """Misfit of both branches, simulated - measured x1 (rad), in recorded order (..., n_total)."""
    return np.asarray(simulated) - smap.x1


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted parameters, the fitted and initial loops, and the solver's record."""

    params: SRMParams  # the calibrated parameter set
    initial: SRMParams
    smap: StaticMap  # the data fitted
    names: tuple[str, ...]  # the free parameters
    values: np.ndarray  # (p,) fitted
    initial_values: np.ndarray  # (p,)
    stderr: np.ndarray  # (p,) 1-sigma from the Jacobian and the residual variance
    fitted_x1: np.ndarray  # (n_total,) rad, the calibrated twin's loop
    initial_x1: np.ndarray  # (n_total,) rad, the initial guess's loop
    trace: np.ndarray  # (n_iter, p) the accepted iterates, initial first
    trace_cost: np.ndarray  # (n_iter,) 0.5 sum r^2 (rad^2) at them
    nfev: int  # candidate simulations for the residual
    njev: int  # Jacobian evaluations (each a batch of p simulations)
    wall_time: float  # s
    message: str
    protocol: SweepProtocol = field(default_factory=SweepProtocol)

    @property
    def residuals(self) -> np.ndarray:
        """Fitted - measured x1 (rad), (n_total,)."""
        return residuals(self.fitted_x1, self.smap)

    def rms(self, branch: str) -> float:
        """RMS misfit (rad) of one branch."""
        r = self.residuals[self.smap.branch_slices()[branch]]
        return float(np.sqrt(np.mean(r**2)))

    def rms_percent(self, branch: str) -> float:
        """RMS misfit of one branch as a percentage of the measured angle range."""
        return 100.0 * self.rms(branch) / self.smap.angle_range

    def summary(self) -> dict[str, Any]:
        """A JSON-able record of the fit."""
        return {
            "source": self.smap.source,
            "input_kind": self.smap.input_kind,
            "n_points": {b.name: int(b.x1.size) for b in self.smap.branches},
            "angle_range_rad": self.smap.angle_range,
            "free": list(self.names),
            "held_at_prior": UNSEPARABLE[self.smap.input_kind],
            "initial": dict(zip(self.names, self.initial_values.tolist(), strict=True)),
            "fitted": dict(zip(self.names, self.values.tolist(), strict=True)),
            "stderr": dict(zip(self.names, self.stderr.tolist(), strict=True)),
            "invariants": static_map_invariants(self.params),
            "rms_rad": {b: self.rms(b) for b in BRANCHES},
            "rms_percent_of_range": {b: self.rms_percent(b) for b in BRANCHES},
            "initial_rms_percent_of_range": {
                b: 100.0
                * float(
                    np.sqrt(np.mean(residuals(self.initial_x1, self.smap)[s] ** 2))
                    / self.smap.angle_range
                )
                for b, s in self.smap.branch_slices().items()
            },
            "iterations": len(self.trace_cost),
            "nfev": self.nfev,
            "njev": self.njev,
            "simulations": self.nfev + self.njev * len(self.names),
            "wall_time_s": self.wall_time,
            "message": self.message,
            "protocol": {
                "ramp_rate_bar_per_s": (
                    self.protocol.ramp_rate if math.isfinite(self.protocol.ramp_rate) else "jump"
                ),
                "hold_s": self.protocol.hold,
                "average": self.protocol.average,
                "rest_s": self.protocol.rest,
                "lead_in_s": self.protocol.lead_in,
                "holds_from_record": any(b.hold is not None for b in self.smap.branches),
            },
        }


def calibrate(
    smap: StaticMap,
    initial: SRMParams,
    *,
    names: Sequence[str] | None = None,
    protocol: SweepProtocol | None = None,
    max_nfev: int = 30,
    diff_step: float = 1e-3,
    ftol: float = 1e-8,
    x_scale: Any = 1.0,
    log_positive: bool = True,
    damping_follows_density: bool = True,
    timing_gain: float | None = None,
    nthread: int = 1,
    progress: Callable[[int, float, np.ndarray], None] | None = None,
) -> CalibrationResult:
    """Fit the static-map parameters ``names`` of ``initial`` to the loop ``smap`` (paper II.C.2).

    Bounded trust-region least squares of the misfit of both branches (rad). The solver works in
    log(value / scale) for parameters bounded away from 0 (``log_positive``), else value / scale,
    with scale = max(|initial value|, FitParameter.scale); the Jacobian is forward differences of
    step ``diff_step`` in those coordinates, its columns simulated as one batch. The damping moves
    with the density (``candidate_params``). A loop in moment is timed with ``timing_gain``
    (default the initial guess's gain; see ``simulate_static_map``). ``protocol`` defaults to the
    map's own (an identification record) or ``SweepProtocol()``. ``progress(iteration, cost,
    values)`` is called at every accepted iterate.
    """
    names = tuple(names) if names is not None else default_free_parameters(smap.input_kind)
    protocol = protocol or smap.protocol or SweepProtocol()
    unknown = [n for n in names if n not in FIT_PARAMETERS]
    if unknown or not names:
        raise ValueError(f"names must be a non-empty subset of {list(FIT_PARAMETERS)}, got {names}")
    fps = [FIT_PARAMETERS[n] for n in names]
    x0 = np.array([fp.get(initial) for fp in fps])
    lower = np.array([fp.lower for fp in fps])
    upper = np.array([fp.upper for fp in fps])
    bad = np.flatnonzero((x0 < lower) | (x0 > upper))
    if bad.size:
        fp = fps[bad[0]]
        raise ValueError(
            f"initial {fp.name} = {x0[bad[0]]:.6g} {fp.unit} is outside the fit bounds "
            f"[{fp.lower}, {fp.upper}]"
        )
    scale = np.array([max(abs(v), fp.scale) for v, fp in zip(x0, fps, strict=True)])
    # Solver coordinates: log(value / scale) for parameters bounded away from 0 (their errors are
    # relative, and products such as ratio x yield become sums), else value / scale.
    logp = (lower > 0) if log_positive else np.zeros(len(fps), dtype=bool)

    def to_u(v: np.ndarray) -> np.ndarray:
        return np.where(logp, np.log(np.where(logp, v, 1.0) / scale), v / scale)

    def from_u(u: np.ndarray) -> np.ndarray:
        return np.where(logp, scale * np.exp(np.where(logp, u, 0.0)), u * scale)

    lo, hi = to_u(lower), to_u(upper)

    g_timing = timing_gain if timing_gain is not None else initial.pneumatic_gain
    cache: dict[bytes, np.ndarray] = {}
    trace: list[np.ndarray] = []
    trace_cost: list[float] = []
    counts = {"f": 0, "j": 0}

    def candidate(u: np.ndarray) -> SRMParams:
        values = cast(Sequence[float], from_u(u))  # an ndarray, used as a sequence
        return candidate_params(
            initial, names, values, damping_follows_density=damping_follows_density
        )

    def simulate(us: Sequence[np.ndarray]) -> np.ndarray:
        x = simulate_static_map(
            [candidate(u) for u in us],
            smap,
            protocol=protocol,
            timing_gain=g_timing,
            nthread=nthread,
        )
        return residuals(x, smap)

    def fun(u: np.ndarray) -> np.ndarray:
        key = u.tobytes()
        if key not in cache:
            cache[key] = simulate([u])[0]
            counts["f"] += 1
        return cache[key]

    def jac(u: np.ndarray) -> np.ndarray:
        f0 = fun(u)
        h = diff_step * np.maximum(np.abs(u), 1.0)
        # Step inward at an upper bound, so every column stays feasible.
        h = np.where(u + h > hi, -h, h)
        cols = [u + h[i] * np.eye(len(u))[i] for i in range(len(u))]
        fs = simulate(cols)
        counts["j"] += 1
        trace.append(from_u(u))
        trace_cost.append(0.5 * float(f0 @ f0))
        if progress is not None:
            progress(len(trace) - 1, trace_cost[-1], trace[-1])
        return ((fs - f0) / h[:, None]).T

    t0 = time.perf_counter()
    sol = least_squares(
        fun,
        to_u(x0),
        jac=jac,
        bounds=(lo, hi),
        method="trf",
        x_scale=x_scale,
        max_nfev=max_nfev,
        xtol=1e-6,
        ftol=ftol,
        gtol=1e-8,
    )
    wall = time.perf_counter() - t0
    if not trace or not np.array_equal(trace[-1], from_u(sol.x)):
        trace.append(from_u(sol.x))
        trace_cost.append(float(sol.cost))
    r = sol.fun
    dof = max(r.size - len(names), 1)
    sigma2 = float(r @ r) / dof
    jj = sol.jac.T @ sol.jac
    try:
        cov = np.linalg.inv(jj) * sigma2
        dv_du = np.where(logp, from_u(sol.x), scale)
        stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * dv_du
    except np.linalg.LinAlgError:
        stderr = np.full(len(names), np.inf)
    fitted = candidate(sol.x)
    return CalibrationResult(
        params=fitted,
        initial=initial,
        smap=smap,
        names=names,
        values=from_u(sol.x),
        initial_values=x0,
        stderr=stderr,
        fitted_x1=smap.x1 + r,
        initial_x1=smap.x1 + cache[to_u(x0).tobytes()],
        trace=np.array(trace),
        trace_cost=np.array(trace_cost),
        nfev=counts["f"],
        njev=counts["j"],
        wall_time=wall,
        message=str(sol.message),
        protocol=protocol,
    )


# ---------------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------------


def calibration_header(result: CalibrationResult) -> str:
    """The comment block of a calibrated parameter file: where it came from and how good it is."""
    s = result.summary()
    held = s["held_at_prior"]
    rms = ", ".join(f"{b} {v:.2f}%" for b, v in s["rms_percent_of_range"].items())
    return "\n".join(
        [
            "Calibrated parameters of the SRM twin (srm.sysid.calibration,",
            "experiments/calibration.py).",
            f"Fitted to the static map {s['source'] or '(in memory)'} ({s['input_kind']} input).",
            f"Free: {', '.join(s['free'])}.",
            f"Held at the prior: {held} (a static map cannot separate it; see the",
            "docstring of srm.sysid.calibration).",
            f"RMS misfit (% of the {s['angle_range_rad']:.4g} rad angle range): {rms}.",
            "material.damping follows the density (the free decay's rate D / rho is kept);",
            "every other value is the initial guess's. Load with --params PATH.",
        ]
    )


def calibrated_toml(result: CalibrationResult, base: str | Path | None = None) -> str:
    """The calibrated parameter file: ``base`` (default models/srm.toml) with every value that
    differs in ``result.params`` replaced, each with the trailing comment ``calibrated: <value>
    from <prior>`` (the prior's own comment after it), every other line and comment kept as it is,
    and ``calibration_header`` on top. Loads back (``load_params``) to ``result.params``."""
    import tomlkit

    base_path = Path(base) if base is not None else DEFAULT_PARAMS_PATH
    doc = tomlkit.parse(base_path.read_text(encoding="utf-8"))
    prior = to_dict(result.initial)
    for sec, table in to_dict(result.params).items():
        section = cast(Any, doc.get(sec))  # a tomlkit Table
        if section is None:
            section = doc[sec] = tomlkit.table()
        for key, raw in table.items():
            value = float(raw) if isinstance(raw, float) else raw  # np.float64 -> float
            if key in section and section[key] == value:
                continue
            old = section.item(key).trivia.comment.lstrip("# ") if key in section else ""
            was = prior[sec][key]
            was = float(was) if isinstance(was, float) else was
            note = (
                f"calibrated: {value!r} from {was!r}"
                if value != was
                else f"initial guess of the calibration: {value!r}"
            )
            item = tomlkit.item(value)
            item.comment(f"{note}; prior: {old}" if old else note)
            section[key] = item
            section.item(key).trivia.comment_ws = "  "  # tomlkit leaves one space
    header = "".join(f"# {line}\n" for line in calibration_header(result).splitlines())
    return f"{header}\n{tomlkit.dumps(doc)}"


def write_calibration(
    result: CalibrationResult,
    out_dir: str | Path,
    *,
    toml_name: str = "calibrated.toml",
    base: str | Path | None = None,
) -> dict[str, Path]:
    """Write the calibrated TOML (``calibrated_toml``: ``base``, default models/srm.toml, with its
    comments, the fitted values replaced), the rebuilt MJCF (srm.xml, scene.xml) and
    calibration.json."""
    from srm.twin.mjcf import write_model

    out_dir = Path(out_dir)
    paths = {
        "params": atomic_write_text(out_dir / toml_name, calibrated_toml(result, base)),
        "mjcf": write_model(result.params, out_dir),
        "summary": atomic_write_json(out_dir / "calibration.json", result.summary()),
    }
    return paths
