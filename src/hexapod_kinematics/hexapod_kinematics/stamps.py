"""One stamp policy for every stamped input of the graph, on the graph's clock (no ROS).

The plant's ticks are the graph's time (t_k = k · period, from 0). Two kinds of input carry
stamps:

**Commands** (``platform/target_pose``, ``platform/trajectory``): ``command_start``. A zero stamp
means "now" (the first tick not yet published). A non-zero stamp is a start time on the graph's
clock: accepted within ``[now − behind, now + ahead]`` and not older than the previous command's
stamp; anything else is rejected with a reason that says which clock it looks like (a client's
wall clock, ``time.time_ns()`` or ``get_clock().now()`` without ``use_sim_time``, is decades
ahead of sim time). Never executed, never fatal.

**Measurement streams** (``legs/joint_states`` at the observer and the controller, and what they
derive from it): ``StampStream``. A stream moves forward a tick at a time, skipping ticks the
plant overslept. A stamp older than the newest accepted one is out of order; one further ahead
of it than ``max_gap`` is far from the stream: both are rejected and change nothing, so one bad
message cannot poison the state (the newest stamp) against the good ones that follow. A stream
that really moved (the plant restarted, or stalled longer than ``max_gap``) is followed again
after ``rebase_after`` (3) consecutive rejected stamps that form a stream of their own, so a
node recovers by itself. ``max_gap`` must exceed the longest stall of a realtime plant (it does
not publish the ticks it overslept): the nodes use 10 s. The check is two integer comparisons
on the fast path.
"""

from __future__ import annotations

import numpy as np

WALL_CLOCK_NS = 10**9 * 86400 * 365 * 20
"""A stamp beyond 20 years of sim time is read as a wall-clock time (the epoch is 1970)."""

NEW, REPEAT, REBASED, OLD, AHEAD = 0, 1, 2, 3, 4
"""``StampStream.classify`` results: accepted (NEW, REPEAT: the same tick again, REBASED: the
stream is followed from here on) or rejected (OLD: before the newest, AHEAD: too far after it)."""


def _s(ns: int) -> str:
    return f'{ns * 1e-9:.3f} s'


def command_start(
    stamp_ns: int,
    now_ns: int | None,
    previous_ns: int,
    ahead_ns: int,
    behind_ns: int,
) -> tuple[int | None, str]:
    """(start time ns, '') for a command stamped ``stamp_ns``, or (None, why it is rejected).

    ``now_ns``: the first tick not yet published (None before the graph's clock started);
    ``previous_ns``: the stamp of the previous stamped command (0 if none).
    """
    if stamp_ns == 0:
        return (now_ns if now_ns is not None else 0), ''
    if stamp_ns < 0:
        return None, f'stamp {stamp_ns} ns is negative'
    if now_ns is None:
        return None, (
            f'stamp {_s(stamp_ns)} before the graph clock (/clock) started: '
            'stamp 0 to start now, or wait for /clock'
        )
    if stamp_ns > now_ns + ahead_ns:
        hint = (
            ' (it looks like wall-clock time: time.time_ns(), or get_clock().now() without '
            'use_sim_time)'
            if stamp_ns > WALL_CLOCK_NS
            else ''
        )
        return None, (
            f'stamp {_s(stamp_ns)} is {_s(stamp_ns - now_ns)} ahead of the graph clock '
            f'({_s(now_ns)}), beyond the {_s(ahead_ns)} horizon: another clock{hint}? Stamp '
            'commands with the graph clock (/clock, use_sim_time) or 0 for now'
        )
    if stamp_ns < now_ns - behind_ns:
        return None, (
            f'stamp {_s(stamp_ns)} is {_s(now_ns - stamp_ns)} behind the graph clock '
            f'({_s(now_ns)}), more than {_s(behind_ns)}: stale, or another clock? Stamp '
            'commands with the graph clock (/clock, use_sim_time) or 0 for now'
        )
    if stamp_ns < previous_ns:
        return None, (
            f'time going backwards: stamp {_s(stamp_ns)} is older than the previous '
            f'command ({_s(previous_ns)})'
        )
    return max(now_ns, stamp_ns), ''


class StampStream:
    """The newest accepted stamp of a measurement stream and the rules above (module docstring).

    ``last`` is an int; with ``cell`` (a 1-element int64 array) it lives there instead, so a
    compiled kernel can hold the same state (the observer's ``loop_kernels.observe`` reads and
    advances it, and the node books only what the kernel rejects).
    """

    __slots__ = ('_last', '_run', '_run_last', 'cell', 'max_gap_ns', 'rebase_after')

    def __init__(self, max_gap_ns: int, rebase_after: int = 3, cell: np.ndarray | None = None):
        if max_gap_ns <= 0:
            raise ValueError(f'max_gap_ns must be > 0, got {max_gap_ns}')
        if rebase_after < 1:
            raise ValueError(f'rebase_after must be >= 1, got {rebase_after}')
        self.max_gap_ns = int(max_gap_ns)
        self.rebase_after = int(rebase_after)
        self.cell = cell
        self._last = -1 if cell is None else int(cell[0])
        self._run = 0  # consecutive rejected stamps forming a stream of their own
        self._run_last = 0

    @property
    def last(self) -> int:
        """The newest accepted stamp (ns; -1 before the first)."""
        return self._last if self.cell is None else int(self.cell[0])

    def classify(self, stamp: int) -> int:
        """NEW / REPEAT / REBASED (accept) or OLD / AHEAD (reject) for ``stamp``; updates only
        the rejected-run bookkeeping (``commit`` advances the stream)."""
        last = self._last if self.cell is None else int(self.cell[0])
        if last < stamp <= last + self.max_gap_ns or last < 0 <= stamp:
            self._run = 0
            return NEW
        if stamp == last:
            return REPEAT
        return self.rejected(stamp)

    def advance(self, stamp: int) -> bool:
        """The fast path (without ``cell``): a stamp a tick or a few ahead is committed, True;
        the same stamp again is True too; anything else False (``classify`` then says what)."""
        last = self._last
        if last < stamp <= last + self.max_gap_ns:
            self._last = stamp
            self._run = 0
            return True
        return stamp == last

    def accepted(self) -> None:
        """A stamp was accepted elsewhere (the kernel): a rejected run is broken."""
        self._run = 0

    def rejected(self, stamp: int) -> int:
        """Book a rejected ``stamp`` (OLD or AHEAD of the stream); REBASED once
        ``rebase_after`` of them in a row form a stream."""
        run_last = self._run_last
        if self._run and run_last < stamp <= run_last + self.max_gap_ns:
            self._run += 1
        else:
            self._run = 1
        self._run_last = stamp
        if self._run >= self.rebase_after:
            self._run = 0
            return REBASED
        return OLD if stamp < self.last else AHEAD

    def commit(self, stamp: int) -> None:
        """``stamp`` was used: the stream is there now."""
        if self.cell is None:
            self._last = stamp
        else:
            self.cell[0] = stamp

    def reason(self, code: int, stamp: int) -> str:
        """Why ``stamp`` was rejected with ``code``."""
        last = self.last
        if code == OLD:
            return f'out-of-order stamp {stamp} ns < last {last} ns'
        return (
            f'stamp {_s(stamp)} is {_s(stamp - last)} ahead of the stream ({_s(last)}), more '
            f'than {_s(self.max_gap_ns)}: ignored'
        )
