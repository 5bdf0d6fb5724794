"""Compiled fast path of the direct kinematics: one numba kernel per warm-started solve.

The kernel does exactly what ``direct_kinematics.NumpyBackend`` does (the reference the tests
compare against): IK and residual, quasi-Newton step with a stored LU factorisation of Merlet's
J⁻¹, exact exponential-map update R ← exp(δθ̂) R, the divergence/singularity/iteration guards, the
factorisation at the result (assembly-mode sign, next call's Jacobian) and the Kantorovich radius
(``certification``). Everything lives in one preallocated float64 buffer (model, state, work area
and output), so a call passes two arrays and allocates nothing: numba's dispatch cost grows by
about 45 ns per array argument on this machine.

Products are written out by hand (inside numba kernels ``@``, ``np.dot`` and ``np.linalg`` would
need scipy's BLAS); the exponential map, the J⁻¹ rows and the 6x6 LU factor/solve are the shared
ones of ``hexapod_kinematics.primitives``, which take (buffer, offset) so that nothing here makes
an array view. ``error_model='numpy'``: a division by zero gives inf/NaN (caught by the residual
and pivot tests) instead of raising, so the kernel never raises on numeric trouble.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.primitives import (
    cross,
    exp_left_at,
    inverse_jacobian_row,
    log_so3,
    lu_factor6,
    lu_inverse6,
    lu_permute6,
    lu_solve6,
)

# ---- Buffer layout (float64 indices) -------------------------------------------------------
# Model: written once at construction.
A_PTS = 0  # (6, 3) base points A_i, m
B_PTS = 18  # (6, 3) platform points B_i, m (platform frame)
B_NORM = 36  # (6,) ‖b_i‖, m
L_MIN = 42  # (6,) leg_length_min, m
L_MAX = 48  # (6,) leg_length_max, m
L_MARGIN = 54  # (6,) margin beyond the limits before 'outside_limits', m
P_TOL = 60  # tolerance on max |ρ_measured − ρ(pose)|, m
P_MAX_IT = 61  # iteration cap
P_NEWTON = 62  # 1: Newton-Raphson (refactor every iteration), 0: quasi-Newton
P_REFRESH = 63  # quasi-Newton: a factorisation is used for at most this many steps
P_RATIO = 64  # quasi-Newton: refactor when residual_k > ratio * residual_(k-1)
P_MAX_RES = 65  # divergence guard: residual above this (m) is divergence
P_MAX_TRANS = 66  # divergence guard: translation step above this (m)
P_MAX_ROT = 67  # divergence guard: rotation step above this (rad)
P_PIVOT_TOL = 68  # singular when min |U_kk| <= tol * max |U_kk|
P_CHECK_LIMITS = 69  # 1: refuse lengths outside [min - margin, max + margin]
P_CERTIFY = 70  # 1: Kantorovich radius at every converged result
P_GROWTH = 71  # divergence guard: this many consecutive residual increases
# State: the last good estimate and the stored factorisation (kept across calls).
EST = 72  # (12,) p (3) then R (3, 3) row-major
LU = 84  # (6, 6) LU factors of J⁻¹, row-major, L unit lower
PIV = 120  # (6,) row interchanges (LAPACK getrf convention, 0-based)
LU_VALID = 126
LU_AGE = 127  # steps taken with the stored factorisation
# Work area.
X = 128  # (12,) iterate p, R
N_VEC = 140  # (6, 3) leg unit vectors n_i at the iterate
ARM = 158  # (6, 3) CB_i = R b_i
RHO = 176  # (6,) leg lengths at the iterate
ERR = 182  # (6,) ρ_measured − ρ(iterate)
STEP = 188  # (6,) Newton step
ROWSUM = 194  # (6,) row sums of |J⁻¹⁻¹| (certification)
TMP = 200  # (6,)
# Output of the last call.
OUT = 206
OUT_P = 206  # (3,)
OUT_R = 209  # (9,)
OUT_ITER = 218
OUT_RES = 219
OUT_SIGN = 220
OUT_RADIUS = 221
OUT_BAD = 222  # index of the offending value on malformed input
OUT_LEN = 16
U_INV = 224  # (6,) 1 / U_kk of the stored factors (multiplications in the solves)
INV_L = 232  # (6, 6) L⁻¹ (certification scratch)
INV = 268  # (6, 6) U⁻¹ L⁻¹ = (J⁻¹)⁻¹ with its columns permuted (certification scratch)
# The tracking-safety test (Merlet §4.6.1.3, seed L2675; ``certification`` module docstring).
TRACK_V = 304  # (3,) per-axis translation speed bounds, m/s
TRACK_W = 307  # bound on ‖Ω‖, rad/s
P_LENGTH = 308  # certificate length s, m/rad (the metric Y = (q, s w) of the uniqueness ball)
P_ACCEPT = 309  # 1: an uncertified estimate is kept as the new reference (else refused)
P_TRACK = 310  # 1: the tracking test is configured (speed bounds given)
CERT_VALID = 311  # 1: CERT holds a certified pose
CERT = 312  # (12,) the last certified pose p, R (row-major)
OUT_UNIQ = 324  # uniqueness radius about the last result, m in the metric Y (NaN: none)
OUT_TRACK = 325  # verdict code of the last ``dk_track`` (TRACK_* below)
OUT_MARGIN = 326  # radius − the larger requirement, m (metric Y)
OUT_NEED_T = 327  # max_k (|Δp_k| + v_k dt), m
OUT_NEED_W = 328  # s (angle + ω dt), m
OUT_DP = 329  # max_k |Δp_k| from the last certified pose, m
OUT_DTHETA = 330  # angle from the last certified pose, rad
OUT_DT = 331  # dt of the test, s
TRACK_LEN = 8  # OUT_UNIQ .. OUT_DT
GAMMA = 332  # (6,) per-leg curvature bounds Γ_i (scratch)
ROT = 338  # (9,) scratch rotation
CURV = 347  # (6, 6) per leg: a, b, c, d of ``certification.curvature_terms``, k1, 2 k1/ρ0
SIZE = 383

# Tracking verdicts (``dk_track``).
TRACK_CERTIFIED = 0
TRACK_REFUSED = 1
TRACK_NO_START = 2
TRACK_OFF = 3
TRACK_VERDICTS = ('certified', 'uncertified', 'no_start', 'off')

# Return codes (>= 0: ``REASONS`` index; < 0: malformed input, the wrapper raises ValueError).
CONVERGED = 0
ITERATION_LIMIT = 1
DIVERGED = 2
SINGULAR_JACOBIAN = 3
OUTSIDE_LIMITS = 4
REASONS = ('converged', 'iteration_limit', 'diverged', 'singular_jacobian', 'outside_limits')
ERR_SIZE = -1
ERR_NONFINITE = -2
ERR_NONPOSITIVE = -3

SQRT3 = math.sqrt(3.0)
ROW_SUM_P = 0.5 * (1.0 + SQRT3)
UNIQUENESS_ITERATIONS = 3
"""Evaluations of the uniqueness ball (``certification.UNIQUENESS_ITERATIONS``)."""
"""max over unit n and row j of Σ_k |δ_jk − n_j n_k| (certification module docstring)."""


@njit(cache=True, error_model='numpy')
def _evaluate(buf, rho_m):
    """IK at the iterate: fills N_VEC, ARM, RHO, ERR; returns max |ERR| (inf if not finite)."""
    px = buf[X]
    py = buf[X + 1]
    pz = buf[X + 2]
    res = 0.0
    total = 0.0
    for i in range(6):
        bx = buf[B_PTS + 3 * i]
        by = buf[B_PTS + 3 * i + 1]
        bz = buf[B_PTS + 3 * i + 2]
        ax = buf[X + 3] * bx + buf[X + 4] * by + buf[X + 5] * bz
        ay = buf[X + 6] * bx + buf[X + 7] * by + buf[X + 8] * bz
        az = buf[X + 9] * bx + buf[X + 10] * by + buf[X + 11] * bz
        lx = px + ax - buf[A_PTS + 3 * i]
        ly = py + ay - buf[A_PTS + 3 * i + 1]
        lz = pz + az - buf[A_PTS + 3 * i + 2]
        rho = math.sqrt(lx * lx + ly * ly + lz * lz)
        buf[ARM + 3 * i] = ax
        buf[ARM + 3 * i + 1] = ay
        buf[ARM + 3 * i + 2] = az
        inv = 1.0 / rho
        buf[N_VEC + 3 * i] = lx * inv
        buf[N_VEC + 3 * i + 1] = ly * inv
        buf[N_VEC + 3 * i + 2] = lz * inv
        buf[RHO + i] = rho
        e = rho_m[i] - rho
        buf[ERR + i] = e
        total += e
        a = abs(e)
        if a > res:
            res = a
    if not math.isfinite(total):
        return math.inf
    return res


@njit(cache=True, error_model='numpy')
def _factor(buf):
    """Build J⁻¹ (rows [n_i, CB_i × n_i], Merlet eq. 5.30) at the iterate and LU-factor it in
    place (``primitives.lu_factor6``: partial pivoting, LAPACK's order). Returns sign(det J⁻¹), or
    0 if singular (min |U_kk| <= pivot_tolerance · max |U_kk|)."""
    for i in range(6):
        a = ARM + 3 * i
        n = N_VEC + 3 * i
        r = LU + 6 * i
        buf[r], buf[r + 1], buf[r + 2], buf[r + 3], buf[r + 4], buf[r + 5] = inverse_jacobian_row(
            buf[a], buf[a + 1], buf[a + 2], buf[n], buf[n + 1], buf[n + 2]
        )
    sign, umin, umax = lu_factor6(buf, LU, buf, PIV, buf, U_INV)
    if umin <= buf[P_PIVOT_TOL] * umax:  # also a zero or non-finite pivot (pivot_min 0)
        return 0
    return int(sign)


@njit(cache=True, error_model='numpy')
def _apply_step(buf):
    """p ← p + δp; R ← exp(δθ̂) R (``primitives.exp_left_at``: Rodrigues, not eq. 4.27 as
    printed, whose v̂ has the wrong sign: digest seed-ch1-4 §2.9.2)."""
    buf[X] += buf[STEP]
    buf[X + 1] += buf[STEP + 1]
    buf[X + 2] += buf[STEP + 2]
    exp_left_at(buf[STEP + 3], buf[STEP + 4], buf[STEP + 5], buf, X + 3)


@njit(cache=True, error_model='numpy')
def _second_derivative_bound(buf, H):
    """C(H) of ``certification.second_derivative_bound`` from RHO and B_NORM; inf if ρ_min <= 0."""
    s = SQRT3 * H
    ex = math.exp(s)
    c = 0.0
    for i in range(6):
        rb = buf[B_NORM + i]
        g = rb * ex
        rho_min = buf[RHO + i] - s * (1.0 + rb)
        if rho_min <= 0.0:
            return math.inf
        rq = (ROW_SUM_P + 3.0 * g) / rho_min
        rw = 3.0 * g / rho_min + 3.0 * g + 3.0 * g * g / rho_min
        if rq > c:
            c = rq
        if rw > c:
            c = rw
    return c


@njit(cache=True, error_model='numpy')
def _curvature_terms(buf):
    """``certification.curvature_terms`` at the iterate (N_VEC, ARM) into CURV."""
    for i in range(6):
        nx, ny, nz = buf[N_VEC + 3 * i], buf[N_VEC + 3 * i + 1], buf[N_VEC + 3 * i + 2]
        cx, cy, cz = buf[ARM + 3 * i], buf[ARM + 3 * i + 1], buf[ARM + 3 * i + 2]
        b = 0.0
        c = 0.0
        for k in range(3):
            vx, vy, vz = cross(
                1.0 if k == 0 else 0.0, 1.0 if k == 1 else 0.0, 1.0 if k == 2 else 0.0, cx, cy, cz
            )
            nv = nx * vx + ny * vy + nz * vz
            px, py, pz = vx - nx * nv, vy - ny * nv, vz - nz * nv
            b += abs(px) + abs(py) + abs(pz)
            c += math.sqrt(px * px + py * py + pz * pz)
        nc = nx * cx + ny * cy + nz * cz
        d = (
            abs(cx * nx - nc) + abs(cy * ny - nc) + abs(cz * nz - nc)
            + 2.0 * abs(0.5 * (cx * ny + nx * cy))
            + 2.0 * abs(0.5 * (cx * nz + nx * cz))
            + 2.0 * abs(0.5 * (cy * nz + ny * cz))
        )  # fmt: skip
        buf[CURV + i] = abs(nx) + abs(ny) + abs(nz)
        buf[CURV + 6 + i] = b
        buf[CURV + 12 + i] = c
        buf[CURV + 18 + i] = d
        k1 = SQRT3 * (1.0 + buf[B_NORM + i] * (1.0 / buf[P_LENGTH]))  # δ = k1 H
        buf[CURV + 24 + i] = k1
        buf[CURV + 30 + i] = 2.0 * k1 / buf[RHO + i]  # ε = (2 k1/ρ0) H


@njit(cache=True, error_model='numpy')
def _rho_plus(buf, alpha, H):
    """(ρ₊, ρ₋, ω0) of the uniqueness ball on D = {‖Y‖∞ ≤ H} (``certification._rho_plus``):
    Γ_i(H) per leg into GAMMA, ω0 = max_r Σ_i |M_ri| Γ_i with M's w rows times s; NaN when
    h = α ω0 > 1/2. Needs INV (``_certify``), RHO and CURV."""
    s = buf[P_LENGTH]
    inv_s = 1.0 / s
    inv_s2 = inv_s * inv_s
    theta = SQRT3 * H * inv_s
    e = math.exp(theta)
    em1 = math.expm1(theta)
    for i in range(6):
        rb = buf[B_NORM + i]
        g = rb * e
        eta = rb * em1
        delta = buf[CURV + 24 + i] * H
        eps = buf[CURV + 30 + i] * H
        rho_min = buf[RHO + i] - delta
        kappa = 2.0 * eps * g + eta
        if rho_min > 0.0:
            inv = 1.0 / rho_min
            a = buf[CURV + i] + SQRT3 * eps
            c = buf[CURV + 12 + i] + 3.0 * kappa
            buf[GAMMA + i] = (
                (1.0 + a * a) * inv
                + 2.0 * (buf[CURV + 6 + i] + 3.0 * SQRT3 * kappa) * inv_s * inv
                + (buf[CURV + 18 + i] + 9.0 * (eps * g + eta) + c * c * inv) * inv_s2
            )
        else:
            buf[GAMMA + i] = math.inf
    # INV is (J⁻¹)⁻¹ with its columns permuted: pair it with the permuted Γ.
    lu_permute6(buf, PIV, buf, GAMMA)
    omega0 = 0.0
    for i in range(6):
        scale = 1.0 if i < 3 else s
        acc = 0.0
        for j in range(6):
            acc += abs(buf[INV + 6 * i + j]) * scale * buf[GAMMA + j]
        if acc > omega0:
            omega0 = acc
    h = alpha * omega0
    if not (h <= 0.5):
        return math.nan, math.nan, omega0
    root = math.sqrt(1.0 - 2.0 * h)
    return (1.0 + root) / omega0, (1.0 - root) / omega0, omega0


@njit(cache=True, error_model='numpy')
def _uniqueness_radius(buf, alpha):
    """Uniqueness radius about the iterate (``certification.uniqueness_ball``): the
    affine-covariant Kantorovich ball in the metric Y = (q, s w), α the scaled Newton step."""
    best = math.nan
    H = _rho_plus(buf, alpha, 0.0)[0]
    for _ in range(UNIQUENESS_ITERATIONS):
        if not (H == H and H > 0.0):
            break
        outer, inner, _omega0 = _rho_plus(buf, alpha, H)
        if outer == outer and inner <= H and not (min(outer, H) <= best):
            best = min(outer, H)
        H = math.sqrt(H * outer)  # the geometric mean: H ← ρ₊(H) would oscillate
    return best


@njit(cache=True, error_model='numpy')
def _certify(buf):
    """Kantorovich radius at the iterate (``certification._radius_from_constants``), and the
    uniqueness radius into OUT_UNIQ. Needs the factorisation at the iterate in LU and the
    residual in ERR."""
    lu_inverse6(buf, LU, buf, U_INV, buf, INV_L, buf, INV)
    # A0 = ‖(J⁻¹)⁻¹‖∞: the column permutation P does not change row sums.
    A0 = 0.0
    for i in range(6):
        r = 0.0
        for j in range(6):
            r += abs(buf[INV + 6 * i + j])
        if r > A0:
            A0 = r
    # B0 = ‖(J⁻¹)⁻¹ ERR‖∞ = ‖INV · (P ERR)‖∞; α = the same with the w rows times s.
    for i in range(6):
        buf[TMP + i] = buf[ERR + i]
    lu_permute6(buf, PIV, buf, TMP)
    B0 = 0.0
    alpha = 0.0
    for i in range(6):
        r = 0.0
        for j in range(6):
            r += buf[INV + 6 * i + j] * buf[TMP + j]
        if abs(r) > B0:
            B0 = abs(r)
        a = abs(r) * (1.0 if i < 3 else buf[P_LENGTH])
        if a > alpha:
            alpha = a
    _curvature_terms(buf)
    buf[OUT_UNIQ] = _uniqueness_radius(buf, alpha)
    return _convergence_radius(buf, A0, B0)


@njit(cache=True, error_model='numpy')
def _convergence_radius(buf, A0, B0):
    """Newton's certified convergence radius from A0, B0 and C(H) (the module docstring of
    ``certification``); NaN when a condition fails."""
    gamma = 6.0 * _second_derivative_bound(buf, 0.0)
    h = A0 * gamma * B0
    if not (h <= 0.5):
        return math.nan
    t_star = 2.0 * B0 / (1.0 + math.sqrt(1.0 - 2.0 * h))
    if not (A0 * gamma * t_star < 1.0):
        return math.nan
    H = 2.0 * t_star + (1.0 - A0 * gamma * t_star) / (2.0 * A0 * gamma)
    gamma = 6.0 * _second_derivative_bound(buf, H)
    h = A0 * gamma * B0
    if not (h <= 0.5):
        return math.nan
    root = math.sqrt(1.0 - 2.0 * h)
    t_star = 2.0 * B0 / (1.0 + root)
    t_2star = (1.0 + root) / (A0 * gamma)
    if not (A0 * gamma * t_star < 1.0):
        return math.nan
    beta_star = A0 / (1.0 - A0 * gamma * t_star)
    r_conv = min(1.0 / (2.0 * beta_star * gamma), H - t_star)
    radius = min(r_conv - t_star, t_2star, H)
    if not (radius >= t_star and radius > 0.0):
        return math.nan
    return radius


@njit(cache=True, error_model='numpy')
def _write_output(buf, src, iterations, residual, sign, radius):
    """Output ← pose at ``src`` (X or EST) and the scalars."""
    for k in range(12):
        buf[OUT + k] = buf[src + k]
    buf[OUT_ITER] = iterations
    buf[OUT_RES] = residual
    buf[OUT_SIGN] = sign
    buf[OUT_RADIUS] = radius


@njit(cache=True, error_model='numpy')
def _commit(buf):
    """Estimate ← iterate, with one polar re-orthonormalisation step R ← R (3I − RᵀR)/2 so that
    rounding does not accumulate over millions of warm-started calls (N_VEC is free here)."""
    for k in range(3):
        buf[EST + k] = buf[X + k]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += buf[X + 3 + 3 * m + i] * buf[X + 3 + 3 * m + j]
            buf[N_VEC + 3 * i + j] = (1.5 if i == j else 0.0) - 0.5 * s
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += buf[X + 3 + 3 * i + m] * buf[N_VEC + 3 * m + j]
            buf[EST + 3 + 3 * i + j] = s


@njit(cache=True, error_model='numpy')
def dk_solve(buf, rho_m):
    """One direct-kinematics solve from the estimate in ``buf``; see ``direct_kinematics``.

    buf (SIZE,) float64, the solver's buffer; rho_m (6,) float64, measured leg lengths, m.
    Returns a ``REASONS`` index (>= 0) or a negative code for malformed input.
    """
    if rho_m.shape[0] != 6:
        buf[OUT_BAD] = rho_m.shape[0]
        return ERR_SIZE
    for i in range(6):
        r = rho_m[i]
        if not math.isfinite(r):
            buf[OUT_BAD] = i
            return ERR_NONFINITE
        if r <= 0.0:
            buf[OUT_BAD] = i
            return ERR_NONPOSITIVE
    buf[OUT_UNIQ] = math.nan
    for k in range(12):
        buf[X + k] = buf[EST + k]
    if buf[P_CHECK_LIMITS] != 0.0:
        for i in range(6):
            r = rho_m[i]
            if r < buf[L_MIN + i] - buf[L_MARGIN + i] or r > buf[L_MAX + i] + buf[L_MARGIN + i]:
                _write_output(buf, X, 0, math.nan, 0, math.nan)
                return OUTSIDE_LIMITS
    max_it = int(buf[P_MAX_IT])
    newton = buf[P_NEWTON] != 0.0
    refresh = buf[P_REFRESH]
    ratio = buf[P_RATIO]
    growth_limit = int(buf[P_GROWTH])
    k = 0
    growth = 0
    prev = math.inf
    res = _evaluate(buf, rho_m)
    reason = CONVERGED
    while True:
        if not (res <= buf[P_MAX_RES]):  # also catches inf/NaN
            reason = DIVERGED
            break
        if res <= buf[P_TOL]:
            reason = CONVERGED
            break
        if k >= max_it:
            reason = ITERATION_LIMIT
            break
        if res > prev:
            growth += 1
            if growth >= growth_limit:
                reason = DIVERGED
                break
        else:
            growth = 0
        if (
            newton
            or buf[LU_VALID] == 0.0
            or buf[LU_AGE] >= refresh
            or (k > 0 and res > ratio * prev)
        ):
            if _factor(buf) == 0:
                buf[LU_VALID] = 0.0
                reason = SINGULAR_JACOBIAN
                break
            buf[LU_VALID] = 1.0
            buf[LU_AGE] = 0.0
        for i in range(6):
            buf[STEP + i] = buf[ERR + i]
        lu_solve6(buf, LU, buf, PIV, buf, U_INV, buf, STEP)
        buf[LU_AGE] += 1.0
        big_t = max(abs(buf[STEP]), abs(buf[STEP + 1]), abs(buf[STEP + 2]))
        big_r = max(abs(buf[STEP + 3]), abs(buf[STEP + 4]), abs(buf[STEP + 5]))
        if not (big_t <= buf[P_MAX_TRANS] and big_r <= buf[P_MAX_ROT]):
            reason = DIVERGED
            break
        _apply_step(buf)
        prev = res
        k += 1
        res = _evaluate(buf, rho_m)
    if reason != CONVERGED:
        buf[LU_VALID] = 0.0
        _write_output(buf, X, k, res, 0, math.nan)
        return reason
    # At the result: factorise (assembly-mode sign; next call's Jacobian), certify, commit.
    sign = _factor(buf)
    radius = math.nan
    if sign == 0:
        buf[LU_VALID] = 0.0
    else:
        buf[LU_VALID] = 1.0
        buf[LU_AGE] = 0.0
        if buf[P_CERTIFY] != 0.0:
            radius = _certify(buf)
    _commit(buf)
    _write_output(buf, EST, k, res, sign, radius)
    return CONVERGED


@njit(cache=True, error_model='numpy')
def dk_track(buf, dt):
    """The tracking-safety test (Merlet §4.6.1.3, seed L2675) of the last converged result, taken
    ``dt`` s after the last certified pose (``certification.tracking_verdict``): certified when
    the uniqueness ball about the result contains every pose the platform can have reached.

    A certified result (or any, with P_ACCEPT) becomes the reference of the next test; a refused
    one is dropped: the warm start goes back to the last certified pose and its factorisation is
    discarded, so a wrong assembly mode never seeds the next solve. Returns a ``TRACK_*`` code.
    """
    buf[OUT_DT] = dt
    for k in range(OUT_MARGIN, OUT_DT):
        buf[k] = math.nan
    if buf[P_TRACK] == 0.0 or buf[P_CERTIFY] == 0.0:
        buf[OUT_TRACK] = TRACK_OFF
        return TRACK_OFF
    if buf[CERT_VALID] == 0.0:
        buf[OUT_TRACK] = TRACK_NO_START
        return TRACK_NO_START
    dp = 0.0
    need_t = 0.0
    for k in range(3):
        d = abs(buf[EST + k] - buf[CERT + k])
        if d > dp:
            dp = d
        need = d + buf[TRACK_V + k] * dt
        if need > need_t:
            need_t = need
    # angle(R R₀ᵀ): the norm of the log of the relative rotation.
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += buf[EST + 3 + 3 * i + m] * buf[CERT + 3 + 3 * j + m]
            buf[ROT + 3 * i + j] = acc
    wx, wy, wz = log_so3(buf[ROT : ROT + 9].reshape((3, 3)))
    dtheta = math.sqrt(wx * wx + wy * wy + wz * wz)
    need_w = buf[P_LENGTH] * (dtheta + buf[TRACK_W] * dt)
    margin = buf[OUT_UNIQ] - max(need_t, need_w)
    certified = margin > 0.0
    buf[OUT_MARGIN] = margin
    buf[OUT_NEED_T] = need_t
    buf[OUT_NEED_W] = need_w
    buf[OUT_DP] = dp
    buf[OUT_DTHETA] = dtheta
    if certified or buf[P_ACCEPT] != 0.0:
        for k in range(12):
            buf[CERT + k] = buf[EST + k]
    else:
        for k in range(12):
            buf[EST + k] = buf[CERT + k]
        buf[LU_VALID] = 0.0
    code = TRACK_CERTIFIED if certified else TRACK_REFUSED
    buf[OUT_TRACK] = code
    return code


@njit(cache=True, error_model='numpy')
def dk_twist(buf, rho_dot, out):
    """Platform twist [V_C, Ω] from leg rates with the factorisation of J⁻¹ at the last converged
    result (``dk_solve`` leaves it there): W = (J⁻¹)⁻¹ ρ̇. Returns False without a valid one."""
    if buf[LU_VALID] == 0.0:
        return False
    for i in range(6):
        buf[TMP + i] = rho_dot[i]
    lu_solve6(buf, LU, buf, PIV, buf, U_INV, buf, TMP)
    for i in range(6):
        out[i] = buf[TMP + i]
    return True


@njit(cache=True, error_model='numpy')
def dk_solve_stream(buf, rho_stream, out_iterations, out_poses):
    """Warm-started solves of a (K, 6) stream in one compiled loop (benchmarks and tests).

    out_iterations (K,) int64 gets the iteration count (−1 − reason on failure), out_poses
    (K, 12) the output p, R of every call.
    """
    for k in range(rho_stream.shape[0]):
        code = dk_solve(buf, rho_stream[k])
        if code == CONVERGED:
            out_iterations[k] = int(buf[OUT_ITER])
        else:
            out_iterations[k] = -1 - code
        for j in range(12):
            out_poses[k, j] = buf[OUT + j]


@njit(cache=True, error_model='numpy')
def dk_track_stream(buf, rho_stream, dt, out_codes, out_tracking):
    """``dk_solve`` then ``dk_track`` over a (K, 6) stream sampled every ``dt`` s (benchmarks and
    tests): out_codes (K, 2) int64 (solve reason, verdict, −1 when not solved), out_tracking
    (K, TRACK_LEN) the tracking outputs. The dt of a test is the time since the last certified
    pose (a refused sample adds its dt to the next test's)."""
    elapsed = dt
    for k in range(rho_stream.shape[0]):
        code = dk_solve(buf, rho_stream[k])
        out_codes[k, 0] = code
        verdict = -1
        if code == CONVERGED:
            verdict = dk_track(buf, elapsed)
        out_codes[k, 1] = verdict
        for j in range(TRACK_LEN):
            out_tracking[k, j] = buf[OUT_UNIQ + j]
        elapsed = dt if verdict in (TRACK_CERTIFIED, TRACK_OFF) else elapsed + dt
    return 0


def make_buffer(geometry, settings: dict) -> np.ndarray:
    """The kernel's buffer for ``geometry`` (a ``HexapodGeometry``) and the solver ``settings``
    (keys as in ``DirectKinematics``); the estimate is the home pose, no factorisation yet."""
    buf = np.zeros(SIZE)
    buf[A_PTS : A_PTS + 18] = np.asarray(geometry.base_points, dtype=float).ravel()
    buf[B_PTS : B_PTS + 18] = np.asarray(geometry.platform_points, dtype=float).ravel()
    buf[B_NORM : B_NORM + 6] = np.linalg.norm(geometry.platform_points, axis=1)
    buf[L_MIN : L_MIN + 6] = geometry.leg_length_min
    buf[L_MAX : L_MAX + 6] = geometry.leg_length_max
    buf[L_MARGIN : L_MARGIN + 6] = settings['limit_margin']
    buf[P_TOL] = settings['tolerance']
    buf[P_MAX_IT] = settings['max_iterations']
    buf[P_NEWTON] = 1.0 if settings['method'] == 'newton' else 0.0
    buf[P_REFRESH] = settings['jacobian_refresh']
    buf[P_RATIO] = settings['refresh_ratio']
    buf[P_MAX_RES] = settings['max_residual']
    buf[P_MAX_TRANS] = settings['max_translation_step']
    buf[P_MAX_ROT] = settings['max_rotation_step']
    buf[P_PIVOT_TOL] = settings['pivot_tolerance']
    buf[P_CHECK_LIMITS] = 1.0 if settings['check_limits'] else 0.0
    buf[P_CERTIFY] = 1.0 if settings['certify'] else 0.0
    buf[P_GROWTH] = settings['growth_limit']
    buf[EST : EST + 3] = geometry.home_position
    buf[EST + 3 : EST + 12] = np.asarray(geometry.home_rotation, dtype=float).ravel()
    track = settings.get('translation_speed') is not None
    buf[P_TRACK] = 1.0 if track else 0.0
    if track:
        buf[TRACK_V : TRACK_V + 3] = settings['translation_speed']
        buf[TRACK_W] = settings['angular_speed']
    buf[P_LENGTH] = settings['certificate_length']
    buf[P_ACCEPT] = 1.0 if settings.get('accept_uncertified') else 0.0
    buf[OUT_UNIQ : OUT_UNIQ + TRACK_LEN] = math.nan
    return buf


def warm_up(buf: np.ndarray, leg_lengths: np.ndarray) -> None:
    """Compile (or load from numba's cache) the kernels on a scratch copy of ``buf``."""
    scratch = buf.copy()
    dk_solve(scratch, np.ascontiguousarray(leg_lengths, dtype=float))
    dk_track(scratch, 1e-3)
