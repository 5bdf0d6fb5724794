"""The book's analytic 6-UPS dynamics (Merlet §9.3), independent of Pinocchio.

Hypotheses (§9.3.1, seed L5292-L5310; digest seed-ch8-11 §3.6): the legs are massless and each
has a constant transverse inertia J_i about its base joint A_i (inertia diag(J_i, J_i, 0) in a
frame along the leg), the platform is a rigid body (mass m, inertia I about its COM G) written at
the reference point C. Per call (§9.5 pipeline, digest §3.7 step by step):

* platform Newton-Euler moved to C (eq. 9.6-9.12): σ = T1 Ẇ + T2 with
  T1 = [[m I3, m GC̄], [−m GC̄, I − m GC̄²]] and, **with the digest's sign correction of eq.
  9.10/9.12** (the book prints + m GC̄(ω − g), which gives the wrong moment as soon as G ≠ C),
  T2 = [m ω − m g ; Ω × IΩ − m GC̄ (ω − g)], ω := (Ω × GC) × Ω (an acceleration);
* leg inertial forces at B_i (eq. 9.14-9.24): f_N,i = −(J_i/ρ_i²) γ_N,i, the transverse part of
  the acceleration of B_i, so σ_N = V1 Ẇ + V2;
* (T1 − V1) Ẇ + (T2 − V2) = J⁻ᵀ τ + 𝓕_ext (eq. 9.25, plus the external wrench at C);
  direct dynamics eq. 9.26, inverse dynamics eq. 9.27.

Leg Coriolis term: the exact dynamics of such a leg (angular momentum J ω⊥ about A_i with
ω⊥ = n × v_B/ρ) give f_N = −(J_i/ρ_i²)(γ_N − 2(ρ̇_i/ρ_i) v_N) (digest §3.7 step C, [DERIVED]);
the book drops the second term. ``coriolis=True`` (default) keeps it, which makes the model exact
for its hypotheses (it then agrees with the Pinocchio chain configured the same way, see the
tests); ``coriolis=False`` is the book-literal model that reproduces §9.6.

Implementation: the sums of eq. 9.21-9.24 in closed form. With P_i = I − n_i n_iᵀ = −n̄_i² and
U1_i = [I3, −CB̄_i], P_i U1_i = U1_i − n_i j_iᵀ (j_i the i-th row of J⁻¹), hence
−V1 = Σ c_i (U1_iᵀ U1_i − j_i j_iᵀ) and −V2 = Σ c_i ([U2_i ; CB_i × U2_i] − j_i (n_i·U2_i)),
c_i = J_i/ρ_i²: each leg acts as a point mass c_i at B_i that only feels transverse accelerations.
One compiled kernel does the whole call (numpy/numba only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.geometry import (
    N_LEGS,
    HexapodGeometry,
    LegInertia,
    RigidBodyInertia,
    RobotPreset,
)
from hexapod_kinematics.primitives import ERR_POSE_NONFINITE as KERNEL_POSE_NONFINITE
from hexapod_kinematics.primitives import OK as KERNEL_OK
from hexapod_kinematics.primitives import (
    ROTATION_TOLERANCE,
    check_rotation,
    cross_into,
    inverse_jacobian_row,
    solve6,
)
from hexapod_kinematics.rotations import exp_so3

OK = 0
ERR_POSE_NONFINITE = 1
ERR_NOT_ROTATION = 2
ERR_TWIST_NONFINITE = 3
ERR_SINGULAR = 4
ERR_INPUT_NONFINITE = 5


class MerletInputError(ValueError):
    """Malformed input to the analytic model (shape, NaN/Inf, not a rotation)."""


class MerletSingularError(ValueError):
    """J⁻¹ or T1 − V1 is singular at this pose (parallel singularity)."""


_MESSAGES = {
    ERR_POSE_NONFINITE: (MerletInputError, 'pose (p, R) has a non-finite component'),
    ERR_NOT_ROTATION: (MerletInputError, 'R is not a rotation matrix'),
    ERR_TWIST_NONFINITE: (MerletInputError, 'twist W has a non-finite component'),
    ERR_SINGULAR: (MerletSingularError, 'singular J⁻¹ or T1 − V1 (parallel singularity)'),
    ERR_INPUT_NONFINITE: (
        MerletInputError,
        'leg forces, twist rate or external wrench has a non-finite component',
    ),
}


@njit(cache=True)
def merlet_terms(p, R, W, A, Bp, m, GC_r, I_r, J, g, coriolis, Mx, hx, jinv):
    """Fill Mx = T1 − V1 (6, 6), hx = T2 − V2 (6,) and J⁻¹ (6, 6) at (p, R, W).

    p (3,) m, R (3, 3), W (6,) = [V_C, Ω] base frame; A (6, 3), Bp (6, 3) anchors; m kg;
    GC_r (3,) m vector G→C in the platform frame; I_r (3, 3) kg m² about G, platform axes;
    J (6,) kg m² leg inertias about A_i; g (3,) m/s².
    """
    pose = check_rotation(p, R, ROTATION_TOLERANCE)
    if pose == KERNEL_POSE_NONFINITE:
        return ERR_POSE_NONFINITE
    if pose != KERNEL_OK:  # not orthonormal, or a reflection
        return ERR_NOT_ROTATION
    if not math.isfinite(W[0] + W[1] + W[2] + W[3] + W[4] + W[5]):
        return ERR_TWIST_NONFINITE
    V = W[0:3]
    Om = W[3:6]
    # Platform: GC = R GC_r, I = R I_r Rᵀ (L5472).
    GC = np.empty(3)
    for r in range(3):
        GC[r] = R[r, 0] * GC_r[0] + R[r, 1] * GC_r[1] + R[r, 2] * GC_r[2]
    IR = np.empty((3, 3))
    Iw = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            IR[r, c] = I_r[r, 0] * R[c, 0] + I_r[r, 1] * R[c, 1] + I_r[r, 2] * R[c, 2]
    for r in range(3):
        for c in range(3):
            Iw[r, c] = R[r, 0] * IR[0, c] + R[r, 1] * IR[1, c] + R[r, 2] * IR[2, c]
    H = np.empty((3, 3))  # GC̄ = hat(GC)
    H[0, 0], H[0, 1], H[0, 2] = 0.0, -GC[2], GC[1]
    H[1, 0], H[1, 1], H[1, 2] = GC[2], 0.0, -GC[0]
    H[2, 0], H[2, 1], H[2, 2] = -GC[1], GC[0], 0.0
    t = np.empty(3)
    w = np.empty(3)
    cross_into(Om, GC, t)
    cross_into(t, Om, w)  # ω = (Ω × GC) × Ω (L5362)
    # T1 (eq. 9.12)
    for r in range(3):
        for c in range(3):
            Mx[r, c] = m if r == c else 0.0
            Mx[r, 3 + c] = m * H[r, c]
            Mx[3 + r, c] = -m * H[r, c]
            HH = H[r, 0] * H[0, c] + H[r, 1] * H[1, c] + H[r, 2] * H[2, c]
            Mx[3 + r, 3 + c] = Iw[r, c] - m * HH
    # T2 (eq. 9.12 with the digest's sign fix): [m ω − m g ; Ω × IΩ − m GC̄ (ω − g)]
    IOm = np.empty(3)
    for r in range(3):
        IOm[r] = Iw[r, 0] * Om[0] + Iw[r, 1] * Om[1] + Iw[r, 2] * Om[2]
    gyro = np.empty(3)
    cross_into(Om, IOm, gyro)
    for r in range(3):
        hx[r] = m * (w[r] - g[r])
        hx[3 + r] = gyro[r] - m * (
            H[r, 0] * (w[0] - g[0]) + H[r, 1] * (w[1] - g[1]) + H[r, 2] * (w[2] - g[2])
        )
    # Legs (eq. 9.14-9.24 in closed form, see the module docstring).
    b = np.empty(3)
    n = np.empty(3)
    j = np.empty(6)
    u2 = np.empty(3)
    bu = np.empty(3)
    for i in range(6):
        for r in range(3):
            b[r] = R[r, 0] * Bp[i, 0] + R[r, 1] * Bp[i, 1] + R[r, 2] * Bp[i, 2]
        lx = p[0] + b[0] - A[i, 0]
        ly = p[1] + b[1] - A[i, 1]
        lz = p[2] + b[2] - A[i, 2]
        rho = math.sqrt(lx * lx + ly * ly + lz * lz)
        if not rho > 0.0:
            return ERR_SINGULAR
        n[0], n[1], n[2] = lx / rho, ly / rho, lz / rho
        j[0], j[1], j[2], j[3], j[4], j[5] = inverse_jacobian_row(
            b[0], b[1], b[2], n[0], n[1], n[2]
        )  # eq. 5.30
        for c in range(6):
            jinv[i, c] = j[c]
        c_i = J[i] / (rho * rho)
        # U2 = Ω × (Ω × CB) (eq. 9.16); with the Coriolis term, U2 − 2(ρ̇/ρ) v_B.
        cross_into(Om, b, t)
        cross_into(Om, t, u2)
        if coriolis:
            rhod = 0.0
            for r in range(3):
                rhod += n[r] * (V[r] + t[r])
            k = 2.0 * rhod / rho
            for r in range(3):
                u2[r] -= k * (V[r] + t[r])
        # −V1 += c (U1ᵀU1 − j jᵀ), U1ᵀU1 = [[I, −b̄], [b̄, −b̄²]], −b̄² = |b|² I − b bᵀ
        bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
        for r in range(3):
            Mx[r, r] += c_i
            for c in range(3):
                Mx[3 + r, 3 + c] += c_i * ((bb if r == c else 0.0) - b[r] * b[c])
        # top right −b̄, bottom left b̄ (symmetric)
        Mx[0, 4] += c_i * b[2]
        Mx[0, 5] -= c_i * b[1]
        Mx[1, 3] -= c_i * b[2]
        Mx[1, 5] += c_i * b[0]
        Mx[2, 3] += c_i * b[1]
        Mx[2, 4] -= c_i * b[0]
        Mx[4, 0] += c_i * b[2]
        Mx[5, 0] -= c_i * b[1]
        Mx[3, 1] -= c_i * b[2]
        Mx[5, 1] += c_i * b[0]
        Mx[3, 2] += c_i * b[1]
        Mx[4, 2] -= c_i * b[0]
        for r in range(6):
            for c in range(6):
                Mx[r, c] -= c_i * j[r] * j[c]
        # −V2 += c ([U2 ; CB × U2] − j (n·U2))
        cross_into(b, u2, bu)
        nu = n[0] * u2[0] + n[1] * u2[1] + n[2] * u2[2]
        for r in range(3):
            hx[r] += c_i * (u2[r] - j[r] * nu)
            hx[3 + r] += c_i * (bu[r] - j[3 + r] * nu)
    return OK


@njit(cache=True)
def merlet_forward(p, R, W, tau, ext, A, Bp, m, GC_r, I_r, J, g, coriolis, Mx, hx, jinv, out):
    """Ẇ = (T1 − V1)⁻¹ (J⁻ᵀ τ + 𝓕_ext − (T2 − V2)) (Merlet eq. 9.26)."""
    st = merlet_terms(p, R, W, A, Bp, m, GC_r, I_r, J, g, coriolis, Mx, hx, jinv)
    if st != OK:
        return st
    rhs = np.empty(6)
    for c in range(6):
        s = ext[c] - hx[c]
        for i in range(6):
            s += jinv[i, c] * tau[i]
        rhs[c] = s
    if not math.isfinite(rhs[0] + rhs[1] + rhs[2] + rhs[3] + rhs[4] + rhs[5]):
        return ERR_INPUT_NONFINITE
    return OK if solve6(Mx, rhs, out) == KERNEL_OK else ERR_SINGULAR


@njit(cache=True)
def merlet_inverse(p, R, W, Wd, ext, A, Bp, m, GC_r, I_r, J, g, coriolis, Mx, hx, jinv, out):
    """τ = (J⁻ᵀ)⁻¹ ((T1 − V1) Ẇ + (T2 − V2) − 𝓕_ext) (Merlet eq. 9.27)."""
    st = merlet_terms(p, R, W, A, Bp, m, GC_r, I_r, J, g, coriolis, Mx, hx, jinv)
    if st != OK:
        return st
    rhs = np.empty(6)
    for r in range(6):
        s = hx[r] - ext[r]
        for c in range(6):
            s += Mx[r, c] * Wd[c]
        rhs[r] = s
    if not math.isfinite(rhs[0] + rhs[1] + rhs[2] + rhs[3] + rhs[4] + rhs[5]):
        return ERR_INPUT_NONFINITE
    JT = np.empty((6, 6))
    for r in range(6):
        for c in range(6):
            JT[r, c] = jinv[c, r]
    return OK if solve6(JT, rhs, out) == KERNEL_OK else ERR_SINGULAR


def combine_rigid_bodies(a: RigidBodyInertia, b: RigidBodyInertia) -> RigidBodyInertia:
    """One rigid body from two in the same frame (mass, COM, inertia about the new COM)."""
    m = float(a.mass) + float(b.mass)
    if m <= 0.0:
        raise MerletInputError('platform + payload mass must be > 0')
    c = (a.mass * np.asarray(a.com) + b.mass * np.asarray(b.com)) / m
    inertia = np.zeros((3, 3))
    for body in (a, b):
        d = np.asarray(body.com, dtype=float) - c
        inertia += np.asarray(body.inertia) + body.mass * ((d @ d) * np.eye(3) - np.outer(d, d))
    return RigidBodyInertia(m, c, inertia)


def leg_transverse_inertias(geometry: HexapodGeometry, leg: LegInertia) -> np.ndarray:
    """(6,) kg m²: J_i of two-body legs about A_i at the home pose (book hypothesis 1).

    Mean of the two transverse axes of cylinder + rod about A_i (parallel-axis terms
    included); the leg masses are then otherwise neglected, as in the book (hypothesis 2).
    """
    rho = np.linalg.norm(
        geometry.home_position
        + geometry.platform_points @ geometry.home_rotation.T
        - geometry.base_points,
        axis=1,
    )
    out = np.empty(N_LEGS)
    cyl, rod = leg.cylinder, leg.rod
    for i in range(N_LEGS):
        total = 0.0
        for body, offset in ((cyl, 0.0), (rod, rho[i])):
            cx, cy, cz = np.asarray(body.com, dtype=float) + np.array([0.0, 0.0, offset])
            Ixx = body.inertia[0, 0] + body.mass * (cy * cy + cz * cz)
            Iyy = body.inertia[1, 1] + body.mass * (cx * cx + cz * cz)
            total += 0.5 * (Ixx + Iyy)
        out[i] = total
    return out


class MerletModel:
    """Merlet's 6-UPS dynamics (§9.3, T2 sign-corrected): a fast analytic model.

    Parameters
    ----------
    platform : RigidBodyInertia
        Platform (and payload) as one body: mass kg, COM (3,) m from C in the platform frame,
        inertia (3, 3) kg m² about the COM in platform axes.
    leg_transverse_inertia : float or (6,) float, kg m², J_i about A_i (book hypothesis 1).
    gravity : (3,) float, m/s², base frame.
    geometry : HexapodGeometry (anchors).
    coriolis : bool
        Keep the exact leg Coriolis term −(J_i/ρ²)(−2ρ̇/ρ) v_N (default) or drop it like the
        book (``False``, needed to reproduce §9.6).

    Same interface as ``ClosedChainModel``: ``forward_dynamics``, ``inverse_dynamics``,
    ``gravity_forces``. Not thread-safe (shared work arrays).
    """

    def __init__(
        self,
        platform: RigidBodyInertia,
        leg_transverse_inertia,
        gravity,
        geometry: HexapodGeometry,
        *,
        coriolis: bool = True,
    ) -> None:
        if not platform.mass > 0.0:
            raise MerletInputError(f'platform.mass must be > 0, got {platform.mass}')
        J = np.broadcast_to(np.asarray(leg_transverse_inertia, dtype=float), (N_LEGS,)).copy()
        if not np.all(np.isfinite(J)) or np.any(J < 0.0):
            raise MerletInputError(f'leg_transverse_inertia must be finite and >= 0: {J}')
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise MerletInputError(f'gravity must be 3 finite numbers, got {gravity!r}')
        self.platform = platform
        self.geometry = geometry
        self.coriolis = bool(coriolis)
        self._m = float(platform.mass)
        self._GC_r = -np.ascontiguousarray(platform.com, dtype=float)  # G→C = −(C→G)
        self._I_r = np.ascontiguousarray(platform.inertia, dtype=float)
        self._J = J
        self._g = g.copy()
        self._A = np.ascontiguousarray(geometry.base_points, dtype=float)
        self._Bp = np.ascontiguousarray(geometry.platform_points, dtype=float)
        self._Mx = np.zeros((6, 6))
        self._hx = np.zeros(6)
        self._jinv = np.zeros((6, 6))
        self._zero6 = np.zeros(6)

    @classmethod
    def from_preset(
        cls,
        preset: RobotPreset,
        *,
        payload: RigidBodyInertia | None = None,
        leg_transverse_inertia=None,
        coriolis: bool = True,
    ) -> MerletModel:
        """The analytic model of a preset: platform + payload combined, J_i from the leg bodies
        about A_i at the home pose (``leg_transverse_inertias``) unless given."""
        payload = preset.payload if payload is None else payload
        body = combine_rigid_bodies(preset.platform, payload)
        J = (
            leg_transverse_inertias(preset.geometry, preset.leg)
            if leg_transverse_inertia is None
            else leg_transverse_inertia
        )
        return cls(body, J, preset.gravity, preset.geometry, coriolis=coriolis)

    @property
    def leg_transverse_inertia(self) -> np.ndarray:
        """(6,) kg m²."""
        return self._J.copy()

    @staticmethod
    def _arr(x, shape, name):
        a = np.ascontiguousarray(x, dtype=np.float64)
        if a.shape != shape:
            raise MerletInputError(f'{name} must have shape {shape}, got {a.shape}')
        return a

    def _raise(self, st: int) -> None:
        if st != OK:
            cls, msg = _MESSAGES[st]
            raise cls(msg)

    def terms(self, p, R, W) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T1 − V1 (6, 6), T2 − V2 (6,), J⁻¹ (6, 6)) at (p, R, W): eq. 9.25's matrices."""
        p = self._arr(p, (3,), 'position p')
        R = self._arr(R, (3, 3), 'rotation R')
        W = self._arr(W, (6,), 'twist W')
        self._raise(
            merlet_terms(
                p, R, W, self._A, self._Bp, self._m, self._GC_r, self._I_r, self._J, self._g,
                self.coriolis, self._Mx, self._hx, self._jinv,
            )
        )  # fmt: skip
        return self._Mx.copy(), self._hx.copy(), self._jinv.copy()

    def forward_dynamics(self, p, R, W, leg_forces, external_wrench=None) -> np.ndarray:
        """(6,) Ẇ = [a_C, α] (base frame) under leg forces (6,) N (eq. 9.26).

        external_wrench (6,) = [F N, M N·m about C], base frame.
        """
        p = self._arr(p, (3,), 'position p')
        R = self._arr(R, (3, 3), 'rotation R')
        W = self._arr(W, (6,), 'twist W')
        tau = self._arr(leg_forces, (N_LEGS,), 'leg_forces')
        ext = (
            self._zero6
            if external_wrench is None
            else self._arr(external_wrench, (6,), 'external_wrench')
        )
        out = np.empty(6)
        self._raise(
            merlet_forward(
                p, R, W, tau, ext, self._A, self._Bp, self._m, self._GC_r, self._I_r, self._J,
                self._g, self.coriolis, self._Mx, self._hx, self._jinv, out,
            )
        )  # fmt: skip
        return out

    def inverse_dynamics(self, p, R, W, W_dot, external_wrench=None) -> np.ndarray:
        """(6,) N leg forces for the twist rate Ẇ = [a_C, α] (base frame) (eq. 9.27)."""
        p = self._arr(p, (3,), 'position p')
        R = self._arr(R, (3, 3), 'rotation R')
        W = self._arr(W, (6,), 'twist W')
        Wd = self._arr(W_dot, (6,), 'twist rate W_dot')
        ext = (
            self._zero6
            if external_wrench is None
            else self._arr(external_wrench, (6,), 'external_wrench')
        )
        out = np.empty(N_LEGS)
        self._raise(
            merlet_inverse(
                p, R, W, Wd, ext, self._A, self._Bp, self._m, self._GC_r, self._I_r, self._J,
                self._g, self.coriolis, self._Mx, self._hx, self._jinv, out,
            )
        )  # fmt: skip
        return out

    def gravity_forces(self, p, R) -> np.ndarray:
        """(6,) N: leg forces holding the platform still at (p, R) (massless legs)."""
        return self.inverse_dynamics(p, R, self._zero6, self._zero6)

    def simulate(
        self, leg_forces, p0, R0, W0=None, *, duration: float, dt: float = 1e-3
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate the direct dynamics (eq. 9.26) under constant leg forces (6,) N.

        Runge-Kutta-Munthe-Kaas of order 4 on (C, R, W): R = exp(ξ) R_k with
        ξ̇ = Ω − ½ ξ × Ω + (1/12) ξ × (ξ × Ω), never Euler angles (digest §7.2). Offline use
        (the §9.6.2 reproduction); returns the final (p (3,) m, R (3, 3), W (6,)).
        """
        tau = self._arr(leg_forces, (N_LEGS,), 'leg_forces').copy()
        p = self._arr(p0, (3,), 'position p0').copy()
        R = self._arr(R0, (3, 3), 'rotation R0').copy()
        W = np.zeros(6) if W0 is None else self._arr(W0, (6,), 'twist W0').copy()
        steps = round(duration / dt)
        if steps < 1 or not math.isclose(steps * dt, duration, rel_tol=1e-9, abs_tol=1e-12):
            raise MerletInputError(f'duration {duration} s: not a positive multiple of dt {dt} s')

        def dexpinv(xi, om):
            c = np.cross(xi, om)
            return om - 0.5 * c + np.cross(xi, c) / 12.0

        for _ in range(steps):
            k_p, k_x, k_w = [], [], []
            xi = np.zeros(3)
            for h in (0.0, 0.5 * dt, 0.5 * dt, dt):
                if k_p:
                    xi = h * k_x[-1]
                    ps, Ws = p + h * k_p[-1], W + h * k_w[-1]
                else:
                    ps, Ws = p, W
                Rs = exp_so3(xi) @ R
                k_w.append(self.forward_dynamics(ps, Rs, Ws, tau))
                k_p.append(Ws[:3].copy())
                k_x.append(dexpinv(xi, Ws[3:]))
            p = p + dt / 6.0 * (k_p[0] + 2.0 * k_p[1] + 2.0 * k_p[2] + k_p[3])
            W = W + dt / 6.0 * (k_w[0] + 2.0 * k_w[1] + 2.0 * k_w[2] + k_w[3])
            R = exp_so3(dt / 6.0 * (k_x[0] + 2.0 * k_x[1] + 2.0 * k_x[2] + k_x[3])) @ R
        return p, R, W
