"""The controller's loop policy without DDS: which tick is answered with which inputs (lockstep
join, realtime newest-first), the watchdog's hold and its reset, run-time modes, and the
re-answer memory the loop's nodes share."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hexapod_control.servo_loop import (
    ESTIMATE_WITHHELD,
    MeasurementSilence,
    ServoLoop,
    TickJoin,
    Watchdog,
)
from hexapod_kinematics.tick_answers import TickAnswers

P = 1_000_000  # 1 kHz, ns
EYE = np.eye(3)


class FakeLaw:
    """Records what the loop asks of the control law; tau encodes the call."""

    def __init__(self):
        self.calls = []
        self.held = None
        self.intervals = []

    def schedule(self, interval_s):
        self.intervals.append(interval_s)

    def computed_torque(self, p, R, twist, p_d, R_d, twist_d, accel_d):
        self.calls.append(('ct', p[0], p_d[0], accel_d[0]))
        return np.full(6, p[0])

    def pd(self, p, R, twist, p_d, R_d, twist_d):
        self.calls.append(('pd', p[0], p_d[0]))
        return np.full(6, -p[0])

    def hold(self, lengths, rates):
        self.calls.append(('hold', lengths[0]))
        return np.full(6, 99.0)

    def engage_hold(self, lengths, p=None, R=None):
        self.held = lengths[0]

    def release_hold(self):
        self.held = None

    def reset_integral(self):
        self.calls.append(('reset_integral',))


def _loop(wait=True, mode='computed_torque', est=10 * P, ref=50 * P):
    return ServoLoop(FakeLaw(), P, wait, est, ref, mode)


def _ref(k):
    """The reference of tick k: position x = k mm, acceleration x = k."""
    return (np.array([k * 1e-3, 0, 0]), EYE, np.zeros(6), np.full(6, float(k)))


def _estimate(loop, k):
    loop.pose(k * P, np.array([k * 1e-3 + 1e-6, 0, 0]), EYE)
    return loop.twist(k * P, np.zeros(6))


def test_lockstep_answers_tick_k_only_with_the_references_of_k_and_k_plus_1_in_any_order():
    answers = set()
    for order in itertools.permutations(['estimate', 'ref_k', 'ref_k1']):
        loop = _loop(wait=True)
        out = None
        for item in order:
            if item == 'estimate':
                out = _estimate(loop, 5) or out
            else:
                k = 5 if item == 'ref_k' else 6
                out = loop.reference(k * P, _ref(k)) or out
        assert out is not None and out.stamp == 5 * P and not out.hold
        (call,) = loop.law.calls
        answers.add(call)
    # the same inputs whatever the arrival order; feed-forward = mean of the two accelerations
    assert answers == {('ct', 5e-3 + 1e-6, 5e-3, 5.5)}


def test_realtime_answers_the_newest_estimate_with_the_newest_reference_not_after_it():
    loop = _loop(wait=False)
    loop.reference(3 * P, _ref(3))
    loop.pose(4 * P, np.array([4e-3, 0, 0]), EYE)  # an estimate the loop fell behind on
    out = _estimate(loop, 5)
    assert out.stamp == 5 * P
    assert loop.law.calls == [('ct', 5e-3 + 1e-6, 3e-3, 3.0)]  # no tick-6 reference: as is
    assert _estimate(loop, 4) is None  # older than the answered one: never answered


def test_the_gains_follow_the_answer_interval_up_at_once_and_back_down_slowly():
    """Answers every tick: the law is scheduled on the tick; a tick answered 4 later: on 4
    ticks at once; then back down by INTERVAL_RELEASE an answer, snapping to the tick."""
    from hexapod_control.servo_loop import INTERVAL_CAP, INTERVAL_RELEASE

    loop = _loop(wait=False)
    for k in (1, 2, 3):
        loop.reference(k * P, _ref(k))
        assert _estimate(loop, k).stamp == k * P
    assert loop.law.intervals == [P * 1e-9, P * 1e-9]  # the first answer has no interval
    loop.reference(7 * P, _ref(7))
    _estimate(loop, 7)
    assert loop.law.intervals[-1] == pytest.approx(4 * P * 1e-9)
    expected = 4.0 * P
    for k in range(8, 200):
        loop.reference(k * P, _ref(k))
        _estimate(loop, k)
        expected = expected + INTERVAL_RELEASE * (P - expected)
        if expected < 1.001 * P:
            expected = float(P)
        assert loop.law.intervals[-1] == pytest.approx(expected * 1e-9, rel=1e-12)
    assert loop.law.intervals[-1] == P * 1e-9  # back on the tick, exactly
    loop.reference(10_000 * P, _ref(10_000))
    _estimate(loop, 10_000)  # a stall is not a rate: capped
    assert loop.law.intervals[-1] == pytest.approx(INTERVAL_CAP * P * 1e-9)


def test_the_watchdog_holds_on_a_stale_estimate_and_reset_needs_fresh_inputs():
    loop = _loop(wait=False, est=10 * P)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        assert _estimate(loop, k) is not None
    lengths = np.full(6, 0.5)
    assert loop.measurement(3 * P, lengths, np.zeros(6)) is None  # fresh: nothing to do
    # tick 20 may come before its own estimate: judged at tick 3, the inputs are fresh
    assert loop.measurement(20 * P, lengths, np.zeros(6)) is None and loop.mode != 'hold'
    for k in (21, 22):  # old, but only 3 and 4 measurements without an estimate
        assert loop.measurement(k * P, lengths, np.zeros(6)) is None and loop.mode != 'hold'
    out = loop.measurement(23 * P, lengths, np.zeros(6))  # the 5th: the observer is silent
    assert loop.mode == 'hold' and 'estimate stale (0.020 s)' in loop.hold_reason
    assert out.hold and out.stamp == 23 * P and loop.law.held == 0.5
    ok, why = loop.reset('computed_torque')
    assert not ok and 'still stale' in why and loop.mode == 'hold'
    loop.reference(24 * P, _ref(24))
    assert _estimate(loop, 24) is None  # held: estimates do not command
    loop.measurement(24 * P, lengths, np.zeros(6))
    ok, why = loop.reset('computed_torque')
    assert ok and why == 'resumed computed_torque' and loop.law.held is None
    assert ('reset_integral',) in loop.law.calls


def test_measurements_that_stop_while_the_controller_runs_hold_and_a_stall_does_not():
    """A cut link: the controller's timer runs on time (every 25 ms) and no measurement comes;
    the hold comes once the newest is 0.1 s old. A stall of the controller's own process (a
    timer 0.3 s late) restarts the silence: what came meanwhile may still wait in its queue."""
    ms = 1_000_000
    silence = MeasurementSilence(100 * ms, 50 * ms)
    assert silence.update(0) is None  # nothing measured yet: nothing judged
    silence.measured(10 * ms)
    for t in range(35, 110, 25):  # 35, 60, 85 ms: 75 ms and less without a measurement
        assert silence.update(t * ms) is None
    reason = silence.update(110 * ms)
    assert reason == (
        'estimate stale: no measurement for 0.100 s (the plant, or the link to its host, is gone)'
    )
    silence.measured(120 * ms)
    assert silence.update(135 * ms) is None
    assert silence.update(435 * ms) is None  # 0.3 s late: this process did not run
    for t in (460, 485, 510):
        assert silence.update(t * ms) is None
    assert silence.update(535 * ms) is not None  # 0.1 s of silence since it runs again
    assert MeasurementSilence(0, 50 * ms).update(10**12) is None  # 0: off


def test_a_reset_names_what_keeps_the_loop_held_now_not_what_held_it_first():
    """The link cut of two hosts: the silence held the legs; the measurements came back later
    than the observer's recertify gap, and it withholds their estimates. controller/reset names
    the observer's refusal and the way back (observer/reset), not the silence, which is over;
    without any estimate since, it names the estimate's age now."""
    for refused in (True, False):
        loop = _loop(wait=False)
        lengths = np.full(6, 0.5)
        for k in range(3):
            loop.reference(k * P, _ref(k))
            loop.measurement(k * P, lengths, np.zeros(6))
            assert _estimate(loop, k) is not None
        loop.measurements_stopped('estimate stale: no measurement for 0.100 s')
        why = 'uniqueness radius 4.1877 mm; needed 80.6973 mm (translation)'
        for k in range(300, 320):
            loop.reference(k * P, _ref(3))
            loop.measurement(k * P, lengths, np.zeros(6))
            if refused:
                loop.estimate_refused(k * P, why)
        ok, reason = loop.reset('computed_torque')
        assert not ok and 'no measurement for' not in reason.split('(held:')[0], reason
        if refused:
            assert ESTIMATE_WITHHELD in reason and why in reason and 'observer/reset' in reason
        else:
            assert reason.startswith('inputs still stale: estimate stale (0.317 s)'), reason
        _estimate(loop, 319)
        ok, reason = loop.reset('computed_torque')
        assert ok, reason


def test_the_silence_holds_a_running_loop_once_and_the_next_measurement_gets_held_legs():
    loop = _loop(wait=False)
    lengths = np.full(6, 0.5)
    loop.measurements_stopped('estimate stale: no measurement')  # not started: nothing
    assert loop.mode == 'computed_torque'
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        assert _estimate(loop, k) is not None
    loop.measurements_stopped(None)
    assert loop.mode == 'computed_torque'
    loop.measurements_stopped('estimate stale: no measurement for 0.100 s')
    assert loop.mode == 'hold' and loop.hold_reason.startswith('estimate stale: no measurement')
    assert loop.events == ['hold: estimate stale: no measurement for 0.100 s']
    loop.measurements_stopped('estimate stale: no measurement for 0.200 s')  # held: unchanged
    assert loop.hold_reason.endswith('0.100 s') and len(loop.events) == 1
    out = loop.measurement(300 * P, lengths, np.zeros(6))  # the link is back: legs held
    assert out.hold and out.stamp == 300 * P


def test_after_a_stall_the_newest_measurement_may_come_before_its_estimate_without_a_hold():
    loop = _loop(wait=False, est=10 * P)
    lengths = np.full(6, 0.5)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        assert _estimate(loop, k) is not None
    # the host stalled 40 ms: the plant integrated on, then every node wakes up at once
    assert loop.measurement(42 * P, lengths, np.zeros(6)) is None and loop.mode != 'hold'
    loop.reference(42 * P, _ref(42))
    out = _estimate(loop, 42)
    assert out is not None and out.stamp == 42 * P and not out.hold
    assert loop.measurement(43 * P, lengths, np.zeros(6)) is None and loop.mode != 'hold'


def test_a_gap_the_plant_brakes_on_holds_and_answers_with_the_legs_held():
    """No answer for longer than the plant's command timeout (a host stall, a starved loop):
    the plant braked, the reference went on without the platform; the loop holds at the next
    measurement and answers it with the hold (no step towards the reference), and reset resumes
    from the measured pose. A shorter gap changes nothing (as above)."""
    loop = ServoLoop(FakeLaw(), P, False, 10 * P, 50 * P, brake_timeout_ns=50 * P)
    lengths = np.full(6, 0.5)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        assert not _estimate(loop, k).hold
    assert loop.measurement(52 * P, lengths, np.zeros(6)) is None  # 50 ms: not yet
    loop.reference(52 * P, _ref(52))
    assert not _estimate(loop, 52).hold and loop.mode == 'computed_torque'
    out = loop.measurement(103 * P, lengths, np.zeros(6))  # 51 ms after tick 52's answer
    assert loop.mode == 'hold' and 'no answer for 0.051 s' in loop.hold_reason
    assert 'plant brakes after 0.05 s' in loop.hold_reason
    assert out.hold and out.stamp == 103 * P and loop.law.held == 0.5
    loop.reference(103 * P, _ref(103))
    assert _estimate(loop, 103) is None  # held: the estimate does not command
    ok, why = loop.reset('computed_torque')
    assert ok and why == 'resumed computed_torque'  # the reference is at the measured pose
    off = ServoLoop(FakeLaw(), P, False, 10 * P, 50 * P)  # brake_timeout 0: off
    off.reference(0, _ref(0))
    off.measurement(0, lengths, np.zeros(6))
    _estimate(off, 0)
    off.reference(200 * P, _ref(200))
    off.measurement(200 * P, lengths, np.zeros(6))
    assert off.mode == 'computed_torque'


def test_a_following_error_beyond_the_limit_holds_computed_torque():
    """A loop that does not keep up oscillates with a growing error: past the following-error
    limit the answer is the leg hold instead, latched until reset."""
    law = FakeLaw()
    law.error = np.zeros(6)
    loop = ServoLoop(FakeLaw(), P, False, 10 * P, 50 * P, max_following_error=(2e-3, 2e-2))
    loop.law = law
    lengths = np.full(6, 0.5)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        law.error[:] = [1e-3 * k, 0, 0, 0, 0, 0]  # 0, 1, 2 mm: within the limit
        assert not _estimate(loop, k).hold and loop.mode == 'computed_torque'
    loop.reference(3 * P, _ref(3))
    loop.measurement(3 * P, lengths, np.zeros(6))
    law.error[:] = [0, 0, 0, 0, 0.03, 0]  # 30 mrad
    out = _estimate(loop, 3)
    assert out.hold and out.stamp == 3 * P and loop.mode == 'hold'
    assert 'following error 0.000 mm / 30.000 mrad beyond 2 mm / 20 mrad' in loop.hold_reason


def test_a_busy_graph_is_not_a_dead_observer():
    """Sim time ran on 30 ms while the whole graph (one thread) was busy: the controller saw
    one measurement in that time, as the observer did; no hold. A silent observer: hold."""
    loop = _loop(wait=False, est=10 * P)
    lengths = np.full(6, 0.5)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        _estimate(loop, k)
    for k in (33, 34):  # the graph ran again: old inputs, two measurements
        assert loop.measurement(k * P, lengths, np.zeros(6)) is None and loop.mode != 'hold'
    loop.reference(34 * P, _ref(34))
    assert _estimate(loop, 34) is not None
    for k in range(35, 50):  # now the observer is silent while measurements keep coming
        loop.measurement(k * P, lengths, np.zeros(6))
    assert loop.mode == 'hold' and 'estimate stale' in loop.hold_reason


@pytest.mark.parametrize('first', ['measurement', 'refusal'])
def test_a_refused_estimate_holds_that_tick_whichever_message_comes_first(first):
    """The observer withholds the estimate of tick 3 (not certified): the loop holds at once and
    answers tick 3 with the legs held at tick 3's lengths, in either arrival order (lockstep's
    determinism); it stays latched, and reset needs fresh estimates again."""
    loop = _loop(wait=True)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.reference((k + 1) * P, _ref(k + 1))
        loop.measurement(k * P, np.full(6, 0.5), np.zeros(6))
        assert _estimate(loop, k) is not None
    loop.reference(4 * P, _ref(4))
    lengths = np.full(6, 0.51)
    why = 'uniqueness radius 0.0010 mm; needed 0.2 mm'
    if first == 'measurement':
        assert loop.measurement(3 * P, lengths, np.zeros(6)) is None  # waits for the estimate
        out = loop.estimate_refused(3 * P, why)
    else:
        assert loop.estimate_refused(3 * P, why) is None  # waits for tick 3's lengths
        assert loop.measurement(2 * P, np.full(6, 0.5), np.zeros(6)) is None  # an older one
        out = loop.measurement(3 * P, lengths, np.zeros(6))
    assert out is not None and out.hold and out.stamp == 3 * P
    assert loop.mode == 'hold' and loop.law.held == 0.51
    assert loop.hold_reason == f'estimate not certified (tick {3 * P} ns): {why}'
    assert loop.estimate_refused(4 * P, why) is None  # already holding
    assert loop.measurement(4 * P, lengths, np.zeros(6)).hold
    ok, reason = loop.reset('computed_torque')
    assert not ok and 'no certified estimate since' in reason
    assert ESTIMATE_WITHHELD in reason and why in reason and 'observer/reset' in reason
    loop.reference(5 * P, _ref(5))
    assert _estimate(loop, 5) is None  # a certified estimate again (held: no command)
    ok, reason = loop.reset('computed_torque')
    assert ok, reason


def test_a_stale_reference_holds_too():
    w = Watchdog(10 * P, 50 * P)
    assert w.stale(100 * P, 95 * P, 60 * P) is None
    assert w.stale(100 * P, 95 * P, 40 * P) == 'reference stale (0.060 s)'
    assert w.stale(100 * P, 80 * P, 99 * P) == 'estimate stale (0.020 s)'


def test_modes_change_at_run_time():
    loop = _loop(wait=False)
    loop.reference(0, _ref(0))
    loop.set_mode('pd')
    _estimate(loop, 1)
    assert loop.law.calls[-1][0] == 'pd'
    loop.measurement(1 * P, np.full(6, 0.4), np.zeros(6))
    loop.set_mode('hold')
    assert loop.law.held == 0.4
    out = loop.measurement(2 * P, np.full(6, 0.4), np.zeros(6))
    assert out.hold
    with pytest.raises(ValueError, match='mode'):
        loop.set_mode('torque')
    # leaving the hold by the parameter is a reset: the reference restarts at the measured pose
    loop.reference(2 * P, (np.array([0.01, 0, 0]), EYE, np.zeros(6), np.zeros(6)))
    _estimate(loop, 2)  # the estimate 10 mm from the reference
    ok, why = loop.set_mode('computed_torque')
    assert ok and 'once the reference restarts at the measured pose' in why
    assert loop.mode == 'hold' and loop.resuming == 'computed_torque'


def test_the_join_keeps_its_buffers_bounded_and_drops_what_is_answered():
    join = TickJoin(P, wait_for_reference=False, buffer=8)
    for k in range(20):
        join.add_pose(k * P, np.zeros(3), EYE)
        join.add_reference(k * P, _ref(k))
    assert len(join.poses) == 8 and len(join.references) == 8
    join.add_twist(19 * P, np.zeros(6))
    assert join.ready(-1)[0] == 19 * P
    join.answered(19 * P)
    assert not join.poses and list(join.references) == [19 * P]


def test_tick_answers_recall_what_was_sent_for_a_tick_and_forget_the_oldest():
    answers = TickAnswers(depth=2)
    assert answers.recall(0) is None
    answers.remember(0, b'a')
    answers.remember(1, b'b')
    assert answers.recall(0) == b'a' and answers.recall(1) == b'b'
    answers.remember(2, b'c')
    assert answers.recall(0) is None and len(answers) == 2
    with pytest.raises(ValueError, match='depth'):
        TickAnswers(depth=0)


def test_joining_a_running_loop_far_from_the_reference_holds_and_near_it_tracks():
    """A controller restarted on a running loop (first answer after tick 0): the estimate 1 mm +
    1 um from the reference of tick 40 (the platform braked while the reference moved on) is a
    hold naming the distance; 1 um from it is tracked; at tick 0 the same distance is tracked
    (the graph's start is unchanged)."""
    far = _loop(wait=False)
    far.join_tolerance = (0.5e-3, 1e-2)
    lengths = np.full(6, 0.5)
    far.measurement(40 * P, lengths, np.zeros(6))
    far.reference(40 * P, _ref(41))  # x = 41 mm, the estimate at 40 mm + 1 um
    out = _estimate(far, 40)
    assert out.hold and out.stamp == 40 * P and far.mode == 'hold'
    assert 'joined a running loop 0.999 mm / 0.000 mrad' in far.hold_reason
    assert far.law.held == 0.5 and not any(c[0] == 'ct' for c in far.law.calls)
    assert far.measurement(41 * P, lengths, np.zeros(6)).hold  # and keeps holding

    near = _loop(wait=False)
    near.measurement(40 * P, lengths, np.zeros(6))
    near.reference(40 * P, _ref(40))
    out = _estimate(near, 40)
    assert not out.hold and near.mode == 'computed_torque' and near.law.calls[-1][0] == 'ct'

    start = _loop(wait=False)
    start.join_tolerance = (0.5e-3, 1e-2)
    start.measurement(0, lengths, np.zeros(6))
    start.reference(0, _ref(1))
    assert not _estimate(start, 0).hold


def _held(loop, k_hold=30):
    """A loop answering ticks 0..2, then held at tick ``k_hold`` on a stale estimate, with the
    platform's last estimate at x = 2 mm + 1 um."""
    lengths = np.full(6, 0.5)
    for k in range(3):
        loop.reference(k * P, _ref(k))
        loop.measurement(k * P, lengths, np.zeros(6))
        assert _estimate(loop, k) is not None
    for k in range(k_hold - 5, k_hold + 1):  # stale, and the watchdog's 5 measurements seen
        loop.measurement(k * P, lengths, np.zeros(6))
    assert loop.mode == 'hold'
    return lengths


def test_reset_resumes_only_once_the_reference_is_at_rest_at_the_measured_pose():
    """controller/reset never steps: the reference went on without the platform (here it is at
    x = 40 mm, the platform at 2 mm); reset asks for the reference at the measured pose and the
    loop resumes when the reference it gets is there, at rest."""
    loop = _loop(wait=False, est=10 * P, ref=50 * P)
    lengths = _held(loop)
    loop.reference(31 * P, _ref(40))  # a fresh reference, but far from the platform
    _estimate(loop, 31)  # the estimate: x = 31 mm + 1 um
    loop.measurement(31 * P, lengths, np.zeros(6))
    events = list(loop.events)
    ok, why = loop.reset('computed_torque')
    assert ok and 'once the reference restarts at the measured pose' in why, why
    assert loop.mode == 'hold' and loop.resuming == 'computed_torque' and loop.resumes == 1
    np.testing.assert_allclose(loop.resume_pose[0], [31e-3 + 1e-6, 0, 0])
    assert loop.measurement(32 * P, lengths, np.zeros(6)).hold  # still held: ref is elsewhere
    p_here = loop.resume_pose[0]
    loop.reference(33 * P, (p_here, EYE, np.zeros(6), np.zeros(6)))  # the re-based reference
    out = loop.measurement(33 * P, lengths, np.zeros(6))
    assert loop.mode == 'computed_torque' and not loop.resuming and loop.hold_reason == ''
    assert out is None and loop.law.held is None  # tick 33 is answered by the law, not held
    assert loop.events[len(events) :][-1] == 'resumed computed_torque from the measured pose'


def test_reset_waits_for_the_legs_to_rest_and_gives_up_after_the_timeout():
    loop = _loop(wait=False, est=10 * P, ref=50 * P)
    loop.resume_timeout_ns = 100 * P
    lengths = _held(loop)
    loop.reference(31 * P, _ref(40))
    _estimate(loop, 31)
    loop.measurement(31 * P, lengths, np.full(6, 1e-3))  # the hold is still settling
    ok, why = loop.reset('computed_torque')
    assert not ok and 'still moving' in why and not loop.resuming
    loop.measurement(32 * P, lengths, np.zeros(6))
    ok, why = loop.reset('computed_torque')
    assert ok and loop.resuming
    for k in range(33, 140):  # the reference never comes to the platform (held at 31 mm)
        loop.reference(k * P, _ref(40))
        loop.pose(k * P, np.array([31e-3, 0, 0]), EYE)
        loop.twist(k * P, np.zeros(6))
        loop.measurement(k * P, lengths, np.zeros(6))
    assert loop.mode == 'hold' and not loop.resuming
    assert 'resume failed: the reference did not restart at the measured pose' in loop.hold_reason


def test_an_estimate_ahead_of_every_measurement_waits_and_an_old_measurement_changes_nothing():
    """An estimate stamped after the newest measurement is not the plant's tick: not answered
    until that measurement has been seen (then at once)."""
    loop = _loop(wait=False)
    lengths = np.full(6, 0.5)
    loop.reference(0, _ref(0))
    loop.measurement(0, lengths, np.zeros(6))
    assert _estimate(loop, 0).stamp == 0
    loop.reference(1 * P, _ref(1))
    assert _estimate(loop, 5) is None  # tick 5 not measured yet
    out = loop.measurement(5 * P, lengths, np.zeros(6))
    assert out is not None and out.stamp == 5 * P and not out.hold
    assert loop.measurement(2 * P, np.full(6, 0.1), np.zeros(6)) is None
    assert loop.measured[0] == 5 * P and loop.measured[1][0] == 0.5
