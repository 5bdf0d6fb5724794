"""Trajectory generator cost: update() stepping vs replanning, and the demo program's plan time.

Standalone: ``.venv/bin/python bench/bench_trajectory.py``. Each row is timed in this run next to
its baseline (raw Ruckig on the same 6-DOF problem), and quoted as median / p99 and as the ratio
of medians, because this 2-core VM is noisy (reference/environment-verified.md §1.12).
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np
import ruckig

from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
from hexapod_control.trajectory_program import EXAMPLE_PROGRAM, compile_program, parse_program
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.progress import Progress
from hexapod_kinematics.rotations import exp_so3

DT = 0.001
TICKS = 2000


def _stats(samples_ns: list[int]) -> tuple[float, float]:
    us = sorted(x / 1e3 for x in samples_ns)
    return statistics.median(us), us[min(len(us) - 1, int(0.99 * len(us)))]


def _target(k: int, home: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = 0.5 * (1.0 - np.cos(2.0 * np.pi * k / TICKS))
    return home + s * np.array([0.02, -0.015, 0.01]), exp_so3(s * np.array([0.05, -0.04, 0.1]))


def _ruckig_baselines(limits: TrajectoryLimits, home: np.ndarray):
    """Raw Ruckig 6-DOF online update(): stepping an existing trajectory, and replanning
    every tick toward a moving target (the same targets as the generator rows)."""
    otg = ruckig.Ruckig(6, DT)
    inp, out = ruckig.InputParameter(6), ruckig.OutputParameter(6)
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    inp.current_position = [*home, 0.0, 0.0, 0.0]
    axis = np.array([1.0, -2.0, 3.0]) / np.sqrt(14.0) * np.radians(170.0)
    inp.target_position = [*(home + np.array([0.02, -0.015, 0.01])), *axis]
    step = []
    result = ruckig.Result.Working
    while result == ruckig.Result.Working and len(step) < TICKS:  # only while it moves
        t0 = time.perf_counter_ns()
        result = otg.update(inp, out)
        out.pass_to_input(inp)
        step.append(time.perf_counter_ns() - t0)
    step = step[1:]  # the first call plans
    replan = []
    inp.current_position = [*home, 0.0, 0.0, 0.0]
    inp.current_velocity = [0.0] * 6
    inp.current_acceleration = [0.0] * 6
    for k in range(TICKS):
        p, _ = _target(k, home)
        s = 0.5 * (1.0 - np.cos(2.0 * np.pi * k / TICKS))
        inp.target_position = [*p, *(s * np.array([0.05, -0.04, 0.1]))]
        t0 = time.perf_counter_ns()
        otg.update(inp, out)
        out.pass_to_input(inp)
        replan.append(time.perf_counter_ns() - t0)
    return step, replan


def rows() -> list[dict]:
    """One dict per measurement: name, median_us, p99_us, baseline name, ratio of medians."""
    preset = load_preset('inria_left_hand')
    limits = TrajectoryLimits.from_preset(preset)
    home = preset.geometry.home_position
    base_step, base_replan = _ruckig_baselines(limits, home)

    progress = Progress('bench_trajectory', 3, 'measurements', detail='pose move')
    # update() stepping along a point-to-point move: a 170 deg rotation (4 s) plus a translation,
    # timed only while it moves.
    g = TrajectoryGenerator(limits, DT, home, np.eye(3))
    axis = np.array([1.0, -2.0, 3.0]) / np.sqrt(14.0)
    move = g.command_pose(
        0.0, home + np.array([0.02, -0.015, 0.01]), exp_so3(axis * np.radians(170.0))
    )
    step_pose = []
    for k in range(min(TICKS, int(move.duration / DT))):
        t0 = time.perf_counter_ns()
        g.update(k * DT)
        step_pose.append(time.perf_counter_ns() - t0)

    progress.advance(detail='demo circle')
    # update() stepping along the demo circle (quintic waypoint path).
    program = parse_program(EXAMPLE_PROGRAM)
    t0 = time.perf_counter_ns()
    schedule = compile_program(program, limits, DT, home, np.eye(3))
    compile_ns = time.perf_counter_ns() - t0
    circle = next(c for c in schedule.commands if c.kind == 'waypoints')
    start = circle.waypoints[0]
    g = TrajectoryGenerator(limits, DT, start.position, start.orientation)
    t0 = time.perf_counter_ns()
    result = g.command_waypoints(0.0, circle.waypoints[1:])
    circle_plan_ns = time.perf_counter_ns() - t0
    assert result.accepted, result.reason
    step_circle = []
    for k in range(min(TICKS, int(result.duration / DT))):
        t0 = time.perf_counter_ns()
        g.update(k * DT)
        step_circle.append(time.perf_counter_ns() - t0)

    progress.advance(detail='replanning every tick')
    # command_pose() + update() every tick: a new plan from the moving state each tick.
    g = TrajectoryGenerator(limits, DT, home, np.eye(3))
    replan = []
    for k in range(TICKS):
        p, R = _target(k, home)
        t0 = time.perf_counter_ns()
        g.command_pose(k * DT, p, R)
        g.update(k * DT)
        replan.append(time.perf_counter_ns() - t0)
        g.pop_events()

    progress.close()
    out = []
    bs, br = _stats(base_step), _stats(base_replan)

    def row(name, samples, baseline_name, baseline):
        med, p99 = _stats(samples)
        out.append(
            {
                'name': name,
                'median_us': med,
                'p99_us': p99,
                'baseline': baseline_name,
                'ratio': med / baseline[0],
            }
        )

    row('ruckig update() stepping (baseline)', base_step, 'itself', bs)
    row('generator update() stepping, pose move', step_pose, 'ruckig stepping', bs)
    row('generator update() stepping, demo circle', step_circle, 'ruckig stepping', bs)
    row('ruckig update() replanning each tick (baseline)', base_replan, 'itself', br)
    row('generator command_pose+update each tick', replan, 'ruckig replanning', br)
    out.append(
        {
            'name': f'plan the circle ({len(circle.waypoints)} waypoints)',
            'median_us': circle_plan_ns / 1e3,
            'p99_us': float('nan'),
            'baseline': 'one run',
            'ratio': float('nan'),
        }
    )
    out.append(
        {
            'name': f'compile the demo program ({len(schedule.commands)} commands)',
            'median_us': compile_ns / 1e3,
            'p99_us': float('nan'),
            'baseline': 'one run',
            'ratio': float('nan'),
        }
    )
    return out


def main() -> int:
    table = rows()
    print(f'{"measurement":52s} {"median us":>10s} {"p99 us":>9s} {"ratio":>7s}  baseline')
    for r in table:
        print(
            f'{r["name"]:52s} {r["median_us"]:10.1f} {r["p99_us"]:9.1f} {r["ratio"]:7.2f}  '
            f'{r["baseline"]}'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
