"""dm_control integration: the twin as a ``dm_control.mujoco.Physics`` with named accessors.

``Physics`` is built from the twin's MJCF (``srm.twin.mjcf.build_xml``) and runs the plugin-style
hysteretic element in the loop: every physics step is the element's ``advance`` and ``compute``,
then ``mujoco.mj_step``, exactly as ``Twin.physics_step`` does, so the two give the same
trajectory bit for bit; x1, x2, z and tau are read through the same ``Readout``. The element's
memory is part of ``Physics.get_state()``. The tip-tracking task on it is ``srm.learn.env``.
"""

from __future__ import annotations

from typing import Any, cast

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control as rl_control
from srm.twin import plugin
from srm.twin.mjcf import build_xml
from srm.twin.params import SRMParams, load_params
from srm.twin.pneumatics import command_to_pressures
from srm.twin.reduction import Readout, Reduction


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
        native = plugin.has_native_instance(model)
        self._readout = Readout.from_declaration(
            model, plugin.read_declaration(model), advanced=native
        )
        # The Python element this Physics steps (None: no element, or the plugin steps it).
        self._element = None if native else self._readout.element
        self._native = native and self._readout.element is not None
        self._dofs = self._readout.dofs
        self._sel = self._readout.sel
        self._act_ids = self._readout.act_ids
        self._act_adr = self._readout.act_adr
        self._pressure_max = float(model.actuator_ctrlrange[self._act_ids[0], 1])  # bar
        self._home = self._readout.home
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
                    d.qfrc_applied[sel] = element.passive(
                        cast(np.ndarray, hstate), d.qpos[sel], d.qvel[sel]
                    )
                mujoco.mj_step(m, d)
            mujoco.mj_step1(m, d)
        if hstate is not None and not np.all(np.isfinite(hstate)):
            raise rl_control.PhysicsError(
                f"hysteresis element state became non-finite near t = {d.time:.4f} s"
            )

    # --- named accessors ----------------------------------------------------------------------
    def tip_angle(self) -> float:
        """x1 (rad): the tip frame's bending angle, as the EM sensor reads it (noise-free)."""
        return cast(float, self._readout.tip_angle(self.data.ptr.site_xmat))

    def tip_rate(self) -> float:
        """x2 (rad/s): the true tip rate, the sum of the hinge rates."""
        return cast(float, self._readout.tip_rate(self.data.ptr.qvel))

    def joint_angles(self) -> np.ndarray:
        """Bending hinge angles (rad), (N,), clamp to tip."""
        return self.data.ptr.qpos[self._dofs].copy()

    def chamber_pressures(self) -> np.ndarray:
        """The three group pressures (bar) after the regulator lag: the actuator activations."""
        return self._readout.pressures(self.data.ptr.act)

    def pressure_setpoints(self) -> np.ndarray:
        """The three regulator set points (bar): the actuator controls."""
        return self.data.ptr.ctrl[self._act_ids].copy()

    def actuation_moment(self) -> float:
        """tau = gamma A (N m) of the current (lagged) pressures, eq. 1b's input."""
        return cast(float, self._readout.tau(self.data.ptr.act))

    def hysteresis_moment(self) -> float:
        """z (N m): the hysteretic moment of eq. 1b, J^T (per-joint restoring moments)."""
        return cast(float, self._readout.z_true(self.data.ptr.qpos, self._element_state()))

    def hysteresis_state(self) -> np.ndarray | None:
        """A copy of the element's state, (N, nstate), or None without an element."""
        state = self._element_state()
        return None if state is None else state.copy()

    def _element_state(self) -> np.ndarray | None:
        if self._native:  # the plugin's state lives in plugin_state, at the current angles
            return plugin.state_view(self.model.ptr, self.data.ptr)
        return self._hstate

    def cc_residual(self) -> float:
        """How far the shape is from constant curvature (rad of tip angle)."""
        return self._readout.reduction.cc_residual(self.data.ptr.qpos)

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
        return self._readout.gamma

    @property
    def reduction(self) -> Reduction:
        """The true 1-DoF (CC) model: ground truth for evaluation, never for control."""
        return self._readout.reduction

    @property
    def readout(self) -> Readout:
        """The model's addresses and the shared accessors of x1, x2, z and tau."""
        return self._readout
