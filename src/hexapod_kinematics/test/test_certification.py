"""Kantorovich certification (Merlet §4.6.1.4): the book's figures, the analytic second-derivative
bound against finite-difference Hessians, and what the certified ball promises."""

import math

import numpy as np
import pytest

from hexapod_kinematics.certification import (
    CERTIFICATE_LENGTHS,
    certificate_length,
    certify_solution,
    curvature_terms,
    hessian_sum_bound,
    kantorovich_mu,
    kantorovich_radius,
    motion_bounds,
    second_derivative_bound,
    tracking_verdict,
    uniqueness_certificate,
)
from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.geometry import HexapodGeometry, load_preset
from hexapod_kinematics.inverse_kinematics import leg_kinematics, leg_lengths, leg_lengths_batch
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3, log_so3, rot_z

PRESETS = ('inria_left_hand', 'pi_h811')


def test_book_example_figures_L2716():
    """A0 = 0.214, B0 = 3.328, C = 4 with n = 9 (3-point formulation) give 1/(2 n A0 C) = 0.0649;
    the book prints 0.0648 (digest seed-ch1-4 §2.9.4). μ0 = 2 n A0 B0 C is far above 1, so the
    theorem's condition 4 does not hold for the book's own numbers."""
    radius = kantorovich_radius(0.214, 3.328, 4.0, 9)
    assert round(radius, 4) == 0.0649
    assert abs(radius - 0.0648) < 1.5e-4  # the printed value, one unit in its last digit
    assert radius == pytest.approx(1.0 / (2 * 9 * 0.214 * 4))
    mu0 = kantorovich_mu(0.214, 3.328, 4.0, 9)
    assert mu0 == pytest.approx(51.27, abs=0.01) and mu0 > 1
    # The B0 branch of the minimum.
    assert kantorovich_radius(0.214, 0.01, 4.0, 9) == 0.01


def _chart_lengths(g, p0, R0, X):
    """ρ at the chart points X (N, 6) = (q, w) about (p0, R0): pose (p0 + q, exp(ŵ) R0)."""
    Rs = np.array([exp_so3(x[3:]) @ R0 for x in X])
    return leg_lengths_batch(g, p0 + X[:, :3], Rs)


def _hessian_row_sums(g, p0, R0, X, h=1e-4):
    """(N, 6 legs, 6 rows) Σ_k |∂²ρ_i/∂x_j∂x_k| at the chart points X, by central differences."""
    E = np.eye(6) * h
    n = len(X)
    H = np.zeros((n, 6, 6, 6))
    for j in range(6):
        for k in range(j, 6):
            pts = np.concatenate(
                [X + E[j] + E[k], X + E[j] - E[k], X - E[j] + E[k], X - E[j] - E[k]]
            )
            f = _chart_lengths(g, p0, R0, pts).reshape(4, n, 6)
            d2 = (f[0] - f[1] - f[2] + f[3]) / (4 * h * h)
            H[:, :, j, k] = H[:, :, k, j] = d2
    return np.abs(H).sum(axis=3)


@pytest.mark.parametrize('preset', PRESETS)
@pytest.mark.parametrize('fraction', [1e-3, 2e-2, 8e-2])
def test_second_derivative_bound_holds_on_the_ball(preset, fraction):
    g = load_preset(preset).geometry
    rng = np.random.default_rng(3)
    p0 = g.home_position + np.array([0.002, -0.001, 0.001])
    R0 = euler_zxz_to_matrix(0.2, 0.05, -0.1)
    radii = np.linalg.norm(g.platform_points, axis=1)
    rho0 = leg_lengths(g, p0, R0)
    H = fraction * float(np.mean(rho0))  # ball radius, m and rad
    C, rho_min = second_derivative_bound(rho0, radii, H)
    assert math.isfinite(C) and rho_min > 0
    # Random interior points and corners of the ∞-ball (the bound's worst places).
    X = np.concatenate(
        [rng.uniform(-H, H, size=(150, 6)), H * rng.choice([-1.0, 1.0], size=(50, 6))]
    )
    sums = _hessian_row_sums(g, p0, R0, X)
    observed = float(sums.max())
    assert observed <= C * (1 + 1e-6), f'bound {C} < observed {observed}'
    assert observed * 5 > C  # and it is not vacuous
    # The leg lengths stay above the bound's ρ_min on the ball.
    assert _chart_lengths(g, p0, R0, X).min() >= rho_min


def test_bound_is_infinite_when_the_ball_reaches_a_joint():
    radii = np.full(6, 0.08)
    C, rho_min = second_derivative_bound(np.full(6, 0.5), radii, 1.0)
    assert math.isinf(C) and rho_min <= 0


@pytest.mark.parametrize('preset', PRESETS)
def test_certificate_at_a_solution(preset):
    g = load_preset(preset).geometry
    p = g.home_position + np.array([0.001, 0.002, -0.001])
    R = exp_so3(np.array([0.02, -0.01, 0.05]))
    rho = leg_lengths(g, p, R)
    cert = certify_solution(g, p, R, rho)
    assert cert.certified and 1e-6 < cert.radius < 1e-2
    assert cert.mu0 < 1e-9 and cert.t_star < 1e-12 and cert.B0 < 1e-12
    assert cert.radius <= cert.H
    # Radius is about 1/(2 n A0 C): the book's second term (Dennis-Schnabel convergence radius).
    assert cert.radius == pytest.approx(1 / (2 * 6 * cert.A0 * cert.C), rel=1e-6)


@pytest.mark.parametrize('preset', PRESETS)
def test_newton_converges_from_everywhere_in_the_certified_ball(preset):
    g = load_preset(preset).geometry
    p = g.home_position + np.array([-0.001, 0.001, 0.0005])
    R = exp_so3(np.array([0.01, 0.03, -0.02]))
    rho = leg_lengths(g, p, R)
    r = certify_solution(g, p, R, rho).radius
    rng = np.random.default_rng(5)
    dk = DirectKinematics(g, method='newton', check_limits=False)
    for x in r * rng.choice([-1.0, 1.0], size=(100, 6)) * rng.uniform(0.5, 1.0, size=(100, 1)):
        result = dk.solve(rho, p + x[:3], exp_so3(x[3:]) @ R)
        assert result.converged
        assert np.max(np.abs(result.position - p)) < 1e-10
        assert np.linalg.norm(log_so3(result.rotation @ R.T)) < 1e-10


def test_no_other_tssm_assembly_mode_inside_a_certified_ball():
    """The 16 TSSM solutions (Merlet Table 4.4, seed L2277-L2287): each one's certified ball
    (chart ∞-norm about it) excludes all the others."""
    from hexapod_kinematics.assembly_modes import assembly_modes

    A = np.array(
        [
            [-9.7, 9.1, 0],
            [9.7, 9.1, 0],
            [12.76, 3.9, 0],
            [3, -13, 0],
            [-3, -13, 0],
            [-12.76, 3.9, 0],
        ]
    )
    B = np.array([[0, 7.3, 0], [4.822, -5.480722, 0], [-4.822, -5.480722, 0]]).repeat(2, axis=0)
    g = HexapodGeometry(
        A / 100, B / 100, 0.01, 1.0, shared_platform_points=((0, 1), (2, 3), (4, 5))
    )
    rho = leg_lengths(g, np.array([0, 0, 0.2]), euler_zxz_to_matrix(*np.radians([-10, -5, 10])))
    modes = assembly_modes(g, rho, n_orientations=400)
    assert len(modes) == 16
    for m in modes:
        cert = certify_solution(g, m.position, m.rotation, rho)
        assert cert.certified
        for other in modes:
            if other is m:
                continue
            q = other.position - m.position
            w = log_so3(other.rotation @ m.rotation.T)
            assert cert.radius < max(np.max(np.abs(q)), np.max(np.abs(w)))


def test_not_certified_at_a_singular_pose_or_far_from_a_solution():
    g = load_preset('inria_left_hand').geometry
    R = rot_z(-math.pi / 2)  # singular pose of the Table 5.1 robot
    rho = leg_lengths(g, g.home_position, R)
    cert = certify_solution(g, g.home_position, R, rho)
    assert not cert.certified and math.isnan(cert.radius)
    # A pose 1 cm from the solution: the Newton step is large, μ0 > 1.
    cert = certify_solution(
        g,
        g.home_position + np.array([0.01, 0, 0]),
        np.eye(3),
        leg_lengths(g, g.home_position, np.eye(3)),
    )
    assert not cert.certified and cert.mu0 > 1 and math.isnan(cert.radius)


# ---- the uniqueness ball and the tracking-safety test (Merlet §4.6.1.3-4, seed L2675) ---------


def _scaled_hessian_sums(g, p0, R0, Y, s, h=1e-4):
    """(N, 6 legs) Σ_jk |∂²ρ_i/∂Y_j∂Y_k| at the points Y (N, 6) = (q, s w), central differences."""
    X = Y.copy()
    X[:, 3:] /= s
    E = np.eye(6) * h
    E[3:, 3:] /= s  # a step h in Y_w is h/s in w
    n = len(X)
    H = np.zeros((n, 6, 6, 6))
    for j in range(6):
        for k in range(j, 6):
            pts = np.concatenate(
                [X + E[j] + E[k], X + E[j] - E[k], X - E[j] + E[k], X - E[j] - E[k]]
            )
            f = _chart_lengths(g, p0, R0, pts).reshape(4, n, 6)
            H[:, :, j, k] = H[:, :, k, j] = (f[0] - f[1] - f[2] + f[3]) / (4 * h * h)
    return np.abs(H).sum(axis=(2, 3))


@pytest.mark.parametrize('preset', PRESETS)
@pytest.mark.parametrize('length', [0.03, 0.1, 0.4])
@pytest.mark.parametrize('H', [1e-4, 3e-3])
def test_hessian_sum_bound_holds_on_the_scaled_ball(preset, length, H):
    """Γ_i(H) bounds the sum of |entries| of leg i's Hessian in Y = (q, s w) everywhere on the
    ball ‖Y‖∞ ≤ H, and is tight at its centre (the certification module's derivation)."""
    g = load_preset(preset).geometry
    rng = np.random.default_rng(11)
    p0 = g.home_position + np.array([0.003, -0.002, 0.001])
    R0 = euler_zxz_to_matrix(0.3, 0.08, -0.2)
    legs = leg_kinematics(g, p0, R0)
    radii = np.linalg.norm(g.platform_points, axis=1)
    terms = curvature_terms(legs.directions, legs.platform_arms)
    gamma, rho_min = hessian_sum_bound(legs.lengths, radii, H, length, terms)
    assert np.all(np.isfinite(gamma)) and np.all(rho_min > 0)
    Y = np.concatenate(
        [rng.uniform(-H, H, size=(120, 6)), H * rng.choice([-1.0, 1.0], size=(40, 6))]
    )
    sums = _scaled_hessian_sums(g, p0, R0, Y, length)
    assert np.all(sums <= gamma * (1 + 1e-6)), (sums.max(axis=0), gamma)
    centre = _scaled_hessian_sums(g, p0, R0, np.zeros((1, 6)), length)[0]
    gamma0, _ = hessian_sum_bound(legs.lengths, radii, 0.0, length, terms)
    assert np.all(centre <= gamma0 * (1 + 1e-6))
    assert np.all(gamma0 <= 1.5 * centre), (gamma0, centre)  # tight up to the w-w triangle


def test_no_other_tssm_assembly_mode_inside_a_uniqueness_ball():
    """The 16 TSSM solutions (Merlet Table 4.4): each one's uniqueness ball (metric Y, open)
    holds none of the others, and it is larger than the convergence ball (it must be: the tracking
    test needs the uniqueness radius)."""
    from hexapod_kinematics.assembly_modes import assembly_modes

    g, rho = _tssm()
    modes = assembly_modes(g, rho, n_orientations=400)
    assert len(modes) == 16
    for length in (0.02, 0.1):
        for m in modes:
            ball = uniqueness_certificate(g, m.position, m.rotation, rho, length)
            assert ball.certified and ball.h < 1e-6
            for other in modes:
                if other is m:
                    continue
                q = np.max(np.abs(other.position - m.position))
                w = length * np.max(np.abs(log_so3(other.rotation @ m.rotation.T)))
                assert ball.radius <= max(q, w)
    conv = certify_solution(g, modes[0].position, modes[0].rotation, rho).radius
    assert uniqueness_certificate(g, modes[0].position, modes[0].rotation, rho, 1.0).radius > conv


def _tssm():
    A = np.array(
        [
            [-9.7, 9.1, 0],
            [9.7, 9.1, 0],
            [12.76, 3.9, 0],
            [3, -13, 0],
            [-3, -13, 0],
            [-12.76, 3.9, 0],
        ]
    )
    B = np.array([[0, 7.3, 0], [4.822, -5.480722, 0], [-4.822, -5.480722, 0]]).repeat(2, axis=0)
    g = HexapodGeometry(
        A / 100, B / 100, 0.01, 1.0, shared_platform_points=((0, 1), (2, 3), (4, 5))
    )
    rho = leg_lengths(g, np.array([0, 0, 0.2]), euler_zxz_to_matrix(*np.radians([-10, -5, 10])))
    return g, rho


def test_uniqueness_ball_of_an_inexact_estimate_and_where_it_fails():
    """Away from a root the ball is about the estimate and contains the root (ρ₋ ≥ the distance);
    at a singular pose there is none."""
    g = load_preset('inria_left_hand').geometry
    p, R = g.home_position + np.array([0.002, 0.0, -0.001]), exp_so3(np.array([0.0, 0.01, 0.02]))
    rho = leg_lengths(g, p, R)
    s = 0.1
    off = p + np.array([2e-5, -1e-5, 0.0])
    ball = uniqueness_certificate(g, off, R, rho, s)
    assert ball.certified and 0 < ball.h <= 0.5
    assert ball.inner >= 2e-5 * (1 - 1e-6)  # the root is within ρ₋ of the estimate
    assert ball.radius > ball.inner
    exact = uniqueness_certificate(g, p, R, rho, s)
    assert ball.radius < exact.radius
    far = uniqueness_certificate(g, p + np.array([0.01, 0, 0]), R, rho, s)
    assert not far.certified  # h > 1/2: no ball
    singular = uniqueness_certificate(g, g.home_position, rot_z(-math.pi / 2), rho, s)
    assert not singular.certified and math.isnan(singular.radius)


def test_tracking_verdict_is_the_box_in_the_ball():
    """need = max_k(|Δp_k| + v_k dt) and s (angle + ω dt), certified strictly below r."""
    R0 = np.eye(3)
    R1 = exp_so3(np.array([0.0, 0.0, 2e-3]))
    v = np.array([0.08, 0.08, 0.04])
    verdict = tracking_verdict(
        1e-3, np.array([1e-4, -3e-4, 0.0]), R1, np.zeros(3), R0, 1e-3, v, 1.0, 0.1
    )
    assert verdict.need_translation == pytest.approx(3e-4 + 0.08e-3)
    assert verdict.need_rotation == pytest.approx(0.1 * (2e-3 + 1e-3))
    assert verdict.dp == pytest.approx(3e-4) and verdict.dtheta == pytest.approx(2e-3)
    assert verdict.certified and verdict.margin == pytest.approx(1e-3 - 3.8e-4)
    late = tracking_verdict(1e-3, np.zeros(3), R0, np.zeros(3), R0, 0.02, v, 1.0, 0.1)
    assert not late.certified and late.margin == pytest.approx(1e-3 - max(0.08, 0.1 * 1.0) * 0.02)
    nan = tracking_verdict(math.nan, np.zeros(3), R0, np.zeros(3), R0, 0.0, v, 1.0, 0.1)
    assert not nan.certified


def test_certificate_length_and_motion_bounds_of_the_presets():
    for name in PRESETS:
        preset = load_preset(name)
        velocity = preset.raw['motion']['velocity_max']
        v, w = motion_bounds(velocity)
        np.testing.assert_array_equal(v, velocity[:3])
        assert w == pytest.approx(np.linalg.norm(velocity[3:]))
        s = certificate_length(preset.geometry, velocity)
        assert s in CERTIFICATE_LENGTHS
        # one sample at 1 kHz fits the home pose's ball many times over
        g = preset.geometry
        rho = leg_lengths(g, g.home_position, g.home_rotation)
        r = uniqueness_certificate(g, g.home_position, g.home_rotation, rho, s).radius
        assert r > 10 * max(np.max(v), s * w) * 2e-3
    with pytest.raises(ValueError, match='velocity_max'):
        motion_bounds([0.1, 0.1, 0.1, 0.5, 0.5])
    with pytest.raises(ValueError, match='velocity_max'):
        motion_bounds([0.1, 0.1, -0.1, 0.5, 0.5, 0.5])
