"""dm_control integration: the twin as a ``mujoco.Physics``, a tip-tracking ``Task``, ``load``.

``Physics`` is built from the twin's MJCF (``srm.twin.mjcf.build_xml``) and runs the plugin-style
hysteretic element in the loop: every physics step is the element's ``advance`` and ``compute``,
then ``mujoco.mj_step``, exactly as ``Twin.physics_step`` does, so the two give the same
trajectory bit for bit. The element's memory is part of ``Physics.get_state()``.

``TipTracking`` is the paper's control task (section IV): the tip angle x1 tracks a time-varying
reference r1. The agent sees what the lab sees - the EM sensor's x1, x2 (25 Hz, noisy) and the
reference (r1, r2) - and acts with the signed pressure command A (bar) of eq. 3-4, held for one
sensor period. ``load(seed=...)`` returns the ``dm_control.rl.control.Environment``.

    env = load(seed=0)
    ts = env.reset()
    ts = env.step([0.5])  # A = 0.5 bar for 1/25 s
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control as rl_control
from dm_control.suite import base
from dm_control.utils import rewards
from dm_env import specs
from srm.twin import hysteresis, names, plugin
from srm.twin.mjcf import bend_dofs, build_xml
from srm.twin.params import SRMParams, load_params
from srm.twin.pneumatics import GROUP_PROJECTIONS, command_to_pressures
from srm.twin.reduction import Reduction
from srm.twin.sensors import EMSensor, tip_angle_from_axis

DEFAULT_TIME_LIMIT = 30.0  # s, one episode
REFERENCE_KINDS = ("steps", "sine")


# --- Physics ---------------------------------------------------------------------------------
class Physics(dm_mujoco.Physics):
    """The twin's MuJoCo physics with named accessors and the hysteretic element in the loop."""

    legacy_step = True  # set by rl_control.Environment; the stepping below does not depend on it

    @classmethod
    def from_params(cls, params: SRMParams | None = None) -> Physics:
        """Build from the twin's MJCF (``srm.twin.mjcf.build_xml``); params None -> models/srm.toml.

        The environment steps the readable Python element (the plugin declaration is stripped
        from the XML and read back from the model); a model that carries the native plugin
        (``from_xml_path("models/srm.xml")`` with it loaded) runs it inside mj_step instead.
        """
        xml = build_xml(params if params is not None else load_params())
        return cls.from_xml_string(plugin.strip_plugin_xml(xml))

    # dm_control creates copies and unpickled instances through _reload_from_data, never
    # through __init__: everything derived from the model is set up here.
    def _reload_from_data(self, data: Any) -> None:
        model = data.model.ptr
        declaration = plugin.read_declaration(model)
        self._element = None  # the Python element this Physics steps (None: none, or native)
        self._native_reader = None  # reads the native plugin's state for z and the accessors
        if declaration is not None and plugin.has_native_instance(model):
            self._native_reader, dofs = hysteresis.from_declaration(declaration, model)
        elif declaration is not None:
            self._element, dofs = hysteresis.from_declaration(declaration, model)
        else:
            dofs = bend_dofs(model)
        self._dofs = np.asarray(dofs, dtype=int)
        n = len(self._dofs)
        contiguous = np.array_equal(self._dofs, np.arange(self._dofs[0], self._dofs[0] + n))
        self._sel = slice(int(self._dofs[0]), int(self._dofs[0]) + n) if contiguous else self._dofs
        self._reduction = Reduction(model, self._dofs)
        self._xaxis = int(model.sensor(names.TIP_XAXIS_SENSOR).adr[0])
        self._act_ids = np.array([model.actuator(names.group_actuator(g)).id for g in range(3)])
        self._act_adr = model.actuator_actadr[self._act_ids]
        self._pressure_max = float(model.actuator_ctrlrange[self._act_ids[0], 1])  # bar
        self._gamma = float(model.actuator_gainprm[self._act_ids[0], 0])  # N m/bar
        self._home = int(model.key("home").id)
        self._hstate: np.ndarray | None = None
        self._command = 0.0
        self._saturated = False
        super()._reload_from_data(data)  # calls after_reset, which sets the element's state

    # --- lifecycle ----------------------------------------------------------------------------
    def reset(self, keyframe_id: int | None = None) -> None:
        """Back to a keyframe (default ``home``: straight, unpressurised) with virgin hysteresis."""
        super().reset(self._home if keyframe_id is None else keyframe_id)
        self._reset_element()
        self._command = 0.0
        self._saturated = False

    def after_reset(self) -> None:
        """After a reset (and any pose set inside ``reset_context``): virgin hysteresis there."""
        super().after_reset()
        self._reset_element()

    def _reset_element(self) -> None:
        if self._element is None:
            return
        fresh = self._element.reset(self.data.ptr.qpos[self._sel])
        if self._hstate is None or self._hstate.shape != fresh.shape:
            self._hstate = fresh
        else:
            self._hstate[...] = fresh  # in place: views handed out by get_state stay valid

    def copy(self, share_model: bool = False) -> Physics:
        """A copy that continues exactly like this one (hysteresis memory and command included)."""
        new = super().copy(share_model=share_model)
        if self._hstate is not None:
            new._hstate[...] = self._hstate
        new._command, new._saturated = self._command, self._saturated
        return new

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the hysteresis memory and command too (dm_control pickles the MjData only)."""
        return {
            "data": self.data,
            "hysteresis": self.hysteresis_state(),
            "command": self._command,
            "saturated": self._saturated,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state["data"])
        if self._hstate is not None:
            self._hstate[...] = state["hysteresis"]
        self._command, self._saturated = state["command"], state["saturated"]

    def _physics_state_items(self) -> list[np.ndarray]:
        """qpos, qvel, act (as dm_control) plus the element's state: get/set_state restore it."""
        items = list(super()._physics_state_items())
        if self._hstate is not None:
            items.append(self._hstate.reshape(-1))  # a view, so set_state writes through
        return items

    # --- stepping -----------------------------------------------------------------------------
    def set_command(self, command: float) -> None:
        """Regulator set points for a signed command A (bar), eq. 3-4; saturates like hardware."""
        pressures, self._saturated = command_to_pressures(command, pressure_max=self._pressure_max)
        self.data.ptr.ctrl[self._act_ids] = pressures
        self._command = float(command)

    def step(self, nstep: int = 1) -> None:
        """nstep physics steps, each the element's advance and compute, then mujoco.mj_step.

        The same order as ``Twin.physics_step`` (same trajectory, bit for bit). Afterwards
        ``mj_step1`` brings positions, velocities and sensors up to date (it changes no state), so
        the accessors read the current state. MuJoCo warnings raise ``PhysicsError``.
        """
        m, d = self.model.ptr, self.data.ptr
        element, hstate, sel = self._element, self._hstate, self._sel
        with self.check_invalid_state():
            for _ in range(nstep):
                if element is not None:
                    d.qfrc_applied[sel] = element.passive(hstate, d.qpos[sel], d.qvel[sel])
                mujoco.mj_step(m, d)
            mujoco.mj_step1(m, d)
        if hstate is not None and not np.all(np.isfinite(hstate)):
            raise rl_control.PhysicsError(
                f"hysteresis element state became non-finite near t = {d.time:.4f} s"
            )

    # --- named accessors ----------------------------------------------------------------------
    def tip_angle(self) -> float:
        """x1 (rad): the tip site's bending angle from the ``tip_xaxis`` sensor (noise-free)."""
        a = self._xaxis
        return tip_angle_from_axis(self.data.ptr.sensordata[a : a + 3])

    def tip_rate(self) -> float:
        """x2 (rad/s): the true tip rate, the sum of the hinge rates."""
        return self._reduction.tip_rate(self.data.ptr.qvel)

    def joint_angles(self) -> np.ndarray:
        """Bending hinge angles (rad), (N,), clamp to tip."""
        return self.data.ptr.qpos[self._dofs].copy()

    def chamber_pressures(self) -> np.ndarray:
        """The three group pressures (bar) after the regulator lag: the actuator activations."""
        return self.data.ptr.act[self._act_adr].copy()

    def pressure_setpoints(self) -> np.ndarray:
        """The three regulator set points (bar): the actuator controls."""
        return self.data.ptr.ctrl[self._act_ids].copy()

    def actuation_moment(self) -> float:
        """tau = gamma A (N m) of the current (lagged) pressures, eq. 1b's input."""
        return self._gamma * float(GROUP_PROJECTIONS @ self.chamber_pressures())

    def hysteresis_moment(self) -> float:
        """z (N m): the hysteretic moment of eq. 1b, J^T (per-joint restoring moments)."""
        if self._native_reader is not None:  # the plugin's state is at the current angles
            state = plugin.state_view(self.model.ptr, self.data.ptr)
            return self._reduction.hysteresis_moment(self._native_reader.restoring_moment(state))
        if self._element is None:
            return 0.0
        # At the current angles: advance a copy of the state (as Twin.hysteresis_restoring).
        state = self._hstate.copy()
        self._element.advance(state, self.data.ptr.qpos[self._sel])
        return self._reduction.hysteresis_moment(self._element.restoring_moment(state))

    def hysteresis_state(self) -> np.ndarray | None:
        """A copy of the element's state, (N, nstate), or None without an element."""
        if self._native_reader is not None:
            return plugin.state_view(self.model.ptr, self.data.ptr).copy()
        return None if self._hstate is None else self._hstate.copy()

    def cc_residual(self) -> float:
        """How far the shape is from constant curvature (rad of tip angle)."""
        return self._reduction.cc_residual(self.data.ptr.qpos)

    @property
    def command(self) -> float:
        """The last signed pressure command A (bar)."""
        return self._command

    @property
    def saturated(self) -> bool:
        """Whether the last command exceeded the regulators' range."""
        return self._saturated

    @property
    def pneumatic_gain(self) -> float:
        """gamma (N m/bar), read from the actuators' gain."""
        return self._gamma

    @property
    def reduction(self) -> Reduction:
        """The true 1-DoF (CC) model: ground truth for evaluation, never for control."""
        return self._reduction


# --- reference --------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReferenceConfig:
    """Random reference r1(t) for the tip angle, shaped like the paper's signals (eq. 3-4)."""

    kind: str = "steps"  # "steps" (piecewise constant) or "sine"
    amplitude: float = 0.8  # rad; |r1| bound, inside the twin's reach (about +0.94/-1.07 rad)
    dwell: float = 3.0  # s; steps: minimum hold of a level (eq. 3)
    switch_probability: float = 0.05  # -; steps: chance per sample of a new level after the dwell
    frequency_range: tuple[float, float] = (0.1, 0.167)  # Hz; sine: omega's range (eq. 4)

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ValueError(
                f"reference.kind: expected one of {REFERENCE_KINDS}, got {self.kind!r}"
            )
        if not 0.0 < self.amplitude <= math.pi:
            raise ValueError(f"reference.amplitude: expected (0, pi] rad, got {self.amplitude}")
        if not 0.0 <= self.dwell < math.inf:
            raise ValueError(f"reference.dwell: expected [0, inf) s, got {self.dwell}")
        if not 0.0 < self.switch_probability <= 1.0:
            raise ValueError(
                f"reference.switch_probability: expected (0, 1], got {self.switch_probability}"
            )
        lo, hi = self.frequency_range
        if not 0.0 < lo <= hi < math.inf:
            raise ValueError(
                "reference.frequency_range: expected 0 < low <= high (Hz), got "
                f"{self.frequency_range}"
            )


class Reference:
    """A causal, seeded reference generator: (r1, r2) = (angle rad, rate rad/s) per sample."""

    def __init__(self, config: ReferenceConfig, *, period: float, rng: np.random.Generator):
        self.config = config
        self.period = period  # s
        self.rng = rng
        self._dwell_samples = round(config.dwell / period)
        f_max = config.frequency_range[1]
        if config.kind == "sine" and not 2.0 * f_max * period < 1.0:
            raise ValueError(
                f"reference.frequency_range: expected high < {0.5 / period:g} Hz (half the sample "
                f"rate), got {f_max}"
            )
        self.reset()

    def _draw_level(self) -> float:
        return float(self.rng.uniform(-self.config.amplitude, self.config.amplitude))

    def _draw_frequency(self) -> float:
        return float(self.rng.uniform(*self.config.frequency_range))

    def reset(self) -> tuple[float, float]:
        """The reference at t = 0."""
        self._level = self._draw_level()
        self._held = 0  # samples since the last new level
        self._phase = 0.0  # rad, sine phase
        self._frequency = self._draw_frequency() if self.config.kind == "sine" else 0.0
        return self.value()

    def value(self) -> tuple[float, float]:
        if self.config.kind == "steps":
            return self._level, 0.0
        w = 2.0 * math.pi * self._frequency
        return self._level * math.sin(self._phase), self._level * w * math.cos(self._phase)

    def advance(self) -> tuple[float, float]:
        """The reference one sample period later.

        Steps (eq. 3): after the dwell, a new uniform level with the switch probability per sample.
        Sine (eq. 4): r1 = a sin(phase); a and omega are redrawn each half period, at r1 = 0, so r1
        stays continuous.
        """
        if self.config.kind == "steps":
            self._held += 1
            if (
                self._held >= self._dwell_samples
                and self.rng.random() < self.config.switch_probability
            ):
                self._level = self._draw_level()
                self._held = 0
            return self.value()
        phase = self._phase + 2.0 * math.pi * self._frequency * self.period
        half = math.floor(self._phase / math.pi)
        if math.floor(phase / math.pi) > half:  # a half period completed within this sample
            boundary = (half + 1) * math.pi
            rest = (phase - boundary) / (2.0 * math.pi * self._frequency)  # s past the boundary
            self._level = self._draw_level()
            self._frequency = self._draw_frequency()
            phase = boundary + 2.0 * math.pi * self._frequency * rest
        self._phase = math.fmod(phase, 2.0 * math.pi)
        return self.value()


# --- task -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackingConfig:
    """The tracking task: its reference and the shape of the reward (dm_control tolerance)."""

    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    bound: float = 0.02  # rad; |x1 - r1| up to which the reward is 1
    margin: float = (
        0.25  # rad; beyond the bound the reward falls (gaussian) to 0.1 at this distance
    )

    def __post_init__(self) -> None:
        if not 0.0 <= self.bound < math.inf:
            raise ValueError(f"tracking.bound: expected [0, inf) rad, got {self.bound}")
        if not 0.0 < self.margin < math.inf:
            raise ValueError(f"tracking.margin: expected (0, inf) rad, got {self.margin}")


class TipTracking(base.Task):
    """Tip-angle tracking (paper section IV): observe sensor x1, x2 and reference; act with A (bar).

    Observations: ``measurement`` = [x1 (rad), x2 (rad/s)] from the EM sensor (noise included),
    ``reference`` = [r1 (rad), r2 (rad/s)]. Action: [A] (bar), clipped to the command limit.
    Reward: ``rewards.tolerance`` of the true tip angle's error x1 - r1, in [0, 1] (the reward is
    the simulator's judgement, as in dm_control's tasks; the agent never sees the true x1).
    All randomness (sensor noise, reference) comes from the task's ``random``.
    """

    def __init__(
        self,
        params: SRMParams,
        *,
        config: TrackingConfig | None = None,
        random: int | np.random.RandomState | None = None,
    ) -> None:
        super().__init__(random=random)
        self.params = params
        self.config = config if config is not None else TrackingConfig()
        self.period = 1.0 / params.sensor.rate  # s
        self.command_limit = params.pneumatics.command_limit  # bar
        self.sensor: EMSensor | None = None
        self.reference: Reference | None = None
        self._r = (0.0, 0.0)

    def initialize_episode(self, physics: Physics) -> None:
        """Start at rest (straight, unpressurised, virgin hysteresis) with a fresh reference."""
        # base.Task.initialize_episode only calls after_step (reward colours); ours samples.
        seed = int(self.random.randint(0, 2**63 - 1, dtype=np.int64))
        sensor_rng, reference_rng = np.random.default_rng(seed).spawn(2)
        s = self.params.sensor
        self.sensor = EMSensor(
            rate=s.rate, noise=s.angle_noise, cutoff=s.velocity_cutoff, rng=sensor_rng
        )
        self.sensor.reset(physics.tip_angle())
        self.reference = Reference(self.config.reference, period=self.period, rng=reference_rng)
        self._r = self.reference.value()

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        lim = self.command_limit
        return specs.BoundedArray(
            shape=(1,), dtype=np.float64, minimum=-lim, maximum=lim, name="command"
        )

    def observation_spec(self, physics: Physics) -> collections.OrderedDict[str, specs.Array]:
        return collections.OrderedDict(
            measurement=specs.Array((2,), np.float64, name="measurement"),
            reference=specs.Array((2,), np.float64, name="reference"),
        )

    def before_step(self, action: Any, physics: Physics) -> None:
        """Hold the signed command A (bar), clipped to the spec; NaN or Inf is an error."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape not in ((1,), ()):
            raise ValueError(f"action: expected shape (1,), got {a.shape}")
        command = float(np.clip(a.reshape(-1)[0], -self.command_limit, self.command_limit))
        physics.set_command(command)  # raises ValueError for a non-finite command

    def after_step(self, physics: Physics) -> None:
        """Sample the sensor at the end of the control period and advance the reference."""
        self.sensor.sample(physics.tip_angle())
        self._r = self.reference.advance()

    def get_observation(self, physics: Physics) -> collections.OrderedDict[str, np.ndarray]:
        x1, x2 = self.sensor.get_state()
        return collections.OrderedDict(
            measurement=np.array([x1, x2], dtype=np.float64),
            reference=np.array(self._r, dtype=np.float64),
        )

    def get_reward(self, physics: Physics) -> float:
        b = self.config.bound
        error = physics.tip_angle() - self._r[0]
        return float(rewards.tolerance(error, bounds=(-b, b), margin=self.config.margin))


def load(
    seed: int = 0,
    *,
    params: SRMParams | None = None,
    time_limit: float = DEFAULT_TIME_LIMIT,
    config: TrackingConfig | None = None,
    flat_observation: bool = False,
) -> rl_control.Environment:
    """The tip-tracking Environment: control timestep = one sensor period (params.substeps)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**32:
        raise ValueError(f"seed: expected an integer in [0, 2**32), got {seed!r}")
    if not time_limit > 0.0:
        raise ValueError(f"time_limit: expected > 0 s (inf allowed), got {time_limit}")
    params = params if params is not None else load_params()
    physics = Physics.from_params(params)
    task = TipTracking(params, config=config, random=int(seed))
    return rl_control.Environment(
        physics,
        task,
        time_limit=time_limit,
        n_sub_steps=params.substeps,
        flat_observation=flat_observation,
    )
