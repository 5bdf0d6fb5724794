"""Calibration over the real graph (issue 13): the plant simulates the machine as built and its
pose tracker; a calibration program run by the trajectory node, ``calibrate`` on the real log,
and the controller stack then tracks the true pose with the calibrated preset. Logs are read back
with rosbags (an independent reader)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from hexapod_control.trajectory_generator import TrajectoryLimits
from hexapod_control.trajectory_program import compile_program, parse_program
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import GuardConfig, would_accept
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import quaternion_to_matrix
from hexapod_sim.calibration.machine import true_machine_parameters, write_perturbed_preset
from hexapod_sim.calibration.poses import program_mapping, select_poses

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
NS = '/hexapod'


def _read(log, *topics):
    """{topic: [(header stamp ns, message)]} of a log, decoded by rosbags from its schemas."""
    out = {t: [] for t in topics}
    with AnyReader([Path(log)]) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out[conn.topic].append((stamp, msg))
    return out


def _pose(msg):
    p, q = msg.position, msg.orientation
    return np.array([p.x, p.y, p.z]), quaternion_to_matrix([q.x, q.y, q.z, q.w])


@pytest.mark.parametrize('position_only', [False, True])
def test_the_plant_simulates_the_machine_as_built_and_its_tracker(graph, tmp_path, position_only):
    """plant.true.* sets the machine the plant simulates and measures (readings = (true length −
    offset) / gain); platform/pose_measured is the true pose plus the configured noise, stamped
    with the tick it samples, its covariance saying what it is."""
    true = write_perturbed_preset(tmp_path / 'true.yaml', PRESET, seed=3, gain_amplitude=5e-4)
    truth = true.geometry
    sets = [f'plant:{k}={v}' for k, v in true_machine_parameters(truth).items()]
    sets += [
        'plant:plant.tracker.rate=250',
        'plant:plant.tracker.noise_position=2e-6',
        'plant:plant.tracker.noise_orientation=1e-5',
        f'plant:plant.tracker.position_only={str(position_only).lower()}',
    ]
    m = graph.run(duration=0.8, layout='composed', sets=sets)
    topics = _read(
        m['log'], f'{NS}/platform/pose_measured', f'{NS}/platform/pose_truth',
        f'{NS}/legs/joint_states',
    )  # fmt: skip
    tracker = topics[f'{NS}/platform/pose_measured']
    poses = {s: _pose(msg.pose) for s, msg in topics[f'{NS}/platform/pose_truth']}
    stamps = sorted({s for s, _ in tracker})
    assert len(stamps) >= 190, len(stamps)  # 250 Hz over 0.8 s
    assert all(s % 4_000_000 == 0 for s in stamps)  # every 4th 1 kHz tick, on its stamp
    dp, angles = [], []
    for s, msg in tracker:
        assert msg.header.frame_id == 'hexapod_base'
        p, R = _pose(msg.pose.pose)
        p_true, R_true = poses[s]
        dp.append(p - p_true)
        angles.append(np.linalg.norm(R - R_true))
        cov = np.asarray(msg.pose.covariance).reshape(6, 6)
        assert np.allclose(np.diag(cov)[:3], 4e-12)
        if position_only:
            assert np.allclose(np.diag(cov)[3:], 1e9)
            np.testing.assert_allclose(R, np.eye(3))
        else:
            assert np.allclose(np.diag(cov)[3:], 1e-10)
    dp = np.array(dp)
    np.testing.assert_allclose(dp.std(axis=0), 2e-6, rtol=0.3)
    assert np.abs(dp.mean(axis=0)).max() < 1e-6
    if not position_only:
        assert 1e-6 < np.sqrt(np.mean(np.square(angles))) < 1e-4  # noise, not a wrong pose
    worst = 0.0
    for s, msg in topics[f'{NS}/legs/joint_states']:
        p, R = poses[s]
        expected = (leg_lengths(truth, p, R) - truth.leg_offsets) / truth.sensor_gains
        worst = max(worst, np.abs(np.asarray(msg.position) - expected).max())
    assert worst < 1e-12, worst


def test_the_calibration_program_is_accepted_by_the_trajectory_program_and_the_guard():
    """The program calibration-poses writes is data in the trajectory program's schema (this
    test may import both packages): it parses, every move passes the guard's validator, and
    its end-time bound holds."""
    selection = select_poses(PRESET, 14, candidates=600, seed=2)
    mapping, end = program_mapping(selection, PRESET, settle=0.2, measure=0.2)
    program = parse_program(yaml.safe_dump(mapping))
    config = GuardConfig.from_preset(PRESET)

    def validator(path):
        return would_accept(config, path)

    g = PRESET.geometry
    schedule = compile_program(
        program, TrajectoryLimits.from_mapping(PRESET.raw['motion']), 1e-3,
        g.home_position, g.home_rotation, validator,
    )  # fmt: skip
    assert len(schedule.commands) == len(selection)  # every pose, then home
    assert schedule.end_time <= end
    assert end - schedule.end_time < 0.5  # and the bound is not wildly loose


def test_calibration_from_a_real_log_makes_the_controller_track_the_true_pose(
    node_processes, tmp_path
):
    """End to end, through ``python -m hexapod_sim.calibration.demo`` (bringup graphs on this
    test's ROS domain): a machine with ±0.5 mm joints and ±1 mm offsets, a 12-pose calibration
    program with the tracker at 1 µm / 5 µrad, ``calibrate`` on that log, then the same
    validation trajectory with the nominal and with the calibrated preset. The error against the
    true pose, computed here from the logs, improves by >= 20x (to <= 50 µm)."""
    program = tmp_path / 'validation.yaml'
    program.write_text(
        yaml.safe_dump(
            {
                'start_time': 0.3,
                'steps': [
                    {'pose': {'position': [0.008, -0.006, 0.541],
                              'orientation_zxz_deg': [20.0, 6.0, -15.0]}},
                    {'wait': 0.2},
                    {'pose': {'position': [-0.01, 0.004, 0.527]}},
                ],
            }
        )
    )  # fmt: skip
    runs = tmp_path / 'runs'
    argv = [
        sys.executable, '-m', 'hexapod_sim.calibration.demo', '--runs-dir', str(runs),
        '--seed', '21', '--poses', '12', '--settle', '0.2', '--measure', '0.2',
        '--program', str(program), '--duration', '2.5', '--rate', '500',
    ]  # fmt: skip
    proc = node_processes.start('demo', argv)
    try:
        code = proc.wait(timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail(
            f'the calibration demo did not finish:\n{node_processes.output("demo")[-4000:]}'
        )
    out = node_processes.output('demo')
    assert code == 0, out[-4000:]
    assert 'rank 42 of 42' in out and 'calibrated preset:' in out
    summary = json.loads(next(runs.glob('*-summary.json')).read_text())
    # 9 poses fitted (4 held out), 0.2 s of samples each: the parameters to tens of µm
    assert max(summary['identification_error'].values()) < 50e-6, summary['identification_error']
    errors = {}
    for label in ('nominal', 'calibrated'):
        topics = _read(summary['logs'][label], f'{NS}/platform/reference_safe',
                       f'{NS}/platform/pose_truth')  # fmt: skip
        truth = {s: _pose(msg.pose)[0] for s, msg in topics[f'{NS}/platform/pose_truth']}
        e = [
            np.linalg.norm(
                np.array([msg.points[0].transforms[0].translation.x,
                          msg.points[0].transforms[0].translation.y,
                          msg.points[0].transforms[0].translation.z]) - truth[s]
            )
            for s, msg in topics[f'{NS}/platform/reference_safe']
            if s in truth
        ]  # fmt: skip
        assert len(e) > 1000, label
        errors[label] = float(np.sqrt(np.mean(np.square(e))))
    assert errors['nominal'] > 2e-4, errors  # the nominal model is off by the build errors
    assert errors['calibrated'] <= 50e-6, errors
    assert errors['nominal'] >= 20 * errors['calibrated'], errors
    # legs/reference is in sensor units with the calibrated preset: it matches the readings
    topics = _read(
        summary['logs']['calibrated'], f'{NS}/legs/reference', f'{NS}/legs/joint_states'
    )
    readings = {s: np.asarray(msg.position) for s, msg in topics[f'{NS}/legs/joint_states']}
    diffs = [
        np.abs(np.asarray(msg.points[0].positions) - readings[s]).max()
        for s, msg in topics[f'{NS}/legs/reference']
        if s in readings
    ]
    assert diffs and np.median(diffs) < 20e-6, np.median(diffs)
