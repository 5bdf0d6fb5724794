"""Compiled (numba) primitives every kernel of the project calls: one function per formula.

DESIGN.md: an exp map, an inverse-Jacobian row, a 6x6 solve written once, called by every
compiled kernel (``tests/test_architecture.py`` fails on a kernel that names or writes out its
own). The numpy versions stay as the tests' oracles (``test/test_primitives.py``):

==========================================  ==============================================
``cross(a, b) -> (3,)``, ``cross_into``     a × b (scalars in, a tuple out; (3,) arrays)
``inverse_jacobian_row(CB, n) -> (6,)``     [n, CB × n], Merlet eq. 5.30 (``jacobian``)
``exp_so3(w) -> (9,)``                      Rodrigues, row-major (``rotations.exp_so3``)
``exp_left(w, R, out)``, ``exp_left_at``    exp(ŵ) R on (3, 3) arrays / a flat buffer block
``log_so3(M) -> (3,)``                      atan2 form, near π by the symmetric part
``quaternion_from_matrix(R, out, o)``       Shepperd, w >= 0 (``rotations.matrix_to_...``)
``check_rotation(p, R, tol)``               status: finite, RᵀR = I within tol, det > 0
``lu_factor6``, ``lu_permute6``,            6x6 LU with partial pivoting (LAPACK getrf order),
``lu_solve6``, ``lu_solve6_transposed``,    factor once, solve many (times the stored 1/U_kk),
``lu_inverse6``                             the factors' inverse (the DK's certification)
``solve6(A, b, x)``                         one-shot solve on the same factor, dividing by U_kk
``solve_complex(A, b, x, n, M)``            n x n complex Gaussian elimination (the homotopy)
==========================================  ==============================================

Conventions. Vectors go in as scalars and come back as tuples, so a call compiles to straight-line
code; the hot ones are ``inline='always'`` (numba inlines them into the caller's IR; it does not
inline across njit functions by itself, and a call, or an array view of the DK's flat buffer, cost
4-14 % of the DK's 0.34 µs solve). The LU family takes (buffer, offset) pairs for the same reason.
Every function is ``error_model='numpy'`` (a division by zero gives inf/NaN, the callers' tests
catch it, nothing raises) and returns an integer status (``OK`` or an ``ERR_*`` code) where it can
fail, writing into caller-owned arrays. No ``@`` or ``np.linalg`` (numba's need scipy's BLAS;
DESIGN.md).

Rounding is part of the contract: the lockstep demo's effort stream is bit-identical across
refactorings, so each primitive keeps the operation order its callers had (``exp_so3``'s diagonal,
``solve6``'s division); see their docstrings before "simplifying" an expression.

numba's cache keys a kernel on its own source file only: after editing this module, delete the
callers' caches (``find src -name '*.nb[ic]' -delete``) or they keep the old inlined code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK = 0
ERR_POSE_NONFINITE = 1
ERR_NOT_ROTATION = 2
ERR_REFLECTION = 3
ERR_SINGULAR = 8

PIVOT_TOLERANCE = 1e-12
"""Relative pivot below which a 6x6 solve is declared singular."""
COMPLEX_PIVOT_TOLERANCE = 1e-14
"""Relative pivot below which ``solve_complex`` declares its n x n system singular."""
ROTATION_TOLERANCE = 1e-6
"""max |RᵀR − I| that ``check_rotation`` accepts: the one tolerance of every kernel's input."""


@njit(cache=True, error_model='numpy', inline='always')
def cross(ax, ay, az, bx, by, bz):
    """a × b of two 3-vectors given as scalars; returns (x, y, z)."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, error_model='numpy')
def cross_into(a, b, out):
    """out (3,) = a × b for (3,) arrays (``cross`` on their components); out may be a or b."""
    out[0], out[1], out[2] = cross(a[0], a[1], a[2], b[0], b[1], b[2])


@njit(cache=True, error_model='numpy', inline='always')
def inverse_jacobian_row(cx, cy, cz, nx, ny, nz):
    """Row i of Merlet's inverse kinematic Jacobian, [n_i, CB_i × n_i] (eq. 5.30, seed L3170):
    the normalised Plücker vector of leg line i, with c = CB_i (m, base frame, from the
    platform origin C to the platform joint B_i) and n = n_i the unit leg direction. Returns the
    six entries; ``jacobian.inverse_jacobian`` is the oracle."""
    mx, my, mz = cross(cx, cy, cz, nx, ny, nz)
    return nx, ny, nz, mx, my, mz


@njit(cache=True, error_model='numpy', inline='always')
def exp_so3(wx, wy, wz):
    """exp(ŵ) of the rotation vector w (rad) by Rodrigues: E = I + a ŵ + b ŵ², a = sin θ/θ,
    b = (1 − cos θ)/θ² (Taylor series below θ² = 1e-16); not Merlet eq. 4.27 as printed, whose v̂
    has the wrong sign (digest seed-ch1-4 §2.9.2). ``rotations.exp_so3`` is the oracle.

    Returns the nine entries row-major (e00, e01, e02, e10, ..., e22): scalars in, scalars out,
    so a kernel's call compiles to straight-line code. The diagonal is 1 + b (w_k² − θ²)
    (ŵ² = w wᵀ − θ² I), the direct kinematics' form since its first version: its large steps
    (cold starts) keep their bits; the integrators' and the guard's small angles round the same
    in either form.
    """
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-16:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    return (
        1.0 + b * (wx * wx - t2),
        -a * wz + b * wx * wy,
        a * wy + b * wx * wz,
        a * wz + b * wx * wy,
        1.0 + b * (wy * wy - t2),
        -a * wx + b * wy * wz,
        -a * wy + b * wx * wz,
        a * wx + b * wy * wz,
        1.0 + b * (wz * wz - t2),
    )


@njit(cache=True, error_model='numpy', inline='always')
def rotate_column(E, r0, r1, r2):
    """E r for E a row-major 9-tuple (as ``exp_so3`` returns) and r = (r0, r1, r2)."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = E
    return (
        e00 * r0 + e01 * r1 + e02 * r2,
        e10 * r0 + e11 * r1 + e12 * r2,
        e20 * r0 + e21 * r1 + e22 * r2,
    )


@njit(cache=True, error_model='numpy')
def exp_left(wx, wy, wz, R, out):
    """out (3, 3) = exp(ŵ) R: R rotated by the base-frame rotation vector w (rad). ``out`` may be
    ``R`` (each column is read before it is written)."""
    E = exp_so3(wx, wy, wz)
    for k in range(3):
        out[0, k], out[1, k], out[2, k] = rotate_column(E, R[0, k], R[1, k], R[2, k])


@njit(cache=True, error_model='numpy', inline='always')
def exp_left_at(wx, wy, wz, buf, o):
    """``exp_left`` in place on the row-major (3, 3) block buf[o:o + 9] of a flat float buffer
    (the DK kernel's layout: no array view is made, which costs inside a ~0.4 µs solve)."""
    E = exp_so3(wx, wy, wz)
    for k in range(3):
        buf[o + k], buf[o + 3 + k], buf[o + 6 + k] = rotate_column(
            E, buf[o + k], buf[o + 3 + k], buf[o + 6 + k]
        )


@njit(cache=True, error_model='numpy')
def log_so3(M):
    """Rotation vector (x, y, z), rad, norm in [0, π], of the rotation matrix M (3, 3): the
    atan2 form, accurate at every angle; near π the axis comes from the symmetric part of M
    (``rotations.log_so3`` is the oracle)."""
    vx, vy, vz = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    s = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    theta = math.atan2(s, c)
    if theta < 1e-6:
        f = 0.5 * (1.0 + theta * theta / 6.0)  # θ / sin θ = 1 + θ²/6 + O(θ⁴)
        return f * vx, f * vy, f * vz
    if c > -0.99:
        f = theta / (2.0 * s)
        return f * vx, f * vy, f * vz
    # Near π: (M + Mᵀ)/2 = cos θ I + (1 − cos θ) a aᵀ; its largest column, the sign from vee.
    k = 0
    for i in range(1, 3):
        if M[i, i] > M[k, k]:
            k = i
    a0 = 0.5 * (M[0, k] + M[k, 0]) + (1.0 if k == 0 else 0.0) * (0.5 - 0.5 * c)
    a1 = 0.5 * (M[1, k] + M[k, 1]) + (1.0 if k == 1 else 0.0) * (0.5 - 0.5 * c)
    a2 = 0.5 * (M[2, k] + M[k, 2]) + (1.0 if k == 2 else 0.0) * (0.5 - 0.5 * c)
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    sign = 1.0 if a0 * vx + a1 * vy + a2 * vz >= 0.0 else -1.0
    return sign * theta * a0 / n, sign * theta * a1 / n, sign * theta * a2 / n


@njit(cache=True, error_model='numpy')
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


@njit(cache=True, error_model='numpy')
def matrix_from_quaternion(q, R):
    """R (3, 3) of the unit quaternion q (x, y, z, w), as ``rotations.quaternion_to_matrix``
    (same operations in the same order: the same bits)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model='numpy')
def quaternion_status(q, tol):
    """OK for a unit quaternion q (x, y, z, w), | |q| − 1 | <= tol (the rule of
    ``rotations.quaternion_problem``, with ``QUATERNION_UNIT_TOLERANCE``); else
    ERR_POSE_NONFINITE or ERR_NOT_ROTATION."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(norm - 1.0) <= tol:  # False for NaN
        return OK
    if not math.isfinite(norm):
        return ERR_POSE_NONFINITE
    return ERR_NOT_ROTATION


@njit(cache=True, error_model='numpy')
def check_rotation(p, R, tol):
    """Status of the pose (p (3,) m, R (3, 3)): ERR_POSE_NONFINITE if a component is NaN/Inf
    (tested on their sum, so an overflowing sum of finite values counts too), ERR_NOT_ROTATION
    unless max |RᵀR − I| < tol (``ROTATION_TOLERANCE`` for every caller), ERR_REFLECTION if
    det R < 0, else OK."""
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


@njit(cache=True, error_model='numpy', inline='always')
def lu_factor6(a, ao, piv, po, uinv, uo):
    """LU factorisation with partial pivoting, in place, of the 6x6 matrix stored row-major at
    a[ao:ao + 36]: P A = L U, L unit lower triangular below the diagonal, U on and above it,
    LAPACK getrf's order and row interchanges (piv[po + k] = the 0-based row swapped with row k
    at step k) and the reciprocals 1/U_kk in uinv[uo:uo + 6] (the multipliers are a_ik · (1/U_kk)
    and ``lu_solve6`` multiplies by them: a division on these serial chains costs ~4x a multiply).

    (buffer, offset) arguments instead of views: the DK kernel keeps its factors in its flat
    buffer, and making views there costs. ``piv`` may be a float or an integer array.
    Returns (sign, pivot_min, pivot_max): sign(det A) as ±1.0 and min, max |U_kk| for the
    caller's own singularity test. A pivot column that is zero or not finite stops the
    factorisation and returns (0.0, 0.0, pivot_max so far), so that a relative test
    pivot_min <= tol · pivot_max reports it too (testing ``sign`` as well cost the DK ~4 %).
    """
    sign = 1.0
    umax = 0.0
    umin = math.inf
    for k in range(6):
        p = k
        amax = abs(a[ao + 6 * k + k])
        for i in range(k + 1, 6):
            v = abs(a[ao + 6 * i + k])
            if v > amax:
                amax = v
                p = i
        piv[po + k] = p
        if amax == 0.0 or not math.isfinite(amax):
            return 0.0, 0.0, umax
        if p != k:
            sign = -sign
            for j in range(6):
                t = a[ao + 6 * k + j]
                a[ao + 6 * k + j] = a[ao + 6 * p + j]
                a[ao + 6 * p + j] = t
        ukk = a[ao + 6 * k + k]
        if ukk < 0.0:
            sign = -sign
        if amax > umax:
            umax = amax
        if amax < umin:
            umin = amax
        inv = 1.0 / ukk
        uinv[uo + k] = inv
        for i in range(k + 1, 6):
            lik = a[ao + 6 * i + k] * inv
            a[ao + 6 * i + k] = lik
            for j in range(k + 1, 6):
                a[ao + 6 * i + j] -= lik * a[ao + 6 * k + j]
    return sign, umin, umax


@njit(cache=True, error_model='numpy', inline='always')
def lu_permute6(piv, po, x, xo):
    """x[xo:xo + 6] ← P x: the row interchanges of ``lu_factor6``, in their order."""
    for k in range(6):
        p = int(piv[po + k])
        if p != k:
            t = x[xo + k]
            x[xo + k] = x[xo + p]
            x[xo + p] = t


@njit(cache=True, error_model='numpy', inline='always')
def _lu_forward6(lu, lo, piv, po, x, xo):
    """x ← L⁻¹ P x in place (unit lower triangular solve after the interchanges)."""
    lu_permute6(piv, po, x, xo)
    for i in range(1, 6):
        s = x[xo + i]
        for j in range(i):
            s -= lu[lo + 6 * i + j] * x[xo + j]
        x[xo + i] = s


@njit(cache=True, error_model='numpy', inline='always')
def _lu_backward6(lu, lo, uinv, uo, x, xo, divide):
    """x ← U⁻¹ x in place: by the stored 1/U_kk, or (``divide``) by U_kk itself, the rounding of
    ``solve6`` since its first version."""
    for i in range(5, -1, -1):
        s = x[xo + i]
        for j in range(i + 1, 6):
            s -= lu[lo + 6 * i + j] * x[xo + j]
        if divide:
            x[xo + i] = s / lu[lo + 7 * i]
        else:
            x[xo + i] = s * uinv[uo + i]


@njit(cache=True, error_model='numpy', inline='always')
def lu_solve6(lu, lo, piv, po, uinv, uo, x, xo):
    """Solve A x = b in place (b in x[xo:xo + 6] on entry) with the factors of ``lu_factor6``;
    factor once, solve many (the DK's Newton steps and its twist)."""
    _lu_forward6(lu, lo, piv, po, x, xo)
    _lu_backward6(lu, lo, uinv, uo, x, xo, False)


@njit(cache=True, error_model='numpy', inline='always')
def lu_solve6_transposed(lu, lo, piv, po, uinv, uo, x, xo):
    """Solve Aᵀ x = b in place with the factors of A from ``lu_factor6`` (P A = L U, so
    Aᵀ = Uᵀ Lᵀ P): Uᵀ y = b, Lᵀ w = y, then x = Pᵀ w, the interchanges undone in reverse
    order (statics with J⁻ᵀ, Merlet eq. 8.2)."""
    for i in range(6):
        s = x[xo + i]
        for k in range(i):
            s -= lu[lo + 6 * k + i] * x[xo + k]
        x[xo + i] = s * uinv[uo + i]
    for i in range(4, -1, -1):
        s = x[xo + i]
        for k in range(i + 1, 6):
            s -= lu[lo + 6 * k + i] * x[xo + k]
        x[xo + i] = s
    for k in range(5, -1, -1):
        p = int(piv[po + k])
        if p != k:
            t = x[xo + k]
            x[xo + k] = x[xo + p]
            x[xo + p] = t


@njit(cache=True, error_model='numpy')
def lu_inverse6(lu, lo, uinv, uo, linv, li, inv, io):
    """inv[io:io + 36] ← U⁻¹ L⁻¹ from the factors of ``lu_factor6`` (linv[li:li + 36] gets L⁻¹),
    so that A⁻¹ = U⁻¹ L⁻¹ P = inv · P: the inverse with its columns permuted by the
    interchanges (row sums and ‖·‖∞ need no un-permuting). Triangular inverses instead of six
    serial solves: independent products (the DK's Kantorovich certification)."""
    for i in range(6):  # L⁻¹, unit lower triangular
        for j in range(6):
            linv[li + 6 * i + j] = 1.0 if i == j else 0.0
        for j in range(i):
            s = -lu[lo + 6 * i + j]
            for k in range(j + 1, i):
                s -= lu[lo + 6 * i + k] * linv[li + 6 * k + j]
            linv[li + 6 * i + j] = s
    for i in range(5, -1, -1):  # inv = U⁻¹ L⁻¹ row by row, bottom up: U · inv = L⁻¹
        for j in range(6):
            s = linv[li + 6 * i + j]
            for k in range(i + 1, 6):
                s -= lu[lo + 6 * i + k] * inv[io + 6 * k + j]
            inv[io + 6 * i + j] = s * uinv[uo + i]


@njit(cache=True, error_model='numpy')
def solve6(A, b, x):
    """Solve A x = b once, A (6, 6) and b (6,) not modified, x (6,) (may be b): ``lu_factor6``
    on a copy, declared singular when min |U_kk| <= PIVOT_TOLERANCE · max |A_ij| (or a pivot
    column is zero or not finite), then the two triangular solves, dividing by U_kk.
    Returns OK or ERR_SINGULAR (x untouched)."""
    M = np.empty(48)  # LU (36), interchanges (6), 1/U_kk (6)
    scale = 0.0
    for r in range(6):
        for c in range(6):
            M[6 * r + c] = A[r, c]
            scale = max(scale, abs(A[r, c]))
    if not scale > 0.0:
        return ERR_SINGULAR
    umin = lu_factor6(M, 0, M, 36, M, 42)[1]
    if not umin > PIVOT_TOLERANCE * scale:
        return ERR_SINGULAR
    for r in range(6):
        x[r] = b[r]
    _lu_forward6(M, 0, M, 36, x, 0)
    _lu_backward6(M, 0, M, 42, x, 0, True)
    return OK


@njit(cache=True, error_model='numpy')
def solve_complex(A, b, x, n, M):
    """Solve A[:n, :n] x = b[:n] (complex; A, b not modified) by Gaussian elimination with
    partial pivoting, M (n, n + 1) complex scratch. Returns OK, or ERR_SINGULAR if a pivot is below
    ``COMPLEX_PIVOT_TOLERANCE`` times the largest entry (numerically singular): the homotopy's
    Newton steps (``homotopy_compiled``)."""
    scale = 0.0
    for r in range(n):
        for c in range(n):
            M[r, c] = A[r, c]
            scale = max(scale, abs(A[r, c]))
        M[r, n] = b[r]
    if not scale > 0.0:
        return ERR_SINGULAR
    for k in range(n):
        piv = k
        best = abs(M[k, k])
        for r in range(k + 1, n):
            if abs(M[r, k]) > best:
                best = abs(M[r, k])
                piv = r
        if not best > COMPLEX_PIVOT_TOLERANCE * scale:
            return ERR_SINGULAR
        if piv != k:
            for c in range(k, n + 1):
                tmp = M[k, c]
                M[k, c] = M[piv, c]
                M[piv, c] = tmp
        inv = 1.0 / M[k, k]
        for r in range(k + 1, n):
            f = M[r, k] * inv
            if f != 0.0:
                for c in range(k, n + 1):
                    M[r, c] -= f * M[k, c]
    for k in range(n - 1, -1, -1):
        s = M[k, n]
        for c in range(k + 1, n):
            s -= M[k, c] * x[c]
        x[k] = s / M[k, k]
    return OK
