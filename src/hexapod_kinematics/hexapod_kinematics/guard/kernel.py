"""Compiled (numba) guard kernels: every layer's margins at one pose, and their change bounds.

Why compiled: the guard runs on every reference at the control rate (target ≤ 50 µs per reference,
all layers). The numpy version of the same checks costs far more in per-call overhead than in
arithmetic (about 40 small-array numpy calls; see ``bench/bench_guard.py``, which measures both),
so the checks are written as scalar loops that numba compiles once (``cache=True``). No BLAS or
LAPACK is called in the kernels (DESIGN.md: numba's ``@`` needs scipy's BLAS): the one-sided
Jacobi SVD and the segment distances are written out here; the rotation check, the J⁻¹ rows, the
6×6 LU and its transposed solve, cross products and the exponential map are the shared ones of
``hexapod_kinematics.primitives``.

Layout. Every margin is one slot of a (K,) = (62,) float vector, in the guard's fixed layer order
(cheap and exact first); ``+inf`` marks a disabled check. Physical units, positive = inside:

==========  =====================  =================================  ======
slots       layer                  check                              unit
==========  =====================  =================================  ======
0           workspace              position (cylinder or box)         m
1           workspace              tilt                               rad
2           workspace              torsion                            rad
3..8        leg_stroke             length, leg 1..6                   m
9..14       joint_angle            base U joint, leg 1..6             rad
15..20      joint_angle            platform S joint, leg 1..6         rad
21..35      leg_interference       distance, 15 pairs (1,2) .. (5,6)  m
36          singularity            assembly_mode (signed σ_min)       1
37          singularity            conditioning (1/κ − stop)          1
38..43      singularity            static_force, leg 1..6             N
44..49      actuator_limits        velocity, leg 1..6                 m/s
50..55      actuator_limits        acceleration, leg 1..6             m/s²
56..61      actuator_limits        force, leg 1..6                    N
==========  =====================  =================================  ======

The configuration is one flat float vector ``cf`` (built by ``GuardConfig``) whose blocks sit at
the module-level offsets ``O_*`` below; numba freezes those ints as compile-time constants.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hexapod_kinematics.dynamics.kernels import GEO_SIZE, LW_SIZE
from hexapod_kinematics.dynamics.kernels import leg_forces as closed_chain_leg_forces
from hexapod_kinematics.primitives import (
    ERR_POSE_NONFINITE,
    OK,
    ROTATION_TOLERANCE,
    check_rotation,
    cross,
    exp_left,
    inverse_jacobian_row,
    lu_factor6,
    lu_solve6_transposed,
)

N_LEGS = 6
PAIRS = np.array([(i, j) for i in range(N_LEGS) for j in range(i + 1, N_LEGS)], dtype=np.int64)
N_PAIRS = PAIRS.shape[0]

# Margin slots.
I_POSITION = 0
I_TILT = 1
I_TORSION = 2
I_STROKE = 3
I_BASE_JOINT = 9
I_PLATFORM_JOINT = 15
I_PAIR = 21
I_ASSEMBLY = 36
I_CONDITIONING = 37
I_STATIC_FORCE = 38
I_VELOCITY = 44
I_ACCELERATION = 50
I_FORCE = 56
K = 62

# Auxiliary outputs (diagnostics and the inputs of the change bounds).
X_RHO = 0  # (6,) leg lengths, m
X_RHO_DOT = 6  # (6,) m/s
X_RHO_DDOT = 12  # (6,) m/s²
X_TAU_STATIC = 18  # (6,) N, leg forces holding gravity + external wrench
X_TAU_DYNAMIC = 24  # (6,) N, leg forces of the machine's dynamic model along the reference
X_DET = 30  # det J⁻¹, m³ (three columns of J⁻¹ are lengths)
X_DET_NORMALISED = 31  # det J_n⁻¹, dimensionless
X_SIGMA_MIN = 32
X_SIGMA_MAX = 33
X_INV_COND = 34  # 1/κ₂(J_n⁻¹)
X_TILT = 35  # rad
X_TORSION = 36  # rad, in (−π, π]
X_BASE_ANGLE = 37  # (6,) rad
X_PLATFORM_ANGLE = 43  # (6,) rad
X_DISTANCE = 49  # (15,) m, segment distances
X_BRAKE_TIME = 64  # s, duration of the braking profile from this state
X_BRAKE_DP = 65  # m, path length of C during that brake
X_BRAKE_DW = 66  # rad, rotation angle during that brake
N_AUX = 67

# Layer bits (the Symétrie-style validation bitmask uses the same bits).
B_WORKSPACE = 1
B_LEG_STROKE = 2
B_JOINT_ANGLE = 4
B_LEG_INTERFERENCE = 8
B_SINGULARITY = 16
B_ACTUATOR_LIMITS = 32
ALL_LAYERS = 63

# Status codes of ``evaluate_pose``.
S_OK = 0
S_NON_FINITE = 1
S_NOT_A_ROTATION = 2


# Blocks of ``work`` used by evaluate_pose's singularity and force layers (the rest is inline).
W_JN = 48  # (6, 6) J_n⁻¹, row-major
W_LU = 84  # (6, 6) its LU factors (primitives.lu_factor6)
W_F = 156  # (6,) right-hand side of a J_n⁻ᵀ solve, then its solution
W_UINV = 180  # (6,) 1/U_kk
# The closed chain's work arrays (dynamics.kernels.leg_forces), after runtime_check's 256..418.
W_LW = 448  # (6, LW_SIZE)
W_Q = W_LW + 6 * LW_SIZE  # (25,) tree configuration
W_V = W_Q + 25  # (24,)
W_A = W_V + 24  # (24,)
W_JINV = W_A + 24  # (6, 6) Merlet's J⁻¹
W_TAU = W_JINV + 36  # (24,) tree joint forces
W_SCRATCH = W_TAU + 24  # (32,)
W_OUT = W_SCRATCH + 32  # (6,) leg forces
W_ZERO = W_OUT + 6  # (6,) zeros (statics)
WORK_SIZE = W_ZERO + 6
LEG_GEO = GEO_SIZE  # the per-leg row of dynamics.kernels' ``geo``

_BLOCKS = (
    ('A', 18),
    ('B', 18),
    ('RHO_MIN', 6),
    ('RHO_MAX', 6),
    ('RB', 6),
    ('BASE_AXIS', 18),
    ('PLATFORM_AXIS', 18),
    ('BASE_HALF', 6),
    ('PLATFORM_HALF', 6),
    ('CLEARANCE', N_PAIRS),
    ('PAIR_ARM', N_PAIRS),
    ('WS_KIND', 1),
    ('WS', 6),
    ('TILT_MAX', 1),
    ('TORSION_MAX', 1),
    ('CHAR_LENGTH', 1),
    ('SIGN', 1),
    ('COND_STOP', 1),
    ('MASS', 1),
    ('COM', 3),
    ('GRAVITY', 3),
    ('F_EXT', 3),
    ('M_EXT', 3),
    ('INERTIA', 9),
    ('F_MAX', 6),
    ('V_MAX', 6),
    ('A_MAX', 6),
    ('DYNAMIC', 1),
    ('BRAKE_FRACTION', 1),
    ('STOP', K),
    ('FORCE_BOUND', 1),
    ('GRAVITY_MOMENT', 1),
    ('GEO', 6 * GEO_SIZE),
    ('BODIES', 13 * 13),
)
OFFSETS: dict[str, int] = {}
_o = 0
for _name, _size in _BLOCKS:
    OFFSETS[_name] = _o
    _o += _size
CF_SIZE = _o
del _o, _name, _size

O_A = OFFSETS['A']
O_B = OFFSETS['B']
O_RHO_MIN = OFFSETS['RHO_MIN']
O_RHO_MAX = OFFSETS['RHO_MAX']
O_RB = OFFSETS['RB']
O_BASE_AXIS = OFFSETS['BASE_AXIS']
O_PLATFORM_AXIS = OFFSETS['PLATFORM_AXIS']
O_BASE_HALF = OFFSETS['BASE_HALF']
O_PLATFORM_HALF = OFFSETS['PLATFORM_HALF']
O_CLEARANCE = OFFSETS['CLEARANCE']
O_PAIR_ARM = OFFSETS['PAIR_ARM']
O_WS_KIND = OFFSETS['WS_KIND']
O_WS = OFFSETS['WS']
O_TILT_MAX = OFFSETS['TILT_MAX']
O_TORSION_MAX = OFFSETS['TORSION_MAX']
O_CHAR_LENGTH = OFFSETS['CHAR_LENGTH']
O_SIGN = OFFSETS['SIGN']
O_COND_STOP = OFFSETS['COND_STOP']
O_MASS = OFFSETS['MASS']
O_COM = OFFSETS['COM']
O_GRAVITY = OFFSETS['GRAVITY']
O_F_EXT = OFFSETS['F_EXT']
O_M_EXT = OFFSETS['M_EXT']
O_INERTIA = OFFSETS['INERTIA']
O_F_MAX = OFFSETS['F_MAX']
O_V_MAX = OFFSETS['V_MAX']
O_A_MAX = OFFSETS['A_MAX']
O_DYNAMIC = OFFSETS['DYNAMIC']
O_BRAKE_FRACTION = OFFSETS['BRAKE_FRACTION']
O_STOP = OFFSETS['STOP']
O_FORCE_BOUND = OFFSETS['FORCE_BOUND']
O_GRAVITY_MOMENT = OFFSETS['GRAVITY_MOMENT']
O_GEO = OFFSETS['GEO']
O_BODIES = OFFSETS['BODIES']

WS_NONE = 0
WS_CYLINDER = 1
WS_BOX = 2

_INF = np.inf


@numba.njit(cache=True, nogil=True)
def _clamp01(x):
    if x < 0.0:
        return 0.0
    if x > 1.0:
        return 1.0
    return x


@numba.njit(cache=True, nogil=True)
def segment_distance(p1, q1, p2, q2):
    """Distance between segments [p1, q1] and [p2, q2] (each (3,)); Ericson, *Real-Time Collision
    Detection* §5.1.9 (digest seed-ch5-7 §4.7; the book gives no formula, seed L4579)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-300
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, nogil=True)
def _angle(ux, uy, uz, vx, vy, vz):
    """Angle between two vectors (need not be unit), accurate near 0 and π (atan2 form)."""
    cx, cy, cz = cross(ux, uy, uz, vx, vy, vz)
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ux * vx + uy * vy + uz * vz)


@numba.njit(cache=True, nogil=True)
def _singular_values_extremes(M, U):
    """(σ_min, σ_max) of the 6×6 ``M`` by one-sided (Hestenes) Jacobi; ``U`` is a (6, 6) scratch.

    Accurate in the relative sense for small singular values, unlike eigenvalues of MᵀM.
    """
    n = 6
    for i in range(n):
        for j in range(n):
            U[i, j] = M[i, j]
    for _sweep in range(60):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for k in range(n):
                    up = U[k, p]
                    uq = U[k, q]
                    alpha += up * up
                    beta += uq * uq
                    gamma += up * uq
                if gamma == 0.0 or abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(n):
                    up = U[k, p]
                    uq = U[k, q]
                    U[k, p] = c * up - s * uq
                    U[k, q] = s * up + c * uq
        if not rotated:
            break
    smin = _INF
    smax = 0.0
    for j in range(n):
        acc = 0.0
        for k in range(n):
            acc += U[k, j] * U[k, j]
        sv = math.sqrt(acc)
        smin = min(smin, sv)
        smax = max(smax, sv)
    return smin, smax


@numba.njit(cache=True, nogil=True)
def _leg_forces(cf, singular, work, iwork, aux, x_slot, m, m_slot):
    """Leg forces τ of J_n⁻ᵀ τ = f (f in work[W_F:], the LU of J_n⁻¹ in work[W_LU:]) into
    aux[x_slot:] and their margins F_max − |τ| into m[m_slot:]; +inf and −inf when singular."""
    if singular:
        for i in range(N_LEGS):
            aux[x_slot + i] = _INF
            m[m_slot + i] = -_INF
        return
    lu_solve6_transposed(work, W_LU, iwork, 0, work, W_UINV, work, W_F)
    for i in range(N_LEGS):
        aux[x_slot + i] = work[W_F + i]
        m[m_slot + i] = cf[O_F_MAX + i] - abs(work[W_F + i])


@numba.njit(cache=True, nogil=True)
def evaluate_pose(cf, p, R, W, Wd, enabled, want_rates, m, aux, work, iwork):
    """All margins at the pose (p (3,) m, R (3, 3)) with twist W (6,) and its derivative Wd (6,).

    ``enabled``: layer bits; ``want_rates``: evaluate the actuator layer's velocity, acceleration
    and dynamic force (else +inf there). Fills ``m`` (K,) and ``aux`` (N_AUX,); returns a status.
    """
    for k in range(K):
        m[k] = _INF
    for k in range(N_AUX):
        aux[k] = 0.0
    # Input sanity (digest §7.1 item 0): finite numbers, a proper rotation (non-finite first).
    pose = check_rotation(p, R, ROTATION_TOLERANCE)
    if pose == ERR_POSE_NONFINITE:
        return S_NON_FINITE
    if want_rates:
        for r in range(6):
            if not (math.isfinite(W[r]) and math.isfinite(Wd[r])):
                return S_NON_FINITE
    if pose != OK:  # not orthonormal, or a reflection
        return S_NOT_A_ROTATION

    b = work[0:18].reshape((6, 3))  # CB_i = R b_i, base frame
    n = work[18:36].reshape((6, 3))  # unit leg directions
    rho = aux[X_RHO : X_RHO + 6]
    for i in range(N_LEGS):
        for r in range(3):
            b[i, r] = (
                R[r, 0] * cf[O_B + 3 * i]
                + R[r, 1] * cf[O_B + 3 * i + 1]
                + R[r, 2] * cf[O_B + 3 * i + 2]
            )
        lx = p[0] + b[i, 0] - cf[O_A + 3 * i]
        ly = p[1] + b[i, 1] - cf[O_A + 3 * i + 1]
        lz = p[2] + b[i, 2] - cf[O_A + 3 * i + 2]
        length = math.sqrt(lx * lx + ly * ly + lz * lz)  # Merlet eq. 3.10
        rho[i] = length
        if length > 0.0:
            n[i, 0] = lx / length
            n[i, 1] = ly / length
            n[i, 2] = lz / length
        else:
            n[i, 0] = 0.0
            n[i, 1] = 0.0
            n[i, 2] = 0.0

    # Tilt and torsion (Bonev, R = Rz(φ) Ry(θ) Rz(σ − φ), digest §4.2 with the −φ restored):
    # tilt θ = angle(R e_z, e_z); torsion σ = 2 atan2(q_z, q_w) = atan2(r21 − r12, r11 + r22).
    tilt = math.atan2(math.sqrt(R[0, 2] * R[0, 2] + R[1, 2] * R[1, 2]), R[2, 2])
    torsion = math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])
    aux[X_TILT] = tilt
    aux[X_TORSION] = torsion

    # 1. User workspace.
    if enabled & B_WORKSPACE:
        kind = int(cf[O_WS_KIND])
        if kind == WS_CYLINDER:
            dx = p[0] - cf[O_WS]
            dy = p[1] - cf[O_WS + 1]
            mm = cf[O_WS + 2] - math.sqrt(dx * dx + dy * dy)
            mm = min(mm, p[2] - cf[O_WS + 3])
            m[I_POSITION] = min(mm, cf[O_WS + 4] - p[2])
        elif kind == WS_BOX:
            mm = _INF
            for r in range(3):
                mm = min(mm, p[r] - cf[O_WS + r], cf[O_WS + 3 + r] - p[r])
            m[I_POSITION] = mm
        m[I_TILT] = cf[O_TILT_MAX] - tilt
        m[I_TORSION] = cf[O_TORSION_MAX] - abs(torsion)

    # 2. Leg stroke.
    if enabled & B_LEG_STROKE:
        for i in range(N_LEGS):
            m[I_STROKE + i] = min(rho[i] - cf[O_RHO_MIN + i], cf[O_RHO_MAX + i] - rho[i])

    # 3. Passive joints, cone model (digest §4.6): base U: angle(n_i, a_i); platform S:
    # angle(−n_i, R m_i), with m_i in the platform frame.
    if enabled & B_JOINT_ANGLE:
        for i in range(N_LEGS):
            ax = cf[O_BASE_AXIS + 3 * i]
            ay = cf[O_BASE_AXIS + 3 * i + 1]
            az = cf[O_BASE_AXIS + 3 * i + 2]
            ang = _angle(n[i, 0], n[i, 1], n[i, 2], ax, ay, az)
            aux[X_BASE_ANGLE + i] = ang
            m[I_BASE_JOINT + i] = cf[O_BASE_HALF + i] - ang
            mx = cf[O_PLATFORM_AXIS + 3 * i]
            my = cf[O_PLATFORM_AXIS + 3 * i + 1]
            mz = cf[O_PLATFORM_AXIS + 3 * i + 2]
            wx = R[0, 0] * mx + R[0, 1] * my + R[0, 2] * mz
            wy = R[1, 0] * mx + R[1, 1] * my + R[1, 2] * mz
            wz = R[2, 0] * mx + R[2, 1] * my + R[2, 2] * mz
            ang = _angle(-n[i, 0], -n[i, 1], -n[i, 2], wx, wy, wz)
            aux[X_PLATFORM_ANGLE + i] = ang
            m[I_PLATFORM_JOINT + i] = cf[O_PLATFORM_HALF + i] - ang

    # 4. Leg-leg interference: segment A_iB_i to segment A_jB_j, minus r_i + r_j (seed L4577).
    if enabled & B_LEG_INTERFERENCE:
        q1 = work[36:39]
        q2 = work[39:42]
        for k in range(N_PAIRS):
            clearance = cf[O_CLEARANCE + k]
            if clearance == -_INF:
                continue  # pair excluded (legs sharing a joint)
            i = PAIRS[k, 0]
            j = PAIRS[k, 1]
            for r in range(3):
                q1[r] = p[r] + b[i, r]
                q2[r] = p[r] + b[j, r]
            d = segment_distance(
                cf[O_A + 3 * i : O_A + 3 * i + 3], q1, cf[O_A + 3 * j : O_A + 3 * j + 3], q2
            )
            aux[X_DISTANCE + k] = d
            m[I_PAIR + k] = d - clearance

    need_jacobian = (enabled & (B_SINGULARITY | B_ACTUATOR_LIMITS)) != 0
    if not need_jacobian:
        return S_OK

    # 5. Singularity. J_n⁻¹: rows [n_i, (CB_i × n_i)/L] (Merlet eq. 5.30, rotation columns divided
    # by the characteristic length L, see GuardConfig): dimensionless, maps [V, LΩ] to ρ̇.
    L = cf[O_CHAR_LENGTH]
    Jn = work[W_JN : W_JN + 36].reshape((6, 6))
    U = work[120:156].reshape((6, 6))
    f = work[W_F : W_F + 6]  # right-hand side, then (solved in place) the leg forces
    for i in range(N_LEGS):
        j0, j1, j2, j3, j4, j5 = inverse_jacobian_row(
            b[i, 0], b[i, 1], b[i, 2], n[i, 0], n[i, 1], n[i, 2]
        )
        Jn[i, 0] = j0
        Jn[i, 1] = j1
        Jn[i, 2] = j2
        Jn[i, 3] = j3 / L
        Jn[i, 4] = j4 / L
        Jn[i, 5] = j5 / L
    for k in range(36):
        work[W_LU + k] = work[W_JN + k]
    sign, umin, _ = lu_factor6(work, W_LU, iwork, 0, work, W_UINV)
    det_n = 0.0
    if umin > 0.0:  # no zero pivot: det = sign · Π |U_kk| (the product in pivot order)
        det_n = 1.0
        for k in range(N_LEGS):
            det_n *= work[W_LU + 7 * k]
        det_n = sign * abs(det_n)
    smin, smax = _singular_values_extremes(Jn, U)
    aux[X_DET_NORMALISED] = det_n
    aux[X_DET] = det_n * L * L * L
    aux[X_SIGMA_MIN] = smin
    aux[X_SIGMA_MAX] = smax
    inv_cond = smin / smax if smax > 0.0 else 0.0
    aux[X_INV_COND] = inv_cond
    singular = det_n == 0.0

    # Platform COM arm r = R c (base frame) and the gravity force m g.
    mass = cf[O_MASS]
    rx = R[0, 0] * cf[O_COM] + R[0, 1] * cf[O_COM + 1] + R[0, 2] * cf[O_COM + 2]
    ry = R[1, 0] * cf[O_COM] + R[1, 1] * cf[O_COM + 1] + R[1, 2] * cf[O_COM + 2]
    rz = R[2, 0] * cf[O_COM] + R[2, 1] * cf[O_COM + 1] + R[2, 2] * cf[O_COM + 2]
    gx = mass * cf[O_GRAVITY]
    gy = mass * cf[O_GRAVITY + 1]
    gz = mass * cf[O_GRAVITY + 2]
    fex = cf[O_F_EXT]
    fey = cf[O_F_EXT + 1]
    fez = cf[O_F_EXT + 2]
    mex = cf[O_M_EXT]
    mey = cf[O_M_EXT + 1]
    mez = cf[O_M_EXT + 2]

    if enabled & B_SINGULARITY:
        sgn = 1.0 if det_n > 0.0 else (-1.0 if det_n < 0.0 else 0.0)
        # Signed σ_min: continuous, 0 exactly where det changes sign; < 0 in the other aspect.
        m[I_ASSEMBLY] = cf[O_SIGN] * sgn * smin if not singular else -(smin + 1e-300)
        m[I_CONDITIONING] = inv_cond - cf[O_COND_STOP]
        # Statics (Merlet eq. 8.2): the legs hold gravity and the external wrench, J⁻ᵀ τ = 𝓕_legs
        # with 𝓕_legs = −[m g + F_ext, r × m g + M_ext]; normalised: J_n⁻ᵀ τ = [F, M / L].
        f[0] = -(gx + fex)
        f[1] = -(gy + fey)
        f[2] = -(gz + fez)
        cx, cy, cz = cross(rx, ry, rz, gx, gy, gz)
        f[3] = -(cx + mex) / L
        f[4] = -(cy + mey) / L
        f[5] = -(cz + mez) / L
        _leg_forces(cf, singular, work, iwork, aux, X_TAU_STATIC, m, I_STATIC_FORCE)

    if not (want_rates and (enabled & B_ACTUATOR_LIMITS)):
        return S_OK

    # 6. Leg velocity, acceleration and force along the reference.
    Vx, Vy, Vz, Ox, Oy, Oz = W[0], W[1], W[2], W[3], W[4], W[5]
    ax_, ay_, az_, Ax, Ay, Az = Wd[0], Wd[1], Wd[2], Wd[3], Wd[4], Wd[5]
    for i in range(N_LEGS):
        bx, by, bz = b[i, 0], b[i, 1], b[i, 2]
        # v_B = V + Ω × b
        vbx = Vx + Oy * bz - Oz * by
        vby = Vy + Oz * bx - Ox * bz
        vbz = Vz + Ox * by - Oy * bx
        rd = n[i, 0] * vbx + n[i, 1] * vby + n[i, 2] * vbz  # ρ̇ = J⁻¹ W, Merlet eq. 5.40
        # a_B = a_C + α × b + Ω × (Ω × b); ρ̈ = n·a_B + (‖v_B‖² − ρ̇²)/ρ (digest §1.7, the
        # corrected form of Merlet eq. 5.51)
        wbx, wby, wbz = cross(Ox, Oy, Oz, bx, by, bz)
        abx = ax_ + Ay * bz - Az * by + Oy * wbz - Oz * wby
        aby = ay_ + Az * bx - Ax * bz + Oz * wbx - Ox * wbz
        abz = az_ + Ax * by - Ay * bx + Ox * wby - Oy * wbx
        rdd = n[i, 0] * abx + n[i, 1] * aby + n[i, 2] * abz
        if rho[i] > 0.0:
            rdd += (vbx * vbx + vby * vby + vbz * vbz - rd * rd) / rho[i]
        aux[X_RHO_DOT + i] = rd
        aux[X_RHO_DDOT + i] = rdd
        m[I_VELOCITY + i] = cf[O_V_MAX + i] - abs(rd)
        m[I_ACCELERATION + i] = cf[O_A_MAX + i] - abs(rdd)

    # The machine's dynamics: the closed chain of hexapod_kinematics.dynamics (the platform with
    # its payload and every leg's cylinder and rod), the model the controller computes with and
    # the plant integrates (dynamics.kernels.leg_forces: the closed-form joint motion, the tree's
    # Newton-Euler, the projection on the legs by virtual power); statics only without
    # ``dynamic_force``.
    if cf[O_DYNAMIC] != 0.0:
        Wk, Wdk = W, Wd
    else:
        Wk = work[W_ZERO : W_ZERO + 6]
        Wdk = Wk
        for r in range(6):
            Wk[r] = 0.0
    st = closed_chain_leg_forces(
        p, R, Wk, Wdk, cf[O_F_EXT : O_F_EXT + 6], True,
        cf[O_GEO : O_GEO + 6 * LEG_GEO].reshape((6, LEG_GEO)),
        cf[O_BODIES : O_BODIES + 13 * 13].reshape((13, 13)),
        cf[O_GRAVITY : O_GRAVITY + 3],
        work[W_LW : W_LW + 6 * LW_SIZE].reshape((6, LW_SIZE)),
        work[W_Q : W_Q + 25], work[W_V : W_V + 24], work[W_A : W_A + 24],
        work[W_JINV : W_JINV + 36].reshape((6, 6)), work[W_SCRATCH : W_SCRATCH + 32],
        work[W_TAU : W_TAU + 24], work[W_OUT : W_OUT + 6],
    )  # fmt: skip
    if singular or st != OK:
        for i in range(N_LEGS):
            aux[X_TAU_DYNAMIC + i] = _INF
            m[I_FORCE + i] = -_INF
        return S_OK
    for i in range(N_LEGS):
        tau = work[W_OUT + i]
        aux[X_TAU_DYNAMIC + i] = tau
        m[I_FORCE + i] = cf[O_F_MAX + i] - abs(tau)
    return S_OK


@numba.njit(cache=True, nogil=True)
def change_bound(cf, enabled, dp, dw, rho_sum, tilt_sum, sig_sum, div, out):
    """Largest possible change of every margin along any motion in which C travels at most ``dp``
    metres and the platform turns through at most ``dw`` radians (∫‖V_C‖dt ≤ dp, ∫‖Ω‖dt ≤ dw).

    Local quantities enter as lower/upper bounds along the motion, x_lo = (x_sum − Δx)/div:
    ``div = 1`` with x_sum the value at the start (runtime braking), ``div = 2`` with x_sum the sum
    of both end values (the two-sided bound of a validation interval). Fills ``out`` (K,); +inf
    where no bound holds (the actuator layer: it depends on jerk, not on the speed bound).
    The derivations are in ``hexapod_kinematics.guard.layers`` (module docstring).
    """
    for k in range(K):
        out[k] = _INF
    L = cf[O_CHAR_LENGTH]
    # Workspace: |d(position margin)/dt| ≤ ‖V‖; |d tilt/dt| ≤ ‖Ω‖;
    # |d torsion/dt| ≤ ‖Ω‖ / cos(θ/2) (θ the tilt, bounded above along the motion).
    out[I_POSITION] = dp
    out[I_TILT] = dw
    tilt_hi = (tilt_sum + dw) / div
    if tilt_hi < math.pi - 1e-9:
        out[I_TORSION] = dw / math.cos(0.5 * tilt_hi)
    # Stroke and the leg-length lower bound along the motion: |ρ̇_i| ≤ ‖V‖ + ‖Ω‖ |CB_i|.
    all_rho_positive = True
    sum_a2 = 0.0
    sum_b2 = 0.0
    for i in range(N_LEGS):
        rb = cf[O_RB + i]
        drho = dp + rb * dw
        out[I_STROKE + i] = drho
        rho_lo = (rho_sum[i] - drho) / div
        if rho_lo > 0.0:
            # Joints: |ṅ| ≤ ‖v_B‖/ρ; the platform joint also turns with the platform (+‖Ω‖).
            out[I_BASE_JOINT + i] = drho / rho_lo
            out[I_PLATFORM_JOINT + i] = drho / rho_lo + dw
            c = math.sqrt(1.0 + (rb / L) ** 2)
            sum_a2 += (c / rho_lo) ** 2
            sum_b2 += (rb * c / rho_lo + rb / L) ** 2
        else:
            all_rho_positive = False
    # Interference: the closest points move relative to each other at ≤ ‖V‖ + ‖Ω‖ · max(|b_i|,
    # |b_j|, |b_i − b_j|) (the points of leg i move at s·v_B,i, s ∈ [0, 1]).
    for k in range(N_PAIRS):
        out[I_PAIR + k] = dp + cf[O_PAIR_ARM + k] * dw
    if all_rho_positive:
        # σ_min(J_n⁻¹) (Weyl): |σ̇| ≤ ‖d/dt J_n⁻¹‖_F ≤ ‖α‖ ‖V‖ + ‖β‖ ‖Ω‖ (Minkowski).
        dsig = math.sqrt(sum_a2) * dp + math.sqrt(sum_b2) * dw
        out[I_ASSEMBLY] = dsig
        # 1/κ = σ_min/σ_max with σ_max ≥ ‖J_n⁻¹‖_F/√6 ≥ 1: |d(1/κ)/dt| ≤ 2 |σ̇|_max.
        out[I_CONDITIONING] = 2.0 * dsig
        s_lo = (sig_sum - dsig) / div
        if s_lo > 0.0:
            # τ = N⁻¹ f, N = J_n⁻ᵀ: |τ̇| ≤ (‖ḟ‖ + ‖Ṅ‖ ‖f‖/σ)/σ, ‖ḟ‖ ≤ ‖Ω‖ m|g||c|/L.
            df = (dw * cf[O_GRAVITY_MOMENT] + dsig * cf[O_FORCE_BOUND] / s_lo) / s_lo
            for i in range(N_LEGS):
                out[I_STATIC_FORCE + i] = df


@numba.njit(cache=True, nogil=True)
def brake_time(cf, W):
    """Duration T of the guard's braking profile from the twist W (6,): W(τ) = (1 − τ/T) W.

    Along it every leg point moves at ≤ u_i = ‖V‖ + ‖Ω‖ |CB_i| and
    |ρ̈_i| ≤ u_i/T + ‖Ω‖² |CB_i| + u_i²/ρ_min,i (the ρ̈ formula of digest §1.7 with σ̇ ≤ 1,
    |σ̈| = 1/T), so T = max_i u_i / (η a_max,i − ‖Ω‖² |CB_i| − u_i²/ρ_min,i) keeps
    |ρ̈_i| ≤ η a_max,i. Returns +inf if the centripetal terms alone exceed η a_max.
    """
    V = math.sqrt(W[0] * W[0] + W[1] * W[1] + W[2] * W[2])
    Om = math.sqrt(W[3] * W[3] + W[4] * W[4] + W[5] * W[5])
    eta = cf[O_BRAKE_FRACTION]
    T = 0.0
    for i in range(N_LEGS):
        rb = cf[O_RB + i]
        u = V + Om * rb
        if u <= 0.0:
            continue
        den = eta * cf[O_A_MAX + i] - Om * Om * rb - u * u / cf[O_RHO_MIN + i]
        if den <= 0.0:
            return _INF
        T = max(T, u / den)
    return T


@numba.njit(cache=True, nogil=True)
def runtime_check(cf, p, R, W, Wd, enabled, m, aux, band, work, iwork, iout):
    """One reference for the runtime guard: margins, braking profile, braking band.

    The brake from this state follows the screw p(σ) = p + σ V, R(σ) = exp(σ Ω^) R for
    σ ∈ [0, S], S = T/2 (runtime.py). Each margin is then bounded below along it by the two-sided
    bound (m(0) + m(S) − change)/2, ``change`` from ``change_bound`` over (‖V‖S, ‖Ω‖S) with the
    end pose evaluated too (so moving away from a limit is not mistaken for approaching it).
    ``band[k]`` = m[k] − that lower bound: how much margin k may lose while braking. A reference
    with m ≥ stop + band can always be brought to rest inside the limits.
    ``iout``: [status, first slot with m < stop (or −1), first slot with m < stop + band (or −1)].
    """
    status = evaluate_pose(cf, p, R, W, Wd, enabled, True, m, aux, work, iwork)
    iout[0] = status
    iout[1] = -1
    iout[2] = -1
    if status != S_OK:
        return status
    T = brake_time(cf, W)
    V = math.sqrt(W[0] * W[0] + W[1] * W[1] + W[2] * W[2])
    Om = math.sqrt(W[3] * W[3] + W[4] * W[4] + W[5] * W[5])
    S = 0.5 * T
    dp = V * S if V > 0.0 else 0.0
    dw = Om * S if Om > 0.0 else 0.0
    aux[X_BRAKE_TIME] = T
    aux[X_BRAKE_DP] = dp
    aux[X_BRAKE_DW] = dw
    if dp == 0.0 and dw == 0.0:
        for k in range(K):
            band[k] = 0.0
    elif not (math.isfinite(dp) and math.isfinite(dw)):
        for k in range(K):
            band[k] = _INF
    else:
        m_end = work[256 : 256 + K]
        aux_end = work[320 : 320 + N_AUX]
        R_end = work[400:409].reshape((3, 3))
        p_end = work[409:412]
        rho_sum = work[412:418]
        for r in range(3):
            p_end[r] = p[r] + W[r] * S
        exp_left(W[3] * S, W[4] * S, W[5] * S, R, R_end)
        evaluate_pose(cf, p_end, R_end, W, Wd, enabled, False, m_end, aux_end, work, iwork)
        for i in range(N_LEGS):
            rho_sum[i] = aux[X_RHO + i] + aux_end[X_RHO + i]
        change_bound(
            cf,
            enabled,
            dp,
            dw,
            rho_sum,
            aux[X_TILT] + aux_end[X_TILT],
            aux[X_SIGMA_MIN] + aux_end[X_SIGMA_MIN],
            2.0,
            band,
        )
        for k in range(I_VELOCITY):
            if m[k] == _INF or m_end[k] == _INF:
                band[k] = 0.0
            else:
                band[k] = m[k] - 0.5 * (m[k] + m_end[k] - band[k])
    for k in range(I_VELOCITY, K):
        band[k] = 0.0  # the reference itself must satisfy them; the brake does by construction
    for k in range(K):
        thr = cf[O_STOP + k]
        if iout[1] < 0 and m[k] < thr:
            iout[1] = k
        if iout[2] < 0 and m[k] != _INF and m[k] < thr + band[k]:
            iout[2] = k
    return status


@numba.njit(cache=True, nogil=True)
def evaluate_batch(cf, P, Rs, Ws, Wds, enabled, want_rates, M, AUX, work, iwork, status):
    """``evaluate_pose`` over N poses: P (N, 3), Rs (N, 3, 3), Ws, Wds (N, 6) → M (N, K), AUX."""
    for j in range(P.shape[0]):
        status[j] = evaluate_pose(
            cf, P[j], Rs[j], Ws[j], Wds[j], enabled, want_rates, M[j], AUX[j], work, iwork
        )


@numba.njit(cache=True, nogil=True)
def interval_lower_bounds(cf, enabled, v_bar, w_bar, T, M, AUX, LB, scratch):
    """Certified lower bound of every margin on each interval [T[j], T[j+1]] of a path whose speeds
    are bounded by (v_bar m/s, w_bar rad/s): LB[j] = (M[j] + M[j+1] − change)/2, where ``change``
    is ``change_bound`` over a motion of length (v_bar Δt, w_bar Δt). The minimum of an L-Lipschitz
    function with end values m₀, m₁ on an interval of length Δt is ≥ (m₀ + m₁ − L Δt)/2.

    Slots without a bound (actuator layer) get min(M[j], M[j+1]): a sample value, no guarantee.
    """
    rho_sum = scratch[0:6]
    change = scratch[6 : 6 + K]
    for j in range(T.shape[0] - 1):
        dt = T[j + 1] - T[j]
        for i in range(N_LEGS):
            rho_sum[i] = AUX[j, X_RHO + i] + AUX[j + 1, X_RHO + i]
        change_bound(
            cf,
            enabled,
            v_bar * dt,
            w_bar * dt,
            rho_sum,
            AUX[j, X_TILT] + AUX[j + 1, X_TILT],
            AUX[j, X_SIGMA_MIN] + AUX[j + 1, X_SIGMA_MIN],
            2.0,
            change,
        )
        for k in range(K):
            a = M[j, k]
            b = M[j + 1, k]
            if a == _INF or b == _INF:
                LB[j, k] = _INF
            elif k >= I_VELOCITY:
                LB[j, k] = min(a, b)
            else:
                LB[j, k] = 0.5 * (a + b - change[k])
