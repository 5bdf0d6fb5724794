"""The whole node graph's loop over DDS, run as users run it: realtime misses and latency per
layout (every repeat listed, the worst counted), the highest rate each layout sustains and
overload at twice it, the lockstep rate against a bare relay chain, CPU per tick of every node
before and after issue 10's work, and what recording costs the plant's loop thread.

    .venv/bin/python bench/bench_loop.py [--quick] [--repeats 5] [--seconds 30]
        [--only realtime,search,overload,lockstep,cpu,recording,probe]

Every graph run is ``bringup --layout composed|processes|split --set '*:timing.mode=...'
--set '*:timing.rate=R' --set plant:timing.duration=S --set
trajectory:trajectory.program=demo_program.yaml``, recording on to a temp file unless a row says
otherwise, in a subprocess on a fresh private ROS domain with LOCALHOST discovery
(``hexapod_kinematics.ros.domain``). The numbers are the plant's own loop statistics, from its
summary JSON (``plant:plant.summary_path``, written when ``timing.duration`` ends;
``hexapod_sim.loop_stats``): latency = measurement k published -> the command answering it
received; a tick is **missed** when that command had not arrived when tick k+1 was due (or the
plant overslept the tick); ``fault`` and ``brake engagements`` are the plant's (an end stop, or
commands that stopped).

Rows (``--only`` takes these names):

- ``realtime``: composed 1 kHz (target: p99 <= 0.6 ms and <= 0.5 % misses outside stalls),
  split 1 kHz (p99 <= 0.8 ms, <= 1 %), 500 Hz composed, processes and split (<= 0.2 %); each
  ``--repeats`` runs of ``--seconds`` s (5 x 30 s; ``--quick``: 2 x 6 s), the repeats of all five
  rows interleaved round-robin so that the machine's mood of the hour falls on every row alike.
  Every repeat is listed; a row meets its target only if **every** repeat does, ran to its end,
  and had no fault and no brake engagement (the worst repeat is the row's number).
- ``search``: the highest rate of ``LADDER`` each layout sustains with <= 1 % misses outside
  stalls, no fault and no brake: from 1 kHz up while it holds, else down until it does. A rate the
  ``realtime`` rows measured counts by its worst repeat; other rates are one run of
  ``--seconds``/3 s.
- ``overload``: realtime at twice each layout's highest sustained rate (``--quick``: composed
  only), 20 s: target p50 <= 2 periods, no fault, no brake engagement; misses, and the tracking
  error (``hexapod_sim.report.compute_metrics`` on the run's MCAP: reference_safe against the
  plant's truth, matched by stamp) next to the nominal one of the lockstep run, so a reader sees
  whether it degrades or collapses.
- ``lockstep``: composed lockstep, recording on, 10 s of sim time: ticks per second of wall time
  and µs a tick (wall time from the plant's log lines: ``loop closed: running`` after the start
  handshake to ``loop: {`` at the end; node start-up is not counted), against the bare relay
  chain (``bench/relay_chain.py``: a plant and relays in one process, raw CDR, as many messages a
  tick as the graph published per tick in its own recording); 3 runs of each, interleaved,
  medians. Target: >= 2,500 ticks/s and <= 2.5x the chain's tick.
- ``cpu``: the ``processes`` layout in lockstep for 5,000 ticks (recording on, demo program),
  this tree and the baseline commit ``BASELINE`` (main before issue 10's work, extracted with
  ``git archive`` into ``bench/.build/tree-<commit>``, run with its own ``src`` first on
  PYTHONPATH and its own ``config/``, same venv): the CPU each node process used between the
  plant's ``loop closed`` and ``loop: {`` log lines (the sum over its threads, DDS's included,
  of /proc/<pid>/task/<tid>/schedstat), per tick; the processes are the bringup's descendants,
  named from their command lines (one a node starts, e.g. the plant's log writer, is listed under
  that node). One run of each tree.
- ``recording``: composed lockstep, 10 s of sim time, recording on and off interleaved (3 each):
  the CPU of the plant's loop thread (the process's main thread, which runs the plant's loop and
  the executor: /proc/<pid>/task/<pid>/schedstat, ns) per tick over the same window, and the
  whole process's. Target: on - off <= 20 µs a tick (median of the pairs' differences).
- ``probe``: the plant node alone (RK4, recording off) against a gravity-compensation probe in
  one process on one EventsExecutor, lockstep: the plant node's own cost per tick over DDS.

Caveats: a shared, noisy 2-core VM; other engineers' runs share it. Each run reports ``other``,
the cores busy outside the run (the host's busy time minus this process tree's) and the load
average is printed at the start and the end: read the numbers with them. The VM loses ticks to
stalls whatever runs, so misses are counted twice: in total and **outside stalls**. A stall is a
gap >= 5 ms in the plant's loop during which its thread got less than half the gap of CPU (the
VM or the scheduler did not run it); a miss whose tick overlaps a stall is "in a stall". A gap in
which the plant thread was busy (our own long callback) is not a stall and counts against us. The
CPU windows are read by polling the plant's log every few ms, so each end of a window is a few
ms off (a few ticks of 5,000). Why not ``HEXAPOD_PROFILE``'s ``loop_thread_cpu_ns`` for the
recording row: it counts from the profile's creation, before the start handshake and the first
calls' JIT dispatch (seconds of CPU on this VM: 4.7 ms a tick over a 3 s run).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hexapod_kinematics.progress import Progress

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
BUILD = HERE / '.build'
PRESET = 'inria_left_hand'
PROGRAM = 'demo_program.yaml'
NAMESPACE = 'hexapod'
LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'
PACKAGES = ('hexapod_kinematics', 'hexapod_sim', 'hexapod_control')
NODES = ('dk_observer', 'controller', 'ik', 'guard', 'trajectory', 'plant')
BASELINE = '98ac02e'
"""Main before issue 10's work (the loop as the issue measured it)."""
LADDER = (250, 333, 500, 750, 1000, 1500, 2000, 3000, 4000, 5000)
SUSTAINED_MAX_OUT = 0.01
ROWS = ('realtime', 'search', 'overload', 'lockstep', 'cpu', 'recording', 'probe')
_LOG_LINE = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] \[[\w.]*plant\]: (.*)$')
_CLK = os.sysconf('SC_CLK_TCK')


@dataclasses.dataclass(frozen=True)
class RealtimeTarget:
    layout: str
    rate: float
    max_out: float  # misses outside stalls, fraction of ticks
    max_p99_us: float | None = None

    @property
    def name(self) -> str:
        return f'realtime {self.layout} {self.rate:g} Hz'

    @property
    def text(self) -> str:
        p99 = f'p99 <= {self.max_p99_us:g} µs, ' if self.max_p99_us else ''
        return f'{p99}<= {100 * self.max_out:g} % out, every repeat'


REALTIME = (
    RealtimeTarget('composed', 1000, 0.005, 600),
    RealtimeTarget('split', 1000, 0.01, 800),
    RealtimeTarget('composed', 500, 0.002),
    RealtimeTarget('processes', 500, 0.002),
    RealtimeTarget('split', 500, 0.002),
)
LOCKSTEP_MIN_TICKS_PER_S = 2500
LOCKSTEP_MAX_CHAIN_RATIO = 2.5
RECORDING_MAX_US = 20.0


RUNS = Progress('bench_loop', enabled=False)
"""The runs' progress bar (``main`` sets the real one); every run also writes two lines."""


def _progress(msg: str, done: bool = False) -> None:
    RUNS.write(f'[bench_loop] {msg}')
    if done:
        RUNS.advance(detail=msg.strip())


# --- processes and their CPU --------------------------------------------------------------------


class CpuMeter:
    """CPU the rest of the machine used while a run went on: the host's busy time (/proc/stat,
    kernel included) minus this process's and its reaped children's; and the VM's steal time."""

    def __init__(self):
        self.start = self._read()

    @staticmethod
    def _read() -> tuple[float, float, float, float]:
        try:
            with open('/proc/stat') as f:
                v = [int(x) for x in f.readline().split()[1:9]]
            busy, steal = (v[0] + v[1] + v[2] + v[5] + v[6]) / _CLK, v[7] / _CLK
        except (OSError, ValueError, IndexError):
            busy = steal = float('nan')
        own = 0.0
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
            r = resource.getrusage(who)
            own += r.ru_utime + r.ru_stime
        return time.monotonic(), busy, steal, own

    def stop(self) -> tuple[float, float]:
        """(cores busy outside this run, cores stolen by the hypervisor), averaged."""
        end = self._read()
        wall, busy, steal, own = (b - a for a, b in zip(self.start, end, strict=True))
        return max(0.0, (busy - own) / wall), steal / wall


def _stat_fields(pid: int | str, task: str = '') -> list[str] | None:
    """The fields of /proc/<pid>[/task/<tid>]/stat after the command name (field 3 on)."""
    path = f'/proc/{pid}/task/{task}/stat' if task else f'/proc/{pid}/stat'
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    return text[text.rindex(')') + 2 :].split()


def descendants(root: int) -> dict[int, int]:
    """``root`` and every live process below it, each with its parent's pid (a walk of /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            fields = _stat_fields(entry)
            if fields is not None:
                children.setdefault(int(fields[1]), []).append(int(entry))
    out, todo = {root: 0}, [root]
    while todo:
        pid = todo.pop()
        for child in children.get(pid, ()):
            out[child] = pid
            todo.append(child)
    return out


def process_name(argv: list[str]) -> str:
    """What a graph process runs, from its command line: a node's name (its console script or
    ``-m`` module), ``stack (a,b,...)`` for a composed group, ``bringup`` for the launcher,
    else the ``-m`` module or the script's name."""
    for arg in argv[:2]:
        if Path(arg).name in NODES:
            return Path(arg).name
    if '-m' in argv[:-1]:
        module = argv[argv.index('-m') + 1]
        if module.endswith('.bringup'):
            if '--nodes' in argv[:-1]:
                return f'stack ({argv[argv.index("--nodes") + 1]})'
            return 'bringup'
        return module.rsplit('.', 1)[-1] if module.rsplit('.', 1)[-1] in NODES else module
    if len(argv) > 1 and not argv[1].startswith('-'):
        return Path(argv[1]).name  # python script.py
    return Path(argv[0]).name if argv else '?'


def _graph_process(name: str) -> bool:
    return name in NODES or name == 'bringup' or name.startswith('stack (')


def _cmdline(pid: int) -> list[str]:
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return [a.decode(errors='replace') for a in f.read().split(b'\0') if a]
    except OSError:
        return []


def thread_cpu_ns(pid: int, tid: int) -> int | None:
    """CPU time of one thread, ns: /proc/<pid>/task/<tid>/schedstat (exact), else its stat's
    utime + stime (clock ticks)."""
    try:
        with open(f'/proc/{pid}/task/{tid}/schedstat') as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        fields = _stat_fields(pid, str(tid))
        if fields is None:
            return None
        return (int(fields[11]) + int(fields[12])) * 1_000_000_000 // _CLK


def process_cpu_ns(pid: int) -> int | None:
    """CPU time of a whole process, ns: the sum over its live threads (DDS's included)."""
    try:
        tids = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
    except OSError:
        return None
    return sum(thread_cpu_ns(pid, tid) or 0 for tid in tids)


@dataclasses.dataclass
class CpuSnapshot:
    """CPU of a process tree at one instant: per pid (name, process ns, main thread ns)."""

    at: float
    procs: dict[int, tuple[str, int, int]]

    @classmethod
    def take(cls, root: int, names: dict[int, str] | None = None) -> CpuSnapshot:
        """The CPU of ``root``'s process tree; ``names``: the processes of an earlier snapshot
        (the tree is walked only when not given). A process that is no graph node is named
        after the nearest one above it (``plant: hexapod_sim.mcap_log.sink``)."""
        if names is None:
            tree = descendants(root)
            names = {pid: process_name(_cmdline(pid)) for pid in tree}
            for pid in tree:
                up = tree[pid]
                while up in tree and not _graph_process(names[up]):
                    up = tree[up]
                if not _graph_process(names[pid]) and up in tree:
                    names[pid] = f'{names[up]}: {names[pid]}'
        procs = {}
        for pid, name in names.items():
            total, main = process_cpu_ns(pid), thread_cpu_ns(pid, pid)
            if total is not None and main is not None:
                procs[pid] = (name, total, main)
        return cls(time.monotonic(), procs)


def cpu_window(start: CpuSnapshot, end: CpuSnapshot) -> dict[str, dict[str, int]]:
    """CPU used between two snapshots, per process name: {'process_ns', 'main_thread_ns'}.
    Raises RuntimeError when a process of ``start`` was gone at ``end``."""
    out: dict[str, dict[str, int]] = {}
    for pid, (name, total, main) in start.procs.items():
        if pid not in end.procs:
            raise RuntimeError(f'{name} (pid {pid}) ended before its CPU was read')
        entry = out.setdefault(name, {'process_ns': 0, 'main_thread_ns': 0})
        entry['process_ns'] += end.procs[pid][1] - total
        entry['main_thread_ns'] += end.procs[pid][2] - main
    return out


# --- running a graph ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Tree:
    """A source tree to run the graph from: this checkout (``root`` None: the venv's editable
    install), or a commit extracted by ``git archive`` (its src/ first on PYTHONPATH; its
    config/ is found next to its src/, ``geometry.repository_config_dir``)."""

    name: str
    root: Path | None = None

    def env(self, base: dict[str, str]) -> dict[str, str]:
        if self.root is None:
            return base
        env = dict(base)
        paths = [str(self.root / 'src' / p) for p in PACKAGES]
        if env.get('PYTHONPATH'):
            paths.append(env['PYTHONPATH'])
        env['PYTHONPATH'] = os.pathsep.join(paths)
        env.pop('HEXAPOD_CONFIG_DIR', None)
        return env

    @property
    def cwd(self) -> Path:
        return self.root or REPO


CURRENT = Tree('this tree')


def extract_tree(commit: str) -> Tree:
    """``commit``'s src/ and config/ in ``bench/.build/tree-<commit>`` (kept: its numba caches
    survive to the next bench). Raises RuntimeError with git's message when it cannot."""
    root = BUILD / f'tree-{commit}'
    if not (root / 'src').is_dir():
        BUILD.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f'tree-{commit}-', dir=BUILD))
        try:
            archive = subprocess.run(
                ['git', '-C', str(REPO), 'archive', commit, 'src', 'config'],
                capture_output=True,
                check=False,
            )
            if archive.returncode != 0:
                raise RuntimeError(f'git archive {commit}: {archive.stderr.decode().strip()}')
            subprocess.run(['tar', '-x', '-C', str(tmp)], input=archive.stdout, check=True)
            shutil.rmtree(root, ignore_errors=True)
            tmp.rename(root)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return Tree(f'{commit}', root)


@dataclasses.dataclass
class Outcome:
    """One run: the plant's summary, or why there is none."""

    label: str
    summary: dict | None = None
    loop_wall_s: float | None = None  # from the plant's log lines
    wall_s: float = 0.0  # the whole subprocess, start-up included
    other_cpu: float = float('nan')  # cores busy outside the run (CpuMeter)
    steal: float = float('nan')
    error: str | None = None
    tail: str = ''
    cpu: dict[str, dict[str, int]] | None = None  # per process name, over the loop window
    metrics: dict | None = None  # report.compute_metrics of the recording
    messages_per_tick: int | None = None  # per-tick topics of the recording

    @property
    def ok(self) -> bool:
        return self.summary is not None and self.error is None

    @property
    def ticks_per_s(self) -> float | None:
        if not self.ok or not self.loop_wall_s:
            return None
        return self.summary['ticks'] / self.loop_wall_s

    def problems(self) -> list[str]:
        """Why this run is no valid sample of the loop: failed, a fault, the brake."""
        if not self.ok:
            return [f'failed: {self.error}']
        s, out = self.summary, []
        if s.get('fault'):
            out.append(f'fault: {s["fault"]}'[:100])
        if s.get('brake_engagements'):
            out.append(f'braked {s["brake_engagements"]}x')
        return out


def _env(domain: int) -> dict[str, str]:
    from hexapod_kinematics.ros.domain import domain_env

    env = domain_env(domain)
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def _reap(proc: subprocess.Popen, grace: float = 15.0) -> None:
    """SIGINT the process group, then SIGKILL it after ``grace`` s."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _start(argv: list[str], env: dict, out: Path, cwd: Path | None = None) -> subprocess.Popen:
    with open(out, 'wb') as f:
        return subprocess.Popen(
            argv, env=env, cwd=cwd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True
        )


def _tail(path: Path, lines: int = 10) -> str:
    try:
        text = path.read_text(errors='replace')
    except OSError:
        return ''
    kept = [x for x in text.strip().splitlines() if 'leaked' not in x]  # nanobind's exit noise
    return '\n'.join(kept[-lines:])


def _plant_mark(line: str) -> tuple[str, float] | None:
    """('start', wall-clock stamp) for the plant's 'loop closed' log line (the start handshake
    is over), ('end', stamp) for its final 'loop: {' line, else None."""
    m = _LOG_LINE.match(line.strip())
    if m and m.group(2).startswith('loop closed:'):
        return 'start', float(m.group(1))
    if m and m.group(2).startswith('loop: {'):
        return 'end', float(m.group(1))
    return None


def _loop_wall(output: str) -> float | None:
    """Wall seconds between the plant's 'loop closed' and final 'loop: {' log lines."""
    marks = dict(filter(None, map(_plant_mark, output.splitlines())))
    if 'start' not in marks or marks.get('end', 0.0) <= marks['start']:
        return None
    return marks['end'] - marks['start']


class _LogWatch:
    """New complete lines of a growing output file."""

    def __init__(self, path: Path):
        self.path, self.pos, self.rest = path, 0, b''

    def lines(self) -> list[str]:
        try:
            with open(self.path, 'rb') as f:
                f.seek(self.pos)
                data = f.read()
        except OSError:
            return []
        self.pos += len(data)
        *done, self.rest = (self.rest + data).split(b'\n')
        return [x.decode(errors='replace') for x in done]


def _supervise(
    proc: subprocess.Popen, out: Path, timeout: float, cpu: bool
) -> tuple[int | None, dict | None, str | None]:
    """Wait for ``proc`` (None on timeout); with ``cpu``, snapshot its process tree when the
    plant logs 'loop closed' and again at 'loop: {' (polled every few ms). Returns (exit code,
    CPU per process name over that window or None, why the window is missing)."""
    deadline = time.monotonic() + timeout
    watch = _LogWatch(out)
    first = last = None
    why = None
    while True:
        code = proc.poll()
        for line in watch.lines() if cpu else ():
            mark = _plant_mark(line)
            if mark and mark[0] == 'start' and first is None:
                first = CpuSnapshot.take(proc.pid)
            elif mark and mark[0] == 'end' and first is not None and last is None:
                last = CpuSnapshot.take(proc.pid, {p: v[0] for p, v in first.procs.items()})
        if code is not None:
            break
        if time.monotonic() > deadline:
            return None, None, 'timed out'
        time.sleep(0.003 if cpu else 0.05)
    window = None
    if cpu:
        if first is None or last is None:
            why = 'the plant logged no loop start or end while the graph ran'
        else:
            try:
                window = cpu_window(first, last)
            except RuntimeError as exc:
                why = str(exc)
    return code, window, why


def _finish(outcome: Outcome, code: int | None, out: Path, summary: Path) -> Outcome:
    text = out.read_text(errors='replace') if out.exists() else ''
    outcome.loop_wall_s = _loop_wall(text)
    if summary.exists():
        try:
            outcome.summary = json.loads(summary.read_text())
        except ValueError as exc:
            outcome.error = f'unreadable summary: {exc}'
    if code != 0:
        outcome.error = f'exit {code}' if code is not None else 'timed out'
        errors = [x for x in text.splitlines() if 'error' in x.lower() and 'leaked' not in x]
        if errors:
            outcome.error += ': ' + errors[-1].strip()[:110]
    elif outcome.summary is None and outcome.error is None:
        outcome.error = 'no summary written'
    if outcome.error:
        outcome.tail = _tail(out)
    return outcome


def messages_per_tick(mcap_path: Path, ticks: int) -> int | None:
    """Messages the graph published per tick: the recording's topics with a message (about)
    every tick, from the MCAP summary's message counts."""
    from mcap.reader import make_reader

    try:
        with open(mcap_path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except Exception:  # a log the reader rejects: no count (the caller says so)
        return None
    if summary is None or summary.statistics is None or not ticks:
        return None
    counts = summary.statistics.channel_message_counts.values()
    return round(sum(c for c in counts if c >= 0.5 * ticks) / ticks)


def graph_run(
    layout: str,
    mode: str,
    rate: float,
    duration: float,
    *,
    recording: bool = True,
    tree: Tree = CURRENT,
    cpu: bool = False,
    metrics: bool = False,
    count_messages: bool = False,
) -> Outcome:
    """The whole graph through ``bringup`` on a private domain, the demo program moving the
    platform; the plant's summary, and on request the CPU per process over the loop, the
    recording's tracking metrics and its messages per tick."""
    from hexapod_kinematics.ros.domain import private_domain

    label = f'{mode} {layout} {rate:g} Hz, {duration:g} s'
    label += ('' if recording else ', no recording') + (
        '' if tree is CURRENT else f', {tree.name}'
    )
    _progress(f'{label} ...')
    outcome = Outcome(label)
    with tempfile.TemporaryDirectory(prefix='bench-loop-') as tmp, private_domain() as domain:
        tmp = Path(tmp)
        summary, out, log = tmp / 'summary.json', tmp / 'output.txt', tmp / 'run.mcap'
        argv = [sys.executable, '-m', 'hexapod_control.bringup', '--layout', layout]
        sets = [
            f'*:timing.mode={mode}',
            f'*:timing.rate={rate:g}',
            f'plant:timing.duration={duration:g}',
            f'trajectory:trajectory.program={PROGRAM}',
            f'plant:plant.summary_path={summary}',
            f'plant:recording.path={log}' if recording else 'plant:recording.enabled=false',
        ]
        for s in sets:
            argv += ['--set', s]
        timeout = 300 + (duration if mode == 'realtime' else 20 * duration)
        t0, meter = time.monotonic(), CpuMeter()
        proc = _start(argv, tree.env(_env(domain)), out, tree.cwd)
        try:
            code, window, why = _supervise(proc, out, timeout, cpu)
        finally:
            _reap(proc)
        outcome.wall_s = time.monotonic() - t0
        outcome.other_cpu, outcome.steal = meter.stop()
        _finish(outcome, code, out, summary)
        if cpu and outcome.ok:
            outcome.cpu = window
            if window is None:
                outcome.error, outcome.tail = f'no CPU window: {why}', _tail(out)
        if outcome.ok and recording and log.exists():
            if metrics:
                from hexapod_sim.report import compute_metrics

                try:
                    outcome.metrics = compute_metrics(log, NAMESPACE)
                except Exception as exc:  # an unreadable log is reported, never fatal
                    outcome.metrics = {'error': f'{type(exc).__name__}: {exc}'[:120]}
            if count_messages:
                outcome.messages_per_tick = messages_per_tick(log, outcome.summary['ticks'])
    _progress(f'  {_brief(outcome)}', done=True)
    return outcome


def chain_run(messages: int, ticks: int) -> Outcome:
    """``bench/relay_chain.py`` with ``messages`` messages a tick, in a fresh process (it takes
    its own private domain)."""
    label = f'relay chain, {messages} messages a tick, {ticks} ticks'
    _progress(f'{label} ...')
    outcome = Outcome(label)
    argv = [sys.executable, str(HERE / 'relay_chain.py'), '--json']
    argv += ['--relays', str(messages - 1), '--ticks', str(ticks)]
    t0, meter = time.monotonic(), CpuMeter()
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300, check=False)
        if done.returncode != 0:
            outcome.error = f'exit {done.returncode}'
            outcome.tail = '\n'.join((done.stdout + done.stderr).strip().splitlines()[-8:])
        else:
            result = json.loads(done.stdout.strip().splitlines()[-1])
            outcome.summary = {'ticks': result['ticks'], **result}
            outcome.loop_wall_s = result['ticks'] / result['ticks_per_s']
    except (subprocess.TimeoutExpired, ValueError, IndexError, KeyError) as exc:
        outcome.error = f'{type(exc).__name__}: {exc}'[:120]
    outcome.wall_s = time.monotonic() - t0
    outcome.other_cpu, outcome.steal = meter.stop()
    _progress(f'  {_brief(outcome)}', done=True)
    return outcome


# --- the gravity-compensation probe -------------------------------------------------------------


def _plant_params(summary: Path, duration: float) -> list[str]:
    """The plant's ROS arguments for a probe run: lockstep 1 kHz, RK4, recording off."""
    from hexapod_control.graph import DEFAULT_PARAMS
    from hexapod_kinematics.geometry import find_config_file

    args = ['--ros-args', '-r', f'__ns:=/{NAMESPACE}']
    args += ['--params-file', str(find_config_file(DEFAULT_PARAMS))]
    for p in (
        'timing.mode:=lockstep',
        'timing.rate:=1000.0',
        f'timing.duration:={float(duration)}',
        f'plant.summary_path:={summary}',
        'recording.enabled:=false',
        'plant.integrator:=rk4',
    ):
        args += ['-p', p]
    return args


def probe_run(duration: float) -> Outcome:
    """The plant in lockstep against the gravity-compensation probe, both in one process."""
    from hexapod_kinematics.ros.domain import private_domain

    label = f'lockstep plant (RK4) + gravity probe, one process, {duration:g} s'
    _progress(f'{label} ...')
    outcome = Outcome(label)
    with tempfile.TemporaryDirectory(prefix='bench-loop-') as tmp, private_domain() as domain:
        tmp = Path(tmp)
        summary, out = tmp / 'summary.json', tmp / 'plant.txt'
        argv = [sys.executable, str(Path(__file__).resolve()), '--probe-with-plant']
        argv += _plant_params(summary, duration)
        t0, meter = time.monotonic(), CpuMeter()
        proc = _start(argv, _env(domain), out)
        try:
            code, window, _ = _supervise(proc, out, 300 + 20 * duration, cpu=True)
        finally:
            _reap(proc)
        outcome.wall_s = time.monotonic() - t0
        outcome.other_cpu, outcome.steal = meter.stop()
        _finish(outcome, code, out, summary)
        outcome.cpu = window
        if outcome.ok and outcome.problems():  # a braked plant steps for free: no sample
            outcome.error, outcome.tail = '; '.join(outcome.problems()), _tail(out)
    _progress(f'  {_brief(outcome)}', done=True)
    return outcome


def _gravity_probe(context=None):
    """A node answering each measurement with the home pose's gravity holding forces plus a
    leg-space PD around the home leg lengths (raw CDR in and out). Constant forces alone are no
    stiffness: the platform would drift off its unstable equilibrium into an end stop, and a
    braked plant steps for free."""

    import rclpy
    from sensor_msgs.msg import JointState

    from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
    from hexapod_kinematics.geometry import LEG_NAMES, load_preset
    from hexapod_kinematics.inverse_kinematics import leg_lengths
    from hexapod_kinematics.ros import cdr
    from hexapod_kinematics.ros.qos import LOOP_PUB_QOS, LOOP_SUB_QOS

    preset = load_preset(PRESET)
    g = preset.geometry

    hold = ClosedChainModel(preset).gravity_forces(g.home_position, g.home_rotation)
    rho_home = leg_lengths(g, g.home_position, g.home_rotation)
    kp, kd = 2e3, 60.0  # N/m, N·s/m: ~10 Hz on this platform's masses
    encoder = cdr.JointStateEncoder(LEG_NAMES, position=False, velocity=False, effort=True)
    reader = cdr.JointStateReader(LEG_NAMES)

    node = rclpy.create_node(
        'gravity_probe', namespace=NAMESPACE, context=context, use_global_arguments=False
    )
    pub = node.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)

    def on_joints(data: bytes) -> None:
        stamp, _, lengths, rates, _ = reader(data)
        pub.publish(encoder.encode(stamp, effort=hold + kp * (rho_home - lengths) - kd * rates))

    node.create_subscription(JointState, 'legs/joint_states', on_joints, LOOP_SUB_QOS, raw=True)
    return node


def probe_main(plant_args: list[str]) -> int:
    """``--probe-with-plant <ros args>``: the plant node and the probe in this process on one
    EventsExecutor (the plant drives time)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from hexapod_kinematics.ros.executor import make_executor, tune_garbage_collector
    from hexapod_sim.nodes.plant import PlantNode

    rclpy.init(args=['bench_loop', *plant_args])
    ex = make_executor('events')
    nodes = [_gravity_probe(), PlantNode()]
    for node in nodes:
        ex.add_node(node)
    tune_garbage_collector()
    try:
        nodes[-1].run(ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        nodes[-1].close()
        ex.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- rows -------------------------------------------------------------------------------------


def _pct(x: float | None) -> str:
    return '-' if x is None else f'{100 * x:.2f} %'


def _length(m: float | None) -> str:
    if m is None:
        return '-'
    return f'{1e6 * m:.3g} µm' if abs(m) < 1e-3 else f'{1e3 * m:.3g} mm'


def _brief(o: Outcome) -> str:
    load = f'; other load {o.other_cpu:.2f} cores'
    if not o.ok:
        return f'FAILED ({o.error}) after {o.wall_s:.1f} s{load}'
    s = o.summary
    if 'latency_p50_us' not in s:  # the relay chain
        return f'{s["ticks_per_s"]:.0f} ticks/s, {s["us_per_tick"]:.1f} µs a tick{load}'
    text = (
        f'done in {o.wall_s:.1f} s: {s["ticks"]} ticks, p50 {s["latency_p50_us"]:.0f} µs, '
        f'p99 {s["latency_p99_us"]:.0f} µs, misses {_pct(s["miss_rate"])} '
        f'({_pct(s["miss_rate_outside_stalls"])} outside stalls)'
    )
    if o.ticks_per_s:
        text += f', {o.ticks_per_s:.0f} ticks/s'
    for p in o.problems():
        text += f'; {p}'
    return text + load


def run_record(o: Outcome) -> dict:
    """One run as a plain dict (what ``rows()`` returns for each repeat)."""
    rec = {
        'label': o.label,
        'ok': o.ok,
        'error': o.error,
        'tail': o.tail,
        'wall_s': o.wall_s,
        'other_cpu': o.other_cpu,
        'steal': o.steal,
        'ticks_per_s': o.ticks_per_s,
        'problems': o.problems(),
    }
    s = o.summary or {}
    for key, name in (
        ('ticks', 'ticks'),
        ('misses', 'misses'),
        ('misses_outside_stalls', 'misses_outside_stalls'),
        ('miss_rate', 'miss_rate'),
        ('miss_rate_outside_stalls', 'out_rate'),
        ('stalls', 'stalls'),
        ('latency_p50_us', 'p50_us'),
        ('latency_p99_us', 'p99_us'),
        ('latency_max_us', 'max_us'),
        ('rate_hz', 'rate_hz'),
        ('fault', 'fault'),
        ('brake_engagements', 'brake_engagements'),
    ):
        rec[name] = s.get(key)
    if o.metrics is not None:
        rec['metrics'] = o.metrics
    if o.cpu is not None:
        rec['cpu'] = o.cpu
    return rec


def realtime_verdict(target: RealtimeTarget, repeats: list[dict]) -> dict:
    """The row of one realtime target from its repeats (``run_record`` dicts): the worst
    repeat's numbers, met only if every repeat meets the target with no problem."""
    reasons = []
    for i, r in enumerate(repeats, 1):
        why = list(r['problems'])
        if r['ok']:
            if target.max_p99_us is not None and r['p99_us'] > target.max_p99_us:
                why.append(f'p99 {r["p99_us"]:.0f} > {target.max_p99_us:g} µs')
            if r['out_rate'] > target.max_out:
                why.append(f'{_pct(r["out_rate"])} out > {100 * target.max_out:g} %')
        if why:
            reasons.append(f'#{i}: ' + ', '.join(why))
    good = [r for r in repeats if r['ok']]
    worst = {k: max((r[k] for r in good), default=None) for k in ('p50_us', 'p99_us', 'out_rate')}
    worst['miss_rate'] = max((r['miss_rate'] for r in good), default=None)
    failed = len(repeats) - len(good)
    measured = (
        f'worst of {len(repeats)}: p99 {worst["p99_us"]:.0f} µs, {_pct(worst["out_rate"])} out'
        if good
        else 'no repeat ran'
    )
    if failed:
        measured += f' ({failed} failed)'
    return {
        'section': 'realtime',
        'name': target.name,
        'layout': target.layout,
        'rate_hz': target.rate,
        'target': target.text,
        'met': bool(repeats) and not reasons,
        'reason': '; '.join(reasons),
        'measured': measured,
        'worst': worst,
        'repeats': repeats,
    }


def sustained(records: list[dict]) -> bool:
    """Every run ran, no fault, no brake, <= 1 % misses outside stalls."""
    return bool(records) and all(
        r['ok'] and not r['problems'] and r['out_rate'] <= SUSTAINED_MAX_OUT for r in records
    )


def search_row(layout: str, known: dict[float, list[dict]], seconds: float, max_new: int) -> dict:
    """The highest ``LADDER`` rate ``layout`` sustains, from 1 kHz up while it holds, else down;
    ``known``: rates the realtime rows measured (their repeats); at most ``max_new`` new runs."""
    samples = {rate: (recs, 'realtime rows') for rate, recs in known.items()}
    new = 0

    def holds(rate: float) -> bool | None:
        nonlocal new
        if rate not in samples:
            if new >= max_new:
                return None
            new += 1
            o = graph_run(layout, 'realtime', rate, seconds)
            samples[rate] = ([run_record(o)], f'one {seconds:g} s run')
        return sustained(samples[rate][0])

    i = LADDER.index(1000)
    best, capped = None, False
    if holds(LADDER[i]):
        best = LADDER[i]
        for rate in LADDER[i + 1 :]:
            h = holds(rate)
            capped = h is None
            if not h:
                break
            best = rate
    else:
        for rate in reversed(LADDER[:i]):
            h = holds(rate)
            if h:
                best = rate
                break
            if h is None:
                capped = True
                break
    tried = []
    for rate, (recs, source) in sorted(samples.items()):
        outs = [_pct(r['out_rate']) if r['ok'] else 'failed' for r in recs]
        flags = list(
            dict.fromkeys(p for r in recs for p in r['problems'] if not p.startswith('failed'))
        )
        tried.append(
            {
                'rate_hz': rate,
                'source': source,
                'out': outs,
                'problems': flags,
                'sustained': sustained(recs),
            }
        )
    if best is None:
        measured = 'none of the rates tried'
    else:
        measured = f'{best:g} Hz' + (' (top of the ladder)' if best == LADDER[-1] else '')
    if capped:
        measured += ' (search cut short: --quick)'
    return {
        'section': 'search',
        'name': f'highest sustained rate {layout}',
        'layout': layout,
        'rate_hz': best,
        'target': '<= 1 % out, no fault',
        'met': None,
        'reason': '',
        'measured': measured,
        'tried': tried,
    }


def overload_row(layout: str, sustained_hz: float, seconds: float, nominal: dict | None) -> dict:
    """Realtime at twice the highest sustained rate: p50 <= 2 periods, no fault, no brake."""
    rate = 2 * sustained_hz
    rec = run_record(graph_run(layout, 'realtime', rate, seconds, metrics=True))
    period_us = 1e6 / rate
    why = list(rec['problems'])
    if rec['ok'] and rec['p50_us'] > 2 * period_us:
        why.append(f'p50 {rec["p50_us"]:.0f} µs > 2 periods ({2 * period_us:.0f} µs)')
    m = rec.get('metrics') or {}
    err = m.get('position_error_max_m')
    measured = 'failed'
    if rec['ok']:
        measured = (
            f'p50 {rec["p50_us"] / period_us:.2f} periods, {_pct(rec["miss_rate"])} missed, '
            f'tracking max {_length(err)}'
        )
    return {
        'section': 'overload',
        'name': f'overload {layout} {rate:g} Hz (2x {sustained_hz:g})',
        'layout': layout,
        'rate_hz': rate,
        'period_us': period_us,
        'target': 'p50 <= 2 periods, no fault, no brake',
        'met': not why,
        'reason': '; '.join(why),
        'measured': measured,
        'run': rec,
        'position_error_max_m': err,
        'nominal_position_error_max_m': (nominal or {}).get('position_error_max_m'),
    }


def lockstep_row(runs: int, sim_s: float, chain_ticks: int) -> tuple[dict, dict | None]:
    """Composed lockstep with recording against the relay chain, interleaved; and the first
    graph run's tracking metrics (the nominal tracking error)."""
    graphs, chains = [], []
    messages, nominal = None, None
    for i in range(runs):
        o = graph_run('composed', 'lockstep', 1000, sim_s, metrics=i == 0, count_messages=i == 0)
        graphs.append(run_record(o))
        if i == 0:
            messages, nominal = o.messages_per_tick, o.metrics
        chains.append(run_record(chain_run(messages or 10, chain_ticks)))
    why = []
    rates = [r['ticks_per_s'] for r in graphs if r['ok'] and r['ticks_per_s']]
    chain_rates = [r['ticks_per_s'] for r in chains if r['ok'] and r['ticks_per_s']]
    for i, r in enumerate(graphs, 1):
        why += [f'graph #{i}: {p}' for p in r['problems']]
        if r['ok'] and r['misses']:
            why.append(f'graph #{i}: {r["misses"]} lockstep timeouts')
    why += [
        f'chain #{i}: {p}' for i, r in enumerate(chains, 1) if not r['ok'] for p in r['problems']
    ]
    if messages is None:
        why.append('messages a tick not read from the recording: the chain ran with 10')
    row = {
        'section': 'lockstep',
        'name': 'lockstep composed, recording, vs relay chain',
        'target': f'>= {LOCKSTEP_MIN_TICKS_PER_S} ticks/s, <= {LOCKSTEP_MAX_CHAIN_RATIO}x chain',
        'messages_per_tick': messages or 10,
        'graph_runs': graphs,
        'chain_runs': chains,
        'ticks_per_s': None,
        'us_per_tick': None,
        'chain_us_per_tick': None,
        'ratio': None,
        'met': False,
        'measured': 'failed',
    }
    if rates and chain_rates:
        hz, chain_hz = statistics.median(rates), statistics.median(chain_rates)
        ratio = chain_hz / hz
        row.update(
            ticks_per_s=hz, us_per_tick=1e6 / hz, chain_us_per_tick=1e6 / chain_hz, ratio=ratio
        )
        row['measured'] = (
            f'{hz:.0f} ticks/s ({1e6 / hz:.0f} µs), chain {1e6 / chain_hz:.0f} µs: {ratio:.2f}x'
        )
        if hz < LOCKSTEP_MIN_TICKS_PER_S:
            why.append(f'{hz:.0f} < {LOCKSTEP_MIN_TICKS_PER_S} ticks/s')
        if ratio > LOCKSTEP_MAX_CHAIN_RATIO:
            floor = LOCKSTEP_MAX_CHAIN_RATIO * 1e6 / chain_hz
            why.append(
                f'{ratio:.2f}x > {LOCKSTEP_MAX_CHAIN_RATIO}x the chain '
                f'(the budget is {floor:.0f} µs a tick, {1e6 / hz - floor:.0f} µs over)'
            )
    else:
        why.append('no valid graph or chain run')
    row['met'] = not why
    row['reason'] = '; '.join(why)
    return row, nominal


def _per_tick_us(o: Outcome, key: str) -> dict[str, float]:
    return {name: v[key] / o.summary['ticks'] / 1e3 for name, v in (o.cpu or {}).items()}


def cpu_row(ticks: int) -> dict:
    """Per-node CPU per tick, processes layout in lockstep: the baseline tree, then this one."""
    row = {
        'section': 'cpu',
        'name': f'CPU per tick per node, processes lockstep ({BASELINE} -> this tree)',
        'baseline': BASELINE,
        'target': '',
        'met': None,
        'reason': '',
        'nodes': [],
    }
    try:
        old = extract_tree(BASELINE)
    except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:
        before = Outcome(f'baseline {BASELINE}', error=f'cannot extract it: {exc}')
    else:
        before = graph_run('processes', 'lockstep', 1000, ticks / 1000, tree=old, cpu=True)
    after = graph_run('processes', 'lockstep', 1000, ticks / 1000, cpu=True)
    row['before'], row['after'] = run_record(before), run_record(after)
    b = _per_tick_us(before, 'process_ns') if before.ok else {}
    a = _per_tick_us(after, 'process_ns') if after.ok else {}
    order = [n for n in (*NODES, 'bringup') if n in a or n in b]
    order += sorted((set(a) | set(b)) - set(order))
    for name in order:
        row['nodes'].append(
            {
                'node': name,
                'before_us': b.get(name),
                'after_us': a.get(name),
                'ratio': a[name] / b[name] if b.get(name) and name in a else None,
            }
        )
    if a and b:
        tb, ta = sum(b.values()), sum(a.values())
        row['nodes'].append({'node': 'total', 'before_us': tb, 'after_us': ta, 'ratio': ta / tb})
        row['measured'] = f'total {tb:.0f} -> {ta:.0f} µs a tick ({ta / tb:.2f}x)'
    else:
        failed = [o for o in (before, after) if not o.ok]
        row['measured'] = 'failed'
        row['reason'] = '; '.join(f'{o.label}: {o.error}' for o in failed)
    return row


def recording_row(pairs: int, sim_s: float) -> dict:
    """The plant loop thread's CPU per tick, composed lockstep, recording on and off
    interleaved; the median of the pairs' differences."""
    runs = []
    for _ in range(pairs):
        for on in (True, False):
            o = graph_run('composed', 'lockstep', 1000, sim_s, recording=on, cpu=True)
            rec = run_record(o)
            rec['recording'] = on
            if o.ok and 'bringup' in o.cpu:  # composed: the graph runs in bringup's process
                ticks = o.summary['ticks']
                rec['loop_thread_us'] = o.cpu['bringup']['main_thread_ns'] / ticks / 1e3
                # with any process the plant starts (e.g. a log writer)
                rec['process_us'] = sum(v['process_ns'] for v in o.cpu.values()) / ticks / 1e3
            elif o.ok:
                rec['ok'], rec['error'] = False, f'no bringup process among {sorted(o.cpu)}'
            runs.append(rec)
    diffs, why = [], []
    for i in range(0, len(runs), 2):
        on, off = runs[i], runs[i + 1]
        if on['ok'] and off['ok']:
            diffs.append(
                {
                    'loop_thread_us': on['loop_thread_us'] - off['loop_thread_us'],
                    'process_us': on['process_us'] - off['process_us'],
                }
            )
        else:
            why += [f'{r["label"]}: {r["error"]}' for r in (on, off) if not r['ok']]
    row = {
        'section': 'recording',
        'name': 'recording on vs off, plant loop thread, composed lockstep',
        'target': f'on - off <= {RECORDING_MAX_US:g} µs a tick (loop thread)',
        'runs': runs,
        'pairs': diffs,
        'diff_us': None,
        'measured': 'failed',
    }
    if diffs:
        d = statistics.median(x['loop_thread_us'] for x in diffs)
        dp = statistics.median(x['process_us'] for x in diffs)
        on = statistics.median(r['loop_thread_us'] for r in runs if r['ok'] and r['recording'])
        off = statistics.median(
            r['loop_thread_us'] for r in runs if r['ok'] and not r['recording']
        )
        row.update(diff_us=d, process_diff_us=dp, on_us=on, off_us=off)
        row['measured'] = (
            f'loop thread {on:.0f} on, {off:.0f} off: +{d:.1f} µs a tick (whole process +{dp:.1f})'
        )
        if d > RECORDING_MAX_US:
            why.append(f'+{d:.1f} > {RECORDING_MAX_US:g} µs a tick')
    else:
        why.append('no pair of valid runs')
    row['met'] = not why
    row['reason'] = '; '.join(why)
    return row


def probe_row(sim_s: float) -> dict:
    o = probe_run(sim_s)
    rec = run_record(o)
    measured = 'failed'
    if o.ok and o.ticks_per_s:
        measured = f'{o.ticks_per_s:.0f} ticks/s, {1e6 / o.ticks_per_s:.0f} µs a tick'
        if o.cpu:
            measured += f', process CPU {sum(_per_tick_us(o, "process_ns").values()):.0f} µs'
    return {
        'section': 'probe',
        'name': 'plant (RK4) + gravity probe, one process, lockstep',
        'target': '',
        'met': None,
        'reason': '' if o.ok else str(o.error),
        'measured': measured,
        'run': rec,
    }


def rows(
    quick: bool = False,
    seconds: float | None = None,
    repeats: int | None = None,
    only: set[str] | None = None,
) -> list[dict]:
    """One dict per row (module docstring); ``only``: a subset of ``ROWS`` (overload implies
    search)."""
    seconds = seconds or (6.0 if quick else 30.0)
    repeats = repeats or (2 if quick else 5)
    want = set(ROWS) if not only else set(only)
    if 'overload' in want:
        want.add('search')
    lock_s = 3.0 if quick else 10.0
    out: list[dict] = []
    measured: dict[str, dict[float, list[dict]]] = {}
    if 'realtime' in want:
        results: dict[RealtimeTarget, list[dict]] = {t: [] for t in REALTIME}
        for i in range(repeats):  # round-robin: each repeat of every row, then the next
            _progress(f'realtime repeat {i + 1} of {repeats}')
            for t in REALTIME:
                results[t].append(run_record(graph_run(t.layout, 'realtime', t.rate, seconds)))
        for t in REALTIME:
            out.append(realtime_verdict(t, results[t]))
            measured.setdefault(t.layout, {})[t.rate] = results[t]
    nominal = None
    if 'lockstep' in want:
        row, nominal = lockstep_row(2 if quick else 3, lock_s, 2000 if quick else 10000)
        out.append(row)
    if 'search' in want:
        highest = {}
        for layout in ('composed', 'split', 'processes'):
            row = search_row(
                layout, measured.get(layout, {}), max(3.0, seconds / 3), 1 if quick else 99
            )
            out.append(row)
            highest[layout] = row['rate_hz']
        if 'overload' in want:
            overload_s = min(seconds, 20.0)
            for layout in ('composed',) if quick else ('composed', 'split', 'processes'):
                if highest[layout] is not None:
                    out.append(overload_row(layout, highest[layout], overload_s, nominal))
                else:
                    out.append(
                        {
                            'section': 'overload',
                            'name': f'overload {layout}',
                            'target': 'p50 <= 2 periods, no fault, no brake',
                            'met': False,
                            'reason': 'not run: no rate tried was sustained',
                            'measured': 'not run',
                            'run': None,
                        }
                    )
    if 'cpu' in want:
        out.append(cpu_row(1000 if quick else 5000))
    if 'recording' in want:
        out.append(recording_row(2 if quick else 3, lock_s))
    if 'probe' in want:
        out.append(probe_row(lock_s))
    return sorted(out, key=lambda r: ROWS.index(r['section']))  # stable: rows in ROWS order


# --- the tables -------------------------------------------------------------------------------


def _f(v, fmt: str, scale: float = 1.0) -> str:
    if v is None:
        return '-'
    return format(v if scale == 1.0 else v * scale, fmt)


def _run_line(r: dict, name: str) -> str:
    verdict = '; '.join(r['problems']) or ''
    return (
        f'  {name:<10} {_f(r["ticks"], "d"):>6} {_f(r["misses"], "d"):>6} '
        f'{_f(r["miss_rate"], ".2f", 100):>6} {_f(r["out_rate"], ".2f", 100):>6} '
        f'{_f(r["stalls"], "d"):>6} {_f(r["p50_us"], ".0f"):>6} {_f(r["p99_us"], ".0f"):>6} '
        f'{_f(r["max_us"], ".0f"):>7} {_f(r["brake_engagements"], "d"):>5} '
        f'{_f(r["other_cpu"], ".2f"):>5}  {verdict}'
    )


RUN_HEAD = (
    f'  {"run":<10} {"ticks":>6} {"misses":>6} {"miss%":>6} {"out%":>6} {"stalls":>6} '
    f'{"p50µs":>6} {"p99µs":>6} {"maxµs":>7} {"brake":>5} {"other":>5}  fault / problems'
)


def _verdict(r: dict) -> str:
    if r['met'] is None:
        return '-'
    return 'MET' if r['met'] else 'NOT MET'


def format_sections(table: list[dict]) -> str:
    """The detail of every row: each repeat and run, the CPU table."""
    lines = []
    failed_tails = []
    for r in table:
        lines.append(f'\n-- {r["name"]}' + (f'  [target: {r["target"]}]' if r['target'] else ''))
        sec = r['section']
        if sec == 'realtime':
            lines.append(RUN_HEAD)
            lines += [_run_line(x, f'#{i}') for i, x in enumerate(r['repeats'], 1)]
            failed_tails += [x for x in r['repeats'] if not x['ok']]
        elif sec == 'search':
            for s in r['tried']:
                flags = f'; {", ".join(s["problems"])}' if s['problems'] else ''
                ok = 'sustained' if s['sustained'] else 'not sustained'
                lines.append(
                    f'  {s["rate_hz"]:>6g} Hz: out {", ".join(s["out"])} ({s["source"]}): '
                    f'{ok}{flags}'
                )
        elif sec == 'overload' and r['run'] is None:
            lines.append(f'  {r["reason"]}')
        elif sec == 'overload':
            run = r['run']
            lines.append(RUN_HEAD)
            lines.append(_run_line(run, 'overload'))
            m = run.get('metrics') or {}
            nominal = r['nominal_position_error_max_m']
            lines.append(
                f'  period {r["period_us"]:.0f} µs; position error max '
                f'{_length(r["position_error_max_m"])} (nominal, lockstep 1 kHz: '
                f'{_length(nominal)}), orientation max '
                f'{_f(m.get("orientation_error_max_rad"), ".2e")} rad, applied leg force max '
                f'{_f(m.get("leg_force_applied_max_n"), ".0f")} N'
                + (f'; metrics: {m["error"]}' if 'error' in m else '')
            )
            if not run['ok']:
                failed_tails.append(run)
        elif sec == 'lockstep':
            lines.append(f'  messages a tick (from the recording): {r["messages_per_tick"]}')
            for g, c in zip(r['graph_runs'], r['chain_runs'], strict=True):
                lines.append(
                    f'  graph {_f(g["ticks_per_s"], ".0f"):>5} ticks/s '
                    f'({_f(g["ticks_per_s"] and 1e6 / g["ticks_per_s"], ".0f")} µs, misses '
                    f'{_f(g["misses"], "d")}, other {_f(g["other_cpu"], ".2f")})   chain '
                    f'{_f(c["ticks_per_s"], ".0f"):>5} ticks/s '
                    f'({_f(c["ticks_per_s"] and 1e6 / c["ticks_per_s"], ".0f")} µs, other '
                    f'{_f(c["other_cpu"], ".2f")})'
                    + ''.join(f'; {p}' for p in g['problems'] + c['problems'])
                )
            if r['ratio'] is not None:
                lines.append(
                    f'  medians: graph {r["ticks_per_s"]:.0f} ticks/s = {r["us_per_tick"]:.0f} µs '
                    f'a tick; chain {r["chain_us_per_tick"]:.0f} µs; ratio {r["ratio"]:.2f}x'
                )
            failed_tails += [x for x in r['graph_runs'] + r['chain_runs'] if not x['ok']]
        elif sec == 'cpu':
            for which in ('before', 'after'):
                x = r[which]
                lines.append(
                    f'  {which}: {x["label"]}: {_f(x["ticks"], "d")} ticks, '
                    f'{_f(x["ticks_per_s"], ".0f")} ticks/s, other {_f(x["other_cpu"], ".2f")}'
                    + ('' if x['ok'] else f'; FAILED: {x["error"]}')
                )
                if not x['ok']:
                    failed_tails.append(x)
            w = max([len(n['node']) for n in r['nodes']] + [4])
            lines.append(
                f'  {"node":<{w}} {"before µs/tick":>15} {"after µs/tick":>14} {"ratio":>6}'
            )
            for n in r['nodes']:
                lines.append(
                    f'  {n["node"]:<{w}} {_f(n["before_us"], ".1f"):>15} '
                    f'{_f(n["after_us"], ".1f"):>14} {_f(n["ratio"], ".2f"):>6}'
                )
        elif sec == 'recording':
            for x in r['runs']:
                state = 'on ' if x['recording'] else 'off'
                lines.append(
                    f'  recording {state}: loop thread {_f(x.get("loop_thread_us"), ".1f"):>6} '
                    f'µs a tick, process {_f(x.get("process_us"), ".1f"):>6} µs, '
                    f'{_f(x["ticks_per_s"], ".0f")} ticks/s, other {_f(x["other_cpu"], ".2f")}'
                    + ('' if x['ok'] else f'; FAILED: {x["error"]}')
                )
                if not x['ok'] and x['tail']:
                    failed_tails.append(x)
            for i, p in enumerate(r['pairs'], 1):
                lines.append(
                    f'  pair {i}: loop thread {p["loop_thread_us"]:+.1f} µs, '
                    f'process {p["process_us"]:+.1f} µs'
                )
        elif sec == 'probe':
            lines.append(f'  {r["measured"]}')
            if not r['run']['ok']:
                failed_tails.append(r['run'])
    for x in failed_tails:
        lines += ['', f'output of the failed run "{x["label"]}" (tail):', x['tail']]
    return '\n'.join(lines)


def format_summary(table: list[dict]) -> str:
    """One line per row: what was measured, the target, met or not and why not."""
    w = max((len(r['name']) for r in table), default=10)
    wm = max((len(r['measured']) for r in table), default=10)
    lines = [f'{"row":<{w}}  {"measured":<{wm}}  {"verdict":<7}  target / why not']
    for r in table:
        why = f' -- {r["reason"]}' if r['reason'] and r['met'] is not True else ''
        lines.append(
            f'{r["name"]:<{w}}  {r["measured"]:<{wm}}  {_verdict(r):<7}  {r["target"] or "-"}'
            + why
        )
    targets = [r for r in table if r['met'] is not None]
    met = sum(1 for r in targets if r['met'])
    lines.append(f'targets met: {met} of {len(targets)}')
    return '\n'.join(lines)


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f'load average {one:.2f} {five:.2f} {fifteen:.2f} ({os.cpu_count()} CPUs)'


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='2 repeats of 6 s (a smoke test)')
    p.add_argument('--seconds', type=float, default=None, help='realtime run, s (30)')
    p.add_argument('--repeats', type=int, default=None, help='realtime repeats per row (5)')
    p.add_argument('--only', default='', help='comma-separated rows: ' + ','.join(ROWS))
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == '--probe-with-plant':
        return probe_main(argv[1:])
    opts = p.parse_args(argv)
    only = {s for s in opts.only.split(',') if s}
    if only - set(ROWS):
        p.error(f'unknown rows {sorted(only - set(ROWS))}; choose from {",".join(ROWS)}')
    started, load0 = time.monotonic(), _load()
    global RUNS
    RUNS = Progress('bench_loop', None, 'runs')  # how many depends on the rate searches
    table = rows(quick=opts.quick, seconds=opts.seconds, repeats=opts.repeats, only=only)
    RUNS.close()
    print('whole-graph loop over DDS (out = misses outside VM stalls; latency = measurement')
    print('published -> its command received; other = cores busy outside the run)')
    print(f'at the start: {load0}; at the end: {_load()}')
    print(format_sections(table))
    print('\nsummary')
    print(format_summary(table))
    print(f'\n{len(table)} rows, {time.monotonic() - started:.0f} s wall')
    return 0


if __name__ == '__main__':
    sys.exit(main())
