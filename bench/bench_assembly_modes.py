"""All assembly modes (every solution of the direct kinematics): the homotopy against the
multistart search, on seeded random non-planar 6-6 robots, the book's TSSM and the presets.

Standalone: ``.venv/bin/python bench/bench_assembly_modes.py [--robots 24] [--quick]``. Per robot
class: finite complex solutions (min/max over the robots), real ones, how many solves proved
themselves complete (40 distinct certified roots), the largest residual (m), the time per solve
(median / max) and the predictor-corrector steps. Baselines, same run: the total-degree homotopy
(128 paths straight on each instance) and the multistart search (``assembly_modes``, 2000 random
orientations), with the real solutions it finds out of the homotopy's. The one-off cost of the
start system (solved once per process) and of loading the compiled kernels is listed apart.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time

import numpy as np

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import exp_so3


def random_robot(seed: int):
    """A seeded random non-planar 6-6 in metres and a pose; as the unit tests draw them
    (test_assembly_modes._random_robot): (A, B, p, R, leg lengths)."""
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=(2, 6)), axis=1)
    A = np.stack([0.2 * np.cos(angles[0]), 0.2 * np.sin(angles[0]), np.zeros(6)], 1)
    B = np.stack([0.1 * np.cos(angles[1]), 0.1 * np.sin(angles[1]), np.zeros(6)], 1)
    A += rng.normal(scale=0.03, size=(6, 3))
    B += rng.normal(scale=0.02, size=(6, 3))
    p = np.array([0.0, 0.0, 0.45]) + rng.normal(scale=0.03, size=3)
    R = exp_so3(rng.normal(scale=0.2, size=3))
    return A, B, p, R, np.linalg.norm(p + B @ R.T - A, axis=1)


def _row(name, results, seconds, baseline_real=None, note=''):
    finite = [r.n_finite for r in results]
    real = [r.n_real for r in results]
    return {
        'name': name,
        'n': len(results),
        'finite': (min(finite), max(finite)),
        'real': (min(real), max(real)),
        'complete': sum(r.complete for r in results),
        'max_residual': max(r.max_residual for r in results),
        'median_ms': 1e3 * statistics.median(seconds),
        'max_ms': 1e3 * max(seconds),
        'steps': statistics.median(r.steps for r in results),
        'runs': max(r.runs for r in results),
        'baseline_real': baseline_real,
        'note': note,
    }


def run(n_robots: int = 24, n_multistart: int = 8, n_total_degree: int = 8) -> dict:
    t0 = time.perf_counter()
    from hexapod_kinematics import assembly_modes as am

    import_s = time.perf_counter() - t0
    start = am.start_system()
    out = {'import_s': import_s, 'start': start, 'rows': []}
    cases = [random_robot(k) for k in range(n_robots)]
    results, secs, truth = [], [], 0
    for A, B, p, _R, rho in cases:
        r = am.all_assembly_modes((A, B), rho)
        results.append(r)
        secs.append(r.seconds)
        truth += any(np.max(np.abs(m.position - p)) < 1e-9 for m in r.modes)
    out['rows'].append(
        _row(
            f'random non-planar 6-6 ({n_robots} robots)',
            results,
            secs,
            note=f'true pose found {truth}/{n_robots}',
        )
    )
    td, td_secs = [], []
    for A, B, _p, _R, rho in cases[:n_total_degree]:
        r = am.all_assembly_modes((A, B), rho, method='total_degree')
        td.append(r)
        td_secs.append(r.seconds)
    out['rows'].append(
        _row(f'  same, total-degree homotopy (first {len(td)})', td, td_secs, note='128 paths')
    )
    ms_found, ms_secs = [], []
    for (A, B, _p, _R, rho), r in zip(cases[:n_multistart], results, strict=False):
        t1 = time.perf_counter()
        modes = am.assembly_modes((A, B), rho)
        ms_secs.append(time.perf_counter() - t1)
        ms_found.append((len(modes), r.n_real))
    out['multistart'] = {'found': ms_found, 'median_ms': 1e3 * statistics.median(ms_secs)}

    for name in ('merlet_tssm', 'inria_left_hand', 'pi_h811'):
        g = load_preset(name).geometry
        rho = leg_lengths(g, g.home_position, g.home_rotation)
        rs, ss = [], []
        for _ in range(3):
            r = am.all_assembly_modes(g, rho)
            rs.append(r)
            ss.append(r.seconds)
        t1 = time.perf_counter()
        modes = am.assembly_modes(g, rho)
        ms = 1e3 * (time.perf_counter() - t1)
        out['rows'].append(
            _row(
                f'{name} at home',
                rs,
                ss,
                baseline_real=len(modes),
                note=f'multistart {ms:.0f} ms',
            )
        )
    return out


def format_result(out: dict) -> str:
    head = (
        f'{"robots":44s} {"finite":>7s} {"real":>7s} {"complete":>8s} {"max resid m":>11s} '
        f'{"median ms":>9s} {"max ms":>7s} {"steps":>6s} {"runs":>4s}  note'
    )
    lines = [head, '-' * len(head)]
    for r in out['rows']:
        fin, real = (f'{lo}' if lo == hi else f'{lo}-{hi}' for lo, hi in (r['finite'], r['real']))
        note = r['note']
        if r['baseline_real'] is not None:
            note = f'multistart finds {r["baseline_real"]} real; ' + note
        lines.append(
            f'{r["name"]:44s} {fin:>7s} {real:>7s} {r["complete"]:>4d}/{r["n"]:<3d} '
            f'{r["max_residual"]:11.1e} {r["median_ms"]:9.1f} {r["max_ms"]:7.1f} '
            f'{r["steps"]:6.0f} {r["runs"]:4d}  {note}'
        )
    ms = out['multistart']
    missed = sum(h - m for m, h in ms['found'])
    start = out['start']
    lines += [
        '',
        f'Multistart baseline (assembly_modes, 2000 orientations) on the first '
        f'{len(ms["found"])} random robots: {ms["median_ms"]:.0f} ms median, '
        f"{missed} of the homotopy's real solutions missed in all.",
        f'One-off costs: import {out["import_s"]:.2f} s; start system {start.seconds:.2f} s '
        f'(first call: loads the cached numba kernels, then {start.paths} total-degree paths, '
        f'{start.solutions.shape[0]} solutions, {start.runs} run).',
        'complete = 40 distinct Kantorovich-certified roots (no instance has more). Fewer finite '
        'solutions: the other paths end at infinity for that geometry (TSSM 24, the symmetric '
        'planar presets 12), confirmed by a second gamma (runs = 2).',
        f'Machine: {platform.processor() or platform.machine()}, '
        f'Python {platform.python_version()}, numpy {np.__version__}.',
    ]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--robots', type=int, default=24)
    parser.add_argument('--quick', action='store_true', help='8 robots, fewer baselines')
    args = parser.parse_args(argv)
    if args.quick:
        out = run(8, 2, 2)
    else:
        out = run(args.robots)
    print(format_result(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
