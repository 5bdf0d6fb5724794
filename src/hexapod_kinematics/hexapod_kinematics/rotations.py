"""Rotations: skew matrices, the SO(3) exponential and logarithm, quaternions, z-x-z Euler angles.

One convention everywhere: a rotation matrix ``R`` maps platform (moving-frame) coordinates to
base coordinates, as Merlet's R does (seed L495). Quaternions are ``(x, y, z, w)``, the order of
``geometry_msgs/Quaternion`` and of Pinocchio's ``XYZQUAT``. Euler angles appear only at the
config/CLI boundary, in the book's intrinsic z-x-z convention R = Rz(ψ) Rx(θ) Rz(φ) (seed L494,
checked against the TSSM oracle in the digest).
"""

from __future__ import annotations

import math

import numpy as np

QUATERNION_UNIT_TOLERANCE = 1e-6
"""A quaternion whose norm differs from 1 by more than this is rejected, never normalised: the
one tolerance of every node, the CLI, the guard and the trajectory generator
(``quaternion_problem``)."""


def hat(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``hat(v) @ a == np.cross(v, a)``.

    This is the standard sign. The book's v̂ printed at seed L2643 is its negative (digest §2.9.2).
    """
    return np.array(
        [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]],
        dtype=float,
    )


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (3,), radians (Rodrigues).

    Used for the exact pose update of the direct kinematics instead of the book's eq. 4.27 as
    printed (its v̂ has the wrong sign). The compiled kernels use ``primitives.exp_so3``; this is
    its oracle in the tests.
    """
    w = np.asarray(w, dtype=float)
    theta2 = float(w @ w)
    W = hat(w)
    if theta2 < 1e-16:
        # Taylor series: sin(t)/t = 1 - t²/6, (1 - cos t)/t² = 1/2 - t²/24.
        return np.eye(3) + (1.0 - theta2 / 6.0) * W + (0.5 - theta2 / 24.0) * (W @ W)
    theta = math.sqrt(theta2)
    return np.eye(3) + (math.sin(theta) / theta) * W + ((1.0 - math.cos(theta)) / theta2) * (W @ W)


def _vee_and_angle(R: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """vee(R − Rᵀ) = 2 sin θ a, sin θ, cos θ and θ = atan2(sin θ, cos θ) (accurate at every θ,
    unlike acos of the trace, which loses half the digits near 0 and π)."""
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * math.sqrt(float(vee @ vee))
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    return vee, s, c, math.atan2(s, c)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of the rotation matrix ``R``; its norm is in [0, π].

    Accurate near 0 and near π (where the axis comes from the symmetric part of R). The oracle of
    the compiled ``primitives.log_so3``.
    """
    R = np.asarray(R, dtype=float)
    vee, s, c, theta = _vee_and_angle(R)
    if theta < 1e-6:
        # θ / sin θ = 1 + θ²/6 + O(θ⁴)
        return 0.5 * vee * (1.0 + theta * theta / 6.0)
    if c > -0.99:
        return vee * (theta / (2.0 * s))
    # Near π, sin θ is small and vee carries little of the axis: (R + Rᵀ)/2 = cos θ I +
    # (1 − cos θ) a aᵀ gives a aᵀ; take its largest column, the sign from vee.
    M = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(M)))
    axis = M[:, k] / math.sqrt(max(M[k, k], 1e-300))
    axis /= np.linalg.norm(axis)
    if axis @ vee < 0.0:
        axis = -axis
    return axis * theta


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``q = (x, y, z, w)`` (see ``check_quaternion``)."""
    x, y, z, w = q.tolist() if isinstance(q, np.ndarray) else [float(c) for c in q]
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of the rotation matrix ``R`` (Shepperd).

    Scalar arithmetic on Python floats: this runs for every pose the loop publishes.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        x, y, z, w = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        x, y, z, w = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        x, y, z, w = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return np.array((x / n, y / n, z / n, w / n))


def quaternion_problem(x: float, y: float, z: float, w: float) -> str | None:
    """Why ``(x, y, z, w)`` is not a unit quaternion, or None if it is: the one check.

    Unit means | |q| − 1 | <= ``QUATERNION_UNIT_TOLERANCE``; the reason says which of non-finite
    or not unit (with |q|). Plain float arithmetic, no array: the loop's message conversions run it
    for every pose and reference. A non-unit quaternion is an error, not something to normalise:
    peers that normalise silently corrupt the IK (reference/peers.md §1.5).
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(norm - 1.0) <= QUATERNION_UNIT_TOLERANCE:  # False for NaN
        return None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        return f'quaternion has a non-finite component: {[x, y, z, w]}'
    return f'quaternion is not unit: |q| = {norm:.9g} (tolerance {QUATERNION_UNIT_TOLERANCE:g})'


def check_quaternion(q) -> np.ndarray:
    """Return ``q`` as a (4,) array after ``quaternion_problem``; raises ``ValueError`` with its
    reason (or for a wrong number of components)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise ValueError(f'quaternion must have 4 components (x, y, z, w), got shape {q.shape}')
    problem = quaternion_problem(*q.tolist())
    if problem is not None:
        raise ValueError(problem)
    return q


def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zxz_to_matrix(psi: float, theta: float, phi: float) -> np.ndarray:
    """R = Rz(ψ) Rx(θ) Rz(φ), the book's z-x-z Euler angles in radians (seed L494)."""
    return rot_z(psi) @ rot_x(theta) @ rot_z(phi)


def matrix_to_euler_zxz(R: np.ndarray) -> np.ndarray:
    """(ψ, θ, φ) in radians with θ in [0, π] such that ``euler_zxz_to_matrix(*out) == R``.

    The triple is not unique: (ψ + π, −θ, φ + π) is the same rotation, and at θ = 0 only ψ + φ is
    defined (this returns φ = 0 there). Compare rotations, never angle triples.
    """
    R = np.asarray(R, dtype=float)
    theta = math.acos(max(-1.0, min(1.0, R[2, 2])))
    if abs(math.sin(theta)) < 1e-12:
        psi = math.atan2(R[1, 0], R[0, 0])  # only ψ ± φ is defined; put it all in ψ
        return np.array([psi, theta, 0.0])
    psi = math.atan2(R[0, 2], -R[1, 2])
    phi = math.atan2(R[2, 0], R[2, 1])
    return np.array([psi, theta, phi])


def rotation_angle_between(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in radians of the relative rotation ``R_aᵀ R_b``, in [0, π] (atan2 form: accurate
    to rounding near 0 and π, where acos of the trace only resolves ~1e-8 rad)."""
    return _vee_and_angle(np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float))[3]
