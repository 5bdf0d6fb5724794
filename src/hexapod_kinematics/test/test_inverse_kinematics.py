"""Inverse kinematics (Merlet eq. 3.10): book oracles, batch = single, the linear C recovery."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import (
    leg_kinematics,
    leg_lengths,
    leg_lengths_batch,
    leg_vectors,
    platform_position_from_lengths,
)
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3

SEED = 7


@pytest.fixture(scope='module')
def inria():
    return load_preset('inria_left_hand').geometry


@pytest.mark.parametrize(
    ('z_cm', 'expected_cm'),
    [
        pytest.param(53.3, 53.7568, id='Table5.1-nominal-53.3-L3306-L3314-L2716'),
        pytest.param(53.0, 53.4594, id='Table5.1-P1-L3306-L3316'),
    ],
)
def test_table_5_1_leg_lengths(inria, z_cm, expected_cm):
    rho = leg_lengths(inria, np.array([0.0, 0.0, z_cm / 100]), np.eye(3))
    assert_allclose(rho * 100, expected_cm, atol=5e-5)  # the digest's 4 decimals


def test_batch_ik_equals_single_pose_ik(inria):
    rng = np.random.default_rng(SEED)
    P = inria.home_position + rng.uniform(-0.03, 0.03, size=(300, 3))
    Rs = np.array([exp_so3(w) for w in rng.uniform(-0.3, 0.3, size=(300, 3))])
    batch = leg_lengths_batch(inria, P, Rs)
    for k in range(300):
        assert_allclose(batch[k], leg_lengths(inria, P[k], Rs[k]), rtol=0, atol=1e-15)


def test_batch_ik_rejects_mismatched_shapes(inria):
    with pytest.raises(ValueError, match=r'expected P \(N, 3\) and Rs \(N, 3, 3\)'):
        leg_lengths_batch(inria, np.zeros((4, 3)), np.zeros((3, 3, 3)))


def test_leg_kinematics_pieces_are_consistent(inria):
    p = np.array([0.01, -0.02, 0.54])
    R = euler_zxz_to_matrix(0.2, 0.1, -0.3)
    legs = leg_kinematics(inria, p, R)
    assert_allclose(legs.vectors, leg_vectors(inria, p, R))
    assert_allclose(np.linalg.norm(legs.directions, axis=1), 1.0, atol=1e-15)
    # A_i + l_i = C + CB_i: the leg closes the loop (Merlet eq. 3.8).
    assert_allclose(inria.base_points + legs.vectors, p + legs.platform_arms, atol=1e-15)
    # Each leg equals ‖p + R b_i − a_i‖ computed independently.
    for i in range(6):
        expected = np.linalg.norm(p + R @ inria.platform_points[i] - inria.base_points[i])
        assert abs(legs.lengths[i] - expected) < 1e-15


def test_position_from_orientation_and_lengths_is_exact(inria):
    # Merlet §3.1.2.3 "Note" (seed L1905): ρ_i² − ρ_j² is linear in C.
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        p = inria.home_position + rng.uniform(-0.02, 0.02, 3)
        R = exp_so3(rng.uniform(-0.2, 0.2, 3))
        rho = leg_lengths(inria, p, R)
        assert_allclose(
            platform_position_from_lengths(inria, R, rho, legs=(0, 1, 2, 3, 4, 5)), p, atol=1e-10
        )
