"""What bringup does when a process of the graph exits: the failure policy, no ROS, no processes.

Like ``ros2 launch``'s ``respawn`` (and ros2_control's hardware error states), a loop node that
dies is a fault of that node, not of the machine:

- the platform is held by what is left of the loop (the controller's watchdog holds the legs when
  its estimate or reference stops; the plant brakes when commands stop for
  ``plant.command_timeout``), whatever bringup does;
- without respawn the graph is stopped cleanly (every other node asked to exit, the log
  finalised) and bringup exits 1 naming the node and how it died;
- with respawn that process is started again after ``delay_s``, at most ``max_respawns`` times
  (a node that keeps dying stops the graph), and rejoins the running loop;
- the process that drives time (the plant) is never respawned: it is the graph's clock, and a new
  one would start time again at 0 under nodes that have seen later ticks. Its normal end (its
  ``timing.duration``) ends the graph with its exit code.

``Supervisor.exited`` turns one exit into a ``Decision``; ``Supervisor.due`` says which respawns
are due at a time. Times are seconds of any monotonic clock, passed in.
"""

from __future__ import annotations

import dataclasses
import signal

RESPAWN, STOP, END = 'respawn', 'stop', 'end'


def describe_exit(code: int) -> str:
    """'exited with code 3' / 'killed by SIGKILL' for a ``Popen.returncode``."""
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    if code == 2:
        return 'exited with code 2 (a configuration error, named above)'
    return f'exited with code {code}'


@dataclasses.dataclass(frozen=True)
class Decision:
    """What to do about one exit: ``action`` is ``respawn`` (at ``at``), ``stop`` (a failure: stop
    the graph, exit code ``code``) or ``end`` (the clock ended: stop the graph, exit ``code``);
    ``message`` says so for the operator."""

    action: str
    message: str
    code: int = 0
    at: float = 0.0


class Supervisor:
    """The failure policy over the graph's processes (module docstring)."""

    def __init__(
        self,
        clock_processes,
        respawn: bool = False,
        max_respawns: int = 5,
        delay_s: float = 0.5,
    ):
        if max_respawns < 0 or not delay_s >= 0.0:
            raise ValueError('max_respawns and delay_s must be >= 0')
        self.clock_processes = frozenset(clock_processes)
        self.respawn = bool(respawn)
        self.max_respawns = int(max_respawns)
        self.delay_s = float(delay_s)
        self.respawns: dict[str, int] = {}
        self.pending: dict[str, float] = {}

    def exited(self, name: str, code: int, now: float) -> Decision:
        """Process ``name`` exited with ``code`` (a ``Popen.returncode``) at ``now``, while the
        graph was running (exits during a requested stop are not faults)."""
        how = describe_exit(code)
        if name in self.clock_processes:
            if code == 0:
                return Decision(END, f'{name} ended: stopping the graph', 0)
            why = " (it is the graph's clock: never respawned)" if self.respawn else ''
            return Decision(
                STOP, f'{name} {how}; stopping the graph{why}', code if code > 0 else 1
            )
        done = self.respawns.get(name, 0)
        if not self.respawn:
            return Decision(
                STOP, f'node {name} {how}; stopping the graph (--respawn restarts it)', 1
            )
        if done >= self.max_respawns:
            return Decision(
                STOP,
                f'node {name} {how} after {done} respawns (--respawn-max {self.max_respawns}); '
                'stopping the graph',
                1,
            )
        self.respawns[name] = done + 1
        at = now + self.delay_s
        self.pending[name] = at
        return Decision(
            RESPAWN,
            f'node {name} {how}; respawning it in {self.delay_s:g} s '
            f'({done + 1} of {self.max_respawns})',
            0,
            at,
        )

    def due(self, now: float) -> list[str]:
        """The processes whose respawn is due at ``now`` (each returned once)."""
        ready = [n for n, at in self.pending.items() if at <= now]
        for n in ready:
            del self.pending[n]
        return ready
