"""The constant-curvature (CC) reduction layer: multi-link state -> the paper's 1-DoF model (eq. 1).

Under Assumption 1 every hinge carries the same angle, q = J x1 with J = dq/dx1 = 1/N (the tip
angle of the planar chain is the sum of its hinge angles). The true 1-DoF quantities are the
multi-link ones projected onto this mode: M(x1) = J^T M(q) J, C(x1, x2) x2 = J^T c(q, J x2),
R(x1) = G(x1) + K(x1) = J^T (g(q) + k(q)), D = J^T d J, z = J^T (hysteretic restoring moments).
They are the ground truth that identification is measured against; control never sees them.

``Reduction2D`` is the same for the twin bending in any plane (dof = 2): x1 = (theta_a, theta_b),
the tip angles about the hinge axes a = -y and b = -z (the sums of each axis' hinge angles), J the
(2N, 2) matrix of 1/N entries, M, C, D 2x2 and G, K, R, z 2-vectors (C the Christoffel matrix of
the reduced M); ``srm.twin.sensors.tip_angles_from_frame`` is its sensor reading.

``Readout`` binds a compiled twin's addresses (hinge dofs, tip site, pressure actuators, gamma) and
is the one place the measured and true 1-DoF quantities are read: x1 from the tip frame's x axis,
the joint sums x1 and x2, z_true = J^T (restoring moments) and tau = gamma (projections @ lagged
pressures). ``Twin``, ``BatchTwin`` and the dm_control ``Physics`` all read through it, so that
their results agree bit for bit. ``Readout2D`` is the same for a dof = 2 model (``Twin2D`` reads
through it), the quantities as 2-vectors over ``Reduction2D``; what reads alike in one plane and
in two (the addresses, ``from_declaration``, the lagged pressures, the element's moments and
z_true) is their ``ReadoutBase``.
"""

from __future__ import annotations

from typing import Any, ClassVar, Self

import mujoco
import numpy as np
from srm.twin import hysteresis, names, plugin
from srm.twin.mjcf import bend_dof_pairs, bend_dofs, model_dof
from srm.twin.pneumatics import GROUP_PROJECTIONS
from srm.twin.sensors import tip_angle_from_axis, tip_angles_from_frame

# rad/s: the tip rate at which Reduction2D reads the centrifugal/Coriolis moment (exactly quadratic
# in the velocity, so scaled back by lam^2), where it dwarfs the gravity in qfrc_bias.
_PROBE_SPEED = 1e4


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


class Reduction2D:
    """Projections of a 2-DoF twin (``dof = 2``) onto its CC mode (its own MjData; thread-unsafe).

    ``pairs``: the (N, 2) dof addresses of the hinge pairs (``srm.twin.mjcf.bend_dof_pairs``;
    default: the model's), column 0 about a = -y (the planar axis), column 1 about b = -z.

    State: x1 = (theta_a, theta_b), the tip angles about the two axes (the sums of each axis' hinge
    angles), and x2 their rates; not (bending angle, plane), which is singular when straight.
    Under constant curvature every segment carries the same rotation, q_{i,a} = theta_a / N and
    q_{i,b} = theta_b / N: q = J x1 with J (2N, 2) of 1/N entries, its rows in the element's joint
    order a_1, b_1, a_2, b_2, ... (``self.dofs`` = ``pairs`` row by row). Then, as the planar
    ``Reduction`` (whose conventions these mirror):

        M(x1) = J^T M(J x1) J                    (2, 2)
        b(x1, x2) = J^T c(J x1, J x2)            (2,)  the centrifugal/Coriolis moment (``bias``)
        C(x1, x2) = J^T C_q(J x1, J x2) J        (2, 2)  with C(x1, x2) x2 = b(x1, x2)
        G(x1) = J^T g(J x1), K(x1) = J^T k(J x1), R = G + K     (2,)
        D = J^T d J                              (2, 2)  with the discrete integrator's h k
        z = J^T (restoring moments)              (2,)

    C: c(q, v) is a quadratic form in v, c_k = sum_ij Gamma_kij(q) v_i v_j with Gamma_kij the
    Christoffel symbols of the first kind, symmetric in (i, j). C_q(q, v)_kj = sum_i Gamma_kij v_i
    is the Christoffel (Coriolis) matrix, the one for which dM/dt - 2 C is skew-symmetric; it is
    also half the velocity Jacobian, C_q = (1/2) dc/dv (the symmetry in (i, j)). J being constant,
    the reduced system is the Lagrangian one of the reduced mass matrix M(x1), and C(x1, x2) above
    is its Christoffel matrix: C = (1/2) db/dx2, linear in x2, C(x1, u) v = C(x1, v) u, and
    dM/dt - 2 C skew. It is computed exactly (to rounding) by polarisation of qfrc_bias, column j
    being C e_j = Gamma(e_j, x2) = (b(u_+) - b(u_-)) / (4 lam^2 s), u_+- = lam (x2 +- s e_j),
    s = |x2|: c is exactly quadratic in the velocity, so it is read at the probe speed
    lam s = ``_PROBE_SPEED`` (1e4 rad/s), where it dwarfs the gravity that qfrc_bias also carries
    and that cancels in the difference; C and ``bias`` are then accurate to ~eps relative. (The
    planar ``Reduction.C`` reads c at 1 rad/s: it is accurate only to ~eps |G| |x2| absolute.)
    """

    def __init__(self, model: mujoco.MjModel, pairs: np.ndarray | None = None) -> None:
        pairs = bend_dof_pairs(model) if pairs is None else np.asarray(pairs, dtype=int)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or len(pairs) == 0:
            raise ValueError(f"pairs: shape {pairs.shape}, expected (N, 2) dof addresses")
        self.model = model
        self.pairs = pairs
        self.n = len(pairs)
        self.dofs = pairs.ravel()  # a_1, b_1, a_2, b_2, ...: the 2-D element's joint order
        jnt = model.dof_jntid[self.dofs]
        if np.any(model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError("pairs: every dof must be a hinge's")
        self._qadr = np.asarray(model.jnt_qposadr[jnt], dtype=int)
        self._qa, self._qb = self._qadr[0::2], self._qadr[1::2]
        self._va, self._vb = pairs[:, 0], pairs[:, 1]
        self.J = np.zeros((2 * self.n, 2))
        self.J[0::2, 0] = 1.0 / self.n
        self.J[1::2, 1] = 1.0 / self.n
        self._data = mujoco.MjData(model)
        self._M = np.zeros((model.nv, model.nv))

    # --- state -> (x1, x2, residual) ------------------------------------------------------
    def tip_angles(self, qpos: np.ndarray) -> np.ndarray:
        """x1 = (theta_a, theta_b) (rad): the sums of the hinge angles about a and about b,
        (nq,) -> (2,) or (..., nq) -> (..., 2)."""
        q = np.asarray(qpos)
        return np.stack([np.sum(q[..., self._qa], axis=-1), np.sum(q[..., self._qb], axis=-1)], -1)

    def tip_rates(self, qvel: np.ndarray) -> np.ndarray:
        """x2 = (dtheta_a/dt, dtheta_b/dt) (rad/s): the sums of the hinge rates about a and b."""
        v = np.asarray(qvel)
        return np.stack([np.sum(v[..., self._va], axis=-1), np.sum(v[..., self._vb], axis=-1)], -1)

    def cc_residual_axes(self, qpos: np.ndarray) -> np.ndarray:
        """The planar residual of each axis' chain, N x RMS(q_i - mean q) (rad), (2,)."""
        q = np.asarray(qpos)[self._qadr].reshape(self.n, 2)
        return self.n * np.sqrt(np.mean((q - q.mean(axis=0)) ** 2, axis=0))

    def cc_residual(self, qpos: np.ndarray) -> float:
        """Distance of the shape from constant curvature over both axes (rad): N x the RMS over
        the segments of |(q_ia, q_ib) - mean|, i.e. the hypot of ``cc_residual_axes``. Invariant
        under a rotation of every pair by one angle; with every b hinge at 0 it is the planar
        ``Reduction.cc_residual`` of the a hinges, bit for bit."""
        q = np.asarray(qpos)[self._qadr].reshape(self.n, 2)
        dev = q - q.mean(axis=0)
        return float(self.n * np.sqrt(np.mean(dev[:, 0] ** 2 + dev[:, 1] ** 2)))

    # --- true 2-DoF model -------------------------------------------------------------------
    def _at(self, x1: np.ndarray, x2: np.ndarray | None = None) -> mujoco.MjData:
        d = self._data
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qpos[self._qadr] = self.J @ x1
        if x2 is not None:
            d.qvel[self.dofs] = self.J @ x2
        d.act[:] = 0.0
        d.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, d)
        return d

    @staticmethod
    def _rows(x: np.ndarray | tuple[float, float], name: str = "x1") -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape[-1:] != (2,):
            raise ValueError(f"{name}: shape {a.shape}, expected (2,) or (..., 2)")
        return a

    def M(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """True M(x1) = J^T M(J x1) J (kg m^2), (2,) -> (2, 2) or (..., 2) -> (..., 2, 2)."""
        x = self._rows(x1)
        out = np.empty((*x.shape[:-1], 2, 2))
        flat = out.reshape(-1, 2, 2)
        for k, row in enumerate(x.reshape(-1, 2)):
            d = self._at(row)
            mujoco.mj_fullM(self.model, d, self._M)
            flat[k] = self.J.T @ self._M[np.ix_(self.dofs, self.dofs)] @ self.J
        return out

    def _bias(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        return self.J.T @ self._at(x1, x2).qfrc_bias[self.dofs]

    def bias(
        self, x1: np.ndarray | tuple[float, float], x2: np.ndarray | tuple[float, float]
    ) -> np.ndarray:
        """True b(x1, x2) = J^T c(J x1, J x2) (N m), the projected centrifugal and Coriolis
        moment (qfrc_bias at the velocity less at rest), (2,) or (..., 2) broadcast."""
        x1b, x2b = np.broadcast_arrays(self._rows(x1), self._rows(x2, "x2"))
        out = np.zeros(x1b.shape)
        flat = out.reshape(-1, 2)
        for k, (a, v) in enumerate(zip(x1b.reshape(-1, 2), x2b.reshape(-1, 2), strict=True)):
            s = float(np.hypot(v[0], v[1]))
            if s == 0.0:
                continue  # c is quadratic in the velocity: b(x1, 0) = 0
            lam = _PROBE_SPEED / s  # c(lam v) = lam^2 c(v), far above the gravity it is read off
            flat[k] = (self._bias(a, lam * v) - self._bias(a, np.zeros(2))) / lam**2
        return out

    def C(
        self, x1: np.ndarray | tuple[float, float], x2: np.ndarray | tuple[float, float]
    ) -> np.ndarray:
        """True C(x1, x2) (N m s/rad), (2, 2) or (..., 2, 2): the Christoffel matrix of M(x1),
        C = (1/2) db/dx2 = J^T C_q J, with C(x1, x2) x2 = ``bias(x1, x2)`` (class docstring)."""
        x1b, x2b = np.broadcast_arrays(self._rows(x1), self._rows(x2, "x2"))
        out = np.zeros((*x1b.shape[:-1], 2, 2))
        flat = out.reshape(-1, 2, 2)
        eye = np.eye(2)
        for k, (a, v) in enumerate(zip(x1b.reshape(-1, 2), x2b.reshape(-1, 2), strict=True)):
            s = float(np.hypot(v[0], v[1]))
            if s == 0.0:
                continue  # c is quadratic in the velocity: C(x1, 0) = 0
            lam = _PROBE_SPEED / s
            for j in range(2):
                # Gamma(e_j, v) = (c(u_+) - c(u_-)) / (4 lam^2 s), u_+- = lam (v +- s e_j):
                # polarisation of the quadratic form, at speeds where c dwarfs the gravity.
                plus = self._bias(a, lam * (v + s * eye[j]))
                minus = self._bias(a, lam * (v - s * eye[j]))
                flat[k, :, j] = (plus - minus) / (4.0 * lam**2 * s)
        return out

    def _project(self, x1: np.ndarray | tuple[float, float], force) -> np.ndarray:
        x = self._rows(x1)
        out = np.empty(x.shape)
        flat = out.reshape(-1, 2)
        for k, row in enumerate(x.reshape(-1, 2)):
            flat[k] = self.J.T @ force(self._at(row))
        return out

    def G(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """True gravitational moment G(x1) = J^T g(J x1) (N m), (2,) or (..., 2). Gravity (-z)
        loads b only where the rod is bent about both axes: G[1] = 0 on either axis alone."""
        return self._project(x1, lambda d: d.qfrc_bias[self.dofs])

    def K(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """True elastic moment K(x1) = J^T k(J x1) (N m), (2,) or (..., 2), from the joints'
        polynomial springs: per axis, K(x1) = (f(theta_a / N), f(theta_b / N)) with f(q) =
        a q + b q^2 + c q^3 the hinge's spring, isotropic (K(R x1) = R K(x1) for a rotation R of
        the section) only in its linear term."""
        return self._project(x1, lambda d: -d.qfrc_spring[self.dofs])

    def R(self, x1: np.ndarray | tuple[float, float]) -> np.ndarray:
        """True restorative moment R(x1) = G(x1) + K(x1) (N m), (2,) or (..., 2)."""
        return self.G(x1) + self.K(x1)

    @property
    def D(self) -> np.ndarray:
        """True D = J^T d J (N m s/rad), (2, 2), d the joint damping plus the integrator's h k
        (diagonal; isotropic, d I, when both axes' hinges are alike, as the twin's)."""
        m = self.model
        d = m.dof_damping[self.dofs].copy()
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE:
            # Backward Euler in the stiffness adds h k of damping (see twin.mjcf.joint_damping).
            jnt = m.dof_jntid[self.dofs]
            d += m.opt.timestep * np.asarray(m.jnt_stiffness[jnt]).reshape(len(jnt), -1)[:, 0]
        return self.J.T @ (d[:, None] * self.J)

    def hysteresis_moment(self, restoring: np.ndarray) -> np.ndarray:
        """z_true = J^T (per-joint hysteretic restoring moments) (N m): ``restoring`` (..., 2N) in
        the element's joint order a_1, b_1, a_2, b_2, ... -> (..., 2)."""
        r = np.asarray(restoring, dtype=float)
        if r.shape[-1:] != (2 * self.n,):
            raise ValueError(f"restoring: shape {r.shape}, expected (..., {2 * self.n})")
        return r @ self.J


class ReadoutBase:
    """The addresses every readout binds (hinge dofs, tip site, pressure actuators, keyframe) and
    what reads alike in one plane and in two (the lagged pressures, the element's moments).

    ``dofs``: the element's joints' dof addresses, in its order (planar: bend_1 .. bend_N; 2-DoF:
    the pairs a_1, b_1, a_2, ...); ``n`` their number. ``element`` is the hysteretic element whose
    restoring moments give z; ``advanced`` says its state is already at the current angles (the
    native plugin advances it inside mj_step), else z is read from a copy advanced to them (the
    Python element is at the last step's start).
    """

    reduction: Any  # the subclass' Reduction or Reduction2D, J^T of its element's moments
    gamma: Any  # N m/bar, read from the compiled model (per axis on two)

    def __init__(
        self,
        model: mujoco.MjModel,
        dofs: np.ndarray,
        *,
        element: hysteresis.HysteresisElement | None = None,
        advanced: bool = False,
    ) -> None:
        self.dofs = np.asarray(dofs, dtype=int)
        self.n = len(self.dofs)
        d0 = int(self.dofs[0])
        # A slice gives views (no copies) in the hot loop when the hinges are contiguous.
        contiguous = np.array_equal(self.dofs, np.arange(d0, d0 + self.n))
        self.sel: slice | np.ndarray = slice(d0, d0 + self.n) if contiguous else self.dofs
        self.tip = int(model.site(names.TIP_SITE).id)
        self.act_ids = np.array([model.actuator(names.group_actuator(g)).id for g in range(3)])
        self.act_adr = np.asarray(model.actuator_actadr[self.act_ids], dtype=int)
        self.home = int(model.key("home").id)
        self.element = element
        self.advanced = advanced
        self._bind(model)

    def _bind(self, model: mujoco.MjModel) -> None:
        """What the subclass reads of the compiled model (its reduction, gamma) once the
        addresses are bound."""
        raise NotImplementedError

    @staticmethod
    def _element(
        model: mujoco.MjModel, declaration: plugin.Declaration, rows: np.ndarray | None
    ) -> tuple[hysteresis.HysteresisElement, np.ndarray]:
        """The declared element and its dofs; ``rows`` replaces its parameter rows (a batch's
        per-simulation rows, (nsim, njoint, nparam))."""
        element, dofs = hysteresis.from_declaration(declaration, model)
        if rows is not None:
            element = hysteresis.make_element(element.type_name, rows)
        return element, dofs

    _dof: ClassVar[int]  # the model's hinges per segment (srm.twin.mjcf's dof) it reads
    _wrong_dof: ClassVar[str]  # what a model of the other dof is told

    @staticmethod
    def _named_dofs(model: mujoco.MjModel) -> np.ndarray:
        """The bending hinges' dof addresses by name, in the element's joint order."""
        raise NotImplementedError

    @classmethod
    def from_declaration(
        cls,
        model: mujoco.MjModel,
        declaration: plugin.Declaration | None,
        *,
        advanced: bool = False,
        rows: np.ndarray | None = None,
    ) -> Self:
        """The readout of a model whose element is ``declaration`` (None: no element, the bending
        hinges by name). ``rows`` replaces the declaration's parameter rows (a batch's
        per-simulation rows, (nsim, njoint, nparam)). ValueError for a model of the other dof."""
        if model_dof(model) != cls._dof:
            raise ValueError(cls._wrong_dof)
        if declaration is None:
            return cls(model, cls._named_dofs(model), advanced=advanced)
        element, dofs = cls._element(model, declaration, rows)
        return cls(model, dofs, element=element, advanced=advanced)

    # --- actuation --------------------------------------------------------------------------
    def pressures(self, act: np.ndarray) -> np.ndarray:
        """The three group pressures (bar) after the regulator lag (a copy), (3,) or (nsim, 3)."""
        return act[..., self.act_adr]

    def tau(self, act: np.ndarray, gamma: Any = None) -> Any:
        """tau = gamma (projections @ lagged pressures) (N m), eq. 1b's input (the subclass')."""
        raise NotImplementedError

    # --- hysteresis -------------------------------------------------------------------------
    def restoring(self, qpos: np.ndarray, hstate: np.ndarray | None) -> np.ndarray:
        """The element's restoring moment per joint (N m) at the current angles, (n,) or (nsim, n).

        The Python element's state is at the last step's starting angles, so a copy is advanced to
        the current ones first (the native plugin's already is): both paths then agree.
        """
        if self.element is None:
            return np.zeros((*qpos.shape[:-1], self.n))
        assert hstate is not None  # an element always comes with its state
        state = hstate
        if not self.advanced:
            state = state.copy()
            self.element.advance(state, qpos[..., self.dofs])
        return self.element.restoring_moment(state)

    def z_true(self, qpos: np.ndarray, hstate: np.ndarray | None) -> Any:
        """z_true = J^T (restoring moments) (N m), the hysteresis moment of eq. 1b: a float
        (planar) or (2,) about each axis; (nsim,) or (nsim, 2) for a batch's arrays."""
        return self._rows(self.reduction.hysteresis_moment, self.restoring(qpos, hstate))

    @staticmethod
    def _rows(f, a: np.ndarray) -> Any:
        if a.ndim == 1:
            return f(a)
        return np.array([f(row) for row in a])


class Readout(ReadoutBase):
    """Named accessors over one compiled planar twin model (dm_control cartpole style).

    Every accessor takes the arrays of one ``MjData`` (``qpos`` of shape (nq,), ...) and returns a
    float, or the arrays a ``mujoco.batch.Batch`` binds (``qpos`` of shape (nsim, nq), ...) and
    returns an (nsim,) array. A batch is read row by row with the single-simulation arithmetic:
    vectorised reductions (an axis-1 sum, np.arctan2) may differ in the last bit.
    """

    reduction: Reduction
    gamma: float

    _dof = 1
    _wrong_dof = (
        "the model bends about two axes per segment (built with dof = 2): the planar "
        "reduction would read its 2N hinges as one chain; read it with Readout2D (the "
        "twin: Twin2D)"
    )

    @staticmethod
    def _named_dofs(model: mujoco.MjModel) -> np.ndarray:
        return bend_dofs(model)

    def _bind(self, model: mujoco.MjModel) -> None:
        self.reduction = Reduction(model, self.dofs)
        # N m/bar; read from the compiled model (the XML's digits), not recomputed.
        self.gamma = float(model.actuator_gainprm[self.act_ids[0], 0])

    # --- measured: the tip frame ------------------------------------------------------------
    def tip_angle(self, site_xmat: np.ndarray) -> float | np.ndarray:
        """x1 (rad) as the EM sensor reads it: the tip frame's bending angle from its x axis.

        ``site_xmat`` must be current (after mj_kinematics, mj_step1 or mj_forward).
        """
        axis = site_xmat[..., self.tip, 0::3]  # the x axis: the first column of the 3x3 matrix
        if axis.ndim == 1:
            return tip_angle_from_axis(axis)
        return np.array([tip_angle_from_axis(row) for row in axis])

    # --- true 1-DoF state -------------------------------------------------------------------
    def joint_tip_angle(self, qpos: np.ndarray) -> float | np.ndarray:
        """True x1 (rad): the sum of the hinge angles."""
        return self._rows(self.reduction.tip_angle, qpos)

    def tip_rate(self, qvel: np.ndarray) -> float | np.ndarray:
        """True x2 (rad/s): the sum of the hinge rates."""
        return self._rows(self.reduction.tip_rate, qvel)

    # --- actuation --------------------------------------------------------------------------
    def tau(self, act: np.ndarray, gamma: float | np.ndarray | None = None) -> float | np.ndarray:
        """tau = gamma (projections @ lagged pressures) (N m), eq. 1b's input.

        ``gamma`` (N m/bar): default the model's; a batch of different models passes its (nsim,).
        """
        pressures = self.pressures(act)
        g = self.gamma if gamma is None else gamma
        if pressures.ndim == 1:
            return g * float(GROUP_PROJECTIONS @ pressures)
        gains = np.broadcast_to(g, len(pressures))
        return np.array(
            [gi * float(GROUP_PROJECTIONS @ row) for gi, row in zip(gains, pressures, strict=True)]
        )


def group_projections_2d(model: mujoco.MjModel, pairs: np.ndarray) -> np.ndarray:
    """The (2, 3) projections e_g of a 2-DoF twin's chamber groups, read from the compiled model:
    column g the coefficients of group g's tendon on the a and on the b hinges (the XML's digits:
    b = +-0.866025 for groups 1, 2). ValueError if a group's coefficient varies along the rod."""
    out = np.zeros((2, 3))
    for g in range(3):
        t = model.tendon(names.group_tendon(g)).id
        coef = np.zeros(model.nv)  # 0 where the tendon leaves a hinge out (group 0 on b)
        for w in range(model.tendon_adr[t], model.tendon_adr[t] + model.tendon_num[t]):
            if model.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT:
                raise ValueError(f"tendon {names.group_tendon(g)!r}: a fixed tendon expected")
            coef[model.jnt_dofadr[model.wrap_objid[w]]] = model.wrap_prm[w]
        for axis in range(2):
            c = coef[pairs[:, axis]]
            if np.any(c != c[0]):
                raise ValueError(
                    f"tendon {names.group_tendon(g)!r}: coefficients {c.tolist()} on the "
                    f"{'ab'[axis]} hinges, expected one value along the rod (a pure bending moment)"
                )
            out[axis, g] = c[0]
    return out


class Readout2D(ReadoutBase):
    """Named accessors over one compiled 2-DoF twin model (``dof = 2``): ``Readout`` about two axes.

    x1 = (theta_a, theta_b) and x2 their rates, tau and z are (2,), or (nsim, 2) for a batch's
    arrays (read row by row with the single-simulation arithmetic, as ``Readout``).

    ``projections`` (2, 3): the group projections e_g as compiled (``group_projections_2d``);
    tau = gamma (projections @ lagged pressures). ``gamma`` (2,): the moment about each axis per
    bar of that axis' command (N m/bar), the actuators' gain on both axes: the rod is isotropic
    and the allocation (``srm.twin.chain.command_to_pressures_2d``) solves projections @ p = A on
    the model's own digits. ValueError for a planar model, actuators of unequal gains or
    projections outside srm.twin.mjcf's chamber layout (which the allocation relies on).
    """

    reduction: Reduction2D
    gamma: np.ndarray

    _dof = 2
    _wrong_dof = (
        "the model bends in one plane (built with dof = 1): read it with Readout (the "
        "twin: Twin); Readout2D needs the hinge pairs of dof = 2"
    )

    @staticmethod
    def _named_dofs(model: mujoco.MjModel) -> np.ndarray:
        return bend_dof_pairs(model).ravel()

    def __init__(
        self,
        model: mujoco.MjModel,
        dofs: np.ndarray | None = None,
        *,
        element: hysteresis.HysteresisElement | None = None,
        advanced: bool = False,
    ) -> None:
        pairs = bend_dof_pairs(model)
        dofs = pairs.ravel() if dofs is None else np.asarray(dofs, dtype=int)
        if not np.array_equal(dofs, pairs.ravel()):
            raise ValueError(
                f"dofs = {dofs.tolist()}: expected the hinge pairs a_1, b_1, a_2, b_2, ... "
                f"({pairs.ravel().tolist()}), the 2-D element's joint order"
            )
        super().__init__(model, dofs, element=element, advanced=advanced)

    def _bind(self, model: mujoco.MjModel) -> None:
        pairs = bend_dof_pairs(model)
        self.reduction = Reduction2D(model, pairs)
        self.projections = group_projections_2d(model, pairs)
        e = self.projections
        layout = (
            e[0, 0] == 1.0
            and e[1, 0] == 0.0
            and e[0, 1] == e[0, 2] == -0.5
            and e[1, 1] == -e[1, 2] > 0.0
        )
        if not layout:
            raise ValueError(
                f"group projections {e.tolist()}: expected srm.twin.mjcf's chamber layout "
                "[[1, -1/2, -1/2], [0, s, -s]] (groups at 0, 120, 240 degrees)"
            )
        gains = model.actuator_gainprm[self.act_ids, 0]
        if np.any(gains != gains[0]):
            raise ValueError(f"actuator gains {gains.tolist()} N m/bar: expected one gamma")
        # N m/bar per axis; read from the compiled model (the XML's digits), not recomputed.
        self.gamma = np.full(2, float(gains[0]))

    # --- measured: the tip frame ------------------------------------------------------------
    def tip_angles(self, site_xmat: np.ndarray) -> np.ndarray:
        """x1 = (theta_a, theta_b) (rad) as the EM sensor reads them from the tip frame
        (``tip_angles_from_frame``), (2,) or (nsim, 2). ``site_xmat`` must be current."""
        frame = site_xmat[..., self.tip, :]
        if frame.ndim == 1:
            return tip_angles_from_frame(frame)
        return np.array([tip_angles_from_frame(row) for row in frame])

    # --- true 2-DoF state -------------------------------------------------------------------
    def joint_tip_angles(self, qpos: np.ndarray) -> np.ndarray:
        """True x1 (rad): the sums of the hinge angles about a and about b."""
        return self._rows(self.reduction.tip_angles, qpos)

    def tip_rates(self, qvel: np.ndarray) -> np.ndarray:
        """True x2 (rad/s): the sums of the hinge rates about a and about b."""
        return self._rows(self.reduction.tip_rates, qvel)

    # --- actuation --------------------------------------------------------------------------
    def tau(self, act: np.ndarray, gamma: np.ndarray | None = None) -> np.ndarray:
        """tau = gamma (projections @ lagged pressures) (N m), (2,) or (nsim, 2).

        ``gamma`` (N m/bar): default the model's (2,); a batch of different models passes (nsim, 2).
        """
        g = self.gamma if gamma is None else np.asarray(gamma, dtype=float)
        pressures = self.pressures(act)
        if pressures.ndim == 1:
            return g * self._moment(pressures)
        gains = np.broadcast_to(g, (len(pressures), 2))
        return np.array([gi * self._moment(p) for gi, p in zip(gains, pressures, strict=True)])

    def _moment(self, p: np.ndarray) -> np.ndarray:
        # Term by term, as MuJoCo sums the tendons' moments: a dot product may fuse a multiply
        # and add, which leaves s p_1 - s p_2 (groups 1, 2 equal) ~1e-20 off 0 on b.
        e = self.projections
        return e[:, 0] * p[0] + e[:, 1] * p[1] + e[:, 2] * p[2]
