"""The calibration commands (console scripts of hexapod_sim):

    calibrate LOG.mcap [--out robot.yaml] [--model 42|48] [--holdout 0.3] [--preset NAME]
              [--namespace hexapod] [--rate-threshold 1e-5] [--settle 0.1] [--min-samples 5]
              [--seed 0] [--json result.json]
    calibration-poses [--preset NAME] [--poses 24] [--model 42|48] [--settle 0.3]
                      [--measure 0.3] [--candidates 2000] [--seed 0] [--out program.yaml]
    perturb-preset --seed N [--preset NAME] [--joint 5e-4] [--offset 1e-3] [--gain 0]
                   --out true.yaml

``calibrate`` reads the static poses of a log (``samples``), identifies the model
(``identification``) against the nominal preset (``--preset``, the one the controller used),
prints per leg each parameter's nominal and identified value, correction and standard deviation,
the observability of the problem (rank, condition number, O_1, noise amplification) and Daney's
ε (max |residual|) on the fitted and held-out poses, and the direct-kinematics pose error before
and after; ``--out`` writes the calibrated preset (``robot.preset`` of every node). A
rank-deficient problem is reported with its unobservable directions and not solved.

Exit codes: 0 done; 1 not identifiable (rank deficient); 2 bad input (arguments, an unreadable
log, missing topics, too few static poses), always with a message and no traceback.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from hexapod_kinematics.geometry import PresetError, load_preset
from hexapod_sim.calibration.identification import (
    MODELS,
    Calibration,
    CalibrationError,
    PoseSet,
    identify,
    pose_errors,
    required_poses,
)
from hexapod_sim.calibration.machine import (
    JOINT_AMPLITUDE,
    OFFSET_AMPLITUDE,
    write_perturbed_preset,
    write_preset,
)
from hexapod_sim.calibration.poses import program_mapping, select_poses
from hexapod_sim.calibration.samples import StaticPoses, read_static_poses

DEFAULT_PRESET = 'inria_left_hand'


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # exit 2 with the usage, as argparse does, never a traceback
        self.print_usage(sys.stderr)
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        raise SystemExit(2)


def _fail(prog: str, message: str, code: int = 2) -> int:
    print(f'{prog}: error: {message}', file=sys.stderr)
    return code


# --- calibrate -----------------------------------------------------------------------------------


def split_holdout(poses: PoseSet, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit indices, held-out indices): ``round(fraction · N)`` poses held out at random
    (``default_rng(seed)``), never a pose with orientation when some poses lack one (those few
    fix the frame)."""
    n = len(poses)
    eligible = np.arange(n)
    if poses.n_unoriented:
        eligible = np.nonzero(~poses.orientation_measured)[0]
    n_hold = min(round(fraction * n), eligible.size)
    rng = np.random.default_rng(seed)
    held = np.sort(rng.choice(eligible, size=n_hold, replace=False)) if n_hold else eligible[:0]
    fit = np.setdiff1d(np.arange(n), held)
    return fit, held


def _um(x: float) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else f'{x * 1e6:.3g}'


def _length(x: float) -> str:
    """A distance with its unit: µm below 1 mm, else mm."""
    if x is None or not math.isfinite(x):
        return 'n/a'
    return f'{x * 1e6:.2f} µm' if abs(x) < 1e-3 else f'{x * 1e3:.3f} mm'


def _angle(x: float) -> str:
    if x is None or not math.isfinite(x):
        return 'n/a'
    return f'{x * 1e6:.1f} µrad' if abs(x) < 1e-3 else f'{x * 1e3:.3f} mrad'


def _stats(values: np.ndarray) -> tuple[float, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return math.nan, math.nan
    return float(np.max(v)), float(np.sqrt(np.mean(v * v)))


def format_observability(obs, title: str) -> str:
    text = (
        f'{title}: rank {obs.rank} of {obs.n_parameters}, condition number '
        f'{obs.condition:.4g}, O_1 {obs.o1:.4g}, noise amplification {obs.noise_amplification:.4g}'
        f' ({obs.n_poses} poses; column-scaled: lengths in m, gains as gain x mean reading)'
    )
    if not obs.full_rank:
        text += f'\n  RANK DEFICIENT: {obs.n_parameters - obs.rank} unobservable direction(s):'
        text += ''.join(f'\n    - {d}' for d in obs.unobservable)
    return text


def format_leg(leg) -> str:
    obs = leg.observability
    head = (
        f'leg {leg.leg}: rank {obs.rank}/{obs.n_parameters}, condition {obs.condition:.4g}, '
        f'O_1 {obs.o1:.4g}, noise amplification {obs.noise_amplification:.3g}; residual σ '
        f'{_um(leg.sigma)} µm, ε fit {_um(leg.eps_fit)} µm, ε held-out {_um(leg.eps_holdout)} µm'
    )
    lines = [
        head,
        f'  {"parameter":<10}{"nominal":>16}{"identified":>16}{"correction":>14}{"std":>12}',
    ]
    for name, nom, ide, std in zip(leg.names, leg.nominal, leg.identified, leg.std, strict=True):
        if name == 'gain':
            row = (f'{nom:>16.9f}{ide:>16.9f}{(ide - nom) * 1e6:>10.2f} ppm'
                   f'{std * 1e6:>8.2f} ppm')  # fmt: skip
        else:
            row = (f'{nom * 1e3:>13.6f} mm{ide * 1e3:>13.6f} mm{(ide - nom) * 1e6:>11.3f} µm'
                   f'{std * 1e6:>9.3f} µm')  # fmt: skip
        lines.append(f'  {name:<10}{row}')
    return '\n'.join(lines)


def _accuracy_rows(nominal, calibration: Calibration, sets) -> tuple[str, dict]:
    lines = [f'  {"":<34}{"nominal model":>18}{"calibrated":>18}']
    out = {}
    for label, poses in sets:
        if poses is None or len(poses) == 0:
            continue
        dp0, da0 = pose_errors(nominal, poses)
        dp1, da1 = pose_errors(calibration.geometry, poses)
        (p0m, p0r), (p1m, p1r) = _stats(dp0), _stats(dp1)
        (a0m, a0r), (a1m, a1r) = _stats(da0), _stats(da1)
        lines.append(f'  {label + f" ({len(poses)})":<34}')
        lines.append(f'  {"  position max":<34}{_length(p0m):>18}{_length(p1m):>18}')
        lines.append(f'  {"  position RMS":<34}{_length(p0r):>18}{_length(p1r):>18}')
        lines.append(f'  {"  orientation max":<34}{_angle(a0m):>18}{_angle(a1m):>18}')
        lines.append(f'  {"  orientation RMS":<34}{_angle(a0r):>18}{_angle(a1r):>18}')
        out[label] = {
            'poses': len(poses),
            'nominal_position_max': p0m, 'nominal_position_rms': p0r,
            'calibrated_position_max': p1m, 'calibrated_position_rms': p1r,
            'nominal_orientation_max': a0m, 'calibrated_orientation_max': a1m,
        }  # fmt: skip
    return '\n'.join(lines), out


def calibration_summary(calibration: Calibration) -> dict:
    """The numbers of a calibration as plain data (for --json and the preset's section)."""
    legs = []
    for leg in calibration.legs:
        legs.append(
            {
                'leg': leg.leg,
                'names': list(leg.names),
                'nominal': leg.nominal.tolist(),
                'identified': leg.identified.tolist(),
                'std': leg.std.tolist(),
                'rank': leg.observability.rank,
                'condition': leg.observability.condition,
                'o1': leg.observability.o1,
                'sigma': leg.sigma,
                'eps_fit': leg.eps_fit,
                'eps_holdout': leg.eps_holdout,
            }
        )
    obs = calibration.observability
    return {
        'model': calibration.model,
        'identifiable': calibration.identifiable,
        'poses_fit': calibration.n_fit,
        'poses_holdout': calibration.n_holdout,
        'poses_without_orientation': calibration.n_unoriented,
        'rank': obs.rank,
        'parameters': obs.n_parameters,
        'condition': obs.condition,
        'o1': obs.o1,
        'noise_amplification': obs.noise_amplification,
        'unobservable': list(obs.unobservable),
        'legs': legs,
    }


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def _calibrate_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='calibrate',
        description='Kinematic calibration of a 6-UPS from a log (Merlet ch. 10, IK method).',
    )
    p.add_argument('log', help='MCAP log with legs/joint_states and platform/pose_measured')
    p.add_argument('--out', help='write the calibrated preset (robot.preset of every node)')
    p.add_argument('--model', type=int, choices=MODELS, default=42,
                   help='42: A_i, B_i, leg offsets; 48: plus sensor gains')  # fmt: skip
    p.add_argument('--holdout', type=float, default=0.3,
                   help='fraction of the static poses kept out of the fit')  # fmt: skip
    p.add_argument('--preset', default=DEFAULT_PRESET,
                   help='the nominal preset the controller used (name or path)')  # fmt: skip
    p.add_argument('--namespace', default='hexapod')
    p.add_argument('--rate-threshold', type=float, default=1e-5,
                   help='m/s: a tick is static when every leg rate is below this')  # fmt: skip
    p.add_argument('--settle', type=float, default=0.1,
                   help='s dropped at the start of every rest')  # fmt: skip
    p.add_argument('--min-samples', type=int, default=5,
                   help='tracker samples a rest needs to count as a pose')  # fmt: skip
    p.add_argument('--seed', type=int, default=0, help='seed of the hold-out choice')
    p.add_argument('--json', help='also write the numbers to this JSON file')
    return p


def run_calibration(opts) -> tuple[int, dict]:
    """``calibrate`` with parsed options: (exit code, result mapping); prints the report."""
    prog = 'calibrate'
    if not (0.0 <= opts.holdout < 1.0):
        return _fail(prog, f'--holdout must be in [0, 1), got {opts.holdout}'), {}
    try:
        nominal = load_preset(opts.preset)
    except PresetError as exc:
        return _fail(prog, f'--preset: {exc}'), {}
    try:
        static: StaticPoses = read_static_poses(
            opts.log,
            opts.namespace,
            rate_threshold=opts.rate_threshold,
            settle=opts.settle,
            min_samples=opts.min_samples,
            progress=True,
        )
    except CalibrationError as exc:
        return _fail(prog, str(exc)), {}
    poses = static.poses
    n = len(poses)
    fit_idx, held_idx = split_holdout(poses, opts.holdout, opts.seed)
    unoriented = int(np.count_nonzero(~poses.orientation_measured[fit_idx]))
    need = required_poses(opts.model, unoriented)
    if fit_idx.size < need:
        k = 7 if opts.model == 42 else 8
        total = math.ceil(need / (1.0 - opts.holdout)) if opts.holdout else need
        return _fail(
            prog,
            f'{opts.log}: {n} static poses (rests with >= {opts.min_samples} tracker samples), '
            f'{held_idx.size} held out (--holdout {opts.holdout:g}), {fit_idx.size} left to fit; '
            f'the {opts.model}-parameter model needs at least {need} ({k} parameters per leg, '
            f'one equation per leg and pose'
            + (', 3 more unknowns per pose without orientation' if unoriented else '')
            + f'): record at least {total} static poses (calibration-poses writes a program)',
        ), {}
    fit = poses.subset(fit_idx)
    holdout = poses.subset(held_idx) if held_idx.size else None
    print(
        f'calibrate: {opts.log}: {static.tracker_samples} tracker samples, {static.rests} rests, '
        f'{n} static poses ({poses.n_unoriented} without orientation); fitting {len(fit)}, '
        f'holding out {held_idx.size}; model {opts.model}; nominal preset {nominal.name}'
    )
    spreads = np.array([w.position_spread for w in static.windows])
    samples = np.array([w.samples for w in static.windows])
    print(
        f'  tracker samples per pose {samples.min()}..{samples.max()}, position spread within '
        f'a pose (RMS) up to {_length(float(spreads.max()))}'
    )
    try:
        calibration = identify(fit, nominal.geometry, opts.model, holdout)
    except CalibrationError as exc:
        return _fail(prog, str(exc)), {}
    result = calibration_summary(calibration)
    result['log'] = str(opts.log)
    print()
    print(format_observability(calibration.observability, 'identification Jacobian'))
    if not calibration.identifiable:
        print(
            f'\nnot identified: the data determine {calibration.observability.rank} of the '
            f'{calibration.observability.n_parameters} parameters; no preset written'
            + (
                ' (measure the orientation at one pose at least: a tracker with orientation, '
                'plant.tracker.position_only false)'
                if calibration.n_unoriented == calibration.n_fit
                else ''
            )
        )
        for leg in calibration.legs:
            if not leg.observability.full_rank:
                print(format_observability(leg.observability, f'  leg {leg.leg}'))
        return 1, result
    for leg in calibration.legs:
        print()
        print(format_leg(leg))
    text, accuracy = _accuracy_rows(
        nominal.geometry, calibration, (('fitted poses', fit), ('held-out poses', holdout))
    )
    result['pose_error'] = accuracy
    print('\npose error of the direct kinematics from the leg readings, against the tracker:')
    print(text)
    if opts.out:
        section = {
            'log': str(opts.log),
            'date': dt.datetime.now(dt.UTC).strftime('%Y-%m-%dT%H:%M:%SZ'),
            'nominal_preset': nominal.name,
            'model': opts.model,
            'poses_fit': calibration.n_fit,
            'poses_holdout': calibration.n_holdout,
            'condition': float(calibration.observability.condition),
            'std_max': float(max(np.max(leg.std) for leg in calibration.legs)),
            'eps_fit': [float(leg.eps_fit) for leg in calibration.legs],
        }
        try:
            write_preset(
                opts.out,
                nominal,
                calibration.geometry,
                name=f'{nominal.name}_calibrated',
                description=f'{nominal.name} calibrated from {Path(opts.log).name} '
                f'({opts.model}-parameter model, {calibration.n_fit} poses)',
                header=f'Calibrated preset written by calibrate (hexapod_sim.calibration; Merlet '
                f'ch. 10, IK method)\nfrom {opts.log}; schema: config/robots/*.yaml. Use it as '
                'robot.preset (a path) for the\ncontroller-side nodes.',
                extra={'calibration': section},
            )
        except (OSError, PresetError) as exc:
            return _fail(prog, f'--out {opts.out}: {exc}'), result
        print(f'\ncalibrated preset: {opts.out} (robot.preset={opts.out})')
        result['out'] = str(opts.out)
    return 0, result


def calibrate_main(argv=None) -> int:
    opts = _calibrate_parser().parse_args(sys.argv[1:] if argv is None else argv)
    code, result = run_calibration(opts)
    if opts.json and result:
        Path(opts.json).write_text(json.dumps(_json_safe(result), indent=1))
    return code


# --- calibration-poses ---------------------------------------------------------------------------


def poses_main(argv=None) -> int:
    p = _Parser(
        prog='calibration-poses',
        description='Calibration poses maximising O_1 inside the guard workspace, written as a '
        'trajectory program (move, settle, measure).',
    )
    p.add_argument('--preset', default=DEFAULT_PRESET, help='robot preset (name or path)')
    p.add_argument('--poses', type=int, default=24, help='calibration poses besides home')
    p.add_argument('--model', type=int, choices=MODELS, default=42)
    p.add_argument('--settle', type=float, default=0.3, help='s of rest before measuring')
    p.add_argument('--measure', type=float, default=0.3, help='s of measurement at rest')
    p.add_argument('--start-time', type=float, default=0.5, help='s, the program start')
    p.add_argument('--candidates', type=int, default=2000, help='random poses to choose from')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--out', default='calibration_program.yaml', help='the program file')
    opts = p.parse_args(sys.argv[1:] if argv is None else argv)
    prog = p.prog
    if opts.candidates < opts.poses:
        return _fail(prog, '--candidates must be at least --poses')
    try:
        preset = load_preset(opts.preset)
        selection = select_poses(
            preset, opts.poses, model=opts.model, candidates=opts.candidates, seed=opts.seed
        )
        program, end = program_mapping(
            selection, preset, settle=opts.settle, measure=opts.measure,
            start_time=opts.start_time,
        )  # fmt: skip
    except (PresetError, ValueError) as exc:
        return _fail(prog, str(exc))
    write_program(
        opts.out, program, selection, preset, end,
        seed=opts.seed, settle=opts.settle, measure=opts.measure, model=opts.model,
    )  # fmt: skip
    obs = selection.observability
    print(
        f'{prog}: {len(selection) - 1} poses + home for {preset.name} from '
        f'{selection.accepted} candidates the guard accepts with margin '
        f'({selection.candidates} drawn), {selection.dropped} dropped as unreachable'
    )
    print(format_observability(obs, 'expected identification Jacobian (nominal model)'))
    print(
        f'worst parameter standard deviation per unit residual noise: '
        f'{selection.std_per_noise:.3g} (e.g. {selection.std_per_noise:.3g} µm for 1 µm)'
    )
    print(f'program: {opts.out}, ends by t = {end:.1f} s (sim); run it with the tracker on')
    return 0


def write_program(
    path, program: dict, selection, preset, end: float, *, seed, settle, measure, model
) -> None:
    """The program YAML with a header saying what it is and when it ends."""
    obs = selection.observability
    header = (
        f'# Calibration program for {preset.name}: {len(selection) - 1} poses + home, chosen by\n'
        f'# calibration-poses (seed {seed}) to maximise O_1 inside the guard workspace\n'
        f'# (O_1 {obs.o1:.4g}, condition {obs.condition:.4g}, model {model}). Each pose: the '
        f'move,\n# then {settle:g} s to settle and {measure:g} s to measure (one wait '
        f'step). Ends by t = {end:.1f} s.\n'
        '# Schema: hexapod_control/trajectory_program.py (trajectory.program).\n'
    )
    text = yaml.safe_dump(program, sort_keys=False, default_flow_style=None, width=99)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(header + text, encoding='utf-8')


# --- perturb-preset ------------------------------------------------------------------------------


def perturb_main(argv=None) -> int:
    p = _Parser(
        prog='perturb-preset',
        description='Write a seeded perturbation of a preset: the machine as built, for '
        'plant.true.preset.',
    )
    p.add_argument('--preset', default=DEFAULT_PRESET, help='the nominal preset (name or path)')
    p.add_argument('--seed', type=int, required=True)
    p.add_argument('--joint', type=float, default=JOINT_AMPLITUDE,
                   help='m, uniform amplitude on every joint-centre coordinate')  # fmt: skip
    p.add_argument('--offset', type=float, default=OFFSET_AMPLITUDE,
                   help='m, uniform amplitude of the leg offsets')  # fmt: skip
    p.add_argument('--gain', type=float, default=0.0,
                   help='relative uniform amplitude of the sensor gains')  # fmt: skip
    p.add_argument('--out', required=True, help='the preset file to write')
    opts = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        preset = load_preset(opts.preset)
        true = write_perturbed_preset(
            opts.out, preset, opts.seed, opts.joint, opts.offset, opts.gain
        )
    except (PresetError, ValueError, OSError) as exc:
        return _fail(p.prog, str(exc))
    g, g0 = true.geometry, preset.geometry
    dA = np.abs(g.base_points - g0.base_points).max()
    dB = np.abs(g.platform_points - g0.platform_points).max()
    print(
        f'{opts.out}: {true.name}; max |ΔA| {dA * 1e3:.3f} mm, max |ΔB| {dB * 1e3:.3f} mm, '
        f'max |offset| {np.abs(g.leg_offsets).max() * 1e3:.3f} mm\n'
        f'simulate it: bringup --set plant:plant.true.preset={opts.out}'
    )
    return 0
