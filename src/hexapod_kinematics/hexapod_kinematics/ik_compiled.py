"""Compiled IK for the ``ik`` node's tick: leg lengths, rates and accelerations in one call.

The same formulas as ``inverse_kinematics.leg_kinematics``, ``jacobian.inverse_jacobian`` and
``jacobian.leg_accelerations`` (which stay the reference; the tests compare them): ρ_i = ‖l_i‖,
ρ̇_i = n_i·v_B, ρ̈_i = n_i·a_B + (‖v_B‖² − ρ̇_i²)/ρ_i with v_B = V + Ω × CB_i and
a_B = a_C + α × CB_i + Ω × (Ω × CB_i) (the verified form, not the book's eq. 5.46-5.51). In numpy
this is ~60 µs of per-call overhead (``np.cross`` alone is ~20 µs here); compiled it is ~1 µs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hexapod_kinematics.geometry import HexapodGeometry
from hexapod_kinematics.primitives import cross


@njit(cache=True)
def leg_motion(A, B, p, R, W, Wd, out):  # pragma: no cover - compiled
    """out (3, 6): lengths, rates, accelerations."""
    vx, vy, vz, wx, wy, wz = W[0], W[1], W[2], W[3], W[4], W[5]
    ax, ay, az, bx, by, bz = Wd[0], Wd[1], Wd[2], Wd[3], Wd[4], Wd[5]
    for i in range(6):
        cx = R[0, 0] * B[i, 0] + R[0, 1] * B[i, 1] + R[0, 2] * B[i, 2]
        cy = R[1, 0] * B[i, 0] + R[1, 1] * B[i, 1] + R[1, 2] * B[i, 2]
        cz = R[2, 0] * B[i, 0] + R[2, 1] * B[i, 1] + R[2, 2] * B[i, 2]
        lx, ly, lz = p[0] + cx - A[i, 0], p[1] + cy - A[i, 1], p[2] + cz - A[i, 2]
        rho = np.sqrt(lx * lx + ly * ly + lz * lz)
        nx, ny, nz = lx / rho, ly / rho, lz / rho
        # v_B = V + Ω × c
        ux, uy, uz = cross(wx, wy, wz, cx, cy, cz)
        vbx, vby, vbz = vx + ux, vy + uy, vz + uz
        rho_dot = nx * vbx + ny * vby + nz * vbz
        # a_B = a_C + α × c + Ω × (Ω × c)
        sx, sy, sz = cross(bx, by, bz, cx, cy, cz)
        tx, ty, tz = cross(wx, wy, wz, ux, uy, uz)
        abx = ax + sx + tx
        aby = ay + sy + ty
        abz = az + sz + tz
        vb2 = vbx * vbx + vby * vby + vbz * vbz
        out[0, i] = rho
        out[1, i] = rho_dot
        out[2, i] = nx * abx + ny * aby + nz * abz + (vb2 - rho_dot * rho_dot) / rho


class LegMotion:
    """Leg lengths (m), rates (m/s), accelerations (m/s²) of a platform reference, compiled."""

    def __init__(self, geometry: HexapodGeometry):
        self.A = np.ascontiguousarray(geometry.base_points, dtype=float)
        self.B = np.ascontiguousarray(geometry.platform_points, dtype=float)
        self.out = np.zeros((3, 6))
        z = np.zeros(6)
        leg_motion(self.A, self.B, geometry.home_position.copy(), np.eye(3), z, z, self.out)

    def __call__(self, p: np.ndarray, R: np.ndarray, twist: np.ndarray, accel: np.ndarray):
        """(lengths, rates, accelerations), each (6,): views, overwritten by the next call."""
        leg_motion(self.A, self.B, p, R, twist, accel, self.out)
        return self.out[0], self.out[1], self.out[2]
