"""Commands planned elsewhere and applied in order at the tick they were planned for
(``CommandQueue``), driven without a planner process: a fake planner answers with the real
generator's ``plan`` when the test says so."""

from __future__ import annotations

import numpy as np

from hexapod_control.command_queue import CommandQueue
from hexapod_control.ros.planner import Plan
from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
from hexapod_kinematics.geometry import load_preset

PRESET = load_preset('inria_left_hand')
LIMITS = TrajectoryLimits.from_preset(PRESET)
HOME = PRESET.geometry.home_position
DT = 1e-3
Q = np.array([0.0, 0.0, 0.0, 1.0])


def _at(dx, dy, dz):
    return HOME + np.array([dx, dy, dz], float)


class FakePlanner:
    """Plans with a generator of its own when ``answer()`` is called (a planner process that
    takes as long as the test wants)."""

    def __init__(self):
        self.gen = TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3), reach=0.8)
        self.requests, self.ready = [], []

    def submit(self, key, kind, start, payload):
        self.requests.append((key, kind, start, payload))

    def answer(self, n=None):
        todo, self.requests = self.requests[:n], self.requests[len(self.requests[:n]) :]
        for key, kind, start, payload in todo:
            r = self.gen.plan(kind, start, payload)
            path = r.path if kind == 'waypoints' else None
            self.ready.append((key, Plan(r.accepted, r.reason, r.duration, path, 0.002)))

    def poll(self):
        out, self.ready = self.ready, []
        return out


def _setup(**kwargs):
    gen = TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3))
    planner = FakePlanner()
    return gen, planner, CommandQueue(gen, planner, DT, **kwargs)


def _events(gen):
    return [(e.kind, e.reason) for e in gen.pop_events()]


def test_a_burst_at_rest_is_applied_in_order_at_one_tick_each_with_its_verdict():
    gen, planner, queue = _setup()
    targets = [_at(0.002, 0, 0), _at(1.0, 0, 0), _at(0, 0.003, 0)]
    for p in targets:
        queue.add('pose', 0.0, (p, Q))
    assert queue.waiting == 3 and len(planner.requests) == 3
    starts = {id(r[2]) for r in planner.requests}
    assert len(starts) == 1  # planned from one start state
    for k in range(5):  # nothing happens until every answer is in
        t = k * DT
        queue.update(t)
        gen.update(t)
        if k == 2:
            planner.answer(2)
    assert queue.waiting == 3 and _events(gen) == []
    planner.answer()
    queue.update(5 * DT)
    s = gen.update(5 * DT)
    kinds = _events(gen)
    assert [k for k, _ in kinds] == ['accepted', 'rejected', 'accepted'], kinds
    assert 'reach of the legs' in kinds[1][1]
    assert queue.waiting == 0 and gen.active_command_id == 3
    np.testing.assert_allclose(gen.active_path.end.position, targets[2])
    np.testing.assert_array_equal(s.position, HOME)  # it starts from rest, continuously


def test_a_command_while_moving_starts_a_margin_ahead_from_the_state_there():
    gen, planner, queue = _setup()
    gen.command_pose(0.0, _at(0.004, 0, 0), Q)
    gen.pop_events()
    queue.add('pose', 0.01, (_at(0, 0.003, 0), Q))
    t_apply = queue.batch.t_apply
    assert t_apply >= 0.01 + 4 * DT
    assert round(t_apply / DT, 9).is_integer()  # on a tick
    np.testing.assert_array_equal(planner.requests[0][2].position, gen.state(t_apply).position)
    planner.answer()
    t = 0.01
    while t < t_apply - 1e-12:
        queue.update(t)
        gen.update(t)
        assert _events(gen) == []
        t = round(t + DT, 9)
    before = gen.state(t_apply)
    queue.update(t_apply)
    after = gen.update(t_apply)
    assert [k for k, _ in _events(gen)] == ['accepted']
    for f in ('position', 'twist', 'acceleration'):  # no step
        np.testing.assert_allclose(getattr(after, f), getattr(before, f), atol=1e-12)


def test_a_plan_that_comes_too_late_while_moving_is_planned_again_then_rejected():
    gen, planner, queue = _setup(attempts=2)
    gen.command_pose(0.0, _at(0.02, 0, 0), Q)  # moving for longer than every margin
    queue.add('pose', 0.01, (_at(0, 0.003, 0), Q))
    first = queue.batch.t_apply
    queue.update(first)  # due, but not answered: nothing yet
    gen.update(first)
    planner.answer()
    t = round(first + DT, 9)
    queue.update(t)  # answered, but the reference has moved on: planned again from later
    gen.update(t)
    assert queue.batch.attempts == 1 and queue.batch.t_apply > t and len(planner.requests) == 1
    np.testing.assert_array_equal(
        planner.requests[0][2].position, gen.state(queue.batch.t_apply).position
    )
    late = queue.batch.t_apply + DT  # and misses again: the second and last attempt
    planner.answer()
    queue.update(late)
    events = _events(gen)
    assert events and events[-1][0] == 'rejected' and 'kept moving' in events[-1][1], events
    assert queue.waiting == 0 and queue.batch is None


def test_a_stale_answer_is_not_taken_for_the_new_plan():
    gen, planner, queue = _setup()
    gen.command_pose(0.0, _at(0.004, 0, 0), Q)
    queue.add('pose', 0.01, (_at(0, 0.003, 0), Q))
    first = queue.batch.t_apply
    queue.update(first)
    gen.update(first)
    planner.answer()  # the answer to the first submission ...
    stale = planner.ready
    planner.ready = []
    t = round(first + DT, 9)
    queue.update(t)  # (nothing in yet: still waiting for it)
    planner.ready = stale  # ... arrives after the retry was sent: ignored
    queue.update(t)
    assert queue.batch is not None and queue.batch.commands[0].plan is None


def test_the_queue_is_bounded_and_a_halt_cancels_what_waits():
    gen, planner, queue = _setup(max_commands=2, max_bytes=100)
    queue.add('pose', 0.0, (HOME, Q))
    queue.add('waypoints', 0.0, b'x' * 60, 3, nbytes=60)
    queue.add('waypoints', 0.0, b'y' * 10, 1, nbytes=10)  # a third: busy
    events = _events(gen)
    assert events == [('rejected', events[0][1])] and events[0][1].startswith('busy: 2 commands')
    queue.cancel('superseded by trajectory/halt before it was planned')
    assert [k for k, _ in _events(gen)] == ['rejected', 'rejected'] and queue.waiting == 0
    planner.answer()
    queue.update(0.0)  # late answers of cancelled commands are ignored
    assert _events(gen) == []


def test_a_command_refused_by_its_header_is_answered_in_its_turn():
    gen, planner, queue = _setup()
    queue.reject('pose', 0.0, 'frame_id ...')  # nothing waits: at once
    assert _events(gen) == [('rejected', 'frame_id ...')]
    queue.add('pose', 0.0, (_at(0.002, 0, 0), Q))
    queue.reject('pose', 0.0, 'NaN ...')  # after the one being planned
    queue.add('pose', 0.0, (_at(1.0, 0, 0), Q))
    assert _events(gen) == []
    planner.answer()
    queue.update(0.0)
    got = _events(gen)
    assert [k for k, _ in got] == ['accepted', 'rejected', 'rejected'], got
    assert got[1][1] == 'NaN ...' and 'reach' in got[2][1]
