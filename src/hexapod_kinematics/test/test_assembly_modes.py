"""Offline all-solutions search on the book's TSSM with 16 assembly modes (Merlet §4.3.1.3)."""

import math

import numpy as np
import pytest

from hexapod_kinematics.assembly_modes import assembly_modes
from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.geometry import HexapodGeometry, load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import euler_zxz_to_matrix, rotation_angle_between

# Table 4.3 (seed L2263-L2271), cm -> m. The platform joints coincide in pairs.
TSSM_A = (
    np.array(
        [
            [-9.7, 9.1, 0],
            [9.7, 9.1, 0],
            [12.76, 3.9, 0],
            [3, -13, 0],
            [-3, -13, 0],
            [-12.76, 3.9, 0],
        ]
    )
    / 100
)
TSSM_B = np.array([[0, 7.3, 0], [4.822, -5.480722, 0], [-4.822, -5.480722, 0]]).repeat(2, 0) / 100
NOMINAL = (0.0, 0.0, 20.0, -10.0, -5.0, 10.0)  # seed L2273: cm and degrees, z-x-z
TABLE_4_4 = [  # seed L2278-L2285
    (0.1099, -6.8071, 15.1572, 178.790092, 104.247298, -179.3975),
    (0.0, 0.0, 20.0, 170.0000, 4.999992, -170.0000),
    (2.8029, -4.6660, 12.7406, 55.389531, 89.178208, 136.1996),
    (1.3617, 4.9038, 17.3824, -106.331771, 149.931849, 58.9676),
    (0.1606, 5.3765, 17.1868, -170.380852, 164.013963, 7.9545),
    (-0.3524, -3.8663, 11.9183, -12.559631, 45.110726, -168.3013),
    (-1.4134, 4.8262, 17.4299, 102.640488, 147.384474, -61.9768),
    (-2.3355, -4.4679, 12.5478, -50.849043, 79.039617, -137.3532),
]


def _pose(row):
    return np.array(row[:3]) / 100, euler_zxz_to_matrix(*np.radians(row[3:]))


@pytest.fixture(scope='module')
def tssm():
    g = HexapodGeometry(TSSM_A, TSSM_B, 0.01, 1.0, shared_platform_points=((0, 1), (2, 3), (4, 5)))
    rho = leg_lengths(g, *_pose(NOMINAL))
    return g, rho, assembly_modes(g, rho)


def test_tssm_has_exactly_16_real_assembly_modes_L2273(tssm):
    g, rho, modes = tssm
    assert len(modes) == 16
    for m in modes:
        assert np.max(np.abs(leg_lengths(g, m.position, m.rotation) - rho)) <= 1e-9
        assert m.residual <= 1e-12
        assert np.allclose(m.rotation.T @ m.rotation, np.eye(3), atol=1e-12)
        det = np.linalg.det(inverse_jacobian(g, m.position, m.rotation))
        assert m.assembly_mode_sign == int(np.sign(det)) != 0
    # 8 above the base and their 8 mirror images (x, y, −z) (seed L2277).
    above = [m for m in modes if m.position[2] > 0]
    below = [m for m in modes if m.position[2] < 0]
    assert len(above) == len(below) == 8
    for m in above:
        mirror = m.position * [1, 1, -1]
        assert min(np.max(np.abs(b.position - mirror)) for b in below) < 1e-10
    # All distinct poses.
    for i, a in enumerate(modes):
        for b in modes[i + 1 :]:
            distance = np.max(np.abs(a.position - b.position))
            assert distance + rotation_angle_between(a.rotation, b.rotation) > 1e-4


@pytest.mark.parametrize(
    'row', [pytest.param(r, id=f'Table4.4-{k + 1}-L{2278 + k}') for k, r in enumerate(TABLE_4_4)]
)
def test_table_4_4_modes_are_found(tssm, row):
    """Each listed pose is one of ours within the table's accuracy: its 4-decimal positions and
    its rows reproduce the lengths only to 1.3e-4 cm (digest seed-ch1-4 §6.1), so positions agree
    to 1.5e-4 cm and rotations (compared as matrices, not Euler triples) to 5e-4 degrees."""
    _, _, modes = tssm
    p, R = _pose(row)
    dp = [np.max(np.abs(m.position - p)) for m in modes]
    k = int(np.argmin(dp))
    assert dp[k] < 1.5e-6
    assert math.degrees(rotation_angle_between(modes[k].rotation, R)) < 5e-4


def test_same_modes_with_another_seed_and_fewer_starts(tssm):
    g, rho, modes = tssm
    again = assembly_modes(g, rho, n_orientations=300, seed=99)
    assert len(again) == 16
    for m in again:
        assert min(np.max(np.abs(m.position - o.position)) for o in modes) < 1e-10


def test_points_tuple_and_bad_input(tssm):
    _, rho, _ = tssm
    assert len(assembly_modes((TSSM_A, TSSM_B), rho, n_orientations=300)) == 16
    with pytest.raises(ValueError, match='leg_lengths'):
        assembly_modes((TSSM_A, TSSM_B), rho[:5])
    with pytest.raises(ValueError, match='two'):
        assembly_modes((TSSM_A, TSSM_B[:4]), rho)


def test_general_preset_modes_include_the_true_pose_and_match_dk():
    """On the Table 5.1 robot the pose that generated the lengths is among the modes, and the
    warm-started DK from that mode's neighbourhood returns it."""
    g = load_preset('inria_left_hand').geometry
    p = g.home_position + np.array([0.01, -0.01, 0.005])
    R = euler_zxz_to_matrix(0.2, 0.1, -0.15)
    rho = leg_lengths(g, p, R)
    modes = assembly_modes(g, rho, n_orientations=600)
    assert len(modes) >= 2 and len(modes) % 2 == 0  # planar base/platform: mirror pairs
    best = min(modes, key=lambda m: np.max(np.abs(m.position - p)))
    assert np.max(np.abs(best.position - p)) < 1e-9
    for m in modes:
        assert np.max(np.abs(leg_lengths(g, m.position, m.rotation) - rho)) <= 1e-12
    r = DirectKinematics(g).solve(rho, p + 1e-4, R)
    assert np.max(np.abs(r.position - best.position)) < 1e-9
