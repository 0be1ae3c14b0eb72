"""The lab's signal chain in one place: regulator, transport delay, asymmetric lag, sensor latency.

Every stepping path (``Twin.step``, ``BatchTwin.step``, the dm_control ``Physics``/``Task``) runs
its physics through a ``Chain``: it says, for a span of physics steps, which chunks to run
natively (``mj_step(nstep=k)``), the set points in force in each, and after which chunk the
sensor's delayed reading is taken. A sample period is at most three chunks.

The chain, command to measurement:

1. ``command_to_pressures`` (saturation at pressure_max), then the regulator's **quantisation**
   (``pneumatics.pressure_resolution``, set points are multiples of it; 0 = analogue) and its
   **dead band** (``pneumatics.dead_band``: a group ignores a new set point closer than this to
   its last accepted one; 0 = none). The dead band's memory (the last accepted set points) is
   part of the chain's state.
2. **Ballooning** (``pneumatics.ballooning`` c, 1/bar): the chamber's gain grows with pressure,
   gamma(p) = gamma (1 + c p). It is applied as a static nonlinearity on each group's set point,
   p_eff = p (1 + c p), ahead of the regulator lag: exact at steady state (the moment is
   gamma p (1 + c p)); in transients the lag acts on p_eff rather than on p. The controller side
   keeps the nominal gamma; only the plant's moment carries (1 + c p).
   The 2-DoF twin's command (A_a, A_b) enters through ``command_to_pressures_2d`` (the least
   group pressures whose moment it is) and then passes the same regulators (``regulate_2d``).
3. **Transport delay**: the set point reaches the chamber ``regulator_dead_time + tubing_length
   / c_air`` after it is issued, c_air = 343 m/s, the speed of sound in air at 20 C (a pressure
   front travels down the tube at the speed of sound). The delay is rounded to whole physics
   steps; set points in flight wait in a FIFO (a delay may span several sample periods).
4. **Asymmetric lag**: the regulator is a first-order lag toward its set point (MuJoCo
   ``filterexact`` actuator) with time constant ``fill_time_constant`` while the chamber pressure
   rises and ``exhaust_time_constant`` while it falls. Within a chunk the set point is constant,
   so each group's pressure moves monotonically toward it and the direction is known at the
   chunk's start: the chunk sets ``actuator_dynprm[i, 0]`` accordingly (``Chunk.taus``).
5. **Sensor latency**: the sample read at t_k is the tip angle at t_k - ``sensor.latency``,
   rounded to whole physics steps; readings taken ahead of their sample wait in a FIFO. Before
   the first reading the robot is at rest: the FIFO starts full of the rest angle. A constant
   ``sensor.angle_bias`` is added to the measured angle (by the caller, at sampling).

With every field at its off value, a period is one chunk of ``substeps`` steps whose set points
are the command's pressures, read at its end: exactly the stepping without the chain.

Step counting: ``step`` counts the physics steps since reset; a command issued at step n takes
effect at step n + delay_steps; the reading "at step j" is the state after j steps, taken for
the sample at step j + latency_steps (samples fall at multiples of ``substeps``).
"""

from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from srm.twin.params import SRMParams
from srm.twin.pneumatics import command_to_pressures

SPEED_OF_SOUND = 343.0  # m/s, air at 20 C: a pressure front travels down the tubing at it


def lag_time_constants(
    ctrl: np.ndarray, act: np.ndarray, fill: np.ndarray | float, exhaust: np.ndarray | float
) -> np.ndarray:
    """The regulator's time constant for a chunk, per actuator: ``fill`` where the set point
    ``ctrl`` lies above the pressure ``act`` (the pressure will rise), else ``exhaust``."""
    return np.where(ctrl > act, fill, exhaust)


def transport_delay(params: SRMParams) -> float:
    """Command-to-chamber delay (s): regulator dead time + tubing length / speed of sound."""
    p = params.pneumatics
    return p.regulator_dead_time + p.tubing_length / SPEED_OF_SOUND


def command_vector(command: object) -> np.ndarray:
    """The 2-DoF command (A_a, A_b) (bar) as a new float (2,) array; ValueError for another shape
    or a non-finite entry, TypeError for entries that are no real numbers (strings, booleans,
    complex), each naming the value: ``np.asarray`` alone would broadcast or truncate them."""
    allowed = "(A_a, A_b), the pressure commands (bar) about the bending axes a and b"
    if isinstance(command, (str, bytes)):
        raise TypeError(f"command = {command!r}: expected {allowed}, not a string")
    try:
        a = np.asarray(command)
    except ValueError:  # a ragged sequence
        raise ValueError(
            f"command = {command!r}: not an array; expected shape (2,): {allowed}"
        ) from None
    if a.shape != (2,):
        raise ValueError(f"command = {command!r}: shape {a.shape}, expected (2,): {allowed}")
    if a.dtype.kind not in "iuf":
        raise TypeError(f"command = {command!r}: dtype {a.dtype}, expected real numbers: {allowed}")
    v = a.astype(float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"command = {command!r}: expected finite entries: {allowed}")
    return v


def command_to_pressures_2d(
    command: object, *, pressure_max: float, projections: np.ndarray
) -> tuple[np.ndarray, bool]:
    """Group pressures (bar) for the 2-DoF command (A_a, A_b) (bar), and whether a regulator
    saturated: the least pressures p >= 0 with projections @ p = (A_a, A_b), the moment gamma A.

    ``projections``: the model's (2, 3) group projections e_g (the tendon coefficients on the a
    and b hinges, ``srm.twin.reduction.Readout2D.projections``), in srm.twin.mjcf's chamber layout
    e_0 = (1, 0), e_1 = (-1/2, s), e_2 = (-1/2, -s). They sum to 0, so p and p + c (1, 1, 1) make
    the same moment: of these, the one with a group at 0 needs the least pressure in every group
    (it saturates last). It is built from the particular solution (A_a, A_b / 2s, -A_b / 2s) less
    its minimum, so with A_b = 0 it is the planar ``command_to_pressures`` exactly (A_a >= 0:
    group 0 at A_a; else groups 1 and 2 at |A_a|). A command outside the reachable hexagon puts a
    group above pressure_max: each regulator clips its own set point, as the hardware does (the
    moment then turns towards the unsaturated groups), and the command counts as saturated.
    """
    a = command_vector(command)
    half = a[1] / (2.0 * projections[1, 1])
    q = np.array([a[0], half, -half])
    pressures = (q - q.min()) + 0.0  # + 0.0: no -0.0 set points
    saturated = bool(pressures.max() > pressure_max)
    return np.minimum(pressures, pressure_max), saturated


def _whole_steps(seconds: float, h: float) -> int:
    """A duration rounded to whole physics steps (the chain acts at step boundaries)."""
    return round(seconds / h)


@dataclass(frozen=True)
class ChainConfig:
    """The chain's numbers for one simulation (all from SRMParams; see the module docstring)."""

    timestep: float  # s, physics step h
    substeps: int  # physics steps per sensor period
    delay_steps: int  # transport delay, whole physics steps
    latency_steps: int  # sensor latency, whole physics steps
    pressure_max: float  # bar
    fill_time_constant: float  # s
    exhaust_time_constant: float  # s
    pressure_resolution: float  # bar, 0 = off
    dead_band: float  # bar, 0 = off
    ballooning: float  # 1/bar, 0 = off
    angle_bias: float  # rad

    @classmethod
    def from_params(cls, params: SRMParams) -> ChainConfig:
        h = params.simulation.timestep
        p = params.pneumatics
        return cls(
            timestep=h,
            substeps=params.substeps,
            delay_steps=_whole_steps(transport_delay(params), h),
            latency_steps=_whole_steps(params.sensor.latency, h),
            pressure_max=p.pressure_max,
            fill_time_constant=p.fill_time_constant,
            exhaust_time_constant=p.exhaust_time_constant,
            pressure_resolution=p.pressure_resolution,
            dead_band=p.dead_band,
            ballooning=p.ballooning,
            angle_bias=params.sensor.angle_bias,
        )

    @classmethod
    def off(cls, *, timestep: float, substeps: int, pressure_max: float, tau: float) -> ChainConfig:
        """The chain with every imperfection off (a model loaded from XML without parameters)."""
        return cls(timestep, substeps, 0, 0, pressure_max, tau, tau, 0.0, 0.0, 0.0, 0.0)

    @property
    def asymmetric(self) -> bool:
        """Whether fill and exhaust lags differ (a chunk then sets the actuators' dynprm)."""
        return self.fill_time_constant != self.exhaust_time_constant

    def regulate(self, command: float, last: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """(accepted set points (bar), plant set points p_eff (bar), saturated) for a command.

        ``last``: the last accepted set points (the dead band's memory), (3,)."""
        pressures, saturated = command_to_pressures(command, pressure_max=self.pressure_max)
        accepted, plant = self.regulator(pressures, last)
        return accepted, plant, saturated

    def regulate_2d(
        self, command: np.ndarray, last: np.ndarray, projections: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """``regulate`` for the 2-DoF command (A_a, A_b) (bar, ``command_to_pressures_2d`` over
        the model's ``projections``): the same regulators after the allocation."""
        pressures, saturated = command_to_pressures_2d(
            command, pressure_max=self.pressure_max, projections=projections
        )
        accepted, plant = self.regulator(pressures, last)
        return accepted, plant, saturated

    def regulator(self, pressures: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(accepted, plant) set points of the three regulators for the group pressures (bar):
        quantisation, dead band (``last``: its memory), ballooning (module docstring, step 1-2)."""
        res = self.pressure_resolution
        if res > 0.0:
            q = np.round(pressures / res) * res
            pressures = np.where(q > self.pressure_max, q - res, q)
        if self.dead_band > 0.0:
            pressures = np.where(np.abs(pressures - last) < self.dead_band, last, pressures)
        c = self.ballooning
        plant = pressures * (1.0 + c * pressures) if c != 0.0 else pressures
        return pressures, plant


@dataclass(frozen=True)
class Chunk:
    """Run ``steps`` physics steps, first writing ``setpoints`` (None: keep the controls); after
    it, if ``sample`` is not None, take the sensor's reading for the sample at that step."""

    steps: int
    setpoints: np.ndarray | None
    sample: int | None


class Chain:
    """The schedule of one simulation or of a batch in lockstep (arrays with a leading nsim).

    ``issue(plant_setpoints)`` queues the set points issued now; ``plan(nstep)`` returns the
    chunks of the next nstep physics steps (and advances the step count); the caller runs each,
    writing its set points, calling ``lag_taus`` when the lag is asymmetric, and passing the tip
    angle(s) to ``record`` after a chunk whose ``sample`` is set; ``reading()`` then pops the
    sample's delayed angle.
    """

    def __init__(self, config: ChainConfig) -> None:
        self.config = config
        self.step = 0
        self.commands: deque[tuple[int, np.ndarray]] = deque()  # (effective step, set points)
        self.readings: deque[tuple[int, Any]] = deque()  # (sample step, tip angle(s))
        self.accepted: np.ndarray = np.zeros(3)  # the dead band's memory

    def reset(self, rest_angle: Any, accepted: np.ndarray) -> None:
        """Back to step 0: nothing in flight, the readings before the first at the rest angle."""
        self.step = 0
        self.commands.clear()
        self.readings.clear()
        self.accepted = accepted
        s, lat = self.config.substeps, self.config.latency_steps
        m = 1
        while m * s - lat <= 0:  # samples whose reading lies at or before the reset
            self.readings.append((m * s, copy.copy(rest_angle)))
            m += 1

    def issue(self, plant_setpoints: np.ndarray) -> np.ndarray | None:
        """Queue set points issued now; returns them if they are in force at once (no delay)."""
        effective = self.step + self.config.delay_steps
        if effective <= self.step:
            self.commands.clear()
            return plant_setpoints
        self.commands.append((effective, plant_setpoints))
        return None

    def plan(self, nstep: int) -> list[Chunk]:
        """The chunks of the next nstep physics steps; advances the step count past them."""
        cfg = self.config
        if nstep <= 0:
            return []
        s, lat = cfg.substeps, cfg.latency_steps
        start, end = self.step, self.step + nstep
        # Readings at step j (the state after j steps) with (j + latency) a multiple of s; only
        # those for samples at or after this span's end can still be read (reading() is called
        # at the end of a span), so j >= end - latency.
        lo = max(start + 1, end - lat)
        first_read = lo + (-(lo + lat)) % s
        cuts = {end}
        cuts.update(range(first_read, end + 1, s))
        cuts.update(e for e, _ in self.commands if start < e < end)
        chunks: list[Chunk] = []
        n = start
        for cut in sorted(cuts):
            setpoints = None
            while self.commands and self.commands[0][0] <= n:
                setpoints = self.commands.popleft()[1]
            sample = cut + lat if (cut + lat) % s == 0 and cut >= lo else None
            chunks.append(Chunk(cut - n, setpoints, sample))
            n = cut
        self.step = end
        return chunks

    def record(self, sample: int, angle: Any) -> None:
        """The tip angle(s) after a chunk whose ``sample`` is set, for that sample."""
        while self.readings and self.readings[0][0] < self.step:
            self.readings.popleft()  # samples passed unread (a caller stepping off the grid)
        self.readings.append((sample, angle))

    def reading(self, default: Any = None) -> Any:
        """The delayed tip angle(s) for the sample at the current step; ``default`` if there is
        none (a caller sampling off the period grid), or RuntimeError without a default."""
        while self.readings and self.readings[0][0] < self.step:
            self.readings.popleft()  # samples skipped by a caller stepping off the grid
        if not self.readings or self.readings[0][0] != self.step:
            if default is not None:
                return default
            raise RuntimeError(
                f"no sensor reading for step {self.step}: step the chain in whole sample periods"
            )
        return self.readings.popleft()[1]

    def lag_taus(self, ctrl: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Each actuator's time constant for a chunk (``lag_time_constants``)."""
        cfg = self.config
        return lag_time_constants(ctrl, act, cfg.fill_time_constant, cfg.exhaust_time_constant)

    # --- save / restore ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "commands": [(e, np.array(v, copy=True)) for e, v in self.commands],
            "readings": [(k, copy.copy(a)) for k, a in self.readings],
            "accepted": np.array(self.accepted, copy=True),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.step = state["step"]
        self.commands = deque((e, np.array(v, copy=True)) for e, v in state["commands"])
        self.readings = deque((k, copy.copy(a)) for k, a in state["readings"])
        self.accepted = np.array(state["accepted"], copy=True)
