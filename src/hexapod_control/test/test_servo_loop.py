"""The controller's loop policy without DDS: which tick is answered with which inputs (lockstep
join, realtime newest-first), the watchdog's hold and its reset, run-time modes, and the
re-answer memory the loop's nodes share."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hexapod_control.servo_loop import ServoLoop, TickJoin, Watchdog
from hexapod_kinematics.tick_answers import TickAnswers

P = 1_000_000  # 1 kHz, ns
EYE = np.eye(3)


class FakeLaw:
    """Records what the loop asks of the control law; tau encodes the call."""

    def __init__(self):
        self.calls = []
        self.held = None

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
