"""``bringup``: run the whole graph from a venv, as separate processes or composed in one process.

    bringup [--layout processes|composed] [--executor events|single]
            [--params-file config/hexapod.yaml] [--namespace hexapod]
            [--nodes a,b,...] [--without guard] [--with foxglove] [--set node:param=value ...]

``processes`` (default) is what ``ros2 run`` / ``ros2 launch`` give: one process per node, one
params file, SIGINT/SIGTERM forwarded, children reaped, a node that fails is reported and stops
the graph. ``composed`` puts the same node classes in one process on one executor (like a ROS 2
component container); the plant's loop drives it. Either way the graph ends when the plant ends
(its ``timing.duration``) or on SIGINT. ROS installs use ``ros2 launch hexapod_control
hexapod.launch.py``, which reads the same node list (``hexapod_control.graph``).

``--with`` adds extras (a comma list; today ``foxglove``, the live view): each runs in a process
of its own in every layout (never on the loop's executor, so it costs the loop's thread
nothing), starts before the loop, stops with it, and an extra that fails is reported while the
loop goes on.
"""

from __future__ import annotations

import argparse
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
from hexapod_kinematics.geometry import PresetError, find_config_file
from hexapod_kinematics.ros.executor import EXECUTORS, run_graph
from hexapod_kinematics.ros.params import ConfigError

WITHOUT_GUARD_REMAP = 'platform/reference_safe:=platform/reference'
"""Without the guard, ik and controller read the trajectory's reference directly."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--layout', choices=('processes', 'composed'), default='processes')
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


class Children:
    """Node processes started by this launcher, every one stopped (SIGINT, then SIGKILL after
    10 s) and reaped by :meth:`stop`. ``forward_signals``: SIGINT/SIGTERM to this process go to
    them as well (the processes layout). The composed layout leaves both signals to rclpy and
    Python's KeyboardInterrupt, which end the graph in this process cleanly; the extras then
    stop with it."""

    def __init__(self, forward_signals: bool = True):
        self.procs: dict[str, subprocess.Popen] = {}
        self.extras: set[str] = set()
        self.stopping = False
        self.reported: set[str] = set()
        self._old = {}
        if forward_signals:
            self._old = {
                s: signal.signal(s, self._forward) for s in (signal.SIGINT, signal.SIGTERM)
            }

    def _forward(self, signum, _frame):
        self.stopping = True
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signum)

    def start(self, spec: NodeSpec, specs, params: list[Path], namespace: str, executor: str):
        exe = Path(sys.prefix) / 'bin' / spec.executable
        cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', spec.module]
        cmd += ['--executor', executor]
        cmd += _node_ros_args(spec, specs, params, namespace)
        self.procs[spec.name] = subprocess.Popen(cmd, env=dict(os.environ))
        if spec.extra:
            self.extras.add(spec.name)

    def failed(self) -> dict[str, int]:
        """The loop nodes that exited with an error; an extra that did is reported once."""
        out = {}
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is None or rc in (0, -signal.SIGINT):
                continue
            if name not in self.extras:
                out[name] = rc
            elif name not in self.reported and not self.stopping:
                self.reported.add(name)
                print(
                    f'[bringup] extra {name} exited with code {rc}; the loop goes on',
                    file=sys.stderr,
                    flush=True,
                )
        return out

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for name, proc in self.procs.items():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f'[bringup] node {name} ignored SIGINT; killing it', file=sys.stderr)
                proc.kill()
                proc.wait()
        for s, handler in self._old.items():
            signal.signal(s, handler)


def run_processes(specs, params: list[Path], namespace: str, executor: str) -> int:
    """One process per node; returns the graph's exit code (0 when the plant ended normally)."""
    children = Children()
    code = 0
    try:
        for spec in sorted(specs, key=lambda s: not s.extra):  # the extras first
            children.start(spec, specs, params, namespace, executor)
        loop = {s.name for s in specs if not s.extra}
        while True:
            failed = children.failed()
            if failed and not children.stopping:
                for n, rc in failed.items():
                    print(
                        f'[bringup] node {n} exited with code {rc}; stopping the graph',
                        file=sys.stderr,
                        flush=True,
                    )
                code = 1
                break
            finished = {n for n, p in children.procs.items() if p.poll() is not None}
            if 'plant' in finished or children.stopping or loop <= finished:
                break
            time.sleep(0.05)
    finally:
        children.stop()
    return code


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
    extras = [spec for spec in specs if spec.extra]
    if not extras:
        return run_graph(loop, argv, executor_kind)
    children = Children(forward_signals=False)
    try:
        for spec in extras:
            children.start(spec, specs, params, namespace, executor_kind)
        return run_graph(loop, argv, executor_kind)
    finally:
        children.failed()  # an extra that failed is reported
        children.stop()


def main(argv=None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        specs = select(args.nodes, args.without, args.extras)
        params = [find_config_file(args.params_file)]
        extra = write_overrides(_overrides(args.set, specs))
    except (ValueError, PresetError) as exc:
        print(f'[bringup] {exc}', file=sys.stderr)
        return 2
    if extra is not None:
        params.append(extra)
    try:
        if args.layout == 'composed':
            return run_composed(specs, params, args.namespace, args.executor)
        return run_processes(specs, params, args.namespace, args.executor)
    finally:
        if extra is not None:
            extra.unlink(missing_ok=True)


if __name__ == '__main__':
    raise SystemExit(main())
