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
