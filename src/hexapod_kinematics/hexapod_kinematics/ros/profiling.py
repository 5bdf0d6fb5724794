"""Where the loop thread's time goes, measured in the running graph: CPU per callback.

``HEXAPOD_PROFILE=out.json`` (read by ``executor.run_graph``) wraps every subscription, timer and
service callback of the process's nodes with a thread-CPU clock and writes, at shutdown, each
callback's count and CPU time, the process's loop-thread CPU while the graph ran, and the ticks
the plant published (when it is in this process). Thread CPU, not wall time: on a shared VM it
counts what this thread did, not what the other processes made it wait for.

The wrapper itself costs about 1 µs per callback (two ``thread_time_ns`` calls): profile runs
are for shares and before/after comparisons, not for the absolute loop rate.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from pathlib import Path

ENV = 'HEXAPOD_PROFILE'
_cpu = time.thread_time_ns


class CallbackProfile:
    """Per-callback count and thread-CPU ns of some nodes' callbacks."""

    def __init__(self):
        self.entries: dict[str, list[int]] = {}  # 'node topic' -> [count, cpu_ns]
        self._loop_cpu0 = _cpu()
        self._wall0 = time.monotonic_ns()
        self._stopped: tuple[int, int] | None = None

    @classmethod
    def from_environment(cls, nodes: Iterable) -> CallbackProfile | None:
        """A profile of ``nodes`` when ``$HEXAPOD_PROFILE`` names an output file, else None."""
        if not os.environ.get(ENV):
            return None
        profile = cls()
        for node in nodes:
            profile.attach(node)
        return profile

    def attach(self, node) -> None:
        name = node.get_name()
        for sub in node.subscriptions:
            sub.callback = self._wrap(f'{name} {sub.topic_name}', sub.callback)
        for timer in node.timers:
            timer.callback = self._wrap(f'{name} timer', timer.callback)
        for srv in node.services:
            srv.callback = self._wrap(f'{name} service {srv.srv_name}', srv.callback)

    def _wrap(self, key: str, callback):
        entry = self.entries.setdefault(key, [0, 0])

        def profiled(*args):
            t = _cpu()
            try:
                return callback(*args)
            finally:
                entry[0] += 1
                entry[1] += _cpu() - t

        return profiled

    def stop(self) -> None:
        """The loop has ended: its thread CPU and wall time are taken now (not the shutdown's)."""
        if self._stopped is None:
            self._stopped = (_cpu() - self._loop_cpu0, time.monotonic_ns() - self._wall0)

    def write(self, path: str | os.PathLike | None = None, ticks: int | None = None) -> Path:
        """Write the profile (JSON) to ``path`` (default ``$HEXAPOD_PROFILE``)."""
        self.stop()
        path = Path(path or os.environ[ENV])
        cpu_ns, wall_ns = self._stopped
        data = {
            'pid': os.getpid(),
            'loop_thread_cpu_ns': cpu_ns,
            'wall_ns': wall_ns,
            'ticks': ticks,
            'callbacks': {k: {'count': c, 'cpu_ns': ns} for k, (c, ns) in self.entries.items()},
        }
        if path.suffix != '.json':  # a directory: one file per process
            path.mkdir(parents=True, exist_ok=True)
            path = path / f'profile-{os.getpid()}.json'
        path.write_text(json.dumps(data, indent=1))
        return path
