"""The plant's tick scheduler, no ROS: when tick k is published, integrated and decided.

The plant is the clock of the graph. ``TickScheduler`` decides, from the wall time it is given and
the answers it is told about, when to publish the measurement of tick k, when to integrate
[t_k, t_k+1] (with the command answering tick k, or the held one), when a tick is a deadline miss,
and when the loop has time to record. It does this through a ``TickIO`` (the plant node, or a
test's fake), so every timing rule is unit-tested without DDS.

Phases, in order:

- ``handshake``: tick 0 is republished every ``handshake_period_ns`` until an answer to it arrives
  after the recorder (if any) is ready, i.e. every node is up and the log starts complete; after
  ``start_timeout_ns`` it starts anyway.
- ``warmup`` (realtime with ``warmup_ticks`` > 0) then ``realtime``, or ``lockstep``:
  * lockstep: tick k+1 is published as soon as the command answering tick k arrives; after
    ``lockstep_timeout_ns`` (wall) without it the tick is a miss and the held command is used.
    Deterministic: the same run twice gives the same decoded log.
  * realtime: ticks on a wall-clock grid (the scheduler asks to sleep until ``busy_wait_ns``
    before a tick, then to poll). A command missing when tick k+1 is due is a deadline miss; tick
    k is then integrated with the held command (zero-order hold). Ticks the plant itself overslept
    are integrated but not published, and counted as misses. ``/clock`` t_k goes out once tick k
    is answered (``clock_after_answer``), so what the clock drives runs in the tick's slack.
  * pacing (realtime, ``pace_ticks`` > 1): while the last published measurement is unanswered,
    the ticks after it are integrated (zero-order hold) but not published, for at most
    ``pace_ticks`` ticks; the next measurement goes out on the first tick after the answer. The
    newest-sample rule at the source: a graph that answers slower than the rate gets one
    measurement at a time instead of a stream it works through and drops, so its work per
    answer stays that of one tick and it answers as often as it can. A graph that answers within
    the period never meets it; lockstep is this with no limit.
  * warm-up: the first ``warmup_ticks`` run in lockstep and are not counted.
- ``drain``: the run is over (``duration_ticks``); the last tick's answer is awaited for at most
  ``drain_ns`` so the log is complete; then ``done``.

Time is ``time.perf_counter_ns``-like integer ns passed in; sim time is k · period.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

from hexapod_sim.loop_stats import PACED, LoopStats

HANDSHAKE, WARMUP, LOCKSTEP, REALTIME, DRAIN, DONE = (
    'handshake',
    'warmup',
    'lockstep',
    'realtime',
    'drain',
    'done',
)
NO_WAIT = -1.0
"""``update`` result: call again at once, without waiting on the executor."""


@dataclasses.dataclass(frozen=True)
class TimingConfig:
    """The plant's timing parameters (ns unless noted)."""

    mode: str  # 'lockstep' | 'realtime'
    period_ns: int
    duration_ns: int = 0  # sim time to run (0: until stopped)
    lockstep_timeout_ns: int = 500_000_000
    busy_wait_ns: int = 1_000_000
    warmup_ticks: int = 0
    pace_ticks: int = 0
    """Realtime: the most ticks a measurement is held back while the last one is unanswered
    (module docstring); 0 or 1: every tick is published."""
    clock_after_answer: bool = True
    start_timeout_ns: int = 120_000_000_000
    recording: bool = False
    handshake_period_ns: int = 100_000_000
    record_wait_ns: int = 5_000_000_000
    """The most the handshake waits for the recorder to be ready."""
    record_min_slack_ns: int = 150_000
    """Realtime: the slack work (the recorder's drain, the diagnostics) runs only this long or
    longer before the next tick is due."""
    record_max_lag: int = 20
    """Realtime: ticks without slack work (the answers keep coming late) before it is forced."""
    drain_ns: int = 500_000_000
    lockstep_poll_s: float = 0.002
    handshake_poll_s: float = 0.01

    def __post_init__(self) -> None:
        if self.mode not in ('lockstep', 'realtime'):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        if self.period_ns <= 0:
            raise ValueError(f'period_ns must be > 0, got {self.period_ns}')


class TickIO(Protocol):
    """What the scheduler does through its owner (the plant node)."""

    def measure(self, k: int) -> None:
        """Prepare the measurement of tick k (sensors; the brake if commands stopped)."""

    def send_clock(self, t_ns: int) -> None:
        """Publish ``/clock`` at sim time ``t_ns``."""

    def send_measurement(self, k: int) -> int:
        """Publish the measurement of tick k; return the wall time just before publishing."""

    def send_extras(self, k: int) -> None:
        """Publish what else tick k carries (ground truth, markers)."""

    def step(self, k: int) -> None:
        """Integrate [t_k, t_k+1] with the held command."""

    def record(self) -> None:
        """Drain the recorder (the loop has time now)."""

    def periodic(self) -> None:
        """Periodic work (diagnostics)."""

    def recorder_ready(self, waited_ns: int) -> bool:
        """True once the graph may start: the recorder (if any) records every topic, the loop
        nodes' timing is checked; ``waited_ns`` since the start."""

    def started(self, waited: bool) -> None:
        """The loop is closed (``waited``: False if it started on the start timeout)."""

    def warmed_up(self, k: int) -> None:
        """The warm-up ended at tick k; ticks before it are not counted."""


class TickScheduler:
    """When the plant publishes, integrates and decides each tick (module docstring)."""

    def __init__(self, config: TimingConfig, io: TickIO, stats: LoopStats | None = None):
        self.config = config
        self.io = io
        self.stats = stats if stats is not None else LoopStats(config.period_ns)
        self.phase = HANDSHAKE
        self.k_pub = -1  # the last published tick
        self.k_ready = 0  # the state of this tick is integrated
        self.k_slack = -1  # the last tick after which the slack work (recorder, periodic) ran
        self.finished = False  # the run's duration is reached
        self.counted_from = 0  # ticks before this one (the realtime warm-up) are not counted
        self.lockstep_now = config.mode == 'lockstep'  # publish tick k+1 on the answer to k
        self.defer_clock = False
        self.clock_pending = -1  # the /clock stamp waiting for its tick's answer
        self.handshake_answer_ns = 0  # the latest answer to tick 0 during the handshake
        self._started_ns = -1
        self._next_send = 0
        self._ready_since = -1  # the first tick-0 publication while the recorder was ready
        self._rt_k = 0  # realtime: the next tick due
        self._origin = 0  # realtime: wall time of tick 0 on the grid
        self._wake = 0  # realtime: when the last sleep was meant to end
        self._drain_until = 0
        self._k_seen = -1  # lockstep: the tick whose once-a-tick work is done
        self._timeout_at = 0  # lockstep: wall ns after which tick k_seen is a miss

    @property
    def needs_cpu_time(self) -> bool:
        """``update`` uses its ``cpu_ns`` (stall detection on the realtime grid)."""
        return self.phase == REALTIME

    @property
    def running(self) -> bool:
        """The start handshake is over."""
        return self.phase != HANDSHAKE

    @property
    def sim_time_ns(self) -> int:
        return max(self.k_pub, 0) * self.config.period_ns

    # --- answers ------------------------------------------------------------------------------

    def answer(self, k: int, now_ns: int) -> None:
        """A valid command for tick k (on a tick, not from the future) arrived at ``now_ns``; the
        owner has already made it the held command if it is the newest."""
        if self.phase == HANDSHAKE and k == 0:
            self.handshake_answer_ns = now_ns
        first = self.stats.answer(k, now_ns)
        if not (first and k == self.k_pub):
            return
        self._flush_clock()
        if self.k_ready == k and self.running:
            self._step(k)
            if self.lockstep_now and not self.finished:
                self.stats.close_tick(k, None)
                self._publish(k + 1, 0)

    # --- time ---------------------------------------------------------------------------------

    def update(self, now_ns: int, cpu_ns: int = 0) -> float:
        """Do what is due at wall time ``now_ns`` (``cpu_ns``: the loop thread's CPU time, for
        stall detection); return how long the owner may wait for callbacks, s (0: poll once;
        ``NO_WAIT``: call again at once)."""
        if self.phase == HANDSHAKE:
            return self._handshake(now_ns)
        if self.finished and self.phase in (WARMUP, LOCKSTEP, REALTIME):
            self._flush_clock()
            self.phase = DRAIN
            self._drain_until = now_ns + self.config.drain_ns
        if self.phase == WARMUP:
            if self.k_pub < self.config.warmup_ticks:
                return self._lockstep(now_ns)
            self._end_warmup(now_ns)
        if self.phase == LOCKSTEP:
            return self._lockstep(now_ns)
        if self.phase == REALTIME:
            return self._realtime(now_ns, cpu_ns)
        if self.phase == DRAIN:
            k = self.k_pub
            answered = self.stats.answered_at(k)
            if answered or now_ns >= self._drain_until:
                self.phase = DONE
                return 0.0  # one last poll for what is still queued
            return self.config.handshake_poll_s
        return 0.0

    def finish(self) -> None:
        """End the run now (shutdown): the next ``update`` drains."""
        self.finished = True

    # --- phases -------------------------------------------------------------------------------

    def _handshake(self, now: int) -> float:
        c = self.config
        if self._started_ns < 0:
            self._started_ns = now
        waited = now - self._started_ns
        if waited >= c.start_timeout_ns:
            self._start(waited=False)
            return NO_WAIT
        ready = self.io.recorder_ready(waited)
        if not ready:
            self._ready_since = -1
        elif self._ready_since >= 0 and self.handshake_answer_ns > self._ready_since:
            self._start(waited=True)
            return NO_WAIT
        if now >= self._next_send:
            self._publish(0, 0)
            if ready and self._ready_since < 0:
                self._ready_since = now
            self._next_send = now + c.handshake_period_ns
        return c.handshake_poll_s

    def _start(self, waited: bool) -> None:
        self._step(0)
        self.io.started(waited)
        if self.config.mode == 'lockstep':
            self.phase = LOCKSTEP
        elif self.config.warmup_ticks > 0:
            self.phase = WARMUP
            self.lockstep_now = True
        else:
            self.phase = REALTIME
            self._begin_realtime(None)
            return
        if not self.finished and self.k_pub == 0:
            self.stats.close_tick(0, None)
            self._publish(1, 0)

    def _lockstep(self, now: int) -> float:
        k = self.k_pub
        if k != self._k_seen:  # once a tick, while the graph computes
            self._k_seen = k
            self._timeout_at = self.stats.published_at(k) + self.config.lockstep_timeout_ns
            self._slack_work()
        elif now > self._timeout_at and self.k_ready <= k:
            self.stats.close_tick(k, None)
            self._step(k)
            self._publish(k + 1, 0)
        return self.config.lockstep_poll_s

    def _end_warmup(self, now: int) -> None:
        self.lockstep_now = False
        self.counted_from = self.k_pub  # decided at tick k+1's deadline, on the wall clock
        self.io.warmed_up(self.k_pub)
        self.phase = REALTIME
        self._begin_realtime(now)

    def _begin_realtime(self, now: int | None) -> None:
        self.defer_clock = self.config.clock_after_answer
        self._rt_k = self.k_pub + 1  # tick 1 (or the one after the warm-up) is due one period on
        self._origin = -1 if now is None else now - (self._rt_k - 1) * self.config.period_ns
        self._wake = 0

    def _realtime(self, now: int, cpu: int) -> float:
        c = self.config
        P = c.period_ns
        if self._origin < 0:  # started without a warm-up: the grid starts now
            self._origin = now - (self._rt_k - 1) * P
        k = self._rt_k
        self.stats.loop(now, cpu, self._wake)
        due = self._origin + k * P
        rem = due - now
        self._wake = 0
        if self.k_slack < k - 1 and rem > c.record_min_slack_ns:
            answered = self.stats.answered_at(k - 1)
            if answered or k - 1 - self.k_slack >= c.record_max_lag:
                self._slack_work()  # after the answer (or forced: never lose any)
                return NO_WAIT
        if rem > c.busy_wait_ns:
            self._wake = now + rem - c.busy_wait_ns
            return (rem - c.busy_wait_ns) * 1e-9
        if rem > 0:
            return 0.0
        late = -rem // P
        for _ in range(late):  # overslept: integrate the lost ticks, do not publish them
            self._close_realtime(k - 1, self._origin + k * P)
            self.stats.tick(k, self._origin + k * P, 0)
            self._step(k)
            k += 1
        self._close_realtime(k - 1, self._origin + k * P)
        if k - self.k_pub < c.pace_ticks and not self.stats.answered_at(self.k_pub):
            self.stats.tick(k, self._origin + k * P, PACED)  # the one in flight is unanswered
            self._step(k)
        else:
            self._publish(k, self._origin + k * P)
        self._rt_k = k + 1
        return NO_WAIT

    def _close_realtime(self, k: int, deadline_ns: int) -> None:
        """Decide tick k at its deadline (tick k+1 due); integrate it if its command never came."""
        if k < 0 or k >= self.stats.size:
            return
        self.stats.close_tick(k, deadline_ns)
        if self.k_ready <= k:
            self._step(k)

    # --- actions ------------------------------------------------------------------------------

    def _publish(self, k: int, due_ns: int) -> None:
        t_ns = k * self.config.period_ns
        self.k_pub = k
        self.io.measure(k)
        self._flush_clock()
        if self.defer_clock:
            self.clock_pending = t_ns  # sent once tick k is answered (see _flush_clock)
        else:
            self.io.send_clock(t_ns)
        t_pub = self.io.send_measurement(k)
        self.stats.tick(k, due_ns or t_pub, t_pub)
        self.io.send_extras(k)
        if self.config.duration_ns and t_ns >= self.config.duration_ns:
            self.finished = True

    def _flush_clock(self) -> None:
        """Realtime: ``/clock`` t_k goes out when tick k's command is in (or at its deadline),
        not before the measurement. Everything the clock drives (the trajectory's reference for
        tick k+1, then guard and ik) then runs in the tick's slack: in one process on one
        executor, which runs callbacks in arrival order, it would otherwise sit between the
        measurement and the command that answers it. The reference is published a tick ahead,
        so it is still in before it is needed."""
        if self.clock_pending >= 0:
            self.io.send_clock(self.clock_pending)
            self.clock_pending = -1

    def _step(self, k: int) -> None:
        self.io.step(k)
        self.k_ready = k + 1

    def _slack_work(self) -> None:
        """What waits for the loop to have time: the recorder, then the periodic work."""
        if self.config.recording:
            self.io.record()
        self.io.periodic()
        self.k_slack = self.k_pub
