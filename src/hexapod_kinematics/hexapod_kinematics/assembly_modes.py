"""Every solution of the direct kinematics, offline (Merlet §4.3, §4.5; seed L2177-L2461).

The general 6-UPS has 40 complex solutions, real or not (Ronga, Raghavan; Merlet §4.3.5.1, seed
L2436), and no closed form; the book's exact all-solution methods (Gröbner bases, interval
analysis) take seconds to a minute (seed L2453). Two methods here:

* ``all_assembly_modes`` (complete): homotopy continuation, certified.
* ``assembly_modes`` (the older multistart search): a cross-check that cannot prove completeness.

Method choice. Interval branch-and-bound (§4.6.2) certifies the real solutions in a box, but its
run time is hard to predict (seed L2448) and it says nothing of the complex ones; elimination to
Husty's degree-40 polynomial is not certified and ill-conditioned (seed L2444). Homotopy is
"usually slow" in the book (seed L2445) because Raghavan tracked 960 paths (seed L5995); here a
parameter homotopy tracks 40, in a compiled tracker of our own (``homotopy_compiled``, numba
complex128; no new binary dependency), and the count is what certifies: no instance has more
than 40 isolated solutions (the generic count bounds every specialisation, Morgan-Sommese), so
40 distinct certified roots are all of them.

Formulation (Husty 1996, Wampler 1996): the Study parameters z = (x, y) ∈ P⁷ of the pose, x the
rotation quaternion and y = ½ t x (t the translation as a pure quaternion). Multiplying the leg
equation ‖R b_i + t − a_i‖² = ρ_i² (Merlet eq. 3.10) by N = x·x gives a quadric in z:

    F_i = (‖a_i‖² + ‖b_i‖² − ρ_i²) N − 2 a_iᵀ R̃(x) b_i + 4 y·y + 4 (x b_i − a_i x)·y = 0,

(R̃ = N R, quaternion products, a_i and b_i pure), with the Study quadric S = x·y = 0 (t is
pure) and a random chart v·z = 1: 8 equations, 8 unknowns, 7 of them quadrics. The points
x = 0 (the exceptional generator) and x·x = 0 satisfy no Euclidean pose: a path ending there is
"at infinity".

Start system. Once per process (``start_system``, about 0.2-0.4 s here): a random complex
instance (``START_SEED``) is solved by the total-degree homotopy (1 − t) F + γ t G,
G_k = z_k² − z_0², 2⁷ = 128 paths from (1, ±1, ..., ±1); 40 end at finite certified solutions,
88 on the set x = 0. Every solve then tracks the parameter homotopy F(z; p(s)),
p(s) = (1 − s) p_target + s p_start, s = γ t / (1 + (γ − 1) t) (the gamma trick: a random
complex γ, so the path in the parameter line avoids its finitely many singular points with
probability one), 40 paths from those 40 solutions: p = (a_i, b_i, ρ_i²) of the six legs, the
target scaled by its mean leg length.

Tracker: 4th-order Runge-Kutta predictor, Newton corrector (≤ 3 iterations, contracting,
tolerance 1e-10), adaptive step. Endgame: paths whose endpoint is singular (at infinity) slow
down near t = 0 and are followed to t = 1e-11 or until the step collapses below t = 1e-4, then
classified from the endpoint: a nonsingular root with x ≠ 0, x·x ≠ 0 is finite; x or x·x → 0 is
at infinity; anything else singular; a path stopped above t = 1e-4 failed. Every finite endpoint
is refined by Newton on the original real-coefficient system, certified by Kantorovich's
theorem (exact Lipschitz constant: the Jacobian of quadrics is linear; the certified balls must
be disjoint), then the real ones (|Im| ≤ 1e-8 at x·x = 1) are refined again by Newton on the
pose (Merlet's J⁻¹): every leg-length residual below 1e-11 m on robots of 0.1-0.5 m. A run
with a failed path or two paths on one solution, or one that finds fewer than 40, is repeated
with a new γ and the solutions merged, until 40 or until a clean run adds nothing: never a
silent shortfall.

Measured here (shared 2-core VM): the tests' 20 and the bench's 24 seeded random non-planar 6-6
robots, and a one-off run over 150 more and 40 planar ones (metres and unit-scale), each at a
random pose: 40 certified solutions every time, in one run, the true pose among the real ones,
largest residual 3.5e-12 m, 30-60 ms per solve (43 ms median, 1800-2600 predictor-corrector
steps); the total-degree homotopy (128 paths) gives the same 40 in about 3x the time. The TSSM
of Table 4.3 (seed L2263): 16 finite solutions, all real, the Table 4.4 modes; its 24 other
paths end at x·x = 0, and a second γ agrees (~110 ms in all). The two symmetric planar presets
(inria_left_hand, pi_h811): 28 finite and 12 at infinity (a perturbation of 1e-3 of their
anchors brings those 12 back from ~10⁴ leg lengths away: a special geometry, not a lost path).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time

import numpy as np

from hexapod_kinematics import homotopy_compiled as _hc
from hexapod_kinematics.geometry import N_LEGS, HexapodGeometry
from hexapod_kinematics.rotations import log_so3, quaternion_to_matrix


@dataclasses.dataclass(frozen=True)
class AssemblyMode:
    """One real solution: position (3,) m, rotation (3, 3), residual (max leg error, m), and
    assembly_mode_sign = sign(det J⁻¹) at the pose (0 if singular)."""

    position: np.ndarray
    rotation: np.ndarray
    residual: float
    assembly_mode_sign: int


def _points(geometry_or_points) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(geometry_or_points, HexapodGeometry):
        return geometry_or_points.base_points, geometry_or_points.platform_points
    try:
        A, B = geometry_or_points
    except (TypeError, ValueError):
        raise ValueError(
            'geometry_or_points: expected a HexapodGeometry or (base_points, platform_points)'
        ) from None
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape != (N_LEGS, 3) or B.shape != (N_LEGS, 3):
        raise ValueError(f'points: expected two (6, 3) arrays, got {A.shape} and {B.shape}')
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError('points: contain NaN or Inf')
    return A, B


def _exp_batch(W: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of the rotation vectors W (N, 3) (Rodrigues, as exp_so3)."""
    t2 = np.einsum('ni,ni->n', W, W)
    t = np.sqrt(t2)
    small = t2 < 1e-16
    safe_t = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe_t) / safe_t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe_t)) / np.where(small, 1.0, t2))
    K = np.zeros((W.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -W[:, 2], W[:, 1], -W[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = W[:, 2], -W[:, 1], W[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _evaluate(A, B, rho_m, P, Rs):
    """Errors (N, 6), max residual (N,), Jacobians J⁻¹ (N, 6, 6) at the poses."""
    arms = np.einsum('nij,kj->nki', Rs, B)
    legs = P[:, None, :] + arms - A
    rho = np.sqrt(np.einsum('nki,nki->nk', legs, legs))
    n = legs / rho[..., None]
    J = np.concatenate([n, np.cross(arms, n)], axis=2)
    err = rho_m - rho
    return err, np.max(np.abs(err), axis=1), J


def _random_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _starts(A, B, rho_m, Rs) -> tuple[np.ndarray, np.ndarray]:
    """Positions for the rotations Rs (N, 3, 3): linear least squares on ρ_j² − ρ_1², then the
    height from leg 1 on both sides; returns (2N, 3) positions and (2N, 3, 3) rotations."""
    D = np.einsum('nij,kj->nki', Rs, B) - A  # d_k = R b_k − a_k, (N, 6, 3)
    M = 2.0 * (D[:, 1:, :] - D[:, :1, :])  # (N, 5, 3)
    dd = np.einsum('nki,nki->nk', D, D)
    rhs = rho_m[1:] ** 2 - rho_m[0] ** 2 - dd[:, 1:] + dd[:, :1]
    MtM = np.einsum('nki,nkj->nij', M, M) + 1e-12 * np.eye(3)
    c = np.linalg.solve(MtM, np.einsum('nki,nk->ni', M, rhs)[..., None])[..., 0]
    horizontal = (c[:, 0] + D[:, 0, 0]) ** 2 + (c[:, 1] + D[:, 0, 1]) ** 2
    dz = np.sqrt(np.maximum(rho_m[0] ** 2 - horizontal, 0.0))
    up, down = c.copy(), c.copy()
    up[:, 2] = -D[:, 0, 2] + dz
    down[:, 2] = -D[:, 0, 2] - dz
    return np.concatenate([up, down]), np.concatenate([Rs, Rs])


def assembly_modes(
    geometry_or_points,
    leg_lengths,
    *,
    n_orientations: int = 2000,
    seed: int = 0,
    tolerance: float = 1e-12,
    max_iterations: int = 80,
    distinct: float = 1e-6,
) -> list[AssemblyMode]:
    """The real direct-kinematics solutions for ``leg_lengths`` (6,), found by multistart.

    1. Starts: ``n_orientations`` uniformly random rotations R. For each, the position follows
       from the leg-length differences, which are linear in C (Merlet §3.1.2.3 "Note", seed
       L1905), solved in least squares; its height is then reset from leg 1 on both sides of the
       base plane (the mirror images of the TSSM, seed L2277-L2287).
    2. Levenberg-Marquardt on f = ρ(p, R) − ρ_measured with the exponential-map update of
       ``direct_kinematics`` (Jacobian: Merlet's J⁻¹), vectorised over all starts.
    3. Starts that converge are refined by plain Newton to ``tolerance`` and deduplicated by pose
       distance ‖Δp‖∞ + L·angle(R_aᵀR_b) (L: mean platform radius).

    It cannot prove it found every solution (``all_assembly_modes`` can); the TSSM oracle
    (16 modes, Table 4.4) is the test that it does in practice.

    geometry_or_points : a ``HexapodGeometry`` or (base_points (6, 3), platform_points (6, 3)),
    in the units of ``leg_lengths`` (m for presets). Platform points may coincide (TSSM).
    n_orientations : random rotations, 2 starts each; seed : ``numpy.random.default_rng`` seed.
    tolerance : final max leg-length error; distinct : two solutions closer than this times the
    mean leg length (in ‖Δp‖∞ + L·angle) are one.
    Returns the solutions sorted by decreasing z, then x.
    """
    A, B = _points(geometry_or_points)
    rho_m = np.asarray(leg_lengths, dtype=float)
    if rho_m.shape != (N_LEGS,) or not np.all(np.isfinite(rho_m)) or np.any(rho_m <= 0.0):
        raise ValueError(f'leg_lengths: expected 6 finite positive values, got {rho_m.tolist()}')
    rng = np.random.default_rng(seed)
    P, Rs = _starts(A, B, rho_m, _random_rotations(rng, n_orientations))
    scale = float(np.mean(rho_m))
    L = max(float(np.mean(np.linalg.norm(B, axis=1))), 1e-12 * scale)

    # Levenberg-Marquardt, vectorised; λ per start, relative to the Jacobian's scale.
    err, res, J = _evaluate(A, B, rho_m, P, Rs)
    lam = np.full(P.shape[0], 1e-3)
    eye = np.eye(6)
    for _ in range(max_iterations):
        active = res > 1e-10 * scale
        if not np.any(active):
            break
        JtJ = np.einsum('nki,nkj->nij', J, J)
        g = np.einsum('nki,nk->ni', J, err)
        diag = np.einsum('nii->ni', JtJ).mean(axis=1)
        step = np.linalg.solve(JtJ + (lam * diag)[:, None, None] * eye, g[..., None])[..., 0]
        P_new = P + step[:, :3]
        R_new = _exp_batch(step[:, 3:]) @ Rs
        err_new, res_new, J_new = _evaluate(A, B, rho_m, P_new, R_new)
        better = active & np.isfinite(res_new) & (res_new < res)
        P[better], Rs[better] = P_new[better], R_new[better]
        err[better], res[better], J[better] = err_new[better], res_new[better], J_new[better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-12), np.minimum(lam * 4.0, 1e8))

    # Refine the converged starts by Newton to the tolerance.
    keep = res <= 1e-6 * scale
    P, Rs = P[keep], Rs[keep]
    err, res, J = _evaluate(A, B, rho_m, P, Rs)
    for _ in range(8):
        cond = np.linalg.cond(J)
        ok = np.isfinite(cond) & (cond < 1e12)
        P, Rs, err, res, J = P[ok], Rs[ok], err[ok], res[ok], J[ok]
        if np.all(res <= tolerance):
            break
        step = np.linalg.solve(J, err[..., None])[..., 0]
        moving = res > tolerance
        P[moving] += step[moving, :3]
        Rs[moving] = _exp_batch(step[moving, 3:]) @ Rs[moving]
        err, res, J = _evaluate(A, B, rho_m, P, Rs)
    good = res <= tolerance
    P, Rs, res, J = P[good], Rs[good], res[good], J[good]

    modes: list[AssemblyMode] = []
    for k in np.lexsort((P[:, 0], -P[:, 2])):
        duplicate = False
        for m in modes:
            c = 0.5 * (np.trace(m.rotation.T @ Rs[k]) - 1.0)
            angle = float(np.arccos(np.clip(c, -1.0, 1.0)))
            if np.max(np.abs(m.position - P[k])) + L * angle < distinct * scale:
                duplicate = True
                break
        if not duplicate:
            sign = int(np.sign(np.linalg.det(J[k])))
            modes.append(AssemblyMode(P[k].copy(), Rs[k].copy(), float(res[k]), sign))
    return modes


# ---- Every solution: the Study-parameter homotopy (module docstring) --------------------------

GENERIC_SOLUTIONS = 40
"""Finite complex solutions of the general 6-UPS (Ronga, Raghavan, Lazard, Wampler; Merlet
§4.3.5.1, seed L2436): no instance has more isolated ones."""
TOTAL_DEGREE_PATHS = 2**7
"""Paths of the total-degree homotopy that solves the start instance (7 quadrics and a chart)."""
START_SEED = 4035
"""Seed of the start instance (its parameters, chart and γ): part of the method, fixed."""
REAL_TOLERANCE = 1e-8
"""A finite solution is real when every Study coordinate (x·x = 1) has |Im| below this."""
SAME_TOLERANCE = 1e-8
"""Two endpoints are one solution when their chart coordinates differ by less than this
(relative to 1 + ‖z‖∞); the Kantorovich balls then decide whether distinct ones are proven so."""
ENDGAME_T = 1e-4
"""A path that stops at a larger t has failed; below it, a singular endpoint is an endgame."""

_SETTINGS = _hc.default_settings()


@dataclasses.dataclass(frozen=True)
class StartSystem:
    """The start instance of the parameter homotopy, solved once per process (``start_system``).

    parameters : (6, 7) complex, leg i's (a_i, b_i, ρ_i²) of a random complex 6-UPS.
    chart : (8,) complex v of the chart v·z = 1. solutions : (40, 8) complex, its solutions on
    the chart. paths, runs : total-degree paths per run and runs needed. seconds : wall time.
    """

    parameters: np.ndarray
    chart: np.ndarray
    solutions: np.ndarray
    paths: int
    runs: int
    seconds: float


@dataclasses.dataclass(frozen=True)
class AllAssemblyModes:
    """Every solution of the direct kinematics for one set of leg lengths (``all_assembly_modes``).

    modes : the real solutions as ``AssemblyMode`` (refined by Newton on the pose, sorted by
    decreasing z, then x). solutions : (n_finite, 8) complex Study coordinates (x0..x3, y0..y3)
    of every finite solution, x·x = 1, y in the units of the leg lengths (y = ½ t x; the pose of
    a real one: quaternion x, translation t = 2 y x̄). is_real : (n_finite,) bool.
    residuals : (n_finite,) max leg-length error, m (real: of the refined pose; complex:
    |ρ_i(z)² − ρ_i²| / 2ρ_i, its first-order value).
    n_paths : paths tracked per run (40). n_finite : distinct finite solutions found (over all
    runs). n_at_infinity, n_singular, n_failed : the last run's other paths (endpoint at x = 0 or
    x·x = 0, i.e. no displacement; a singular finite endpoint; a path the tracker could not
    finish). runs : γ values tried. steps : predictor-corrector steps, all runs.
    certified : every finite solution carries a Kantorovich certificate (a unique root within
    ``radius`` of it) and the certified balls are pairwise disjoint, so they are distinct roots.
    complete : certified and n_finite == 40, the most any instance has: all solutions, proven.
    seconds : wall time of the solve. notes : one line per run.
    """

    modes: tuple[AssemblyMode, ...]
    solutions: np.ndarray
    is_real: np.ndarray
    residuals: np.ndarray
    n_paths: int
    n_finite: int
    n_at_infinity: int
    n_singular: int
    n_failed: int
    runs: int
    steps: int
    max_residual: float
    certified: bool
    complete: bool
    seconds: float
    notes: tuple[str, ...]

    @property
    def n_real(self) -> int:
        return len(self.modes)


@dataclasses.dataclass
class _Run:
    Z: np.ndarray  # endpoints on the chart (refined when finite)
    finite: np.ndarray
    at_infinity: np.ndarray
    singular: np.ndarray
    failed: np.ndarray
    steps: int


def _track(mode: int, P0, dP, gamma: complex, v, Z_start) -> _Run:
    """Track every start point, refine every endpoint on the target P0, classify the paths."""
    Z = np.array(Z_start, dtype=np.complex128)
    res = np.zeros((Z.shape[0], 3))
    _hc.track_paths(Z, mode, P0, dP, complex(gamma), v, _SETTINGS, res)
    out = np.zeros((Z.shape[0], 4))
    _hc.refine(Z, P0, v, 16, out)
    x = np.abs(Z[:, :4]) ** 2
    x_rel = np.sqrt(x.sum(axis=1) / (np.abs(Z) ** 2).sum(axis=1))
    n_rel = np.abs((Z[:, :4] ** 2).sum(axis=1)) / np.maximum(x.sum(axis=1), 1e-300)
    converged = (out[:, 3] == 0.0) & (out[:, 1] <= 1e-10) & np.all(np.isfinite(Z), axis=1)
    # A nonsingular root with x ≠ 0 and x·x ≠ 0 is a displacement, however far (complex ones can
    # have translations of 10⁴ leg lengths); the Kantorovich test of the caller certifies it.
    finite = converged & (x_rel > 1e-10) & (n_rel > 1e-10)
    ended = (res[:, 2] <= ENDGAME_T) & (res[:, 0] != _hc.PATH_NONFINITE)
    at_infinity = ~finite & ended & ((x_rel < 1e-3) | (n_rel < 1e-3))
    failed = ~finite & ~ended
    singular = ~finite & ~at_infinity & ~failed
    return _Run(Z, finite, at_infinity, singular, failed, int(res[:, 1].sum()))


def _kantorovich(Z: np.ndarray, P, v) -> np.ndarray:
    """(n,) radius t* of a certified root about each row of Z (n, 8) of the system at P, or inf.

    Kantorovich (Ortega-Rheinboldt 12.6.2) in the ∞-norm on C⁸: A0 = ‖J(z)⁻¹‖, B0 = ‖J(z)⁻¹H(z)‖
    and the Lipschitz constant γ of J, which for quadrics is exact and constant: J is linear in z,
    so ‖J(z) − J(w)‖ ≤ γ ‖z − w‖ with γ = max_k Σ_jl |∂²H_k/∂z_j∂z_l|. With h = A0 γ B0 ≤ ½ a root
    lies within t* = 2 B0 / (1 + √(1 − 2h)) of z, unique within (1 + √(1 − 2h)) / (A0 γ). Floating
    point, not interval arithmetic: the margins are many orders of magnitude above the rounding.
    """
    H = np.empty(8, np.complex128)
    J = np.empty((8, 8), np.complex128)
    g = np.empty(8, np.complex128)
    hess = np.zeros((7, 8, 8))
    for j in range(8):  # J(e_j) holds the Hessians' columns (the chart row is constant)
        e = np.zeros(8, np.complex128)
        e[j] = 1.0
        _hc.target_system(e, P, v, H, J, g)
        hess[:, :, j] = np.abs(J[:7])
    gamma = float(hess.sum(axis=(1, 2)).max())
    out = np.full(Z.shape[0], math.inf)
    for k, z in enumerate(Z):
        _hc.target_system(z, P, v, H, J, g)
        try:
            Jinv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            continue
        A0 = float(np.abs(Jinv).sum(axis=1).max())
        B0 = float(np.abs(Jinv @ H).max())
        h = A0 * gamma * B0
        if h <= 0.5:
            out[k] = 2.0 * B0 / (1.0 + math.sqrt(1.0 - 2.0 * h))
    return out


def _merge(found: list[np.ndarray], Z: np.ndarray) -> tuple[int, int]:
    """Add the rows of Z not already in ``found``; (added, duplicates within Z)."""
    added = dup = 0
    start = len(found)
    for z in Z:
        scale = SAME_TOLERANCE * (1.0 + np.max(np.abs(z)))
        hit = [k for k, f in enumerate(found) if np.max(np.abs(f - z)) <= scale]
        if not hit:
            found.append(z.copy())
            added += 1
        elif hit[0] >= start:
            dup += 1
    return added, dup


def _distinct(Z: np.ndarray, radii: np.ndarray) -> bool:
    """True when the certified balls about the rows of Z are pairwise disjoint."""
    if not np.all(np.isfinite(radii)):
        return False
    D = np.max(np.abs(Z[:, None, :] - Z[None, :, :]), axis=2)
    np.fill_diagonal(D, np.inf)
    return bool(np.all(radii[:, None] + radii[None, :] < D))


def _total_degree_starts(v: np.ndarray) -> np.ndarray:
    """The 128 solutions (1, ±1, ..., ±1) of G_k = z_k² − z_0², scaled onto the chart v·z = 1."""
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=7)))
    W = np.hstack([np.ones((TOTAL_DEGREE_PATHS, 1)), signs]).astype(np.complex128)
    return W / (W @ v)[:, None]


@functools.lru_cache(maxsize=1)
def start_system() -> StartSystem:
    """Solve the start instance once: a random complex 6-UPS (``START_SEED``), by the
    total-degree homotopy from G_k = z_k² − z_0² (128 paths), γ re-drawn until its 40 solutions
    are found and certified distinct (one run in practice). RuntimeError if that fails."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(START_SEED)

    def crandn(*shape):
        return (rng.normal(size=shape) + 1j * rng.normal(size=shape)) / math.sqrt(2.0)

    P1 = crandn(N_LEGS, 7)
    v = crandn(8)
    Z0 = _total_degree_starts(v)
    found: list[np.ndarray] = []
    runs = 0
    while runs < 4 and len(found) < GENERIC_SOLUTIONS:
        runs += 1
        gamma = np.exp(2j * math.pi * rng.uniform())
        run = _track(_hc.MODE_TOTAL_DEGREE, P1, np.zeros_like(P1), gamma, v, Z0)
        _merge(found, run.Z[run.finite])
    Z1 = np.array(found)
    radii = _kantorovich(Z1, P1, v) if len(found) else np.zeros(0)
    if len(found) != GENERIC_SOLUTIONS or not _distinct(Z1, radii):
        raise RuntimeError(
            f'start system: {len(found)} certified solutions after {runs} runs of '
            f'{TOTAL_DEGREE_PATHS} paths, expected {GENERIC_SOLUTIONS}'
        )
    return StartSystem(P1, v, Z1, TOTAL_DEGREE_PATHS, runs, time.perf_counter() - t0)


def _normalised(Z: np.ndarray) -> np.ndarray:
    """Rows scaled to x·x = 1, the sign making the largest |x_k| have a positive real part."""
    N = np.sum(Z[:, :4] ** 2, axis=1)
    Zn = Z / np.sqrt(N)[:, None]
    k = np.argmax(np.abs(Zn[:, :4]), axis=1)
    sign = np.where(Zn[np.arange(len(Zn)), k].real < 0.0, -1.0, 1.0)
    return Zn * sign[:, None]


def _poses(Zr: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) (times ``scale``) and rotations (n, 3, 3) of real Study coordinates."""
    x0, xv, y0, yv = Zr[:, 0], Zr[:, 1:4], Zr[:, 4], Zr[:, 5:8]
    N = np.sum(Zr[:, :4] ** 2, axis=1)
    t = 2.0 * (x0[:, None] * yv - y0[:, None] * xv + np.cross(xv, yv)) / N[:, None]
    Rs = np.array(
        [quaternion_to_matrix(np.r_[q[1:], q[0]] / np.linalg.norm(q)) for q in Zr[:, :4]]
    )
    return t * scale, Rs


METHODS = ('parameter', 'total_degree')


def all_assembly_modes(
    geometry_or_points,
    leg_lengths,
    *,
    method: str = 'parameter',
    seed: int = 0,
    max_runs: int = 4,
) -> AllAssemblyModes:
    """Every solution of the direct kinematics for ``leg_lengths`` (6,), by homotopy continuation
    on the Study-parameter equations (module docstring).

    geometry_or_points : a ``HexapodGeometry`` or (base_points (6, 3), platform_points (6, 3)),
    in the units of ``leg_lengths`` (m for presets); any 6-6, points may coincide (TSSM).
    method : 'parameter' (40 paths from the solved ``start_system``, the default) or
    'total_degree' (the 128 paths of the total-degree homotopy, straight on this instance: an
    independent check, about 3x slower).
    seed : ``numpy.random.default_rng`` seed of the γ values. max_runs : a run with a failed path
    or two paths on one solution, or one that finds fewer than 40, is followed by another with a
    new γ (their solutions merged) until 40 are found or a clean run adds nothing new.
    """
    A, B = _points(geometry_or_points)
    rho_m = np.asarray(leg_lengths, dtype=float)
    if rho_m.shape != (N_LEGS,) or not np.all(np.isfinite(rho_m)) or np.any(rho_m <= 0.0):
        raise ValueError(f'leg_lengths: expected 6 finite positive values, got {rho_m.tolist()}')
    if max_runs < 1:
        raise ValueError(f'max_runs: must be >= 1, got {max_runs}')
    if method not in METHODS:
        raise ValueError(f'method: expected one of {METHODS}, got {method!r}')
    start = start_system()
    t0 = time.perf_counter()
    L = float(np.mean(rho_m))  # unit of length of the homotopy: the target's entries are O(1)
    P0 = np.hstack([A / L, B / L, ((rho_m / L) ** 2)[:, None]]).astype(np.complex128)
    if method == 'parameter':
        mode, dP, Z_start = _hc.MODE_PARAMETER, start.parameters - P0, start.solutions
    else:
        mode, dP, Z_start = (
            _hc.MODE_TOTAL_DEGREE,
            np.zeros_like(P0),
            _total_degree_starts(start.chart),
        )
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    notes: list[str] = []
    steps = 0
    run = None
    for k in range(1, max_runs + 1):
        gamma = np.exp(2j * math.pi * rng.uniform())
        run = _track(mode, P0, dP, gamma, start.chart, Z_start)
        steps += run.steps
        added, dup = _merge(found, run.Z[run.finite])
        clean = not run.failed.any() and dup == 0
        notes.append(
            f'run {k} (gamma = {gamma:.4f}): {int(run.finite.sum())} finite, '
            f'{int(run.at_infinity.sum())} at infinity, {int(run.singular.sum())} singular, '
            f'{int(run.failed.sum())} failed, {dup} on an already found solution; '
            f'{added} new, {len(found)} in all'
        )
        if len(found) >= GENERIC_SOLUTIONS or (clean and k > 1 and added == 0):
            break
    Z = np.array(found).reshape(-1, 8)
    radii = _kantorovich(Z, P0, start.chart)
    certified = bool(len(Z) == 0 or _distinct(Z, radii))
    Zn = _normalised(Z) if len(Z) else Z
    is_real = np.all(np.abs(Zn.imag) <= REAL_TOLERANCE, axis=1)
    rel = np.zeros((len(Z), N_LEGS))
    _hc.leg_residuals(Zn, P0, rel)
    residuals = np.max(rel / (2.0 * rho_m / L), axis=1) * L if len(Z) else np.zeros(0)

    modes: list[AssemblyMode] = []
    if np.any(is_real):
        P, Rs = _poses(Zn[is_real].real, L)
        P, Rs, res, J = _refine_poses(A, B, rho_m, P, Rs)
        residuals[np.nonzero(is_real)[0]] = res
        for i in np.lexsort((P[:, 0], -P[:, 2])):
            sign = int(np.sign(np.linalg.det(J[i])))
            modes.append(AssemblyMode(P[i].copy(), Rs[i].copy(), float(res[i]), sign))
    study = Zn.copy()
    study[:, 4:] *= L
    study[is_real] = study[is_real].real
    n = len(Z)
    return AllAssemblyModes(
        modes=tuple(modes),
        solutions=study,
        is_real=is_real,
        residuals=residuals,
        n_paths=Z_start.shape[0],
        n_finite=n,
        n_at_infinity=int(run.at_infinity.sum()),
        n_singular=int(run.singular.sum()),
        n_failed=int(run.failed.sum()),
        runs=len(notes),
        steps=steps,
        max_residual=float(np.max(residuals)) if n else math.nan,
        certified=certified,
        complete=certified and n == GENERIC_SOLUTIONS,
        seconds=time.perf_counter() - t0,
        notes=tuple(notes),
    )


def _refine_poses(A, B, rho_m, P, Rs, iterations: int = 6):
    """Newton on the real poses (Merlet's J⁻¹, exponential-map update); (P, Rs, residual, J)."""
    P, Rs = P.copy(), Rs.copy()
    err, res, J = _evaluate(A, B, rho_m, P, Rs)
    for _ in range(iterations):
        if np.all(res <= 1e-15 * np.max(rho_m)):
            break
        try:
            step = np.linalg.solve(J, err[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        P_new = P + step[:, :3]
        R_new = _exp_batch(step[:, 3:]) @ Rs
        err_new, res_new, J_new = _evaluate(A, B, rho_m, P_new, R_new)
        better = res_new < res
        P[better], Rs[better] = P_new[better], R_new[better]
        err[better], res[better], J[better] = err_new[better], res_new[better], J_new[better]
        if not better.any():
            break
    return P, Rs, res, J


def nearest_other_mode(
    geometry_or_points, position, rotation, *, seed: int = 0
) -> tuple[float, AssemblyMode | None]:
    """Distance from the pose (position (3,), rotation (3, 3)) to the nearest *other* real
    assembly mode with the same leg lengths, and that mode (None, distance inf, if there is none).

    Distance in the chart of ``certification``: max(‖Δp‖∞, ‖log(R_other Rᵀ)‖∞), units of the
    geometry and rad, so a Kantorovich radius (``certification.separation_bound_batch``) is a
    lower bound of it. One complete solve (``all_assembly_modes``)."""
    A, B = _points(geometry_or_points)
    p = np.asarray(position, dtype=float)
    R = np.asarray(rotation, dtype=float)
    rho = np.linalg.norm(p + B @ R.T - A, axis=1)
    scale = float(np.mean(rho))
    best, best_mode = math.inf, None
    for m in all_assembly_modes((A, B), rho, seed=seed).modes:
        w = log_so3(m.rotation @ R.T)
        d = max(float(np.max(np.abs(m.position - p))), float(np.max(np.abs(w))))
        if d > 1e-7 * max(scale, 1.0) and d < best:  # not the pose itself
            best, best_mode = d, m
    return best, best_mode
