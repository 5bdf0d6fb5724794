"""Demo programs: schema, the tilted circle, limits over the whole example program, determinism."""

import math

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
from hexapod_control.trajectory_program import (
    EXAMPLE_PROGRAM,
    CircleStep,
    PoseStep,
    ProgramError,
    ProgramRunner,
    WaitStep,
    compile_program,
    parse_program,
)
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths_batch
from hexapod_kinematics.rotations import log_so3

PRESET = load_preset('inria_left_hand')
LIMITS = TrajectoryLimits.from_preset(PRESET)
HOME = PRESET.geometry.home_position
DT = 0.001


def _vee(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def _run(program_text=EXAMPLE_PROGRAM, tail=0.2):
    program = parse_program(program_text)
    schedule = compile_program(program, LIMITS, DT, HOME, np.eye(3))
    g = TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3))
    runner = ProgramRunner(schedule)
    rows, events = [], []
    n = round((schedule.end_time + tail) / DT)
    for k in range(n + 1):
        t = k * DT
        for _, result in runner.issue_due(g, t):
            assert result.accepted, result.reason
        s = g.update(t)
        rows.append(np.concatenate([s.position, s.rotation.ravel(), s.twist, s.acceleration]))
        events += [str(e) for e in g.pop_events()]
    assert runner.finished
    return schedule, np.array(rows), events


def test_the_example_program_parses_into_its_steps():
    program = parse_program(EXAMPLE_PROGRAM)
    kinds = [type(s) for s in program.steps]
    assert kinds == [PoseStep, WaitStep, PoseStep, WaitStep, CircleStep, WaitStep, PoseStep]
    circle = program.steps[4]
    assert circle.tilt == pytest.approx(math.radians(12.0))
    assert circle.duration == pytest.approx(2 * 0.75 + 2 * 1.5 - 0.75)
    # The same program as a dict (what the lead's config/demo_program.yaml will hold).
    assert parse_program(yaml.safe_load(EXAMPLE_PROGRAM)).start_time == 0.5


def test_schedule_times_are_absolute_and_sequential():
    schedule = compile_program(parse_program(EXAMPLE_PROGRAM), LIMITS, DT, HOME, np.eye(3))
    kinds = [c.kind for c in schedule.commands]
    assert kinds == ['pose', 'pose', 'pose', 'waypoints', 'pose']
    c = schedule.commands
    assert c[0].time == 0.5
    assert c[1].time == pytest.approx(c[0].time + c[0].duration + 0.3)
    assert c[3].time == pytest.approx(c[2].time + c[2].duration)  # circle right after approach
    assert schedule.end_time == pytest.approx(c[4].time + c[4].duration)


def test_the_circle_state_is_consistent_with_its_derivatives():
    circle = parse_program(EXAMPLE_PROGRAM).steps[4]
    h = 1e-6
    for t in np.linspace(0.01, circle.duration - 0.01, 23):
        _, R, twist, acc = circle.state(t)
        pp, Rp, twp, _ = circle.state(t + h)
        pm, Rm, twm, _ = circle.state(t - h)
        assert_allclose(twist[:3], (pp - pm) / (2 * h), atol=1e-9)
        assert_allclose(twist[3:], _vee((Rp - Rm) / (2 * h) @ R.T), atol=1e-8)
        assert_allclose(acc, (twp - twm) / (2 * h), atol=1e-5)
    start, end = circle.state(0.0), circle.state(circle.duration)
    assert not start[2].any() and np.max(np.abs(end[2])) < 1e-12  # from rest to rest
    assert_allclose(end[0], start[0], atol=1e-12)  # whole turns: back at the start point


def test_the_demo_program_stays_within_the_limits_and_the_legs_and_moves_all_six_dof():
    _, rows, events = _run()
    P, R = rows[:, :3], rows[:, 3:12].reshape(-1, 3, 3)
    W, A = rows[:, 12:18], rows[:, 18:24]
    tol = 1e-9
    assert np.all(np.abs(W[:, :3]) <= LIMITS.velocity[:3] * (1 + tol))
    assert np.all(np.abs(A[:, :3]) <= LIMITS.acceleration[:3] * (1 + tol))
    jerk = np.diff(A, axis=0) / DT
    assert np.all(np.abs(jerk[:, :3]) <= LIMITS.jerk[:3] * (1 + 1e-6))
    # Rotation: per-axis limits hold for the rotation-vector rates; Ω may differ from them by
    # (θ/2)‖φ̇‖ with θ the rotation of one 10 ms waypoint interval (here < 0.5 %).
    assert np.all(np.abs(W[:, 3:]) <= LIMITS.velocity[3:] * 1.005)
    assert np.all(np.abs(A[:, 3:]) <= LIMITS.acceleration[3:] * 1.005)
    assert np.all(np.abs(jerk[:, 3:]) <= LIMITS.jerk[3:] * 1.01)
    legs = leg_lengths_batch(PRESET.geometry, P, R)
    assert legs.min() > 0.50 and legs.max() < 0.57
    # All six DOF move: several mm in x, y, z and a few degrees about each axis.
    assert np.all(np.ptp(P, axis=0) > 0.01)
    rotvec = np.array([log_so3(r) for r in R[::5]])
    assert np.all(np.ptp(rotvec, axis=0) > math.radians(4.0))
    assert events.count('accepted') == 5 and events.count('done') == 5
    # Ends home at rest.
    assert_allclose(P[-1], HOME, atol=1e-15) and not W[-1].any()


def test_the_circle_segment_follows_the_analytic_circle():
    schedule, rows, _ = _run()
    circle = parse_program(EXAMPLE_PROGRAM).steps[4]
    cmd = schedule.commands[3]
    k0 = round(cmd.time / DT)
    worst_p, worst_w = 0.0, 0.0
    for k in range(k0, k0 + int(circle.duration / DT), 3):
        p, _, twist, _ = circle.state(k * DT - cmd.time)
        worst_p = max(worst_p, float(np.linalg.norm(rows[k, :3] - p)))
        worst_w = max(worst_w, float(np.linalg.norm(rows[k, 15:18] - twist[3:])))
    assert worst_p < 1e-9  # the quintic through exact (p, v, a) every 10 ms
    assert worst_w < 1e-6


def test_two_runs_of_the_program_are_bit_identical():
    _, a, events_a = _run(tail=0.0)
    _, b, events_b = _run(tail=0.0)
    assert np.array_equal(a, b) and events_a == events_b


@pytest.mark.parametrize(
    ('text', 'match'),
    [
        ('steps: []', r'program\.steps: needs a non-empty list'),
        ('steps: [{jump: 1}]', r"steps\[0\]: unknown step 'jump'"),
        ('steps: [{pose: {position: [0, 0]}}]', r'steps\[0\]\.pose\.position: needs 3'),
        ('steps: [{pose: {positon: [0, 0, 0.5]}}]', r"unknown key\(s\) \['positon'\]"),
        ('steps: [{pose: {position: [0, 0, .5], quaternion: [0, 0, 0, 2]}}]', 'not unit'),
        ('steps: [{wait: -1}]', r'steps\[0\]\.wait: must be >= 0'),
        ('steps: [{circle: {center: [0, 0, .53], radius: .01, period: 1}}]', r'turns: missing'),
        (
            'steps: [{circle: {center: [0, 0, .53], radius: .01, period: 1, turns: 1, tilt: 0.1,'
            ' tilt_deg: 5}}]',
            'not both',
        ),
        (
            'steps: [{circle: {center: [0, 0, .53], radius: .01, period: 1, turns: 0.2}}]',
            'too few',
        ),
        ('start_time: .nan\nsteps: [{wait: 1}]', 'finite'),
        ('steps: [{wait: 1, pose: {}}]', 'each step is one of'),
        ('{{', 'not valid YAML'),
    ],
)
def test_malformed_programs_are_rejected_naming_the_field(text, match):
    with pytest.raises(ProgramError, match=match):
        parse_program(text)


def test_an_infeasible_circle_is_rejected_at_compile_time():
    fast = EXAMPLE_PROGRAM.replace('period: 1.5', 'period: 0.5').replace('ramp: 0.75', 'ramp: 0.3')
    # the circle's analytic twist at a waypoint is beyond the limit: named with the waypoint
    match = r'steps\[4\] \(circle 4\): rejected: waypoint \d+: twist y is .* beyond velocity_max'
    with pytest.raises(ProgramError, match=match):
        compile_program(parse_program(fast), LIMITS, DT, HOME, np.eye(3))


def test_a_command_found_due_ticks_late_starts_at_its_time_on_its_compiled_path():
    """Realtime publishes only the ticks the clock reaches: a command found due up to ON_TIME
    after its time starts at its time and follows the path compiled for it (no planning in the
    loop), a later one is planned from the state at the tick, and a time just after the tick
    (within the due tolerance) starts at the tick, never after the time being published."""
    from hexapod_control.trajectory_program import ON_TIME

    schedule = compile_program(parse_program(EXAMPLE_PROGRAM), LIMITS, DT, HOME, np.eye(3))
    first = schedule.commands[0]
    for late, started in (
        (3.5 * DT, first.time),
        (ON_TIME + 2 * DT, first.time + ON_TIME + 2 * DT),
    ):
        g = TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3))
        runner = ProgramRunner(schedule)
        g.update(first.time - DT)
        t = first.time + late
        ((command, result),) = runner.issue_due(g, t)
        assert result.accepted and command is first and result.path is first.path
        s = g.update(t)
        assert_allclose(s.position, first.path.sample(t - started).position, rtol=0, atol=1e-15)
    g = TrajectoryGenerator(LIMITS, DT, HOME, np.eye(3))
    runner = ProgramRunner(schedule)
    t = schedule.commands[0].time - 5e-10  # due within the tolerance, a hair before its time
    ((_, result),) = runner.issue_due(g, t)
    assert result.accepted
    g.update(t)  # no 'update time before the last time seen'
