"""Calibrate the twin's static map (paper II.C.2, Fig. 2) to a measured quasi-static loop.

A lab identifies the static map of its robot: the pressure (or the actuation moment) stepped slowly
up and then down, the settled tip angle x1 recorded on both branches. This module fits the physical
parameters that shape that map in the MJCF until the twin's own loop matches:

- ``load_static_map``: the measured loop from a CSV table or from the ``"loop"`` entry of an
  ``identification.json`` (``srm identify``), validated with messages that name the line and column.
- ``simulate_static_map``: the same staircase run on the twin for many candidate parameter sets at
  once (``BatchTwin``), replaying the lab's protocol (``SweepProtocol``: ramps, holds),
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

import csv
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from srm.twin.atomic import atomic_write_json, atomic_write_text
from srm.twin.params import SRMParams, dump_toml

INPUT_KINDS = ("command", "moment")  # bar (signed pressure command A) or N m (gamma A)
INPUT_UNITS = {"command": "bar", "moment": "N m"}
BRANCHES = ("ascending", "descending")
MIN_BRANCH_POINTS = 3


class StaticMapError(ValueError):
    """A static-map table is missing a column or a branch, or holds values that cannot be a loop."""


# ---------------------------------------------------------------------------------------------
# The measured loop
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Branch:
    """One branch of the loop in its recorded order: inputs (bar or N m) and settled x1 (rad)."""

    name: str  # "ascending" or "descending"
    input: np.ndarray  # (n,) bar or N m
    x1: np.ndarray  # (n,) rad
    hold: np.ndarray | None = None  # (n,) samples held at each point, where the record says

    def __post_init__(self) -> None:
        if self.name not in BRANCHES:
            raise StaticMapError(f"branch must be one of {BRANCHES}, got {self.name!r}")
        u = np.asarray(self.input, dtype=float)
        x = np.asarray(self.x1, dtype=float)
        object.__setattr__(self, "input", u)
        object.__setattr__(self, "x1", x)
        if u.ndim != 1 or u.shape != x.shape:
            raise StaticMapError(
                f"{self.name} branch: input and x1 must be 1-D of equal length, got shapes "
                f"{u.shape} and {x.shape}"
            )
        if self.hold is not None:
            h = np.asarray(self.hold, dtype=float)
            if h.shape != u.shape or not np.all((h >= 1) & (h == np.round(h))):
                raise StaticMapError(
                    f"{self.name} branch: hold must hold one whole number of samples >= 1 per "
                    f"point ({u.size}), got {np.asarray(self.hold).tolist()[:5]}..."
                )
            object.__setattr__(self, "hold", h.astype(int))
        if u.size < MIN_BRANCH_POINTS:
            raise StaticMapError(
                f"{self.name} branch: expected at least {MIN_BRANCH_POINTS} points, got {u.size}"
            )
        for what, arr in (("input", u), ("x1", x)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise StaticMapError(
                    f"{self.name} branch: {what} holds {bad.size} non-finite value(s), the first "
                    f"at point {bad[0]} ({arr[bad[0]]})"
                )
        steps = np.diff(u) if self.name == "ascending" else -np.diff(u)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            i = int(bad[0])
            word = "increase" if self.name == "ascending" else "decrease"
            raise StaticMapError(
                f"{self.name} branch: the input must {word} strictly from point to point, but "
                f"point {i + 1} ({u[i + 1]:.6g}) follows point {i} ({u[i]:.6g})"
            )


@dataclass(frozen=True)
class StaticMap:
    """A measured quasi-static loop (paper Fig. 2): both branches, in recorded order."""

    input_kind: str  # "command" (bar) or "moment" (N m)
    branches: tuple[Branch, Branch]
    source: str = ""
    protocol: SweepProtocol | None = None  # how it was recorded, where the file says

    def __post_init__(self) -> None:
        if self.input_kind not in INPUT_KINDS:
            raise StaticMapError(
                f"input_kind must be one of {INPUT_KINDS}, got {self.input_kind!r}"
            )
        names = sorted(b.name for b in self.branches)
        if names != sorted(BRANCHES):
            raise StaticMapError(
                "a static map needs one ascending and one descending branch, got "
                f"{[b.name for b in self.branches]}"
            )

    def branch(self, name: str) -> Branch:
        """The branch called ``name`` ("ascending" or "descending")."""
        for b in self.branches:
            if b.name == name:
                return b
        raise KeyError(name)

    @property
    def x1(self) -> np.ndarray:
        """All measured x1 (rad) in recorded order, (n_total,)."""
        return np.concatenate([b.x1 for b in self.branches])

    @property
    def input(self) -> np.ndarray:
        """All inputs (bar or N m) in recorded order, (n_total,)."""
        return np.concatenate([b.input for b in self.branches])

    @property
    def angle_range(self) -> float:
        """max x1 - min x1 over both branches (rad)."""
        x = self.x1
        return float(x.max() - x.min())

    def branch_slices(self) -> dict[str, slice]:
        """Where each branch sits in the recorded-order arrays."""
        out, start = {}, 0
        for b in self.branches:
            out[b.name] = slice(start, start + b.x1.size)
            start += b.x1.size
        return out

    def commands(self, gamma: float) -> np.ndarray:
        """The pressure commands (bar) in recorded order for a twin of gain gamma (N m/bar)."""
        return self.input if self.input_kind == "command" else self.input / gamma

    def subsample(self, every: int) -> StaticMap:
        """Every ``every``-th point of each branch, both ends kept (fewer points to simulate)."""
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        out = []
        for b in self.branches:
            idx = np.unique(np.r_[np.arange(0, b.x1.size, every), b.x1.size - 1])
            hold = b.hold[idx] if b.hold is not None else None
            out.append(Branch(b.name, b.input[idx], b.x1[idx], hold))
        return StaticMap(
            self.input_kind, (out[0], out[1]), source=self.source, protocol=self.protocol
        )

    def to_csv(self, header: str = "") -> str:
        """The loop as the CSV that ``read_static_map_csv`` reads (header lines become comments)."""
        buf = io.StringIO()
        for line in header.splitlines():
            buf.write(f"# {line}".rstrip() + "\n")
        holds = all(b.hold is not None for b in self.branches)
        buf.write(f"{self.input_kind},x1,branch" + (",hold\n" if holds else "\n"))
        for b in self.branches:
            for i, (u, x) in enumerate(zip(b.input, b.x1, strict=True)):
                tail = f",{b.hold[i]}" if holds else ""  # type: ignore[index]
                buf.write(f"{u:.6f},{x:.7f},{b.name}{tail}\n")
        return buf.getvalue()


def _number(text: str, *, where: str, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise StaticMapError(f"{where}: column {column!r} = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise StaticMapError(f"{where}: column {column!r} = {text!r} is not a finite number")
    return value


def read_static_map_csv(path: str | Path) -> StaticMap:
    """Read a loop table: columns ``command`` (bar) or ``moment`` (N m), ``x1`` (rad), ``branch``.

    Lines starting with ``#`` are comments. Rows of one branch are contiguous and in recorded
    order; the ascending branch's input increases strictly and the descending one's decreases.
    An optional ``hold`` column gives the samples each point was held (replayed by the fit).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise StaticMapError(f"static-map file not found: {path}") from None
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise StaticMapError(f"{path}: no header row and no data (only comments or blank lines)")
    rows = list(csv.reader([line for _, line in lines]))
    header = [h.strip().lower() for h in rows[0]]
    expected = "columns: branch, x1 (rad), and one of command (bar) or moment (N m)"
    kinds = [k for k in INPUT_KINDS if k in header]
    missing = [c for c in ("x1", "branch") if c not in header]
    if not kinds:
        missing.insert(0, "command or moment")
    if missing:
        raise StaticMapError(
            f"{path}: missing column(s) {missing}; expected {expected}; got header {header}"
        )
    if len(kinds) > 1:
        raise StaticMapError(
            f"{path}: holds both 'command' and 'moment' columns; give one input ({expected})"
        )
    kind = kinds[0]
    i_u, i_x, i_b = header.index(kind), header.index("x1"), header.index("branch")
    i_h = header.index("hold") if "hold" in header else None
    blocks: list[tuple[str, list[float], list[float], list[float]]] = []
    for (lineno, _), row in zip(lines[1:], rows[1:], strict=True):
        where = f"{path}, line {lineno}"
        if len(row) != len(header):
            raise StaticMapError(f"{where}: expected {len(header)} fields, got {len(row)}")
        name = row[i_b].strip().lower()
        if name not in BRANCHES:
            raise StaticMapError(
                f"{where}: column 'branch' = {row[i_b]!r}; allowed values {list(BRANCHES)}"
            )
        u = _number(row[i_u], where=where, column=kind)
        x = _number(row[i_x], where=where, column="x1")
        h = _number(row[i_h], where=where, column="hold") if i_h is not None else 1.0
        if h < 1 or h != round(h):
            raise StaticMapError(
                f"{where}: column 'hold' = {row[i_h]!r} is not a whole number >= 1"
            )
        if not blocks or blocks[-1][0] != name:
            if any(b[0] == name for b in blocks):
                raise StaticMapError(
                    f"{where}: the {name} branch resumes after the other one; the rows of each "
                    "branch must be contiguous, in recorded order"
                )
            blocks.append((name, [], [], []))
        blocks[-1][1].append(u)
        blocks[-1][2].append(x)
        blocks[-1][3].append(h)
        if len(blocks[-1][1]) >= 2:
            prev, step = blocks[-1][1][-2], u - blocks[-1][1][-2]
            if (step <= 0) if name == "ascending" else (step >= 0):
                word = "increase" if name == "ascending" else "decrease"
                raise StaticMapError(
                    f"{where}: non-monotonic {kind} steps: on the {name} branch the {kind} must "
                    f"{word} strictly, but {u:.6g} follows {prev:.6g}"
                )
    present = [b[0] for b in blocks]
    if len(blocks) < 2:
        only = f"only the {present[0]} branch" if present else "no data rows"
        other = [b for b in BRANCHES if b not in present]
        raise StaticMapError(
            f"{path}: holds {only}; a static map needs both branches (missing: {other})"
        )
    try:
        branches = tuple(
            Branch(n, np.array(u), np.array(x), np.array(h) if i_h is not None else None)
            for n, u, x, h in blocks
        )
        return StaticMap(kind, branches, source=str(path))  # type: ignore[arg-type]
    except StaticMapError as exc:
        raise StaticMapError(f"{path}: {exc}") from None


def static_map_from_loop(
    loop: dict[str, Any], *, source: str = "", sweep: dict[str, Any] | None = None
) -> StaticMap:
    """The loop of an ``identification.json`` (``srm.control.identification.SweepResult.to_dict``).

    ``command`` (bar, ascending grid; else ``tau`` in N m), ``x1_ascending`` and ``x1_descending``
    on that grid; the descending branch was recorded from the top down, so it is reversed here.
    With ``hold_ascending``/``hold_descending`` (samples per point) the map carries the
    identification's protocol (``identification_protocol``) for the fit to replay; a descending
    point held 0 samples (the shared top of the loop) is the ascending one and is dropped.
    """
    where = source or "identification loop"
    kind = "command" if "command" in loop else "moment" if "tau" in loop else None
    need = [k for k in ("x1_ascending", "x1_descending") if k not in loop]
    if kind is None:
        need.insert(0, "command (or tau)")
    if need:
        raise StaticMapError(f"{where}: missing key(s) {need}; got {sorted(loop)}")
    try:
        grid = np.asarray(loop["command" if kind == "command" else "tau"], dtype=float)
        up = np.asarray(loop["x1_ascending"], dtype=float)
        dn = np.asarray(loop["x1_descending"], dtype=float)
        holds = [
            np.asarray(loop[k], dtype=float) if k in loop else None
            for k in ("hold_ascending", "hold_descending")
        ]
    except (TypeError, ValueError) as exc:
        raise StaticMapError(
            f"{where}: the loop entries must be lists of numbers ({exc})"
        ) from None
    if not grid.shape == up.shape == dn.shape:
        raise StaticMapError(
            f"{where}: the grid and both branches must have equal lengths, got {grid.shape}, "
            f"{up.shape} and {dn.shape}"
        )
    h_up, h_dn = (
        holds if all(h is not None and h.shape == grid.shape for h in holds) else (None,) * 2
    )
    g_dn, x_dn = grid[::-1], dn[::-1]
    protocol = None
    if h_up is not None and h_dn is not None:
        h_dn = h_dn[::-1]
        keep = h_dn > 0
        g_dn, x_dn, h_dn = g_dn[keep], x_dn[keep], h_dn[keep]
        rate = float(loop.get("sample_rate", 25.0))
        protocol = identification_protocol(sweep or {}, rate=rate, holds=np.r_[h_up, h_dn])
    try:
        branches = (
            Branch("ascending", grid, up, h_up),
            Branch("descending", g_dn, x_dn, h_dn),
        )
        return StaticMap(kind, branches, source=source, protocol=protocol)  # type: ignore[arg-type]
    except StaticMapError as exc:
        raise StaticMapError(f"{where}: {exc}") from None


def identification_protocol(
    sweep: dict[str, Any], *, rate: float, holds: np.ndarray
) -> SweepProtocol:
    """The protocol of ``srm.control.identification.static_sweep`` as far as its record tells.

    It jumps from set point to set point (no ramp) and holds each until settled (the recorded
    samples per point); x1 is the mean of the last ``settle_samples``. Before the loop it rests at
    0 bar for its noise estimate (at least two blocks of ``noise_samples``) and settles at the
    first set point; that settling time is not recorded and is taken as 3 s.
    """
    return SweepProtocol(
        ramp_rate=math.inf,
        hold=float(np.median(holds)) / rate,
        average=int(sweep.get("settle_samples", 10)),
        rest=2 * int(sweep.get("noise_samples", 50)) / rate,
        lead_in=3.0,
    )


def load_static_map(path: str | Path) -> StaticMap:
    """A measured loop from a CSV table or an ``identification.json`` (its ``"loop"`` entry)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        return read_static_map_csv(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise StaticMapError(f"static-map file not found: {path}") from None
    except json.JSONDecodeError as exc:
        raise StaticMapError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or "loop" not in data:
        keys = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise StaticMapError(f"{path}: no 'loop' entry (the srm identify static sweep); got {keys}")
    sweep = data.get("config", {}).get("sweep") if isinstance(data.get("config"), dict) else None
    return static_map_from_loop(data["loop"], source=str(path), sweep=sweep)


# ---------------------------------------------------------------------------------------------
# The quasi-static sweep on the twin
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepProtocol:
    """The quasi-static staircase played on the twin (paper II.C.2): ramp to each set point, hold.

    From the virgin rest (after ``rest`` s at 0 bar) the command moves to every set point in turn
    along a ramp of ``ramp_rate`` (one small step per sensor period, standing in for the paper's
    5 mbar steps; ``inf`` jumps), then holds it (``hold``, or the map's own per-point holds, plus
    ``lead_in`` at the first point); x1 is the mean of the last ``average`` samples of the hold.

    The loop depends on this protocol, so the fit replays the lab's exactly. The rod rings (first
    bending mode 5.4 Hz, damping ratio 0.09 on the default twin) and the hysteretic element
    remembers every small reversal of a joint, so the ramp rate and which set points are visited
    leave their imprint: halving the ramp rate or skipping every other set point moved the default
    twin's loop by about 2e-3 rad RMS (doubling the hold, by 3e-4 rad). The default, 0.2 bar/s
    ramps and 1 s holds averaged whole, keeps a candidate sweep of the sample's 81 set points near
    130 s of simulated time. The rod still moves during a hold (about 1.7e-3 rad peak to peak,
    mostly the end of the approach), but the mean of its last 0.2 s differs from the whole hold's
    by < 1e-4 rad: settled within the sensor's noise, and replayed identically for every candidate.
    """

    ramp_rate: float = 0.2  # bar/s between set points (and from rest to the first one); inf: jumps
    hold: float = 1.0  # s at each set point (where the map records no holds of its own)
    average: int = 25  # samples at the end of each hold (all of a 1 s hold at 25 Hz)
    rest: float = 0.0  # s at 0 bar after the reset, before the sweep
    lead_in: float = 0.0  # s at the first set point before its recorded hold

    def __post_init__(self) -> None:
        if not self.ramp_rate > 0 or not self.hold > 0:
            raise ValueError(
                "SweepProtocol.ramp_rate must be > 0 bar/s and hold > 0 s, got "
                f"{self.ramp_rate} and {self.hold}"
            )
        if not self.rest >= 0 or not self.lead_in >= 0:
            raise ValueError(
                f"SweepProtocol.rest and lead_in must be >= 0 s, got {self.rest} and {self.lead_in}"
            )
        if self.average < 1:
            raise ValueError(f"SweepProtocol.average must be >= 1 sample, got {self.average}")

    def hold_samples(self, rate: float) -> int:
        """Samples per hold at a sensor rate (Hz); at least ``average``."""
        return max(round(self.hold * rate), self.average)

    def ramp_samples(self, delta: float, rate: float) -> int:
        """Samples of the ramp over a command change of ``delta`` (bar) at a sensor rate (Hz)."""
        return max(math.ceil(abs(delta) * rate / self.ramp_rate - 1e-9), 1)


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
    zero = np.zeros(len(params))
    for _ in range(round(protocol.rest * rate)):
        bt.step(zero)
    out = np.empty((len(params), commands.shape[0]))
    previous = zero
    for i, target in enumerate(commands):
        delta = target - previous
        n_ramp = protocol.ramp_samples(float(timing[i] - (timing[i - 1] if i else 0.0)), rate)
        for k in range(1, n_ramp):
            bt.step(previous + delta * (k / n_ramp))
        n_hold = int(holds[i]) + (round(protocol.lead_in * rate) if i == 0 else 0)
        n_avg = min(protocol.average, int(holds[i]))
        acc = np.zeros(len(params))
        for k in range(n_hold):
            x1, _ = bt.step(target)
            if k >= n_hold - n_avg:
                acc += x1
        out[:, i] = acc / n_avg
        previous = target
    return out


# ---------------------------------------------------------------------------------------------
# The parameters that shape the static map
# ---------------------------------------------------------------------------------------------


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
        return candidate_params(
            initial, names, from_u(u), damping_follows_density=damping_follows_density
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
            "Calibrated parameters of the SRM twin (control.calibration,",
            "experiments/calibration.py).",
            f"Fitted to the static map {s['source'] or '(in memory)'} ({s['input_kind']} input).",
            f"Free: {', '.join(s['free'])}.",
            f"Held at the prior: {held} (a static map cannot separate it; see the",
            "docstring of control.calibration).",
            f"RMS misfit (% of the {s['angle_range_rad']:.4g} rad angle range): {rms}.",
            "material.damping follows the density (the free decay's rate D / rho is kept);",
            "every other value is the initial guess's. Load with --params PATH.",
        ]
    )


def write_calibration(
    result: CalibrationResult, out_dir: str | Path, *, toml_name: str = "calibrated.toml"
) -> dict[str, Path]:
    """Write the calibrated TOML, the rebuilt MJCF (srm.xml, scene.xml) and calibration.json."""
    from srm.twin.mjcf import write_model

    out_dir = Path(out_dir)
    paths = {
        "params": atomic_write_text(
            out_dir / toml_name, dump_toml(result.params, header=calibration_header(result))
        ),
        "mjcf": write_model(result.params, out_dir),
        "summary": atomic_write_json(out_dir / "calibration.json", result.summary()),
    }
    return paths


# ---------------------------------------------------------------------------------------------
# The shipped sample: a synthetic stand-in for lab data
# ---------------------------------------------------------------------------------------------

SAMPLE_PROTOCOL = SweepProtocol()  # the lab's protocol, which the fit replays
SAMPLE_STEP = 0.1  # bar between commands
SAMPLE_SEED = 2024


def sample_commands(step: float = SAMPLE_STEP, limit: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The sample's set points (bar): -limit..limit ascending, limit - step..-limit descending."""
    n = round(2 * limit / step)
    up = np.round(-limit + step * np.arange(n + 1), 9)
    return up, up[::-1][1:]


def make_sample(
    params: SRMParams,
    *,
    step: float = SAMPLE_STEP,
    seed: int = SAMPLE_SEED,
    protocol: SweepProtocol = SAMPLE_PROTOCOL,
) -> StaticMap:
    """A measured-like loop: the twin of ``params`` with its sensor noise, run by ``protocol``."""
    up, dn = sample_commands(step, params.pneumatics.command_limit)
    skeleton = StaticMap(
        "command", (Branch("ascending", up, np.zeros_like(up)), Branch("descending", dn, 0 * dn))
    )
    x1 = simulate_static_map([params], skeleton, protocol=protocol, noise=True, seeds=[seed])[0]
    return StaticMap(
        "command",
        (Branch("ascending", up, x1[: up.size]), Branch("descending", dn, x1[up.size :])),
        source="synthetic",
    )


def sample_header(params: SRMParams, *, params_file: str, seed: int = SAMPLE_SEED) -> str:
    """The sample CSV's header comment: it says loudly that the data are synthetic."""
    p = SAMPLE_PROTOCOL
    return "\n".join(
        [
            "SYNTHETIC STAND-IN FOR LAB DATA - not a measurement of any real robot.",
            "Generated by control.calibration.make_sample on the twin (srm.twin.batch.BatchTwin)",
            f"with the parameters in {params_file}",
            "(deliberately different from models/srm.toml), plus the EM sensor's noise",
            f"({params.sensor.angle_noise} rad per sample, seed {seed}).",
            "Quasi-static loop of paper II.C.2 / Fig. 2: from rest the command ramps at",
            f"{p.ramp_rate} bar/s to each set point in turn (every {SAMPLE_STEP} bar from -2 up to",
            f"+2 and back down) and holds it {p.hold} s; x1 is the mean of the last {p.average}",
            "samples (25 Hz) of each hold. Regenerate with: python -m srm.control.calibration",
            "Columns: command (bar, signed pressure command A), x1 (rad, tip angle),",
            "branch (ascending | descending), rows in recorded order.",
        ]
    )


def write_sample(
    params: SRMParams, csv_path: str | Path, params_path: str | Path, *, seed: int = SAMPLE_SEED
) -> StaticMap:
    """Generate the sample loop and write it (CSV) with the parameters that made it (TOML)."""
    csv_path, params_path = Path(csv_path), Path(params_path)
    smap = make_sample(params, seed=seed)
    atomic_write_text(
        params_path,
        dump_toml(
            params,
            header=(
                f"Parameters that generated {csv_path.name} (a synthetic stand-in for lab data).\n"
                "Its static-map parameters differ deliberately from models/srm.toml; every other\n"
                "value equals it. Regenerate both files with: python -m srm.control.calibration"
            ),
        ),
    )
    atomic_write_text(
        csv_path, smap.to_csv(sample_header(params, params_file=params_path.name, seed=seed))
    )
    return smap


def sample_true_params(base: SRMParams) -> SRMParams:
    """The sample's generating parameters: ``base`` with its static-map parameters moved 8-40%."""
    m, h = base.material, base.hysteresis

    def r(x: float) -> float:
        return float(f"{x:.10g}")  # no binary tails in the TOML

    return base.replace(
        material={
            "youngs_modulus": r(1.10 * m.youngs_modulus),  # invisible to a map in pressure alone
            "density": r(1.12 * m.density),
            # The decay rate D / rho of base: base's damping is what a free decay on this robot
            # would give with base's density (paper II.C.1), so the fit's coupling is consistent.
            "damping": r(1.12 * m.damping),
            "stiffness_quadratic": r(m.stiffness_quadratic + 0.02),
            "stiffness_cubic": r(1.40 * m.stiffness_cubic),
        },
        pneumatics={"gain_efficiency": r(0.92 * base.pneumatics.gain_efficiency)},
        hysteresis={
            "stiffness_ratio": r(0.84 * h.stiffness_ratio),
            "yield_curvature": r(1.15 * h.yield_curvature),
        },
    )


SAMPLE_CSV = Path(__file__).resolve().parents[1] / "models" / "data" / "static_map_sample.csv"
SAMPLE_PARAMS = SAMPLE_CSV.with_name("static_map_sample_params.toml")


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the shipped sample from models/srm.toml: ``python -m srm.control.calibration``."""
    import argparse

    from srm.twin.params import load_params

    parser = argparse.ArgumentParser(
        prog="python -m srm.control.calibration", description=main.__doc__
    )
    parser.add_argument("--params", default=None, help="base parameters (default models/srm.toml)")
    parser.add_argument("--csv", default=str(SAMPLE_CSV), help="sample CSV to write")
    parser.add_argument("--seed", type=int, default=SAMPLE_SEED, help="sensor-noise seed")
    args = parser.parse_args(argv)
    csv_path = Path(args.csv)
    params_path = csv_path.with_name(csv_path.stem + "_params.toml")
    smap = write_sample(
        sample_true_params(load_params(args.params)), csv_path, params_path, seed=args.seed
    )
    print(f"wrote {csv_path} ({smap.x1.size} points) and {params_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
