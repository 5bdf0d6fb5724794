"""Compiled (numba) kernels of the closed-chain model (``closed_chain.ClosedChainModel``).

Small-array numpy calls cost 1-20 µs each on this machine (``np.cross`` of two 3-vectors: 20 µs),
so the per-call arithmetic around the Pinocchio calls is written as scalar loops compiled once
(``cache=True``: the first import compiles, later processes load the cache). The primitives
(rotation check, quaternion of a matrix, J⁻¹ rows, cross products, 6x6 solve) come from
``hexapod_kinematics.primitives``.

Kernels return an integer status (``OK`` or an ``ERR_*`` code) instead of raising, and write into
caller-owned arrays; ``closed_chain.py`` turns codes into exceptions. Conventions as there.

Packed per-leg arrays (one row per leg):
``geo`` (6, 15): A_i (0:3, base frame), b_i (3:6, platform frame), R0_i row-major (6:15).
``lw`` (6, 24): work values of the last kinematics call, see the ``LW_*`` offsets.
``bodies`` (13, 13): the tree's bodies (``body_table``), row 0 the platform with its payload,
row 1 + 2i the cylinder and 2 + 2i the rod of leg i; each row mass (kg), COM (3,) m and the
inertia about the COM (9, row-major) kg·m², in the body's frame.

``tree_forces`` is the tree's inverse dynamics (what ``pin.rnea`` returns for the model of
``closed_chain``) by Newton-Euler in the base frame, and ``leg_forces`` the closed chain's
actuator forces (kinematics + tree forces + projection), so that a compiled caller (the guard's
kernel) gets the controller's and the plant's model without a Pinocchio call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.primitives import (
    ERR_NOT_ROTATION,
    ERR_POSE_NONFINITE,
    ERR_REFLECTION,
    ERR_SINGULAR,
    OK,
    ROTATION_TOLERANCE,
    check_rotation,
    cross,
    inverse_jacobian_row,
    quaternion_from_matrix,
    solve6,
)

__all__ = [
    'ERR_ACCEL_NONFINITE',
    'ERR_FORCE_NONFINITE',
    'ERR_GIMBAL_LOCK',
    'ERR_LEG_LENGTH',
    'ERR_NOT_ROTATION',
    'ERR_POSE_NONFINITE',
    'ERR_REFLECTION',
    'ERR_RESULT_NONFINITE',
    'ERR_SINGULAR',
    'ERR_TWIST_NONFINITE',
    'ERR_WRENCH_NONFINITE',
    'OK',
]

ERR_LEG_LENGTH = 4
ERR_GIMBAL_LOCK = 5
ERR_TWIST_NONFINITE = 6
ERR_ACCEL_NONFINITE = 7
ERR_RESULT_NONFINITE = 9
ERR_FORCE_NONFINITE = 10
ERR_WRENCH_NONFINITE = 11

GEO_A, GEO_B, GEO_R0, GEO_SIZE = 0, 3, 6, 15
LW_ARM, LW_N, LW_U, LW_RHO, LW_COSB, LW_D = 0, 3, 6, 9, 10, 11
LW_VB, LW_ND, LW_UD, LW_RHOD, LW_AD, LW_BD, LW_SIZE = 12, 15, 18, 21, 22, 23, 24

GIMBAL_LOCK_COS = 1e-6
"""cos of the RY angle below which a U joint is declared at gimbal lock."""
MIN_LEG_LENGTH = 1e-9
"""m: a leg shorter than this has no direction."""


@njit(cache=True)
def kinematics(order, p, R, W, Wd, geo, lw, q, v, a, jinv, tol):
    """Closed-form IK of the tree coordinates: q (order >= 0), v (>= 1), ddq (>= 2).

    p (3,) m, R (3, 3), W (6,) [V_C, Ω], Wd (6,) [a_C, α], all base frame. Fills q (25,),
    v (24,), a (24,), jinv (6, 6) = Merlet's J⁻¹ (eq. 5.30) and lw. U joint of leg i: the leg
    direction in its base frame is u = R0_iᵀ n_i = RX(a) RY(b) e_z = [sin b, −sin a cos b,
    cos a cos b], so b = asin u0, a = atan2(−u1, u2).
    """
    st = check_rotation(p, R, tol)
    if st != OK:
        return st
    q[0] = p[0]
    q[1] = p[1]
    q[2] = p[2]
    quaternion_from_matrix(R, q, 3)
    for i in range(6):
        # The platform arm CB_i = R b_i straight into lw (no temporary arrays: this runs for every
        # sample the guard checks, besides the plant's and the controller's calls).
        for r in range(3):
            lw[i, LW_ARM + r] = R[r, 0] * geo[i, 3] + R[r, 1] * geo[i, 4] + R[r, 2] * geo[i, 5]
        l0 = p[0] + lw[i, LW_ARM] - geo[i, 0]
        l1 = p[1] + lw[i, LW_ARM + 1] - geo[i, 1]
        l2 = p[2] + lw[i, LW_ARM + 2] - geo[i, 2]
        rho = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if not rho > MIN_LEG_LENGTH:
            return ERR_LEG_LENGTH
        n0, n1, n2 = l0 / rho, l1 / rho, l2 / rho
        u0 = geo[i, 6] * n0 + geo[i, 9] * n1 + geo[i, 12] * n2  # R0ᵀ n
        u1 = geo[i, 7] * n0 + geo[i, 10] * n1 + geo[i, 13] * n2
        u2 = geo[i, 8] * n0 + geo[i, 11] * n1 + geo[i, 14] * n2
        D = u1 * u1 + u2 * u2
        cb = math.sqrt(D)
        if not cb > GIMBAL_LOCK_COS:
            return ERR_GIMBAL_LOCK
        q[7 + 3 * i] = math.atan2(-u1, u2)
        q[8 + 3 * i] = math.asin(min(1.0, max(-1.0, u0)))
        q[9 + 3 * i] = rho
        jinv[i, 0], jinv[i, 1], jinv[i, 2], jinv[i, 3], jinv[i, 4], jinv[i, 5] = (
            inverse_jacobian_row(
                lw[i, LW_ARM], lw[i, LW_ARM + 1], lw[i, LW_ARM + 2], n0, n1, n2
            )  # Merlet eq. 5.30
        )
        lw[i, LW_N] = n0
        lw[i, LW_N + 1] = n1
        lw[i, LW_N + 2] = n2
        lw[i, LW_U] = u0
        lw[i, LW_U + 1] = u1
        lw[i, LW_U + 2] = u2
        lw[i, LW_RHO] = rho
        lw[i, LW_COSB] = cb
        lw[i, LW_D] = D
    if order == 0:
        return OK
    if not math.isfinite(W[0] + W[1] + W[2] + W[3] + W[4] + W[5]):
        return ERR_TWIST_NONFINITE
    # Free flyer: body twist in the platform frame, v = [Rᵀ V_C, Rᵀ Ω].
    for c in range(3):
        v[c] = R[0, c] * W[0] + R[1, c] * W[1] + R[2, c] * W[2]
        v[3 + c] = R[0, c] * W[3] + R[1, c] * W[4] + R[2, c] * W[5]
    for i in range(6):
        ax, ay, az = lw[i, LW_ARM], lw[i, LW_ARM + 1], lw[i, LW_ARM + 2]
        n0, n1, n2 = lw[i, LW_N], lw[i, LW_N + 1], lw[i, LW_N + 2]
        rho = lw[i, LW_RHO]
        vb0 = W[0] + W[4] * az - W[5] * ay  # v_B = V + Ω × CB
        vb1 = W[1] + W[5] * ax - W[3] * az
        vb2 = W[2] + W[3] * ay - W[4] * ax
        rhod = n0 * vb0 + n1 * vb1 + n2 * vb2  # ρ̇ = n·v_B (Merlet eq. 5.13)
        nd0 = (vb0 - rhod * n0) / rho  # ṅ = (v_B − ρ̇ n)/ρ
        nd1 = (vb1 - rhod * n1) / rho
        nd2 = (vb2 - rhod * n2) / rho
        ud0 = geo[i, 6] * nd0 + geo[i, 9] * nd1 + geo[i, 12] * nd2
        ud1 = geo[i, 7] * nd0 + geo[i, 10] * nd1 + geo[i, 13] * nd2
        ud2 = geo[i, 8] * nd0 + geo[i, 11] * nd1 + geo[i, 14] * nd2
        u1, u2 = lw[i, LW_U + 1], lw[i, LW_U + 2]
        ad = (u1 * ud2 - u2 * ud1) / lw[i, LW_D]
        bd = ud0 / lw[i, LW_COSB]
        v[6 + 3 * i] = ad
        v[7 + 3 * i] = bd
        v[8 + 3 * i] = rhod
        lw[i, LW_VB] = vb0
        lw[i, LW_VB + 1] = vb1
        lw[i, LW_VB + 2] = vb2
        lw[i, LW_ND] = nd0
        lw[i, LW_ND + 1] = nd1
        lw[i, LW_ND + 2] = nd2
        lw[i, LW_UD] = ud0
        lw[i, LW_UD + 1] = ud1
        lw[i, LW_UD + 2] = ud2
        lw[i, LW_RHOD] = rhod
        lw[i, LW_AD] = ad
        lw[i, LW_BD] = bd
    if order == 1:
        return OK
    if not math.isfinite(Wd[0] + Wd[1] + Wd[2] + Wd[3] + Wd[4] + Wd[5]):
        return ERR_ACCEL_NONFINITE
    # Pinocchio's free-flyer acceleration is spatial: d/dt(Rᵀ V) = Rᵀ a_C − ω × v (local).
    for c in range(3):
        a[c] = R[0, c] * Wd[0] + R[1, c] * Wd[1] + R[2, c] * Wd[2]
        a[3 + c] = R[0, c] * Wd[3] + R[1, c] * Wd[4] + R[2, c] * Wd[5]
    cx, cy, cz = cross(v[3], v[4], v[5], v[0], v[1], v[2])
    a[0] -= cx
    a[1] -= cy
    a[2] -= cz
    for i in range(6):
        ax, ay, az = lw[i, LW_ARM], lw[i, LW_ARM + 1], lw[i, LW_ARM + 2]
        n0, n1, n2 = lw[i, LW_N], lw[i, LW_N + 1], lw[i, LW_N + 2]
        rho, rhod = lw[i, LW_RHO], lw[i, LW_RHOD]
        # Ω × CB, then a_B = a_C + α × CB + Ω × (Ω × CB)
        wx, wy, wz = cross(W[3], W[4], W[5], ax, ay, az)
        ab0 = Wd[0] + Wd[4] * az - Wd[5] * ay + W[4] * wz - W[5] * wy
        ab1 = Wd[1] + Wd[5] * ax - Wd[3] * az + W[5] * wx - W[3] * wz
        ab2 = Wd[2] + Wd[3] * ay - Wd[4] * ax + W[3] * wy - W[4] * wx
        vb0, vb1, vb2 = lw[i, LW_VB], lw[i, LW_VB + 1], lw[i, LW_VB + 2]
        # ρ̈ = n·a_B + (|v_B|² − ρ̇²)/ρ (digest seed-ch5-7 §1.7; the book's 5.46-5.51 are wrong)
        vb2sum = vb0 * vb0 + vb1 * vb1 + vb2 * vb2
        rhodd = n0 * ab0 + n1 * ab1 + n2 * ab2 + (vb2sum - rhod**2) / rho
        nd0, nd1, nd2 = lw[i, LW_ND], lw[i, LW_ND + 1], lw[i, LW_ND + 2]
        ndd0 = (ab0 - rhodd * n0 - 2.0 * rhod * nd0) / rho  # n̈ = (a_B − ρ̈ n − 2ρ̇ ṅ)/ρ
        ndd1 = (ab1 - rhodd * n1 - 2.0 * rhod * nd1) / rho
        ndd2 = (ab2 - rhodd * n2 - 2.0 * rhod * nd2) / rho
        udd0 = geo[i, 6] * ndd0 + geo[i, 9] * ndd1 + geo[i, 12] * ndd2
        udd1 = geo[i, 7] * ndd0 + geo[i, 10] * ndd1 + geo[i, 13] * ndd2
        udd2 = geo[i, 8] * ndd0 + geo[i, 11] * ndd1 + geo[i, 14] * ndd2
        u0, u1, u2 = lw[i, LW_U], lw[i, LW_U + 1], lw[i, LW_U + 2]
        ud1, ud2 = lw[i, LW_UD + 1], lw[i, LW_UD + 2]
        D = lw[i, LW_D]
        bd = lw[i, LW_BD]
        # b = asin u0 ⇒ b̈ = (ü0 + sin b ḃ²)/cos b; a = atan2(−u1, u2) ⇒ ȧ = N/D,
        # N = u1 u̇2 − u2 u̇1, D = u1² + u2², ä = (Ṅ D − N Ḋ)/D²
        num = u1 * ud2 - u2 * ud1
        num_d = u1 * udd2 - u2 * udd1
        D_d = 2.0 * (u1 * ud1 + u2 * ud2)
        a[6 + 3 * i] = (num_d * D - num * D_d) / (D * D)
        a[7 + 3 * i] = (udd0 + u0 * bd * bd) / lw[i, LW_COSB]
        a[8 + 3 * i] = rhodd
    return OK


@njit(cache=True)
def generalized_forces(R, leg_forces, ext, has_ext, tau):
    """tau (24,): leg forces on the prismatic joints, external wrench [F, M about C] (base
    frame) on the free flyer as [Rᵀ F, Rᵀ M] (same power F·V + M·Ω), zero on the U joints."""
    s = 0.0
    for i in range(6):
        s += leg_forces[i]
    if not math.isfinite(s):
        return ERR_FORCE_NONFINITE
    for k in range(24):
        tau[k] = 0.0
    if has_ext:
        if not math.isfinite(ext[0] + ext[1] + ext[2] + ext[3] + ext[4] + ext[5]):
            return ERR_WRENCH_NONFINITE
        for c in range(3):
            tau[c] = R[0, c] * ext[0] + R[1, c] * ext[1] + R[2, c] * ext[2]
            tau[3 + c] = R[0, c] * ext[3] + R[1, c] * ext[4] + R[2, c] * ext[5]
    for i in range(6):
        tau[8 + 3 * i] = leg_forces[i]
    return OK


@njit(cache=True)
def twist_rate(R, v, ddq, out):
    """Ẇ = [a_C, α] (base frame) from Pinocchio's free-flyer ddq[:6] and velocity v[:6]."""
    l0 = ddq[0] + v[4] * v[2] - v[5] * v[1]  # classical = spatial + ω × v
    l1 = ddq[1] + v[5] * v[0] - v[3] * v[2]
    l2 = ddq[2] + v[3] * v[1] - v[4] * v[0]
    for r in range(3):
        out[r] = R[r, 0] * l0 + R[r, 1] * l1 + R[r, 2] * l2
        out[3 + r] = R[r, 0] * ddq[3] + R[r, 1] * ddq[4] + R[r, 2] * ddq[5]
    s = 0.0
    for k in range(6):
        s += out[k]
    if not math.isfinite(s):
        return ERR_RESULT_NONFINITE
    return OK


@njit(cache=True)
def _leg_gradient_rows(i, geo, lw, g):
    """Rows of G = ∂v/∂W for the two U-joint rates of leg i into g (2, 6).

    ȧ = w_a·ṅ with w_a = R0 [0, −u2/D, u1/D]; ḃ = w_b·ṅ with w_b = R0 [1/cos b, 0, 0];
    ṅ = P v_B/ρ, P = I − n nᵀ, v_B = V + Ω × CB ⇒ row = [P w, CB × P w]/ρ.
    """
    n0, n1, n2 = lw[i, LW_N], lw[i, LW_N + 1], lw[i, LW_N + 2]
    ax, ay, az = lw[i, LW_ARM], lw[i, LW_ARM + 1], lw[i, LW_ARM + 2]
    u1, u2, D = lw[i, LW_U + 1], lw[i, LW_U + 2], lw[i, LW_D]
    cb, rho = lw[i, LW_COSB], lw[i, LW_RHO]
    for k in range(2):
        if k == 0:
            l0, l1, l2 = 0.0, -u2 / D, u1 / D
        else:
            l0, l1, l2 = 1.0 / cb, 0.0, 0.0
        w0 = geo[i, 6] * l0 + geo[i, 7] * l1 + geo[i, 8] * l2  # R0 l
        w1 = geo[i, 9] * l0 + geo[i, 10] * l1 + geo[i, 11] * l2
        w2 = geo[i, 12] * l0 + geo[i, 13] * l1 + geo[i, 14] * l2
        d = n0 * w0 + n1 * w1 + n2 * w2
        p0, p1, p2 = (w0 - d * n0) / rho, (w1 - d * n1) / rho, (w2 - d * n2) / rho
        # [P w, CB × P w]/ρ: the Plücker form of eq. 5.30 for the direction P w/ρ
        g[k, 0], g[k, 1], g[k, 2], g[k, 3], g[k, 4], g[k, 5] = inverse_jacobian_row(
            ax, ay, az, p0, p1, p2
        )


@njit(cache=True)
def project_tree_forces(R, tau, ext, has_ext, geo, lw, jinv, out):
    """Actuated leg forces f (6,) from tree joint forces tau (24,) by virtual power.

    Gᵀ τ_tree = J⁻ᵀ f + 𝓕_ext, G = ∂v/∂W, S G = J⁻¹: the ρ̇ rows of G are J⁻¹ itself, so
    f = τ_ρ + (J⁻ᵀ)⁻¹ (G_platformᵀ τ_ff + G_Uᵀ τ_U − 𝓕_ext).
    """
    wr = np.zeros(6)
    for r in range(3):
        wr[r] = R[r, 0] * tau[0] + R[r, 1] * tau[1] + R[r, 2] * tau[2]
        wr[3 + r] = R[r, 0] * tau[3] + R[r, 1] * tau[4] + R[r, 2] * tau[5]
    g = np.empty((2, 6))
    for i in range(6):
        _leg_gradient_rows(i, geo, lw, g)
        ta, tb = tau[6 + 3 * i], tau[7 + 3 * i]
        for c in range(6):
            wr[c] += ta * g[0, c] + tb * g[1, c]
    if has_ext:
        if not math.isfinite(ext[0] + ext[1] + ext[2] + ext[3] + ext[4] + ext[5]):
            return ERR_WRENCH_NONFINITE
        for c in range(6):
            wr[c] -= ext[c]
    JT = np.empty((6, 6))
    for r in range(6):
        for c in range(6):
            JT[r, c] = jinv[c, r]
    st = solve6(JT, wr, out)
    if st != OK:
        return st
    s = 0.0
    for i in range(6):
        out[i] += tau[8 + 3 * i]
        s += out[i]
    if not math.isfinite(s):
        return ERR_RESULT_NONFINITE
    return OK


@njit(cache=True)
def velocity_gradient(R, geo, lw, jinv, G):
    """G = ∂v/∂W (24, 6) at the pose of the last kinematics call."""
    for r in range(24):
        for c in range(6):
            G[r, c] = 0.0
    for r in range(3):
        for c in range(3):
            G[r, c] = R[c, r]
            G[3 + r, 3 + c] = R[c, r]
    g = np.empty((2, 6))
    for i in range(6):
        _leg_gradient_rows(i, geo, lw, g)
        for c in range(6):
            G[6 + 3 * i, c] = g[0, c]
            G[7 + 3 * i, c] = g[1, c]
            G[8 + 3 * i, c] = jinv[i, c]


@njit(cache=True)
def reduced_mass_matrix(M, G, MW):
    """MW = Gᵀ M G (6, 6), M (24, 24) from ``pin.crba`` (only its upper triangle is read)."""
    n = M.shape[0]
    MG = np.zeros((n, 6))
    for r in range(n):
        for k in range(n):
            m = M[r, k] if k >= r else M[k, r]
            if m != 0.0:
                for c in range(6):
                    MG[r, c] += m * G[k, c]
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(n):
                s += G[k, r] * MG[k, c]
            MW[r, c] = s


@njit(cache=True)
def reduced_forward(R, M, leg_forces, ext, has_ext, bias, geo, lw, jinv, G, MW, tau, rhs, out):
    """Ẇ (6,) [a_C, α], base frame, from the tree's M (24, 24) (``pin.crba``, upper triangle),
    the leg forces (6,) N and external wrench (``generalized_forces``, into ``tau``), and
    ``bias`` = rnea(q, v, a₀) (24,), a₀ the joint accelerations at Ẇ = 0 (``kinematics`` order
    2), at the pose of the last kinematics call.

    Virtual power on the closed chain: the joint accelerations are a = G Ẇ + a₀ with G = ∂v/∂W
    (``velocity_gradient``), and Gᵀ kills the loop-closure forces (their rows are orthogonal to
    every closure-consistent velocity), so Gᵀ (M a + b − τ) = 0 gives the 6 × 6 system
    M_W Ẇ = Gᵀ (τ − bias), M_W = Gᵀ M G. Exact like ``pin.constraintDynamics`` on the KKT system
    (the tests compare the two), at half its cost here.
    """
    st = generalized_forces(R, leg_forces, ext, has_ext, tau)
    if st != OK:
        return st
    velocity_gradient(R, geo, lw, jinv, G)
    reduced_mass_matrix(M, G, MW)
    n = G.shape[0]
    for c in range(6):
        s = 0.0
        for k in range(n):
            s += G[k, c] * (tau[k] - bias[k])
        rhs[c] = s
    st = solve6(MW, rhs, out)
    if st != OK:
        return st
    if not math.isfinite(out[0] + out[1] + out[2] + out[3] + out[4] + out[5]):
        return ERR_RESULT_NONFINITE
    return OK


def leg_base_rotations(directions: np.ndarray) -> np.ndarray:
    """(6, 3, 3) rotations R0_i whose z axis is ``directions[i]`` (unit, base frame).

    x_i is horizontal (e_z × n_i normalised; e_x if the leg is vertical), y_i = n_i × x_i.
    """
    out = np.empty((6, 3, 3))
    ez = np.array([0.0, 0.0, 1.0])
    for i, n in enumerate(directions):
        x = np.cross(ez, n)
        nx = np.linalg.norm(x)
        x = np.array([1.0, 0.0, 0.0]) if nx < 1e-9 else x / nx
        x = x - n * (n @ x)
        x /= np.linalg.norm(x)
        out[i] = np.column_stack([x, np.cross(n, x), n])
    return out


def leg_frames(geometry) -> np.ndarray:
    """``geo`` (6, 15) of a ``HexapodGeometry``: A_i, b_i and the U-joint base frames R0_i, whose
    z axis is the leg direction at the home pose (``closed_chain`` module docstring)."""
    A = np.array(geometry.base_points, dtype=float)
    Bp = np.array(geometry.platform_points, dtype=float)
    home = geometry.home_position + Bp @ geometry.home_rotation.T - A
    R0 = leg_base_rotations(home / np.linalg.norm(home, axis=1)[:, None])
    return np.ascontiguousarray(np.hstack([A, Bp, R0.reshape(6, 9)]))


def body_table(platform, payload, legs) -> np.ndarray:
    """``bodies`` (13, 13) from the platform and payload (``RigidBodyInertia``, platform frame;
    combined by the parallel-axis theorem, as ``pin.Inertia`` addition does) and six
    ``LegInertia`` (or one for all)."""
    if not isinstance(legs, (list, tuple)):
        legs = (legs,) * 6
    out = np.zeros((13, 13))
    mass = float(platform.mass + payload.mass)
    if mass > 0.0:
        com = platform.mass * np.asarray(platform.com) + payload.mass * np.asarray(payload.com)
        com = com / mass
        inertia = np.zeros((3, 3))
        for b in (platform, payload):
            d = np.asarray(b.com, float) - com
            inertia += np.asarray(b.inertia, float) + b.mass * (
                (d @ d) * np.eye(3) - np.outer(d, d)
            )
        out[0] = np.concatenate([[mass], com, inertia.ravel()])
    for i, leg in enumerate(legs):
        for row, body in ((1 + 2 * i, leg.cylinder), (2 + 2 * i, leg.rod)):
            out[row] = np.concatenate(
                [[body.mass], np.asarray(body.com, float), np.asarray(body.inertia, float).ravel()]
            )
    return out


@njit(cache=True)
def _body_wrench(bodies, row, Rb, w, al, ac, gravity):
    """Newton-Euler wrench (F, M about the COM) a body needs, base frame: F = m (a_G − g),
    M = I_w α + ω × I_w ω, I_w = Rb I Rbᵀ (Rb its frame, I about the COM in it); ``ac`` the COM
    acceleration. Returns (Fx, Fy, Fz, Mx, My, Mz)."""
    m = bodies[row, 0]
    fx = m * (ac[0] - gravity[0])
    fy = m * (ac[1] - gravity[1])
    fz = m * (ac[2] - gravity[2])
    # I_w v = Rb (I (Rbᵀ v)) for v = α and v = ω.
    tx = Rb[0, 0] * al[0] + Rb[1, 0] * al[1] + Rb[2, 0] * al[2]
    ty = Rb[0, 1] * al[0] + Rb[1, 1] * al[1] + Rb[2, 1] * al[2]
    tz = Rb[0, 2] * al[0] + Rb[1, 2] * al[1] + Rb[2, 2] * al[2]
    sx = Rb[0, 0] * w[0] + Rb[1, 0] * w[1] + Rb[2, 0] * w[2]
    sy = Rb[0, 1] * w[0] + Rb[1, 1] * w[1] + Rb[2, 1] * w[2]
    sz = Rb[0, 2] * w[0] + Rb[1, 2] * w[1] + Rb[2, 2] * w[2]
    ia0 = bodies[row, 4] * tx + bodies[row, 5] * ty + bodies[row, 6] * tz
    ia1 = bodies[row, 7] * tx + bodies[row, 8] * ty + bodies[row, 9] * tz
    ia2 = bodies[row, 10] * tx + bodies[row, 11] * ty + bodies[row, 12] * tz
    iw0 = bodies[row, 4] * sx + bodies[row, 5] * sy + bodies[row, 6] * sz
    iw1 = bodies[row, 7] * sx + bodies[row, 8] * sy + bodies[row, 9] * sz
    iw2 = bodies[row, 10] * sx + bodies[row, 11] * sy + bodies[row, 12] * sz
    ax_ = Rb[0, 0] * ia0 + Rb[0, 1] * ia1 + Rb[0, 2] * ia2
    ay_ = Rb[1, 0] * ia0 + Rb[1, 1] * ia1 + Rb[1, 2] * ia2
    az_ = Rb[2, 0] * ia0 + Rb[2, 1] * ia1 + Rb[2, 2] * ia2
    hx = Rb[0, 0] * iw0 + Rb[0, 1] * iw1 + Rb[0, 2] * iw2
    hy = Rb[1, 0] * iw0 + Rb[1, 1] * iw1 + Rb[1, 2] * iw2
    hz = Rb[2, 0] * iw0 + Rb[2, 1] * iw1 + Rb[2, 2] * iw2
    cx, cy, cz = cross(w[0], w[1], w[2], hx, hy, hz)
    return fx, fy, fz, ax_ + cx, ay_ + cy, az_ + cz


@njit(cache=True)
def _com_acceleration(al, w, r, out):
    """out = α × r + ω × (ω × r): the acceleration of a point at r from a fixed point."""
    ax_, ay_, az_ = cross(al[0], al[1], al[2], r[0], r[1], r[2])
    ux, uy, uz = cross(w[0], w[1], w[2], r[0], r[1], r[2])
    bx, by, bz = cross(w[0], w[1], w[2], ux, uy, uz)
    out[0] = ax_ + bx
    out[1] = ay_ + by
    out[2] = az_ + bz


@njit(cache=True)
def tree_forces(R, W, Wd, geo, lw, q, v, a, bodies, gravity, work, tau):
    """The tree's joint forces tau (24,) for the joint motion (q, v, a) of ``kinematics`` order 2
    at (R, W, Ẇ), ``lw`` its work values: what ``pin.rnea(model, data, q, v, a)`` returns for
    ``closed_chain``'s model
    (gravity ``gravity`` (3,) m/s², base frame), by Newton-Euler on each body in the base frame.

    Free flyer: the platform's wrench [F, M about C] in the platform frame, [Rᵀ F, Rᵀ M_C].
    Leg i (RX(a), RY(b) at A_i in the frame R0_i, then PZ(ρ)): the cylinder turns with the U joint
    (ω = ȧ x0 + ḃ y1, α = ä x0 + b̈ y1 + ȧ ḃ x0 × y1, x0 = R0 e_x, y1 = R0 RX(a) e_y), the rod also
    slides (COM acceleration ρ̈ n + 2 ρ̇ ω × n + α × r + ω × (ω × r)); τ_a = x0 · M_A and
    τ_b = y1 · M_A with M_A the moment of both bodies' wrenches about A_i, τ_ρ = n · F_rod.
    ``work`` (32,) scratch.
    """
    w = work[0:3]
    al = work[3:6]
    r = work[6:9]
    acc = work[9:12]
    Rb = work[12:21].reshape((3, 3))
    # Platform (+ payload): a_G = a_C + α × r + ω × (ω × r), r = R c.
    for k in range(3):
        w[k] = W[3 + k]
        al[k] = Wd[3 + k]
        r[k] = R[k, 0] * bodies[0, 1] + R[k, 1] * bodies[0, 2] + R[k, 2] * bodies[0, 3]
    _com_acceleration(al, w, r, acc)
    for k in range(3):
        acc[k] += Wd[k]
    fx, fy, fz, mx, my, mz = _body_wrench(bodies, 0, R, w, al, acc, gravity)
    cx, cy, cz = cross(r[0], r[1], r[2], fx, fy, fz)
    mx += cx
    my += cy
    mz += cz
    for c in range(3):
        tau[c] = R[0, c] * fx + R[1, c] * fy + R[2, c] * fz
        tau[3 + c] = R[0, c] * mx + R[1, c] * my + R[2, c] * mz
    for i in range(6):
        ad, bd, rd = v[6 + 3 * i], v[7 + 3 * i], v[8 + 3 * i]
        add, bdd, rdd = a[6 + 3 * i], a[7 + 3 * i], a[8 + 3 * i]
        rho = q[9 + 3 * i]
        # The U-joint angles from u = R0ᵀ n = [sin b, −sin a cos b, cos a cos b] (``kinematics``):
        # R_c = R0 RX(a) RY(b), whose columns are R0 [cb, sa sb, −ca sb], R0 [0, ca, sa], n.
        u0, u1, u2, cb = lw[i, LW_U], lw[i, LW_U + 1], lw[i, LW_U + 2], lw[i, LW_COSB]
        sa, ca, sb = -u1 / cb, u2 / cb, u0
        for row in range(3):
            r0, r1, r2 = geo[i, 6 + 3 * row], geo[i, 7 + 3 * row], geo[i, 8 + 3 * row]
            Rb[row, 0] = r0 * cb + r1 * sa * sb - r2 * ca * sb
            Rb[row, 1] = r1 * ca + r2 * sa
            Rb[row, 2] = r0 * u0 + r1 * u1 + r2 * u2
        x0x, x0y, x0z = geo[i, 6], geo[i, 9], geo[i, 12]
        y1x = geo[i, 7] * ca + geo[i, 8] * sa
        y1y = geo[i, 10] * ca + geo[i, 11] * sa
        y1z = geo[i, 13] * ca + geo[i, 14] * sa
        ex, ey, ez = cross(x0x, x0y, x0z, y1x, y1y, y1z)
        w[0] = ad * x0x + bd * y1x
        w[1] = ad * x0y + bd * y1y
        w[2] = ad * x0z + bd * y1z
        al[0] = add * x0x + bdd * y1x + ad * bd * ex
        al[1] = add * x0y + bdd * y1y + ad * bd * ey
        al[2] = add * x0z + bdd * y1z + ad * bd * ez
        nx, ny, nz = Rb[0, 2], Rb[1, 2], Rb[2, 2]
        # Cylinder: r = R_c com, about A_i.
        for k in range(3):
            r[k] = (
                Rb[k, 0] * bodies[1 + 2 * i, 1]
                + Rb[k, 1] * bodies[1 + 2 * i, 2]
                + (Rb[k, 2] * bodies[1 + 2 * i, 3])
            )
        _com_acceleration(al, w, r, acc)
        fx, fy, fz, mx, my, mz = _body_wrench(bodies, 1 + 2 * i, Rb, w, al, acc, gravity)
        cx, cy, cz = cross(r[0], r[1], r[2], fx, fy, fz)
        MAx, MAy, MAz = mx + cx, my + cy, mz + cz
        # Rod: r = ρ n + R_c com, plus the sliding terms ρ̈ n + 2 ρ̇ ω × n.
        for k in range(3):
            r[k] = (
                rho * Rb[k, 2]
                + Rb[k, 0] * bodies[2 + 2 * i, 1]
                + (Rb[k, 1] * bodies[2 + 2 * i, 2] + Rb[k, 2] * bodies[2 + 2 * i, 3])
            )
        _com_acceleration(al, w, r, acc)
        wnx, wny, wnz = cross(w[0], w[1], w[2], nx, ny, nz)
        acc[0] += rdd * nx + 2.0 * rd * wnx
        acc[1] += rdd * ny + 2.0 * rd * wny
        acc[2] += rdd * nz + 2.0 * rd * wnz
        fx, fy, fz, mx, my, mz = _body_wrench(bodies, 2 + 2 * i, Rb, w, al, acc, gravity)
        cx, cy, cz = cross(r[0], r[1], r[2], fx, fy, fz)
        MAx += mx + cx
        MAy += my + cy
        MAz += mz + cz
        tau[6 + 3 * i] = x0x * MAx + x0y * MAy + x0z * MAz
        tau[7 + 3 * i] = y1x * MAx + y1y * MAy + y1z * MAz
        tau[8 + 3 * i] = nx * fx + ny * fy + nz * fz


@njit(cache=True)
def leg_forces(p, R, W, Wd, ext, has_ext, geo, bodies, gravity, lw, q, v, a, jinv, work, tau, out):
    """The closed chain's leg forces out (6,) N (positive = extension) that give Ẇ at (p, R, W)
    with the external wrench ``ext`` [F, M about C] on the platform (when ``has_ext``): the
    inverse dynamics of ``closed_chain.ClosedChainModel`` (``kinematics`` order 2, ``tree_forces``
    in place of ``pin.rnea``, ``project_tree_forces``), in compiled code. Returns a status."""
    st = kinematics(2, p, R, W, Wd, geo, lw, q, v, a, jinv, ROTATION_TOLERANCE)
    if st != OK:
        return st
    tree_forces(R, W, Wd, geo, lw, q, v, a, bodies, gravity, work, tau)
    return project_tree_forces(R, tau, ext, has_ext, geo, lw, jinv, out)
