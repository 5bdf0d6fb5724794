"""Every solution of the direct kinematics: the homotopy on random 6-6 robots (40, Merlet
§4.3.5.1) and on the book's TSSM (16, §4.3.1.3), and the multistart search."""

import math

import numpy as np
import pytest

from hexapod_kinematics.assembly_modes import (
    GENERIC_SOLUTIONS,
    all_assembly_modes,
    assembly_modes,
    start_system,
)
from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.geometry import HexapodGeometry, load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3, rotation_angle_between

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


# ---- Every solution: the Study-parameter homotopy ---------------------------------------------


def _random_robot(seed: int):
    """A seeded random non-planar 6-6 in metres (anchors near circles of 0.2 m and 0.1 m, ±3 cm
    out of plane) and a random pose about 0.45 m above the base; (A, B, p, R, leg lengths)."""
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=(2, 6)), axis=1)
    A = np.stack([0.2 * np.cos(angles[0]), 0.2 * np.sin(angles[0]), np.zeros(6)], 1)
    B = np.stack([0.1 * np.cos(angles[1]), 0.1 * np.sin(angles[1]), np.zeros(6)], 1)
    A += rng.normal(scale=0.03, size=(6, 3))
    B += rng.normal(scale=0.02, size=(6, 3))
    p = np.array([0.0, 0.0, 0.45]) + rng.normal(scale=0.03, size=3)
    R = exp_so3(rng.normal(scale=0.2, size=3))
    rho = np.linalg.norm(p + B @ R.T - A, axis=1)
    return A, B, p, R, rho


def _complex_leg_lengths_squared(study: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """ρ_i² of complex Study coordinates (n, 8), from the pose they stand for (independent of the
    kernel's quadrics): R from the quaternion x, t = 2 y x̄ / x·x, complex bilinear products."""
    x0, xv, y0, yv = study[:, 0], study[:, 1:4], study[:, 4], study[:, 5:8]
    N = np.sum(study[:, :4] ** 2, axis=1)
    w, (x, y, z) = x0, xv.T
    R = (
        np.stack(
            [
                np.stack(
                    [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1
                ),
                np.stack(
                    [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1
                ),
                np.stack(
                    [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1
                ),
            ],
            axis=1,
        )
        / N[:, None, None]
    )
    t = 2.0 * (x0[:, None] * yv - y0[:, None] * xv + np.cross(xv, yv)) / N[:, None]
    legs = t[:, None, :] + np.einsum('nij,kj->nki', R, B) - A
    return np.sum(legs**2, axis=2)


def test_start_system_has_40_certified_solutions_from_128_paths_L2436():
    start = start_system()
    assert start.paths == 128
    assert start.solutions.shape == (GENERIC_SOLUTIONS, 8) == (40, 8)
    D = np.max(np.abs(start.solutions[:, None] - start.solutions[None]), axis=2)
    np.fill_diagonal(D, np.inf)
    assert D.min() > 1e-3


@pytest.mark.parametrize(
    'seed', [pytest.param(k, id=f'random-6-6-{k}-40-L2436') for k in range(20)]
)
def test_random_6_6_robot_has_40_certified_solutions_with_the_true_pose(seed):
    A, B, p, R, rho = _random_robot(seed)
    centred = np.vstack([A - A.mean(0), B - B.mean(0)])
    assert np.linalg.svd(A - A.mean(0), compute_uv=False)[2] > 1e-3  # base not planar
    assert np.linalg.svd(B - B.mean(0), compute_uv=False)[2] > 1e-3  # platform not planar
    assert centred.shape == (12, 3)
    r = all_assembly_modes((A, B), rho, seed=seed)
    assert r.n_finite == 40 and r.solutions.shape == (40, 8)
    assert r.certified and r.complete and r.n_failed == 0
    assert np.max(r.residuals) <= 1e-10 and r.max_residual <= 1e-10
    # distinct, and the complex ones in conjugate pairs (real coefficients)
    D = np.max(np.abs(r.solutions[:, None] - r.solutions[None]), axis=2)
    np.fill_diagonal(D, np.inf)
    assert D.min() > 1e-6
    complex_ = r.solutions[~r.is_real]
    for z in complex_:
        assert np.min(np.max(np.abs(complex_ - z.conj()), axis=1)) < 1e-8
    assert r.n_real == int(r.is_real.sum()) and r.n_real % 2 == 0
    # every solution satisfies the leg equations, checked through its pose
    rho2 = _complex_leg_lengths_squared(r.solutions, A, B)
    assert np.max(np.abs(rho2 - rho**2)) < 1e-11
    for m in r.modes:
        assert (
            np.max(np.abs(np.linalg.norm(m.position + B @ m.rotation.T - A, axis=1) - rho)) < 1e-12
        )
    # the pose that generated the lengths is one of the real solutions
    k = int(np.argmin([np.max(np.abs(m.position - p)) for m in r.modes]))
    assert np.max(np.abs(r.modes[k].position - p)) < 1e-10
    assert rotation_angle_between(r.modes[k].rotation, R) < 1e-10


@pytest.fixture(scope='module')
def tssm_homotopy(tssm):
    g, rho, _ = tssm
    return all_assembly_modes(g, rho)


def test_tssm_has_16_finite_solutions_all_real_the_multistart_ones_L2192(tssm, tssm_homotopy):
    """The same solver on the TSSM (at most 16, seed L2192): 16 finite, all real, the other 24 of
    the 40 paths at infinity (x·x → 0), and the modes are the multistart search's."""
    modes = tssm[2]
    r = tssm_homotopy
    assert (r.n_finite, r.n_real, r.n_at_infinity, r.n_failed) == (16, 16, 24, 0)
    assert r.certified and not r.complete  # complete means 40; the TSSM has 16
    assert r.runs == 2  # fewer than 40: a second γ confirms
    assert r.max_residual <= 1e-12
    for m in r.modes:
        dp = [np.max(np.abs(m.position - o.position)) for o in modes]
        k = int(np.argmin(dp))
        assert dp[k] < 1e-9
        assert rotation_angle_between(m.rotation, modes[k].rotation) < 1e-9
        assert m.assembly_mode_sign == modes[k].assembly_mode_sign


@pytest.mark.parametrize(
    'row', [pytest.param(r, id=f'Table4.4-{k + 1}-L{2278 + k}') for k, r in enumerate(TABLE_4_4)]
)
def test_table_4_4_modes_are_homotopy_solutions(tssm_homotopy, row):
    p, R = _pose(row)
    modes = tssm_homotopy.modes
    dp = [np.max(np.abs(m.position - p)) for m in modes]
    k = int(np.argmin(dp))
    assert dp[k] < 1.5e-6
    assert math.degrees(rotation_angle_between(modes[k].rotation, R)) < 5e-4


def test_total_degree_homotopy_and_another_gamma_give_the_same_40():
    A, B, _, _, rho = _random_robot(101)
    ref = all_assembly_modes((A, B), rho)
    for other in (
        all_assembly_modes((A, B), rho, method='total_degree'),
        all_assembly_modes((A, B), rho, seed=7),
    ):
        assert other.complete
        for z in ref.solutions:
            assert np.min(np.max(np.abs(other.solutions - z), axis=1)) < 1e-9
    assert all_assembly_modes((A, B), rho, method='total_degree').n_paths == 128


def test_symmetric_planar_preset_has_28_and_a_perturbed_one_40():
    """The Table 5.1 robot (planar, mirror-symmetric): 28 finite solutions, 12 paths at infinity,
    its real modes those of the multistart search; breaking the symmetry by 1e-3 of the anchors
    (still planar) gives 40, the 12 new ones far away (they come in from infinity)."""
    g = load_preset('inria_left_hand').geometry
    p = g.home_position + np.array([0.003, -0.002, 0.004])
    R = euler_zxz_to_matrix(0.2, 0.1, -0.15)
    rho = leg_lengths(g, p, R)
    r = all_assembly_modes(g, rho)
    assert (r.n_finite, r.n_at_infinity, r.n_failed) == (28, 12, 0) and r.certified
    multistart = assembly_modes(g, rho, n_orientations=600)
    assert len(multistart) <= r.n_real
    for m in multistart:
        assert min(np.max(np.abs(m.position - o.position)) for o in r.modes) < 1e-9
    rng = np.random.default_rng(0)
    A = g.base_points + rng.normal(scale=1e-4, size=(6, 3)) * [1, 1, 0]
    B = g.platform_points + rng.normal(scale=1e-4, size=(6, 3)) * [1, 1, 0]
    rho = np.linalg.norm(g.home_position + B - A, axis=1)
    perturbed = all_assembly_modes((A, B), rho)
    assert perturbed.n_finite == 40 and perturbed.complete
    size = np.sort(np.max(np.abs(perturbed.solutions[:, 4:]), axis=1))
    assert size[-12:].min() > 10 * size[:28].max()


def test_lengths_no_pose_has_complex_solutions_only():
    g = load_preset('inria_left_hand').geometry
    r = all_assembly_modes(g, np.array([0.05, 0.05, 0.05, 0.05, 0.05, 0.3]))
    assert r.n_real == 0 and r.modes == () and r.n_finite > 0 and r.certified


def test_all_assembly_modes_bad_input():
    with pytest.raises(ValueError, match='leg_lengths'):
        all_assembly_modes((TSSM_A, TSSM_B), np.ones(5))
    with pytest.raises(ValueError, match='leg_lengths'):
        all_assembly_modes((TSSM_A, TSSM_B), [0.2, 0.2, 0.2, np.nan, 0.2, 0.2])
    with pytest.raises(ValueError, match='method'):
        all_assembly_modes((TSSM_A, TSSM_B), np.full(6, 0.2), method='interval')
    with pytest.raises(ValueError, match='max_runs'):
        all_assembly_modes((TSSM_A, TSSM_B), np.full(6, 0.2), max_runs=0)
