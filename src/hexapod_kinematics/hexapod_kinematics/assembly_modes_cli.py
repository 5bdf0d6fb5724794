"""The ``assembly_modes`` command: every solution of the direct kinematics for given leg lengths.

    assembly_modes (--preset NAME | --params-file FILE) [--lengths L1 ... L6] [--json]
                   [--method parameter|total_degree] [--seed N] [--max-runs N]

The robot comes from a preset (``config/robots/<name>.yaml`` or a path) or from a params file:
a preset file, or a ROS params YAML such as ``config/hexapod.yaml`` (its ``robot.preset``, then
``geometry.base_points``, ``geometry.platform_points``, ``limits.leg_length_*`` and
``geometry.home_position`` override it, as the nodes do). ``--lengths`` (6 values, m, the lengths
|A_i B_i|) defaults to the lengths at the preset's home pose. It prints the real solutions as
poses (position m, quaternion x y z w, residual m, sign of det J⁻¹), the number of finite complex
solutions, how the other paths ended, whether the set is certified complete, and the time
(``assembly_modes.all_assembly_modes``); ``--json`` prints the same as one JSON object (a
contract for other tools: keys listed in ``result_mapping``).

Exit codes: 0 solved (every path ended cleanly); 1 some path could not be tracked after every
retry (the solutions printed may not be all of them, and the output says so); 2 bad input (a
one-line message, never a traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import yaml

from hexapod_kinematics.assembly_modes import (
    GENERIC_SOLUTIONS,
    METHODS,
    AllAssemblyModes,
    all_assembly_modes,
    start_system,
)
from hexapod_kinematics.geometry import (
    DEFAULT_PRESET,
    N_LEGS,
    HexapodGeometry,
    PresetError,
    load_preset,
)
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import matrix_to_quaternion

PROG = 'assembly_modes'


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # exit 2 with the usage, as argparse does, never a traceback
        self.print_usage(sys.stderr)
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        raise SystemExit(2)


class InputError(ValueError):
    """Bad command-line input; the message is printed as the one-line error."""


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description='Every solution of the direct kinematics (assembly modes) of a 6-UPS for '
        'given leg lengths: Study-parameter homotopy continuation, 40 paths, certified.',
    )
    robot = p.add_mutually_exclusive_group(required=True)
    robot.add_argument('--preset', help='robot preset: a name in config/robots/ or a path')
    robot.add_argument(
        '--params-file',
        help='a preset YAML or a ROS params YAML (robot.preset, geometry.*, limits.* overrides)',
    )
    p.add_argument(
        '--lengths',
        nargs='+',
        metavar='L',
        help='the 6 leg lengths |A_i B_i| in metres (default: those at the home pose)',
    )
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument(
        '--method', choices=METHODS, default='parameter', help='homotopy (default: %(default)s)'
    )
    p.add_argument('--seed', type=int, default=0, help='seed of the random gamma values')
    p.add_argument('--max-runs', type=int, default=4, help='gamma values to try at most')
    return p


def _flatten(mapping: Mapping, prefix: str = '') -> dict:
    out = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(_flatten(value, f'{name}.'))
        else:
            out[name] = value
    return out


def geometry_from_params_file(path: str) -> tuple[str, HexapodGeometry]:
    """(name, geometry) from a preset file or a ROS params file (module docstring)."""
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise InputError(f'--params-file {path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise InputError(f'--params-file {path}: not valid YAML ({exc})'.splitlines()[0]) from None
    if not isinstance(data, Mapping):
        raise InputError(f'--params-file {path}: expected a mapping at the top level')
    if isinstance(data.get('geometry'), Mapping):  # a preset file
        preset = load_preset(path)
        return preset.name, preset.geometry
    params: dict = {}
    for section in data.values():
        if isinstance(section, Mapping) and isinstance(section.get('ros__parameters'), Mapping):
            params.update(_flatten(section['ros__parameters']))
    if not params:
        raise InputError(
            f'--params-file {path}: neither a preset (no geometry section) nor a ROS params file '
            '(no ros__parameters section)'
        )
    preset = load_preset(str(params.get('robot.preset', DEFAULT_PRESET)))
    g = preset.geometry
    geometry = HexapodGeometry(
        base_points=params.get('geometry.base_points', g.base_points),
        platform_points=params.get('geometry.platform_points', g.platform_points),
        leg_length_min=params.get('limits.leg_length_min', g.leg_length_min),
        leg_length_max=params.get('limits.leg_length_max', g.leg_length_max),
        home_position=params.get('geometry.home_position', g.home_position),
        home_rotation=g.home_rotation,
        shared_base_points=g.shared_base_points,
        shared_platform_points=g.shared_platform_points,
    )
    return f'{preset.name} ({Path(path).name})', geometry


def _lengths(values: list[str] | None, geometry: HexapodGeometry) -> np.ndarray:
    if values is None:
        return leg_lengths(geometry, geometry.home_position, geometry.home_rotation)
    if len(values) != N_LEGS:
        raise InputError(f'--lengths: expected {N_LEGS} values, got {len(values)}')
    out = np.empty(N_LEGS)
    for i, text in enumerate(values):
        try:
            out[i] = float(text)
        except ValueError:
            raise InputError(f'--lengths: leg_{i + 1} is not a number: {text!r}') from None
        if not math.isfinite(out[i]) or out[i] <= 0.0:
            raise InputError(f'--lengths: leg_{i + 1} must be finite and > 0, got {text}')
    return out


def result_mapping(name: str, lengths: np.ndarray, result: AllAssemblyModes) -> dict:
    """The ``--json`` object. Keys: robot, leg_lengths (m), method, paths, finite_solutions,
    real_solutions, at_infinity, singular, failed, certified, complete, runs, seconds,
    start_system_seconds, modes (position m, quaternion_xyzw, residual m, assembly_mode_sign),
    notes."""
    start = start_system()
    return {
        'robot': name,
        'leg_lengths': lengths.tolist(),
        'method': 'Study-parameter homotopy',
        'paths': result.n_paths,
        'finite_solutions': result.n_finite,
        'real_solutions': result.n_real,
        'at_infinity': result.n_at_infinity,
        'singular': result.n_singular,
        'failed': result.n_failed,
        'certified': result.certified,
        'complete': result.complete,
        'runs': result.runs,
        'seconds': result.seconds,
        'start_system_seconds': start.seconds,
        'modes': [
            {
                'position': m.position.tolist(),
                'quaternion_xyzw': matrix_to_quaternion(m.rotation).tolist(),
                'residual': m.residual,
                'assembly_mode_sign': m.assembly_mode_sign,
            }
            for m in result.modes
        ],
        'notes': list(result.notes),
    }


def format_result(name: str, lengths: np.ndarray, result: AllAssemblyModes) -> str:
    start = start_system()
    legs = ' '.join(f'{x:.6f}' for x in lengths)
    if result.complete:
        verdict = f'all {GENERIC_SOLUTIONS} found and certified distinct: complete'
    elif result.certified and result.n_failed == 0 and result.n_singular == 0:
        verdict = (
            f'certified distinct; {result.n_finite} of at most {GENERIC_SOLUTIONS}: the other '
            'paths end at infinity for this geometry (x = 0 or x·x = 0, no displacement)'
        )
    elif result.certified:
        verdict = 'certified distinct, but some paths ended singular or failed (see the notes)'
    else:
        verdict = 'NOT certified distinct (see the notes)'
    lines = [
        f'robot {name}; leg lengths (m): {legs}',
        f'method: Study-parameter homotopy, {result.n_paths} paths, {result.runs} run(s)',
        f'finite complex solutions: {result.n_finite} ({result.n_real} real); other paths: '
        f'{result.n_at_infinity} at infinity, {result.n_singular} singular, '
        f'{result.n_failed} failed',
        f'{verdict}',
        f'time: {result.seconds * 1e3:.1f} ms (start system, once per process: '
        f'{start.seconds * 1e3:.0f} ms)',
        '',
        f'{"#":>3s} {"x m":>11s} {"y m":>11s} {"z m":>11s} {"qx":>10s} {"qy":>10s} '
        f'{"qz":>10s} {"qw":>10s} {"residual m":>10s} {"sign":>4s}',
    ]
    for k, m in enumerate(result.modes, 1):
        q = matrix_to_quaternion(m.rotation)
        lines.append(
            f'{k:3d} {m.position[0]:11.6f} {m.position[1]:11.6f} {m.position[2]:11.6f} '
            + ' '.join(f'{c:10.6f}' for c in q)
            + f' {m.residual:10.1e} {m.assembly_mode_sign:+4d}'
        )
    if not result.modes:
        lines.append('    (no real solution: these leg lengths cannot be assembled)')
    lines += ['', *result.notes]
    return '\n'.join(lines)


def main(argv=None) -> int:
    opts = _parser().parse_args(argv)
    try:
        if opts.max_runs < 1:
            raise InputError(f'--max-runs: must be >= 1, got {opts.max_runs}')
        if opts.preset is not None:
            preset = load_preset(opts.preset)
            name, geometry = preset.name, preset.geometry
        else:
            name, geometry = geometry_from_params_file(opts.params_file)
        lengths = _lengths(opts.lengths, geometry)
    except (InputError, PresetError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 2
    result = all_assembly_modes(
        geometry, lengths, method=opts.method, seed=opts.seed, max_runs=opts.max_runs
    )
    if opts.json:
        print(json.dumps(result_mapping(name, lengths, result), indent=1))
    else:
        print(format_result(name, lengths, result))
    if result.n_failed:
        print(
            f'{PROG}: warning: {result.n_failed} path(s) failed in the last run: the solutions '
            'above may not be all of them',
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
