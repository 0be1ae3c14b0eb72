"""The constant-curvature (CC) reduction layer: multi-link state -> the paper's 1-DoF model (eq. 1).

Under Assumption 1 every hinge carries the same angle, q = J x1 with J = dq/dx1 = 1/N (the tip
angle of the planar chain is the sum of its hinge angles). The true 1-DoF quantities are the
multi-link ones projected onto this mode: M(x1) = J^T M(q) J, C(x1, x2) x2 = J^T c(q, J x2),
R(x1) = G(x1) + K(x1) = J^T (g(q) + k(q)), D = J^T d J, z = J^T (hysteretic restoring moments).
They are the ground truth that identification is measured against; control never sees them.
"""

from __future__ import annotations

import mujoco
import numpy as np


class Reduction:
    """Projections of a compiled twin model onto the CC mode (its own MjData; thread-unsafe)."""

    def __init__(self, model: mujoco.MjModel, dofs: np.ndarray) -> None:
        self.model = model
        self.dofs = np.asarray(dofs, dtype=int)
        self.n = len(self.dofs)
        self.J = np.full(self.n, 1.0 / self.n)
        self._data = mujoco.MjData(model)
        self._M = np.zeros((model.nv, model.nv))

    # --- state -> (x1, x2, residual) ------------------------------------------------------
    def tip_angle(self, qpos: np.ndarray) -> float:
        """x1: the tip angle of the planar chain (rad), the sum of the hinge angles."""
        return float(np.sum(qpos[..., self.dofs], axis=-1))

    def tip_rate(self, qvel: np.ndarray) -> float:
        return float(np.sum(qvel[..., self.dofs], axis=-1))

    def cc_residual(self, qpos: np.ndarray) -> float:
        """Distance of the shape from constant curvature: N x RMS(q_i - mean q) (rad)."""
        q = qpos[self.dofs]
        return float(self.n * np.sqrt(np.mean((q - q.mean()) ** 2)))

    # --- true 1-DoF model -------------------------------------------------------------------
    def _at(self, x1: float, x2: float = 0.0) -> mujoco.MjData:
        d = self._data
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qpos[self.dofs] = self.J * x1
        d.qvel[self.dofs] = self.J * x2
        d.act[:] = 0.0
        d.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, d)
        return d

    def M(self, x1: np.ndarray | float) -> np.ndarray:
        """True M(x1) = J^T M(J x1) J (kg m^2)."""
        out = []
        for x in np.atleast_1d(np.asarray(x1, dtype=float)):
            d = self._at(float(x))
            mujoco.mj_fullM(self.model, d, self._M)
            sub = self._M[np.ix_(self.dofs, self.dofs)]
            out.append(self.J @ sub @ self.J)
        return np.asarray(out).reshape(np.shape(x1))

    def C(self, x1: np.ndarray | float, x2: np.ndarray | float) -> np.ndarray:
        """True C(x1, x2) (N m s/rad), with C x2 = J^T c(J x1, J x2) the centrifugal moment."""
        # c is quadratic in the velocity: c(q, J x2) = x2^2 c(q, J), so C = x2 J^T c(J x1, J).
        x1b, x2b = np.broadcast_arrays(np.asarray(x1, float), np.asarray(x2, float))
        out = []
        for a, b in zip(x1b.ravel(), x2b.ravel(), strict=True):
            bias_v = self._at(float(a), 1.0).qfrc_bias[self.dofs].copy()
            bias_0 = self._at(float(a)).qfrc_bias[self.dofs]
            out.append(b * (self.J @ (bias_v - bias_0)))
        return np.asarray(out).reshape(x1b.shape)

    def G(self, x1: np.ndarray | float) -> np.ndarray:
        """True gravitational moment G(x1) = J^T g(J x1) (N m)."""
        return self._project(x1, lambda d: d.qfrc_bias[self.dofs])

    def K(self, x1: np.ndarray | float) -> np.ndarray:
        """True elastic moment K(x1) = J^T k(J x1) (N m), from the joints' polynomial springs."""
        return self._project(x1, lambda d: -d.qfrc_spring[self.dofs])

    def R(self, x1: np.ndarray | float) -> np.ndarray:
        """True restorative moment R(x1) = G(x1) + K(x1) (paper eq. 2's target)."""
        return self.G(x1) + self.K(x1)

    def _project(self, x1, force) -> np.ndarray:
        vals = [self.J @ force(self._at(float(x))) for x in np.atleast_1d(np.asarray(x1, float))]
        return np.asarray(vals).reshape(np.shape(x1))

    @property
    def D(self) -> float:
        """True D = J^T d J (N m s/rad), d the joint damping plus the integrator's h k."""
        m = self.model
        d = m.dof_damping[self.dofs].copy()
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE:
            # Backward Euler in the stiffness adds h k of damping (see twin.mjcf.joint_damping).
            jnt = m.dof_jntid[self.dofs]
            d += m.opt.timestep * np.asarray(m.jnt_stiffness[jnt]).reshape(len(jnt), -1)[:, 0]
        return float(self.J @ (d * self.J))

    def hysteresis_moment(self, restoring: np.ndarray) -> float:
        """z_true = J^T (per-joint hysteretic restoring moments) (N m), the z of eq. 1b."""
        return float(self.J @ restoring)

    def actuation_moment(self, qfrc_actuator: np.ndarray) -> float:
        """tau = J^T (actuator joint torques) (N m)."""
        return float(self.J @ qfrc_actuator[self.dofs])
