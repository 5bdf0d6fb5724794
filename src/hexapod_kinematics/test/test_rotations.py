"""Rotations: exp/log round trips (near 0 and π), quaternions, the book's z-x-z Euler angles."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.rotations import (
    check_quaternion,
    euler_zxz_to_matrix,
    exp_so3,
    hat,
    log_so3,
    matrix_to_euler_zxz,
    matrix_to_quaternion,
    quaternion_to_matrix,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle_between,
)

RNG_SEED = 20240611


def _random_unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _is_rotation(R):
    return np.allclose(R.T @ R, np.eye(3), atol=1e-13) and abs(np.linalg.det(R) - 1) < 1e-13


def test_hat_is_the_cross_product_with_the_standard_sign():
    rng = np.random.default_rng(RNG_SEED)
    for v, a in zip(rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), strict=True):
        assert_allclose(hat(v) @ a, np.cross(v, a), atol=1e-14)


def test_book_eq_4_27_printed_hat_rotates_the_wrong_way():
    # Digest seed-ch1-4 §2.9.2: the v̂ printed at seed L2643 gives Rz(−α); ours gives Rz(+α).
    alpha = 0.3
    v = np.array([0.0, 0.0, 1.0])
    printed = np.array([[0, v[2], -v[1]], [-v[2], 0, v[0]], [v[1], -v[0], 0]])
    dR_book = np.eye(3) + (1 - math.cos(alpha)) * printed @ printed + math.sin(alpha) * printed
    assert_allclose(dR_book, rot_z(-alpha), atol=1e-15)
    assert_allclose(exp_so3(alpha * v), rot_z(alpha), atol=1e-15)


@pytest.mark.parametrize(
    'scale', [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.5, 2.0, math.pi - 1e-3, math.pi - 1e-7]
)
def test_exp_log_round_trip(scale):
    rng = np.random.default_rng(RNG_SEED)
    for axis in _random_unit(rng, 200):
        w = scale * axis
        R = exp_so3(w)
        assert _is_rotation(R)
        w_back = log_so3(R)
        assert_allclose(w_back, w, atol=2e-9 if scale > 3 else 1e-14, rtol=1e-12)
        assert_allclose(exp_so3(w_back), R, atol=1e-14)


def test_log_at_exactly_pi_gives_an_angle_pi_rotation():
    rng = np.random.default_rng(RNG_SEED)
    for axis in _random_unit(rng, 100):
        R = exp_so3(math.pi * axis)
        w = log_so3(R)
        assert abs(np.linalg.norm(w) - math.pi) < 1e-9
        assert_allclose(exp_so3(w), R, atol=1e-12)  # axis or its opposite: same rotation


def test_exp_of_small_vector_matches_first_order_and_axis_angle():
    rng = np.random.default_rng(RNG_SEED)
    for w in 1e-9 * rng.normal(size=(20, 3)):
        assert_allclose(exp_so3(w), np.eye(3) + hat(w), atol=1e-17)
    assert_allclose(exp_so3([0.7, 0, 0]), rot_x(0.7), atol=1e-15)
    assert_allclose(exp_so3([0, -0.4, 0]), rot_y(-0.4), atol=1e-15)


def test_quaternion_matrix_round_trip_and_convention():
    rng = np.random.default_rng(RNG_SEED)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for qi in q:
        R = quaternion_to_matrix(qi)
        assert _is_rotation(R)
        q_back = matrix_to_quaternion(R)
        assert q_back[3] >= 0
        assert_allclose(q_back, qi if qi[3] >= 0 else -qi, atol=1e-12)
    # (x, y, z, w) order: rotation by a about z is (0, 0, sin(a/2), cos(a/2)).
    a = 0.9
    assert_allclose(quaternion_to_matrix([0, 0, math.sin(a / 2), math.cos(a / 2)]), rot_z(a))


@pytest.mark.parametrize(
    ('q', 'match'),
    [
        ([0.0, 0.0, 0.0, 2.0], 'not unit'),
        ([0.0, 0.0, math.nan, 1.0], 'non-finite'),
        ([0.0, 0.0, 1.0], '4 components'),
    ],
)
def test_bad_quaternions_are_rejected(q, match):
    with pytest.raises(ValueError, match=match):
        check_quaternion(q)


def test_euler_zxz_round_trip_and_equivalent_triple():
    rng = np.random.default_rng(RNG_SEED)
    for psi, theta, phi in rng.uniform(-math.pi, math.pi, size=(500, 3)):
        R = euler_zxz_to_matrix(psi, theta, phi)
        angles = matrix_to_euler_zxz(R)
        assert 0 <= angles[1] <= math.pi
        assert_allclose(euler_zxz_to_matrix(*angles), R, atol=1e-12)
        # (ψ + π, −θ, φ + π) is the same rotation (digest seed-ch1-4 §1.1).
        same = euler_zxz_to_matrix(psi + math.pi, -theta, phi + math.pi)
        assert rotation_angle_between(same, R) < 1e-12
    # Gimbal lock at θ = 0: only ψ + φ is defined.
    R = euler_zxz_to_matrix(0.3, 0.0, 0.5)
    assert_allclose(euler_zxz_to_matrix(*matrix_to_euler_zxz(R)), R, atol=1e-14)


def test_euler_zxz_written_out_matches_the_digest():
    psi, theta, phi = 0.4, -0.7, 1.9
    c, s = math.cos, math.sin
    expected = np.array(
        [
            [
                c(psi) * c(phi) - s(psi) * c(theta) * s(phi),
                -c(psi) * s(phi) - s(psi) * c(theta) * c(phi),
                s(psi) * s(theta),
            ],
            [
                s(psi) * c(phi) + c(psi) * c(theta) * s(phi),
                -s(psi) * s(phi) + c(psi) * c(theta) * c(phi),
                -c(psi) * s(theta),
            ],
            [s(theta) * s(phi), s(theta) * c(phi), c(theta)],
        ]
    )
    assert_allclose(euler_zxz_to_matrix(psi, theta, phi), expected, atol=1e-15)


# TSSM of Merlet Table 4.3 (seed L2263-L2271), cm, and the rows of Table 4.4 (seed L2278-L2285).
TSSM_A = np.array(
    [[-9.7, 9.1, 0], [9.7, 9.1, 0], [12.76, 3.9, 0], [3, -13, 0], [-3, -13, 0], [-12.76, 3.9, 0]]
)
TSSM_B = np.array(
    [
        [0, 7.3, 0],
        [0, 7.3, 0],
        [4.822, -5.480722, 0],
        [4.822, -5.480722, 0],
        [-4.822, -5.480722, 0],
        [-4.822, -5.480722, 0],
    ]
)
TABLE_4_4 = [
    pytest.param((0.1099, -6.8071, 15.1572, 178.790092, 104.247298, -179.3975), id='T4.4-1-L2278'),
    pytest.param((0.0, 0.0, 20.0, 170.0000, 4.999992, -170.0000), id='T4.4-2-L2279'),
    pytest.param((2.8029, -4.6660, 12.7406, 55.389531, 89.178208, 136.1996), id='T4.4-3-L2280'),
    pytest.param((1.3617, 4.9038, 17.3824, -106.331771, 149.931849, 58.9676), id='T4.4-4-L2281'),
    pytest.param((0.1606, 5.3765, 17.1868, -170.380852, 164.013963, 7.9545), id='T4.4-5-L2282'),
    pytest.param((-0.3524, -3.8663, 11.9183, -12.559631, 45.110726, -168.3013), id='T4.4-6-L2283'),
    pytest.param((-1.4134, 4.8262, 17.4299, 102.640488, 147.384474, -61.9768), id='T4.4-7-L2284'),
    pytest.param((-2.3355, -4.4679, 12.5478, -50.849043, 79.039617, -137.3532), id='T4.4-8-L2285'),
]


def _tssm_lengths(row, convention):
    p = np.array(row[:3])
    R = convention(*np.radians(row[3:]))
    return np.linalg.norm(p + TSSM_B @ R.T - TSSM_A, axis=1)


NOMINAL = (0.0, 0.0, 20.0, -10.0, -5.0, 10.0)  # seed L2273


@pytest.mark.parametrize('row', TABLE_4_4)
def test_zxz_convention_reproduces_tssm_table_4_4(row):
    """Only R = Rz(ψ) Rx(θ) Rz(φ) makes every Table 4.4 row an assembly mode of the nominal
    lengths (digest seed-ch1-4 §6.1: residuals ≤ 1.3e-4 cm at the table's rounding)."""
    rho = _tssm_lengths(NOMINAL, euler_zxz_to_matrix)
    assert np.max(np.abs(_tssm_lengths(row, euler_zxz_to_matrix) - rho)) < 2e-4
    # Mirror through the base plane (x, y, −z, ψ, −θ, φ) is also a solution (seed L2277).
    mirror = (row[0], row[1], -row[2], row[3], -row[4], row[5])
    assert np.max(np.abs(_tssm_lengths(mirror, euler_zxz_to_matrix) - rho)) < 2e-4


def test_other_euler_conventions_fail_the_tssm_oracle():
    def zyz(psi, theta, phi):
        return rot_z(psi) @ rot_y(theta) @ rot_z(phi)

    def extrinsic(psi, theta, phi):
        return rot_z(phi) @ rot_x(theta) @ rot_z(psi)

    for convention in (zyz, extrinsic):
        rho = _tssm_lengths(NOMINAL, convention)
        errors = [np.max(np.abs(_tssm_lengths(r.values[0], convention) - rho)) for r in TABLE_4_4]
        assert max(errors) > 1.0  # centimetres: far from a solution


def test_tssm_nominal_leg_lengths_match_the_digest():
    # Digest seed-ch1-4 §2.3 (computed from L2263, L2273).
    expected = [21.740868, 21.745106, 23.805404, 21.821620, 21.959675, 23.930495]
    assert_allclose(_tssm_lengths(NOMINAL, euler_zxz_to_matrix), expected, atol=1e-6)
