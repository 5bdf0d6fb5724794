"""Inverse kinematic Jacobian, leg rates and accelerations, statics, stiffness (Merlet ch. 5, 8).

Merlet's naming: J⁻¹ (``inverse_jacobian``) maps the platform twist W = [V_C; Ω] (base frame,
V_C the velocity of the platform origin C) to the leg rates, ρ̇ = J⁻¹ W (eq. 5.40). Row i is
[n_iᵀ, (CB_i × n_i)ᵀ] (eq. 5.30, seed L3170), the normalised Plücker vector of leg line i.
Statics: the legs' wrench on the platform is 𝓕 = J⁻ᵀ τ (eq. 8.2), so τ = (J⁻ᵀ)⁻¹ 𝓕.
Stiffness: K = J⁻ᵀ diag(k) J⁻¹ (eq. 8.8, per-leg stiffness).
"""

from __future__ import annotations

import numpy as np

from hexapod_kinematics.geometry import HexapodGeometry
from hexapod_kinematics.inverse_kinematics import LegKinematics, leg_kinematics


def inverse_jacobian_from_legs(legs: LegKinematics) -> np.ndarray:
    """(6, 6) J⁻¹ with rows [n_i, CB_i × n_i] from an already computed IK."""
    n = legs.directions
    return np.hstack([n, np.cross(legs.platform_arms, n)])


def inverse_jacobian(geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(6, 6) inverse kinematic Jacobian J⁻¹ at the pose (p, R) (Merlet eq. 5.30); the oracle of
    the compiled kernels' ``primitives.inverse_jacobian_row``."""
    return inverse_jacobian_from_legs(leg_kinematics(geometry, p, R))


def leg_rates(J_inv: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """(6,) m/s: ρ̇ = J⁻¹ W (Merlet eq. 5.40); twist (6,) = [V_C m/s, Ω rad/s], base frame."""
    return J_inv @ twist


def twist_from_leg_rates(J_inv: np.ndarray, rho_dot: np.ndarray) -> np.ndarray:
    """(6,) platform twist [V_C, Ω] from leg rates (m/s), by a linear solve (Merlet §5.3)."""
    return np.linalg.solve(J_inv, rho_dot)


def leg_accelerations(
    geometry: HexapodGeometry,
    p: np.ndarray,
    R: np.ndarray,
    twist: np.ndarray,
    twist_dot: np.ndarray,
) -> np.ndarray:
    """(6,) m/s²: leg accelerations for the twist W and its derivative Ẇ = [a_C, α].

    Not the book's eq. 5.46-5.51 (their signs are wrong, digest seed-ch5-7 §1.7); the verified form
    is ρ̈_i = n_i·a_B + (‖v_B‖² − ρ̇_i²)/ρ_i with v_B = V + Ω × CB_i and
    a_B = a_C + α × CB_i + Ω × (Ω × CB_i).
    """
    legs = leg_kinematics(geometry, p, R)
    V, omega = twist[:3], twist[3:]
    a_C, alpha = twist_dot[:3], twist_dot[3:]
    b = legs.platform_arms
    v_B = V + np.cross(omega, b)
    a_B = a_C + np.cross(alpha, b) + np.cross(omega, np.cross(omega, b))
    n = legs.directions
    rho_dot = np.einsum('ij,ij->i', n, v_B)
    return (
        np.einsum('ij,ij->i', n, a_B)
        + (np.einsum('ij,ij->i', v_B, v_B) - rho_dot**2) / legs.lengths
    )


def inverse_jacobian_derivative(
    geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray, twist: np.ndarray
) -> np.ndarray:
    """(6, 6) d/dt J⁻¹ along the twist W; row i is [ṅ_i, (Ω × CB_i) × n_i + CB_i × ṅ_i].

    The corrected form of Merlet eq. 5.51 (digest seed-ch5-7 §1.7), with ṅ = (v_B − ρ̇ n)/ρ.
    ρ̈ = J⁻¹ Ẇ + (d/dt J⁻¹) W, Merlet eq. 5.43 with its missing dot restored.
    """
    legs = leg_kinematics(geometry, p, R)
    V, omega = twist[:3], twist[3:]
    b, n = legs.platform_arms, legs.directions
    v_B = V + np.cross(omega, b)
    rho_dot = np.einsum('ij,ij->i', n, v_B)
    n_dot = (v_B - rho_dot[:, None] * n) / legs.lengths[:, None]
    return np.hstack([n_dot, np.cross(np.cross(omega, b), n) + np.cross(b, n_dot)])


def wrench_from_leg_forces(J_inv: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(6,) wrench [F N, M N·m about C] the legs exert on the platform: 𝓕 = J⁻ᵀ τ (Merlet eq. 8.2).

    tau (6,) N, positive when the leg pushes the platform away from its base joint (extension).
    """
    return J_inv.T @ tau


def leg_forces_for_wrench(J_inv: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """(6,) N: leg forces whose resultant on the platform is ``wrench`` (solves J⁻ᵀ τ = 𝓕)."""
    return np.linalg.solve(J_inv.T, wrench)


def stiffness_matrix(J_inv: np.ndarray, leg_stiffness) -> np.ndarray:
    """(6, 6) Cartesian stiffness K = J⁻ᵀ diag(k) J⁻¹ (Merlet eq. 8.8), k (scalar or (6,)) N/m.

    Passive stiffness only: the preload term of a loaded leg (Duffy, seed L5058) is left out.
    """
    k = np.broadcast_to(np.asarray(leg_stiffness, dtype=float), (6,))
    return J_inv.T @ (k[:, None] * J_inv)


def platform_twist(geometry: HexapodGeometry, p: np.ndarray, R: np.ndarray, rho_dot) -> np.ndarray:
    """(6,) twist [V_C m/s, Ω rad/s] at the pose (p, R) from the leg rates ρ̇ (6,) m/s."""
    return np.linalg.solve(inverse_jacobian(geometry, p, R), np.asarray(rho_dot, dtype=float))
