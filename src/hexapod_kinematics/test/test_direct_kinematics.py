"""Direct kinematics: the book's Table 4.8 tests, DK∘IK round trips over each preset's workspace,
compiled kernel = numpy reference, warm start, guards, malformed input."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics import dk_compiled
from hexapod_kinematics.certification import certify_solution
from hexapod_kinematics.direct_kinematics import REASONS, DirectKinematics, DKInputError
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths, leg_lengths_batch
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3, rot_z

PRESETS = ('inria_left_hand', 'pi_h811')
BACKENDS = ('compiled', 'numpy')
N_PROPERTY_POSES = 10_000


@pytest.fixture(scope='module')
def inria():
    return load_preset('inria_left_hand').geometry


def _angles(R_a, R_b):
    """(N,) angles of R_aᵀ R_b, atan2 form (accurate near 0)."""
    M = np.einsum('nji,njk->nik', R_a, R_b)
    vee = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], 1)
    return np.arctan2(0.5 * np.linalg.norm(vee, axis=1), 0.5 * (np.einsum('nii->n', M) - 1.0))


def workspace_poses(name, count, seed):
    """``count`` seeded random poses of the preset's workspace (``workspace`` section: position
    disc or box, tilt ≤ tilt_max, torsion ≤ torsion_max) whose legs are within the limits."""
    preset = load_preset(name)
    g, ws = preset.geometry, preset.workspace
    rng = np.random.default_rng(seed)
    P_all, R_all = [], []
    while sum(len(p) for p in P_all) < count:
        n = 4 * count
        if 'position_radius' in ws:
            r = ws['position_radius'] * np.sqrt(rng.uniform(size=n))
            a = rng.uniform(0, 2 * math.pi, n)
            z = rng.uniform(ws['position_z_min'], ws['position_z_max'], n)
            P = np.stack([r * np.cos(a), r * np.sin(a), z], 1)
            P[:, :2] += g.home_position[:2]
        else:
            P = rng.uniform(ws['position_box_min'], ws['position_box_max'], size=(n, 3))
        tilt = rng.uniform(0, ws['tilt_max'], n)
        b = rng.uniform(0, 2 * math.pi, n)
        torsion = rng.uniform(-ws['torsion_max'], ws['torsion_max'], n)
        Rs = np.array(
            [
                exp_so3(t * np.array([math.cos(c), math.sin(c), 0.0])) @ rot_z(s) @ g.home_rotation
                for t, c, s in zip(tilt, b, torsion, strict=True)
            ]
        )
        rho = leg_lengths_batch(g, P, Rs)
        ok = np.all((rho >= g.leg_length_min) & (rho <= g.leg_length_max), axis=1)
        P_all.append(P[ok])
        R_all.append(Rs[ok])
    P, Rs = np.concatenate(P_all)[:count], np.concatenate(R_all)[:count]
    return g, P, Rs, leg_lengths_batch(g, P, Rs)


# ---- The book's Table 4.8 (seed L2763-L2777) on the Table 5.1 robot ----------------------------
TABLE_4_8 = [
    ((3, 3, 40, 0, 0, 0), (2.9, 2.9, 39.9, 0.5, -0.5, 0.5)),
    ((3, 3, 40, 0, 0, 0), (0, 0, 40, 0, 0, 0)),
    ((3, 3, 40, 0, 0, 0), (2.95, 2.95, 39.95, 0.1, -0.1, 0.1)),
    ((3, 3, 40, 0, 0, 0), (0, 0, 45, 0, 0, 0)),
    ((4, -5, 47, 15, -10, 20), (0, 0, 45, 0, 0, 0)),
    ((2, -2, 46, 15, -10, 20), (0, 0, 45, 0, 0, 0)),
]


def _book_pose(row):
    return np.array(row[:3]) / 100.0, euler_zxz_to_matrix(*np.radians(row[3:]))


@pytest.mark.parametrize('method', ['quasi_newton', 'newton'])
@pytest.mark.parametrize(
    'tolerance',
    [pytest.param(1e-4, id='book-0.01cm-L2752'), pytest.param(1e-12, id='ours-1e-12m')],
)
@pytest.mark.parametrize(
    'test', [pytest.param(k, id=f'Table4.8-test{k}-L{2764 + 2 * k}') for k in range(6)]
)
def test_table_4_8_converges(inria, test, tolerance, method):
    """All six book tests converge (the book's z = 40-47 cm poses are outside the 50-57 cm
    stroke, seed L2752 digest flag: limits are not checked here). Iterations (0.01 cm;
    1e-12 m), quasi-Newton: 1, 2, 1, 3, 3, 3; 5, 5, 4, 6, 7, 7."""
    exact, guess = TABLE_4_8[test]
    p, R = _book_pose(exact)
    rho = leg_lengths(inria, p, R)
    results = []
    for backend in BACKENDS:
        dk = DirectKinematics(
            inria, tolerance=tolerance, method=method, backend=backend, check_limits=False
        )
        r = dk.solve(rho, *_book_pose(guess))
        assert r.converged and r.reason == 'converged'
        assert r.residual <= tolerance
        assert r.iterations <= 8
        if tolerance < 1e-9:
            assert np.max(np.abs(r.position - p)) < 1e-9
            assert _angles(r.rotation[None], R[None])[0] < 1e-9
        results.append(r)
    assert results[0].iterations == results[1].iterations
    assert_allclose(results[0].position, results[1].position, atol=1e-12 + tolerance)


# ---- Property tests over each preset's workspace ----------------------------------------------
@pytest.fixture(scope='module', params=PRESETS)
def workspace(request):
    return request.param, workspace_poses(request.param, N_PROPERTY_POSES, seed=2024)


@pytest.mark.parametrize('backend', BACKENDS)
def test_dk_of_ik_round_trip_cold_start_from_home(workspace, backend):
    name, (g, P, Rs, rho) = workspace
    dk = DirectKinematics(g, backend=backend)
    n = len(P)
    pos, rot = np.empty((n, 3)), np.empty((n, 3, 3))
    res, iters, codes = np.empty(n), np.empty(n, int), np.empty(n, int)
    for k in range(n):
        dk.reset()  # cold start from the home pose
        codes[k] = dk.solve_into(rho[k])
        pos[k], rot[k] = dk.out_position, dk.out_rotation
        res[k], iters[k] = dk.out_residual, dk.out_iterations
    assert np.all(codes == 0), f'{name}: failures {np.bincount(codes)}'
    assert np.max(res) <= 1e-12
    assert np.max(np.abs(pos - P)) < 1e-9
    assert np.max(_angles(rot, Rs)) < 1e-9
    assert np.max(iters) <= 12


def test_compiled_kernel_equals_numpy_reference_on_random_workspace_poses(workspace):
    """Same iterations, poses to 1e-12, certified radius to 1e-9 (relative), assembly sign,
    over a subset of the workspace poses solved from home."""
    _, (g, P, _, rho) = workspace
    out = {}
    for backend in BACKENDS:
        dk = DirectKinematics(g, backend=backend)
        rows = []
        for k in range(0, len(P), 10):
            dk.reset()
            assert dk.solve_into(rho[k]) == 0
            rows.append(dk.output.copy())
        out[backend] = np.array(rows)
    c, n = out['compiled'], out['numpy']
    assert np.array_equal(c[:, 12], n[:, 12])  # iterations
    assert np.array_equal(c[:, 14], n[:, 14])  # assembly-mode sign
    assert_allclose(c[:, :12], n[:, :12], rtol=0, atol=1e-12)
    assert_allclose(c[:, 15], n[:, 15], rtol=1e-9)
    assert np.all(np.isfinite(c[:, 15])) and np.all(c[:, 15] > 0)


def _circle_stream(g, count, seed=0):
    """A smooth 1 kHz trajectory: a tilted circle about the home pose, legs within limits."""
    t = np.arange(count) * 1e-3
    w = 2 * math.pi * 0.5
    scale = float(np.mean(np.linalg.norm(g.platform_points, axis=1)))
    P = g.home_position + np.stack(
        [
            0.2 * scale * np.cos(w * t),
            0.2 * scale * np.sin(w * t),
            0.04 * scale * np.sin(2 * w * t),
        ],
        1,
    )
    Rs = np.array(
        [
            exp_so3(0.05 * np.array([-math.sin(w * s), math.cos(w * s), 0.0]))
            @ rot_z(0.05 * math.sin(w * s))
            for s in t
        ]
    )
    return P, Rs, leg_lengths_batch(g, P, Rs)


@pytest.mark.parametrize('preset', PRESETS)
def test_warm_started_stream_same_in_both_backends(preset):
    g = load_preset(preset).geometry
    P, Rs, rho = _circle_stream(g, 1500)
    assert np.all((rho > g.leg_length_min) & (rho < g.leg_length_max))
    outputs = {}
    for backend in BACKENDS:
        dk = DirectKinematics(g, backend=backend)
        dk.reset(P[0], Rs[0])
        rows = []
        for k in range(len(P)):
            assert dk.solve_into(rho[k]) == 0
            rows.append(dk.output.copy())
        outputs[backend] = np.array(rows)
    c, n = outputs['compiled'], outputs['numpy']
    assert np.array_equal(c[:, 12], n[:, 12])
    assert_allclose(c[:, :12], n[:, :12], rtol=0, atol=1e-12)
    assert_allclose(c[:, 15], n[:, 15], rtol=1e-9)
    # Warm starting: a few iterations per 1 ms tick, and the estimate tracks the truth.
    assert c[:, 12].mean() <= 3 and c[:, 12].max() <= 4
    assert np.max(np.abs(c[:, :3] - P)) < 1e-9
    assert np.max(_angles(c[:, 3:12].reshape(-1, 3, 3), Rs)) < 1e-9


def test_compiled_stream_loop_matches_per_call_solves(inria):
    P, Rs, rho = _circle_stream(inria, 500)
    dk = DirectKinematics(inria)
    dk.reset(P[0], Rs[0])
    buf = dk._impl.buf.copy()
    iterations = np.zeros(len(P), np.int64)
    poses = np.zeros((len(P), 12))
    dk_compiled.dk_solve_stream(buf, rho, iterations, poses)
    for k in range(len(P)):
        assert dk.solve_into(rho[k]) == 0
        assert dk.out_iterations == iterations[k]
        assert np.array_equal(dk.output[:12], poses[k])


def test_rotation_stays_orthonormal_over_many_warm_solves(inria):
    P, Rs, rho = _circle_stream(inria, 4000)
    dk = DirectKinematics(inria)
    dk.reset(P[0], Rs[0])
    for _ in range(5):  # 20 000 solves, going round the circle twice and a half
        for k in range(len(P)):
            dk.solve_into(rho[k])
    R = dk.estimate[1]
    assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-15 * 10


@pytest.mark.parametrize('backend', BACKENDS)
def test_result_fields(inria, backend):
    p = inria.home_position + np.array([0.01, -0.005, 0.002])
    R = euler_zxz_to_matrix(0.1, 0.05, -0.08)
    rho = leg_lengths(inria, p, R)
    dk = DirectKinematics(inria, backend=backend)
    r = dk.solve(rho)
    assert r.converged and r.reason == 'converged' and r.iterations >= 1
    assert r.residual == pytest.approx(
        np.max(np.abs(leg_lengths(inria, r.position, r.rotation) - rho)), abs=1e-15
    )
    assert r.assembly_mode_sign == int(np.sign(np.linalg.det(inverse_jacobian(inria, p, R))))
    cert = certify_solution(inria, r.position, r.rotation, rho)
    assert r.certified_radius == pytest.approx(cert.radius, rel=1e-9)
    assert 1e-5 < r.certified_radius < 1e-2
    p_est, R_est = dk.estimate
    assert_allclose(p_est, r.position)
    assert_allclose(R_est, r.rotation)
    # Solving the same lengths again from the estimate takes no step.
    assert dk.solve(rho).iterations == 0
    no_cert = DirectKinematics(inria, backend=backend, certify=False).solve(rho)
    assert math.isnan(no_cert.certified_radius) and no_cert.converged


# ---- Malformed input: ValueError ----------------------------------------------------------------
def _with(index, value):
    rho = [0.53] * 6
    rho[index] = value
    return rho


BAD_INPUT = [
    pytest.param([0.53] * 5, 'expected 6 values, got 5', id='5-values'),
    pytest.param([0.53] * 7, 'expected 6 values, got 7', id='7-values'),
    pytest.param(np.full((2, 6), 0.53), r'expected 6 values, got shape \(2, 6\)', id='2d'),
    pytest.param(_with(2, math.nan), r'leg_lengths\[2\] \(leg_3\) is not finite', id='nan'),
    pytest.param(_with(5, math.inf), r'leg_lengths\[5\] \(leg_6\) is not finite', id='inf'),
    pytest.param(_with(1, 0.0), r'leg_lengths\[1\] \(leg_2\) = 0.0 must be > 0', id='zero'),
    pytest.param(_with(3, -0.5), r'leg_lengths\[3\] \(leg_4\) = -0.5 must be > 0', id='neg'),
    pytest.param(['a'] * 6, 'not a list of numbers', id='strings'),
]


@pytest.mark.parametrize('backend', BACKENDS)
@pytest.mark.parametrize(('value', 'match'), BAD_INPUT)
def test_malformed_input_raises_value_error(inria, backend, value, match):
    dk = DirectKinematics(inria, backend=backend)
    before = dk.estimate
    with pytest.raises(ValueError, match=match):
        dk.solve(value)
    with pytest.raises(DKInputError, match=match):
        dk.solve_into(value if not isinstance(value, list) else np.array(value, dtype=object))
    assert_allclose(dk.estimate[0], before[0])


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'method': 'broyden'}, 'method: expected one of'),
        ({'backend': 'cuda'}, 'backend: expected one of'),
        ({'tolerance': -1.0}, 'tolerance: must be finite and > 0'),
        ({'max_iterations': 0}, 'max_iterations: must be >= 1'),
        ({'refresh_ratio': 2.0}, r'refresh_ratio: must be in \(0, 1\]'),
        ({'limit_margin': -0.01}, 'limit_margin: must be finite and >= 0'),
    ],
)
def test_bad_settings_are_rejected(inria, kwargs, match):
    with pytest.raises(ValueError, match=match):
        DirectKinematics(inria, **kwargs)


def test_bad_guess_is_rejected(inria):
    dk = DirectKinematics(inria)
    rho = leg_lengths(inria, inria.home_position, np.eye(3))
    with pytest.raises(ValueError, match='rotation: not a rotation matrix'):
        dk.solve(rho, rotation=2 * np.eye(3))
    with pytest.raises(ValueError, match='position: expected 3 coordinates'):
        dk.solve(rho, position=[0.0, 0.5])
    with pytest.raises(ValueError, match='position: contains NaN'):
        dk.reset(position=[0.0, math.nan, 0.5])


# ---- Numeric trouble: converged=False with a reason; the warm start survives ------------------
def _tracked(dk, g):
    """Solve one pose near home; return its lengths and the estimate afterwards."""
    p = g.home_position + np.array([0.004, 0.003, -0.002])
    R = exp_so3(np.array([0.01, -0.02, 0.03]))
    rho = leg_lengths(g, p, R)
    assert dk.solve(rho).converged
    return rho, dk.estimate


def _assert_estimate_kept(dk, g, rho, estimate):
    assert_allclose(dk.estimate[0], estimate[0], atol=0)
    assert_allclose(dk.estimate[1], estimate[1], atol=0)
    r = dk.solve(rho)  # the next good measurement: tracked from the kept estimate
    assert r.converged and r.iterations <= 2


@pytest.mark.parametrize('backend', BACKENDS)
def test_inconsistent_lengths_fail_cleanly(inria, backend):
    """|ρ_1 − ρ_2| ≤ |A_1A_2| + |B_1B_2| = 0.156 m for every pose (triangle inequality), so these
    lengths have no solution."""
    dk = DirectKinematics(inria, backend=backend, check_limits=False)
    rho, estimate = _tracked(dk, inria)
    bad = np.array([0.30, 0.55, 0.55, 0.55, 0.55, 0.55])
    r = dk.solve(bad)
    assert not r.converged
    assert r.reason in ('diverged', 'iteration_limit', 'singular_jacobian')
    assert r.assembly_mode_sign == 0 and math.isnan(r.certified_radius)
    _assert_estimate_kept(dk, inria, rho, estimate)


@pytest.mark.parametrize('backend', BACKENDS)
def test_singular_jacobian_is_reported(inria, backend):
    """At ψ = ±90° about the vertical the Table 5.1 robot is singular (det J⁻¹ = 0)."""
    dk = DirectKinematics(inria, backend=backend, check_limits=False)
    rho, estimate = _tracked(dk, inria)
    R_sing = rot_z(-math.pi / 2)
    J = inverse_jacobian(inria, inria.home_position, R_sing)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[-1] / s[0] < 1e-15
    target = leg_lengths(inria, inria.home_position + np.array([0, 0, 0.002]), rot_z(-1.5))
    r = dk.solve(target, inria.home_position, R_sing)
    assert not r.converged and r.reason == 'singular_jacobian' and r.iterations == 0
    _assert_estimate_kept(dk, inria, rho, estimate)
    # Lengths of the singular pose itself, started there: converged, but the sign is 0.
    r = dk.solve(leg_lengths(inria, inria.home_position, R_sing), inria.home_position, R_sing)
    assert r.converged and r.assembly_mode_sign == 0 and math.isnan(r.certified_radius)


@pytest.mark.parametrize('backend', BACKENDS)
def test_outside_limits_without_iterating(inria, backend):
    dk = DirectKinematics(inria, backend=backend)
    rho, estimate = _tracked(dk, inria)
    far = rho.copy()
    far[2] = inria.leg_length_max[2] + 0.02  # 2 cm beyond the stroke: margin is 7 mm
    r = dk.solve(far)
    assert r.reason == 'outside_limits' and not r.converged and r.iterations == 0
    assert math.isnan(r.residual)
    _assert_estimate_kept(dk, inria, rho, estimate)
    # Slightly outside (1 mm) still solves: a real pose with leg 3 just past its limit.
    p = inria.home_position + np.array([0.0, 0.0, 0.0335])
    slightly = leg_lengths(inria, p, np.eye(3))
    assert np.all(slightly > inria.leg_length_max) and np.all(
        slightly < inria.leg_length_max + 0.002
    )
    r = dk.solve(slightly)
    assert r.converged and np.max(np.abs(r.position - p)) < 1e-9


@pytest.mark.parametrize('backend', BACKENDS)
def test_iteration_limit_and_divergence_guard(inria, backend):
    exact, guess = TABLE_4_8[4]
    p, R = _book_pose(exact)
    rho = leg_lengths(inria, p, R)
    dk = DirectKinematics(inria, backend=backend, check_limits=False, max_iterations=1)
    r = dk.solve(rho, *_book_pose(guess))
    assert r.reason == 'iteration_limit' and r.iterations == 1 and not r.converged
    assert_allclose(dk.estimate[0], inria.home_position)  # the guess was not committed
    dk = DirectKinematics(inria, backend=backend, check_limits=False, max_translation_step=1e-3)
    r = dk.solve(rho, *_book_pose(guess))
    assert r.reason == 'diverged' and r.iterations == 0
    dk = DirectKinematics(inria, backend=backend, check_limits=False, max_residual=1e-3)
    assert dk.solve(rho, *_book_pose(guess)).reason == 'diverged'
    assert set(REASONS) == {
        'converged',
        'iteration_limit',
        'diverged',
        'singular_jacobian',
        'outside_limits',
    }


def test_kernel_never_raises_on_a_zero_length_leg(inria):
    """error_model='numpy': an iterate with B_1 on A_1 makes n_1 = 0/0 = NaN instead of raising
    ZeroDivisionError, and the NaN Jacobian is reported as singular."""
    buf = dk_compiled.make_buffer(inria, DirectKinematics(inria, backend='numpy').settings)
    buf[dk_compiled.X : dk_compiled.X + 3] = inria.base_points[0] - inria.platform_points[0]
    buf[dk_compiled.X + 3 : dk_compiled.X + 12] = np.eye(3).ravel()
    assert dk_compiled._evaluate(buf, np.full(6, 0.53)) >= 0.53
    assert np.isnan(buf[dk_compiled.N_VEC])
    assert dk_compiled._factor(buf) == 0


@pytest.mark.parametrize('backend', BACKENDS)
def test_quasi_newton_settings_change_the_iteration(inria, backend):
    """A Jacobian kept constant from the guess (Merlet's "constant matrix A", seed L2613)
    converges linearly: more steps than Newton-Raphson on the same book test."""
    exact, guess = TABLE_4_8[4]
    p, R = _book_pose(exact)
    rho = leg_lengths(inria, p, R)
    counts = {}
    for name, kwargs in {
        'newton': {'method': 'newton'},
        'default': {},
        'constant': {'jacobian_refresh': 1000, 'refresh_ratio': 1.0, 'max_iterations': 500},
    }.items():
        dk = DirectKinematics(inria, backend=backend, check_limits=False, **kwargs)
        r = dk.solve(rho, *_book_pose(guess))
        assert r.converged and np.max(np.abs(r.position - p)) < 1e-9
        counts[name] = r.iterations
    assert counts['newton'] <= counts['default'] < counts['constant']
