"""Commands planned off the loop's thread, applied in order at the tick they were planned for.

No ROS. The trajectory node hands every command that passed its header checks to a
``CommandQueue``; the queue sends it to a planner (the node's planner process,
``hexapod_control.ros.planner``; a test's fake) together with the reference state it will start
from, and, at the ticks the node feeds it (``update(t)`` before ``generator.update(t)``),
applies what has been planned. The loop's thread never plans or validates anything itself, so
a command of any size costs it microseconds (issue 11, row 8).

What it keeps of the synchronous semantics: commands take effect in arrival order, each is
answered (accepted or rejected with its reason, through the generator's events), and a command
that arrives while others are being planned takes effect at the same tick as they do, after
them, as it would have had they been planned at once. So the commands planned together (a
*batch*) share one start time and one start state: the reference state then. A batch starts

- at once when the reference is at rest then: the state does not change while the planner
  works, so the batch applies at the first tick after its last answer;
- otherwise a margin ahead (a few times the planner's recent speed, at least 4 ticks), so that
  the reference reaches that tick only after the planner is done. If it gets there first (or
  something else moved the reference: a program step, a halt), the batch is planned again from
  later, with the margin doubled, at most ``attempts`` times; then its commands are rejected
  with the reason.

Bounded: at most ``max_commands`` commands and ``max_bytes`` of payload wait; a command beyond
that is rejected at once ("busy"). ``cancel`` (a halt) rejects everything waiting.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from hexapod_control.trajectory_generator import TrajectoryGenerator
from hexapod_kinematics.path import PathSample

TICK_TOLERANCE = 1e-9


@dataclasses.dataclass
class QueuedCommand:
    key: int
    kind: str  # 'pose' or 'waypoints'
    t_request: float  # s: the earliest it may start (the first free tick, or its stamp)
    payload: object
    size: int  # waypoints (1 for a pose)
    nbytes: int
    plan: object | None = None  # the planner's answer (accepted, reason, duration, path, ...)
    rejected: str = ''  # refused before planning: the reason, answered in its turn
    tag: object = None  # the caller's (e.g. the header stamp), given back with its answer


@dataclasses.dataclass(frozen=True)
class _Refused:
    reason: str
    accepted: bool = False
    seconds: float = 0.0


@dataclasses.dataclass
class Batch:
    t_apply: float
    start: PathSample
    commands: list[QueuedCommand]
    attempts: int = 0


class CommandQueue:
    """See the module docstring. ``planner`` has ``submit(key, kind, start, payload)`` and
    ``poll() -> [(key, plan)]`` (``plan.accepted``, ``.reason``, ``.duration``, ``.path``:
    the waypoint path to follow, None for a pose, which is planned again here from the same
    state; ``.seconds``: the planner's time). ``on_answer(cmd, result)``, if set, is called
    after each command is answered (``result``: the generator's CommandResult)."""

    def __init__(
        self,
        generator: TrajectoryGenerator,
        planner,
        period_s: float,
        *,
        max_commands: int = 256,
        max_bytes: int = 64 << 20,
        attempts: int = 4,
        clock: Callable[[], float] | None = None,
    ):
        self.generator = generator
        self.planner = planner
        self.period_s = float(period_s)
        self.max_commands = int(max_commands)
        self.max_bytes = int(max_bytes)
        self.attempts = int(attempts)
        self.batch: Batch | None = None
        self.later: list[QueuedCommand] = []  # stamped after the batch's start
        self.seconds_per_unit = 0.01  # the planner's recent time per (1 + waypoints), EWMA
        self._keys = 0
        self._by_key: dict[int, QueuedCommand] = {}
        self.on_answer: Callable[[QueuedCommand, object], None] | None = None

    @property
    def waiting(self) -> int:
        """Commands not yet applied or rejected."""
        return len(self._by_key)

    def add(
        self, kind: str, t_request: float, payload, size: int = 1, nbytes: int = 0, tag=None
    ) -> None:
        """A command (header checks passed) that may start at ``t_request`` s."""
        cmd = QueuedCommand(0, kind, t_request, payload, size, nbytes, tag=tag)
        used = sum(c.nbytes for c in self._by_key.values())
        if len(self._by_key) >= self.max_commands or used + nbytes > self.max_bytes:
            result = self.generator.record_rejection(
                max(t_request, self.generator.time),
                kind,
                f'busy: {len(self._by_key)} commands ({used / 2**20:.1f} MiB) are waiting to be '
                'planned; send it again later',
            )
            self._answered(cmd, result)
            return
        self._enqueue(cmd)

    def reject(self, kind: str, t_request: float, reason: str, tag=None) -> None:
        """A command refused before planning (its header): answered at once when nothing
        waits, else in its turn after the commands that came before it."""
        cmd = QueuedCommand(0, kind, t_request, None, 0, 0, tag=tag)
        if not self._by_key:
            g = self.generator
            self._answered(cmd, g.record_rejection(max(t_request, g.time), kind, reason))
            return
        cmd.rejected = reason
        self._enqueue(cmd)

    def _enqueue(self, cmd: QueuedCommand) -> None:
        self._by_key[0] = cmd
        t_request = cmd.t_request
        batch = self.batch
        if batch is None:
            self._open([cmd])
        elif t_request <= batch.t_apply + TICK_TOLERANCE and not self.later:
            batch.commands.append(cmd)  # starts with the batch, after its commands
            self._submit(cmd, batch.start)
        else:
            self._submit_later(cmd)

    def cancel(self, reason: str, superseded: Callable[[QueuedCommand, str], None] | None = None):
        """Reject everything waiting (e.g. a hold), or, with ``superseded``, hand each command to
        it instead (e.g. a halt: not executed, rather than refused)."""
        commands = (self.batch.commands if self.batch else []) + self.later
        self.batch, self.later = None, []
        for cmd in commands:
            if superseded is not None and self._by_key.pop(cmd.key, None) is not None:
                superseded(cmd, reason)
            else:
                self._reject(cmd, reason)

    def update(self, t: float) -> None:
        """At the tick ``t`` s (before ``generator.update(t)``): take the answers that are in,
        and apply the batch if it is complete and due."""
        if not self._by_key:
            return
        for key, plan in self.planner.poll():
            cmd = self._by_key.get(key)
            if cmd is None:  # answered after it was cancelled
                continue
            cmd.plan = plan
            seconds = getattr(plan, 'seconds', 0.0)
            if seconds > 0.0:
                unit = seconds / (1 + cmd.size)
                self.seconds_per_unit += 0.3 * (unit - self.seconds_per_unit)
        batch = self.batch
        if batch is None or t < batch.t_apply - TICK_TOLERANCE:
            return
        if any(c.plan is None for c in batch.commands):
            return
        start = self.generator.start_state(t)
        if not _same_state(start, batch.start):
            self._retry(batch, t)
            return
        for cmd in batch.commands:
            self._apply(cmd, t)
        self.batch = None
        self._open_later()

    # --- internals ---------------------------------------------------------------------------

    def _margin(self, commands: list[QueuedCommand], attempts: int) -> float:
        estimate = sum(self.seconds_per_unit * (1 + c.size) for c in commands)
        return max(4 * self.period_s, 3.0 * estimate) * 2**attempts

    def _open(self, commands: list[QueuedCommand], attempts: int = 0) -> None:
        t = max(c.t_request for c in commands)
        if self.generator.is_moving(t):
            t = self._on_tick(t + self._margin(commands, attempts))
        start = self.generator.start_state(t)
        self.batch = Batch(t, start, commands, attempts)
        for cmd in commands:
            self._submit(cmd, start)

    def _submit(self, cmd: QueuedCommand, start: PathSample) -> None:
        """To the planner under a new key (an answer to an earlier submission is then stale);
        a command refused already is answered by its reason, in its turn."""
        self._by_key.pop(cmd.key, None)
        self._keys += 1
        cmd.key, cmd.plan = self._keys, None
        self._by_key[cmd.key] = cmd
        if cmd.rejected:
            cmd.plan = _Refused(cmd.rejected)
            return
        self.planner.submit(cmd.key, cmd.kind, start, cmd.payload)

    def _submit_later(self, cmd: QueuedCommand) -> None:
        """Wait (still counted) until the batch before it is applied."""
        self._by_key.pop(cmd.key, None)
        self._keys += 1
        cmd.key = self._keys
        self._by_key[cmd.key] = cmd
        self.later.append(cmd)

    def _open_later(self) -> None:
        if self.later:
            later, self.later = self.later, []
            self._open(later[:1])
            for cmd in later[1:]:  # the rest join it or wait again, in order
                if cmd.t_request <= self.batch.t_apply + TICK_TOLERANCE and not self.later:
                    self.batch.commands.append(cmd)
                    self._submit(cmd, self.batch.start)
                else:
                    self.later.append(cmd)

    def _retry(self, batch: Batch, t: float) -> None:
        if batch.attempts + 1 >= self.attempts:
            for cmd in batch.commands:
                self._reject(
                    cmd,
                    f'the reference kept moving while the command was planned ({self.attempts} '
                    'attempts): send it at rest, or halt first',
                )
            self.batch = None
            self._open_later()
            return
        for cmd in batch.commands:
            cmd.t_request = max(cmd.t_request, t)
        self._open(batch.commands, batch.attempts + 1)

    def _apply(self, cmd: QueuedCommand, t: float) -> None:
        del self._by_key[cmd.key]
        plan = cmd.plan
        g = self.generator
        if not plan.accepted:
            self._answered(cmd, g.record_rejection(t, cmd.kind, plan.reason))
            return
        path = plan.path
        if cmd.kind == 'pose':  # the same Ruckig problem from the same state: the same path
            replanned = g.plan('pose', g.start_state(t), cmd.payload, validate=False)
            path = replanned.path if replanned.accepted else None
            if path is None or path.duration != plan.duration:
                why = 'internal error: the move planned again differs'
                self._answered(cmd, g.record_rejection(t, cmd.kind, why))
                return
        result = g.command_planned(t, cmd.kind, path, getattr(plan, 'verdict', None))
        if not result.accepted:
            result = g.record_rejection(t, cmd.kind, f'internal error: {result.reason}')
        self._answered(cmd, result)

    def _reject(self, cmd: QueuedCommand, reason: str) -> None:
        if self._by_key.pop(cmd.key, None) is not None:
            g = self.generator
            self._answered(cmd, g.record_rejection(max(g.time, cmd.t_request), cmd.kind, reason))

    def _answered(self, cmd: QueuedCommand, result) -> None:
        if self.on_answer is not None:
            self.on_answer(cmd, result)

    def _on_tick(self, t: float) -> float:
        return -(-round(t / self.period_s * 1e6) // 1_000_000) * self.period_s


def _same_state(a: PathSample, b: PathSample, atol: float = 1e-12) -> bool:
    return all(
        np.allclose(getattr(a, f), getattr(b, f), rtol=0.0, atol=atol)
        for f in ('position', 'rotation', 'twist', 'acceleration')
    )
