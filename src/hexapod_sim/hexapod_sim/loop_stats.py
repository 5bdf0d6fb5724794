"""Loop timing bookkeeping of the plant: latency, deadline misses, and the VM's own stalls.

Per tick k the plant records when it published measurement k (``published``) and when the command
answering it arrived (``answered``), both wall-clock ``perf_counter_ns``. A tick is **missed** when
its command had not arrived by the time tick k+1 was due (realtime), or never arrived (the lockstep
wait timed out, or the plant skipped the tick). **Latency** = answer time − publish time.

Misses are counted twice: in total, and outside stalls. A *stall* is a gap of at least
``stall_threshold_ns`` in the plant's own loop during which its thread got little CPU (less than
half the gap): the VM or the scheduler did not run the plant, so it could neither publish nor
receive (this VM loses 1-3 % of 1 ms ticks that way whatever runs, reference/loop-limit.md). A
gap in which the plant thread was busy (a long callback of our own, e.g. in the composed layout)
is *not* a stall: its misses count against us. A tick is missed "in a stall" when a stall
overlaps the interval from its due publication to the next tick's due time.
"""

from __future__ import annotations

import dataclasses

import numpy as np

STALL_THRESHOLD_NS = 5_000_000
PACED = -1
"""``tick``'s ``published_ns`` of a tick held back by pacing (0: skipped, the plant overslept)."""


@dataclasses.dataclass
class LoopSummary:
    """Totals of a run (or of a window)."""

    ticks: int
    answered: int
    misses: int
    misses_in_stalls: int
    skipped: int
    stalls: int
    stall_time_s: float
    latency_p50_us: float
    latency_p99_us: float
    latency_max_us: float
    paced: int = 0
    """Ticks integrated but not published while the measurement before was unanswered."""

    @property
    def misses_outside_stalls(self) -> int:
        return self.misses - self.misses_in_stalls

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d['misses_outside_stalls'] = self.misses_outside_stalls
        d['miss_rate'] = self.misses / self.ticks if self.ticks else 0.0
        d['miss_rate_outside_stalls'] = (
            self.misses_outside_stalls / self.ticks if self.ticks else 0.0
        )
        return d


class LoopStats:
    """Append-only per-tick records; summaries over the whole run or its last ticks."""

    def __init__(self, period_ns: int, stall_threshold_ns: int = STALL_THRESHOLD_NS):
        self.period_ns = int(period_ns)
        self.stall_threshold_ns = int(stall_threshold_ns)
        # Per-tick records in numpy arrays grown by doubling (a window's summary then slices
        # them instead of converting Python lists: ~1 ms for a 5,000-tick window at 5 kHz).
        self.size = 0  # ticks recorded: [0, size)
        self._due = np.zeros(0, dtype=np.int64)  # wall time tick k was due (lockstep: published)
        self._published = np.zeros(0, dtype=np.int64)  # 0 = skipped, PACED = held back
        self._answered = np.zeros(0, dtype=np.int64)  # 0 = no answer
        self._missed = np.zeros(0, dtype=bool)
        self._grow(1024)
        self.stalls: list[tuple[int, int]] = []  # (start, end) wall ns
        self.decided = 0  # ticks [0, decided) have been closed
        self._loop_wall = 0
        self._loop_cpu = 0

    def _grow(self, capacity: int) -> None:
        for name in ('_due', '_published', '_answered', '_missed'):
            old = getattr(self, name)
            new = np.zeros(capacity, dtype=old.dtype)
            new[: old.size] = old
            setattr(self, name, new)

    @property
    def due(self) -> np.ndarray:
        return self._due[: self.size]

    @property
    def published(self) -> np.ndarray:
        return self._published[: self.size]

    @property
    def answered(self) -> np.ndarray:
        return self._answered[: self.size]

    @property
    def missed(self) -> np.ndarray:
        return self._missed[: self.size]

    def answered_at(self, k: int) -> int:
        """When tick k's command arrived (wall ns), 0 if it did not (or k is not recorded)."""
        return int(self._answered[k]) if k < self.size else 0

    def published_at(self, k: int) -> int:
        return int(self._published[k]) if k < self.size else 0

    # --- recording ------------------------------------------------------------------------

    def loop(self, wall_ns: int, thread_cpu_ns: int, expected_ns: int = 0) -> None:
        """Call once per iteration of the plant's loop with the time it expected to be back
        (``expected_ns``: the end of the sleep it asked for, or the previous iteration when it did
        not sleep). A wake-up later than that by ``stall_threshold_ns`` with the thread mostly
        idle is a stall."""
        if self._loop_wall:
            expected = max(expected_ns, self._loop_wall)
            late = wall_ns - expected
            if late >= self.stall_threshold_ns and thread_cpu_ns - self._loop_cpu < late // 2:
                self.stalls.append((expected, wall_ns))
        self._loop_wall = wall_ns
        self._loop_cpu = thread_cpu_ns

    def tick(self, k: int, due_ns: int, published_ns: int) -> None:
        """Tick k was due at ``due_ns`` and published at ``published_ns`` (0: skipped;
        ``PACED``: held back)."""
        if k >= self.size:
            if k >= self._due.size:
                self._grow(max(2 * self._due.size, k + 1))
            self.size = k + 1
        self._due[k] = due_ns
        self._published[k] = published_ns

    def answer(self, k: int, wall_ns: int) -> bool:
        """The command for tick k arrived at ``wall_ns``; True if it is the first for k."""
        if 0 <= k < self.size and self._answered[k] == 0:
            self._answered[k] = wall_ns
            return True
        return False

    def close_tick(self, k: int, deadline_ns: int | None) -> bool:
        """Decide tick k: missed if unanswered, or answered after ``deadline_ns`` (None: any
        answer counts, lockstep). Returns True when missed."""
        a = int(self._answered[k])
        missed = a == 0 or (deadline_ns is not None and a > deadline_ns)
        self._missed[k] = missed
        self.decided = max(self.decided, k + 1)
        return missed

    # --- summaries -------------------------------------------------------------------------

    def summary(self, first: int = 0, last: int | None = None) -> LoopSummary:
        """Totals over closed ticks [first, last) (default: all that were closed)."""
        n = self.decided if last is None else min(last, self.decided)
        first = max(0, min(first, n))
        pub = self._published[first:n]
        ans = self._answered[first:n]
        due = self._due[first:n]
        missed = self._missed[first:n]
        ok = (pub > 0) & (ans > 0)
        lat = (ans[ok] - pub[ok]) / 1e3
        in_stall = np.zeros(missed.shape, dtype=bool)
        if self.stalls and missed.any():
            # The stalls are disjoint and in time order: the one that can overlap tick i's
            # window [due, due + period) is the last to start before the window ends.
            starts = np.array([s for s, _ in self.stalls], dtype=np.int64)
            ends = np.array([e for _, e in self.stalls], dtype=np.int64)
            last = np.searchsorted(starts, due + self.period_ns, side='left') - 1
            in_stall = (last >= 0) & (ends[np.maximum(last, 0)] > due)
        stall_time = sum(e - s for s, e in self.stalls) * 1e-9
        return LoopSummary(
            ticks=int(missed.size),
            answered=int(np.count_nonzero(ans)),
            misses=int(np.count_nonzero(missed)),
            misses_in_stalls=int(np.count_nonzero(missed & in_stall)),
            skipped=int(np.count_nonzero(pub == 0)),
            stalls=len(self.stalls),
            stall_time_s=stall_time,
            latency_p50_us=float(np.percentile(lat, 50)) if lat.size else float('nan'),
            latency_p99_us=float(np.percentile(lat, 99)) if lat.size else float('nan'),
            latency_max_us=float(lat.max()) if lat.size else float('nan'),
            paced=int(np.count_nonzero(pub == PACED)),
        )
