"""Compiled (numba) primitives every kernel of the project calls: one function per formula.

SO(3) exponential, rotation checks, quaternion <-> matrix, the 6x6 solve. Kernels call these
(numba compiles them into each caller); the numpy versions in ``rotations`` and ``jacobian`` stay
as the tests' oracles. Inside kernels every product and solve is written by hand (numba's ``@``
needs scipy's BLAS; DESIGN.md).

Functions return an integer status (``OK`` or an ``ERR_*`` code) instead of raising and write
into caller-owned arrays.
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
