"""The compiled primitives against their numpy oracles (``rotations``, ``jacobian``, LAPACK).

Every kernel takes its exp/log map, cross products, J⁻¹ rows (Merlet eq. 5.30), 6x6 LU and
rotation check from ``hexapod_kinematics.primitives``; these tests hold each one to the numpy
reference on seeded random inputs and on the edges: tiny angles (the Taylor branches), angles
near π, singular and non-finite matrices, non-unit and NaN quaternions.
"""

import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics import primitives as prim
from hexapod_kinematics import rotations as rot
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_kinematics
from hexapod_kinematics.jacobian import inverse_jacobian

RNG_SEED = 20261216


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# Rotation angles (rad) covering the branches: θ² below 1e-16 (Taylor), just above it, ordinary,
# near π (the log's symmetric-part branch starts at cos θ = −0.99), π itself.
ANGLES = [0.0, 1e-12, 5e-9, 1.1e-8, 1e-6, 1e-3, 0.5, 2.0, 3.0, math.pi - 1e-6, math.pi]


@pytest.mark.parametrize('angle', ANGLES)
def test_exp_so3_equals_rodrigues_of_the_numpy_oracle(angle):
    rng = np.random.default_rng(RNG_SEED)
    for axis in _unit(rng, 20):
        w = angle * axis
        E = np.array(prim.exp_so3(*w)).reshape(3, 3)
        # the oracle's diagonal is 1 + b (ŵ²)_kk, the primitive's 1 + b (w_k² − θ²): a few ulp
        assert_allclose(E, rot.exp_so3(w), rtol=0, atol=1e-15)
        assert_allclose(E.T @ E, np.eye(3), rtol=0, atol=1e-15)


def test_exp_left_rotates_in_the_base_frame_and_may_write_in_place():
    rng = np.random.default_rng(RNG_SEED)
    for w, v in zip(rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), strict=True):
        R = rot.exp_so3(v)
        out = np.empty((3, 3))
        prim.exp_left(*w, R, out)
        assert_allclose(out, rot.exp_so3(w) @ R, rtol=0, atol=1e-15)
        same = R.copy()
        prim.exp_left(*w, same, same)
        assert np.array_equal(same, out)


def test_exp_left_at_is_exp_left_on_a_flat_buffer_block():
    rng = np.random.default_rng(RNG_SEED)
    buf = rng.normal(size=40)  # the block sits at an offset, its neighbours stay untouched
    w = rng.normal(size=3)
    R = rot.exp_so3(rng.normal(size=3))
    buf[17:26] = R.ravel()
    before = buf.copy()
    prim.exp_left_at(*w, buf, 17)
    expected = np.empty((3, 3))
    prim.exp_left(*w, R, expected)
    assert np.array_equal(buf[17:26], expected.ravel())
    assert np.array_equal(np.delete(buf, range(17, 26)), np.delete(before, range(17, 26)))


@pytest.mark.parametrize('angle', ANGLES)
def test_log_so3_equals_the_numpy_oracle_and_inverts_exp(angle):
    rng = np.random.default_rng(RNG_SEED)
    for axis in _unit(rng, 20):
        R = rot.exp_so3(angle * axis)
        phi = np.array(prim.log_so3(R))
        # near π the axis is conditioned like 1/(π − θ): both forms lose digits there
        atol = 2e-15 if angle < 3.0 else 1e-12
        assert_allclose(phi, rot.log_so3(R), rtol=0, atol=atol)
        assert np.linalg.norm(phi) <= math.pi + 1e-15
        # exp(log R) = R at every angle (at π the sign of the axis is a free choice)
        assert_allclose(rot.exp_so3(phi), R, rtol=0, atol=atol)


def test_log_so3_near_pi_recovers_the_axis_from_the_symmetric_part():
    for R, axis in ((rot.rot_x(math.pi - 1e-9), [1, 0, 0]), (rot.rot_y(math.pi), [0, 1, 0])):
        phi = np.array(prim.log_so3(R))
        assert_allclose(np.abs(phi), (math.pi - (1e-9 if axis[0] else 0.0)) * np.array(axis))


def test_cross_and_cross_into_equal_numpy_cross():
    rng = np.random.default_rng(RNG_SEED)
    for a, b in zip(rng.normal(size=(100, 3)), rng.normal(size=(100, 3)), strict=True):
        assert_allclose(prim.cross(*a, *b), np.cross(a, b), rtol=0, atol=1e-15)
        out = np.empty(3)
        prim.cross_into(a, b, out)
        assert np.array_equal(out, np.array(prim.cross(*a, *b)))
        a2 = a.copy()
        prim.cross_into(a2, b, a2)  # out may be an input
        assert np.array_equal(a2, out)


def test_inverse_jacobian_row_is_merlet_eq_5_30():
    g = load_preset('inria_left_hand').geometry
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        p = g.home_position + rng.normal(scale=0.01, size=3)
        R = rot.exp_so3(rng.normal(scale=0.1, size=3))
        legs = leg_kinematics(g, p, R)
        rows = np.array(
            [
                prim.inverse_jacobian_row(*c, *n)
                for c, n in zip(legs.platform_arms, legs.directions, strict=True)
            ]
        )
        assert_allclose(rows, inverse_jacobian(g, p, R), rtol=0, atol=1e-15)


def _well_conditioned(rng, n):
    for _ in range(n):
        A = rng.normal(size=(6, 6))
        if np.linalg.cond(A) < 1e4:
            yield A


def _factor(A):
    """lu_factor6 of A inside a flat buffer at offsets, as the DK keeps it."""
    buf = np.full(64, np.nan)
    buf[5:41] = A.ravel()
    piv = np.full(6, -1, dtype=np.int64)
    uinv = np.empty(6)
    sign, umin, umax = prim.lu_factor6(buf, 5, piv, 0, uinv, 0)
    return buf, piv, uinv, sign, umin, umax


def test_lu_factor6_is_lapack_getrf():
    import scipy.linalg

    rng = np.random.default_rng(RNG_SEED)
    for A in _well_conditioned(rng, 100):
        buf, piv, uinv, sign, umin, umax = _factor(A)
        lu, ipiv = scipy.linalg.lu_factor(A)
        assert_allclose(buf[5:41].reshape(6, 6), lu, rtol=1e-12, atol=1e-13)
        assert np.array_equal(piv, ipiv)
        assert sign == np.sign(np.linalg.det(A))
        diag = np.abs(np.diag(lu))
        assert_allclose([umin, umax], [diag.min(), diag.max()], rtol=1e-12)
        assert_allclose(uinv, 1.0 / np.diag(lu), rtol=1e-12)
        assert np.isnan(buf[:5]).all() and np.isnan(buf[41:]).all()


def test_lu_solves_and_inverse_equal_numpy():
    rng = np.random.default_rng(RNG_SEED)
    for A in _well_conditioned(rng, 100):
        buf, piv, uinv, _, _, _ = _factor(A)
        b = rng.normal(size=6)
        x = np.concatenate([[7.0], b])
        prim.lu_solve6(buf, 5, piv, 0, uinv, 0, x, 1)
        assert x[0] == 7.0
        assert_allclose(x[1:], np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
        y = b.copy()
        prim.lu_solve6_transposed(buf, 5, piv, 0, uinv, 0, y, 0)
        assert_allclose(y, np.linalg.solve(A.T, b), rtol=1e-10, atol=1e-12)
        linv, inv = np.empty(36), np.empty(36)
        prim.lu_inverse6(buf, 5, uinv, 0, linv, 0, inv, 0)
        P = np.eye(6)
        for k, p in enumerate(piv):  # the interchanges, as a matrix: P A = L U
            P[[k, p]] = P[[p, k]]
        assert_allclose(inv.reshape(6, 6) @ P, np.linalg.inv(A), rtol=1e-10, atol=1e-12)
        x6 = np.empty(6)
        assert prim.solve6(A, b, x6) == prim.OK
        assert_allclose(x6, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)


def test_solve6_may_write_over_its_right_hand_side():
    rng = np.random.default_rng(RNG_SEED)
    A = next(_well_conditioned(rng, 100))
    b = rng.normal(size=6)
    x = np.empty(6)
    prim.solve6(A, b, x)
    prim.solve6(A, b, b)
    assert np.array_equal(b, x)


def _singular_cases():
    rng = np.random.default_rng(RNG_SEED)
    A = rng.normal(size=(6, 6))
    dependent = A.copy()
    dependent[:, 5] = 2.0 * dependent[:, 4]
    nearly = A.copy()
    nearly[:, 5] = nearly[:, 4] + 1e-15 * rng.normal(size=6)
    zero_column = A.copy()
    zero_column[:, 2] = 0.0
    with_nan, with_inf = A.copy(), A.copy()
    with_nan[3, 1] = np.nan
    with_inf[0, 0] = np.inf
    return [
        pytest.param(np.zeros((6, 6)), id='zero'),
        pytest.param(dependent, id='dependent columns'),
        pytest.param(nearly, id='dependent to 1e-15'),
        pytest.param(zero_column, id='zero column'),
        pytest.param(with_nan, id='NaN'),
        pytest.param(with_inf, id='Inf'),
        pytest.param(np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1e-13]), id='pivot 1e-13 of 1'),
    ]


@pytest.mark.parametrize('A', _singular_cases())
def test_solve6_reports_singular_and_leaves_x_alone(A):
    x = np.full(6, 3.0)
    assert prim.solve6(A, np.ones(6), x) == prim.ERR_SINGULAR
    assert np.array_equal(x, np.full(6, 3.0))


@pytest.mark.parametrize('bad', [0.0, np.nan, np.inf])
def test_lu_factor6_stops_at_a_zero_or_non_finite_pivot_column(bad):
    A = np.eye(6)
    A[:, 3] = bad
    sign, umin, _ = _factor(A)[3:]
    assert sign == 0.0 and umin == 0.0  # pivot_min = 0 makes any relative test fail


def test_solve6_accepts_a_pivot_just_above_the_tolerance():
    A = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1e-11])
    x = np.empty(6)
    assert prim.solve6(A, np.ones(6), x) == prim.OK
    assert_allclose(x, [1, 1, 1, 1, 1, 1e11])


@pytest.mark.parametrize(
    'R',
    [
        pytest.param(np.eye(3), id='trace > 0'),
        pytest.param(rot.rot_x(3.0), id='R00 largest'),
        pytest.param(rot.rot_y(3.0), id='R11 largest'),
        pytest.param(rot.rot_z(3.0), id='R22 largest'),
        pytest.param(rot.rot_x(math.pi) @ rot.rot_z(0.3), id='w = 0'),
    ],
)
def test_quaternion_from_matrix_equals_the_numpy_oracle_in_every_branch(R):
    out = np.full(6, np.nan)
    prim.quaternion_from_matrix(R, out, 1)
    q = out[1:5]
    assert_allclose(q, rot.matrix_to_quaternion(R), rtol=0, atol=1e-15)
    assert q[3] >= 0.0
    assert_allclose(rot.quaternion_to_matrix(q), R, rtol=0, atol=1e-15)
    assert np.isnan(out[0]) and np.isnan(out[5])


def test_quaternion_from_matrix_round_trips_random_rotations():
    rng = np.random.default_rng(RNG_SEED)
    out = np.empty(4)
    for w in rng.normal(scale=1.5, size=(200, 3)):
        R = rot.exp_so3(w)
        prim.quaternion_from_matrix(R, out, 0)
        assert_allclose(out, rot.matrix_to_quaternion(R), rtol=0, atol=1e-15)


def test_check_rotation_statuses():
    p = np.zeros(3)
    tol = prim.ROTATION_TOLERANCE
    assert prim.check_rotation(p, rot.exp_so3(np.array([0.3, -1.0, 2.0])), tol) == prim.OK
    assert prim.check_rotation(p, (1.0 + 0.4 * tol) * np.eye(3), tol) == prim.OK
    assert prim.check_rotation(p, (1.0 + 0.6 * tol) * np.eye(3), tol) == prim.ERR_NOT_ROTATION
    assert prim.check_rotation(p, np.diag([1.0, 1.0, -1.0]), tol) == prim.ERR_REFLECTION
    bad = np.eye(3)
    bad[1, 2] = np.nan
    assert prim.check_rotation(p, bad, tol) == prim.ERR_POSE_NONFINITE
    assert prim.check_rotation(np.array([0.0, np.inf, 0.0]), np.eye(3), tol) == (
        prim.ERR_POSE_NONFINITE
    )


# --- the one quaternion check (rotations.quaternion_problem) ------------------------------------


@pytest.mark.parametrize(
    ('q', 'match'),
    [
        ([0.0, 0.0, 0.0, 2.0], r'not unit: \|q\| = 2 '),
        ([0.0, 0.0, 0.1, 1.0], r'not unit: \|q\| = 1.00498756'),
        ([0.0, 0.0, math.nan, 1.0], 'non-finite'),
        ([math.inf, 0.0, 0.0, 0.0], 'non-finite'),
        ([0.0, 0.0, 0.0, 0.0], r'not unit: \|q\| = 0 '),
    ],
)
def test_quaternion_problem_says_why(q, match):
    problem = rot.quaternion_problem(*q)
    assert problem is not None
    assert re.search(match, problem), problem
    with pytest.raises(ValueError, match=match):
        rot.check_quaternion(q)


def test_quaternion_tolerance_is_on_the_norm():
    for scale, ok in ((1.0 + 0.9 * rot.QUATERNION_UNIT_TOLERANCE, True),
                      (1.0 - 0.9 * rot.QUATERNION_UNIT_TOLERANCE, True),
                      (1.0 + 1.1 * rot.QUATERNION_UNIT_TOLERANCE, False),
                      (1.0 - 1.1 * rot.QUATERNION_UNIT_TOLERANCE, False)):  # fmt: skip
        q = scale * np.array([0.5, -0.5, 0.5, 0.5])
        assert (rot.quaternion_problem(*q.tolist()) is None) is ok, scale
    assert_allclose(rot.check_quaternion([0.0, 0.0, 0.0, 1.0]), [0.0, 0.0, 0.0, 1.0])


def test_solve_complex_equals_numpy_and_refuses_a_singular_system():
    rng = np.random.default_rng(3)
    for n in (1, 3, 8):
        A = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
        b = rng.normal(size=n) + 1j * rng.normal(size=n)
        A0, b0 = A.copy(), b.copy()
        x = np.zeros(n, complex)
        assert prim.solve_complex(A, b, x, n, np.empty((n, n + 1), complex)) == prim.OK
        assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10)
        assert np.array_equal(A, A0) and np.array_equal(b, b0)  # inputs untouched
    A = np.ones((3, 3), complex)
    x = np.zeros(3, complex)
    status = prim.solve_complex(A, np.ones(3, complex), x, 3, np.empty((3, 4), complex))
    assert status == prim.ERR_SINGULAR
