"""Where the loop thread's time goes, measured in the running graph: CPU per callback.

``HEXAPOD_PROFILE=out.json`` (read by ``executor.run_graph``) wraps every subscription, timer and
service callback of the process's nodes with a thread-CPU clock and writes, at shutdown, each
callback's count, CPU time and longest call, the process's loop-thread CPU while the graph ran,
the ticks the plant published (when it is in this process), and the slow calls: every call that
took longer than ``$HEXAPOD_PROFILE_SLOW_US`` (default 2000 µs) of wall time, with its CPU time
and the sim time it ran at (the first ``SLOW_KEPT``). Thread CPU, not wall time, for the totals:
on a shared VM it counts what this thread did, not what the other processes made it wait for;
a slow call with little CPU was preempted, one with as much CPU as wall time did the work.

A node may also name methods of its own in ``PROFILED_METHODS`` (the plant: the tick work its
scheduler does outside any callback); they are listed as ``'node method()'``, and when one runs
inside a callback (the plant's ``step()`` in its command callback) it is counted in both.

The wrapper itself costs about 1 µs per callback (two clock pairs): profile runs are for shares
and before/after comparisons, not for the absolute loop rate.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from pathlib import Path

ENV = 'HEXAPOD_PROFILE'
SLOW_ENV = 'HEXAPOD_PROFILE_SLOW_US'
SLOW_KEPT = 2000
_cpu = time.thread_time_ns
_wall = time.perf_counter_ns


class CallbackProfile:
    """Per-callback count and thread-CPU ns of some nodes' callbacks, and the slow calls."""

    def __init__(self, slow_ns: int = 2_000_000):
        self.entries: dict[str, list[int]] = {}  # 'node topic' -> [count, cpu_ns, max_cpu_ns]
        self.slow: list[tuple[int, str, int, int]] = []  # (sim_ns, key, wall_ns, cpu_ns)
        self.slow_ns = int(slow_ns)
        self.sim_time = lambda: -1  # the plant's sim time, when it is in this process
        self._loop_cpu0 = _cpu()
        self._wall0 = time.monotonic_ns()
        self._stopped: tuple[int, int] | None = None

    @classmethod
    def from_environment(cls, nodes: Iterable) -> CallbackProfile | None:
        """A profile of ``nodes`` when ``$HEXAPOD_PROFILE`` names an output file, else None."""
        if not os.environ.get(ENV):
            return None
        profile = cls(int(float(os.environ.get(SLOW_ENV, '2000')) * 1000))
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
        for method in getattr(node, 'PROFILED_METHODS', ()):  # work outside callbacks (the plant)
            setattr(node, method, self._wrap(f'{name} {method}()', getattr(node, method)))
        if hasattr(node, 'sim_time_ns'):
            self.sim_time = lambda: node.sim_time_ns

    def _wrap(self, key: str, callback):
        entry = self.entries.setdefault(key, [0, 0, 0])
        slow = self.slow

        def profiled(*args):
            t = _cpu()
            w = _wall()
            try:
                return callback(*args)
            finally:
                dt = _cpu() - t
                dw = _wall() - w
                entry[0] += 1
                entry[1] += dt
                if dt > entry[2]:
                    entry[2] = dt
                if dw > self.slow_ns and len(slow) < SLOW_KEPT:
                    slow.append((self.sim_time(), key, dw, dt))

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
            'callbacks': {
                k: {'count': c, 'cpu_ns': ns, 'max_cpu_ns': top}
                for k, (c, ns, top) in self.entries.items()
            },
            'slow_calls': [
                {'sim_ns': s, 'callback': k, 'wall_ns': w, 'cpu_ns': c} for s, k, w, c in self.slow
            ],
        }
        if path.suffix != '.json':  # a directory: one file per process
            path.mkdir(parents=True, exist_ok=True)
            path = path / f'profile-{os.getpid()}.json'
        path.write_text(json.dumps(data, indent=1))
        return path
