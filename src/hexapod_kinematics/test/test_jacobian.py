"""Inverse Jacobian, accelerations, statics, stiffness: the book's Tables 5.2, 5.3 and eq. 8.9,
and finite-difference / physical-consistency properties."""

import itertools
import math
from decimal import ROUND_DOWN, ROUND_HALF_UP, Decimal

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import HexapodGeometry, load_preset
from hexapod_kinematics.inverse_kinematics import leg_kinematics, leg_lengths
from hexapod_kinematics.jacobian import (
    inverse_jacobian,
    inverse_jacobian_derivative,
    leg_accelerations,
    leg_forces_for_wrench,
    leg_rates,
    stiffness_matrix,
    twist_from_leg_rates,
    wrench_from_leg_forces,
)
from hexapod_kinematics.rotations import exp_so3, rot_z

SEED = 11
PRESETS = ('inria_left_hand', 'pi_h811')


def matches_printed(value: float, printed: str) -> bool:
    """``printed`` is ``value`` rounded (half up) or truncated to the printed decimals: the book
    truncates about half of its Table 5.2/5.3 entries (e.g. C_2^n = 63.92766 printed 63.927)."""
    decimals = len(printed.split('.')[1]) if '.' in printed else 0
    quantum = Decimal(1).scaleb(-decimals)
    v = Decimal(repr(float(value)))
    return Decimal(printed) in (
        v.quantize(quantum, ROUND_HALF_UP),
        v.quantize(quantum, ROUND_DOWN),
    )


def test_matches_printed_rejects_a_wrong_digit():
    assert matches_printed(63.92766, '63.927') and matches_printed(63.92766, '63.928')
    assert not matches_printed(63.92766, '63.926')
    assert matches_printed(-23.9286, '-23.928') and not matches_printed(-23.9286, '-23.930')


@pytest.fixture(scope='module')
def table_5_1_cm():
    """The Table 5.1 robot in centimetres, the units of the book's Tables 5.2/5.3 and eq. 8.9."""
    g = load_preset('inria_left_hand').geometry
    return HexapodGeometry(g.base_points * 100, g.platform_points * 100, 1.0, 100.0)


POSES = {  # seed L3316
    'P1': (np.array([0.0, 0.0, 53.0]), rot_z(0.0)),
    'P2': (np.array([0.0, 0.0, 53.0]), rot_z(math.radians(30.0))),
    'P3': (np.array([10.0, 10.0, 53.0]), rot_z(0.0)),
}


def _three_point_jacobian(geometry, p, R, triplet):
    """6x9 inverse Jacobian on the coordinates of 3 platform points (digest seed-ch5-7 §2.3)."""
    n = leg_kinematics(geometry, p, R).directions
    B = geometry.platform_points
    M = np.vstack([B[list(triplet)][:, :2].T, np.ones(3)])
    J3 = np.zeros((6, 9))
    for i in range(6):
        w = np.linalg.solve(M, [B[i, 0], B[i, 1], 1.0])
        for j in range(3):
            J3[i, 3 * j : 3 * j + 3] = w[j] * n[i]
    return J3


def _indices(geometry, pose):
    p, R = POSES[pose]
    J = inverse_jacobian(geometry, p, R)
    Jk = np.linalg.inv(J)
    Jn = J.copy()
    Jn[:, 3:] /= 53.0  # "dividing the orientation components by 53" (seed L3325)
    c23, cF3 = [], []
    for tri in itertools.combinations(range(6), 3):
        J3 = _three_point_jacobian(geometry, p, R, tri)
        s = np.linalg.svd(J3, compute_uv=False)
        c23.append(s[0] / s[-1])
        cF3.append(np.linalg.cond(J3 @ J3.T, 'fro'))
    mt, mo = (math.sqrt(np.linalg.det(Jk[s] @ Jk[s].T)) for s in (slice(0, 3), slice(3, 6)))
    return {
        'Cd': np.linalg.det(J),
        'C2': np.linalg.cond(J),
        'C2n': np.linalg.cond(Jn),
        'CF': np.linalg.cond(J, 'fro'),  # standard κ_F; the book's definition text is wrong
        'CFn': np.linalg.cond(Jn, 'fro'),
        'C23min': min(c23),
        'C23max': max(c23),
        'CF3min': min(cF3),
        'CF3max': max(cF3),
        'Mt': mt,
        'Mo': mo,
    }


TABLE_5_3 = {  # seed L3336-L3338, and M_t, M_o from L3333
    'P1': (
        '-29.219',
        '75.14',
        '63.927',
        '152.84',
        '70.167',
        '9.55',
        '55.472',
        '258.85',
        '3204.91',
        '12.65',
        '0.004266',
    ),
    'P2': (
        '-24.644',
        '75.162',
        '73.847',
        '154.048',
        '80.938',
        '9.619',
        '43.837',
        '218.8',
        '2383.58',
        '20.45',
        '0.00754',
    ),
    'P3': (
        '-23.928',
        '80.646',
        '68.42',
        '158.3',
        '74.70',
        '10.065',
        '58.95',
        '286.46',
        '3617.96',
        '13.99',
        '0.00471',
    ),
}
KEYS = ('Cd', 'C2', 'C2n', 'CF', 'CFn', 'C23min', 'C23max', 'CF3min', 'CF3max', 'Mt', 'Mo')
TABLE_5_3_CASES = [
    pytest.param(
        pose, key, printed, id=f'Table5.3-{pose}-{key}-{"L3333" if key in ("Mt", "Mo") else line}'
    )
    for (pose, row), line in zip(TABLE_5_3.items(), ('L3336', 'L3337', 'L3338'), strict=True)
    for key, printed in zip(KEYS, row, strict=True)
]


@pytest.mark.parametrize(('pose', 'key', 'printed'), TABLE_5_3_CASES)
def test_table_5_3_indices(table_5_1_cm, pose, key, printed):
    value = _indices(table_5_1_cm, pose)[key]
    assert matches_printed(value, printed), f'{pose} {key}: computed {value!r}, book {printed}'


TABLE_5_2 = {  # seed L3319-L3321; columns x, y, z (mm), θx, θy, θz ("rad": degree-scaled)
    'P1': ('0.1184', '0.1268', '0.010087', '0.1185', '0.1184', '0.697'),
    'P2': ('0.1189', '0.1274', '0.01266', '0.1333', '0.1429', '0.808'),
    'P3': ('0.123', '0.1309', '0.0372', '0.15', '0.1663', '0.7208'),
}
TABLE_5_2_CASES = [
    pytest.param(pose, axis, printed, id=f'Table5.2-{pose}-{name}-L{3319 + k}')
    for k, (pose, row) in enumerate(TABLE_5_2.items())
    for axis, (name, printed) in enumerate(
        zip(('x', 'y', 'z', 'tx', 'ty', 'tz'), row, strict=True)
    )
]


@pytest.mark.parametrize(('pose', 'axis', 'printed'), TABLE_5_2_CASES)
def test_table_5_2_maximal_positioning_errors(table_5_1_cm, pose, axis, printed):
    """Digest seed-ch5-7 §2.3 recipe: 0.01 · Σ_j |J_k[i, j]| (cm units), the rotation entries
    scaled by 180/π (the caption's "rad" is wrong)."""
    p, R = POSES[pose]
    Jk = np.linalg.inv(inverse_jacobian(table_5_1_cm, p, R))
    mpe = 0.01 * np.sum(np.abs(Jk), axis=1)
    mpe[3:] *= 180.0 / math.pi
    assert matches_printed(mpe[axis], printed), f'computed {mpe[axis]!r}, book {printed}'


def test_table_5_2_ranking_p1_best(table_5_1_cm):
    # "A reasonable ranking in terms of accuracy is P1 >> P2 > P3" (seed L3316): C_d agrees.
    cd = {k: abs(_indices(table_5_1_cm, k)['Cd']) for k in POSES}
    assert cd['P1'] > cd['P2'] > cd['P3']


# Merlet eq. 8.9 (seed L5070): K/k for the left hand at its nominal pose, cm units.
EQ_8_9 = [
    ['0.05077', '0.0', '0.0', '0.0', '1.848', '1e-6'],
    ['0.0', '0.05077', '-1e-7', '-1.848', '0.0', '0.0'],
    ['0.0', '-1e-7', '5.898', '0.00002', '0.0', '0.0'],
    ['0.0', '-1.848', '0.00002', '183.71', '0.0', '0.0'],
    ['1.848', '0.0', '0.0', '0.0', '183.7', '0.0008'],
    ['1e-6', '0.0', '0.0', '0.0', '0.0008', '4.0'],
]


EQ_8_9_CASES = [
    pytest.param(i, j, id=f'eq8.9-K{i + 1}{j + 1}-L5070') for i in range(6) for j in range(i, 6)
]


@pytest.mark.parametrize(('i', 'j'), EQ_8_9_CASES)
def test_stiffness_matrix_eq_8_9(table_5_1_cm, i, j):
    """K = J⁻ᵀ diag(k) J⁻¹ at (0, 0, 53.3) cm (seed L2716). Zero entries are zero by symmetry
    (seed L5066); the book's powers of ten (K16 "10^-6", K23 "−10^-7") are orders of magnitude:
    we get 8.8e-6 and −1.3e-7 (the digest flags K16)."""
    J = inverse_jacobian(table_5_1_cm, np.array([0.0, 0.0, 53.3]), np.eye(3))
    K = stiffness_matrix(J, 1.0)
    assert_allclose(K, K.T, atol=1e-12)
    printed = EQ_8_9[i][j]
    value = K[i, j]
    if printed == '0.0':
        assert abs(value) < 1e-12
    elif 'e' in printed:
        assert np.sign(value) == np.sign(float(printed))
        assert math.floor(math.log10(abs(value))) == round(math.log10(abs(float(printed))))
    else:
        assert matches_printed(value, printed), f'computed {value!r}, book {printed}'


def test_stiffness_scales_with_leg_stiffness(table_5_1_cm):
    J = inverse_jacobian(table_5_1_cm, np.array([0.0, 0.0, 53.3]), np.eye(3))
    k = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert_allclose(stiffness_matrix(J, k), J.T @ np.diag(k) @ J, rtol=1e-13, atol=1e-12)
    # Positive definite away from singularities: a stiffness.
    assert np.min(np.linalg.eigvalsh(stiffness_matrix(J, k))) > 0


def _random_states(geometry, rng, count):
    for _ in range(count):
        p = geometry.home_position + rng.uniform(-0.2, 0.2, 3) * np.ptp(geometry.base_points[:, 0])
        R = exp_so3(rng.uniform(-0.3, 0.3, 3))
        twist = np.concatenate([rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.5])
        twist_dot = np.concatenate([rng.normal(size=3) * 0.5, rng.normal(size=3) * 5.0])
        yield p, R, twist, twist_dot


def _pose_along(p, R, twist, twist_dot, t):
    """Pose at time t of p(t) = p + V t + a t²/2, R(t) = exp(Ω t + α t²/2) R: at t = 0 the twist
    is W and its derivative is Ẇ (the cross term of the exponential map vanishes there)."""
    return (
        p + twist[:3] * t + 0.5 * twist_dot[:3] * t * t,
        exp_so3(twist[3:] * t + 0.5 * twist_dot[3:] * t * t) @ R,
    )


@pytest.mark.parametrize('preset', PRESETS)
def test_inverse_jacobian_matches_finite_differences_of_the_ik(preset):
    g = load_preset(preset).geometry
    rng = np.random.default_rng(SEED)
    h = 1e-6
    for p, R, twist, _ in _random_states(g, rng, 200):
        plus = leg_lengths(g, *_pose_along(p, R, twist, np.zeros(6), h))
        minus = leg_lengths(g, *_pose_along(p, R, twist, np.zeros(6), -h))
        fd = (plus - minus) / (2 * h)
        J = inverse_jacobian(g, p, R)
        assert_allclose(leg_rates(J, twist), fd, rtol=0, atol=1e-9 * (1 + np.abs(fd).max()))
        assert_allclose(twist_from_leg_rates(J, J @ twist), twist, atol=1e-10)


@pytest.mark.parametrize('preset', PRESETS)
def test_leg_accelerations_match_second_differences(preset):
    """The digest's corrected formula (seed-ch5-7 §1.7), not the book's eq. 5.46-5.51."""
    g = load_preset(preset).geometry
    rng = np.random.default_rng(SEED + 1)
    h = 1e-4
    for p, R, twist, twist_dot in _random_states(g, rng, 200):
        rho = [leg_lengths(g, *_pose_along(p, R, twist, twist_dot, t)) for t in (-h, 0.0, h)]
        fd = (rho[0] - 2 * rho[1] + rho[2]) / (h * h)
        acc = leg_accelerations(g, p, R, twist, twist_dot)
        assert_allclose(acc, fd, rtol=0, atol=2e-5 * (1 + np.abs(fd).max()))


@pytest.mark.parametrize('preset', PRESETS)
def test_inverse_jacobian_derivative_matches_finite_differences(preset):
    g = load_preset(preset).geometry
    rng = np.random.default_rng(SEED + 2)
    h = 1e-6
    for p, R, twist, twist_dot in _random_states(g, rng, 100):
        J_plus = inverse_jacobian(g, *_pose_along(p, R, twist, twist_dot, h))
        J_minus = inverse_jacobian(g, *_pose_along(p, R, twist, twist_dot, -h))
        fd = (J_plus - J_minus) / (2 * h)
        Jdot = inverse_jacobian_derivative(g, p, R, twist)
        assert_allclose(Jdot, fd, rtol=0, atol=1e-7 * (1 + np.abs(fd).max()))
        # ρ̈ = J⁻¹ Ẇ + (d/dt J⁻¹) W: Merlet eq. 5.43 with its dot restored.
        J = inverse_jacobian(g, p, R)
        assert_allclose(
            J @ twist_dot + Jdot @ twist, leg_accelerations(g, p, R, twist, twist_dot), atol=1e-10
        )


@pytest.mark.parametrize('preset', PRESETS)
def test_statics_round_trip_and_virtual_work(preset):
    g = load_preset(preset).geometry
    rng = np.random.default_rng(SEED + 3)
    for p, R, twist, _ in _random_states(g, rng, 200):
        J = inverse_jacobian(g, p, R)
        tau = rng.normal(size=6) * 100.0
        wrench = wrench_from_leg_forces(J, tau)
        assert_allclose(leg_forces_for_wrench(J, wrench), tau, rtol=1e-9, atol=1e-9)
        # Power balance: τ·ρ̇ = 𝓕·W (Merlet eq. 8.2 is the dual of eq. 5.40).
        assert abs(tau @ leg_rates(J, twist) - wrench @ twist) < 1e-9 * (1 + abs(wrench @ twist))
        # The wrench is the sum of the leg forces along n_i and their moments about C.
        legs = leg_kinematics(g, p, R)
        force = (tau[:, None] * legs.directions).sum(axis=0)
        moment = np.cross(legs.platform_arms, tau[:, None] * legs.directions).sum(axis=0)
        assert_allclose(wrench, np.concatenate([force, moment]), atol=1e-9)


def test_compiled_leg_motion_equals_the_numpy_reference():
    from hexapod_kinematics.geometry import load_preset
    from hexapod_kinematics.ik_compiled import LegMotion
    from hexapod_kinematics.inverse_kinematics import leg_lengths as _lengths
    from hexapod_kinematics.jacobian import inverse_jacobian as _jinv
    from hexapod_kinematics.jacobian import leg_accelerations as _acc
    from hexapod_kinematics.rotations import exp_so3 as _exp

    rng = np.random.default_rng(11)
    g = load_preset('inria_left_hand').geometry
    motion = LegMotion(g)
    for _ in range(200):
        p = g.home_position + rng.uniform(-0.02, 0.02, 3)
        R = _exp(rng.uniform(-0.3, 0.3, 3))
        W, Wd = rng.standard_normal(6), rng.standard_normal(6)
        lengths, rates, accel = motion(p, R, W, Wd)
        np.testing.assert_allclose(lengths, _lengths(g, p, R), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rates, _jinv(g, p, R) @ W, rtol=0, atol=1e-14)
        np.testing.assert_allclose(accel, _acc(g, p, R, W, Wd), rtol=0, atol=1e-12)
