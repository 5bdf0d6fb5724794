"""Inverse kinematics of the 6-UPS (Merlet §3.1.2.3): leg vectors, lengths, unit vectors.

ρ_i = ‖A_iO + OC + R·CB_i,r‖ (Merlet eq. 3.10, seed L1895): closed form, unique per leg.
Every function takes a pose ``(p, R)``: p (3,) m is the position of C in the base frame, R (3, 3)
maps platform coordinates to base coordinates. Batched versions take (N, 3) and (N, 3, 3).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hexapod_kinematics.geometry import HexapodGeometry


def leg_vectors(geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(6, 3) float, metres, base frame: l_i = A_iB_i = p + R b_i − a_i (Merlet eq. 3.8)."""
    return p + geometry.platform_points @ R.T - geometry.base_points


def leg_lengths(geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(6,) float, metres: ρ_i = ‖l_i‖ (Merlet eq. 3.10)."""
    legs = leg_vectors(geometry, p, R)
    return np.sqrt(np.einsum('ij,ij->i', legs, legs))


def leg_lengths_batch(geometry: HexapodGeometry, P: np.ndarray, Rs: np.ndarray) -> np.ndarray:
    """(N, 6) float, metres: leg lengths of N poses, P (N, 3) m and Rs (N, 3, 3), vectorised."""
    P = np.asarray(P, dtype=float)
    Rs = np.asarray(Rs, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or Rs.shape != (P.shape[0], 3, 3):
        raise ValueError(f'expected P (N, 3) and Rs (N, 3, 3), got {P.shape} and {Rs.shape}')
    # legs[n, i] = P[n] + Rs[n] @ b_i - a_i
    arms = np.einsum('njk,ik->nij', Rs, geometry.platform_points)
    legs = P[:, None, :] + arms - geometry.base_points
    return np.sqrt(np.einsum('nij,nij->ni', legs, legs))


@dataclasses.dataclass(frozen=True)
class LegKinematics:
    """The IK of one pose, kept together because the Jacobians reuse every part of it.

    vectors : (6, 3) m, base frame, l_i = A_iB_i.
    lengths : (6,) m, ρ_i.
    directions : (6, 3) unit vectors n_i = l_i / ρ_i.
    platform_arms : (6, 3) m, base frame, CB_i = R b_i.
    """

    vectors: np.ndarray
    lengths: np.ndarray
    directions: np.ndarray
    platform_arms: np.ndarray


def leg_kinematics(geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray) -> LegKinematics:
    """Leg vectors, lengths, unit vectors and platform arms at the pose (p, R)."""
    arms = geometry.platform_points @ R.T
    vectors = p + arms - geometry.base_points
    rho = np.sqrt(np.einsum('ij,ij->i', vectors, vectors))
    return LegKinematics(
        vectors=vectors, lengths=rho, directions=vectors / rho[:, None], platform_arms=arms
    )


def platform_position_from_lengths(
    geometry: HexapodGeometry, R: np.ndarray, lengths: np.ndarray, legs=(0, 1, 2, 3)
) -> np.ndarray:
    """Position of C given the orientation and the leg lengths (Merlet §3.1.2.3 "Note", L1905).

    ρ_i² − ρ_j² is linear in C, so leg pairs give a linear system. Uses the differences of
    ``legs[1:]`` against ``legs[0]`` in least squares. Returns (3,) m.
    """
    a = geometry.base_points
    b = geometry.platform_points @ R.T
    i0 = legs[0]
    rows, rhs = [], []
    for j in legs[1:]:
        # ρ_j² − ρ_i0² = ‖b_j − a_j‖² − ‖b_0 − a_0‖² + 2 c·((b_j − a_j) − (b_0 − a_0))
        d_j, d_0 = b[j] - a[j], b[i0] - a[i0]
        rows.append(2.0 * (d_j - d_0))
        rhs.append(lengths[j] ** 2 - lengths[i0] ** 2 - d_j @ d_j + d_0 @ d_0)
    return np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
