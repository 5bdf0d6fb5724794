"""TrajectoryGenerator: limits, continuity, exact rotations, waypoints, rejections, determinism."""

import dataclasses
import math
import re
import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_control.trajectory_generator import (
    CommandResult,
    TrajectoryGenerator,
    TrajectoryInputError,
    TrajectoryLimits,
    Waypoint,
)
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.path import GENERAL, STRAIGHT
from hexapod_kinematics.rotations import (
    exp_so3,
    log_so3,
    matrix_to_quaternion,
    rotation_angle_between,
)

PRESET = load_preset('inria_left_hand')
LIMITS = TrajectoryLimits.from_preset(PRESET)
HOME = PRESET.geometry.home_position
DT = 0.001
TOL = 1e-9  # relative excess over a limit allowed for rounding


def _gen(validator=None, **kw):
    return TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3), validator, **kw)


def _vee(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def _dense(path, h=2.5e-4):
    ts = np.append(np.arange(0.0, path.duration, h), path.duration)
    return ts, [path.sample(float(t)) for t in ts]


def _arrays(samples):
    P = np.array([s.position for s in samples])
    R = np.array([s.rotation for s in samples])
    W = np.array([s.twist for s in samples])
    A = np.array([s.acceleration for s in samples])
    return P, R, W, A


def _random_rotation(rng, max_angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return exp_so3(axis * rng.uniform(0.0, max_angle))


def _check_limits(ts, W, A, rotation_too=True):
    """Per-axis |v|, |a| and |jerk| (finite difference of a) within the limits."""
    axes = slice(0, 6) if rotation_too else slice(0, 3)
    assert np.all(np.abs(W[:, axes]) <= LIMITS.velocity[axes] * (1 + TOL) + 1e-15)
    assert np.all(np.abs(A[:, axes]) <= LIMITS.acceleration[axes] * (1 + TOL) + 1e-12)
    jerk = np.diff(A, axis=0) / np.diff(ts)[:, None]
    assert np.all(np.abs(jerk[:, axes]) <= LIMITS.jerk[axes] * (1 + 1e-6))


# --- limits ------------------------------------------------------------------------------------


def test_limits_from_the_preset_motion_section():
    assert_allclose(LIMITS.velocity, [0.08, 0.08, 0.08, 0.6, 0.6, 0.6])
    assert_allclose(LIMITS.jerk, [40, 40, 40, 300, 300, 300])
    assert TrajectoryLimits.from_preset(load_preset('pi_h811')).velocity[0] == 0.005


@pytest.mark.parametrize(
    ('motion', 'match'),
    [
        ({'velocity_max': [0.1] * 6, 'acceleration_max': [1.0] * 6}, r'motion\.jerk_max: missing'),
        (
            {'velocity_max': [0.1] * 5, 'acceleration_max': [1.0] * 6, 'jerk_max': [1.0] * 6},
            r'motion\.velocity_max: needs 6 values',
        ),
        (
            {
                'velocity_max': [0.1] * 6,
                'acceleration_max': [1, 1, 0, 1, 1, 1],
                'jerk_max': [1] * 6,
            },
            r'acceleration_max\[2\] \(z\): must be finite and > 0',
        ),
        (
            {
                'velocity_max': [0.1] * 6,
                'acceleration_max': [1] * 6,
                'jerk_max': [1] * 5 + [np.nan],
            },
            r'jerk_max\[5\] \(rz\)',
        ),
        (None, r'motion: missing section'),
    ],
)
def test_limits_reject_bad_values(motion, match):
    with pytest.raises(TrajectoryInputError, match=match):
        TrajectoryLimits.from_mapping(motion)


def test_generator_rejects_bad_configuration():
    with pytest.raises(TrajectoryInputError, match='dt'):
        TrajectoryGenerator(LIMITS, -1.0, HOME, np.eye(3))
    with pytest.raises(TrajectoryInputError, match='initial_rotation: quaternion is not unit'):
        TrajectoryGenerator(LIMITS, DT, HOME, [0, 0, 0, 1.1])
    with pytest.raises(TrajectoryInputError, match='initial_position'):
        TrajectoryGenerator(LIMITS, DT, [0, np.nan, 0.5], np.eye(3))


# --- point-to-point moves ----------------------------------------------------------------------


def test_moves_from_rest_respect_every_per_axis_limit_and_arrive_exactly():
    rng = np.random.default_rng(10)
    for k in range(12):
        g = _gen()
        target = HOME + rng.uniform(-0.03, 0.03, size=3)
        R_target = _random_rotation(rng, 0.4 if k % 2 else 0.0)
        result = g.command_pose(0.0, target, matrix_to_quaternion(R_target))
        assert result.accepted, result.reason
        # Ruckig's discrete durations: the move ends on a tick.
        assert abs(result.duration / DT - round(result.duration / DT)) < 1e-9
        ts, samples = _dense(result.path)
        _, _, W, A = _arrays(samples)
        _check_limits(ts, W, A)  # from rest the rotation keeps its axis: Ω, α are limited too
        end = result.path.sample(result.duration)
        assert np.array_equal(end.position, target)
        assert rotation_angle_between(end.rotation, R_target) < 1e-14
        assert not end.twist.any() and not end.acceleration.any()
        # Continuity along the whole move (no jumps between dense samples).
        assert np.max(np.abs(np.diff(W[:, :3], axis=0))) <= 1.5 * 2.5e-4 * (1 + 1e-6)


def test_large_rotation_is_exact_and_follows_the_geodesic():
    axis = np.array([1.0, -2.0, 3.0]) / math.sqrt(14.0)
    R0 = exp_so3([0.1, 0.2, 0.0])
    R_target = exp_so3(axis * math.radians(170.0)) @ R0
    g = TrajectoryGenerator(LIMITS, DT, HOME, R0)
    result = g.command_pose(0.0, HOME, R_target)
    assert result.accepted, result.reason
    end = g.update(result.duration)
    assert rotation_angle_between(end.rotation, R_target) < 1e-14
    phi_total = log_so3(R_target @ R0.T)
    _, samples = _dense(result.path)
    s_prev = -1.0
    for s in samples:
        phi = log_so3(s.rotation @ R0.T)
        # On the geodesic: R(t) = exp(s(t) Φ^) R0 with s ∈ [0, 1] nondecreasing (vs slerp).
        frac = float(phi @ phi_total) / float(phi_total @ phi_total)
        assert np.linalg.norm(phi - frac * phi_total) < 1e-12
        assert -1e-12 <= frac <= 1 + 1e-12 and frac >= s_prev - 1e-12
        s_prev = frac
        # Fixed axis: Ω is parallel to Φ as well.
        assert np.linalg.norm(np.cross(s.twist[3:], axis)) < 1e-12
    W = _arrays(samples)[2]
    assert np.max(np.abs(W[:, 3:])) == pytest.approx(0.6, rel=1e-9)  # rz saturates


def _rotating_then_preempted():
    """A rotation about x preempted at full speed by a target about y: φ leaves a fixed axis."""
    g = _gen()
    R_x = exp_so3([0.6, 0.0, 0.0])
    assert g.command_pose(0.0, HOME, R_x).accepted
    for k in range(1, 121):
        g.update(k * DT)
    result = g.command_pose(0.12, HOME + np.array([0.01, 0.0, 0.005]), exp_so3([0.0, 0.5, 0.2]))
    assert result.accepted, result.reason
    return g, result


def test_twist_and_acceleration_are_the_derivatives_of_the_sampled_pose():
    _, result = _rotating_then_preempted()
    path = result.path
    assert path.segments[0].kind == GENERAL
    h = 1e-6
    naive_error = 0.0
    for t in np.linspace(0.003, path.duration - 0.003, 37):
        s, sp, sm = path.sample(t), path.sample(t + h), path.sample(t - h)
        omega_fd = _vee((sp.rotation - sm.rotation) / (2 * h) @ s.rotation.T)
        assert_allclose(s.twist[:3], (sp.position - sm.position) / (2 * h), atol=1e-8)
        assert_allclose(s.twist[3:], omega_fd, atol=1e-7)
        assert_allclose(s.acceleration, (sp.twist - sm.twist) / (2 * h), atol=2e-3)
        # The rotation-vector rate alone (Ω = φ̇) would be wrong here: the path is curved.
        qd = path._traj.at_time(t)[1]
        naive_error = max(naive_error, float(np.linalg.norm(np.array(qd[3:]) - omega_fd)))
    assert naive_error > 1e-3


def _assert_continuous(before, after, atol=1e-12):
    assert_allclose(after.position, before.position, atol=atol)
    assert_allclose(after.rotation, before.rotation, atol=atol)
    assert_allclose(after.twist, before.twist, atol=atol)
    assert_allclose(after.acceleration, before.acceleration, atol=1e3 * atol)


def test_preemption_is_continuous_in_pose_twist_and_acceleration():
    rng = np.random.default_rng(11)
    for _ in range(10):
        g = _gen()
        g.command_pose(0.0, HOME + rng.uniform(-0.03, 0.03, 3), _random_rotation(rng, 0.3))
        t_cut = float(rng.uniform(0.02, 0.25))
        before = g.state(t_cut)
        result = g.command_pose(
            t_cut, HOME + rng.uniform(-0.03, 0.03, 3), _random_rotation(rng, 0.3)
        )
        assert result.accepted, result.reason
        _assert_continuous(before, result.path.sample(0.0))
        # Ticks around the cut: increments bounded by the limits (no jump).
        prev = None
        for k in range(-5, 6):
            s = g.state(t_cut + k * DT) if k >= 0 else None
            if s is None:
                continue
            if prev is not None:
                assert np.all(np.abs(s.twist - prev.twist) <= LIMITS.acceleration * DT * 1.6)
            prev = s


def test_halt_decelerates_within_limits_to_rest_continuously():
    rng = np.random.default_rng(12)
    for _ in range(8):
        g = _gen()
        g.command_pose(0.0, HOME + rng.uniform(-0.03, 0.03, 3), _random_rotation(rng, 0.4))
        t_cut = float(rng.uniform(0.05, 0.2))
        before = g.state(t_cut)
        result = g.halt(t_cut)
        assert result.accepted, result.reason
        _assert_continuous(before, result.path.sample(0.0))
        ts, samples = _dense(result.path)
        A = _arrays(samples)[3]
        assert np.all(np.abs(A[:, :3]) <= LIMITS.acceleration[:3] * (1 + TOL))
        jerk = np.diff(A, axis=0) / np.diff(ts)[:, None]
        assert np.all(np.abs(jerk[:, :3]) <= LIMITS.jerk[:3] * (1 + 1e-6))
        end = g.update(t_cut + result.duration)
        assert not end.twist.any()
        assert [e.status for e in g.pop_events()][-1] == 'done'


def test_halt_at_rest_is_immediate_and_done():
    g = _gen()
    result = g.halt(0.5)
    assert result.accepted and result.duration == 0.0
    assert np.array_equal(g.update(0.5).position, HOME)
    assert [e.status for e in g.pop_events()] == ['accepted', 'done']


# --- segments and speed bound ------------------------------------------------------------------


def test_pure_translations_are_straight_segments_that_really_are_straight():
    rng = np.random.default_rng(13)
    g = _gen()
    t = 0.0
    for _ in range(8):
        target = HOME + rng.uniform(-0.03, 0.03, 3)
        result = g.command_pose(t, target, np.eye(3))
        assert result.accepted
        (seg,) = result.path.segments
        assert seg.kind == STRAIGHT
        assert np.array_equal(seg.p_end, target) and np.array_equal(seg.rotation, np.eye(3))
        d = seg.p_end - seg.p_start
        _, samples = _dense(result.path)
        for s in samples:
            lam = float((s.position - seg.p_start) @ d / (d @ d))
            assert np.linalg.norm(s.position - seg.p_start - lam * d) < 1e-12
            assert -1e-12 <= lam <= 1 + 1e-12
            assert np.array_equal(s.rotation, seg.rotation)  # exactly constant
            assert not s.twist[3:].any()
        t += result.duration  # the next move starts from rest


def test_rotations_and_curved_preemptions_are_general():
    g = _gen()
    assert g.command_pose(0.0, HOME, exp_so3([0, 0, 0.2])).path.segments[0].kind == GENERAL
    g = _gen()
    g.command_pose(0.0, HOME + np.array([0.02, 0, 0]), np.eye(3))
    # Preempt while moving along x with a target along y: the path curves.
    result = g.command_pose(0.1, HOME + np.array([0.0, 0.02, 0]), np.eye(3))
    assert result.path.segments[0].kind == GENERAL


def test_speed_bound_holds_on_dense_samples_and_is_tight_for_straight_moves():
    rng = np.random.default_rng(14)
    paths = []
    for _ in range(6):
        g = _gen()
        paths.append(g.command_pose(0.0, HOME + rng.uniform(-0.03, 0.03, 3), np.eye(3)).path)
        r = g.command_pose(0.0, HOME + rng.uniform(-0.03, 0.03, 3), _random_rotation(rng, 1.0))
        paths.append(r.path)
        paths.append(g.command_pose(0.1, HOME, _random_rotation(rng, 0.5)).path)  # preempted
        paths.append(g.halt(0.15).path)
    paths.append(_rotating_then_preempted()[1].path)
    for path in paths:
        _, samples = _dense(path, h=1e-4)
        _, _, W, _ = _arrays(samples)
        v_max = np.max(np.linalg.norm(W[:, :3], axis=1))
        w_max = np.max(np.linalg.norm(W[:, 3:], axis=1))
        v_bound, w_bound = path.speed_bound
        assert v_max <= v_bound and w_max <= w_bound
    for path in paths[::4]:  # straight translations from rest: the bound is attained
        _, samples = _dense(path, h=1e-4)
        _, _, W, _ = _arrays(samples)
        assert np.max(np.linalg.norm(W[:, :3], axis=1)) >= 0.999 * path.speed_bound[0]


# --- waypoints ---------------------------------------------------------------------------------


def test_waypoints_are_passed_at_their_times_with_continuous_twist():
    g = _gen()
    waypoints = []
    for k in range(1, 9):
        t = 0.25 * k
        p = HOME + 0.01 * np.array([math.sin(2 * t), math.cos(3 * t) - 1, 0.5 * math.sin(t)])
        R = exp_so3([0.05 * math.sin(2 * t), 0.04 * math.cos(t) - 0.04, 0.06 * math.sin(t)])
        waypoints.append(Waypoint(t, p, matrix_to_quaternion(R)))
    result = g.command_waypoints(0.0, waypoints)
    assert result.accepted, result.reason
    path = result.path
    assert result.duration == pytest.approx(2.0)
    for w in waypoints:
        s = path.sample(w.time_from_start)
        assert_allclose(s.position, w.position, atol=1e-12)
        assert rotation_angle_between(s.rotation, exp_so3(log_so3(_rot(w)))) < 1e-12
        left, right = path.sample(w.time_from_start - 1e-9), path.sample(w.time_from_start + 1e-9)
        assert_allclose(left.twist, right.twist, atol=1e-6)
        assert_allclose(left.acceleration, right.acceleration, atol=1e-4)
    ts, samples = _dense(path)
    _, _, W, A = _arrays(samples)
    _check_limits(ts, W, A, rotation_too=False)
    assert np.all(np.linalg.norm(W[:, 3:], axis=1) <= path.speed_bound[1])
    assert np.all(np.linalg.norm(W[:, :3], axis=1) <= path.speed_bound[0])
    end = g.update(2.0)
    assert not end.twist.any() and np.array_equal(end.position, waypoints[-1].position)


def _rot(w):
    from hexapod_control.trajectory_generator import rotation_from

    return rotation_from(w.orientation)


def test_waypoint_velocity_estimates_are_exact_for_a_parabola_and_given_twists_are_used():
    # p(t) = p0 + c t² on a non-uniform grid: the three-point estimates are exact.
    # The current reference (at t = 0, HOME) is the parabola's first point.
    c = np.array([0.004, -0.002, 0.001])
    times = [0.3, 0.5, 0.9]
    g = _gen()
    wps = [Waypoint(t, HOME + c * t * t, np.eye(3)) for t in times]
    wps.append(Waypoint(1.6, HOME, np.eye(3)))  # last: back home at rest
    result = g.command_waypoints(0.0, wps)
    assert result.accepted, result.reason
    for t in times[:2]:  # interior knots with both neighbours on the parabola
        assert_allclose(result.path.sample(t).twist[:3], 2 * c * t, atol=1e-12)
        assert_allclose(result.path.sample(t).acceleration[:3], 2 * c, atol=1e-10)
    # Given twist and acceleration, rotational ones included, are matched exactly.
    twist = np.array([0.01, 0.0, -0.005, 0.1, -0.2, 0.05])
    acc = np.array([0.0, 0.05, 0.0, 0.3, 0.0, -0.4])
    g = _gen()
    R1 = exp_so3([0.05, -0.08, 0.1])
    result = g.command_waypoints(
        0.0, [(0.4, HOME + np.array([0.005, 0, 0]), R1, twist, acc), (1.0, HOME, np.eye(3))]
    )
    assert result.accepted, result.reason
    s = result.path.sample(0.4)
    assert_allclose(s.twist, twist, atol=1e-12)
    assert_allclose(s.acceleration, acc, atol=1e-10)


def test_collinear_waypoints_at_constant_orientation_are_straight():
    g = _gen()
    d = np.array([0.01, -0.005, 0.002])
    result = g.command_waypoints(
        0.0, [(0.5, HOME + 0.3 * d, np.eye(3)), (1.2, HOME + d, np.eye(3))]
    )
    assert result.accepted, result.reason
    assert [s.kind for s in result.path.segments] == [STRAIGHT, STRAIGHT]
    _assert_straight_segments_hold(result.path)
    # Back and forth on the line: after the turning waypoint the interpolant overshoots it, so
    # that interval is not a segment between its two waypoints.
    g = _gen()
    result = g.command_waypoints(
        0.0, [(0.5, HOME + 0.3 * d, np.eye(3)), (1.2, HOME + 0.1 * d, np.eye(3))]
    )
    assert result.accepted, result.reason
    assert [s.kind for s in result.path.segments] == [STRAIGHT, GENERAL]
    _assert_straight_segments_hold(result.path)


def _assert_straight_segments_hold(path):
    for seg in path.segments:
        if seg.kind != STRAIGHT:
            continue
        d = seg.p_end - seg.p_start
        for t in np.linspace(seg.t_start, seg.t_end, 200):
            s = path.sample(float(t))
            lam = float((s.position - seg.p_start) @ d / (d @ d))
            assert np.linalg.norm(s.position - seg.p_start - lam * d) < 1e-12
            assert -1e-12 <= lam <= 1 + 1e-12
            assert np.array_equal(s.rotation, seg.rotation)


def test_waypoints_preempt_a_moving_reference_continuously():
    g = _gen()
    g.command_pose(0.0, HOME + np.array([0.02, 0.01, 0.0]), exp_so3([0.0, 0.0, 0.2]))
    before = g.state(0.1)
    result = g.command_waypoints(
        0.1, [(0.6, HOME + np.array([0.0, 0.01, 0.005]), np.eye(3)), (1.2, HOME, np.eye(3))]
    )
    assert result.accepted, result.reason
    _assert_continuous(before, result.path.sample(0.0))


def test_a_waypoint_at_time_zero_must_be_the_current_pose():
    g = _gen()
    ok = g.command_waypoints(
        0.0, [(0.0, HOME, np.eye(3)), (1.0, HOME + np.array([0.005, 0, 0]), np.eye(3))]
    )
    assert ok.accepted, ok.reason
    g = _gen()
    bad = g.command_waypoints(
        0.0, [(0.0, HOME + np.array([0.001, 0, 0]), np.eye(3)), (1.0, HOME, np.eye(3))]
    )
    assert not bad.accepted and 'a jump' in bad.reason


# --- rejections --------------------------------------------------------------------------------

Q_BAD = [0.0, 0.0, 0.0, 1.0 + 2e-6]
W_OK = (0.5, HOME + np.array([0.005, 0, 0]), [0, 0, 0, 1])


REJECTIONS = [
    ('nan position', lambda g, t: g.command_pose(t, [np.nan, 0, 0.53], [0, 0, 0, 1]), 'NaN'),
    (
        'inf position',
        lambda g, t: g.command_pose(t, [0, np.inf, 0.53], [0, 0, 0, 1]),
        'NaN or Inf',
    ),
    ('short position', lambda g, t: g.command_pose(t, [0, 0.53], [0, 0, 0, 1]), 'needs 3'),
    ('non-unit quaternion', lambda g, t: g.command_pose(t, HOME, Q_BAD), 'not unit'),
    ('nan quaternion', lambda g, t: g.command_pose(t, HOME, [0, np.nan, 0, 1]), 'non-finite'),
    ('bad matrix', lambda g, t: g.command_pose(t, HOME, np.diag([1, 1, -1])), 'not a rotation'),
    ('time backwards', lambda g, t: g.command_pose(t - 0.01, HOME, [0, 0, 0, 1]), 'backwards'),
    ('nan time', lambda g, t: g.command_pose(np.nan, HOME, [0, 0, 0, 1]), 'finite'),
    ('negative time', lambda g, t: g.command_pose(-1.0, HOME, [0, 0, 0, 1]), 'finite and >= 0'),
    (
        'too long',
        lambda g, t: g.command_pose(t, HOME + np.array([50.0, 0, 0]), [0, 0, 0, 1]),
        'max_durat',
    ),
    ('no waypoints', lambda g, t: g.command_waypoints(t, []), 'empty'),
    ('not a list', lambda g, t: g.command_waypoints(t, 'abc'), 'sequence'),
    (
        'equal times',
        lambda g, t: g.command_waypoints(t, [W_OK, (0.5, HOME, [0, 0, 0, 1])]),
        'times must increase strictly',
    ),
    (
        'decreasing times',
        lambda g, t: g.command_waypoints(t, [W_OK, (0.4, HOME, [0, 0, 0, 1])]),
        'not after waypoint 0',
    ),
    (
        'negative time_from_start',
        lambda g, t: g.command_waypoints(t, [(-0.1, HOME, [0, 0, 0, 1])]),
        'finite and >= 0',
    ),
    (
        'absurd time_from_start',
        lambda g, t: g.command_waypoints(t, [(1e9, HOME, [0, 0, 0, 1])]),
        'max_duration',
    ),
    (
        'too many waypoints',
        lambda g, t: g.command_waypoints(
            t, [(0.1 * (k + 1), HOME, [0, 0, 0, 1]) for k in range(g.max_waypoints + 1)]
        ),
        'max_waypoints',
    ),
    (
        'waypoint non-unit quaternion',
        lambda g, t: g.command_waypoints(t, [W_OK, (1.0, HOME, Q_BAD)]),
        r'waypoint 1: orientation: quaternion is not unit',
    ),
    (
        'waypoint nan twist',
        lambda g, t: g.command_waypoints(
            t, [(*W_OK, [0, 0, np.nan, 0, 0, 0]), (1.0, HOME, Q_BAD)]
        ),
        r'waypoint 0: twist: contains NaN',
    ),
    (
        'moving last waypoint',
        lambda g, t: g.command_waypoints(t, [(*W_OK, [0.01, 0, 0, 0, 0, 0])]),
        'must be at rest',
    ),
    (
        'infeasible waypoint time',
        lambda g, t: g.command_waypoints(t, [(0.05, HOME + np.array([0.02, 0, 0]), [0, 0, 0, 1])]),
        r'timing infeasible: (velocity|acceleration|jerk) [xyz] .*on the way to waypoint 0',
    ),
    (
        'malformed waypoint',
        lambda g, t: g.command_waypoints(t, [(0.5, HOME)]),
        'waypoint 0: expected Waypoint',
    ),
]


@pytest.mark.parametrize(
    ('bad', 'match'), [(r[1], r[2]) for r in REJECTIONS], ids=[r[0] for r in REJECTIONS]
)
def test_bad_commands_are_rejected_and_never_change_the_motion(bad, match):
    g, twin = _gen(max_waypoints=50), _gen(max_waypoints=50)
    for gen in (g, twin):
        assert gen.command_pose(
            0.0, HOME + np.array([0.02, 0.0, 0.01]), exp_so3([0.1, 0, 0])
        ).accepted
        gen.update(0.1)
        gen.pop_events()
    result = bad(g, 0.1)
    assert isinstance(result, CommandResult)
    assert not result.accepted
    assert result.reason and re.search(match, result.reason), result.reason
    (event,) = g.pop_events()
    assert event.status == f'rejected: {result.reason}' and event.kind == 'rejected'
    for k in range(0, 400, 7):
        a, b = g.update(0.1 + k * DT), twin.update(0.1 + k * DT)
        for field in ('position', 'rotation', 'twist', 'acceleration'):
            assert np.array_equal(getattr(a, field), getattr(b, field))


def test_an_infeasible_waypoint_time_names_the_needed_stretch():
    g = _gen()
    result = g.command_waypoints(0.0, [(0.2, HOME + np.array([0.02, 0, 0]), [0, 0, 0, 1])])
    assert not result.accepted
    factor = float(result.reason.rsplit('x', 1)[1])
    assert factor > 1.5
    stretched = g.command_waypoints(
        0.0, [(0.2 * factor, HOME + np.array([0.02, 0, 0]), [0, 0, 0, 1])]
    )
    assert stretched.accepted, stretched.reason
    # ... and it is close to the smallest stretch that works.
    assert not g.command_waypoints(
        0.0, [(0.2 * factor * 0.99, HOME + np.array([0.02, 0, 0]), [0, 0, 0, 1])], dry_run=True
    ).accepted


def test_update_time_going_backwards_raises():
    g = _gen()
    g.update(1.0)
    with pytest.raises(TrajectoryInputError, match='before the last time seen'):
        g.update(0.999)
    with pytest.raises(TrajectoryInputError):
        g.update(float('nan'))


# --- validator ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Verdict:
    accepted: bool
    reason: str = ''


def test_validator_sees_the_whole_path_and_its_rejection_keeps_the_motion():
    seen = []

    def guard(path):
        seen.append(path)
        end = path.sample(path.duration)
        if end.position[2] > 0.56:
            return Verdict(False, 'workspace: z 0.570 m > 0.565 m at t = 0.35 s')
        return Verdict(True)

    g = _gen(guard)
    ok = g.command_pose(0.0, HOME + np.array([0.0, 0.0, 0.02]), np.eye(3))
    assert ok.accepted and ok.verdict.accepted and seen[-1] is ok.path
    before = [g.state(0.05 + k * 0.01) for k in range(30)]
    g.update(0.05)
    g.pop_events()
    bad = g.command_pose(0.05, HOME + np.array([0.0, 0.0, 0.037]), np.eye(3))
    assert not bad.accepted
    assert bad.reason == 'validator: workspace: z 0.570 m > 0.565 m at t = 0.35 s'
    assert bad.path is seen[-1] and not bad.verdict.accepted
    assert [e.status for e in g.pop_events()] == [f'rejected: {bad.reason}']
    after = [g.state(0.05 + k * 0.01) for k in range(30)]
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a.position, b.position)
    # A halt is never vetoed.
    assert g.halt(0.06).accepted
    assert len(seen) == 2


def test_a_crashing_validator_rejects_instead_of_raising():
    def broken(path):
        raise RuntimeError('guard model not loaded')

    g = _gen(broken)
    result = g.command_pose(0.0, HOME + np.array([0.01, 0, 0]), np.eye(3))
    assert not result.accepted and 'RuntimeError: guard model not loaded' in result.reason


def test_dry_run_plans_and_validates_without_moving():
    g = _gen()
    result = g.command_pose(0.0, HOME + np.array([0.01, 0, 0]), np.eye(3), dry_run=True)
    assert result.accepted and result.duration > 0
    assert g.pop_events() == []
    assert np.array_equal(g.update(0.5).position, HOME)


# --- events and determinism --------------------------------------------------------------------


def test_events_accepted_then_done_at_the_first_tick_at_the_end():
    g = _gen()
    r1 = g.command_pose(0.0, HOME + np.array([0.01, 0, 0]), np.eye(3))
    events = []
    for k in range(51):
        g.update(k * DT)
    r2 = g.command_pose(
        0.05, HOME + np.array([0.0, 0.01, 0]), np.eye(3)
    )  # preempts r1: no 'done' for it
    t_end = 0.05 + r2.duration
    k = 50
    while k * DT <= t_end + 2 * DT:
        g.update(k * DT)
        events += g.pop_events()
        k += 1
    assert [(e.command_id, e.status) for e in events] == [
        (r1.command_id, 'accepted'),
        (r2.command_id, 'accepted'),
        (r2.command_id, 'done'),
    ]
    assert 'preempts command 1' in events[1].reason
    assert events[2].time == pytest.approx(t_end, abs=1e-9)


def _scripted_run(seed):
    rng = np.random.default_rng(seed)
    g = _gen()
    out = []
    for k in range(1500):
        t = k * DT
        if k in (0, 300, 650):
            g.command_pose(t, HOME + rng.uniform(-0.02, 0.02, 3), _random_rotation(rng, 0.3))
        if k == 500:
            g.halt(t)
        if k == 1100:
            here = g.state(t)
            offsets = rng.uniform(-0.003, 0.003, (3, 3))
            g.command_waypoints(
                t, [(0.3 * (j + 1), here.position + offsets[j], here.rotation) for j in range(3)]
            )
        s = g.update(t)
        out.append(np.concatenate([s.position, s.rotation.ravel(), s.twist, s.acceleration]))
    return np.array(out), [str(e) for e in g.pop_events()]


def test_identical_command_sequences_give_bit_identical_references():
    a, events_a = _scripted_run(5)
    b, events_b = _scripted_run(5)
    assert np.array_equal(a, b)
    assert events_a == events_b
    assert events_a.count('accepted') == 5


def test_random_garbage_is_rejected_without_exceptions_or_warnings():
    rng = np.random.default_rng(21)
    junk = [
        None,
        'abc',
        [1.0, 2.0],
        [[1.0, 2.0, 3.0]],
        {'a': 1},
        np.zeros((3, 3)),
        [1e308, -1e308, 1e308],
        [np.nan] * 4,
        object(),
    ]
    times = [None, 'x', -1.0, np.inf, np.nan, 1e-300, 1e12]
    g = _gen()
    t = 0.0
    accepted = 0
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        for k in range(300):
            p = junk[k % len(junk)] if rng.random() < 0.5 else HOME + rng.normal(0, 0.01, 3)
            q = junk[(k // 3) % len(junk)] if rng.random() < 0.5 else [0.0, 0.0, 0.0, 1.0]
            tau = times[k % len(times)] if rng.random() < 0.5 else float(rng.uniform(0.0, 2.0))
            valid = isinstance(p, np.ndarray) and p.shape == (3,) and isinstance(q, list)
            for result in (
                g.command_pose(t, p, q),
                g.command_waypoints(t, [(tau, p, q)]),
                g.command_waypoints(t, [{'time_from_start': tau, 'position': p, 'extra': 1}]),
                g.command_waypoints(t, p),
            ):
                assert isinstance(result, CommandResult)
                if result.accepted:
                    accepted += 1
                    assert valid and np.all(np.isfinite(result.path.sample(0.1).position))
            t += 0.01
            s = g.update(t)
            assert np.all(np.isfinite(s.twist)) and np.all(
                np.abs(s.twist) <= LIMITS.velocity * 1.01
            )
    assert 50 < accepted < 600  # both kinds were exercised


def test_a_verdict_without_reason_is_explained_by_its_describe():
    class Report:  # the shape of the guard's ValidationResult
        accepted = False

        def describe(self):
            return 'rejected: layer leg_stroke (leg_3 max) at t=0.2 s by 1.2 mm'

    g = _gen(lambda path: Report())
    result = g.command_pose(0.0, HOME + np.array([0.01, 0, 0]), np.eye(3))
    assert (
        result.reason == 'validator: rejected: layer leg_stroke (leg_3 max) at t=0.2 s by 1.2 mm'
    )


def test_restart_at_a_pose_ends_the_motion_there_at_rest():
    """After a hold the reference restarts where the platform is (``restart_at``): the active
    motion is reported interrupted, the reference is at rest at that pose, and a command then
    plans from there."""
    gen = _gen()
    assert gen.command_pose(0.0, HOME + np.array([0.01, 0.0, 0.0]), np.eye(3)).accepted
    gen.pop_events()
    gen.update(0.05)
    here = HOME + np.array([0.002, 0.0, 0.0])
    assert gen.restart_at(0.06, here, [0.0, 0.0, 0.0, 1.0], 'held') == 1
    (event,) = gen.pop_events()
    assert (event.kind, event.command_id, event.reason) == ('interrupted', 1, 'held')
    s = gen.update(0.07)
    assert_allclose(s.position, here, rtol=0, atol=0)
    assert not s.twist.any() and not gen.is_moving()
    r = gen.command_pose(0.07, HOME, np.eye(3))
    assert r.accepted and r.path.sample(0.0).position.tolist() == here.tolist()
    with pytest.raises(ValueError, match='before the last time'):
        gen.restart_at(0.01, here, np.eye(3))
    assert gen.restart_at(0.08, here, np.eye(3)) == 2  # the new move, interrupted at once


def test_check_pose_names_what_is_malformed_without_planning():
    assert TrajectoryGenerator.check_pose(HOME, [0, 0, 0, 1]) == ''
    assert 'NaN' in TrajectoryGenerator.check_pose([math.nan, 0, 0.5], [0, 0, 0, 1])
    assert 'quaternion' in TrajectoryGenerator.check_pose(HOME, [0, 0, 0, 2])


@pytest.mark.parametrize(
    ('command', 'reason'),
    [
        (('pose', [1e300, 0.0, 0.5]), r'^position: \[1e\+300, 0.0, 0.5\] m is 1e\+300 m from the'),
        (('pose', [0.0, 0.0, -2.0]), r'^position: .* beyond the reach of the legs \(0\.\d+ m\)'),
        (('waypoint', [0.0, 1e300, 0.5]), r'^waypoint 0: position: .* beyond the reach'),
    ],
    ids=['pose-1e300', 'pose-2m-below', 'waypoint-1e300'],
)
def test_a_position_no_leg_reaches_is_rejected_by_name_before_planning(command, reason):
    """Issue 11 row 12: a 1e300 position used to fail inside Ruckig ("[ruckig] error in step 1,
    dof: 0") with an overflow warning; now the field, the distance and the reach are named."""
    g = PRESET.geometry
    gen = TrajectoryGenerator(LIMITS, 1e-3, HOME, np.eye(3), reach=g.reach)
    kind, p = command
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no overflow warning on the way
        if kind == 'pose':
            r = gen.command_pose(0.0, p, [0, 0, 0, 1])
        else:
            r = gen.command_waypoints(0.0, [Waypoint(1.0, p, [0, 0, 0, 1])])
    assert not r.accepted and re.search(reason, r.reason), r.reason
    assert 'ruckig' not in r.reason and 'planner' not in r.reason


def test_reach_is_a_true_bound_of_every_reachable_pose():
    g = PRESET.geometry
    A, B = g.base_points, g.platform_points
    rng = np.random.default_rng(5)
    for _ in range(200):  # the platform at a leg's full length in a random direction
        R = exp_so3(rng.normal(size=3))
        i = rng.integers(6)
        u = rng.normal(size=3)
        p = A[i] + g.leg_length_max[i] * u / np.linalg.norm(u) - R @ B[i]
        assert np.linalg.norm(p) <= g.reach


@pytest.mark.parametrize(
    ('field', 'value', 'reason'),
    [
        ('twist', [1e300, 0, 0, 0, 0, 0], r'^waypoint 0: twist x is 1e\+300 m/s, beyond '),
        ('twist', [0, 0, 0, 0, 0, -9.0], r'^waypoint 0: twist rz is -9 rad/s, beyond velocity_m'),
        ('acceleration', [0, 0, 1e300, 0, 0, 0], r'^waypoint 0: acceleration z is 1e\+300 m/s'),
    ],
)
def test_a_waypoint_rate_beyond_its_limit_is_rejected_by_name(field, value, reason):
    gen = TrajectoryGenerator(LIMITS, 1e-3, HOME, np.eye(3))
    mid = Waypoint(0.5, HOME + np.array([0.001, 0, 0]), [0, 0, 0, 1], **{field: value})
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        r = gen.command_waypoints(0.0, [mid, Waypoint(1.0, HOME, [0, 0, 0, 1])])
    assert not r.accepted and re.search(reason, r.reason), r.reason
