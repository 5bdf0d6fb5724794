"""The plant's tick scheduler without DDS: a fake TickIO records what it is told to do, the tests
drive wall time and answers by hand (lockstep, realtime grid, misses, oversleeping, warm-up,
handshake, clock deferral, recording slack, the end of the run)."""

from __future__ import annotations

import pytest

from hexapod_sim.scheduler import (
    DONE,
    DRAIN,
    LOCKSTEP,
    NO_WAIT,
    REALTIME,
    WARMUP,
    TickScheduler,
    TimingConfig,
)

MS = 1_000_000
P = MS  # 1 kHz


class FakeIO:
    """Records every call as (name, argument) and returns a publish time from ``clock``."""

    def __init__(self):
        self.calls: list[tuple[str, int]] = []
        self.now = 0
        self.ready = True
        self.start = None

    def measure(self, k):
        self.calls.append(('measure', k))

    def send_clock(self, t_ns):
        self.calls.append(('clock', t_ns))

    def send_measurement(self, k):
        self.calls.append(('publish', k))
        return self.now

    def send_extras(self, k):
        pass

    def step(self, k):
        self.calls.append(('step', k))

    def record(self):
        self.calls.append(('record', 0))

    def periodic(self):
        self.calls.append(('periodic', 0))

    def recorder_ready(self, waited_ns):
        return self.ready

    def started(self, waited):
        self.start = waited

    def warmed_up(self, k):
        self.calls.append(('warmed_up', k))

    def names(self, *keep):
        return [c for c in self.calls if c[0] in keep]


def _scheduler(mode='lockstep', **kw):
    io = FakeIO()
    return TickScheduler(TimingConfig(mode=mode, period_ns=P, **kw), io), io


def _at(sched, io, t):
    io.now = t
    return sched.update(t)


def _answer(sched, io, k, t):
    io.now = t
    sched.answer(k, t)


def _handshake(sched, io, t=1_000 * MS):
    """Publish tick 0, answer it, start; returns the time after the start."""
    _at(sched, io, t)
    _answer(sched, io, 0, t + 100_000)
    assert _at(sched, io, t + 200_000) == NO_WAIT
    assert sched.running
    return t + 200_000


def test_the_handshake_republishes_tick_0_until_an_answer_arrives_after_the_recorder_is_ready():
    sched, io = _scheduler(handshake_period_ns=100 * MS)
    io.ready = False
    for t in range(0, 250 * MS, 10 * MS):
        _at(sched, io, t)
    assert io.names('publish') == [('publish', 0)] * 3  # every 100 ms
    _answer(sched, io, 0, 255 * MS)  # answered, but the recorder is not ready: no start
    _at(sched, io, 260 * MS)
    assert not sched.running
    io.ready = True
    _at(sched, io, 300 * MS)  # republished while ready
    assert not sched.running  # the answer came before the recorder was ready
    _answer(sched, io, 0, 305 * MS)
    _at(sched, io, 306 * MS)
    assert sched.running and sched.phase == LOCKSTEP and io.start is True
    assert io.calls[-4:] == [('step', 0), ('measure', 1), ('clock', P), ('publish', 1)]


def test_the_start_timeout_starts_without_the_loop_closed():
    sched, io = _scheduler(start_timeout_ns=50 * MS)
    for t in range(0, 60 * MS, 10 * MS):
        _at(sched, io, t)
    assert sched.running and io.start is False


def test_lockstep_publishes_the_next_tick_on_the_answer_and_is_deterministic_in_order():
    sched, io = _scheduler(duration_ns=3 * P)
    t = _handshake(sched, io)
    io.calls.clear()
    for k in (1, 2, 3):
        _answer(sched, io, k, t + k * 10_000)
    assert io.names('step', 'publish', 'clock') == [
        ('step', 1), ('clock', 2 * P), ('publish', 2),
        ('step', 2), ('clock', 3 * P), ('publish', 3),
        ('step', 3),
    ]  # fmt: skip
    assert sched.finished
    assert _at(sched, io, t + MS) == 0.0 and sched.phase == DONE  # the last tick is answered
    assert sched.stats.summary().misses == 0


def test_a_late_lockstep_answer_is_a_miss_and_the_held_command_steps_the_tick():
    sched, io = _scheduler(lockstep_timeout_ns=5 * MS)
    t = _handshake(sched, io)
    io.calls.clear()
    _at(sched, io, t + 4 * MS)
    assert io.names('step') == []
    _at(sched, io, t + 6 * MS)  # tick 1 timed out: held command, tick 2 published
    assert io.names('step', 'publish') == [('step', 1), ('publish', 2)]
    assert sched.stats.missed[1]
    _answer(sched, io, 1, t + 7 * MS)  # the late answer changes nothing now
    assert io.names('step') == [('step', 1)]


def test_realtime_publishes_on_the_wall_clock_grid_and_counts_a_late_answer_as_a_miss():
    sched, io = _scheduler('realtime', busy_wait_ns=200_000, clock_after_answer=False)
    t0 = _handshake(sched, io)
    assert sched.phase == REALTIME
    assert _at(sched, io, t0) == NO_WAIT  # tick 0 is answered: the slack work first
    wait = _at(sched, io, t0)  # the grid starts now: tick 1 due one period later
    assert wait == pytest.approx((P - 200_000) * 1e-9)
    assert _at(sched, io, t0 + 900_000) == 0.0  # inside the busy-wait window: poll
    io.calls.clear()
    assert _at(sched, io, t0 + P) == NO_WAIT  # due: tick 0 decided, tick 1 published
    assert io.names('publish', 'step') == [('publish', 1)]  # tick 0: integrated at the start
    _answer(sched, io, 1, t0 + P + 300_000)  # in time: integrated at once
    assert io.names('step')[-1] == ('step', 1)
    _at(sched, io, t0 + 2 * P)  # tick 2 published
    _answer(sched, io, 2, t0 + 3 * P + 1)  # after tick 3 was due: a miss
    _at(sched, io, t0 + 3 * P)
    stats = sched.stats
    assert not stats.missed[1] and stats.missed[2]
    assert ('step', 2) in io.calls  # tick 2 integrated with the held command at its deadline


def test_realtime_oversleep_integrates_the_lost_ticks_without_publishing_them():
    sched, io = _scheduler('realtime', clock_after_answer=False)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    _at(sched, io, t0 + P)  # tick 1 published and answered in time
    _answer(sched, io, 1, t0 + P + 200_000)
    io.calls.clear()
    _at(sched, io, t0 + 5 * P + 10)  # ticks 2..4 lost in a stall
    assert io.names('publish') == [('publish', 5)]
    assert io.names('step') == [('step', 2), ('step', 3), ('step', 4)]  # the held command
    stats = sched.stats
    s = stats.summary()
    assert s.skipped == 3 and s.misses == 3  # 2..4 never published; tick 1 was in time
    assert not stats.missed[1]
    assert list(stats.due[2:5]) == [t0 + k * P for k in (2, 3, 4)]  # on the grid


def test_realtime_clock_goes_out_after_the_answer_not_before_the_measurement():
    sched, io = _scheduler('realtime', clock_after_answer=True)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    io.calls.clear()
    _at(sched, io, t0 + P)
    assert io.names('clock', 'publish') == [('publish', 1)]  # /clock t_1 held back
    _answer(sched, io, 1, t0 + P + 100_000)
    assert io.names('clock', 'publish') == [('publish', 1), ('clock', P)]


def test_warmup_runs_lockstep_then_realtime_and_is_not_counted():
    sched, io = _scheduler('realtime', warmup_ticks=3, clock_after_answer=False)
    t = _handshake(sched, io)
    assert sched.phase == WARMUP
    for k in (1, 2, 3):
        _answer(sched, io, k, t + k)  # lockstep: each answer publishes the next tick
    assert sched.k_pub == 4
    _at(sched, io, t + 10)
    assert sched.phase == REALTIME and sched.counted_from == 4
    assert ('warmed_up', 4) in io.calls


def test_realtime_slack_work_waits_for_the_answer_not_the_measurement():
    """The diagnostics (``periodic``) run after the tick's answer, not between the measurement
    and the command that answers it (in one process they would delay that command)."""
    sched, io = _scheduler('realtime', clock_after_answer=False)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    _at(sched, io, t0)
    io.calls.clear()
    assert _at(sched, io, t0 + P) == NO_WAIT  # tick 1 published
    _at(sched, io, t0 + P + 10_000)
    assert io.names('publish', 'periodic') == [('publish', 1)]  # not yet: no answer
    _answer(sched, io, 1, t0 + P + 100_000)
    _at(sched, io, t0 + P + 110_000)
    assert io.names('publish', 'periodic') == [('publish', 1), ('periodic', 0)]
    _at(sched, io, t0 + P + 120_000)
    assert len(io.names('periodic')) == 1  # once a tick


def test_realtime_records_in_the_slack_after_an_answer_or_when_it_lags_too_long():
    sched, io = _scheduler('realtime', recording=True, record_max_lag=3, clock_after_answer=False)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    io.calls.clear()
    _at(sched, io, t0 + P)  # tick 1 published
    _answer(sched, io, 1, t0 + P + 100_000)
    assert _at(sched, io, t0 + P + 200_000) == NO_WAIT  # answered, slack: record now
    assert io.names('record') == [('record', 0)]
    io.calls.clear()
    for k in range(2, 8):  # no answers at all: a drain is forced every few ticks anyway
        _at(sched, io, t0 + k * P)
        _at(sched, io, t0 + k * P + 100_000)
    assert len(io.names('record')) >= 1


def test_the_end_of_the_run_waits_for_the_last_answer_at_most_drain_ns():
    sched, io = _scheduler(duration_ns=1 * P, drain_ns=10 * MS)
    t = _handshake(sched, io)
    assert sched.finished  # tick 1 is the last
    assert _at(sched, io, t + MS) > 0 and sched.phase == DRAIN
    assert _at(sched, io, t + 11 * MS) == 0.0 and sched.phase == DONE


def test_a_bad_timing_config_names_the_field():
    with pytest.raises(ValueError, match='mode'):
        TimingConfig(mode='lock_step', period_ns=P)
    with pytest.raises(ValueError, match='period_ns'):
        TimingConfig(mode='lockstep', period_ns=0)


def test_an_answer_for_a_tick_before_the_first_is_ignored():
    """A negative tick (a rogue command stamped before 0) used to index the statistics from the
    end (IndexError in the plant's loop, found by the fuzzer); it is not an answer."""
    from hexapod_sim.loop_stats import LoopStats

    stats = LoopStats(1_000_000)
    for k in range(3):
        stats.tick(k, k, k)
    assert not stats.answer(-2, 5) and not stats.answer(-10, 5)
    assert list(stats.answered) == [0, 0, 0]
    assert stats.answer(1, 7) and list(stats.answered) == [0, 7, 0]


def test_realtime_pacing_holds_measurements_back_while_one_is_unanswered():
    """Tick 1's answer comes 2.5 periods late: ticks 2 and 3 are integrated (held command) but
    not published; tick 4, the first due after the answer, is. An answer that never comes holds
    them back for at most pace_ticks, then the next is published anyway."""
    sched, io = _scheduler('realtime', clock_after_answer=False, pace_ticks=4)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    _at(sched, io, t0 + P)  # tick 1 published
    io.calls.clear()
    _at(sched, io, t0 + 2 * P)
    _at(sched, io, t0 + 3 * P)
    assert io.names('publish') == [] and io.names('step') == [
        ('step', 1),
        ('step', 2),
        ('step', 3),
    ]
    _answer(sched, io, 1, t0 + 3 * P + 500_000)
    _at(sched, io, t0 + 4 * P)
    assert io.names('publish') == [('publish', 4)]
    s = sched.stats.summary()
    assert s.paced == 2 and s.skipped == 0 and sched.stats.missed[1]  # answered late: a miss
    io.calls.clear()
    for k in range(5, 10):  # tick 4 is never answered
        _at(sched, io, t0 + k * P)
    assert io.names('publish') == [('publish', 8)]  # 5, 6, 7 held back: 4 ticks at most
    assert sched.stats.summary().paced == 5


def test_without_pacing_every_realtime_tick_is_published():
    sched, io = _scheduler('realtime', clock_after_answer=False)
    t0 = _handshake(sched, io)
    _at(sched, io, t0)
    io.calls.clear()
    for k in range(1, 5):  # nothing is ever answered
        _at(sched, io, t0 + k * P)
    assert io.names('publish') == [('publish', k) for k in range(1, 5)]
    assert sched.stats.summary().paced == 0
