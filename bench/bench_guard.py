"""Guard benchmarks: check time per reference, exact segment check, whole-path validation.

Standalone (``python bench/bench_guard.py [--quick]``); ``rows()`` returns the table for
``bench/run_all.py``. Timings are medians (and p90) over repeated batches on this noisy shared VM;
every row also gives its ratio to a baseline measured in the same run: the numpy inverse kinematics
of one pose (``leg_kinematics``), the cheapest thing the guard must do anyway.

The numpy row is the same set of checks written with numpy array operations (its leg forces those
of the platform alone, the kernel's model before the closed chain), measured to decide
whether the compiled kernel was needed (the brief: "numba allowed if numpy per-call overhead is too
much — measure first").
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import (
    Evaluator,
    GeodesicPath,
    GuardConfig,
    RuntimeGuard,
    analyse_straight_segment,
    validate_path,
)
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.inverse_kinematics import leg_kinematics
from hexapod_kinematics.path import GENERAL, PathSample, PathSegment
from hexapod_kinematics.progress import Progress
from hexapod_kinematics.rotations import exp_so3

TARGET_US = 50.0


def _time(fn: Callable[[], object], batch: int, repeats: int) -> tuple[float, float]:
    """(median, p90) of the per-call time in µs over ``repeats`` batches of ``batch`` calls."""
    fn()
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        per_call.append((time.perf_counter() - t0) / batch * 1e6)
    per_call.sort()
    return statistics.median(per_call), per_call[int(0.9 * (len(per_call) - 1))]


def numpy_all_layers(cfg: GuardConfig, p, R, W, Wd) -> np.ndarray:
    """Every layer with numpy array operations (per call), for the numba decision."""
    g = cfg.geometry
    b = g.platform_points @ R.T
    legs = p + b - g.base_points
    rho = np.linalg.norm(legs, axis=1)
    n = legs / rho[:, None]
    out = []
    w = cfg.workspace_params
    out.append(min(w[2] - math.hypot(p[0] - w[0], p[1] - w[1]), p[2] - w[3], w[4] - p[2]))
    out.append(cfg.tilt_max - math.acos(min(1.0, R[2, 2])))
    out.append(cfg.torsion_max - abs(math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])))
    out.extend(np.minimum(rho - g.leg_length_min, g.leg_length_max - rho))
    out.extend(cfg.base_half_angle - np.arccos(np.clip(np.sum(n * cfg.base_axes, 1), -1, 1)))
    wp = cfg.platform_axes @ R.T
    out.extend(cfg.platform_half_angle - np.arccos(np.clip(-np.sum(n * wp, 1), -1, 1)))
    i, j = kn.PAIRS[:, 0], kn.PAIRS[:, 1]
    d1, d2 = legs[i], legs[j]
    r = g.base_points[i] - g.base_points[j]
    a = np.sum(d1 * d1, 1)
    e = np.sum(d2 * d2, 1)
    bb = np.sum(d1 * d2, 1)
    c = np.sum(d1 * r, 1)
    f = np.sum(d2 * r, 1)
    s = np.clip((bb * f - c * e) / (a * e - bb * bb), 0, 1)
    t = (bb * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((bb - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    dist = np.linalg.norm(r + s[:, None] * d1 - t[:, None] * d2, axis=1)
    out.extend(dist - cfg.leg_radius[i] - cfg.leg_radius[j])
    L = cfg.characteristic_length
    J = np.hstack([n, np.cross(b, n)])
    Jn = J.copy()
    Jn[:, 3:] /= L
    sv = np.linalg.svd(Jn, compute_uv=False)
    det = np.linalg.det(Jn)
    out.append(cfg.assembly_sign * np.sign(det) * sv[-1])
    out.append(sv[-1] / sv[0] - cfg.conditioning_stop)
    rc = R @ cfg.com
    mg = cfg.mass * cfg.gravity
    fs = np.concatenate([-mg, -np.cross(rc, mg) / L])
    out.extend(cfg.leg_force_max - np.abs(np.linalg.solve(Jn.T, fs)))
    vB = W[:3] + np.cross(W[3:], b)
    rd = np.sum(n * vB, 1)
    aB = Wd[:3] + np.cross(Wd[3:], b) + np.cross(W[3:], np.cross(W[3:], b))
    rdd = np.sum(n * aB, 1) + (np.sum(vB * vB, 1) - rd**2) / rho
    out.extend(cfg.leg_velocity_max - np.abs(rd))
    out.extend(cfg.leg_acceleration_max - np.abs(rdd))
    aG = Wd[:3] + np.cross(Wd[3:], rc) + np.cross(W[3:], np.cross(W[3:], rc))
    Fl = cfg.mass * aG - mg
    Iw = R @ cfg.inertia @ R.T
    MC = Iw @ Wd[3:] + np.cross(W[3:], Iw @ W[3:]) + np.cross(rc, Fl)
    out.extend(cfg.leg_force_max - np.abs(np.linalg.solve(Jn.T, np.concatenate([Fl, MC / L]))))
    return np.array(out)


class _GeneralMotion:
    """A smooth 2 s general motion (translation, rotation about a fixed axis, a side wobble)."""

    def __init__(self, p0, dp, phi, T, wobble):
        self.p0, self.dp, self.phi, self.T, self.A = p0, np.asarray(dp), np.asarray(phi), T, wobble

    duration = property(lambda self: self.T)
    segments = property(lambda self: [PathSegment(0.0, self.T, GENERAL)])
    speed_bound = property(
        lambda self: (
            1.5 * np.linalg.norm(self.dp) / self.T + math.pi * abs(self.A) / self.T,
            1.5 * np.linalg.norm(self.phi) / self.T,
        )
    )

    def sample(self, t):
        T = self.T
        u = min(max(t / T, 0.0), 1.0)
        s, ds, dds = 3 * u * u - 2 * u**3, 6 * u - 6 * u * u, 6 - 12 * u
        e = np.array([0.0, 1.0, 0.0])
        w = self.A * math.sin(math.pi * u) ** 2
        wd = self.A * math.pi / T * math.sin(2 * math.pi * u)
        wdd = 2 * self.A * (math.pi / T) ** 2 * math.cos(2 * math.pi * u)
        return PathSample(
            self.p0 + s * self.dp + w * e,
            exp_so3(s * self.phi),
            np.concatenate([self.dp * ds / T + wd * e, self.phi * ds / T]),
            np.concatenate([self.dp * dds / T**2 + wdd * e, self.phi * dds / T**2]),
        )


def _ruckig_path(cfg: GuardConfig):
    """A real point-to-point move of the trajectory generator (if its module is importable)."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    from hexapod_control.trajectory_paths import RuckigPath

    h = cfg.geometry.home_position
    otg = Ruckig(6)
    inp = InputParameter(6)
    inp.current_position = [*h, 0.0, 0.0, 0.0]
    inp.current_velocity = [0.0] * 6
    inp.current_acceleration = [0.0] * 6
    inp.target_position = [h[0] + 0.02, h[1] - 0.01, h[2] + 0.01, 0.05, -0.08, 0.3]
    inp.target_velocity = [0.0] * 6
    inp.target_acceleration = [0.0] * 6
    inp.max_velocity = [0.08, 0.08, 0.08, 0.6, 0.6, 0.6]
    inp.max_acceleration = [1.5, 1.5, 1.5, 10.0, 10.0, 10.0]
    inp.max_jerk = [40.0, 40.0, 40.0, 300.0, 300.0, 300.0]
    traj = Trajectory(6)
    if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
        raise RuntimeError('ruckig failed')
    return RuckigPath(
        traj,
        h,
        np.eye(3),
        None,
        None,
        'move',
        inp.current_position,
        inp.current_velocity,
        inp.current_acceleration,
    )


def rows(quick: bool = False) -> list[dict]:
    """The benchmark table: dicts with name, median_us, p90_us, ratio (to the IK baseline),
    target_us (or None) and note."""
    reps = 30 if quick else 120
    preset = load_preset('inria_left_hand')
    cfg = GuardConfig.from_preset(preset)
    g = cfg.geometry
    h = g.home_position.copy()
    R = exp_so3(np.array([0.02, -0.01, 0.1]))
    p = h + np.array([0.005, -0.003, 0.004])
    W = np.array([0.02, -0.01, 0.03, 0.1, 0.05, -0.2])
    Wd = np.array([0.5, 0.2, -0.1, 1.0, -2.0, 0.5])
    ev = Evaluator(cfg)
    m, aux = np.empty(kn.K), np.empty(kn.N_AUX)
    work, iwork = np.zeros(kn.WORK_SIZE), np.zeros(6, dtype=np.int64)
    band, iout = np.empty(kn.K), np.zeros(3, dtype=np.int64)
    out: list[dict] = []
    progress = Progress('bench_guard', 11, 'rows')

    def add(name, med_p90, target=None, note=''):
        progress.advance(detail=name)
        out.append(
            {
                'name': name,
                'median_us': med_p90[0],
                'p90_us': med_p90[1],
                'target_us': target,
                'note': note,
            }
        )

    base = _time(lambda: leg_kinematics(g, p, R), 200, reps)
    add('baseline: numpy IK of one pose (leg_kinematics)', base)
    add(
        'numpy: all layers, one reference (not used; the numba decision)',
        _time(lambda: numpy_all_layers(cfg, p, R, W, Wd), 50, reps),
        TARGET_US,
    )
    add(
        'kernel: evaluate_pose, all layers',
        _time(
            lambda: kn.evaluate_pose(
                cfg.cf, p, R, W, Wd, cfg.enabled_bits, True, m, aux, work, iwork
            ),
            500,
            reps,
        ),
        TARGET_US,
    )
    add(
        'kernel: runtime_check (all layers + braking band)',
        _time(
            lambda: kn.runtime_check(
                cfg.cf, p, R, W, Wd, cfg.enabled_bits, m, aux, band, work, iwork, iout
            ),
            500,
            reps,
        ),
        TARGET_US,
    )
    add(
        'Evaluator.check (wrapper + GuardReport)',
        _time(lambda: ev.check(p, R, W, Wd), 200, reps),
        TARGET_US,
    )

    # RuntimeGuard.update on a passing stream (fresh guard per batch so it never latches).
    stream = [
        PathSample(
            h + np.array([0.0, 0.0, 1e-5]) * k,
            np.eye(3),
            np.array([0.0, 0.0, 0.01, 0, 0, 0]),
            np.zeros(6),
        )
        for k in range(400)
    ]

    def run_stream(measured):
        guard = RuntimeGuard(cfg, initial=stream[0])
        t0 = time.perf_counter()
        for k, ref in enumerate(stream[1:], start=1):
            guard.update(k * 1e-3, ref, (ref.position, ref.rotation) if measured else None)
        dt = (time.perf_counter() - t0) / (len(stream) - 1) * 1e6
        assert guard.mode == 'passing'
        return dt

    for measured in (False, True):
        run_stream(measured)
        samples = sorted(run_stream(measured) for _ in range(max(5, reps // 10)))
        add(
            f'RuntimeGuard.update per reference{" + measured pose" if measured else ""}',
            (statistics.median(samples), samples[int(0.9 * (len(samples) - 1))]),
            TARGET_US,
            'passing, all layers',
        )

    M1, M2 = h + np.array([-0.01, 0.005, -0.01]), h + np.array([0.02, -0.01, 0.02])
    add(
        'exact straight-segment analysis (eq. 7.11 + cones + sign cubic)',
        _time(lambda: analyse_straight_segment(cfg, ev, M1, M2, R), 20, max(10, reps // 4)),
    )

    def path_row(name, path, note):
        res = validate_path(cfg, path, evaluator=ev)
        samples = []
        for _ in range(3 if quick else 7):
            t0 = time.perf_counter()
            validate_path(cfg, path, evaluator=ev)
            samples.append((time.perf_counter() - t0) * 1e6)
        samples.sort()
        add(
            name,
            (statistics.median(samples), samples[-1]),
            None,
            f'{note}; {"accepted" if res.accepted else "REJECTED"}, {res.n_samples} samples',
        )

    path_row(
        'validate_path: straight 3 cm move, 1 s',
        GeodesicPath(M1, np.eye(3), M2, np.eye(3)),
        'exact layers + certified interference/singularity',
    )
    path_row(
        'validate_path: 2 s general motion',
        _GeneralMotion(h, [0.02, -0.01, 0.015], [0.05, -0.1, 0.4], 2.0, 0.005),
        'Lipschitz-certified, adaptive',
    )
    try:
        path = _ruckig_path(cfg)
        path_row(
            f'validate_path: Ruckig move ({path.duration:.2f} s, hexapod_control)',
            path,
            "the trajectory generator's RuckigPath",
        )
    except Exception as exc:  # the generator is developed in parallel: optional row
        out.append(
            {
                'name': 'validate_path: Ruckig move',
                'median_us': math.nan,
                'p90_us': math.nan,
                'target_us': None,
                'note': f'skipped: {exc}',
            }
        )
    try:
        paths = _demo_program_paths(preset)
        res = [validate_path(cfg, p_, evaluator=ev) for p_ in paths]
        samples = []
        for _ in range(2 if quick else 5):
            t0 = time.perf_counter()
            for p_ in paths:
                validate_path(cfg, p_, evaluator=ev)
            samples.append((time.perf_counter() - t0) * 1e6)
        samples.sort()
        peaks = ', '.join(f'{r.peak_leg_force:.2f}' for r in res)
        add(
            f'validate_path: the demo program ({len(paths)} commands, all)',
            (statistics.median(samples), samples[-1]),
            None,
            f'{sum(r.n_samples for r in res)} samples; peak leg forces {peaks} N',
        )
    except Exception as exc:  # needs hexapod_control
        out.append(
            {
                'name': 'validate_path: the demo program',
                'median_us': math.nan,
                'p90_us': math.nan,
                'target_us': None,
                'note': f'skipped: {exc}',
            }
        )
    progress.close()
    for row in out:
        row['ratio'] = row['median_us'] / base[0]
    return out


def _demo_program_paths(preset) -> list:
    """The planned paths of config/demo_program.yaml's commands (hexapod_control)."""
    from hexapod_control.trajectory_generator import TrajectoryLimits
    from hexapod_control.trajectory_program import compile_program, load_program
    from hexapod_kinematics.geometry import find_config_file

    g = preset.geometry
    schedule = compile_program(
        load_program(find_config_file('demo_program.yaml')),
        TrajectoryLimits.from_mapping(preset.raw['motion']),
        1e-3,
        g.home_position,
        g.home_rotation,
    )
    return [c.path for c in schedule.commands]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    args = parser.parse_args(argv)
    table = rows(quick=args.quick)
    print(f'{"guard benchmark":<68} {"median":>11} {"p90":>11} {"× IK":>8}  target / note')
    for r in table:
        target = f'≤ {r["target_us"]:.0f} µs' if r['target_us'] else ''
        ok = ''
        if r['target_us'] and math.isfinite(r['median_us']):
            ok = ' ok' if r['median_us'] <= r['target_us'] else ' OVER'
        print(
            f'{r["name"]:<68} {r["median_us"]:>8.1f} µs {r["p90_us"]:>8.1f} µs '
            f'{r["ratio"]:>8.2f}  {target}{ok} {r["note"]}'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
