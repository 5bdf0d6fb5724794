"""Compiled (numba) kernels of the closed-chain model and the plant integrators.

Small-array numpy calls cost 1-20 µs each on this machine (``np.cross`` of two 3-vectors: 20 µs),
so the per-tick arithmetic around the Pinocchio calls is written as scalar loops compiled once
(``cache=True``: the first import compiles, later processes load the cache). Inside kernels every
3x3/6x6 product and solve is written by hand (numba's ``@`` needs scipy's BLAS; DESIGN.md).

Kernels return an integer status (``OK`` or an ``ERR_*`` code) instead of raising, and write into
caller-owned arrays; ``model.py`` turns codes into exceptions. Conventions as in ``model.py``.

Packed per-leg arrays (one row per leg):
``geo`` (6, 15): A_i (0:3, base frame), b_i (3:6, platform frame), R0_i row-major (6:15).
``lw`` (6, 24): work values of the last kinematics call, see the ``LW_*`` offsets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK = 0
ERR_POSE_NONFINITE = 1
ERR_NOT_ROTATION = 2
ERR_REFLECTION = 3
ERR_LEG_LENGTH = 4
ERR_GIMBAL_LOCK = 5
ERR_TWIST_NONFINITE = 6
ERR_ACCEL_NONFINITE = 7
ERR_SINGULAR = 8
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
PIVOT_TOLERANCE = 1e-12
"""Relative pivot below which a 6x6 solve is declared singular."""


@njit(cache=True)
def solve6(A, b, x):
    """Solve A x = b, A (6, 6) and b (6,) not modified, by Gaussian elimination with partial
    pivoting. Returns OK or ERR_SINGULAR."""
    M = np.empty((6, 7))
    scale = 0.0
    for r in range(6):
        for c in range(6):
            M[r, c] = A[r, c]
            scale = max(scale, abs(A[r, c]))
        M[r, 6] = b[r]
    if not scale > 0.0:
        return ERR_SINGULAR
    for k in range(6):
        piv = k
        best = abs(M[k, k])
        for r in range(k + 1, 6):
            if abs(M[r, k]) > best:
                best = abs(M[r, k])
                piv = r
        if not best > PIVOT_TOLERANCE * scale:
            return ERR_SINGULAR
        if piv != k:
            for c in range(k, 7):
                tmp = M[k, c]
                M[k, c] = M[piv, c]
                M[piv, c] = tmp
        inv = 1.0 / M[k, k]
        for r in range(k + 1, 6):
            f = M[r, k] * inv
            if f != 0.0:
                for c in range(k, 7):
                    M[r, c] -= f * M[k, c]
    for k in range(5, -1, -1):
        s = M[k, 6]
        for c in range(k + 1, 6):
            s -= M[k, c] * x[c]
        x[k] = s / M[k, k]
    return OK


@njit(cache=True)
def quaternion_from_matrix(R, out, offset):
    """Unit quaternion (x, y, z, w), w >= 0, of R into out[offset:offset + 4] (Shepperd)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x = (R[2, 1] - R[1, 2]) / s
        y = (R[0, 2] - R[2, 0]) / s
        z = (R[1, 0] - R[0, 1]) / s
        w = 0.25 * s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        x = 0.25 * s
        y = (R[0, 1] + R[1, 0]) / s
        z = (R[0, 2] + R[2, 0]) / s
        w = (R[2, 1] - R[1, 2]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        x = (R[0, 1] + R[1, 0]) / s
        y = 0.25 * s
        z = (R[1, 2] + R[2, 1]) / s
        w = (R[0, 2] - R[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        x = (R[0, 2] + R[2, 0]) / s
        y = (R[1, 2] + R[2, 1]) / s
        z = 0.25 * s
        w = (R[1, 0] - R[0, 1]) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    nrm = math.sqrt(x * x + y * y + z * z + w * w)
    out[offset] = x / nrm
    out[offset + 1] = y / nrm
    out[offset + 2] = z / nrm
    out[offset + 3] = w / nrm


@njit(cache=True)
def exp_left(xi, R, out):
    """out = exp(hat(xi)) R (3, 3): rotate R by the base-frame rotation vector xi (Rodrigues).

    ``out`` may be ``R``.
    """
    t2 = xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2]
    if t2 < 1e-16:
        s = 1.0 - t2 / 6.0
        c = 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        s = math.sin(t) / t
        c = (1.0 - math.cos(t)) / t2
    x, y, z = xi[0], xi[1], xi[2]
    # E = I + s K + c K², K = hat(xi)
    E = np.empty((3, 3))
    E[0, 0] = 1.0 - c * (y * y + z * z)
    E[1, 1] = 1.0 - c * (x * x + z * z)
    E[2, 2] = 1.0 - c * (x * x + y * y)
    E[0, 1] = -s * z + c * x * y
    E[1, 0] = s * z + c * x * y
    E[0, 2] = s * y + c * x * z
    E[2, 0] = -s * y + c * x * z
    E[1, 2] = -s * x + c * y * z
    E[2, 1] = s * x + c * y * z
    tmp = np.empty((3, 3))
    for r in range(3):
        for k in range(3):
            tmp[r, k] = E[r, 0] * R[0, k] + E[r, 1] * R[1, k] + E[r, 2] * R[2, k]
    for r in range(3):
        for k in range(3):
            out[r, k] = tmp[r, k]


@njit(cache=True)
def check_rotation(p, R, tol):
    s = p[0] + p[1] + p[2]
    for r in range(3):
        for c in range(3):
            s += R[r, c]
    if not math.isfinite(s):
        return ERR_POSE_NONFINITE
    err = 0.0
    for r in range(3):
        for c in range(3):
            d = R[0, r] * R[0, c] + R[1, r] * R[1, c] + R[2, r] * R[2, c]
            if r == c:
                d -= 1.0
            err = max(err, abs(d))
    if not err < tol:
        return ERR_NOT_ROTATION
    det = (
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )
    if det < 0.0:
        return ERR_REFLECTION
    return OK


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
        arm = np.empty(3)
        lv = np.empty(3)
        for r in range(3):
            arm[r] = R[r, 0] * geo[i, 3] + R[r, 1] * geo[i, 4] + R[r, 2] * geo[i, 5]
            lv[r] = p[r] + arm[r] - geo[i, r]
        rho = math.sqrt(lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2])
        if not rho > MIN_LEG_LENGTH:
            return ERR_LEG_LENGTH
        n0, n1, n2 = lv[0] / rho, lv[1] / rho, lv[2] / rho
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
        jinv[i, 0] = n0
        jinv[i, 1] = n1
        jinv[i, 2] = n2
        jinv[i, 3] = arm[1] * n2 - arm[2] * n1  # CB_i × n_i (Merlet eq. 5.30)
        jinv[i, 4] = arm[2] * n0 - arm[0] * n2
        jinv[i, 5] = arm[0] * n1 - arm[1] * n0
        lw[i, LW_ARM] = arm[0]
        lw[i, LW_ARM + 1] = arm[1]
        lw[i, LW_ARM + 2] = arm[2]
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
    a[0] -= v[4] * v[2] - v[5] * v[1]
    a[1] -= v[5] * v[0] - v[3] * v[2]
    a[2] -= v[3] * v[1] - v[4] * v[0]
    for i in range(6):
        ax, ay, az = lw[i, LW_ARM], lw[i, LW_ARM + 1], lw[i, LW_ARM + 2]
        n0, n1, n2 = lw[i, LW_N], lw[i, LW_N + 1], lw[i, LW_N + 2]
        rho, rhod = lw[i, LW_RHO], lw[i, LW_RHOD]
        # Ω × CB, then a_B = a_C + α × CB + Ω × (Ω × CB)
        wx = W[4] * az - W[5] * ay
        wy = W[5] * ax - W[3] * az
        wz = W[3] * ay - W[4] * ax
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
        g[k, 0] = p0
        g[k, 1] = p1
        g[k, 2] = p2
        g[k, 3] = ay * p2 - az * p1
        g[k, 4] = az * p0 - ax * p2
        g[k, 5] = ax * p1 - ay * p0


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
def _log_cosh(x):
    """log cosh x without cancellation near 0 (log1p(2 sinh²(x/2))) or overflow for large x."""
    ax = abs(x)
    if ax < 1.0:
        s = math.sinh(0.5 * ax)
        return math.log1p(2.0 * s * s)
    return ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0)


@njit(cache=True)
def _friction_objective(W, W0, MW, jinv, dt, viscous, coulomb, v_reg):
    """Φ(W) = ½ (W − W0)ᵀ M_W (W − W0) + dt Σ ψ_i(j_i·W), ψ = ½ b u² + F_c v_c log cosh(u/v_c)."""
    phi = 0.0
    for r in range(6):
        s = 0.0
        for c in range(6):
            s += MW[r, c] * (W[c] - W0[c])
        phi += 0.5 * (W[r] - W0[r]) * s
    for i in range(6):
        u = 0.0
        for c in range(6):
            u += jinv[i, c] * W[c]
        phi += dt * (0.5 * viscous[i] * u * u + coulomb[i] * v_reg * _log_cosh(u / v_reg))
    return phi


@njit(cache=True)
def friction_correction(dt, MW, jinv, W, viscous, coulomb, v_reg, W_out, f_out):
    """Backward-Euler friction over dt at a fixed pose, solved exactly (damped Newton).

    Leg friction f_fr(ρ̇) = −b ρ̇ − F_c tanh(ρ̇/v_c) (regularised Coulomb), ρ̇ = J⁻¹ W. The step
    M_W (W⁺ − W) = dt J⁻ᵀ f_fr(J⁻¹ W⁺) is the minimiser of the strictly convex Φ above (a
    proximal step), so it is stable for any dt and any v_c, and never adds kinetic energy
    (|W⁺|_M ≤ |W|_M). Newton with Armijo backtracking from W; at most 100 iterations.
    W_out (6,) = W⁺; f_out (6,) N = f_fr(J⁻¹ W⁺), the friction force over the step.
    """
    Wk = np.empty(6)
    for c in range(6):
        Wk[c] = W[c]
    H = np.empty((6, 6))
    grad = np.empty(6)
    step = np.empty(6)
    trial = np.empty(6)
    phi = _friction_objective(Wk, W, MW, jinv, dt, viscous, coulomb, v_reg)
    ke = 0.0
    for r in range(6):
        for c in range(6):
            ke += 0.5 * W[r] * MW[r, c] * W[c]
    tol = 1e-22 * (abs(phi) + ke) + 1e-300
    for _ in range(100):
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += MW[r, c] * (Wk[c] - W[c])
                H[r, c] = MW[r, c]
            grad[r] = s
        for i in range(6):
            u = 0.0
            for c in range(6):
                u += jinv[i, c] * Wk[c]
            th = math.tanh(u / v_reg)
            d1 = dt * (viscous[i] * u + coulomb[i] * th)  # dt ψ'
            d2 = dt * (viscous[i] + coulomb[i] / v_reg * (1.0 - th * th))  # dt ψ''
            for r in range(6):
                grad[r] += d1 * jinv[i, r]
                for c in range(6):
                    H[r, c] += d2 * jinv[i, r] * jinv[i, c]
        st = solve6(H, grad, step)
        if st != OK:
            return st
        dec = 0.0  # Newton decrement² = gradᵀ H⁻¹ grad
        big_step, big_w = 0.0, 0.0
        for r in range(6):
            dec += grad[r] * step[r]
            big_step = max(big_step, abs(step[r]))
            big_w = max(big_w, abs(Wk[r]), abs(W[r]))
        if dec <= tol or big_step <= 1e-13 * big_w:
            break
        t = 1.0
        accepted = False
        for _ls in range(40):
            for c in range(6):
                trial[c] = Wk[c] - t * step[c]
            phi_t = _friction_objective(trial, W, MW, jinv, dt, viscous, coulomb, v_reg)
            if phi_t <= phi - 0.25 * t * dec:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break  # at the rounding floor
        for c in range(6):
            Wk[c] = trial[c]
        phi = phi_t
    for c in range(6):
        W_out[c] = Wk[c]
    for i in range(6):
        u = 0.0
        for c in range(6):
            u += jinv[i, c] * Wk[c]
        f_out[i] = -viscous[i] * u - coulomb[i] * math.tanh(u / v_reg)
    return OK


@njit(cache=True)
def pose_update(dt, p, R, W, p_out, R_out):
    """p_out = p + dt V, R_out = exp(dt Ω) R (exact exponential map, base-frame Ω)."""
    for r in range(3):
        p_out[r] = p[r] + dt * W[r]
    xi = np.empty(3)
    for r in range(3):
        xi[r] = dt * W[3 + r]
    exp_left(xi, R, R_out)


@njit(cache=True)
def dexp_inv(xi, om, out):
    """out = dexp⁻¹_ξ(Ω) = Ω − ½ ξ × Ω + (1/12) ξ × (ξ × Ω) (RKMK, exact to O(|ξ|³))."""
    c0 = xi[1] * om[2] - xi[2] * om[1]
    c1 = xi[2] * om[0] - xi[0] * om[2]
    c2 = xi[0] * om[1] - xi[1] * om[0]
    d0 = xi[1] * c2 - xi[2] * c1
    d1 = xi[2] * c0 - xi[0] * c2
    d2 = xi[0] * c1 - xi[1] * c0
    out[0] = om[0] - 0.5 * c0 + d0 / 12.0
    out[1] = om[1] - 0.5 * c1 + d1 / 12.0
    out[2] = om[2] - 0.5 * c2 + d2 / 12.0


@njit(cache=True)
def rk_stage_state(h, p, R, W, K, s, ps, Rs, Ws, xis):
    """RKMK stage s state from stage s−1 slopes K[s−1] (12,) = [ṗ, ξ̇, Ẇ]: ξ_s = h K^ξ,
    R_s = exp(ξ_s) R, p_s = p + h K^p, W_s = W + h K^W (h = 0 for the first stage)."""
    for r in range(3):
        if s == 0:
            xis[r] = 0.0
            ps[r] = p[r]
        else:
            xis[r] = h * K[s - 1, 3 + r]
            ps[r] = p[r] + h * K[s - 1, r]
    for c in range(6):
        Ws[c] = W[c] if s == 0 else W[c] + h * K[s - 1, 6 + c]
    exp_left(xis, R, Rs)


@njit(cache=True)
def rk_stage_slopes(xis, Ws, Wds, K, s):
    """K[s] = [V_s, dexp⁻¹_{ξ_s}(Ω_s), Ẇ_s]."""
    om = np.empty(3)
    out = np.empty(3)
    for r in range(3):
        K[s, r] = Ws[r]
        om[r] = Ws[3 + r]
    dexp_inv(xis, om, out)
    for r in range(3):
        K[s, 3 + r] = out[r]
    for c in range(6):
        K[s, 6 + c] = Wds[c]


@njit(cache=True)
def rk4_finish(dt, p, R, W, K, p_out, R_out, W_out):
    """Combine the four RKMK4 slopes: y + dt/6 (K0 + 2 K1 + 2 K2 + K3) on (p, ξ, W)."""
    xi = np.empty(3)
    for r in range(3):
        p_out[r] = p[r] + dt / 6.0 * (K[0, r] + 2.0 * K[1, r] + 2.0 * K[2, r] + K[3, r])
        xi[r] = dt / 6.0 * (K[0, 3 + r] + 2.0 * K[1, 3 + r] + 2.0 * K[2, 3 + r] + K[3, 3 + r])
    for c in range(6):
        W_out[c] = W[c] + dt / 6.0 * (
            K[0, 6 + c] + 2.0 * K[1, 6 + c] + 2.0 * K[2, 6 + c] + K[3, 6 + c]
        )
    exp_left(xi, R, R_out)


@njit(cache=True)
def saturate(cmd, force_max, out):
    """out = clip(cmd, −force_max, force_max) (6,); ERR_FORCE_NONFINITE on NaN/Inf input."""
    s = 0.0
    for i in range(6):
        s += cmd[i]
    if not math.isfinite(s):
        return ERR_FORCE_NONFINITE
    for i in range(6):
        out[i] = min(force_max[i], max(-force_max[i], cmd[i]))
    return OK


@njit(cache=True)
def velocity_update(dt, W, Wd, out):
    """out = W + dt Ẇ (6,)."""
    for c in range(6):
        out[c] = W[c] + dt * Wd[c]
