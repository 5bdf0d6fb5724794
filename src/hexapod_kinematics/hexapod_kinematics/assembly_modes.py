"""All real solutions of the direct kinematics, offline (Merlet §4.3, §4.5; seed L2177-L2304).

The general 6-UPS has up to 40 complex assembly modes (seed L2436) and no closed form; the book's
exact all-solution methods (Gröbner bases, interval analysis, the TSSM polynomial) take seconds to
minutes (seed L2453). This module is the pragmatic offline tool: a seeded multistart search.

1. Starts: ``n_orientations`` uniformly random rotations R. For each, the position follows from
   the leg-length differences, which are linear in C (Merlet §3.1.2.3 "Note", seed L1905), solved
   in least squares; its height is then reset from leg 1 on both sides of the base plane
   (the mirror images of the TSSM, seed L2277-L2287).
2. Levenberg-Marquardt on f = ρ(p, R) − ρ_measured with the exponential-map update of
   ``direct_kinematics`` (Jacobian: Merlet's J⁻¹), vectorised over all starts.
3. Starts that converge are refined by plain Newton to ``tolerance`` and deduplicated by pose
   distance ‖Δp‖∞ + L·angle(R_aᵀR_b) (L: mean platform radius).

A multistart search cannot prove it found every solution (only certified methods can, seed
L2448); the TSSM oracle (16 modes, Table 4.4) is the test that it does in practice.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hexapod_kinematics.geometry import N_LEGS, HexapodGeometry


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
