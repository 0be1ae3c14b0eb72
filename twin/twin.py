"""The twin: MuJoCo physics + hysteretic element + pneumatics + EM sensor + CC reduction.

``Twin.step(A)`` holds the signed pressure command A (bar) for one sensor period (zero-order hold),
runs the physics substeps, and samples the sensor. ``observe()`` is what a lab measures;
``truth()`` is what only a twin can know (z_true, the joint angles, the CC residual).

``Twin2D`` is the twin bending in any plane (``srm.twin.mjcf``'s dof = 2): its command is the
2-vector (A_a, A_b) (bar) about the hinge axes a and b, its measurement and truth the 2-vectors of
``srm.twin.reduction.Readout2D``. Both run one stepping path (``_TwinBase``: build, reset, the
signal chain's schedule, the divergence check, observe/truth, save/restore), so the 2-DoF twin
goes through the planar twin's lab chain and the planar twin's numbers stay what they were.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Protocol, TypeVar, cast

import mujoco
import numpy as np
from srm.twin import plugin
from srm.twin.chain import Chain, ChainConfig, command_vector
from srm.twin.mjcf import compile_twin
from srm.twin.params import SRMParams, load_params
from srm.twin.reduction import Readout, Readout2D, ReadoutBase, Reduction, Reduction2D
from srm.twin.sensors import EMSensor, EMSensor2D, Measurement, Measurement2D

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class SimulationDiverged(RuntimeError):
    """The physics produced NaN/Inf or a MuJoCo warning; carries the last good state."""

    def __init__(self, message: str, *, time: float, last_good_state: dict[str, Any]):
        super().__init__(message)
        self.time = time
        self.last_good_state = last_good_state


@dataclass(frozen=True)
class Truth:
    """Ground truth at the current sample (for evaluation and recordings, never for control)."""

    t: float  # s
    x1: float  # rad, true tip angle
    x2: float  # rad/s, true tip rate
    z_true: float  # N m, true hysteresis moment of eq. 1b
    tau: float  # N m, actuation moment of the current (lagged) regulator pressures
    qpos: np.ndarray  # rad, hinge angles (N,)
    cc_residual: float  # rad, N x RMS deviation of the hinge angles from their mean
    # bar, the three group pressures after the regulator lag (with ballooning, the effective
    # p (1 + c p) whose gamma-multiple is the moment)
    pressures: np.ndarray
    # bar, the set points in force at the chambers (after the transport delay; p_eff likewise)
    command_pressures: np.ndarray
    saturated: bool  # the last command exceeded the regulators' range


@dataclass(frozen=True)
class Truth2D:
    """``Truth`` of the 2-DoF twin: the 1-DoF quantities as 2-vectors about the axes (a, b)."""

    t: float  # s
    x1: np.ndarray  # rad, true tip angles (theta_a, theta_b), the joint sums (2,)
    x2: np.ndarray  # rad/s, their rates (2,)
    z_true: np.ndarray  # N m, the element's z about each axis, J^T (restoring moments) (2,)
    tau: np.ndarray  # N m, the actuation moment of the lagged pressures about each axis (2,)
    qpos: np.ndarray  # rad, the hinge angles in pair order a_1, b_1, a_2, ... (2N,)
    cc_residual: float  # rad, over both axes (srm.twin.reduction.Reduction2D.cc_residual)
    pressures: np.ndarray  # bar, the three group pressures after the regulator lag
    command_pressures: np.ndarray  # bar, the set points in force at the chambers
    saturated: bool  # the last command put a group above the regulators' range


def check_warnings(data: mujoco.MjData) -> list[str]:
    """Names of the MuJoCo warnings raised so far (Menagerie's model test treats them as errors)."""
    counts = data.warning.number  # one vectorised read; the names only when something is set
    if not counts.any():
        return []
    return [mujoco.mjtWarning(i).name for i in np.flatnonzero(counts)]


class _Sensor(Protocol):
    """What the stepping path needs of a sensor (``EMSensor``, ``EMSensor2D``)."""

    @property
    def x1(self) -> Any: ...
    @property
    def x2(self) -> Any: ...
    def reset(self, angle: Any) -> None: ...
    def sample(self, angle: Any) -> tuple[Any, Any]: ...
    def get_state(self) -> Any: ...
    def set_state(self, state: Any) -> None: ...


MeasurementT = TypeVar("MeasurementT", Measurement, Measurement2D)
TruthT = TypeVar("TruthT", Truth, Truth2D)


class _TwinBase(Generic[MeasurementT, TruthT]):
    """The stepping path of ``Twin`` and ``Twin2D``: build, reset, the signal chain's period, the
    divergence check, what a lab sees and what only a twin knows, save/restore. A subclass binds
    its dof, readout, sensor and command."""

    _dof: ClassVar[int]  # srm.twin.mjcf's dof: the hinges per segment
    _readout_type: ClassVar[type[ReadoutBase]]
    _measurement_type: Callable[[float, Any, Any], MeasurementT]  # (t, x1, x2)
    _truth_type: Callable[..., TruthT]
    approximate_2d = False  # the 2-DoF element's approximation (Twin2D)

    readout: ReadoutBase
    reduction: Any  # the readout's
    gamma: Any  # N m/bar, the readout's (per axis on two)
    sensor: _Sensor
    command: Any
    rng: np.random.Generator  # the sensor's noise (axis a's, for the 2-DoF twin)
    hstate: np.ndarray | None  # the element's state (natively a view of plugin_state)
    saturated: bool
    sample_index: int
    _measurement: MeasurementT

    def __init__(
        self,
        params: SRMParams | None = None,
        seed: int = 0,
        *,
        xml: str | None = None,
        native: bool | None = None,
    ) -> None:
        """``xml``: MJCF text of the twin (default: built from params). ``native``: None uses the
        ``srm.hysteresis`` engine plugin where it loads, else the Python element; True requires
        the plugin, False forces the Python element (the readable reference)."""
        self.params = params if params is not None else load_params()
        approximate_2d = self.approximate_2d
        if xml is None:
            compiled = compile_twin(
                self.params, native=native, dof=self._dof, approximate_2d=approximate_2d
            )
        else:  # the text is the model (compile_twin refuses approximate_2d beside it): the
            # readout checks its dof
            compiled = compile_twin(
                self.params, xml=xml, native=native, approximate_2d=approximate_2d
            )
        self.model = compiled.model
        self.native = compiled.native
        self.data = mujoco.MjData(self.model)
        # On the Python path the element runs beside MuJoCo; natively it only reads the plugin's
        # state for z_true.
        self.readout = self._readout_type.from_declaration(
            self.model, compiled.declaration, advanced=self.native
        )
        self.element = self.readout.element
        self.dofs = self.readout.dofs
        self._sel = self.readout.sel
        self.reduction = self.readout.reduction
        self._act_ids = self.readout.act_ids
        self.gamma = self.readout.gamma  # N m/bar
        self.substeps = self.params.substeps
        self.period = 1.0 / self.params.sensor.rate
        self._home = self.readout.home
        self._state_size = mujoco.mj_stateSize(self.model, _STATE_SPEC)
        # The signal chain (srm.twin.chain): regulator, transport delay, asymmetric lag, latency.
        self.chain = Chain(ChainConfig.from_params(self.params))
        self._act_adr = self.readout.act_adr
        self.seed = seed
        self.reset()

    # --- lifecycle --------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> MeasurementT:
        """Back to the clamped, straight, unpressurised rest with virgin hysteresis."""
        if seed is not None:
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)  # (axis a's: the planar twin's stream)
        self._reset_physics()
        self.sensor = self._make_sensor()
        rest = self._reading()  # the chain and the sensor at the rest reading, nothing in flight
        self.chain.reset(rest, np.zeros(3))
        self.sensor.reset(self._biased(rest))
        self.saturated = False
        self.sample_index = 0
        self.command = self._no_command()
        self._measurement = self._measurement_type(0.0, self.sensor.x1, self.sensor.x2)
        return self._measurement

    def _make_sensor(self) -> _Sensor:
        """A fresh EM sensor of the parameters, drawing its noise from ``rng``."""
        raise NotImplementedError

    @staticmethod
    def _no_command() -> Any:
        raise NotImplementedError

    def _reset_physics(self) -> None:
        """The clamped, straight, unpressurised rest with virgin hysteresis."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home)
        if self.native:
            plugin.reset_state(self.model, self.data)  # virgin, at the keyframe's angles
            # lives in plugin_state
            self.hstate = plugin.state_view(self.model, self.data)
        elif self.element is not None:
            self.hstate = self.element.reset(self.data.qpos[self._sel])
        else:
            self.hstate = None
        mujoco.mj_forward(self.model, self.data)

    # --- stepping ---------------------------------------------------------------------------
    def _issue(self, accepted: np.ndarray, plant: np.ndarray) -> None:
        """Queue the regulated set points (in force at once without a transport delay)."""
        self.chain.accepted = accepted
        now = self.chain.issue(plant)
        if now is not None:
            self.data.ctrl[self._act_ids] = now

    def set_command(self, command: Any) -> None:
        """Issue the command (bar) to the regulators; saturates like the hardware."""
        raise NotImplementedError

    def step(self, command: Any) -> MeasurementT:
        """Hold the command (bar) for one sensor period, then sample the sensor."""
        last_good = self.get_state()
        self.set_command(command)
        x1, x2 = self.sensor.sample(self._period(last_good))
        self._measurement = self._measurement_type(self.sample_index * self.period, x1, x2)
        return self._measurement

    def physics_step(self) -> None:
        """One physics step: the element's advance and compute, then mujoco.mj_step (natively,
        the plugin does both inside mj_step). A raw step, outside the signal chain's schedule
        (no transport delay, lag switching or sensor reading): ``step`` is the lab's period."""
        if self.element is not None and not self.native:
            self.data.qfrc_applied[self._sel] = self.element.passive(
                cast(np.ndarray, self.hstate), self.data.qpos[self._sel], self.data.qvel[self._sel]
            )
        mujoco.mj_step(self.model, self.data)

    def _period(self, last_good: dict[str, Any]) -> Any:
        """Run one sensor period of the chain's schedule with the command issued; the reading
        (delayed by the sensor's latency) for its sample."""
        chain = self.chain
        asymmetric = chain.config.asymmetric
        m, d, ids = self.model, self.data, self._act_ids
        # A period is at most three chunks of constant set points (srm.twin.chain.Chain.plan).
        for chunk in chain.plan(self.substeps):
            if chunk.setpoints is not None:
                d.ctrl[ids] = chunk.setpoints
            if asymmetric:
                m.actuator_dynprm[ids, 0] = chain.lag_taus(d.ctrl[ids], d.act[self._act_adr])
            if self.native:
                mujoco.mj_step(m, d, nstep=chunk.steps)
            else:
                for _ in range(chunk.steps):
                    self.physics_step()
            if chunk.sample is not None:
                chain.record(chunk.sample, self._reading())
        if chunk.sample is None:
            # A latency reads the tip mid-period: bring the kinematics (site frames, what a
            # recording draws) to the sample instant, as a reading at its end does.
            mujoco.mj_kinematics(m, d)
        self._check(last_good)
        self.sample_index += 1
        return self._biased(chain.reading())

    def _check(self, last_good: dict[str, Any]) -> None:
        warnings = check_warnings(self.data)
        # A sum is finite only if every term is (NaN and Inf propagate): one cheap check.
        total = self.data.qpos.sum() + self.data.qvel.sum()
        if self.hstate is not None:
            total += self.hstate.sum()
        finite = math.isfinite(total)
        if warnings or not finite:
            what = ", ".join(warnings) if warnings else "non-finite state"
            # MuJoCo resets the data on a bad qacc/qvel, so data.time no longer says when: the
            # divergence happened within this sample period.
            t0 = last_good["time"]
            t = t0 + self.period
            self.set_state(last_good)
            raise SimulationDiverged(
                f"twin diverged between t = {t0:.4f} and {t:.4f} s ({what}); restored the last "
                "good state. Reduce simulation.timestep or check the parameters.",
                time=t,
                last_good_state=last_good,
            )

    def _biased(self, angle: Any) -> Any:
        """The measured angle(s): the tip angle plus the sensor's constant bias
        (sensor.angle_bias; on each axis of the 2-DoF twin)."""
        bias = self.chain.config.angle_bias
        return angle + bias if bias != 0.0 else angle

    def _reading(self) -> Any:
        """The tip angle(s) the EM sensor reads now (the readout's, kinematics refreshed)."""
        raise NotImplementedError

    # --- what a lab sees, what only a twin knows ----------------------------------------------
    def observe(self) -> MeasurementT:
        return self._measurement

    def truth(self) -> TruthT:
        d = self.data
        r = self.readout
        x1, x2 = self._joint_state()
        return self._truth_type(
            t=self.sample_index * self.period,
            x1=x1,
            x2=x2,
            z_true=r.z_true(d.qpos, self.hstate),
            tau=r.tau(d.act),
            qpos=d.qpos[self.dofs].copy(),
            cc_residual=self.reduction.cc_residual(d.qpos),
            pressures=r.pressures(d.act),
            command_pressures=d.ctrl[self._act_ids].copy(),
            saturated=self.saturated,
        )

    def _joint_state(self) -> tuple[Any, Any]:
        """The true tip angle(s) and rate(s), the joint sums (the readout's)."""
        raise NotImplementedError

    def hysteresis_restoring(self) -> np.ndarray:
        """The element's restoring moment per joint (N m) at the current joint angles."""
        return self.readout.restoring(self.data.qpos, self.hstate)

    # --- save / restore ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything the continuation depends on: physics, hysteresis, sensor, noise stream, and
        the signal chain (commands in flight, pending readings, the dead band's memory)."""
        physics = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, physics, _STATE_SPEC)
        return {
            "time": float(self.data.time),
            "physics": physics,
            # Natively the element's state is part of the physics state (mjSTATE_PLUGIN).
            "hysteresis": None if self.hstate is None or self.native else self.hstate.copy(),
            "sensor": self.sensor.get_state(),
            "rng": self.rng.bit_generator.state,
            "saturated": self.saturated,
            "command": self.command,
            "sample_index": self.sample_index,
            "measurement": self._measurement,
            # commands in flight, readings waiting for their sample, the dead band's memory
            "chain": self.chain.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        mujoco.mj_setState(self.model, self.data, state["physics"], _STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        if self.hstate is not None and not self.native:
            self.hstate[...] = state["hysteresis"]
        self.sensor.set_state(state["sensor"])
        self.rng.bit_generator.state = state["rng"]
        self.saturated = state["saturated"]
        self.command = state["command"]
        self.sample_index = state["sample_index"]
        self._measurement = state["measurement"]
        if "chain" in state:
            self.chain.set_state(state["chain"])
        for w in self.data.warning:
            w.number = 0


class Twin(_TwinBase[Measurement, Truth]):
    """A seeded twin of the SRM. Same parameters and seed -> the same trajectory, bit for bit."""

    _dof = 1
    _readout_type = Readout
    _measurement_type = Measurement
    _truth_type = Truth
    readout: Readout
    reduction: Reduction
    gamma: float  # N m/bar
    sensor: EMSensor
    command: float

    def _make_sensor(self) -> EMSensor:
        s = self.params.sensor
        return EMSensor(rate=s.rate, noise=s.angle_noise, cutoff=s.velocity_cutoff, rng=self.rng)

    @staticmethod
    def _no_command() -> float:
        return 0.0

    # --- stepping ---------------------------------------------------------------------------
    def set_command(self, command: float) -> None:
        """Issue a signed command A (bar) to the regulators; saturates like the hardware.

        The set points pass the regulator's quantisation and dead band and the ballooning
        nonlinearity (``srm.twin.chain``); without a transport delay they are in force at once,
        else ``step`` applies them when they reach the chambers."""
        accepted, plant, self.saturated = self.chain.config.regulate(command, self.chain.accepted)
        self._issue(accepted, plant)
        self.command = float(command)

    def _reading(self) -> float:
        # mj_step leaves the kinematics at the step's start; refresh them so the sensor reads the
        # tip frame at the sample instant (the MJCF's framexaxis sensor reads the same frame).
        mujoco.mj_kinematics(self.model, self.data)
        return cast(float, self.readout.tip_angle(self.data.site_xmat))

    def _joint_state(self) -> tuple[float, float]:
        r, d = self.readout, self.data
        return cast(float, r.joint_tip_angle(d.qpos)), cast(float, r.tip_rate(d.qvel))


class Twin2D(_TwinBase[Measurement2D, Truth2D]):
    """A seeded twin bending in any plane (the dof = 2 model): ``Twin`` about two axes.

    The command is (A_a, A_b) (bar), the pressure commands about the hinge axes a = -y (the
    planar axis, in the plane of gravity) and b = -z: the chamber groups are set to the least
    pressures whose moment is gamma (A_a, A_b) (``srm.twin.chain.command_to_pressures_2d``), and
    from there each group's set point passes the planar twin's lab chain (saturation,
    quantisation, dead band, ballooning, transport delay, asymmetric fill/exhaust lag). With
    A_b = 0 these are the planar twin's set points exactly.

    The EM sensor reads (theta_a, theta_b) from the tip frame (``tip_angles_from_frame``) with the
    planar sensor's latency, bias, noise and filtered derivative on each axis; the noise streams
    are independent and derived from the seed: axis a draws from ``default_rng(seed)`` (the planar
    twin's stream: with A_b = 0 the a channel sees the planar twin's very draws), axis b from the
    seed's first spawned child (``SeedSequence(seed, spawn_key=(0,))``).

    ``approximate_2d``: take the lab's planar Bouc-Wen (n != 2, asymmetry b2..b6) as the isotropic
    2-D element with n = 2 and no asymmetry (``srm.twin.mjcf.joint_params_2d``, which otherwise
    refuses it; the lab's default parameters need it). ``xml``: MJCF text of a dof = 2 twin
    (``build_xml(params, dof=2)``).
    """

    _dof = 2
    _readout_type = Readout2D
    _measurement_type = Measurement2D
    _truth_type = Truth2D
    readout: Readout2D
    reduction: Reduction2D
    gamma: np.ndarray  # N m/bar per axis, (2,)
    sensor: EMSensor2D
    command: np.ndarray

    def __init__(
        self,
        params: SRMParams | None = None,
        seed: int = 0,
        *,
        approximate_2d: bool = False,
        xml: str | None = None,
        native: bool | None = None,
    ) -> None:
        self.approximate_2d = approximate_2d
        super().__init__(params, seed, xml=xml, native=native)

    def _make_sensor(self) -> EMSensor2D:
        self.rng_b = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(0,)))
        s = self.params.sensor
        return EMSensor2D(
            rate=s.rate, noise=s.angle_noise, cutoff=s.velocity_cutoff, rngs=(self.rng, self.rng_b)
        )

    @staticmethod
    def _no_command() -> np.ndarray:
        return np.zeros(2)

    # --- stepping ---------------------------------------------------------------------------
    def set_command(self, command: np.ndarray | tuple[float, float]) -> None:
        """Issue the command (A_a, A_b) (bar) to the regulators; a group beyond their range
        saturates like the hardware. ValueError or TypeError for anything but two finite reals."""
        a = command_vector(command)
        accepted, plant, self.saturated = self.chain.config.regulate_2d(
            a, self.chain.accepted, self.readout.projections
        )
        self._issue(accepted, plant)
        self.command = a

    def _reading(self) -> np.ndarray:
        mujoco.mj_kinematics(self.model, self.data)  # the tip frame at the sample instant
        return self.readout.tip_angles(self.data.site_xmat)

    def _joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        r, d = self.readout, self.data
        return r.joint_tip_angles(d.qpos), r.tip_rates(d.qvel)

    # --- save / restore ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """``Twin.get_state``, with the b axis' noise stream and a copy of the command."""
        state = super().get_state()
        state["command"] = self.command.copy()
        state["rng_b"] = self.rng_b.bit_generator.state
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self.command = np.array(state["command"], dtype=float)
        self.rng_b.bit_generator.state = state["rng_b"]
