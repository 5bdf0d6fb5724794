"""Runtime guard: pass safe references, brake to a controlled stop, latch, reset when cleared."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import Evaluator, GuardConfig, GuardConfigError, RuntimeGuard
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.runtime import BrakeProfile
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian, leg_accelerations
from hexapod_kinematics.path import PathSample
from hexapod_kinematics.rotations import exp_so3, rotation_angle_between

DT = 1e-3


@pytest.fixture(scope='module')
def left():
    return load_preset('inria_left_hand')


@pytest.fixture(scope='module')
def config(left):
    return GuardConfig.from_preset(left)


def _rest(p, R=None):
    R = np.eye(3) if R is None else np.asarray(R, float)
    return PathSample(np.asarray(p, float), R, np.zeros(6), np.zeros(6))


def _constant_twist(p0, R0, W, t):
    return PathSample(p0 + W[:3] * t, exp_so3(W[3:] * t) @ R0, np.asarray(W, float), np.zeros(6))


def _run(guard, refs, t0=DT, measured=None):
    outs, states = [], []
    for k, ref in enumerate(refs):
        t = t0 + k * DT
        out, st = guard.update(t, ref, None if measured is None else measured(t))
        outs.append(out)
        states.append(st)
    return outs, states


def _check_outputs(config, outs, a_tol=1.0):
    """Every output inside every layer; pose and twist continuous; leg rates and accelerations
    within the limits (by the formula and by finite differences of the leg lengths)."""
    ev = Evaluator(config)
    g = config.geometry
    prev = None
    lengths = []
    for out in outs:
        assert out is not None
        rep = ev.check(out.position, out.rotation, out.twist, out.acceleration)
        assert rep.ok, rep.describe()
        acc = leg_accelerations(g, out.position, out.rotation, out.twist, out.acceleration)
        assert np.all(np.abs(acc) <= config.leg_acceleration_max * a_tol)
        rates = inverse_jacobian(g, out.position, out.rotation) @ out.twist
        assert np.all(np.abs(rates) <= config.leg_velocity_max + 1e-12)
        if prev is not None:
            v = max(np.linalg.norm(out.twist[:3]), np.linalg.norm(prev.twist[:3]))
            w = max(np.linalg.norm(out.twist[3:]), np.linalg.norm(prev.twist[3:]))
            assert np.linalg.norm(out.position - prev.position) <= v * DT * (1 + 1e-9) + 1e-15
            assert rotation_angle_between(out.rotation, prev.rotation) <= w * DT * 1.001 + 1e-9
            dW = np.abs(out.twist - prev.twist)
            assert np.all(
                dW
                <= np.abs(prev.twist) * 0.5
                + np.abs(out.acceleration) * DT * 1.01
                + np.abs(prev.acceleration) * DT * 1.01
                + 1e-12
            )
        lengths.append(leg_lengths(g, out.position, out.rotation))
        prev = out
    L = np.array(lengths)
    if L.shape[0] > 2:
        fd = np.diff(L, 2, axis=0) / DT**2
        assert np.all(np.abs(fd) <= config.leg_acceleration_max * 1.05 + 1e-9)


def test_brakes_before_the_limit_latches_and_resets_only_when_cleared(config):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])  # 0.1 m/s toward z_max = 0.565 m
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(600)]
    outs, states = _run(guard, refs)
    modes = [s.mode for s in states]
    first = modes.index('braking')
    assert all(m == 'passing' for m in modes[:first])
    fault = states[first].fault
    assert fault.source == 'stop_band' and fault.layer == 'workspace' and fault.margin > 0
    # Passed references are the references themselves.
    assert all(outs[k] is refs[k] for k in range(first))
    _check_outputs(config, outs)
    z = np.array([o.position[2] for o in outs])
    assert z.max() < config.workspace_params[4]  # stopped before z_max
    assert np.all(np.diff(z) >= -1e-15)  # along the current direction, no reversal
    assert modes[-1] == 'stopped' and states[-1].latched
    np.testing.assert_array_equal(outs[-1].twist, np.zeros(6))
    brake = states[-1].brake
    np.testing.assert_allclose(brake.p0, refs[first - 1].position)
    decel = np.linalg.norm(brake.deceleration[:3])
    assert decel <= 0.9 * config.leg_acceleration_max.max() + 1e-9
    assert all(s.output_ok for s in states)
    # Reset: refused while braking (checked with an explicit time inside the brake), while the
    # reference stream is still unsafe, when the reference is away from the hold pose or moving.
    ok, why = guard.reset(brake.t0 + 0.5 * brake.duration)
    assert not ok and 'still braking' in why
    t = (len(refs) + 1) * DT
    ok, why = guard.reset(t)
    assert not ok and 'condition not cleared' in why
    hold = brake.end()
    guard.update(t, _rest(hold.position - np.array([0.0, 0.0, 0.005])))
    ok, why = guard.reset(t)
    assert not ok and 'from the hold pose' in why
    moving = PathSample(
        hold.position, hold.rotation, np.array([0, 0, -0.01, 0, 0, 0.0]), np.zeros(6)
    )
    guard.update(t + DT, moving)
    ok, why = guard.reset(t + DT)
    assert not ok and 'moving' in why
    out, st = guard.update(t + 2 * DT, _rest(hold.position, hold.rotation))
    assert st.mode == 'stopped' and out.position is not None  # still holding until reset
    ok, why = guard.reset(t + 2 * DT)
    assert ok, why
    # Back to passing, continuously from the hold pose: move down.
    down = np.array([0.0, 0.0, -0.05, 0, 0, 0])
    refs2 = [_constant_twist(hold.position, hold.rotation, down, k * DT) for k in range(1, 50)]
    outs2, states2 = _run(guard, refs2, t0=t + 3 * DT)
    assert all(s.mode == 'passing' and not s.latched for s in states2)
    assert all(o is r for o, r in zip(outs2, refs2, strict=True))


def test_braking_while_rotating_toward_the_tilt_limit(config):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.0, 0.0, 0.0, 0.8, 0.0, 0.0])  # tilt about x at 0.8 rad/s, limit 30°
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(900)]
    outs, states = _run(guard, refs)
    assert states[-1].mode == 'stopped'
    assert states[-1].fault.layer in ('workspace', 'leg_stroke')
    _check_outputs(config, outs)
    tilt = [math.acos(min(1.0, o.rotation[2, 2])) for o in outs]
    assert max(tilt) < config.tilt_max


def test_a_reference_already_outside_brakes_from_the_last_safe_one(config):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(100)]
    refs[50] = _rest(h + np.array([0.0, 0.0, 0.1]))  # an outlier far outside
    outs, states = _run(guard, refs)
    assert states[50].fault.source == 'reference' and states[50].fault.layer == 'workspace'
    _check_outputs(config, outs)
    np.testing.assert_allclose(states[50].brake.p0, refs[49].position)


def test_measured_pose_in_its_stop_band_stops_the_platform(left):
    config = GuardConfig.from_preset(left, measured_stop_band={'position': 0.002})
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.0, 0.0, 0.01, 0, 0, 0])
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(400)]

    def measured(t):  # a tracking error that overshoots in z by 30 mm after 0.2 s
        return (h + np.array([0.0, 0.0, 0.01 * t + (0.03 if t > 0.2 else 0.0)]), [0, 0, 0, 1])

    outs, states = _run(guard, refs, measured=measured)
    k = next(i for i, s in enumerate(states) if s.latched)
    assert states[k].fault.source == 'measured' and states[k].fault.layer == 'workspace'
    assert states[k].measured_report is not None and not states[k].measured_report.ok
    _check_outputs(config, outs)
    t = 0.5
    guard.update(t, _rest(states[-1].brake.end().position), measured(t))
    ok, why = guard.reset(t)
    assert not ok and 'measured pose' in why
    hold = states[-1].brake.end()
    guard.update(t + DT, _rest(hold.position), (hold.position, hold.rotation))
    ok, why = guard.reset(t + DT)
    assert ok, why


def test_an_estimate_refused_by_the_observer_stops_and_reset_waits_for_a_certified_one(config):
    """observer/status 'uncertified' (the estimate withheld): the guard brakes to a stop within
    limits, the fault names the observer, and reset is refused until the observer certifies
    again."""
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.01, 0.0, 0.0, 0, 0, 0])
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(300)]
    why = 'estimate not certified: uniqueness radius 0.0012 mm; needed 0.1800 mm'
    outs, states = [], []
    for k, ref in enumerate(refs):
        out, st = guard.update((k + 1) * DT, ref, None, why if k >= 50 else None)
        outs.append(out)
        states.append(st)
    assert not states[49].latched and states[50].latched
    fault = states[50].fault
    assert fault.source == 'observer' and fault.label == 'pose_estimate' and why in fault.message
    assert states[-1].mode == 'stopped'
    _check_outputs(config, outs)
    hold = states[-1].brake.end()
    t = 0.4
    guard.update(t, _rest(hold.position), None, why)
    ok, reason = guard.reset(t)
    assert not ok and 'observer refuses its estimate' in reason and why in reason
    guard.update(t + DT, _rest(hold.position), (hold.position, hold.rotation), None)
    ok, reason = guard.reset(t + DT)
    assert ok, reason


@pytest.mark.parametrize(
    ('bad', 'source'),
    [
        (
            lambda h: PathSample(
                h + np.array([0, 0, np.nan]), np.eye(3), np.zeros(6), np.zeros(6)
            ),
            'input',
        ),
        (lambda h: PathSample(h, np.eye(3) * 1.01, np.zeros(6), np.zeros(6)), 'input'),
        (lambda h: PathSample(h[:2], np.eye(3), np.zeros(6), np.zeros(6)), 'input'),
        (lambda h: _rest(h + np.array([0.01, 0.0, 0.0])), 'continuity'),  # a 10 mm jump in 1 ms
    ],
    ids=['nan', 'not-a-rotation', 'wrong-shape', 'jump'],
)
def test_malformed_or_jumping_reference_brakes_and_latches(config, bad, source):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.01, 0.0, 0.0, 0, 0, 0])
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(20)]
    refs[10] = bad(refs[9].position)
    outs, states = _run(guard, refs)
    assert states[10].latched and states[10].fault.source == source
    _check_outputs(config, outs)


def test_time_running_backwards_is_an_input_fault(config):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    guard.update(0.01, _rest(h))
    out, st = guard.update(0.005, _rest(h))
    assert st.latched and st.fault.source == 'input' and 'backwards' in st.fault.message
    assert out is not None and np.allclose(out.position, h)


def test_without_a_safe_pose_the_guard_sends_nothing(config):
    guard = RuntimeGuard(config)
    out, st = guard.update(0.0, _rest([0.0, 0.0, 0.7]))
    assert out is None and st.latched and st.mode == 'stopped'
    out, st = guard.update(0.001, None)
    assert out is None
    h = config.geometry.home_position
    guard.update(0.002, _rest(h))
    ok, why = guard.reset(0.002)
    assert ok, why
    out, st = guard.update(0.003, _rest(h))
    assert out is not None and st.mode == 'passing'


def test_no_reference_while_passing_returns_nothing_new(config):
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    out, st = guard.update(0.001, None)
    assert out is None and st.mode == 'passing' and not st.latched


def test_runtime_guard_needs_an_acceleration_limit(left):
    lim = dict(left.limits)
    cfg = GuardConfig.build(left.geometry, leg_velocity_max=lim['leg_velocity_max'])
    with pytest.raises(GuardConfigError, match='leg_acceleration_max'):
        RuntimeGuard(cfg)
    with pytest.raises(GuardConfigError, match='initial pose is not safe'):
        RuntimeGuard(GuardConfig.from_preset(left), initial=_rest([0.0, 0.0, 0.7]))


def test_brake_profile_is_continuous_and_analytic():
    W0 = np.array([0.1, -0.05, 0.02, 0.3, 0.1, -0.2])
    b = BrakeProfile(1.0, np.zeros(3), np.eye(3), W0, 0.05)
    s0 = b.sample(1.0)
    np.testing.assert_allclose(s0.twist, W0)
    np.testing.assert_allclose(s0.acceleration, -W0 / 0.05)
    end = b.end()
    np.testing.assert_allclose(end.twist, 0.0, atol=1e-15)
    np.testing.assert_allclose(end.position, W0[:3] * 0.025)
    np.testing.assert_allclose(end.rotation, exp_so3(W0[3:] * 0.025))
    # Position is the integral of the twist (midpoint rule over a fine grid).
    ts = np.linspace(1.0, 1.05, 2001)
    v = np.array([b.sample(t).twist[:3] for t in ts])
    integral = np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(ts)[:, None], axis=0)
    np.testing.assert_allclose(integral, end.position, rtol=1e-6)


def test_random_streams_never_output_an_unsafe_reference(config):
    """Random smooth reference streams, many of them leaving the limits: every output of the guard
    satisfies every layer and is continuous, and references far inside are passed untouched."""
    rng = np.random.default_rng(5)
    h = config.geometry.home_position
    stopped = 0
    ev = Evaluator(config)
    for _ in range(12):
        guard = RuntimeGuard(config, initial=_rest(h))
        V = rng.normal(size=3) * 0.05
        Om = rng.normal(size=3) * 0.4
        n = 500
        refs = []
        for k in range(1, n + 1):
            t = k * DT
            ramp = min(1.0, t / 0.1)  # start from rest
            s = 0.5 * t * t / 0.1 if t < 0.1 else t - 0.05
            W = np.r_[V, Om] * ramp
            acc = np.r_[V, Om] / 0.1 if t < 0.1 else np.zeros(6)
            refs.append(PathSample(h + V * s, exp_so3(Om * s), W, acc))
        outs, states = _run(guard, refs)
        _check_outputs(config, outs)
        for ref, out, st in zip(refs, outs, states, strict=True):
            if not st.latched:
                assert out is ref
                assert ev.check(ref.position, ref.rotation, ref.twist, ref.acceleration).ok
        stopped += int(states[-1].latched)
    assert 3 <= stopped <= 11  # the sample has both outcomes
    assert kn.K == 62


def _guard_state(guard):
    last = guard._last
    return (
        guard.mode,
        guard.fault,
        guard._t_prev,
        guard._last_t,
        guard._last_brake_time,
        guard._measured_ok,
        None if last is None else tuple(np.concatenate([last.position, last.rotation.ravel()])),
    )


def test_the_fast_path_decides_and_leaves_the_state_exactly_as_update(config, left):
    """``try_pass`` then (when it declines) ``update`` against ``update`` alone, on random
    streams that pass, leave the limits, jump, run time backwards and carry measured poses in
    and out of their stop band: the same outputs and the same guard state at every step."""
    rng = np.random.default_rng(11)
    h = config.geometry.home_position
    fast_taken = declined = 0
    for trial in range(8):
        slow, fast = (RuntimeGuard(config, initial=_rest(h)) for _ in range(2))
        V = rng.normal(size=3) * 0.04
        Om = rng.normal(size=3) * 0.3
        t = 0.0
        for k in range(1, 400):
            t += DT if rng.random() > 0.01 else -DT  # now and then time runs backwards
            s = k * DT
            p = h + V * s
            if rng.random() < 0.005:
                p = p + 0.01  # a jump
            ref = PathSample(p, exp_so3(Om * s), np.r_[V, Om], np.zeros(6))
            measured = None
            if k % 3:
                mp = p + (0.02 if (trial == 5 and k > 200) else 0.0)  # far off: stop band
                measured = (mp, ref.rotation.copy())
            out_slow, _ = slow.update(t, ref, measured)
            args = (ref.position, ref.rotation, ref.twist, ref.acceleration, measured)
            if fast.try_pass(t, *args):
                fast_taken += 1
                assert out_slow is ref  # update passed the very same reference
            else:
                declined += 1
                out_fast, _ = fast.update(t, ref, measured)
                assert (out_fast is ref) == (out_slow is ref)
            assert _guard_state(fast) == _guard_state(slow)
    assert fast_taken > 1000 and declined > 100


def test_a_reference_restarting_at_rest_at_the_measured_pose_is_no_jump(config, left):
    """After a controller hold the reference restarts where the platform is: that jump passes
    (at rest, at the measured pose, within the resume tolerances); the same jump elsewhere, or
    while moving, is a continuity fault."""
    home = left.geometry.home_position
    far = home + np.array([0.008, 0.0, 0.0])  # where the held platform is, 8 mm away
    for measured, ref, passes in (
        ((far, np.eye(3)), _rest(far), True),
        ((far, np.eye(3)), _rest(far + np.array([0.0, 0.0, 5e-4])), False),  # 0.5 mm off
        ((home + np.array([0.0, 0.004, 0.0]), np.eye(3)), _rest(far), False),  # not there
        ((far, np.eye(3)), PathSample(far, np.eye(3), np.full(6, 0.01), np.zeros(6)), False),
        (None, _rest(far), False),
    ):
        guard = RuntimeGuard(config, initial=_rest(home))
        out, state = guard.update(DT, _rest(home), measured)
        assert state.mode == 'passing'
        out, state = guard.update(2 * DT, ref, measured)
        assert (state.fault is None) == passes, (measured, ref, state.fault)
        if passes:
            np.testing.assert_array_equal(out.position, far)


def test_reset_restarts_at_the_measured_pose_when_the_platform_did_not_follow_the_brake(config):
    """A stop while the controller held the legs: the platform stayed 3 mm behind the braking
    reference. A reference at rest at neither pose is refused; one at rest where the observer
    measures the platform resets, and passing goes on from it without a jump fault."""
    h = config.geometry.home_position
    guard = RuntimeGuard(config, initial=_rest(h))
    W = np.array([0.02, 0.0, 0.0, 0, 0, 0])
    refs = [_constant_twist(h, np.eye(3), W, (k + 1) * DT) for k in range(400)]
    why = 'estimate not certified: uniqueness radius 0.0012 mm'
    for k, ref in enumerate(refs):
        _, st = guard.update((k + 1) * DT, ref, None, why if k == 200 else None)
    assert st.mode == 'stopped'
    hold = st.brake.end()
    platform = hold.position - np.array([0.003, 0.0, 0.0])  # where the legs were held
    measured = (platform, np.eye(3))
    t = 0.5
    guard.update(t, _rest(platform + np.array([0.001, 0.0, 0.0])), measured, None)
    ok, reason = guard.reset(t)
    assert not ok and 'not at rest at the measured pose' in reason, reason
    guard.update(t + DT, _rest(platform), measured, None)
    ok, reason = guard.reset(t + DT)
    assert ok and 'measured pose' in reason, reason
    outs, states = _run(
        guard,
        [_constant_twist(platform, np.eye(3), W / 4, (k + 1) * DT) for k in range(50)],
        t0=t + 2 * DT,
        measured=lambda _t: measured,
    )
    assert all(s.mode == 'passing' and not s.latched for s in states)
    np.testing.assert_allclose(outs[0].position, platform + W[:3] / 4 * DT)
