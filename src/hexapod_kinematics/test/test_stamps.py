"""The graph's stamp policy (issue 11, Stamps): commands on the graph clock, zero = now, other
clocks and stale stamps rejected saying so; measurement streams that ignore far and old stamps
and follow a stream that really moved."""

from __future__ import annotations

import time

import pytest

from hexapod_kinematics.stamps import (
    AHEAD,
    NEW,
    OLD,
    REBASED,
    REPEAT,
    StampStream,
    command_start,
)

S = 1_000_000_000
AHEAD_NS, BEHIND_NS = 10 * S, 1 * S


def _start(stamp, now=5 * S, previous=0):
    return command_start(stamp, now, previous, AHEAD_NS, BEHIND_NS)


def test_zero_is_now_and_a_stamp_on_the_graph_clock_is_a_start_time():
    assert _start(0) == (5 * S, '')
    assert command_start(0, None, 0, AHEAD_NS, BEHIND_NS) == (0, '')  # before any clock
    assert _start(7 * S) == (7 * S, '')  # later: starts then
    assert _start(5 * S - 300_000_000) == (5 * S, '')  # a little behind (latency): now


def test_a_wall_clock_stamp_is_rejected_and_named():
    start, why = _start(time.time_ns())
    assert start is None
    assert 'ahead of the graph clock' in why and 'wall-clock time' in why and '0 for now' in why


def test_beyond_the_horizon_behind_it_or_before_the_previous_command_is_rejected():
    start, why = _start(5 * S + 11 * S)
    assert start is None and 'beyond the 10.000 s horizon' in why and 'wall-clock' not in why
    start, why = _start(3 * S)
    assert start is None and 'behind the graph clock' in why
    start, why = _start(6 * S, previous=7 * S)
    assert start is None and 'time going backwards' in why
    start, why = command_start(6 * S, None, 0, AHEAD_NS, BEHIND_NS)
    assert start is None and 'before the graph clock (/clock) started' in why
    assert _start(-1)[0] is None


def test_a_stream_ignores_far_and_old_stamps_and_changes_nothing():
    s = StampStream(10 * S)
    P = 1_000_000
    for k in range(5):
        assert s.classify(k * P) == NEW
        s.commit(k * P)
    assert s.classify(4 * P) == REPEAT
    assert s.classify(4 * P + 100 * S) == AHEAD
    assert s.last == 4 * P  # nothing changed
    assert 'ahead of the stream' in s.reason(AHEAD, 4 * P + 100 * S)
    assert s.classify(2 * P) == OLD and 'out-of-order' in s.reason(OLD, 2 * P)
    assert s.classify(5 * P) == NEW  # the good stream goes on


def test_a_rogue_stream_interleaved_with_the_good_one_never_takes_over():
    s = StampStream(10 * S, rebase_after=3)
    P = 1_000_000
    for k in range(100):
        if s.classify(k * P) == NEW:
            s.commit(k * P)
        assert s.classify(k * P + 100 * S) == AHEAD  # +100 s, itself a consistent stream
    assert s.last == 99 * P


def test_a_stream_that_really_moved_is_followed_after_three_messages():
    s = StampStream(10 * S, rebase_after=3)
    P = 1_000_000
    s.commit(50 * S)
    assert [s.classify(k * P) for k in (1, 2, 3)] == [OLD, OLD, REBASED]  # a new plant run
    s.commit(3 * P)
    assert s.classify(4 * P) == NEW
    scattered = StampStream(10 * S, rebase_after=3)
    scattered.commit(50 * S)
    assert {scattered.classify(t) for t in (1 * S, 30 * S, 2 * S, 40 * S, 3 * S)} == {OLD}


def test_the_stream_rejects_bad_parameters():
    with pytest.raises(ValueError, match='max_gap'):
        StampStream(0)
    with pytest.raises(ValueError, match='rebase_after'):
        StampStream(S, rebase_after=0)


def test_advance_is_the_fast_path_and_defers_anything_else():
    s = StampStream(10 * S)
    assert not s.advance(50 * S)  # a first stamp beyond the gap: classify decides (NEW)
    assert s.classify(50 * S) == NEW
    s.commit(50 * S)
    assert s.advance(50 * S + 1_000_000) and s.last == 50 * S + 1_000_000
    assert s.advance(50 * S + 1_000_000)  # the same tick again
    assert not s.advance(150 * S) and not s.advance(S)
    assert s.last == 50 * S + 1_000_000
