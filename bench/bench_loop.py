"""The whole node graph's loop over DDS: realtime loop latency and deadline misses per layout and
executor, the lockstep rate, the highest realtime rate each layout sustains, and the lockstep
real-time factor of the plant against a minimal gravity-compensation probe.

    .venv/bin/python bench/bench_loop.py [--quick] [--seconds 30]

Every run starts the graph exactly as a user does (``bringup``, a subprocess on a fresh private
ROS domain with LOCALHOST discovery: trajectory -> guard -> ik -> controller <- dk_observer <-
plant, the full DK and computed torque in the loop) and reads the plant's own loop statistics
(``plant.summary_path``, written when its ``timing.duration`` ends; hexapod_sim/loop_stats.py).

Rows:

1. **realtime 1 kHz**, ``--seconds`` s on the wall clock, the demo program (a moving reference),
   recording on (to a temp file, as users run it), for each layout (``processes``: one process
   per node; ``composed``: every node in one process on one executor) and executor (``events``:
   rclpy's EventsExecutor; ``single``: SingleThreadedExecutor). Latency = time from the plant
   publishing tick k's measurement to the controller's command for tick k arriving (p50/p99, µs).
   A tick is **missed** when that command has not arrived when tick k+1 is due (or the plant
   overslept and skipped the tick). Targets: composed at 1 kHz p99 <= 0.6 ms and <= 0.5 % misses
   outside stalls. A run that fails (the graph exits nonzero or the plant writes no summary, e.g.
   when missed ticks let the platform leave its workspace and the simulation diverges) is
   reported with the tail of its output and rerun once holding home, so the row has numbers.
2. **realtime 500 Hz**, processes + events: target p99 <= 2 ms and <= 2 % outside stalls.
3. **lockstep rate**: each layout (events, recording on, demo program) in lockstep, where the
   plant publishes tick k+1 as soon as the answer to tick k arrives: ticks per second of wall
   time, µs per tick, real-time factor (simulated s / wall s at 1 kHz ticks). p50/p99 are then
   the per-tick round trip.
4. **highest realtime rate** with <= 1 % misses outside stalls, per layout (events): starting
   from the 1 kHz sample of row 1, up (1500, 2000 Hz) while it holds, else down (750, 500, 333,
   250 Hz) until it does, with ``--seconds``/3 s runs (the 500 Hz processes sample is row 2's).
5. **lockstep real-time factor, gravity-compensation probe**: the plant node (recording off)
   and a probe that answers every ``legs/joint_states`` with the home pose's gravity holding
   forces plus a leg-space PD around the home lengths (raw CDR, the measurement's stamp), in
   two processes (``--probe``) and in one process on one EventsExecutor
   (``--probe-with-plant``): the plant's own cost per tick plus one DDS round trip. A run in
   which the plant braked is reported as failed (braked steps cost nothing). Target >= 10x.
   The full graph in lockstep (composed, recording off) is the comparison row.

Wall time of a lockstep loop is taken from the plant's own log lines (``loop closed: running``
at the end of the start-up handshake, ``loop: {...}`` when the run ends; ROS log timestamps are
wall-clock), so node start-up (3-5 s) is not counted.

Caveats: each realtime row is **one run** on a shared, noisy 2-core VM; repeat a row before
reading much into a difference of a few tenths of a percent. The VM itself loses 1-3 % of 1 ms
ticks to stalls whatever runs, so misses are counted twice: in total, and **outside stalls**. A
stall is a gap >= 5 ms in the plant's own loop during which its thread got less than half the
gap of CPU (the VM or scheduler did not run it, so it could neither publish nor receive); a miss
whose tick interval overlaps a stall is "in a stall". A gap where the plant thread was busy (our
own long callback, e.g. in the composed layout) is not a stall and its misses count against us.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hexapod_kinematics.progress import Progress

PRESET = 'inria_left_hand'
PROGRAM = 'demo_program.yaml'
NAMESPACE = 'hexapod'
LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'
LADDER = (250, 333, 500, 750, 1000, 1500, 2000)
SEARCH_MAX_MISS = 0.01
_LOG_LINE = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] \[[\w.]*plant\]: (.*)$')


RUNS = Progress('bench_loop', enabled=False)
"""The runs' progress bar (``main`` sets the real one); every run also writes two lines."""


def _progress(msg: str, done: bool = False) -> None:
    RUNS.write(f'[bench_loop] {msg}')
    if done:
        RUNS.advance(detail=msg.strip())


# --- running things ---------------------------------------------------------------------------


class CpuMeter:
    """CPU the rest of the machine used while a run went on: the host's busy time (/proc/stat,
    kernel included) minus this process's and its reaped children's; and the VM's steal time."""

    def __init__(self):
        self.start = self._read()

    @staticmethod
    def _read() -> tuple[float, float, float, float]:
        tick = os.sysconf('SC_CLK_TCK')
        try:
            with open('/proc/stat') as f:
                v = [int(x) for x in f.readline().split()[1:9]]
            busy, steal = (v[0] + v[1] + v[2] + v[5] + v[6]) / tick, v[7] / tick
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


@dataclasses.dataclass
class Outcome:
    """One graph (or plant + probe) run: the plant's summary, or why there is none."""

    label: str
    summary: dict | None = None
    loop_wall_s: float | None = None  # from the plant's log lines
    wall_s: float = 0.0  # the whole subprocess, start-up included
    other_cpu: float = float('nan')  # cores busy outside the run (CpuMeter)
    steal: float = float('nan')
    error: str | None = None
    tail: str = ''

    @property
    def ok(self) -> bool:
        return self.summary is not None and self.error is None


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


def _start(argv: list[str], env: dict, out: Path) -> subprocess.Popen:
    with open(out, 'wb') as f:
        return subprocess.Popen(
            argv, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True
        )


def _tail(path: Path, lines: int = 10) -> str:
    try:
        text = path.read_text(errors='replace')
    except OSError:
        return ''
    return '\n'.join(text.strip().splitlines()[-lines:])


def _loop_wall(output: str) -> float | None:
    """Wall seconds between the plant's 'loop closed' and final 'loop: {' log lines."""
    start = end = None
    for line in output.splitlines():
        m = _LOG_LINE.match(line.strip())
        if not m:
            continue
        if m.group(2).startswith('loop closed:'):
            start = float(m.group(1))
        elif m.group(2).startswith('loop: {'):
            end = float(m.group(1))
    if start is None or end is None or end <= start:
        return None
    return end - start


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
        errors = [x for x in text.splitlines() if 'error' in x.lower()]
        if errors:
            outcome.error += ': ' + errors[-1].strip()[:110]
    elif outcome.summary is None and outcome.error is None:
        outcome.error = 'no summary written'
    if outcome.error:
        outcome.tail = _tail(out)
    return outcome


def _braked(outcome: Outcome) -> str:
    """Why the plant braked during the run ('' if it did not)."""
    s = outcome.summary or {}
    if not s.get('brake_engagements'):
        return ''
    return s.get('fault') or 'commands stopped (the controller held or fell silent)'


def _wait(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def graph_run(
    layout: str,
    executor: str,
    mode: str,
    rate: float,
    duration: float,
    recording: bool = True,
    program: bool = True,
) -> Outcome:
    """The whole graph through ``bringup`` on a private domain; the plant's summary."""
    from hexapod_kinematics.ros.domain import private_domain

    label = (
        f'{mode} {rate:g} Hz {layout}/{executor}, {duration:g} s'
        f'{"" if recording else ", no recording"}{"" if program else ", holding home"}'
    )
    _progress(f'{label} ...')
    outcome = Outcome(label)
    with tempfile.TemporaryDirectory(prefix='bench-loop-') as tmp, private_domain() as domain:
        tmp = Path(tmp)
        summary, out = tmp / 'summary.json', tmp / 'output.txt'
        argv = [sys.executable, '-m', 'hexapod_control.bringup', '--layout', layout]
        argv += ['--executor', executor]
        sets = [
            f'*:timing.mode={mode}',
            f'*:timing.rate={rate:g}',
            f'plant:timing.duration={duration:g}',
            f'plant:plant.summary_path={summary}',
        ]
        sets.append(
            f'plant:recording.path={tmp / "run.mcap"}'
            if recording
            else 'plant:recording.enabled=false'
        )
        if program:
            sets.append(f'trajectory:trajectory.program={PROGRAM}')
        for s in sets:
            argv += ['--set', s]
        timeout = 150 + (duration if mode == 'realtime' else 10 * duration)
        t0, meter = time.monotonic(), CpuMeter()
        proc = _start(argv, _env(domain), out)
        try:
            code = _wait(proc, timeout)
        finally:
            _reap(proc)
        outcome.wall_s = time.monotonic() - t0
        outcome.other_cpu, outcome.steal = meter.stop()
        _finish(outcome, code, out, summary)
    _progress(f'  {_brief(outcome)}', done=True)
    return outcome


def _plant_params(summary: Path, duration: float, integrator: str) -> list[str]:
    """The plant's ROS arguments for a probe run: lockstep 1 kHz, recording off."""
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
        f'plant.integrator:={integrator}',
    ):
        args += ['-p', p]
    return args


def probe_run(duration: float, composed: bool = False, integrator: str = 'rk4') -> Outcome:
    """The plant in lockstep (no recording) against the gravity-compensation probe: in two
    processes, or (``composed``) both nodes in one process on one EventsExecutor."""
    from hexapod_kinematics.ros.domain import private_domain

    where = 'one process' if composed else 'two processes'
    label = f'lockstep 1000 Hz plant ({integrator}) + gravity probe, {where}, {duration:g} s'
    _progress(f'{label} ...')
    outcome = Outcome(label)
    with tempfile.TemporaryDirectory(prefix='bench-loop-') as tmp, private_domain() as domain:
        tmp = Path(tmp)
        summary, out, probe_out = tmp / 'summary.json', tmp / 'plant.txt', tmp / 'probe.txt'
        env = _env(domain)
        me = [sys.executable, str(Path(__file__).resolve())]
        if composed:
            plant = [*me, '--probe-with-plant', *_plant_params(summary, duration, integrator)]
            probe = None
        else:
            exe = Path(sys.prefix) / 'bin' / 'plant'
            plant = (
                [str(exe)] if exe.exists() else [sys.executable, '-m', 'hexapod_sim.nodes.plant']
            )
            plant += _plant_params(summary, duration, integrator)
            probe = [*me, '--probe']
        t0, meter = time.monotonic(), CpuMeter()
        procs = []
        code = None
        try:
            if probe:
                procs.append(_start(probe, env, probe_out))
            procs.append(_start(plant, env, out))
            code = _wait(procs[-1], 150 + 10 * duration)
            if probe and procs[0].poll() is not None and code is None:
                outcome.error = f'probe exited with {procs[0].returncode}'
        finally:
            for proc in reversed(procs):
                _reap(proc)
        outcome.wall_s = time.monotonic() - t0
        outcome.other_cpu, outcome.steal = meter.stop()
        _finish(outcome, code, out, summary)
        if outcome.error is None and _braked(outcome):
            # a braked plant steps for free: not a sample of the plant's cost
            outcome.error = f'the plant braked: {_braked(outcome)}'[:160]
            outcome.tail = _tail(out)
        if outcome.error and probe:
            outcome.tail += '\n--- probe:\n' + _tail(probe_out, 6)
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


def probe_main(executor: str = 'events', with_plant: list[str] | None = None) -> int:
    """``--probe``: the gravity probe alone; ``--probe-with-plant <ros args>``: the plant node
    and the probe in this process on one executor (the plant drives time)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from hexapod_kinematics.ros.executor import make_executor, spin, tune_garbage_collector

    rclpy.init(args=['bench_loop', *(with_plant or [])])
    ex = make_executor(executor)
    nodes = [_gravity_probe()]
    if with_plant is not None:
        from hexapod_sim.nodes.plant import PlantNode

        nodes.append(PlantNode())
    for node in nodes:
        ex.add_node(node)
    tune_garbage_collector()
    try:
        if with_plant is not None:
            nodes[-1].run(ex)
        else:
            spin(ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            if hasattr(node, 'close'):
                node.close()
        ex.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- rows -------------------------------------------------------------------------------------


def _brief(o: Outcome) -> str:
    load = f'; other load {o.other_cpu:.2f} cores, steal {o.steal:.2f}'
    if not o.ok:
        return f'FAILED ({o.error}) after {o.wall_s:.1f} s{load}'
    s = o.summary
    text = (
        f'done in {o.wall_s:.1f} s: p50 {s["latency_p50_us"]:.0f} µs, '
        f'p99 {s["latency_p99_us"]:.0f} µs, misses {100 * s["miss_rate"]:.2f} % '
        f'({100 * s["miss_rate_outside_stalls"]:.2f} % outside stalls), {s["stalls"]} stalls'
    )
    if o.loop_wall_s:
        text += f', {s["ticks"] / o.loop_wall_s:.0f} ticks/s'
    return text + load


def _row(section: str, name: str, o: Outcome, target: str = '', met=None, result='') -> dict:
    row = {
        'section': section,
        'name': name,
        'ok': o.ok,
        'target': target,
        'met': met if o.ok else (False if target else None),
        'result': result,
        'error': o.error,
        'tail': o.tail,
        'wall_s': o.wall_s,
        'other_cpu': o.other_cpu,
        'steal': o.steal,
    }
    if o.ok:
        s = o.summary
        row.update(
            p50_us=s['latency_p50_us'],
            p99_us=s['latency_p99_us'],
            max_us=s['latency_max_us'],
            miss_rate=s['miss_rate'],
            miss_rate_outside_stalls=s['miss_rate_outside_stalls'],
            stalls=s['stalls'],
            stall_time_s=s['stall_time_s'],
            ticks=s['ticks'],
            rate_hz=s['rate_hz'],
        )
    return row


def _realtime_row(section: str, o: Outcome, layout: str, rate: float) -> dict:
    target, met = '', None
    if o.ok:
        p99, out = o.summary['latency_p99_us'], o.summary['miss_rate_outside_stalls']
    if layout == 'composed' and rate == 1000:
        target = 'p99 <= 600 µs, <= 0.5 % out'
        met = o.ok and p99 <= 600 and out <= 0.005
    elif layout == 'processes' and rate == 500:
        target = 'p99 <= 2000 µs, <= 2 % out'
        met = o.ok and p99 <= 2000 and out <= 0.02
    result = ''
    if o.ok:
        result = f'{o.summary["ticks"]} ticks, max {o.summary["latency_max_us"]:.0f} µs'
        if _braked(o):
            result += f'; plant braked: {_braked(o)}'[:90]
    return _row(section, o.label, o, target, met, result)


def _lockstep_result(o: Outcome) -> tuple[str, float | None]:
    """'N Hz, µs/tick, RTF' and the RTF (simulated s per wall s)."""
    if not o.ok:
        return '', None
    if not o.loop_wall_s:
        return 'no loop wall time in the plant log', None
    s = o.summary
    hz = s['ticks'] / o.loop_wall_s
    rtf = s['sim_time_s'] / o.loop_wall_s
    text = f'{hz:.0f} ticks/s, {1e6 / hz:.0f} µs/tick, RTF {rtf:.2f}x'
    if _braked(o):  # braked ticks cost nothing: the rate is not the loop's
        return f'{text}; plant braked, not a valid rate: {_braked(o)}'[:120], None
    return text, rtf


def _search(
    layout: str, known: dict[float, Outcome], seconds: float, max_new: int = len(LADDER)
) -> dict:
    """Highest ladder rate with misses outside stalls <= 1 %, walking from 1 kHz (a known sample)
    up while it holds, else down until it does; at most ``max_new`` new runs."""
    samples: dict[float, Outcome] = dict(known)
    new: list[float] = []

    def good(rate: float) -> bool:
        if rate not in samples:
            if len(new) >= max_new:
                return False
            new.append(rate)
            samples[rate] = graph_run(layout, 'events', 'realtime', rate, seconds)
        o = samples[rate]
        return o.ok and o.summary['miss_rate_outside_stalls'] <= SEARCH_MAX_MISS

    i = LADDER.index(1000)
    best = None
    if good(LADDER[i]):
        best = LADDER[i]
        for rate in LADDER[i + 1 :]:
            if not good(rate):
                break
            best = rate
    else:
        for rate in reversed(LADDER[:i]):
            if good(rate):
                best = rate
                break
    tried = ', '.join(
        f'{r:g}{"" if r in new else "*"}: '
        + (f'{100 * o.summary["miss_rate_outside_stalls"]:.2f}' if o.ok else 'failed')
        for r, o in sorted(samples.items(), reverse=True)
    )
    tried = f'out % at Hz {tried} (* = the --seconds row above)'
    name = f'highest realtime rate {layout}/events'
    if best is None:
        o = samples[min(samples)]
        return _row('4', name, o, '<= 1 % out', False, f'no rate tried met it; {tried}')
    top = ' (top of the ladder)' if best == LADDER[-1] else ''
    return _row('4', name, samples[best], '<= 1 % out', True, f'{best:g} Hz{top}; {tried}')


def rows(quick: bool = False, seconds: float | None = None) -> list[dict]:
    """One dict per table row (see the module docstring); failed runs give rows with ``error``."""
    if seconds is None:
        seconds = 4.0 if quick else 30.0
    short = max(3.0, seconds / 3)
    lock_s = 3.0 if quick else 10.0
    out: list[dict] = []
    rt: dict[tuple[str, str, float], Outcome] = {}

    def realtime(section: str, layout: str, executor: str, rate: float) -> None:
        o = graph_run(layout, executor, 'realtime', rate, seconds)
        rt[layout, executor, rate] = o
        out.append(_realtime_row(section, o, layout, rate))
        if not o.ok:  # e.g. the platform driven out of its workspace: the loop without motion
            retry = graph_run(layout, executor, 'realtime', rate, seconds, program=False)
            retry.label += ' (retry)'
            out.append(_realtime_row(section, retry, layout, rate))

    for layout in ('processes', 'composed'):
        for executor in ('events', 'single'):
            realtime('1', layout, executor, 1000)
    realtime('2', 'processes', 'events', 500)

    for layout in ('processes', 'composed'):
        o = graph_run(layout, 'events', 'lockstep', 1000, lock_s)
        result, _ = _lockstep_result(o)
        out.append(_row('3', o.label, o, result=result))

    for layout in ('processes', 'composed'):
        known = {r: o for (lay, ex, r), o in rt.items() if lay == layout and ex == 'events'}
        out.append(_search(layout, known, short, max_new=1 if quick else len(LADDER)))

    for composed, integrator in ((False, 'rk4'), (True, 'rk4'), (True, 'semi_implicit_euler')):
        o = probe_run(5.0 if quick else 20.0, composed=composed, integrator=integrator)
        result, rtf = _lockstep_result(o)
        out.append(_row('5', o.label, o, 'RTF >= 10x', rtf is not None and rtf >= 10, result))
    o = graph_run('composed', 'events', 'lockstep', 1000, lock_s, recording=False)
    result, _ = _lockstep_result(o)
    out.append(_row('5', o.label + ' (comparison)', o, result=result))
    return out


# --- the table --------------------------------------------------------------------------------

SECTIONS = {
    '1': 'realtime 1 kHz, demo program, recording on (one run each)',
    '2': 'realtime 500 Hz, processes + events',
    '3': 'lockstep rate, demo program, recording on (p50/p99: per-tick round trip)',
    '4': 'highest realtime rate with <= 1 % misses outside stalls (one sample per rate)',
    '5': 'lockstep real-time factor: plant + gravity-compensation probe vs the full graph',
}


def _num(row: dict, key: str, fmt: str, scale: float = 1.0) -> str:
    v = row.get(key)
    if v is None:
        return '-'
    return format(v if scale == 1.0 else v * scale, fmt)


def format_rows(table: list[dict]) -> str:
    w = max(len(r['name']) for r in table)
    head = (
        f'{"run":<{w}}  {"p50 µs":>7} {"p99 µs":>7} {"miss %":>7} {"out %":>6} {"stalls":>6} '
        f'{"other":>5}  {"target":<28} {"met":<7} result'
    )
    lines = [
        'whole-graph loop (out % = misses outside VM stalls; latency = measurement published '
        f'-> its command received; other = CPU cores busy outside the run, of {os.cpu_count()})',
        head,
    ]
    section = None
    failures = []
    for r in table:
        if r['section'] != section:
            section = r['section']
            lines.append(f'-- {section}. {SECTIONS[section]}')
        met = '-' if r['met'] is None else ('met' if r['met'] else 'NOT met')
        result = r['result'] if r['ok'] else f'FAILED: {r["error"]} (output below)'
        lines.append(
            f'{r["name"]:<{w}}  {_num(r, "p50_us", ".0f"):>7} {_num(r, "p99_us", ".0f"):>7} '
            f'{_num(r, "miss_rate", ".2f", 100):>7} '
            f'{_num(r, "miss_rate_outside_stalls", ".2f", 100):>6} {_num(r, "stalls", "d"):>6} '
            f'{_num(r, "other_cpu", ".2f"):>5}  {r["target"] or "-":<28} {met:<7} {result}'
        )
        if not r['ok']:
            failures.append(r)
    for r in failures:
        lines += ['', f'output of the failed run "{r["name"]}" (tail):', r['tail']]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='short runs (a smoke test, noisier)')
    p.add_argument(
        '--seconds', type=float, default=None, help='realtime run length, s (30; quick: 4)'
    )
    p.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    p.add_argument('--executor', default='events', help=argparse.SUPPRESS)
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == '--probe-with-plant':
        return probe_main('events', with_plant=argv[1:])
    opts = p.parse_args(argv)
    if opts.probe:
        return probe_main(opts.executor)
    started = time.monotonic()
    global RUNS
    # an upper bound: the rate searches may stop early
    RUNS = Progress('bench_loop', 13 if opts.quick else 5 + 2 + 2 * len(LADDER) + 4, 'runs')
    table = rows(quick=opts.quick, seconds=opts.seconds)
    RUNS.close()
    print(format_rows(table))
    print(f'\n{len(table)} rows, {time.monotonic() - started:.0f} s wall, {os.cpu_count()} CPUs')
    return 0


if __name__ == '__main__':
    sys.exit(main())
