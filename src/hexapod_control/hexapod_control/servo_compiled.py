"""The per-tick arithmetic of the computed-torque law, compiled (the rest is one model call).

servo: e = [p_d − p; log(R_d Rᵀ)], ė = W_d − W, ∫e += e dt (clamped), Ẇ* = Ẇ_d + K_d ė + K_p e
+ K_i ∫e. In numpy this is ~45 µs of per-call overhead per tick; compiled it is ~1 µs. The
logarithm uses the atan2 form (accurate at every angle, like ``rotations.log_so3``); the tests
compare it with the numpy reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _log_of_difference(R_d, R, out):  # pragma: no cover - compiled
    """out (3,) = log(R_d Rᵀ)."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = R_d[i, 0] * R[j, 0] + R_d[i, 1] * R[j, 1] + R_d[i, 2] * R[j, 2]
    vx, vy, vz = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    s = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    theta = math.atan2(s, c)
    if theta < 1e-6:
        f = 0.5 * (1.0 + theta * theta / 6.0)
        out[0], out[1], out[2] = f * vx, f * vy, f * vz
    elif c > -0.99:
        f = theta / (2.0 * s)
        out[0], out[1], out[2] = f * vx, f * vy, f * vz
    else:  # near π: the axis from the symmetric part
        k = 0
        for i in range(1, 3):
            if M[i, i] > M[k, k]:
                k = i
        ax = np.empty(3)
        for i in range(3):
            ax[i] = 0.5 * (M[i, k] + M[k, i]) + (1.0 if i == k else 0.0) * (0.5 - 0.5 * c)
        n = math.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
        sign = 1.0 if ax[0] * vx + ax[1] * vy + ax[2] * vz >= 0.0 else -1.0
        for i in range(3):
            out[i] = sign * theta * ax[i] / n


@njit(cache=True)
def servo(
    p, R, W, p_d, R_d, W_d, Wd_d, kp, kd, ki, ilim, integral, dt, accel, e
):  # pragma: no cover
    """Writes the commanded acceleration (6,) and the pose error (6,); updates ``integral``."""
    for i in range(3):
        e[i] = p_d[i] - p[i]
    _log_of_difference(R_d, R, e[3:])
    for i in range(6):
        v = integral[i] + e[i] * dt
        integral[i] = min(max(v, -ilim[i]), ilim[i])
        accel[i] = Wd_d[i] + kd[i] * (W_d[i] - W[i]) + kp[i] * e[i] + ki[i] * integral[i]


@njit(cache=True)
def saturate(tau, limit, fallback, out):  # pragma: no cover - compiled
    """out = clip(tau, ±limit); a non-finite tau gives the fallback. Returns True if clipped."""
    finite = True
    for i in range(6):
        if not math.isfinite(tau[i]):
            finite = False
    src = tau if finite else fallback
    clipped = not finite
    for i in range(6):
        v = src[i]
        if v > limit[i]:
            v = limit[i]
            clipped = True
        elif v < -limit[i]:
            v = -limit[i]
            clipped = True
        out[i] = v
    return clipped
