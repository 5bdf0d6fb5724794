"""The certificate costs no availability in normal running (issue 12 part 1): on the demo program
and on random admissible motions (every move accepted by the guard's validator, followed by the
trajectory generator within the preset's motion limits) the observer's tracking-safety test
(Merlet §4.6.1.3, seed L2675) certifies every tick, at 1 kHz and at 500 Hz, with room to spare
for samples the observer misses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
from hexapod_control.trajectory_program import ProgramRunner, compile_program, load_program
from hexapod_kinematics import dk_compiled as dkc
from hexapod_kinematics.direct_kinematics import TRACK_CERTIFIED, DirectKinematics
from hexapod_kinematics.geometry import find_config_file, load_preset
from hexapod_kinematics.guard import GuardConfig, validate_path
from hexapod_kinematics.inverse_kinematics import leg_lengths_batch
from hexapod_kinematics.rotations import exp_so3


def certify_stream(preset, P, Rs, dt):
    """Leg lengths of the poses → the certified observer's solver, every sample: (verdicts,
    uniqueness radii, the larger requirement of each test), all (N,)."""
    g = preset.geometry
    dk = DirectKinematics(g, velocity_max=preset.raw['motion']['velocity_max'])
    rho = np.ascontiguousarray(leg_lengths_batch(g, P, Rs))
    assert dk.start(rho[0]).certified
    codes = np.zeros((len(rho), 2), np.int64)
    out = np.zeros((len(rho), dkc.TRACK_LEN))
    dkc.dk_track_stream(dk._buf, rho, dt, codes, out)
    assert np.all(codes[:, 0] == dkc.CONVERGED)
    return codes[:, 1], out[:, 0], np.maximum(out[:, 3], out[:, 4])


def _validator(preset):
    config = GuardConfig.from_preset(preset)
    return lambda path: validate_path(config, path)


def demo_poses(preset, dt):
    g = preset.geometry
    limits = TrajectoryLimits.from_mapping(preset.raw['motion'])
    program = load_program(find_config_file('demo_program.yaml'))
    schedule = compile_program(
        program, limits, dt, g.home_position, g.home_rotation, _validator(preset)
    )
    generator = TrajectoryGenerator(limits, dt, g.home_position, g.home_rotation, None)
    runner = ProgramRunner(schedule)
    n = round((schedule.end_time + 0.2) / dt)
    P, Rs = np.zeros((n, 3)), np.zeros((n, 3, 3))
    for k in range(n):
        runner.issue_due(generator, k * dt)
        s = generator.update(k * dt)
        P[k], Rs[k] = s.position, s.rotation
    return P, Rs


def random_moves(preset, moves, seed, dt):
    """Random targets over the whole user workspace (position, tilt up to its limit, torsion up
    to its limit), each planned from the current state and accepted by the guard's validator;
    every fourth one preempted part-way by the next."""
    g, ws = preset.geometry, preset.workspace
    limits = TrajectoryLimits.from_mapping(preset.raw['motion'])
    generator = TrajectoryGenerator(
        limits, dt, g.home_position, g.home_rotation, _validator(preset)
    )
    rng = np.random.default_rng(seed)
    P, Rs, t, accepted = [], [], 0.0, 0
    for _ in range(40 * moves):
        if accepted == moves:
            break
        if 'position_radius' in ws:
            r, a = ws['position_radius'] * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
            p = g.home_position + np.array([r * math.cos(a), r * math.sin(a), 0.0])
            p[2] = rng.uniform(ws['position_z_min'], ws['position_z_max'])
        else:
            p = rng.uniform(ws['position_box_min'], ws['position_box_max'])
        tilt, az = ws['tilt_max'] * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        R = exp_so3(np.array([math.cos(az) * tilt, math.sin(az) * tilt, 0.0])) @ exp_so3(
            np.array([0.0, 0.0, rng.uniform(-1, 1) * ws['torsion_max']])
        )
        result = generator.command_pose(t, p, R)
        if not result.accepted:
            continue
        accepted += 1
        run = result.duration * (rng.uniform(0.2, 0.8) if accepted % 4 == 0 else 1.0)
        for _ in range(math.ceil(run / dt)):
            s = generator.update(t)
            P.append(s.position)
            Rs.append(s.rotation)
            t += dt
    assert accepted == moves
    return np.array(P), np.array(Rs)


@pytest.mark.parametrize('rate', [1000.0, 500.0])
def test_every_tick_of_the_demo_program_is_certified(rate):
    preset = load_preset('inria_left_hand')
    dt = 1.0 / rate
    P, Rs = demo_poses(preset, dt)
    verdicts, radius, need = certify_stream(preset, P, Rs, dt)
    assert len(verdicts) > 6.5 / dt
    assert np.all(verdicts == TRACK_CERTIFIED)
    # The ball holds many samples' motion: missed samples do not cost availability either.
    assert np.min(radius / need) > 10.0 * 1e-3 / dt


@pytest.mark.parametrize('preset_name', ['inria_left_hand', 'pi_h811'])
@pytest.mark.parametrize('seed', [1, 2])
def test_every_tick_of_random_admissible_motions_is_certified(preset_name, seed):
    preset = load_preset(preset_name)
    dt = 1e-3
    P, Rs = random_moves(preset, 12, seed, dt)
    verdicts, radius, need = certify_stream(preset, P, Rs, dt)
    assert np.all(verdicts == TRACK_CERTIFIED), np.nonzero(verdicts != TRACK_CERTIFIED)
    assert np.min(radius / need) > 10.0
