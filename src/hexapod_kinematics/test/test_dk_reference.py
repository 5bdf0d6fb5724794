"""The book's reference DK methods on its Table 4.8 tests (Merlet §4.6.3; digest oracle O6):
the kinematic-Jacobian quasi-Newton converges on all six tests, the Euler-angle one fails on
tests 4 and 5 (Table 4.9's "−"), the three-point one converges on all; ours converges on all."""

from __future__ import annotations

import numpy as np
import pytest

from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.dk_reference import (
    REFERENCE_METHODS,
    TABLE_4_8,
    TABLE_4_9,
    TOLERANCE,
    book_pose,
    book_vector,
    euler_jacobian,
    euler_jacobian_qn,
    kinematic_jacobian_qn,
    three_point_basis,
)
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import rotation_angle_between

TESTS = [pytest.param(k, id=f'Table4.8-test{k}-L{2764 + 2 * k}') for k in range(6)]


@pytest.fixture(scope='module')
def left_hand():
    return load_preset('inria_left_hand').geometry


def _case(g, k):
    exact, estimate = TABLE_4_8[k]
    p, R = book_pose(exact)
    return p, R, leg_lengths(g, p, R), book_vector(estimate)


@pytest.mark.parametrize('k', TESTS)
@pytest.mark.parametrize('method', list(REFERENCE_METHODS))
def test_book_method_converges_exactly_where_table_4_9_says_L2786(left_hand, method, k):
    p, R, rho, start = _case(left_hand, k)
    result = REFERENCE_METHODS[method](left_hand, rho, start)
    book_converged = TABLE_4_9[method][k] is not None
    assert result.converged == book_converged, (method, k, result.reason, result.iterations)
    if book_converged:
        assert result.residual <= TOLERANCE
        # 0.01 cm on the legs leaves a few 0.01 cm on the pose
        assert np.max(np.abs(result.position - p)) < 5e-4
        assert rotation_angle_between(result.rotation, R) < 5e-3
        assert result.iterations <= 10
    else:
        assert result.reason in ('iteration_limit', 'diverged')


def test_kinematic_jacobian_needs_more_updates_on_the_far_tests(left_hand):
    """Table 4.9: method 1 takes 6.1 and 4.3 µs on tests 4 and 5, 1.3-2.4 µs on tests 0-3; with
    a constant Jacobian the far tests need more updates (here 9 against at most 2)."""
    its = []
    for k in range(6):
        _, _, rho, start = _case(left_hand, k)
        its.append(kinematic_jacobian_qn(left_hand, rho, start).iterations)
    assert max(its[:4]) < min(its[4:])
    assert its == [2, 2, 1, 2, 9, 9]  # digest seed-ch1-4 §6.4 (our reproduction, not the book's)


@pytest.mark.parametrize(
    'k', [pytest.param(k, id=f'test{k}-L{2772 + 2 * (k - 4)}') for k in (4, 5)]
)
def test_euler_jacobian_fails_from_theta_zero_L2647(left_hand, k):
    """Tests 4 and 5 start at θ = 0, where the Euler-angle Jacobian is singular (ψ and φ both
    turn about z, seed L2647); the constant one at θ = 12° sends the iterates wandering: still
    no convergence after 200 updates, while the kinematic Jacobian converges from there."""
    _, _, rho, start = _case(left_hand, k)
    sv = np.linalg.svd(euler_jacobian(left_hand, start), compute_uv=False)
    assert sv[-1] < 1e-12 * sv[0]
    assert not euler_jacobian_qn(left_hand, rho, start, max_iterations=200).converged
    assert kinematic_jacobian_qn(left_hand, rho, start).converged


@pytest.mark.parametrize('k', TESTS)
@pytest.mark.parametrize('method', ['quasi_newton', 'newton'])
def test_ours_converges_on_every_test_to_full_precision(left_hand, method, k):
    p, R, rho, _ = _case(left_hand, k)
    dk = DirectKinematics(left_hand, method=method, check_limits=False)
    dk.reset(*book_pose(TABLE_4_8[k][1]))
    result = dk.solve(rho)
    assert result.converged and result.residual <= 1e-12
    assert np.max(np.abs(result.position - p)) < 1e-10
    assert rotation_angle_between(result.rotation, R) < 1e-10
    assert result.iterations <= 8


def test_three_point_basis_and_bad_input(left_hand):
    triple, W = three_point_basis(left_hand)
    B = left_hand.platform_points
    np.testing.assert_allclose(W @ B[list(triple)], B, atol=1e-12)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match='start'):
        kinematic_jacobian_qn(left_hand, np.full(6, 0.4), [0, 0, 0.4])
