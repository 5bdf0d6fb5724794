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

Uniqueness ball and the tracking-safety test (``uniqueness_ball``, ``tracking_verdict``)
----------------------------------------------------------------------------------------
Merlet §4.6.1.3-4 (seed L2675, digest §2.9.3-4): when the direct kinematics runs in a control loop,
the sampling period, the platform's largest velocity and the last pose bound the new pose, so a
solution is the right one when the ball of guaranteed uniqueness about it contains the last pose
plus the largest motion possible in one sample: the true pose solves the same equations and lies
in that ball, and the ball holds one solution only. The radius above is Newton's *convergence*
radius; the test needs the (larger) *uniqueness* radius, in a metric where a box of possible
motion fits well. Both are stated here.

Metric. Y = (q, s w): the rotation coordinates are multiplied by a length s (m/rad, the
*certificate length*), and the ball is ‖Y‖∞ ≤ r, i.e. |q_k| ≤ r (m) and |w_k| ≤ r/s (rad). With
the ∞-norm on Y the ball is a box, which is the shape of the per-axis velocity limits; s is chosen
once (``certificate_length``) so that the box of one sample's motion is as small as possible
relative to the ball at the home pose. Changing the variables changes nothing about the roots.

Bound Γ_i(H) ≥ Σ_jk |∂²f_i/∂Y_j∂Y_k| on the ball ‖Y‖∞ ≤ H (``hessian_sum_bound``). With
u = exp(ŵ) c, u_k = ∂u/∂w_k, u_jk = ∂²u/∂w_j∂w_k and P = I − n nᵀ, the Hessian of ρ is
P/ρ (q-q), e_jᵀ P u_k/ρ (q-w) and n·u_jk + u_jᵀ P u_k/ρ (w-w), times 1/s per w index. Its values
at the estimate (subscript 0: u_k0 = e_k × c, n0·u_jk0 = ½(n0_k c_j + n0_j c_k) − (n0·c) δ_jk)
give four numbers per leg (``curvature_terms``): a = ‖n0‖₁, b = Σ_k ‖P0 u_k0‖₁,
c = Σ_k ‖P0 u_k0‖₂, d = Σ_jk |n0·u_jk0|. On the ball, with θ = √3 H/s ≥ ‖w‖₂:
- the legs move by at most δ = √3 H (1 + r_b/s) (‖q‖₂ ≤ √3H, ‖(e^ŵ − I)c‖ ≤ θ r_b), so
  ρ ≥ ρ_min = ρ0 − δ and ‖n − n0‖₂ ≤ ε = 2δ/ρ0, ‖P − P0‖₂ ≤ 2ε;
- from the series of e^ŵ (‖∂ŵᵐ/∂w_k‖ ≤ m‖w‖ᵐ⁻¹, ‖∂²ŵᵐ/∂w_j∂w_k‖ ≤ m(m−1)‖w‖ᵐ⁻²):
  ‖u_k‖, ‖u_jk‖ ≤ g = r_b e^θ and ‖u_k − u_k0‖, ‖u_jk − u_jk0‖ ≤ η = r_b (e^θ − 1);
- so ‖P u_k − P0 u_k0‖₂ ≤ κ = 2εg + η and |n·u_jk − n0·u_jk0| ≤ εg + η.
Summing the entries (Σ_jk |δ_jk − n_j n_k| = 1 + ‖n‖₁² exactly, ‖x‖₁ ≤ √3 ‖x‖₂,
|u_jᵀ P u_k| ≤ ‖P u_j‖ ‖P u_k‖):
  Γ_i = (1 + (a + √3 ε)²)/ρ_min + 2 (b + 3√3 κ)/(s ρ_min)
        + (d + 9 (εg + η) + (c + 3κ)²/ρ_min)/s².
At H = 0 it is the exact sum of the Hessian's entries up to the triangle inequality in the w-w
block (for the left hand at home, s = 0.1 m/rad: Γ = 21-24 against 21-24 by finite
differences; a bound from ‖n‖₁ ≤ √3 and ‖u_k‖ ≤ r_b alone would be 104).

Affine-covariant Kantorovich theorem (Deuflhard, *Newton Methods for Nonlinear Problems*, 2004,
Thm 2.1; Deuflhard & Heindl 1979). With M = J(Y0)⁻¹ in Y (the rows of (J⁻¹)⁻¹ for w times s),
D = {‖Y‖∞ ≤ H} and x, y ∈ D: row i of J(y) − J(x) is ∫ Hess f_i (y − x), of ℓ1 norm
≤ Γ_i ‖y − x‖∞, so ‖M (J(y) − J(x))‖∞ ≤ ω0 ‖y − x‖∞ with ω0 = max_r Σ_i |M_ri| Γ_i. If
α = ‖M f(Y0)‖∞ (the Newton step at the estimate), h = α ω0 ≤ 1/2 and ρ₋ = (1 − √(1 − 2h))/ω0 ≤ H,
there is a solution within ρ₋ of Y0 and it is the only one in the open ball of radius
ρ₊ = (1 + √(1 − 2h))/ω0 within D: the **uniqueness radius** r = min(ρ₊, H). At a converged
estimate (α ≈ 1e-13) r ≈ 2/ω0, against about 1/(2 n A0 C) for the convergence radius (A0 C ≥ ω0/n):
weighting each leg's curvature by its own column of M gains another factor of 1-2 over A0 C. H is
near the fixed point of H = ρ₊(H) (ρ₊ decreases with H, so every D with H ≤ the fixed point
gives r = H and every larger one r = ρ₊(H)): from H = ρ₊(0), ``UNIQUENESS_ITERATIONS``
evaluations each followed by H ← √(H ρ₊(H)) (the plain substitution oscillates), keeping the
largest valid r; that is within 0.5 % of the fixed point's for both presets.

Tracking test. The last certified pose (p₀, R₀), taken dt seconds before, and per-axis speed bounds
v_k (m/s) and ‖Ω‖ ≤ ω (rad/s) put the platform at (p, R) with |p_k − p₀,k| ≤ v_k dt and
angle(R R₀ᵀ) ≤ ω dt. About the new estimate (p̂, R̂) this is inside the box
|q_k| ≤ |p̂_k − p₀,k| + v_k dt, ‖w‖∞ ≤ ‖w‖₂ = angle(R R̂ᵀ) ≤ angle(R̂ R₀ᵀ) + ω dt (the angle is a
metric on SO(3)). Certified when both are below r: max_k(|Δp_k| + v_k dt) < r and
s (angle + ω dt) < r; the margin is r minus the larger of the two (m, in the metric above).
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
from hexapod_kinematics.rotations import log_so3

N_UNKNOWNS = 6
SQRT3 = math.sqrt(3.0)
UNIQUENESS_ITERATIONS = 3
"""Evaluations of the uniqueness ball on D = {‖Y‖∞ ≤ H}, H ← √(H ρ₊(H)) from H = ρ₊(0)."""
CERTIFICATE_LENGTHS = np.geomspace(1e-3, 10.0, 41)
"""Candidate certificate lengths s (m/rad) searched by ``certificate_length``."""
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


# ---- uniqueness ball and the tracking-safety test (module docstring) -------------------------


def curvature_terms(directions: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """(4, 6): per leg a = ‖n‖₁, b = Σ_k ‖P (e_k × c)‖₁, c = Σ_k ‖P (e_k × c)‖₂ and
    d = Σ_jk |½(n_k c_j + n_j c_k) − (n·c) δ_jk| at the estimate: directions n (6, 3) and platform
    arms c = R b (6, 3), m (module docstring)."""
    out = np.zeros((4, 6))
    eye = np.eye(3)
    for i in range(6):
        n, c = directions[i], arms[i]
        out[0, i] = np.abs(n).sum()
        for k in range(3):
            v = np.cross(eye[k], c)
            pv = v - n * (n @ v)
            out[1, i] += np.abs(pv).sum()
            out[2, i] += math.sqrt(pv @ pv)
        nc = n @ c
        sym = 0.5 * (np.outer(c, n) + np.outer(n, c)) - nc * eye
        out[3, i] = np.abs(sym).sum()
    return out


def hessian_sum_bound(
    rho: np.ndarray, platform_radii: np.ndarray, H: float, length: float, terms: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Γ (6,) ≥ Σ_jk |∂²f_i/∂Y_j∂Y_k| on the ball ‖Y‖∞ ≤ H of Y = (q, s w), s = ``length`` m/rad,
    and ρ_min (6,) m on that ball. rho (6,) m at the estimate, platform_radii (6,) m = ‖b_i‖,
    terms (4, 6) = ``curvature_terms`` there. Γ_i is ``inf`` where ρ_min ≤ 0. Derivation:
    module docstring. (The operations are those of the compiled kernel, ``dk_compiled``.)"""
    inv_s = 1.0 / length
    theta = SQRT3 * H * inv_s
    g = platform_radii * math.exp(theta)
    eta = platform_radii * math.expm1(theta)
    k1 = SQRT3 * (1.0 + platform_radii * inv_s)  # δ = k1 H
    delta = k1 * H
    eps = (2.0 * k1 / rho) * H
    rho_min = rho - delta
    kappa = 2.0 * eps * g + eta
    a, b, c, d = terms
    with np.errstate(divide='ignore', invalid='ignore'):
        inv = 1.0 / rho_min
        gamma = (
            (1.0 + (a + SQRT3 * eps) ** 2) * inv
            + 2.0 * (b + 3.0 * SQRT3 * kappa) * inv_s * inv
            + (d + 9.0 * (eps * g + eta) + (c + 3.0 * kappa) ** 2 * inv) * (inv_s * inv_s)
        )
    return np.where(rho_min > 0.0, gamma, math.inf), rho_min


@dataclasses.dataclass(frozen=True)
class UniquenessBall:
    """The ball of guaranteed uniqueness about an estimate, in the metric Y = (q, s w).

    radius : r = min(ρ₊, H), m (|q_k| < r, |w_k| < r/s); NaN when not certified.
    length : s, m/rad. alpha : ‖M f(Y0)‖∞ (the Newton step), m. omega0 : the affine Lipschitz
    constant on D, 1/m. h = α ω0. inner : ρ₋, the distance within which the root lies, m.
    H : the radius of D, m.
    """

    radius: float
    length: float
    alpha: float
    omega0: float
    h: float
    inner: float
    H: float

    @property
    def certified(self) -> bool:
        return self.radius == self.radius


def _rho_plus(M_abs, alpha, rho, radii, length, terms, H):
    gamma, _ = hessian_sum_bound(rho, radii, H, length, terms)
    omega0 = float(np.max(M_abs @ gamma))
    h = alpha * omega0
    if not (h <= 0.5):  # also NaN / inf
        return math.nan, math.nan, omega0, h
    root = math.sqrt(1.0 - 2.0 * h)
    return (1.0 + root) / omega0, (1.0 - root) / omega0, omega0, h


def uniqueness_ball(
    M: np.ndarray,
    step: np.ndarray,
    rho: np.ndarray,
    platform_radii: np.ndarray,
    length: float,
    terms: np.ndarray,
) -> UniquenessBall:
    """The uniqueness ball about an estimate from M = (J⁻¹)⁻¹ (6, 6) (the inverse of Merlet's
    J⁻¹ there, m and rad columns), ``step`` = M f (6,) (the Newton step, m and rad), the leg
    lengths ``rho`` (6,) m there, ‖b_i‖ (6,) m, the certificate length s (m/rad) and the
    ``curvature_terms`` (4, 6) there."""
    scale = np.array([1.0, 1.0, 1.0, length, length, length])
    M_abs = np.abs(M) * scale[:, None]
    alpha = float(np.max(np.abs(step) * scale))
    args = (M_abs, alpha, rho, platform_radii, length, terms)
    nan = math.nan
    best = UniquenessBall(nan, length, alpha, nan, nan, nan, nan)
    H = _rho_plus(*args, 0.0)[0]
    for _ in range(UNIQUENESS_ITERATIONS):
        if not (H == H and H > 0.0):
            break
        outer, inner, omega0, h = _rho_plus(*args, H)
        if outer == outer and inner <= H and not (min(outer, H) <= best.radius):
            best = UniquenessBall(min(outer, H), length, alpha, omega0, h, inner, H)
        H = math.sqrt(H * outer)  # the geometric mean: H ← ρ₊(H) would oscillate
    return best


def uniqueness_certificate(
    geometry: HexapodGeometry,
    position: np.ndarray,
    rotation: np.ndarray,
    leg_lengths,
    length: float,
    pivot_tolerance: float = 1e-10,
) -> UniquenessBall:
    """``uniqueness_ball`` of the pose (position (3,) m, rotation (3, 3)) as a solution for
    ``leg_lengths`` (6,) m, certificate length ``length`` m/rad. Not certified where J⁻¹ is
    numerically singular (the pivot test of ``certify_solution``)."""
    legs = leg_kinematics(geometry, np.asarray(position, float), np.asarray(rotation, float))
    J = inverse_jacobian_from_legs(legs)
    f = legs.lengths - np.asarray(leg_lengths, dtype=float)
    lu, piv, _info = lapack.dgetrf(J)
    d = np.abs(np.diag(lu))
    if not np.all(np.isfinite(lu)) or d.min() <= max(pivot_tolerance * d.max(), 1e-300):
        nan = math.nan
        return UniquenessBall(nan, length, nan, nan, nan, nan, nan)
    M = _inverse_from_lu(lu, piv)
    radii = np.linalg.norm(geometry.platform_points, axis=1)
    terms = curvature_terms(legs.directions, legs.platform_arms)
    return uniqueness_ball(M, M @ f, legs.lengths, radii, length, terms)


@dataclasses.dataclass(frozen=True)
class TrackingVerdict:
    """The tracking-safety test of one estimate (module docstring), lengths in m, angles in rad.

    certified : the ball contains every pose the platform can have reached. margin : r minus the
    larger requirement (m, metric Y; negative when refused, NaN without a ball).
    need_translation : max_k(|Δp_k| + v_k dt); need_rotation : s (angle + ω dt) (both m).
    dp : max_k |Δp_k| from the last certified pose; dtheta : the angle from it.
    """

    certified: bool
    margin: float
    need_translation: float
    need_rotation: float
    dp: float
    dtheta: float


def tracking_verdict(
    radius: float,
    position: np.ndarray,
    rotation: np.ndarray,
    previous_position: np.ndarray,
    previous_rotation: np.ndarray,
    dt: float,
    translation_speed: np.ndarray,
    angular_speed: float,
    length: float,
) -> TrackingVerdict:
    """Is the estimate (position (3,) m, rotation (3, 3)) with uniqueness ``radius`` (m, metric Y
    of certificate length ``length``) the pose of a platform that was at the previous certified
    pose ``dt`` s before and moves at most ``translation_speed`` (3,) m/s per axis and
    ``angular_speed`` rad/s? (Merlet §4.6.1.3, seed L2675; module docstring.)"""
    d = np.abs(np.asarray(position, float) - np.asarray(previous_position, float))
    dtheta = float(np.linalg.norm(log_so3(np.asarray(rotation) @ np.asarray(previous_rotation).T)))
    need_t = float(np.max(d + np.asarray(translation_speed, float) * dt))
    need_w = length * (dtheta + angular_speed * dt)
    need = max(need_t, need_w)
    margin = radius - need
    return TrackingVerdict(bool(margin > 0.0), margin, need_t, need_w, float(np.max(d)), dtheta)


def motion_bounds(velocity_max) -> tuple[np.ndarray, float]:
    """(per-axis translation speeds (3,) m/s, ‖Ω‖ bound rad/s) from per-axis limits (6,)
    (x, y, z m/s, rx, ry, rz rad/s, as a preset's ``motion.velocity_max``): ‖Ω‖ ≤ the 2-norm of
    the rotational limits (hexapod_control.trajectory_paths: ‖Ω‖ ≤ ‖φ̇‖)."""
    v = np.asarray(velocity_max, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)) or np.any(v < 0.0):
        raise ValueError(f'velocity_max: expected 6 finite values >= 0, got {v.tolist()}')
    return v[:3].copy(), float(np.linalg.norm(v[3:]))


def certificate_length(geometry: HexapodGeometry, velocity_max) -> float:
    """The certificate length s (m/rad) that makes one sample's motion smallest against the
    uniqueness ball at the home pose: the s of ``CERTIFICATE_LENGTHS`` maximising
    min(r(s)/max_k v_k, r(s)/(s ω)). With no translation or no rotation allowed, the other term."""
    v, w = motion_bounds(velocity_max)
    vmax = float(np.max(v))
    p, R = geometry.home_position, geometry.home_rotation
    rho = leg_kinematics(geometry, p, R).lengths
    best, best_s = -math.inf, float(np.mean(np.linalg.norm(geometry.platform_points, axis=1)))
    for s in CERTIFICATE_LENGTHS:
        r = uniqueness_certificate(geometry, p, R, rho, float(s)).radius
        if r != r:
            continue
        score = min(r / vmax if vmax > 0 else math.inf, r / (s * w) if w > 0 else math.inf)
        if score == math.inf:
            score = r
        if score > best:
            best, best_s = score, float(s)
    return best_s
