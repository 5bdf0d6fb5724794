"""What the live view costs the loop: the composed lockstep graph's ticks per second with the
``foxglove`` node off, on without a client, and on with a WebSocket client subscribed to the
topics a Foxglove layout shows.

    .venv/bin/python bench/bench_live_view.py [--runs 3] [--seconds 6] [--quick]
                                              [--realtime RATE]

Each run is ``bringup --layout composed --set '*:timing.mode=lockstep'`` on the demo program
with recording on (the plant's wall time between its 'loop closed' and 'loop: {' log lines
gives the rate); ``--with foxglove`` adds the live view, a process of its own. The client
(``tests/foxglove_client.py``) subscribes as soon as the topics are advertised and reads until
the graph ends; its row says how many messages it received. The three configurations run
interleaved (off, idle, client, off, ...) so that a change in the machine's load hits them
alike; the table gives every run and the median, and the ratio of medians to "off".

Where the time goes (``psutil``, sampled every 50 ms, interpolated to the loop's start and end):
the CPU the graph's own process spends per tick (the loop: in the composed layout every loop
node's thread and its DDS threads), the live view process's CPU and the client's, as a share of
one core over the loop's wall time. On this 2-core VM the loop runs as fast as a core allows in
lockstep, so whatever else runs (the live view, its client, other users) slows it through the
shared cores even when the loop's own work per tick is unchanged.

``--realtime 500`` runs the loop on the wall clock at that rate instead (as a user watching a
machine would): the rows then compare deadline misses and the loop latency p99.
"""

from __future__ import annotations

import argparse
import bisect
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench_loop import PROGRAM, CpuMeter, Outcome, _env, _finish, _reap, _start, _wait

from hexapod_kinematics.progress import Progress

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))
from foxglove_client import FoxgloveClient  # noqa: E402

NS = '/hexapod'
SUBSCRIBED = (
    f'{NS}/legs/joint_states',
    f'{NS}/legs/effort_command',
    f'{NS}/platform/pose_estimate',
    f'{NS}/platform/pose_truth',
    f'{NS}/platform/reference_safe',
    f'{NS}/visualization/markers',
    f'{NS}/guard/state',
    '/diagnostics',
)
"""What the layout's panels subscribe to (config/foxglove/hexapod.json)."""
CONFIGS = ('off', 'on, no client', 'on, client')
_URL = re.compile(r'live view on (ws://[\d.]+:\d+)')


class CpuSampler(threading.Thread):
    """CPU seconds (user + system) of the graph's process, of the live view's process (a child
    of it) and of this process (the client), sampled with wall times until ``proc`` ends."""

    def __init__(self, proc):
        super().__init__(daemon=True)
        self.proc = proc
        self.samples: list[tuple[float, float, float, float]] = []

    def run(self) -> None:
        import psutil

        me = psutil.Process()
        try:
            graph = psutil.Process(self.proc.pid)
        except psutil.Error:
            return
        live = None
        while self.proc.poll() is None:
            try:
                if live is None:
                    live = next(
                        (c for c in graph.children() if 'foxglove' in ' '.join(c.cmdline())),
                        None,
                    )
                g = graph.cpu_times()
                f = live.cpu_times() if live is not None else None
            except psutil.Error:
                break
            m = me.cpu_times()
            self.samples.append(
                (
                    time.time(),
                    g.user + g.system,
                    (f.user + f.system) if f is not None else 0.0,
                    m.user + m.system,
                )
            )
            time.sleep(0.05)

    def between(self, t0: float, t1: float) -> tuple[float, float, float] | None:
        """CPU s (graph, live view, client) spent between wall times t0 and t1."""
        times = [x[0] for x in self.samples]
        if len(times) < 2 or t0 < times[0] or t1 > times[-1]:
            return None

        def at(t):
            i = min(max(bisect.bisect_left(times, t), 1), len(times) - 1)
            (ta, *a), (tb, *b) = self.samples[i - 1], self.samples[i]
            w = (t - ta) / (tb - ta) if tb > ta else 0.0
            return [x + w * (y - x) for x, y in zip(a, b, strict=True)]

        start, end = at(t0), at(t1)
        return tuple(e - s for s, e in zip(start, end, strict=True))


class Watcher(threading.Thread):
    """A Foxglove client of the run whose output goes to ``out``: subscribes to ``SUBSCRIBED``
    once advertised, reads until the graph ends."""

    def __init__(self, out: Path, proc):
        super().__init__(daemon=True)
        self.out, self.proc = out, proc
        self.received = 0
        self.subscribed_at: float | None = None
        self.error = ''

    def run(self) -> None:
        try:
            url = None
            while url is None and self.proc.poll() is None:
                m = _URL.search(self.out.read_text(errors='replace'))
                url = m.group(1) if m else time.sleep(0.05)
            if url is None:
                return
            with FoxgloveClient(url) as client:
                channels = client.wait_for_channels(SUBSCRIBED, 60.0)
                client.subscribe({i: channels[t]['id'] for i, t in enumerate(SUBSCRIBED)})
                self.subscribed_at = time.time()
                client.pump_until(lambda: self.proc.poll() is not None, 600.0)
                self.received = len(client.messages)
        except Exception as exc:  # reported in the table, the run goes on
            self.error = f'{type(exc).__name__}: {exc}'


def live_run(config: str, seconds: float, realtime: float = 0.0):
    """One run: (outcome, the client or None, CPU s (graph, live view, client) during the loop
    or None)."""
    from hexapod_kinematics.ros.domain import private_domain

    outcome = Outcome(config)
    watcher = None
    with tempfile.TemporaryDirectory(prefix='bench-live-') as tmp, private_domain() as domain:
        tmp = Path(tmp)
        summary, out = tmp / 'summary.json', tmp / 'output.txt'
        argv = [sys.executable, '-m', 'hexapod_control.bringup', '--layout', 'composed']
        sets = [
            f'*:timing.mode={"realtime" if realtime else "lockstep"}',
            f'plant:timing.duration={seconds:g}',
            f'plant:plant.summary_path={summary}',
            f'plant:recording.path={tmp / "run.mcap"}',
            f'trajectory:trajectory.program={PROGRAM}',
        ]
        if realtime:
            sets.append(f'*:timing.rate={realtime:g}')
        if config != 'off':
            argv += ['--with', 'foxglove']
            sets += ['foxglove:foxglove.port=0', 'foxglove:foxglove.discovery_period=0.2']
        for s in sets:
            argv += ['--set', s]
        t0, meter = time.monotonic(), CpuMeter()
        proc = _start(argv, _env(domain), out)
        sampler = CpuSampler(proc)
        sampler.start()
        if config == 'on, client':
            watcher = Watcher(out, proc)
            watcher.start()
        try:
            code = _wait(proc, 150 + 10 * seconds)
        finally:
            _reap(proc)
        if watcher is not None:
            watcher.join(10.0)
        sampler.join(5.0)
        outcome.wall_s = time.monotonic() - t0
        outcome.other_cpu, outcome.steal = meter.stop()
        _finish(outcome, code, out, summary)
        text = out.read_text(errors='replace')
        closed, ended = _plant_time(text, 'loop closed'), _plant_time(text, 'loop: {')
        late = watcher is not None and watcher.subscribed_at is not None
        if late and closed is not None and watcher.subscribed_at > closed:
            outcome.error = 'the client subscribed after the loop had started'
        cpu = sampler.between(closed, ended) if closed and ended else None
    return outcome, watcher, cpu


def _plant_time(text: str, message: str) -> float | None:
    """The wall time (s since the epoch) of the plant's first log line starting so."""
    m = re.search(r'\[(\d+\.\d+)\] \[[\w.]*plant\]: ' + re.escape(message), text)
    return float(m.group(1)) if m else None


def _median(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float('nan')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--runs', type=int, default=3, help='runs of each configuration')
    p.add_argument('--seconds', type=float, default=6.0, help='sim time of each run')
    p.add_argument('--quick', action='store_true', help='2 runs of 3 s each')
    p.add_argument('--realtime', type=float, default=0.0, help='realtime at this rate, Hz')
    opts = p.parse_args(argv)
    runs, seconds = (2, 3.0) if opts.quick else (opts.runs, opts.seconds)
    results: dict[str, list[dict]] = {c: [] for c in CONFIGS}
    notes: dict[str, list[str]] = {c: [] for c in CONFIGS}
    progress = Progress('bench_live_view', runs * len(CONFIGS), 'runs')
    for k in range(runs):
        for config in CONFIGS:
            o, watcher, cpu = live_run(config, seconds, opts.realtime)
            s = o.summary or {}
            if o.ok and s.get('ticks') and o.loop_wall_s:
                r = {
                    'rate': s['ticks'] / o.loop_wall_s,
                    'misses': 100 * s.get('miss_rate', 0.0),
                    'p99': s.get('latency_p99_us'),
                    'graph_us': cpu[0] / s['ticks'] * 1e6 if cpu else None,
                    'live': 100 * cpu[1] / o.loop_wall_s if cpu else None,
                    'client': 100 * cpu[2] / o.loop_wall_s if cpu else None,
                    'other': o.other_cpu,
                }
                results[config].append(r)
                done = f'{r["rate"]:.0f} ticks/s, {r["misses"]:.2f} % misses'
            else:
                notes[config].append(f'run {k + 1}: {o.error}')
                done = f'failed: {o.error}'
            if watcher is not None:
                notes[config].append(
                    f'run {k + 1}: {watcher.received} messages received'
                    + (f' ({watcher.error})' if watcher.error else '')
                )
            progress.advance(detail=f'run {k + 1}, {config}: {done}')
    progress.close()
    mode = f'realtime {opts.realtime:g} Hz' if opts.realtime else 'lockstep 1 kHz'
    print(
        f'live view cost: composed {mode}, demo program, recording on, {seconds:g} s of sim '
        f'time per run, {runs} runs each (interleaved); medians'
    )
    base = _median(r['rate'] for r in results['off'])
    print(
        f'{"configuration":<15} {"ticks/s":>8} {"x off":>6} {"misses %":>9} {"p99 us":>7} '
        f'{"graph us/tick":>13} {"live view %":>11} {"client %":>8} {"other":>6}'
    )
    for config in CONFIGS:
        r = results[config]

        def med(key, rows=r):
            return _median(x[key] for x in rows)

        print(
            f'{config:<15} {med("rate"):>8.0f} {med("rate") / base:>6.3f} {med("misses"):>9.2f} '
            f'{med("p99"):>7.0f} {med("graph_us"):>13.0f} {med("live"):>11.1f} '
            f'{med("client"):>8.1f} {med("other"):>6.2f}'
        )
    print(
        'graph us/tick: CPU of the graph process per tick; live view % / client %: CPU of '
        'the foxglove process / of this\nprocess (the client, and the sampler) in % of one '
        'core over the loop; other: cores busy elsewhere on the host.'
    )
    for config in CONFIGS:
        each = ', '.join(f'{x["rate"]:.0f}' for x in results[config]) or '-'
        print(f'  {config}: ticks/s of each run: {each}')
        for note in notes[config]:
            print(f'  {config}: {note}')
    return 0 if all(results[c] for c in CONFIGS) else 1


if __name__ == '__main__':
    sys.exit(main())
