"""The book's reference direct-kinematics methods, as it ran them (Merlet §4.6.3, Tables 4.8-4.9).

Merlet compares, on the INRIA left hand (seed L2742-L2792):

1. quasi-Newton with the **kinematic Jacobian** (rotation matrix, no Euler angles), the
   Jacobian constant, evaluated at (0, 0, 40 cm, 0, 0, 0) (seed L2752);
2. quasi-Newton with the **Euler-angle Jacobian**, constant at (0, 0, 40 cm, 0, 12°, 0) (seed
   L2752; θ = 12° keeps it away from the z-x-z singularity at θ = 0);
3. quasi-Newton with the pose as **three platform points** (9 unknowns, Merlet §4.6.1.2 (d), seed
   L2653-L2665), the points derived from the initial pose guess;
4. the TSSM polynomial (a simplified platform; constant time);
5. interval analysis with the 3-point representation.

on the six tests of Table 4.8 (seed L2763-L2777; cm and degrees, z-x-z), with a threshold of
0.01 cm on the leg lengths. Table 4.9 gives only times, and "−" (no convergence) for method 2 on
tests 4 and 5 (digest seed-ch1-4 §2.9.7): the book reports no iteration counts.

What is reproduced here: methods 1-3 exactly as stated (constant Jacobians, 0.01 cm), an
iteration being one update X ← X + A (ρ − G(X)) (Merlet §4.6.1.1, eq. 4.25). The book's robot for
these tests is not given in ch. 4; Table 5.1's geometry, "close to the INRIA left hand" (the
``inria_left_hand`` preset), is used, as in the digest's reproduction (§6.4). Its method 4 is
replaced by our complete solver (``assembly_modes.all_assembly_modes``, the whole 6-6, not a
TSSM), and method 5 is not reproduced. Details left open by the book, and the choices made:

* Method 2's Jacobian ∂G/∂(x, y, z, ψ, θ, φ) is computed by central differences (the book says
  it is computed numerically, seed L2647), step 1e-7 (m and rad).
* Method 3 uses the three platform points spanning the largest triangle (legs 1, 4 and 5 of
  Table 5.1's robot; the others follow by barycentric coordinates, eq. 4.28-4.29), unknowns
  OB_1, OB_3, OB_5, equations ‖B_iB_j‖² = l_ij² (3) and ‖A_kB_k‖² = ρ_k² (6); its constant
  Jacobian is the one at the initial estimate, the only point the book names for it.
* Divergence: an iterate that is not finite, a leg error above 1 m or ``max_iterations`` (50)
  updates. The book's "−" is any of these.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexapod_kinematics.geometry import N_LEGS, HexapodGeometry
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3

TOLERANCE = 1e-4
"""The book's threshold on the leg lengths, 0.01 cm (seed L2752), in metres."""
MAX_ITERATIONS = 50
DIVERGED_RESIDUAL = 1.0
"""m: a leg error above this is divergence."""

KINEMATIC_JACOBIAN_POSE = (0.0, 0.0, 40.0, 0.0, 0.0, 0.0)
"""cm and degrees (x, y, z, ψ, θ, φ): where method 1's constant Jacobian is evaluated (L2752)."""
EULER_JACOBIAN_POSE = (0.0, 0.0, 40.0, 0.0, 12.0, 0.0)
"""cm and degrees: where method 2's constant Jacobian is evaluated (seed L2752)."""

TABLE_4_8 = (  # (exact, initial estimate), cm and degrees, seed L2763-L2777
    ((3, 3, 40, 0, 0, 0), (2.9, 2.9, 39.9, 0.5, -0.5, 0.5)),
    ((3, 3, 40, 0, 0, 0), (0, 0, 40, 0, 0, 0)),
    ((3, 3, 40, 0, 0, 0), (2.95, 2.95, 39.95, 0.1, -0.1, 0.1)),
    ((3, 3, 40, 0, 0, 0), (0, 0, 45, 0, 0, 0)),
    ((4, -5, 47, 15, -10, 20), (0, 0, 45, 0, 0, 0)),
    ((2, -2, 46, 15, -10, 20), (0, 0, 45, 0, 0, 0)),
)
TABLE_4_9 = {  # µs on a Dell D400 at 1.2 GHz, None = "−" (no convergence), seed L2785-L2792
    'kinematic_jacobian': (2.4, 1.8, 1.3, 1.9, 6.1, 4.3),
    'euler_jacobian': (2.5, 3.2, 1.7, 3.1, None, None),
    'three_points': (3.87, 3.85, 3.86, 3.87, 4.04, 4.04),
    'polynomial_tssm': (39.9,) * 6,
    'interval': (300, 340, 300, 390, 460, 390),
}
METHODS = ('kinematic_jacobian', 'euler_jacobian', 'three_points')


def book_vector(row) -> np.ndarray:
    """(6,) X = (x, y, z m, ψ, θ, φ rad) of a book tuple (x, y, z cm, ψ, θ, φ degrees)."""
    x = np.asarray(row, dtype=float)
    return np.concatenate([x[:3] / 100.0, np.radians(x[3:])])


def book_pose(row) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) m, rotation (3, 3)) of a book tuple (x, y, z cm, ψ, θ, φ degrees, z-x-z)."""
    X = book_vector(row)
    return X[:3], euler_zxz_to_matrix(*X[3:])


def _check_start(start) -> np.ndarray:
    X = np.asarray(start, dtype=float)
    if X.shape != (6,) or not np.all(np.isfinite(X)):
        raise ValueError(f'start: expected 6 finite values (x, y, z m, ψ, θ, φ rad), got {start}')
    return X


@dataclasses.dataclass(frozen=True)
class ReferenceResult:
    """One run of a reference method: converged (max leg error ≤ tolerance), updates taken,
    the final pose (position (3,) m, rotation (3, 3)), its max leg error (m), and why it stopped
    ('converged', 'iteration_limit', 'diverged')."""

    converged: bool
    iterations: int
    position: np.ndarray
    rotation: np.ndarray
    residual: float
    reason: str


def _stop(residual: float, k: int, max_iterations: int, tolerance: float) -> str | None:
    if not math.isfinite(residual) or residual > DIVERGED_RESIDUAL:
        return 'diverged'
    if residual <= tolerance:
        return 'converged'
    if k >= max_iterations:
        return 'iteration_limit'
    return None


def kinematic_jacobian_qn(
    geometry: HexapodGeometry,
    rho,
    start,
    *,
    tolerance: float = TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
    jacobian_pose=KINEMATIC_JACOBIAN_POSE,
) -> ReferenceResult:
    """Method 1: X ← X + A (ρ − G(X)) with A = J(X_J) = (J⁻¹(X_J))⁻¹ constant, the update on the
    rotation matrix R ← exp(δθ̂) R (Merlet §4.6.1.2 (b), eq. 4.26-4.27 with the digest's sign fix:
    ``rotations.exp_so3``), J⁻¹ the kinematic Jacobian (rows [n_i, CB_i × n_i]).

    start : the initial estimate (x, y, z m, ψ, θ, φ rad, z-x-z), as the book gives it.
    jacobian_pose : book units (cm, degrees)."""
    rho = np.asarray(rho, dtype=float)
    X = _check_start(start)
    A = np.linalg.inv(inverse_jacobian(geometry, *book_pose(jacobian_pose)))
    p, R = X[:3].copy(), euler_zxz_to_matrix(*X[3:])
    k = 0
    while True:
        err = rho - leg_lengths(geometry, p, R)
        residual = float(np.max(np.abs(err)))
        reason = _stop(residual, k, max_iterations, tolerance)
        if reason is not None:
            return ReferenceResult(reason == 'converged', k, p, R, residual, reason)
        step = A @ err
        p = p + step[:3]
        R = exp_so3(step[3:]) @ R
        k += 1


def _euler_lengths(geometry: HexapodGeometry, X: np.ndarray) -> np.ndarray:
    return leg_lengths(geometry, X[:3], euler_zxz_to_matrix(*X[3:]))


def euler_jacobian(geometry: HexapodGeometry, X: np.ndarray, step: float = 1e-7) -> np.ndarray:
    """(6, 6) ∂G/∂(x, y, z, ψ, θ, φ) at X (m, rad) by central differences."""
    J = np.empty((N_LEGS, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = step
        J[:, j] = (_euler_lengths(geometry, X + d) - _euler_lengths(geometry, X - d)) / (2 * step)
    return J


def euler_jacobian_qn(
    geometry: HexapodGeometry,
    rho,
    start,
    *,
    tolerance: float = TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
    jacobian_pose=EULER_JACOBIAN_POSE,
) -> ReferenceResult:
    """Method 2: X = (x, y, z, ψ, θ, φ) (z-x-z), X ← X + A (ρ − G(X)) with A the inverse of the
    Euler-angle Jacobian at ``jacobian_pose`` (book units), constant; ``start`` as for method 1,
    its angles used as given (the book iterates on them)."""
    rho = np.asarray(rho, dtype=float)
    X = _check_start(start).copy()
    A = np.linalg.inv(euler_jacobian(geometry, book_vector(jacobian_pose)))
    k = 0
    while True:
        err = rho - _euler_lengths(geometry, X) if np.all(np.isfinite(X)) else np.full(6, np.nan)
        residual = float(np.max(np.abs(err)))
        reason = _stop(residual, k, max_iterations, tolerance)
        if reason is not None:
            R = euler_zxz_to_matrix(*X[3:]) if np.all(np.isfinite(X)) else np.full((3, 3), np.nan)
            return ReferenceResult(reason == 'converged', k, X[:3].copy(), R, residual, reason)
        X = X + A @ err
        k += 1


def three_point_basis(geometry: HexapodGeometry) -> tuple[tuple[int, int, int], np.ndarray]:
    """The three platform points of method 3 (the largest triangle) and the barycentric
    coordinates (6, 3) of every B_k in them (Merlet eq. 4.29): CB_k = Σ_j w_kj CB_j."""
    B = geometry.platform_points
    best, triple = -1.0, (0, 1, 2)
    for i in range(N_LEGS):
        for j in range(i + 1, N_LEGS):
            for k in range(j + 1, N_LEGS):
                area = np.linalg.norm(np.cross(B[j] - B[i], B[k] - B[i]))
                if area > best:
                    best, triple = area, (i, j, k)
    i, j, k = triple
    M = np.stack([B[j] - B[i], B[k] - B[i]], axis=1)  # (3, 2)
    coeff, *_ = np.linalg.lstsq(M, (B - B[i]).T, rcond=None)  # (2, 6)
    if np.max(np.abs(M @ coeff - (B - B[i]).T)) > 1e-9 * max(1.0, np.max(np.abs(B))):
        raise ValueError('three_points: the platform points are not coplanar (Merlet §4.6.1.2 d)')
    W = np.zeros((N_LEGS, 3))
    W[:, 0] = 1.0 - coeff[0] - coeff[1]
    W[:, 1] = coeff[0]
    W[:, 2] = coeff[1]
    return triple, W


def _three_point_residual(geometry, W, triple, sides2, rho, U):
    """(9,) equations and (9, 9) Jacobian at the unknowns U = (OB_i, OB_j, OB_k) (9,)."""
    P = U.reshape(3, 3)
    Bk = W @ P  # (6, 3) every platform point, base frame (eq. 4.28)
    legs = Bk - geometry.base_points
    F = np.empty(9)
    Jac = np.zeros((9, 9))
    for n, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
        d = P[a] - P[b]
        F[n] = d @ d - sides2[n]
        Jac[n, 3 * a : 3 * a + 3] = 2 * d
        Jac[n, 3 * b : 3 * b + 3] = -2 * d
    F[3:] = np.einsum('ij,ij->i', legs, legs) - rho**2
    for m in range(3):
        Jac[3:, 3 * m : 3 * m + 3] = 2 * legs * W[:, m : m + 1]
    return F, Jac


def _pose_from_points(geometry, triple, P):
    """(p, R) of the platform from the base-frame positions P (3, 3) of its three points."""
    Bp = geometry.platform_points[list(triple)]
    cp, cb = Bp.mean(axis=0), P.mean(axis=0)
    H = (Bp - cp).T @ (P - cb)  # Kabsch
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return cb - R @ cp, R


def three_points_qn(
    geometry: HexapodGeometry,
    rho,
    start,
    *,
    tolerance: float = TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
) -> ReferenceResult:
    """Method 3: unknowns the base-frame positions of three platform points (9), quasi-Newton
    with the Jacobian of the 9 equations constant at the initial estimate; converged when the leg
    lengths ‖A_kB_k‖ (B_k by eq. 4.28) are within ``tolerance``; ``start`` as for method 1."""
    rho = np.asarray(rho, dtype=float)
    X = _check_start(start)
    triple, W = three_point_basis(geometry)
    Bp = geometry.platform_points[list(triple)]
    sides2 = np.array([np.sum((Bp[a] - Bp[b]) ** 2) for a, b in ((0, 1), (0, 2), (1, 2))])
    P0 = X[:3] + Bp @ euler_zxz_to_matrix(*X[3:]).T
    U = P0.ravel()
    _, Jac = _three_point_residual(geometry, W, triple, sides2, rho, U)
    A = np.linalg.inv(Jac)
    k = 0
    while True:
        F, _ = _three_point_residual(geometry, W, triple, sides2, rho, U)
        Bk = W @ U.reshape(3, 3)
        err = rho - np.linalg.norm(Bk - geometry.base_points, axis=1)
        residual = float(np.max(np.abs(err))) if np.all(np.isfinite(U)) else math.nan
        reason = _stop(residual, k, max_iterations, tolerance)
        if reason is not None:
            if np.all(np.isfinite(U)):
                p, R = _pose_from_points(geometry, triple, U.reshape(3, 3))
            else:
                p, R = np.full(3, np.nan), np.full((3, 3), np.nan)
            return ReferenceResult(reason == 'converged', k, p, R, residual, reason)
        U = U - A @ F
        k += 1


REFERENCE_METHODS = {
    'kinematic_jacobian': kinematic_jacobian_qn,
    'euler_jacobian': euler_jacobian_qn,
    'three_points': three_points_qn,
}
