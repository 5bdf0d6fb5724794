"""Kantorovich certification of a direct-kinematics solution (Merlet §4.6.1.4, seed L2679-L2716).

The book's statement (digest seed-ch1-4 §2.9.4, with the OCR fix of condition 3): for f(X) = 0 of
dimension n, with the ∞-norm ‖A‖ = max_i Σ_j |a_ij| and the ball Ū = {‖X − X0‖ ≤ H},

1. J(X0) is invertible and ‖J(X0)⁻¹‖ ≤ A0;
2. ‖J(X0)⁻¹ f(X0)‖ ≤ B0 ≤ H/2 (Merlet eq. 4.30);
3. Σ_k |∂²f_i/∂x_j∂x_k| ≤ C for all i, j and all X in Ū (the seed prints ∂x_i∂x_j, an OCR slip);
4. μ0 = 2 n A0 B0 C ≤ 1 (Merlet eq. 4.31);

then Newton converges from X0 to the unique root in Ū. The book quotes the size of the convergence
domain as min(B0, 1/(2 n A0 C)); ``kantorovich_radius`` reproduces its example (A0 = 0.214,
B0 = 3.328, C = 4, n = 9 gives 0.0649, printed 0.0648; there μ0 ≈ 51 > 1, so the book's use of the
theorem is an illustration, digest §2.9.4).

For our own direct kinematics the certificate is made rigorous as follows (``certify_solution``).

Formulation. X = (q, w) ∈ R⁶ are coordinates about the estimate (p0, R0): the pose is
(p0 + q, exp(ŵ) R0), and f_i(X) = ρ_i(X) − ρ_i,measured with ρ_i = ‖l_i‖,
l_i = p0 + q + exp(ŵ) c_i − a_i, c_i = R0 b_i. At X = 0 the Jacobian of f is exactly Merlet's
J⁻¹ (rows [n_i, CB_i × n_i], eq. 5.30), so A0 = ‖(J⁻¹)⁻¹‖∞ and B0 = ‖(J⁻¹)⁻¹ f(X0)‖∞ (the next
Newton step). Norm: ∞-norm on X, so the ball is |q_k| ≤ H (metres) and |w_k| ≤ H (radians).

Bound C(H) (condition 3). With u = exp(ŵ) c (|c| = r_b = ‖b_i‖), P = I − n nᵀ:
  ∂²ρ/∂x_j∂x_k = n·∂²l/∂x_j∂x_k + (∂l/∂x_j)ᵀ P (∂l/∂x_k) / ρ,
so |∂²ρ/∂x_j∂x_k| ≤ ‖∂²l/∂x_j∂x_k‖ + |(∂l/∂x_j)ᵀ P (∂l/∂x_k)| / ρ, with ‖P‖₂ = 1.
- Translation: ∂l/∂q_j = e_j, ∂²l/∂q∂x = 0, and for any unit n,
  Σ_k |δ_jk − n_j n_k| = 1 − n_j² + |n_j| Σ_{k≠j} |n_k| ≤ 1 − n_j² + √2 |n_j| √(1 − n_j²)
  ≤ (1 + √3)/2 (Cauchy-Schwarz, then n_j = sin t), so the q-q block adds (1 + √3)/(2ρ) per row.
- Rotation: u = Σ_m ŵᵐ c / m! with ‖ŵ‖₂ = ‖w‖₂ ≤ √3 H and ‖ê_j‖₂ = 1; differentiating term by
  term, ‖∂(ŵᵐ)/∂w_j‖ ≤ m ‖w‖ᵐ⁻¹ and ‖∂²(ŵᵐ)/∂w_j∂w_k‖ ≤ m(m − 1) ‖w‖ᵐ⁻², whose series both sum
  to e^‖w‖, so ‖∂u/∂w_j‖ ≤ g = r_b e^{√3H} and ‖∂²u/∂w_j∂w_k‖ ≤ g.
- On the ball ρ ≥ ρ_min = ρ(X0) − √3 H (1 + r_b) (|Δq| ≤ √3H, and a rotation by ‖w‖ moves c by
  at most ‖w‖ r_b).
Summing over k (3 translation and 3 rotation coordinates):
  rows j ∈ q:  Σ_k ≤ ((1 + √3)/2 + 3g) / ρ_min,
  rows j ∈ w:  Σ_k ≤ 3g / ρ_min + 3g + 3g² / ρ_min,
and C(H) is the largest of these over the six legs. The test suite checks C(H) against
finite-difference Hessians at random points of the ball.

Radius. Condition 3 makes J Lipschitz with γ = n C in the ∞-norm (|J_ij(X) − J_ij(Y)| ≤
C ‖X − Y‖∞, summed over j). With h = A0 γ B0 = μ0/2 ≤ 1/2 the Kantorovich theorem
(Ortega-Rheinboldt 12.6.2) puts a root x* within t* = 2 B0 / (1 + √(1 − 2h)) of X0, unique in the
ball of radius t** = (1 + √(1 − 2h)) / (A0 γ) (intersected with Ū). By the Banach lemma
‖J(x*)⁻¹‖ ≤ β* = A0 / (1 − A0 γ t*), and Newton started anywhere within
r = min(1 / (2 β* γ), H − t*) of x* converges quadratically to it (Dennis-Schnabel, Thm 5.2.1:
the book's 1/(2 n A0 C) term is this radius). The certified radius returned is
  radius = min(r − t*, t**, H):
inside the ball of that radius about the estimate there is exactly one solution of the direct
kinematics, and Newton (in the coordinates above) converges to it from every point of that ball.
Another assembly mode therefore cannot lie within ``radius`` of the estimate. H is chosen by one
fixed-point step H = 2 t* + 1/(2 β* γ) with γ evaluated at H = 0; every constant is then evaluated
again on that ball, so the radius is about 1/(2 β* γ(H)) − t*, within ~0.1 % of the best H.
NaN when a condition fails (singular J, μ0 > 1, ρ_min ≤ 0). The constants are evaluated in
floating point (not interval arithmetic); the bounds are loose by orders of magnitude more than
the rounding errors involved.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math

import numpy as np
from scipy.linalg import lapack

from hexapod_kinematics.geometry import HexapodGeometry
from hexapod_kinematics.inverse_kinematics import leg_kinematics
from hexapod_kinematics.jacobian import inverse_jacobian_from_legs

N_UNKNOWNS = 6
SQRT3 = math.sqrt(3.0)
ROW_SUM_P = 0.5 * (1.0 + SQRT3)
"""max over unit n and row j of Σ_k |δ_jk − n_j n_k| (certification module docstring)."""


def _inverse_from_lu(lu: np.ndarray, piv: np.ndarray) -> np.ndarray:
    """(6, 6) inverse from LAPACK LU factors, one right-hand side at a time: multi-RHS getrs goes
    through OpenBLAS's threaded path, which is several times slower for 6x6 on a busy machine."""
    columns = [lapack.dgetrs(lu, piv, e)[0] for e in np.eye(N_UNKNOWNS)]
    return np.stack(columns, axis=1)


def kantorovich_mu(A0: float, B0: float, C: float, n: int) -> float:
    """μ0 = 2 n A0 B0 C (Merlet eq. 4.31); the theorem applies when μ0 ≤ 1."""
    return 2.0 * n * A0 * B0 * C


def kantorovich_radius(A0: float, B0: float, C: float, n: int) -> float:
    """The book's size of the convergence domain, min(B0, 1/(2 n A0 C)) (Merlet §4.6.1.4).

    For the book's example (A0 = 0.214, B0 = 3.328, C = 4, n = 9, seed L2716) this is 0.0649; the
    book prints 0.0648. It is reported whatever μ0 is: check ``kantorovich_mu`` ≤ 1 separately.
    """
    return min(B0, 1.0 / (2.0 * n * A0 * C))


def second_derivative_bound_batch(
    rho: np.ndarray, platform_radii: np.ndarray, H: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``second_derivative_bound`` for N poses at once: rho (N, 6) m, platform_radii (6,) m, H (N,)
    ball radii; returns C (N,) (``inf`` where ρ_min ≤ 0) and the smallest leg length on each
    ball (N,). The formula (module docstring) lives here; the scalar form calls it."""
    s = SQRT3 * np.asarray(H, dtype=float)
    g = platform_radii[None, :] * np.exp(s)[:, None]
    rho_min = rho - s[:, None] * (1.0 + platform_radii[None, :])
    with np.errstate(divide='ignore', invalid='ignore'):
        rows_q = (ROW_SUM_P + 3.0 * g) / rho_min
        rows_w = 3.0 * g / rho_min + 3.0 * g + 3.0 * g * g / rho_min
    C = np.maximum(rows_q.max(axis=1), rows_w.max(axis=1))
    smallest = rho_min.min(axis=1)
    return np.where(smallest > 0.0, C, math.inf), smallest


def second_derivative_bound(
    rho: np.ndarray, platform_radii: np.ndarray, H: float
) -> tuple[float, float]:
    """The bound C(H) of condition 3 for our formulation, and the smallest leg length on the ball.

    rho (6,) m: leg lengths at the estimate; platform_radii (6,) m: ‖b_i‖; H: ball radius
    (∞-norm, m and rad). Returns (C, ρ_min); C is ``inf`` when ρ_min ≤ 0. Derivation: module
    docstring.
    """
    C, smallest = second_derivative_bound_batch(np.asarray(rho)[None, :], platform_radii, [H])
    return float(C[0]), float(smallest[0])


def separation_bound_batch(geometry: HexapodGeometry, P: np.ndarray, Rs: np.ndarray) -> np.ndarray:
    """(N,) certified lower bound on the distance from each pose (P (N, 3) m, Rs (N, 3, 3)) to
    any *other* real assembly mode with the same leg lengths: the Kantorovich radius of the pose
    as a solution of its own direct kinematics (``certify_solution`` with f(X0) = 0, so B0 = 0
    and the radius is 1 / (2 n A0 C(H)) on the ball H = 1 / (2 n A0 C(0))). Distance in the chart
    of the module docstring, max(‖Δp‖∞ m, ‖log(R_other R0ᵀ)‖∞ rad). 0 where J⁻¹ is singular
    (two modes may meet there). Vectorised: a few µs per pose."""
    P = np.asarray(P, dtype=float)
    Rs = np.asarray(Rs, dtype=float)
    arms = np.einsum('nij,kj->nki', Rs, geometry.platform_points)
    legs = P[:, None, :] + arms - geometry.base_points
    rho = np.sqrt(np.einsum('nki,nki->nk', legs, legs))
    n = legs / rho[..., None]
    J = np.concatenate([n, np.cross(arms, n)], axis=2)
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        inv = np.full_like(J, np.nan)
        for k in range(J.shape[0]):
            with contextlib.suppress(np.linalg.LinAlgError):
                inv[k] = np.linalg.inv(J[k])
    A0 = np.abs(inv).sum(axis=2).max(axis=1)
    radii = np.linalg.norm(geometry.platform_points, axis=1)
    C0, _ = second_derivative_bound_batch(rho, radii, np.zeros(P.shape[0]))
    with np.errstate(divide='ignore', invalid='ignore'):
        H = 1.0 / (2.0 * N_UNKNOWNS * A0 * C0)
        C, _ = second_derivative_bound_batch(rho, radii, np.where(np.isfinite(H), H, 0.0))
        radius = 1.0 / (2.0 * N_UNKNOWNS * A0 * C)
    # LU-pivot test of certify_solution, in condition-number form: floating point cannot tell
    # the modes apart there.
    singular = ~np.isfinite(A0) | (A0 * np.abs(J).sum(axis=2).max(axis=1) > 1e10)
    return np.where(singular | ~np.isfinite(radius), 0.0, radius)


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The outcome of ``certify_solution``; lengths in m, angles in rad (∞-norm balls).

    radius : certified radius about the estimate (NaN if not certified).
    A0, B0 : ‖J⁻¹‖∞ and the Newton-step norm at the estimate (J = Jacobian of f, i.e. Merlet J⁻¹).
    C : the second-derivative bound on the ball of radius H; mu0 = 2 n A0 B0 C.
    H : the ball on which the bounds hold; t_star : distance from the estimate to the root found.
    """

    radius: float
    A0: float
    B0: float
    C: float
    H: float
    mu0: float
    t_star: float
    certified: bool


def _radius_from_constants(
    A0: float, B0: float, rho: np.ndarray, platform_radii: np.ndarray
) -> Certificate:
    nan = math.nan
    # One fixed-point step from H = 0 for the ball: H = 2 t* + 1/(2 β* γ(0)).
    C, _rho_min = second_derivative_bound(rho, platform_radii, 0.0)
    gamma = N_UNKNOWNS * C
    h = A0 * gamma * B0
    if not (h <= 0.5):
        return Certificate(nan, A0, B0, C, 0.0, 2.0 * h, nan, False)
    t_star = 2.0 * B0 / (1.0 + math.sqrt(1.0 - 2.0 * h))
    if not (A0 * gamma * t_star < 1.0):
        return Certificate(nan, A0, B0, C, 0.0, 2.0 * h, t_star, False)
    H = 2.0 * t_star + (1.0 - A0 * gamma * t_star) / (2.0 * A0 * gamma)
    C, _rho_min = second_derivative_bound(rho, platform_radii, H)
    gamma = N_UNKNOWNS * C
    h = A0 * gamma * B0
    mu0 = 2.0 * h
    if not (h <= 0.5):
        return Certificate(nan, A0, B0, C, H, mu0, nan, False)
    root = math.sqrt(1.0 - 2.0 * h)
    t_star = 2.0 * B0 / (1.0 + root)
    t_2star = (1.0 + root) / (A0 * gamma)
    if not (A0 * gamma * t_star < 1.0):
        return Certificate(nan, A0, B0, C, H, mu0, t_star, False)
    beta_star = A0 / (1.0 - A0 * gamma * t_star)
    r_conv = min(1.0 / (2.0 * beta_star * gamma), H - t_star)
    radius = min(r_conv - t_star, t_2star, H)
    if not (radius >= t_star and radius > 0.0):
        return Certificate(nan, A0, B0, C, H, mu0, t_star, False)
    return Certificate(radius, A0, B0, C, H, mu0, t_star, True)


def certify_solution(
    geometry: HexapodGeometry,
    position: np.ndarray,
    rotation: np.ndarray,
    leg_lengths,
    pivot_tolerance: float = 1e-10,
) -> Certificate:
    """Kantorovich certificate of the pose (position (3,) m, rotation (3, 3)) as a solution of the
    direct kinematics for ``leg_lengths`` (6,) m. See the module docstring for what is proven.

    Not certified when J⁻¹ is numerically singular (min |U_kk| ≤ ``pivot_tolerance`` · max |U_kk|
    in its LU factors, the test of ``DirectKinematics``): floating point cannot certify there.
    """
    legs = leg_kinematics(geometry, np.asarray(position, float), np.asarray(rotation, float))
    J = inverse_jacobian_from_legs(legs)
    f = legs.lengths - np.asarray(leg_lengths, dtype=float)
    lu, piv, _info = lapack.dgetrf(J)
    d = np.abs(np.diag(lu))
    nan = math.nan
    if not np.all(np.isfinite(lu)) or d.min() <= max(pivot_tolerance * d.max(), 1e-300):
        return Certificate(nan, math.inf, nan, nan, nan, nan, nan, False)
    inv = _inverse_from_lu(lu, piv)
    A0 = float(np.max(np.sum(np.abs(inv), axis=1)))
    B0 = float(np.max(np.abs(lapack.dgetrs(lu, piv, f)[0])))
    radii = np.linalg.norm(geometry.platform_points, axis=1)
    return _radius_from_constants(A0, B0, legs.lengths, radii)
