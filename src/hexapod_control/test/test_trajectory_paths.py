"""The SO(3) mapping and the polynomial tools under the trajectory paths."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_control.trajectory_paths import (
    bernstein_abs_bound,
    derivative_coefficients,
    exp_rotation,
    jl_coefficients,
    left_jacobian,
    left_jacobian_inverse,
    omega_alpha,
    polynomial_abs_max,
    quintic_coefficients,
    relative_rotation_vector,
)
from hexapod_kinematics.rotations import exp_so3


def _vee(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def _random_vectors(rng, n, max_angle):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, size=(n, 1))


@pytest.mark.parametrize('theta', [0.0, 1e-9, 1e-4, 0.3, 0.4999, 0.5, 0.5001, 1.0, 2.5, 3.1])
def test_exp_rotation_matches_rodrigues_across_the_series_switch(theta):
    w = np.array([0.3, -0.8, 0.52])
    w = w / np.linalg.norm(w) * theta
    assert_allclose(exp_rotation(w.tolist()), exp_so3(w), atol=5e-16, rtol=0)


def test_jl_coefficients_are_continuous_at_the_series_switch():
    below = np.array(jl_coefficients(0.25 * (1 - 1e-12)))
    above = np.array(jl_coefficients(0.25 * (1 + 1e-12)))
    assert_allclose(below, above, rtol=1e-11, atol=0)


def test_left_jacobian_maps_rotation_vector_rate_to_base_angular_velocity():
    # R(t) = exp(φ(t)^) R0 with φ(t) = φ + t φ̇ : Ω^ = Ṙ Rᵀ = (J_l(φ) φ̇)^.
    rng = np.random.default_rng(1)
    R0 = exp_so3([0.2, -0.1, 0.4])
    h = 1e-6
    for phi, phid in zip(_random_vectors(rng, 20, 3.0), rng.normal(size=(20, 3)), strict=True):
        Rp, Rm = exp_so3(phi + h * phid) @ R0, exp_so3(phi - h * phid) @ R0
        R = exp_so3(phi) @ R0
        omega_fd = _vee((Rp - Rm) / (2 * h) @ R.T)
        assert_allclose(left_jacobian(phi) @ phid, omega_fd, atol=1e-8)


def test_left_jacobian_inverse_and_unit_norm():
    rng = np.random.default_rng(2)
    for phi in _random_vectors(rng, 50, math.pi):
        J = left_jacobian(phi)
        assert_allclose(left_jacobian_inverse(phi) @ J, np.eye(3), atol=1e-12)
        # The speed bound relies on ‖J_l‖₂ = 1: singular values 1 and 2 sin(θ/2)/θ (twice).
        theta = np.linalg.norm(phi)
        sv = np.linalg.svd(J, compute_uv=False)
        expected = sorted([1.0, *[2 * math.sin(theta / 2) / theta if theta else 1.0] * 2])
        assert_allclose(sorted(sv), expected, atol=1e-12)
        # ‖J_l − I‖₂ ≤ θ/2 (the per-axis deviation of Ω from φ̇).
        assert np.linalg.norm(J - np.eye(3), 2) <= theta / 2 + 1e-15


def test_omega_alpha_match_finite_differences_on_a_curved_rotation_path():
    # φ(t) deliberately not about a fixed axis.
    def phi_of(t):
        return np.array([0.9 * math.sin(1.3 * t), 0.7 * t * t - 0.2, 1.1 * math.cos(0.8 * t)])

    def derivs(t, h=1e-5):
        p = phi_of(t)
        d1 = (phi_of(t + h) - phi_of(t - h)) / (2 * h)
        d2 = (phi_of(t + h) - 2 * p + phi_of(t - h)) / (h * h)
        return p, d1, d2

    R0 = exp_so3([0.1, 0.2, -0.3])
    h = 1e-5
    for t in np.linspace(0.0, 2.0, 9):
        phi, phid, phidd = derivs(t)
        omega, alpha = omega_alpha(phi.tolist(), phid.tolist(), phidd.tolist())

        def omega_fd(tt):
            Rp = exp_so3(phi_of(tt + h)) @ R0
            Rm = exp_so3(phi_of(tt - h)) @ R0
            return _vee((Rp - Rm) / (2 * h) @ (exp_so3(phi_of(tt)) @ R0).T)

        assert_allclose(omega, omega_fd(t), atol=1e-7)
        assert_allclose(alpha, (omega_fd(t + 1e-4) - omega_fd(t - 1e-4)) / 2e-4, atol=1e-5)
        # The J̇_l term matters here: the naive α = J_l φ̈ is visibly wrong.
        naive = left_jacobian(phi) @ phidd
        assert np.linalg.norm(naive - np.array(alpha)) > 1e-2


def test_relative_rotation_vector_snaps_only_negligible_rotations():
    R = exp_so3([0.3, 0.1, -0.2])
    assert not relative_rotation_vector(R, R).any()
    R2 = exp_so3([1e-9, 0, 0]) @ R
    assert_allclose(relative_rotation_vector(R, R2), [1e-9, 0, 0], rtol=1e-6, atol=1e-16)
    big = exp_so3(np.array([1.0, 2.0, -0.5]) / math.sqrt(5.25) * math.radians(170)) @ R
    phi = relative_rotation_vector(R, big)
    assert_allclose(exp_so3(phi) @ R, big, atol=1e-14)


def test_quintic_matches_its_boundary_conditions():
    rng = np.random.default_rng(3)
    h = np.array([0.37, 0.01, 2.0])  # three intervals of 4 DOFs each
    q0, v0, a0, q1, v1, a1 = rng.normal(size=(6, 3, 4))
    d = quintic_coefficients(h, q0, v0, a0, q1, v1, a1)
    assert d.shape == (3, 4, 6)
    for order, start, end in ((0, q0, q1), (1, v0, v1), (2, a0, a1)):
        c = d if order == 0 else derivative_coefficients(d, h, order)
        assert_allclose(c[..., 0], start, rtol=1e-12, atol=1e-12)
        assert_allclose(c.sum(axis=-1), end, rtol=1e-9, atol=1e-9)


def test_bernstein_bound_and_exact_max_bracket_the_sampled_maximum():
    rng = np.random.default_rng(4)
    s = np.linspace(0.0, 1.0, 20001)
    for _ in range(200):
        c = rng.normal(size=rng.integers(2, 7))
        sampled = np.max(np.abs(np.polyval(c[::-1], s)))
        exact, where = polynomial_abs_max(c)
        assert 0.0 <= where <= 1.0
        assert exact >= sampled - 1e-12
        assert exact <= sampled + 1e-6 * (1 + sampled)  # the dense grid is within 1e-6 of it
        assert bernstein_abs_bound(c[None])[0] >= exact - 1e-12
