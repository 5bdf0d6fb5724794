"""``bringup``: run the whole graph from a venv: one process per node, composed in one process, or
split in two (the machine side and the controller stack).

    bringup [--layout processes|composed|split] [--executor events|single] [--pin auto|none]
            [--params-file config/hexapod.yaml] [--namespace hexapod]
            [--nodes a,b,...] [--without guard] [--with foxglove] [--set node:param=value ...]
            [--respawn [--respawn-delay 0.5] [--respawn-max 5]]

``processes`` (default) is what ``ros2 run`` / ``ros2 launch`` give: one process per node, one
params file, SIGINT/SIGTERM forwarded once, children reaped, every exit code reported. A node that
dies is reported and, by default, stops the graph cleanly (exit 1); with ``--respawn`` it is
started again and rejoins the running loop, the platform held meanwhile by the rest of the loop
(``hexapod_control.supervision``; the plant, the clock, is never respawned). ``composed`` puts
the same node classes in one process on one executor (like a ROS 2 component container); the
plant's loop drives it. ``split`` is how a real installation runs: the plant (the machine-side
driver, with its recorder) in one process and the controller stack (trajectory, guard, ik,
dk_observer, controller) composed in another, each pinned to a core of its own where the
machine has two or more (``--pin``). Either way the graph ends when the plant
ends (its ``timing.duration``) or on SIGINT. ROS installs use ``ros2 launch hexapod_control
hexapod.launch.py``, which reads the same node list (``hexapod_control.graph``).

``--with`` adds extras (a comma list; today ``foxglove``, the live view): each runs in a process
of its own in every layout (never on the loop's executor, so it costs the loop's thread
nothing), starts before the loop, stops with it, and an extra that fails is reported while the
loop goes on.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from hexapod_control.graph import (
    DEFAULT_NAMESPACE,
    DEFAULT_PARAMS,
    EXTRAS,
    GRAPH,
    NodeSpec,
    select,
)
from hexapod_control.supervision import END, RESPAWN, Supervisor
from hexapod_kinematics.geometry import PresetError, find_config_file
from hexapod_kinematics.ros.executor import EXECUTORS, run_graph
from hexapod_kinematics.ros.params import ConfigError
from hexapod_kinematics.ros.shm import remove_dead_segments

WITHOUT_GUARD_REMAP = 'platform/reference_safe:=platform/reference'
"""Without the guard, ik and controller read the trajectory's reference directly."""
LAYOUTS = ('processes', 'composed', 'split')


@dataclasses.dataclass(frozen=True)
class ProcessPlan:
    """One child process of the graph: the nodes it runs (composed if more than one) and the
    cores it is pinned to (None: wherever the OS puts it)."""

    name: str
    specs: tuple[NodeSpec, ...]
    cpus: frozenset[int] | None = None


def plan_processes(layout: str, specs: tuple[NodeSpec, ...], pin: str = 'auto'):
    """The processes of the loop's nodes in a ``processes`` or ``split`` layout (the extras run
    beside them: ``Extras``)."""
    specs = tuple(s for s in specs if not s.extra)
    if layout == 'processes':
        return [ProcessPlan(s.name, (s,)) for s in specs]
    plant = tuple(s for s in specs if s.drives_time)
    stack = tuple(s for s in specs if not s.drives_time)
    cores = sorted(os.sched_getaffinity(0))
    pinned = pin == 'auto' and len(cores) >= 2
    out = []
    if stack:
        out.append(ProcessPlan('stack', stack, frozenset(cores[1:]) if pinned else None))
    if plant:
        out.append(ProcessPlan('plant', plant, frozenset(cores[:1]) if pinned else None))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--layout', choices=LAYOUTS, default='processes')
    p.add_argument('--executor', choices=EXECUTORS, default='events')
    p.add_argument(
        '--params-file',
        default=DEFAULT_PARAMS,
        help='ROS params file (a path, or a name in config/)',
    )
    p.add_argument('--namespace', default=DEFAULT_NAMESPACE)
    p.add_argument('--nodes', default=None, help='comma-separated subset of the graph')
    p.add_argument('--without', default=None, help='comma-separated nodes to leave out')
    p.add_argument(
        '--with',
        dest='extras',
        default=None,
        help=f'comma-separated extras to start as well: {", ".join(EXTRAS)}',
    )
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE:PARAM=VALUE',
        help="parameter override for one node ('*' for all), e.g. plant:timing.mode=lockstep",
    )
    p.add_argument(
        '--pin',
        choices=('auto', 'none'),
        default='auto',
        help='split layout: pin the plant and the stack to a core each (auto: if >= 2 cores)',
    )
    p.add_argument(
        '--respawn',
        action='store_true',
        help='restart a loop node that dies (processes/split layouts; never the plant, which is '
        'the clock); it rejoins the running loop. Without it a dead node stops the graph',
    )
    p.add_argument(
        '--respawn-delay', type=float, default=0.5, help='s before a respawn (default 0.5)'
    )
    p.add_argument(
        '--respawn-max', type=int, default=5, help='respawns per node before the graph stops'
    )
    p.add_argument('--extra-params', action='append', default=[], help=argparse.SUPPRESS)
    return p


def _overrides(items: list[str], specs: tuple[NodeSpec, ...]) -> dict[str, dict[str, object]]:
    """``node:param=value`` items → {node: {param: value}} (values parsed as YAML scalars)."""
    out: dict[str, dict[str, object]] = {s.name: {} for s in specs}
    for item in items:
        node, sep, assignment = item.partition(':')
        name, eq, value = assignment.partition('=')
        if not sep or not eq or not name:
            raise ConfigError(f'--set expects NODE:PARAM=VALUE, got {item!r}')
        targets = list(out) if node == '*' else [node]
        for t in targets:
            if t not in out:
                raise ConfigError(f'--set: node {t!r} is not in the graph {sorted(out)}')
            out[t][name] = yaml.safe_load(value) if value != '' else ''
    return out


def write_overrides(overrides: dict[str, dict[str, object]]) -> Path | None:
    """The overrides as a second params file with one ``/**/<node>`` section per node.

    rcl applies node-specific params-file sections after ``-p`` rules, so ``-p`` cannot override a
    value that config/hexapod.yaml sets in a node's section; a later params file can.
    """
    sections = {
        f'/**/{node}': {'ros__parameters': values} for node, values in overrides.items() if values
    }
    if not sections:
        return None
    fd, name = tempfile.mkstemp(prefix='hexapod-overrides-', suffix='.yaml')
    with os.fdopen(fd, 'w') as f:
        yaml.safe_dump(sections, f)
    return Path(name)


def _node_ros_args(spec: NodeSpec, specs, params: list[Path], namespace: str) -> list[str]:
    args = ['--ros-args', '-r', f'__ns:=/{namespace}']
    for p in params:
        args += ['--params-file', str(p)]
    if spec.name in ('ik', 'controller') and 'guard' not in {s.name for s in specs}:
        args += ['-r', WITHOUT_GUARD_REMAP]
    return args


def _command(plan: ProcessPlan, specs, params: list[Path], namespace: str, executor: str):
    if len(plan.specs) > 1:  # a composed group: this launcher, for those nodes
        cmd = [sys.executable, '-m', 'hexapod_control.bringup', '--layout', 'composed']
        cmd += ['--nodes', ','.join(s.name for s in plan.specs), '--namespace', namespace]
        cmd += ['--executor', executor, '--params-file', str(params[0])]
        for extra in params[1:]:
            cmd += ['--extra-params', str(extra)]
        return cmd
    (spec,) = plan.specs
    exe = Path(sys.prefix) / 'bin' / spec.executable
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', spec.module]
    return [*cmd, '--executor', executor, *_node_ros_args(spec, specs, params, namespace)]


class Extras:
    """The extras' processes (the live view): each started before the loop, stopped (SIGINT,
    then SIGKILL after 10 s) and reaped by :meth:`stop` once the loop has ended; one that fails is
    reported once and the loop goes on. The loop's own processes are ``run_processes``'s (or,
    composed, this process's: ``run_graph`` handles SIGINT/SIGTERM there)."""

    def __init__(self):
        self.procs: dict[str, subprocess.Popen] = {}
        self.reported: set[str] = set()

    def start(self, spec: NodeSpec, specs, params: list[Path], namespace: str, executor: str):
        cmd = _command(ProcessPlan(spec.name, (spec,)), specs, params, namespace, executor)
        self.procs[spec.name] = subprocess.Popen(cmd, env=dict(os.environ, **{CHILD_ENV: '1'}))

    def report_failures(self) -> None:
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is None or rc in (0, -signal.SIGINT) or name in self.reported:
                continue
            self.reported.add(name)
            print(
                f'[bringup] extra {name} exited with code {rc}; the loop goes on',
                file=sys.stderr,
                flush=True,
            )

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for name, proc in self.procs.items():
            _wait(name, proc, max(0.1, deadline - time.monotonic()))


def run_processes(
    plans, specs, params: list[Path], namespace: str, executor: str, supervisor=None
) -> int:
    """One child process per plan; returns the graph's exit code (0 when the plant ended
    normally or the graph was stopped by SIGINT/SIGTERM with every node exiting 0).

    A child that dies while the graph runs is handled by ``supervisor``
    (``hexapod_control.supervision``: stop the graph, or respawn it). Stopping sends SIGINT once
    to every child still running (the plant first, so the machine side ends and finalises its
    log), waits up to 10 s, then kills; the exit code of every child is reported.
    """
    clock = {p.name for p in plans if any(s.drives_time for s in p.specs)}
    supervisor = supervisor or Supervisor(clock)
    extras = Extras()  # stopped after the loop's processes
    by_name = {p.name: p for p in plans}
    procs: dict[str, subprocess.Popen] = {}
    signalled: set[str] = set()
    final: dict[str, int] = {}
    stopping = False

    def forward(signum, _frame):
        nonlocal stopping
        stopping = True
        for name, proc in procs.items():
            if proc.poll() is None and name not in signalled:
                signalled.add(name)
                proc.send_signal(signum)

    def launch(plan: ProcessPlan) -> None:
        cpus = plan.cpus
        procs[plan.name] = subprocess.Popen(
            _command(plan, specs, params, namespace, executor),
            env=dict(os.environ, **{CHILD_ENV: '1'}),
            preexec_fn=(lambda c=cpus: os.sched_setaffinity(0, c)) if cpus else None,
        )
        signalled.discard(plan.name)

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        for spec in specs:
            if spec.extra:
                extras.start(spec, specs, params, namespace, executor)
        for plan in plans:
            launch(plan)
            if plan.cpus:
                print(f'[bringup] {plan.name} pinned to cpu {sorted(plan.cpus)}', flush=True)
        while not stopping:
            now = time.monotonic()
            extras.report_failures()  # the loop goes on
            decision = None
            for name, proc in procs.items():
                rc = proc.poll()
                if rc is None or name in final:
                    continue
                final[name] = rc
                decision = supervisor.exited(name, rc, now)
                stream = sys.stdout if decision.action == END else sys.stderr
                print(f'[bringup] {decision.message}', file=stream, flush=True)
                if decision.action != RESPAWN:
                    break
            if decision is not None and decision.action != RESPAWN:
                code = decision.code
                break
            for name in supervisor.due(now):
                del final[name]
                _remove_dead_segments()  # the killed node's shared memory (module shm)
                launch(by_name[name])
                print(f'[bringup] node {name} respawned (pid {procs[name].pid})', flush=True)
            time.sleep(0.05)
    finally:
        order = sorted(procs, key=lambda n: n not in clock)  # the plant first
        for name in order:
            proc = procs[name]
            if proc.poll() is None and name not in signalled:
                signalled.add(name)
                proc.send_signal(signal.SIGINT)
            if name in clock:  # the machine side ends (and finalises its log) first
                _wait(name, proc, 10.0)
        deadline = time.monotonic() + 10.0
        for name in order:
            _wait(name, procs[name], max(0.1, deadline - time.monotonic()))
        for s, handler in old.items():
            signal.signal(s, handler)
        extras.stop()
    codes = {n: p.returncode for n, p in procs.items()}
    restarted = supervisor.respawns
    summary = ', '.join(
        f'{n} {c}' + (f' (respawned {restarted[n]}x)' if restarted.get(n) else '')
        for n, c in codes.items()
    )
    print(f'[bringup] exit codes: {summary}', flush=True)
    if code == 0 and any(c != 0 for n, c in codes.items() if n not in final):
        code = 1  # a node that did not stop cleanly when asked
    return code


def _wait(name: str, proc: subprocess.Popen, timeout: float) -> None:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        print(f'[bringup] node {name} ignored SIGINT; killing it', file=sys.stderr, flush=True)
        proc.kill()
        proc.wait()


def run_composed(specs, params: list[Path], namespace: str, executor_kind: str) -> int:
    """Every loop node of ``specs`` in this process on one executor; the extras each in a
    process of their own (started first, stopped when the loop ends)."""
    remap = 'guard' not in {s.name for s in specs}

    def factory(spec: NodeSpec):
        def build():
            cli_args = None
            if remap and spec.name in ('ik', 'controller'):
                cli_args = ['--ros-args', '-r', WITHOUT_GUARD_REMAP]
            return spec.node_class()(cli_args=cli_args)

        return build

    argv = ['bringup', *_node_ros_args(GRAPH[0], GRAPH, params, namespace)]
    loop = [factory(spec) for spec in specs if not spec.extra]
    if not any(spec.extra for spec in specs):
        return run_graph(loop, argv, executor_kind)
    extras = Extras()
    try:
        for spec in specs:
            if spec.extra:
                extras.start(spec, specs, params, namespace, executor_kind)
        return run_graph(loop, argv, executor_kind)
    finally:
        extras.report_failures()
        extras.stop()


CHILD_ENV = 'HEXAPOD_BRINGUP_CHILD'
"""Set for the processes bringup starts: only the top-level bringup (before it starts any) and
its supervisor (before a respawn) remove dead participants' shared memory, never a child while
its siblings create theirs."""


def _remove_dead_segments() -> None:
    if os.environ.get(CHILD_ENV) == '1':
        return
    removed = remove_dead_segments()
    if removed:
        print(
            f'[bringup] removed the Fast DDS shared memory of {len(removed)} dead '
            'participants and ports (a killed process left them; they stall the living)',
            flush=True,
        )


def main(argv=None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    _remove_dead_segments()
    try:
        specs = select(args.nodes, args.without, args.extras)
        params = [find_config_file(args.params_file)]
        extra = write_overrides(_overrides(args.set, specs))
    except (ValueError, PresetError) as exc:
        print(f'[bringup] {exc}', file=sys.stderr)
        return 2
    if extra is not None:
        params.append(extra)
    params += [Path(p) for p in args.extra_params]
    try:
        if args.layout == 'composed':
            if args.respawn:
                print(
                    '[bringup] --respawn needs separate processes (--layout processes or split): '
                    'composed, a dead node is the whole graph',
                    file=sys.stderr,
                )
                return 2
            return run_composed(specs, params, args.namespace, args.executor)
        plans = plan_processes(args.layout, specs, args.pin)
        clock = {p.name for p in plans if any(s.drives_time for s in p.specs)}
        try:
            supervisor = Supervisor(clock, args.respawn, args.respawn_max, args.respawn_delay)
        except ValueError as exc:
            print(f'[bringup] --respawn-max/--respawn-delay: {exc}', file=sys.stderr)
            return 2
        return run_processes(plans, specs, params, args.namespace, args.executor, supervisor)
    finally:
        if extra is not None:
            extra.unlink(missing_ok=True)


if __name__ == '__main__':
    raise SystemExit(main())
