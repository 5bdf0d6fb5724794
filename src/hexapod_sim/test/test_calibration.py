"""Kinematic calibration (Merlet ch. 10, IK method; digest seed-ch8-11 §4), core and CLI, no DDS:
the analytic identification Jacobian, accuracy noise-free and with tracker noise (with standard
deviations that match the actual errors), the observability counts (position only: rank 39 of
42, one oriented pose restores 42), the static poses of a log, and every bad input of
``calibrate`` answered by a message naming what is missing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import LEG_NAMES, load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.rotations import exp_so3, quaternion_to_matrix
from hexapod_sim.calibration.cli import calibrate_main
from hexapod_sim.calibration.identification import (
    CalibrationError,
    PoseSet,
    identify,
    leg_jacobian,
    leg_residuals,
    leg_vector,
    observability,
    pose_errors,
)
from hexapod_sim.calibration.machine import perturbed_geometry
from hexapod_sim.calibration.poses import select_poses
from hexapod_sim.calibration.samples import chordal_mean, read_static_poses
from hexapod_sim.mcap_log import LogWriter
from hexapod_sim.sensors import PoseTracker, TrackerConfig

PRESET = load_preset('inria_left_hand')
NOMINAL = PRESET.geometry
JOINTS = '/hexapod/legs/joint_states'
TRACKER = '/hexapod/platform/pose_measured'


@pytest.fixture(scope='module')
def design():
    """24 well-chosen poses + home (calibration-poses' method), full pose measured."""
    s = select_poses(PRESET, 24, candidates=1500, seed=1)
    return s.positions, s.rotations


@pytest.fixture(scope='module')
def design12():
    s = select_poses(PRESET, 12, candidates=1500, seed=4)
    return s.positions, s.rotations


def readings_at(true, P, Rs):
    return np.array(
        [true.readings_from_lengths(leg_lengths(true, p, R)) for p, R in zip(P, Rs, strict=True)]
    )


def truth_vector(true, k):
    return np.concatenate([leg_vector(true, i)[:k] for i in range(6)])


def identified_vector(calibration):
    return np.concatenate([leg.identified for leg in calibration.legs])


def std_vector(calibration):
    return np.concatenate([leg.std for leg in calibration.legs])


# --- the model -----------------------------------------------------------------------------


@pytest.mark.parametrize('k', [7, 8])
def test_the_identification_jacobian_matches_finite_differences(k):
    rng = np.random.default_rng(0)
    P = NOMINAL.home_position + rng.uniform(-0.02, 0.02, (9, 3))
    Rs = np.array([exp_so3(rng.uniform(-0.2, 0.2, 3)) for _ in range(9)])
    x = leg_vector(perturbed_geometry(NOMINAL, 1, gain_amplitude=1e-3), 2)[:k]
    rho = rng.uniform(0.51, 0.56, 9)
    J = leg_jacobian(x, P, Rs, rho)
    h = 1e-7
    J_fd = np.column_stack(
        [
            (leg_residuals(x + h * e, P, Rs, rho) - leg_residuals(x - h * e, P, Rs, rho)) / (2 * h)
            for e in np.eye(k)
        ]
    )
    assert_allclose(J, J_fd, rtol=0, atol=1e-8)
    # the digest §4.7 forms: dr/dA = -n, dr/dB = n R, dr/doffset = -1
    v = P[0] + Rs[0] @ x[3:6] - x[:3]
    n = v / np.linalg.norm(v)
    assert_allclose(J[0, :3], -n)
    assert_allclose(J[0, 3:6], n @ Rs[0])
    assert J[0, 6] == -1.0


def test_the_observability_indices_follow_their_definitions(design):
    P, Rs = design
    poses = PoseSet(P, Rs, np.ones(len(P), bool), readings_at(NOMINAL, P, Rs))
    c = identify(poses, NOMINAL)
    J = leg_jacobian(leg_vector(NOMINAL, 0)[:7], P, Rs, poses.readings[:, 0])
    s = np.linalg.svd(J, compute_uv=False)
    obs = c.legs[0].observability
    assert obs.rank == 7
    assert_allclose(obs.condition, s[0] / s[-1], rtol=1e-9)
    # Borm-Menq O_1 = (s_1 ... s_L)^(1/L) / sqrt(N); Daney's sqrt(det JtJ) = prod s
    assert_allclose(obs.o1, np.prod(s) ** (1 / 7) / math.sqrt(len(P)), rtol=1e-9)
    assert_allclose(np.prod(s), math.sqrt(np.linalg.det(J.T @ J)), rtol=1e-6)
    assert_allclose(obs.noise_amplification, s[-1] ** 2 / s[0], rtol=1e-9)
    # the whole problem is block diagonal: its singular values are the legs' together
    all_s = np.sort(np.concatenate([leg.observability.singular_values for leg in c.legs]))
    assert_allclose(np.sort(c.observability.singular_values), all_s, rtol=1e-9)


# --- accuracy ----------------------------------------------------------------------------------


@pytest.mark.parametrize(('model', 'gain_amplitude'), [(42, 0.0), (48, 1e-3)])
def test_noise_free_well_chosen_poses_give_every_parameter_within_1um(
    design12, model, gain_amplitude
):
    P, Rs = design12
    assert len(P) >= 12
    true = perturbed_geometry(NOMINAL, seed=9, gain_amplitude=gain_amplitude)
    poses = PoseSet(P, Rs, np.ones(len(P), bool), readings_at(true, P, Rs))
    c = identify(poses, NOMINAL, model)
    k = 7 if model == 42 else 8
    error = identified_vector(c) - truth_vector(true, k)
    lengths = np.ones(error.size, bool)
    if k == 8:
        lengths[7::8] = False
        assert np.abs(error[~lengths]).max() < 1e-9  # the gains, dimensionless
    assert np.abs(error[lengths]).max() < 1e-6, np.abs(error).max()
    assert c.observability.rank == 6 * k
    assert max(leg.eps_fit for leg in c.legs) < 1e-9
    dp, da = pose_errors(c.geometry, poses)
    assert np.nanmax(dp) < 1e-9 and np.nanmax(da) < 1e-9
    dp0, _ = pose_errors(NOMINAL, poses)
    assert np.nanmax(dp0) > 1e-4  # what the nominal model gets wrong


def noisy_poses(P0, R0, rng, sigma_p, sigma_r, samples):
    """The tracker's view of each pose: ``samples`` noisy samples averaged as the log reader
    does (mean position, chordal mean of the orientations)."""
    tracker = PoseTracker(
        TrackerConfig(rate=1.0, noise_position=sigma_p, noise_orientation=sigma_r,
                      seed=int(rng.integers(1 << 30)))
    )  # fmt: skip
    P, Rs = [], []
    for p, R in zip(P0, R0, strict=True):
        out = np.array([tracker.measure(p, R) for _ in range(samples)])
        P.append(out[:, :3].mean(axis=0))
        Rs.append(chordal_mean(np.array([quaternion_to_matrix(q) for q in out[:, 3:7]])))
    return np.array(P), np.array(Rs)


def test_a_noisy_tracker_gives_20um_and_standard_deviations_that_match_the_errors(design):
    """1 µm / 5 µrad per tracker sample, each static pose the mean of 100 samples (0.2 s at
    500 Hz), 25 poses: every parameter within 20 µm of the truth, and the actual error within 3
    reported standard deviations for >= 95 % of the parameters over 8 seeds."""
    P0, R0 = design
    inside, worst, z = [], [], []
    for seed in range(8):
        true = perturbed_geometry(NOMINAL, seed=100 + seed)
        rng = np.random.default_rng(seed)
        P, Rs = noisy_poses(P0, R0, rng, 1e-6, 5e-6, 100)
        poses = PoseSet(P, Rs, np.ones(len(P), bool), readings_at(true, P0, R0))
        c = identify(poses, NOMINAL)
        error = identified_vector(c) - truth_vector(true, 7)
        std = std_vector(c)
        worst.append(np.abs(error).max())
        inside.append(np.abs(error) <= 3 * std)
        z.append(error / std)
        assert np.all(std > 0) and np.all(std < 20e-6)
    assert max(worst) <= 20e-6, np.array(worst) * 1e6
    assert np.mean(inside) >= 0.95, np.mean(inside)
    # and not vacuously large either: the normalised errors have an RMS near 1
    assert 0.6 < np.sqrt(np.mean(np.square(z))) < 1.5, np.sqrt(np.mean(np.square(z)))


# --- observability -----------------------------------------------------------------------------


def test_a_position_only_tracker_is_rank_39_of_42_and_names_the_3_directions(design):
    P, Rs = design
    true = perturbed_geometry(NOMINAL, seed=2)
    poses = PoseSet(P, Rs, np.zeros(len(P), bool), readings_at(true, P, Rs))
    c = identify(poses, NOMINAL)
    assert not c.identifiable and c.geometry is None
    assert c.observability.rank == 39 and c.observability.n_parameters == 42
    names = c.observability.unobservable
    assert len(names) == 3
    for axis in 'xyz':
        assert any(f'rotation of B_1..B_6 about the platform {axis} axis' in d for d in names)
    assert all(np.all(np.isnan(leg.identified)) for leg in c.legs)  # no numbers that look fine


def test_one_pose_with_orientation_restores_full_rank(design):
    P, Rs = design
    true = perturbed_geometry(NOMINAL, seed=2)
    oriented = np.zeros(len(P), bool)
    oriented[3] = True
    poses = PoseSet(P, Rs, oriented, readings_at(true, P, Rs))
    c = identify(poses, NOMINAL)
    assert c.identifiable and c.observability.rank == 42 and c.n_unoriented == len(P) - 1
    error = identified_vector(c) - truth_vector(true, 7)
    assert np.abs(error).max() < 1e-6


def test_poses_that_never_rotate_are_rank_deficient_and_say_why():
    rng = np.random.default_rng(3)
    P = NOMINAL.home_position + rng.uniform(-0.02, 0.02, (10, 3))
    Rs = np.repeat(exp_so3([0.05, 0.0, 0.1])[None], 10, axis=0)
    c = identify(PoseSet(P, Rs, np.ones(10, bool), readings_at(NOMINAL, P, Rs)), NOMINAL)
    assert not c.identifiable
    leg = c.legs[0].observability
    assert leg.rank == 4 and len(leg.unobservable) == 3
    assert all('the orientation is the same at every pose' in d for d in leg.unobservable)


def test_fewer_poses_than_parameters_is_an_error_naming_the_counts(design):
    P, Rs = design
    poses = PoseSet(P[:6], Rs[:6], np.ones(6, bool), readings_at(NOMINAL, P[:6], Rs[:6]))
    with pytest.raises(CalibrationError, match=r'6 static poses to fit, need at least 7: 7 param'):
        identify(poses, NOMINAL)
    with pytest.raises(CalibrationError, match='need at least 8'):
        identify(poses, NOMINAL, 48)
    with pytest.raises(CalibrationError, match='model must be one of'):
        identify(poses, NOMINAL, 54)


def test_observability_of_an_empty_direction_set():
    obs = observability(np.eye(3), 3, ['a', 'b', 'c'])
    assert obs.full_rank and obs.unobservable == () and obs.condition == 1.0


# --- logs ------------------------------------------------------------------------------------


def write_log(path, true, P, Rs, *, oriented=None, tracker=True, noise=(0.0, 0.0), rest=0.3,
              move=0.05, every=2, seed=0):  # fmt: skip
    """A log like the plant's at 1 kHz: for each pose a motion (leg rates 1 cm/s), then a rest
    (rates 0) with tracker samples every ``every`` ticks (``oriented[j]``: with orientation)."""
    oriented = np.ones(len(P), bool) if oriented is None else oriented
    trackers = {
        flag: PoseTracker(
            TrackerConfig(rate=1.0, noise_position=noise[0], noise_orientation=noise[1],
                          position_only=not flag, seed=seed)
        )
        for flag in (True, False)
    }  # fmt: skip
    js = cdr.JointStateEncoder(LEG_NAMES)
    pose = cdr.pose_with_covariance_encoder('hexapod_base')
    k = 0
    with LogWriter(path) as w:
        w.add_channel(JOINTS, 'sensor_msgs/msg/JointState')
        if tracker:
            w.add_channel(TRACKER, 'geometry_msgs/msg/PoseWithCovarianceStamped')
        for j, (p, R) in enumerate(zip(P, Rs, strict=True)):
            rho = true.readings_from_lengths(leg_lengths(true, p, R))
            for tick in range(round((move + rest) * 1000)):
                t = k * 1_000_000
                moving = tick < round(move * 1000)
                w.write(
                    JOINTS, t, js.encode(t, rho, np.full(6, 0.01 if moving else 0.0), np.zeros(6))
                )
                if tracker and not moving and k % every == 0:
                    w.write(TRACKER, t, pose.encode(t, trackers[bool(oriented[j])].measure(p, R)))
                k += 1
    return path


def test_static_poses_are_found_and_averaged(tmp_path, design12):
    P, Rs = design12
    true = perturbed_geometry(NOMINAL, seed=5)
    log = write_log(tmp_path / 'a.mcap', true, P, Rs, noise=(1e-6, 5e-6))
    static = read_static_poses(log, settle=0.1, min_samples=5)
    assert len(static.poses) == len(P) and static.rests == len(P)
    # 0.2 s of rest at 500 Hz after the settle time: 100 samples averaged per pose
    assert all(w.samples == 100 and w.ticks == 200 for w in static.windows)
    assert np.abs(static.poses.positions - P).max() < 4 * 1e-6 / math.sqrt(100)
    assert_allclose(static.poses.readings, readings_at(true, P, Rs), rtol=0, atol=1e-14)
    assert np.all(static.poses.orientation_measured)


def test_calibrate_on_a_log_writes_a_preset_every_node_loads(tmp_path, design12, capsys):
    P, Rs = design12
    true = perturbed_geometry(NOMINAL, seed=6)
    log = write_log(tmp_path / 'good.mcap', true, P, Rs)
    out, result = tmp_path / 'robot.yaml', tmp_path / 'result.json'
    code = calibrate_main([str(log), '--out', str(out), '--holdout', '0.2', '--json', str(result)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert 'rank 42 of 42' in text and 'ε held-out' in text and 'correction' in text
    calibrated = load_preset(out).geometry
    assert np.abs(calibrated.base_points - true.base_points).max() < 1e-6
    assert np.abs(calibrated.platform_points - true.platform_points).max() < 1e-6
    assert np.abs(calibrated.leg_offsets - true.leg_offsets).max() < 1e-6
    numbers = json.loads(result.read_text())
    assert numbers['poses_fit'] + numbers['poses_holdout'] == len(P)
    assert numbers['pose_error']['held-out poses']['calibrated_position_max'] < 1e-8


def test_calibrate_refuses_a_log_without_tracker_poses(tmp_path, design12, capsys):
    P, Rs = design12
    log = write_log(tmp_path / 'no_tracker.mcap', NOMINAL, P, Rs, tracker=False)
    assert calibrate_main([str(log)]) == 2
    err = capsys.readouterr().err
    assert 'no tracker poses: topic /hexapod/platform/pose_measured is absent' in err
    assert 'plant.tracker.rate' in err


def test_calibrate_refuses_fewer_static_poses_than_parameters(tmp_path, design12, capsys):
    P, Rs = design12
    log = write_log(tmp_path / 'few.mcap', NOMINAL, P[:8], Rs[:8])
    assert calibrate_main([str(log), '--holdout', '0.3']) == 2
    err = capsys.readouterr().err
    assert '8 static poses' in err and '2 held out' in err and 'needs at least 7' in err
    assert 'record at least 10 static poses' in err


def test_calibrate_reports_the_rank_deficiency_of_a_position_only_log(tmp_path, design, capsys):
    P, Rs = design
    true = perturbed_geometry(NOMINAL, seed=8)
    log = write_log(tmp_path / 'pos.mcap', true, P, Rs, oriented=np.zeros(len(P), bool))
    out = tmp_path / 'robot.yaml'
    assert calibrate_main([str(log), '--out', str(out)]) == 1
    text = capsys.readouterr().out
    assert 'rank 39 of 42' in text and 'RANK DEFICIENT: 3 unobservable' in text
    assert 'about the platform z axis' in text and 'no preset written' in text
    assert not out.exists()
    oriented = np.zeros(len(P), bool)
    oriented[0] = True  # one pose with orientation (home)
    log = write_log(tmp_path / 'one.mcap', true, P, Rs, oriented=oriented)
    assert calibrate_main([str(log), '--out', str(out), '--holdout', '0.2']) == 0
    assert 'rank 42 of 42' in capsys.readouterr().out
    assert np.abs(load_preset(out).geometry.base_points - true.base_points).max() < 1e-6


def test_bad_input_is_a_message_not_a_traceback(tmp_path):
    exe = Path(sys.executable).parent / 'calibrate'
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not an mcap file at all')
    for args, needle in (
        ([str(tmp_path / 'missing.mcap')], 'cannot read the log'),
        ([str(garbage)], 'cannot read the log'),
        ([str(garbage), '--model', '54'], 'invalid choice'),
        ([str(garbage), '--holdout', '1.5'], '--holdout must be in [0, 1)'),
        ([str(garbage), '--preset', 'no_such_robot'], '--preset: config file'),
    ):
        run = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, (args, run.stdout, run.stderr)
        assert needle in run.stderr, (args, run.stderr)
        assert 'Traceback' not in run.stderr


def test_recalibrating_a_48_parameter_preset_with_42_keeps_its_gains(design12):
    """A machine whose gains are known (a previous 48-parameter calibration): the 42-parameter
    model identifies the rest with those gains fixed."""
    import dataclasses

    P, Rs = design12
    true = perturbed_geometry(NOMINAL, seed=3, gain_amplitude=1e-3)
    believed = dataclasses.replace(NOMINAL, sensor_gains=true.sensor_gains)
    poses = PoseSet(P, Rs, np.ones(len(P), bool), readings_at(true, P, Rs))
    c = identify(poses, believed, 42)
    assert_allclose(c.geometry.sensor_gains, true.sensor_gains, rtol=0, atol=0)
    assert np.abs(c.geometry.leg_offsets - true.leg_offsets).max() < 1e-9
    assert np.abs(c.geometry.base_points - true.base_points).max() < 1e-9


def test_a_log_without_rests_long_enough_is_refused_with_the_reason(tmp_path, design12, capsys):
    P, Rs = design12
    log = write_log(tmp_path / 'short.mcap', NOMINAL, P, Rs, rest=0.05)  # < the 0.1 s settle
    assert calibrate_main([str(log)]) == 2
    err = capsys.readouterr().err
    assert f'no static pose: {len(P)} rests' in err and 'settle time of 0.1 s' in err
