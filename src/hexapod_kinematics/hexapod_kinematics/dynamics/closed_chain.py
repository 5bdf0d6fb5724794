"""Closed-chain rigid-body model of a 6-UPS platform in Pinocchio 4: the model the controller
computes with and the plant integrates.

The tree: the platform is a free-flyer body (platform + optional payload, COM offset from C);
each leg i is RX-RY-PZ from its base point A_i (the U joint as two revolutes, then the actuated
prismatic joint whose coordinate is the leg length ρ_i), with two bodies: the *cylinder* on the
RY joint (turns with the U joint, COM measured from A_i along the leg) and the *rod* on the PZ
joint (slides; its joint frame sits at B_i, COM measured from B_i back along the leg). Each leg
tip is closed on the platform anchor B_i by a ``CONTACT_3D`` ``RigidConstraintModel`` (the
spherical joint). nq = 7 + 18 = 25, nv = 24, 18 constraint rows, 6 DOF
(environment-verified.md §2.2).

Leg base frames: the U joint of leg i sits at A_i with a rotation R0_i whose z axis is the leg
direction at the preset's home pose (x horizontal), so both U-joint angles are zero at home and
stay small over the workspace: gimbal lock (RY = ±90°) needs a leg tilted 90° from its home
direction, far outside any passive-joint cone.

Conventions (DESIGN.md): pose (p, R), R maps platform to base coordinates, p = position of the
platform origin C; twist W = [V_C, Ω] (6,) in the base frame, V_C the velocity of C; Ẇ = [a_C, α]
its time derivative. Pinocchio's free-flyer velocity is the body twist in the platform frame,
v_ff = [Rᵀ V_C, Rᵀ Ω], and its acceleration is d/dt v_ff: a *spatial* acceleration whose linear
part is Rᵀ a_C − ω × v, not Rᵀ a_C (converted in ``kernels.kinematics`` and
``kernels.twist_rate``; tested against finite differences).

The six platform DOF are the independent coordinates. The leg joints are always reconstructed
from (p, R, W, Ẇ) by closed-form inverse kinematics (``configuration``, ``velocity``,
``joint_accelerations``): an exact projection onto the loop-closure manifold, so no constraint
drift accumulates and no Baumgarte stabilisation is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from hexapod_kinematics.dynamics import kernels as kern
from hexapod_kinematics.dynamics.kernels import leg_base_rotations
from hexapod_kinematics.geometry import N_LEGS, LegInertia, RigidBodyInertia, RobotPreset
from hexapod_kinematics.primitives import ROTATION_TOLERANCE

NQ = 7 + 3 * N_LEGS
NV = 6 + 3 * N_LEGS


class ModelInputError(ValueError):
    """A dynamics input is malformed (shape, NaN/Inf, not a rotation); the message names it."""


class SingularConfigurationError(ValueError):
    """The pose is at (or numerically at) a parallel singularity or a U-joint gimbal lock."""


_MESSAGES = {
    kern.ERR_POSE_NONFINITE: (ModelInputError, 'pose (p, R) has a non-finite component'),
    kern.ERR_NOT_ROTATION: (
        ModelInputError,
        f'R is not a rotation matrix (max |RᵀR − I| >= {ROTATION_TOLERANCE:g})',
    ),
    kern.ERR_REFLECTION: (ModelInputError, 'R is a reflection (det R = −1), not a rotation'),
    kern.ERR_LEG_LENGTH: (SingularConfigurationError, 'a leg has zero length'),
    kern.ERR_GIMBAL_LOCK: (
        SingularConfigurationError,
        'a U joint is at gimbal lock (leg 90° away from its home direction)',
    ),
    kern.ERR_TWIST_NONFINITE: (ModelInputError, 'twist W has a non-finite component'),
    kern.ERR_ACCEL_NONFINITE: (ModelInputError, 'twist rate W_dot has a non-finite component'),
    kern.ERR_SINGULAR: (
        SingularConfigurationError,
        'singular system: the pose is at a parallel singularity (J⁻¹ or the mass matrix)',
    ),
    kern.ERR_RESULT_NONFINITE: (SingularConfigurationError, 'the result is not finite'),
    kern.ERR_FORCE_NONFINITE: (ModelInputError, 'leg_forces has a non-finite component'),
    kern.ERR_WRENCH_NONFINITE: (ModelInputError, 'external_wrench has a non-finite component'),
}


def raise_for_status(status: int) -> None:
    """Raise the exception of a kernel status code (no-op for ``OK``)."""
    if status != kern.OK:
        cls, msg = _MESSAGES.get(status, (RuntimeError, f'kernel status {status}'))
        raise cls(msg)


def as_array(x, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``x`` as a float64 C-contiguous array of ``shape`` (no copy if it already is one)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ModelInputError(f'{name} must have shape {shape}, got {a.shape}')
    return a


def _pin_inertia(body: RigidBodyInertia) -> pin.Inertia:
    return pin.Inertia(
        float(body.mass), np.asarray(body.com, dtype=float), np.asarray(body.inertia, dtype=float)
    )


class ClosedChainModel:
    """Pinocchio model of the closed 6-UPS chain with closed-form loop closure.

    Parameters
    ----------
    preset : RobotPreset
        Geometry (anchors, home pose) and, unless overridden, every inertial parameter and g.
    platform : RigidBodyInertia, optional
        Platform body (COM in the platform frame, from C). Default ``preset.platform``.
    payload : RigidBodyInertia, optional
        Added rigidly to the platform (platform frame). Default ``preset.payload``.
    legs : LegInertia or a sequence of six, optional
        Leg bodies (cylinder on the U joint, rod on the prismatic joint). Default ``preset.leg``.
    gravity : (3,) float, m/s², base frame, optional. Default ``preset.gravity``.

    The overrides let a controller build its own, deliberately mismatched, model. Methods are
    pure functions of their arguments but share preallocated work arrays: not thread-safe.
    """

    def __init__(
        self,
        preset: RobotPreset,
        *,
        platform: RigidBodyInertia | None = None,
        payload: RigidBodyInertia | None = None,
        legs: LegInertia | Sequence[LegInertia] | None = None,
        gravity=None,
    ) -> None:
        geometry = preset.geometry
        self.preset = preset
        self.geometry = geometry
        self.platform = preset.platform if platform is None else platform
        self.payload = preset.payload if payload is None else payload
        legs = preset.leg if legs is None else legs
        if isinstance(legs, LegInertia):
            legs = (legs,) * N_LEGS
        legs = tuple(legs)
        if len(legs) != N_LEGS or not all(isinstance(x, LegInertia) for x in legs):
            raise ModelInputError(f'legs: give one LegInertia or {N_LEGS} of them')
        self.legs = legs
        g = as_array(preset.gravity if gravity is None else gravity, (3,), 'gravity')
        if not np.all(np.isfinite(g)):
            raise ModelInputError(f'gravity must be finite, got {g.tolist()}')
        self.gravity = g.copy()

        A = np.array(geometry.base_points, dtype=float)
        Bp = np.array(geometry.platform_points, dtype=float)
        home = geometry.home_position + Bp @ geometry.home_rotation.T - A
        R0 = leg_base_rotations(home / np.linalg.norm(home, axis=1)[:, None])
        self.leg_base_rotations = R0
        self._geo = np.ascontiguousarray(np.hstack([A, Bp, R0.reshape(N_LEGS, 9)]))
        self._Bp = Bp

        m = pin.Model()
        m.name = f'hexapod_{preset.name}'
        m.gravity = pin.Motion(np.concatenate([self.gravity, np.zeros(3)]))
        ff = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), 'platform')
        m.appendBodyToJoint(
            ff, _pin_inertia(self.platform) + _pin_inertia(self.payload), pin.SE3.Identity()
        )
        joints = []
        for i in range(N_LEGS):
            name = f'leg_{i + 1}'
            ux = m.addJoint(0, pin.JointModelRX(), pin.SE3(R0[i], A[i]), f'{name}_u_x')
            uy = m.addJoint(ux, pin.JointModelRY(), pin.SE3.Identity(), f'{name}_u_y')
            m.appendBodyToJoint(uy, _pin_inertia(legs[i].cylinder), pin.SE3.Identity())
            pz = m.addJoint(uy, pin.JointModelPZ(), pin.SE3.Identity(), name)
            m.appendBodyToJoint(pz, _pin_inertia(legs[i].rod), pin.SE3.Identity())
            joints.append((ux, uy, pz))
        # The kernels rely on this layout: q = [p, quat, (a, b, ρ) x 6], v = [v_ff, (ȧ, ḃ, ρ̇) x 6].
        for i, (ux, uy, pz) in enumerate(joints):
            if [m.joints[j].idx_q for j in (ux, uy, pz)] != [7 + 3 * i, 8 + 3 * i, 9 + 3 * i]:
                raise RuntimeError('unexpected Pinocchio configuration layout')
            if [m.joints[j].idx_v for j in (ux, uy, pz)] != [6 + 3 * i, 7 + 3 * i, 8 + 3 * i]:
                raise RuntimeError('unexpected Pinocchio velocity layout')
        self.model = m
        self.data = m.createData()
        self.platform_joint = ff
        self.leg_joints = tuple(joints)
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        for i, (_, _, pz) in enumerate(joints):
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_3D,
                m,
                pz,
                pin.SE3.Identity(),
                ff,
                pin.SE3(np.eye(3), Bp[i]),
                pin.ReferenceFrame.LOCAL,
            )
            cm.name = f'leg_{i + 1}_spherical'
            self.constraint_models.append(cm)
        self.constraint_datas = pin.StdVec_RigidConstraintData(
            [cm.createData() for cm in self.constraint_models]
        )
        pin.initConstraintDynamics(m, self.data, self.constraint_models, self.constraint_datas)
        # mu = 0 with one iteration: a direct sparse Cholesky solve of the KKT system (the 18
        # constraint rows are independent away from singularities), no proximal iterations.
        self.proximal_settings = pin.ProximalSettings(1e-12, 1e-12, 0.0, 1)

        # Work arrays (the hot path reuses them; the kernels write into them).
        self._q = pin.neutral(m)
        self._v = np.zeros(NV)
        self._a = np.zeros(NV)
        self._tau = np.zeros(NV)
        self._jinv = np.zeros((N_LEGS, 6))
        self._lw = np.zeros((N_LEGS, kern.LW_SIZE))
        self._G = np.zeros((NV, 6))
        self._MW = np.zeros((6, 6))
        self._rhs = np.zeros(6)
        self._zero6 = np.zeros(6)

    # ------------------------------------------------------------------ internal fast paths
    def _kin(self, order: int, p, R, W, Wd) -> None:
        """Fill q (order 0), v (1), ddq (2) and J⁻¹ from validated-shape inputs."""
        raise_for_status(
            kern.kinematics(
                order,
                p,
                R,
                W,
                Wd,
                self._geo,
                self._lw,
                self._q,
                self._v,
                self._a,
                self._jinv,
                ROTATION_TOLERANCE,
            )
        )

    def _forward(self, p, R, W, f, wrench, out: np.ndarray) -> np.ndarray:
        """Forward dynamics on shape-checked arrays (``wrench`` may be None), into ``out``: the
        6 × 6 reduced system (``kernels.reduced_forward``)."""
        self._kin(2, p, R, W, self._zero6)  # a = a₀, the joint accelerations at Ẇ = 0
        has_ext = wrench is not None
        M = pin.crba(self.model, self.data, self._q)  # upper triangle; rnea leaves data.M alone
        bias = pin.rnea(self.model, self.data, self._q, self._v, self._a)
        raise_for_status(
            kern.reduced_forward(
                R, M, f, wrench if has_ext else self._zero6, has_ext, bias, self._geo,
                self._lw, self._jinv, self._G, self._MW, self._tau, self._rhs, out,
            )
        )  # fmt: skip
        return out

    def _forward_constrained(self, p, R, W, f, wrench, out: np.ndarray) -> np.ndarray:
        """The same by ``pin.constraintDynamics`` on the 24-DOF tree with its 18 closure rows
        (the KKT system), the independent reference the tests hold ``_forward`` to."""
        self._kin(1, p, R, W, self._zero6)
        has_ext = wrench is not None
        raise_for_status(
            kern.generalized_forces(R, f, wrench if has_ext else self._zero6, has_ext, self._tau)
        )
        ddq = pin.constraintDynamics(
            self.model,
            self.data,
            self._q,
            self._v,
            self._tau,
            self.constraint_models,
            self.constraint_datas,
            self.proximal_settings,
        )
        raise_for_status(kern.twist_rate(R, self._v, ddq, out))
        return out

    def _inverse(self, p, R, W, Wd, wrench, out: np.ndarray) -> np.ndarray:
        """Inverse dynamics on shape-checked arrays (``wrench`` may be None), into ``out``."""
        self._kin(2, p, R, W, Wd)
        tau = pin.rnea(self.model, self.data, self._q, self._v, self._a)
        has_ext = wrench is not None
        raise_for_status(
            kern.project_tree_forces(
                R,
                tau,
                wrench if has_ext else self._zero6,
                has_ext,
                self._geo,
                self._lw,
                self._jinv,
                out,
            )
        )
        return out

    def _reduced_mass(self, R) -> np.ndarray:
        """M_W = Gᵀ M G (6, 6) at the configuration of the last ``_kin`` call (work array)."""
        M = pin.crba(self.model, self.data, self._q)
        kern.velocity_gradient(R, self._geo, self._lw, self._jinv, self._G)
        kern.reduced_mass_matrix(M, self._G, self._MW)
        return self._MW

    # ------------------------------------------------------------------ kinematics (closed form)
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def configuration(self, p, R) -> np.ndarray:
        """(25,) Pinocchio configuration: [p, quaternion (x, y, z, w), (a_i, b_i, ρ_i) x 6].

        a_i, b_i (rad) are the U-joint angles (RX then RY in the leg base frame R0_i),
        ρ_i (m) the leg length. The loops close exactly (closed-form IK).
        """
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(0, p, R, self._zero6, self._zero6)
        return self._q.copy()

    def velocity(self, p, R, W) -> np.ndarray:
        """(24,) Pinocchio velocity for the twist W = [V_C m/s, Ω rad/s] (base frame).

        [Rᵀ V_C, Rᵀ Ω, (ȧ_i, ḃ_i, ρ̇_i) x 6]; the constraint velocities vanish exactly.
        """
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(1, p, R, as_array(W, (6,), 'twist W'), self._zero6)
        return self._v.copy()

    def joint_accelerations(self, p, R, W, W_dot) -> np.ndarray:
        """(24,) Pinocchio ddq for Ẇ = [a_C m/s², α rad/s²] (base frame), given (p, R, W).

        Exactly on the loop-closure manifold: Jc ddq + γ(q, v) = 0.
        """
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        W = as_array(W, (6,), 'twist W')
        self._kin(2, p, R, W, as_array(W_dot, (6,), 'twist rate W_dot'))
        return self._a.copy()

    def velocity_gradient(self, p, R) -> np.ndarray:
        """(24, 6) G = ∂v/∂W at (p, R): v = G W (Jc G = 0, and the ρ̇ rows are J⁻¹)."""
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(0, p, R, self._zero6, self._zero6)
        kern.velocity_gradient(R, self._geo, self._lw, self._jinv, self._G)
        return self._G.copy()

    def inverse_jacobian(self, p, R) -> np.ndarray:
        """(6, 6) Merlet's J⁻¹ at (p, R): rows [n_i, CB_i × n_i] (eq. 5.30)."""
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(0, p, R, self._zero6, self._zero6)
        return self._jinv.copy()

    def leg_lengths_and_rates(self, p, R, W) -> tuple[np.ndarray, np.ndarray]:
        """((6,) m, (6,) m/s): ρ and ρ̇ = J⁻¹ W at (p, R, W)."""
        v = self.velocity(p, R, W)
        return self._q[9::3].copy(), v[8::3].copy()

    # ------------------------------------------------------------------ dynamics
    def forward_dynamics(self, p, R, W, leg_forces, external_wrench=None) -> np.ndarray:
        """(6,) Ẇ = [a_C m/s², α rad/s²] (base frame) under the leg forces.

        Parameters
        ----------
        p : (3,) m; R : (3, 3); W : (6,) [V_C m/s, Ω rad/s], base frame.
        leg_forces : (6,) N on the prismatic joints, positive = extension (pushes B_i away
            from A_i).
        external_wrench : (6,) [F N, M N·m about C], base frame, applied to the platform.

        Method: the 6 × 6 reduced system of the closed chain by virtual power,
        M_W Ẇ = Gᵀ (τ − rnea(q, v, a₀)) with M_W = Gᵀ M G (``kernels.reduced_forward``; M from
        ``pin.crba``, a₀ the joint accelerations at Ẇ = 0). ``_forward_constrained`` computes
        the same with ``pin.constraintDynamics`` on the 24-DOF tree with its 18 closure rows (a
        sparse Cholesky factorisation of the KKT system; no explicit constraint Jacobian, so no
        stale-``oMc`` pitfall, environment-verified §2.2): the tests hold the two together, and
        the forward/inverse round trip against ``inverse_dynamics`` (rnea + the projection of
        the tree forces) checks the kinematics both rely on.
        """
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        W = as_array(W, (6,), 'twist W')
        f = as_array(leg_forces, (N_LEGS,), 'leg_forces')
        wrench = (
            None if external_wrench is None else as_array(external_wrench, (6,), 'external_wrench')
        )
        return self._forward(p, R, W, f, wrench, np.empty(6))

    def inverse_dynamics(self, p, R, W, W_dot, external_wrench=None) -> np.ndarray:
        """(6,) N: leg forces (positive = extension) that produce Ẇ at (p, R, W).

        Tree inverse dynamics (``pin.rnea``, gravity included) of the consistent (q, v, ddq),
        projected on the six actuated coordinates by virtual power:
        f = (J⁻¹)⁻ᵀ (Gᵀ τ_tree − 𝓕_ext), G = ∂v/∂W, S G = J⁻¹ (Merlet's inverse kinematic
        Jacobian). Equivalent to solving [Sᵀ Jcᵀ][f; λ] = τ_tree (environment-verified §2.2).
        """
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        W = as_array(W, (6,), 'twist W')
        Wd = as_array(W_dot, (6,), 'twist rate W_dot')
        wrench = (
            None if external_wrench is None else as_array(external_wrench, (6,), 'external_wrench')
        )
        return self._inverse(p, R, W, Wd, wrench, np.empty(N_LEGS))

    def gravity_forces(self, p, R) -> np.ndarray:
        """(6,) N: leg forces that hold the platform still at (p, R) (statics, leg weights in)."""
        return self.inverse_dynamics(p, R, self._zero6, self._zero6)

    def reduced_mass_matrix(self, p, R) -> np.ndarray:
        """(6, 6) kg, kg·m: the platform-space inertia M_W = Gᵀ M G (kinetic energy ½ Wᵀ M_W W)."""
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(0, p, R, self._zero6, self._zero6)
        return self._reduced_mass(R).copy()

    def energy(self, p, R, W) -> tuple[float, float]:
        """(kinetic J, potential J) of the whole chain; potential = −Σ m_k g·c_k (0 at c = 0)."""
        p, R = as_array(p, (3,), 'position p'), as_array(R, (3, 3), 'rotation R')
        self._kin(1, p, R, as_array(W, (6,), 'twist W'), self._zero6)
        return self._energy()

    def _energy(self) -> tuple[float, float]:
        ke = pin.computeKineticEnergy(self.model, self.data, self._q, self._v)
        pe = pin.computePotentialEnergy(self.model, self.data, self._q)
        return float(ke), float(pe)

    def closure_error(self, q) -> float:
        """m: the largest distance between a leg tip and its platform anchor B_i at q (25,).

        Computed by Pinocchio's forward kinematics of the tree, independently of the IK.
        """
        q = as_array(q, (self.model.nq,), 'configuration q')
        if not math.isfinite(float(q.sum())):
            raise ModelInputError('configuration q has a non-finite component')
        pin.forwardKinematics(self.model, self.data, q)
        oMp = self.data.oMi[self.platform_joint]
        worst = 0.0
        for i, (_, _, pz) in enumerate(self.leg_joints):
            tip = self.data.oMi[pz].translation
            worst = max(worst, float(np.linalg.norm(tip - oMp.act(self._Bp[i]))))
        return worst

    def constraint_jacobian(self, q) -> np.ndarray:
        """(18, 24) constraint Jacobian at q, rows in each constraint's LOCAL frame.

        ``cm.calc`` refreshes the cached placements first (environment-verified §2.2 pitfall).
        """
        q = as_array(q, (self.model.nq,), 'configuration q')
        pin.computeJointJacobians(self.model, self.data, q)
        for cm, cd in zip(self.constraint_models, self.constraint_datas, strict=True):
            cm.calc(self.model, self.data, cd)
        return pin.getConstraintsJacobian(
            self.model, self.data, self.constraint_models, self.constraint_datas
        )

    @property
    def actuated_velocity_indices(self) -> np.ndarray:
        """(6,) int: indices of the prismatic joints in v and tau."""
        return np.arange(8, NV, 3)

    @property
    def actuated_configuration_indices(self) -> np.ndarray:
        """(6,) int: indices of the leg lengths in q."""
        return np.arange(9, NQ, 3)
