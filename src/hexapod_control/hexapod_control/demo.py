"""``make demo``: the whole graph on the demo trajectory, then the metrics table and figures.

    python -m hexapod_control.demo [--program demo_program.yaml] [--duration 7.0]
                                   [--realtime-rate 500] [--realtime-layout composed]
                                   [--no-realtime] [--runs-dir runs]

Two runs of the complete graph (trajectory -> guard -> ik -> controller <- dk_observer <- plant,
computed torque, ideal sensors) on ``config/demo_program.yaml`` (a pose step, a second pose, a
fast tilted circle, back home), each started through ``bringup`` exactly as a user would:

1. ``lockstep``, separate processes, 1 kHz: the plant waits for the answer to each tick, so the
   run is deterministic and shows the controller's tracking as designed.
2. ``realtime`` on the wall clock (default: composed in one process on the EventsExecutor at
   500 Hz, the rate this 2-core VM sustains; see the README): shows loop latency and deadline
   misses, and what missed ticks do to tracking.

Each run writes ``runs/demo-<stamp>-<mode>.mcap`` and a PNG of tracking error and leg forces next
to it; the table compares the runs. The demo holds a private ROS domain (LOCALHOST discovery) for
its runs unless ``ROS_DOMAIN_ID`` is set. Exit code: 0, or that of the first run that failed.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import sys
from pathlib import Path

from hexapod_kinematics.geometry import find_config_file
from hexapod_kinematics.ros.graph_run import graph_environment, run_bringup
from hexapod_sim.report import format_columns, metrics_from_series, plot, read_series


@dataclasses.dataclass(frozen=True)
class Run:
    name: str
    what: str
    layout: str
    sets: tuple[str, ...]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    p.add_argument('--program', default='demo_program.yaml', help='a path or a name in config/')
    p.add_argument(
        '--duration', type=float, default=7.0, help='s of sim time (the demo program ends ~6.5 s)'
    )
    p.add_argument('--runs-dir', default='runs', help='where the logs and figures go')
    p.add_argument('--realtime-rate', type=float, default=500.0, help='Hz of the realtime run')
    p.add_argument('--realtime-layout', choices=('composed', 'processes'), default='composed')
    p.add_argument('--no-realtime', action='store_true', help='only the lockstep run')
    return p


def _plan(opts) -> list[Run]:
    runs = [
        Run(
            'lockstep',
            'separate processes, lockstep at 1 kHz (deterministic)',
            'processes',
            ('*:timing.mode=lockstep', '*:timing.rate=1000'),
        )
    ]
    if not opts.no_realtime:
        runs.append(
            Run(
                'realtime',
                f'{opts.realtime_layout}, realtime at {opts.realtime_rate:g} Hz on the wall clock',
                opts.realtime_layout,
                ('*:timing.mode=realtime', f'*:timing.rate={opts.realtime_rate:g}'),
            )
        )
    return runs


def _bringup(run: Run, log: Path, env: dict, duration: float, program: Path) -> int:
    args = ['--layout', run.layout]
    for s in (
        *run.sets,
        f'plant:timing.duration={duration:g}',
        f'plant:recording.path={log}',
        f'trajectory:trajectory.program={program}',
    ):
        args += ['--set', s]
    return run_bringup(f'{run.name}: {run.what}', args, env)


def main(argv=None) -> int:
    opts = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    program = find_config_file(opts.program)
    stamp = dt.datetime.now(dt.UTC).strftime('%Y%m%dT%H%M%SZ')
    runs_dir = Path(opts.runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    columns, figures = {}, []
    with graph_environment() as env:
        print(
            f'demo: {program}, {opts.duration:g} s of sim time per run, '
            f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}'
        )
        for run in _plan(opts):
            log = runs_dir / f'demo-{stamp}-{run.name}.mcap'
            code = _bringup(run, log, env, opts.duration, program)
            if code != 0:
                print(f'demo: the {run.name} run failed (exit {code})', file=sys.stderr)
                return code
            series = read_series(log)
            for w in series.warnings:
                print(f'demo: warning: {w}', file=sys.stderr)
            columns[run.name] = metrics_from_series(series)
            figures.append(plot(series, log.with_suffix('.png'), columns[run.name]))
    print('\n' + format_columns(columns))
    for f in figures:
        print(f'figure: {f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
