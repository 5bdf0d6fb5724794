"""``make calibrate-demo``: calibrate a seeded machine from its own log, then control it with
what was identified.

    python -m hexapod_sim.calibration.demo [--runs-dir runs] [--seed 7] [--poses 20]
        [--joint 5e-4] [--offset 1e-3] [--tracker-rate 500] [--noise-position 1e-6]
        [--noise-orientation 5e-6] [--program demo_program.yaml] [--duration 7.0]
        [--layout composed]

1. The machine as built: ``inria_left_hand`` with every joint-centre coordinate moved by
   U(±0.5 mm) and every leg offset by U(±1 mm) (``perturb-preset``, seed ``--seed``), the plant's
   ``plant.true.preset``; every other node believes the nominal preset.
2. The calibration program (``calibration-poses``): ``--poses`` poses maximising O_1, each
   reached, settled and measured by the simulated laser tracker (``plant.tracker.*``, 1 µm /
   5 µrad per sample at 500 Hz by default), run by the trajectory node (lockstep, 500 Hz).
3. ``calibrate`` on that log: the per-leg table and the calibrated preset.
4. The demo trajectory (``config/demo_program.yaml``) twice on the same machine, lockstep at
   1 kHz: with the nominal preset, then with the calibrated one for the controller-side nodes
   (trajectory, guard, ik, dk_observer, controller); the tracking error is measured against the
   plant's true pose (``platform/pose_truth``). The table and a PNG compare the two.

Every graph is started through ``bringup`` as a separate process (this package does not import
hexapod_control), on a private ROS domain unless ``ROS_DOMAIN_ID`` is set. Files go to
``runs/calibrate-<stamp>-*``. Exit code: 0, or 1 if a step failed (with its message).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from hexapod_kinematics.geometry import PresetError, find_config_file, load_preset
from hexapod_kinematics.ros.graph_run import graph_environment, run_bringup
from hexapod_sim.calibration.cli import run_calibration, write_program
from hexapod_sim.calibration.machine import (
    JOINT_AMPLITUDE,
    OFFSET_AMPLITUDE,
    write_perturbed_preset,
)
from hexapod_sim.calibration.poses import program_mapping, select_poses
from hexapod_sim.report import read_series, tracking_error

CONTROLLER_SIDE = ('trajectory', 'guard', 'ik', 'dk_observer', 'controller')
"""The nodes that believe a preset (the plant is the machine)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='calibrate-demo', description=__doc__.split('\n\n')[0])
    p.add_argument('--runs-dir', default='runs')
    p.add_argument('--preset', default='inria_left_hand')
    p.add_argument('--seed', type=int, default=7, help='seed of the machine as built')
    p.add_argument('--joint', type=float, default=JOINT_AMPLITUDE, help='m, joint-centre error')
    p.add_argument('--offset', type=float, default=OFFSET_AMPLITUDE, help='m, leg-offset error')
    p.add_argument('--poses', type=int, default=20, help='calibration poses besides home')
    p.add_argument('--settle', type=float, default=0.3)
    p.add_argument('--measure', type=float, default=0.3)
    p.add_argument('--calibration-rate', type=float, default=500.0, help='Hz, calibration run')
    p.add_argument('--tracker-rate', type=float, default=500.0, help='Hz')
    p.add_argument('--noise-position', type=float, default=1e-6, help='m per sample')
    p.add_argument('--noise-orientation', type=float, default=5e-6, help='rad per sample')
    p.add_argument('--program', default='demo_program.yaml', help='the validation trajectory')
    p.add_argument('--duration', type=float, default=7.0, help='s (sim) of each validation run')
    p.add_argument('--rate', type=float, default=1000.0, help='Hz of the validation runs')
    p.add_argument('--layout', choices=('composed', 'processes'), default='composed')
    return p


def bringup(name: str, layout: str, sets: list[str], env: dict) -> int:
    """Run one graph to its end (the plant's timing.duration); returns its exit code."""
    args = ['--layout', layout]
    for s in sets:
        args += ['--set', s]
    return run_bringup(name, args, env)


def tracking(log: Path) -> dict:
    """Tracking error of a validation log against the true pose: (t s, position m, angle rad)
    arrays and their RMS / max."""
    series = read_series(log)
    err = tracking_error(series.reference, series.truth)
    if not len(err.t_ns):
        raise RuntimeError(f'{log}: no reference matched to platform/pose_truth')
    return {
        't': (err.t_ns - err.t_ns[0]) * 1e-9,
        'position': err.position,
        'orientation': err.orientation,
        'position_rms': float(np.sqrt(np.mean(err.position**2))),
        'position_max': float(np.max(err.position)),
        'orientation_rms': float(np.sqrt(np.mean(err.orientation**2))),
        'orientation_max': float(np.max(err.orientation)),
    }


def _fmt_length(x: float) -> str:
    return f'{x * 1e6:.2f} µm' if x < 1e-3 else f'{x * 1e3:.3f} mm'


def _fmt_angle(x: float) -> str:
    return f'{x * 1e6:.2f} µrad' if x < 1e-3 else f'{x * 1e3:.3f} mrad'


def table(before: dict, after: dict, accuracy: dict) -> str:
    rows = [
        ('| metric (against platform/pose_truth) | nominal preset | calibrated preset | ratio |'),
        '|---|---|---|---|',
    ]
    for label, key, fmt in (
        ('position error RMS', 'position_rms', _fmt_length),
        ('position error max', 'position_max', _fmt_length),
        ('orientation error RMS', 'orientation_rms', _fmt_angle),
        ('orientation error max', 'orientation_max', _fmt_angle),
    ):
        ratio = before[key] / after[key] if after[key] > 0 else float('inf')
        rows.append(f'| {label} | {fmt(before[key])} | {fmt(after[key])} | {ratio:.0f}x |')
    rows.append(
        f'| identified vs as built, max abs error | | A {_fmt_length(accuracy["A"])}, '
        f'B {_fmt_length(accuracy["B"])}, offsets {_fmt_length(accuracy["offset"])} | |'
    )
    return '\n'.join(rows)


def plot(before: dict, after: dict, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for ax, key, scale, unit in (
        (axes[0], 'position', 1e6, 'µm'),
        (axes[1], 'orientation', 1e6, 'µrad'),
    ):
        for run, label, color in ((before, 'nominal preset', 'tab:red'),
                                  (after, 'calibrated preset', 'tab:blue')):  # fmt: skip
            ax.semilogy(run['t'], np.maximum(run[key] * scale, 1e-6), lw=0.8, color=color,
                        label=f'{label} (RMS {run[key + "_rms"] * scale:.3g} {unit})')  # fmt: skip
        ax.set_ylabel(f'{key} error [{unit}]')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(loc='lower right', framealpha=0.9)
    axes[0].set_title(title)
    axes[1].set_xlabel('time [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    opts = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    stamp = dt.datetime.now(dt.UTC).strftime('%Y%m%dT%H%M%SZ')
    runs = Path(opts.runs_dir)
    runs.mkdir(parents=True, exist_ok=True)
    base = runs / f'calibrate-{stamp}'
    files = {k: Path(f'{base}-{k}') for k in (
        'true.yaml', 'program.yaml', 'calibration.mcap', 'robot.yaml', 'nominal.mcap',
        'calibrated.mcap', 'tracking.png', 'summary.json', 'calibrate.json',
    )}  # fmt: skip
    try:
        nominal = load_preset(opts.preset)
        program = find_config_file(opts.program)
        true = write_perturbed_preset(files['true.yaml'], nominal, opts.seed, opts.joint,
                                      opts.offset)  # fmt: skip
        selection = select_poses(nominal, opts.poses)
        mapping, end = program_mapping(
            selection, nominal, settle=opts.settle, measure=opts.measure
        )
    except (PresetError, ValueError, OSError) as exc:
        print(f'calibrate-demo: {exc}', file=sys.stderr)
        return 1
    write_program(
        files['program.yaml'], mapping, selection, nominal, end,
        seed=0, settle=opts.settle, measure=opts.measure, model=42,
    )  # fmt: skip
    print(
        f'calibrate-demo: the machine as built: {files["true.yaml"]} (seed {opts.seed}, joints '
        f'±{opts.joint * 1e3:g} mm, offsets ±{opts.offset * 1e3:g} mm); calibration program '
        f'{files["program.yaml"]}: {len(selection) - 1} poses + home, O_1 '
        f'{selection.observability.o1:.4g}, ends by {end:.1f} s'
    )
    machine = [f'plant:plant.true.preset={files["true.yaml"]}']
    with graph_environment() as env:
        sets = [
            '*:timing.mode=lockstep',
            f'*:timing.rate={opts.calibration_rate:g}',
            f'plant:timing.duration={end + 0.2:.3f}',
            f'plant:recording.path={files["calibration.mcap"]}',
            f'trajectory:trajectory.program={files["program.yaml"].resolve()}',
            f'plant:plant.tracker.rate={opts.tracker_rate:g}',
            f'plant:plant.tracker.noise_position={opts.noise_position:g}',
            f'plant:plant.tracker.noise_orientation={opts.noise_orientation:g}',
            *machine,
        ]
        if bringup('calibration run (nominal preset, tracker on)', opts.layout, sets, env):
            print('calibrate-demo: the calibration run failed', file=sys.stderr)
            return 1
        print('\n=== calibrate')
        code, result = run_calibration(
            SimpleNamespace(
                log=str(files['calibration.mcap']), out=str(files['robot.yaml']), model=42,
                holdout=0.3, preset=opts.preset, namespace='hexapod', rate_threshold=1e-5,
                settle=0.1, min_samples=5, seed=0,
            )
        )  # fmt: skip
        files['calibrate.json'].write_text(json.dumps(result, indent=1, default=str))
        if code != 0:
            print('calibrate-demo: calibrate failed', file=sys.stderr)
            return 1
        logs = {}
        for label, preset_sets in (
            ('nominal', []),
            ('calibrated', [f'{n}:robot.preset={files["robot.yaml"].resolve()}'
                            for n in CONTROLLER_SIDE]),
        ):  # fmt: skip
            log = files[f'{label}.mcap']
            sets = [
                '*:timing.mode=lockstep',
                f'*:timing.rate={opts.rate:g}',
                f'plant:timing.duration={opts.duration:g}',
                f'plant:recording.path={log}',
                f'trajectory:trajectory.program={program}',
                *machine,
                *preset_sets,
            ]
            if bringup(f'demo trajectory, {label} preset', opts.layout, sets, env):
                print(f'calibrate-demo: the {label} run failed', file=sys.stderr)
                return 1
            logs[label] = log
    before, after = tracking(logs['nominal']), tracking(logs['calibrated'])
    identified = load_preset(files['robot.yaml']).geometry
    accuracy = {
        'A': float(np.abs(identified.base_points - true.geometry.base_points).max()),
        'B': float(np.abs(identified.platform_points - true.geometry.platform_points).max()),
        'offset': float(np.abs(identified.leg_offsets - true.geometry.leg_offsets).max()),
    }
    print(f'\ncalibrate-demo: {program.name} on the machine as built (seed {opts.seed})\n')
    print(table(before, after, accuracy))
    plot(before, after, files['tracking.png'],
         f'{program.name} on {true.name}: tracking error against the true pose')  # fmt: skip
    summary = {
        'true_preset': str(files['true.yaml']),
        'calibrated_preset': str(files['robot.yaml']),
        'logs': {k: str(v) for k, v in logs.items()}
        | {'calibration': str(files['calibration.mcap'])},
        'before': {k: v for k, v in before.items() if not isinstance(v, np.ndarray)},
        'after': {k: v for k, v in after.items() if not isinstance(v, np.ndarray)},
        'identification_error': accuracy,
        'poses': result.get('poses_fit', 0) + result.get('poses_holdout', 0),
    }
    files['summary.json'].write_text(json.dumps(summary, indent=1))
    print(f'\nfigure: {files["tracking.png"]}\nsummary: {files["summary.json"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
