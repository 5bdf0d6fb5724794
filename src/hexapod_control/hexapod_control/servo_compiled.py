"""The per-tick arithmetic of the computed-torque law, compiled (the rest is one model call).

servo: e = [p_d − p; log(R_d Rᵀ)], ė = W_d − W, ∫e += e dt (clamped), Ẇ* = Ẇ_d + K_d ė + K_p e
+ K_i ∫e. In numpy this is ~45 µs of per-call overhead per tick; compiled it is ~1 µs. The
logarithm is ``hexapod_kinematics.primitives.log_so3`` (the atan2 form, accurate at every angle);
the tests compare the servo with the numpy reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.primitives import log_so3


@njit(cache=True)
def servo(
    p, R, W, p_d, R_d, W_d, Wd_d, kp, kd, ki, ilim, integral, dt, accel, e
):  # pragma: no cover
    """Writes the commanded acceleration (6,) and the pose error (6,); updates ``integral``."""
    for i in range(3):
        e[i] = p_d[i] - p[i]
    M = np.empty((3, 3))  # R_d Rᵀ
    for i in range(3):
        for j in range(3):
            M[i, j] = R_d[i, 0] * R[j, 0] + R_d[i, 1] * R[j, 1] + R_d[i, 2] * R[j, 2]
    e[3], e[4], e[5] = log_so3(M)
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
