"""The machine as built (core, no DDS): leg sensors with offsets and gains, the plant simulating a
perturbed geometry, the pose tracker (noise, covariance, position-only convention), the seeded
perturbation and the preset files it writes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import exp_so3, quaternion_to_matrix, rotation_angle_between
from hexapod_sim.calibration.machine import (
    perturbed_geometry,
    true_machine_parameters,
    write_perturbed_preset,
)
from hexapod_sim.plant import PlantConfig, PlantSimulator
from hexapod_sim.sensors import (
    UNKNOWN_VARIANCE,
    LegSensors,
    PoseTracker,
    SensorConfig,
    SensorConfigError,
    TrackerConfig,
    orientation_measured,
    tracker_covariance,
)

PRESET = load_preset('inria_left_hand')
OFFSETS = np.array([1e-3, -0.8e-3, 0.3e-3, 0.0, -1e-3, 0.6e-3])
GAINS = np.array([1.0, 1.0005, 0.9995, 1.0, 1.0002, 0.9999])


def test_leg_sensors_report_length_minus_offset_over_gain():
    s = LegSensors(SensorConfig(), OFFSETS, GAINS)
    lengths = np.linspace(0.51, 0.56, 6)
    rates = np.linspace(-0.01, 0.02, 6)
    reported, rate, force = s.measure(lengths, rates, np.ones(6))
    assert_allclose(GAINS * reported + OFFSETS, lengths, rtol=0, atol=1e-15)
    assert_allclose(rate * GAINS, rates, rtol=1e-15)
    assert_allclose(force, np.ones(6))
    with pytest.raises(SensorConfigError, match='gains > 0'):
        LegSensors(SensorConfig(), OFFSETS, np.zeros(6))


def test_the_plant_simulates_the_true_geometry_and_its_sensors():
    true = perturbed_geometry(PRESET.geometry, seed=4, gain_amplitude=1e-3)
    sim = PlantSimulator(dataclasses.replace(PRESET, geometry=true), PlantConfig())
    p = PRESET.geometry.home_position + np.array([0.003, -0.002, 0.004])
    R = exp_so3([0.02, -0.03, 0.05])
    sim.reset(p, R)
    reported, _, _ = sim.measure()
    # the true anchors, then the true sensors: (|A_i B_i| - offset) / gain
    expected = (leg_lengths(true, p, R) - true.leg_offsets) / true.sensor_gains
    assert_allclose(reported, expected, rtol=0, atol=1e-13)
    nominal = leg_lengths(PRESET.geometry, p, R)
    assert np.max(np.abs(reported - nominal)) > 1e-4  # the nominal model would be mm off


def test_tracker_noise_has_the_configured_statistics_and_covariance():
    cfg = TrackerConfig(rate=100.0, noise_position=2e-6, noise_orientation=5e-6, seed=3)
    tracker = PoseTracker(cfg)
    p = np.array([0.01, -0.02, 0.53])
    R = exp_so3([0.1, -0.2, 0.3])
    samples = np.array([tracker.measure(p, R) for _ in range(4000)])
    dp = samples[:, :3] - p
    assert_allclose(dp.mean(axis=0), 0.0, atol=4 * 2e-6 / np.sqrt(4000))
    assert_allclose(dp.std(axis=0), 2e-6, rtol=0.05)
    angles = np.array(
        [rotation_angle_between(quaternion_to_matrix(q), R) for q in samples[:, 3:7]]
    )
    # |n| of a 3-D Gaussian with sigma 5 µrad per axis: RMS sqrt(3) sigma
    assert_allclose(np.sqrt(np.mean(angles**2)), np.sqrt(3) * 5e-6, rtol=0.05)
    cov = samples[0, 7:].reshape(6, 6)
    assert_allclose(np.diag(cov), [4e-12] * 3 + [25e-12] * 3)
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    assert orientation_measured(samples[0, 7:])
    tracker.reset()
    assert_allclose(tracker.measure(p, R), samples[0])  # reproducible from the seed


def test_a_position_only_tracker_says_so_in_its_covariance():
    cfg = TrackerConfig(rate=100.0, noise_position=1e-6, noise_orientation=5e-6,
                        position_only=True)  # fmt: skip
    out = PoseTracker(cfg).measure(np.zeros(3), exp_so3([0.1, 0.2, 0.3]))
    assert_allclose(out[3:7], [0.0, 0.0, 0.0, 1.0])  # no orientation to report
    assert_allclose(np.diag(out[7:].reshape(6, 6))[3:], UNKNOWN_VARIANCE)
    assert not orientation_measured(out[7:])
    unknown = tracker_covariance(TrackerConfig(noise_orientation=1e-6)).copy()
    unknown[21] = -1.0  # the sensor_msgs convention on the orientation block: also "unknown"
    assert not orientation_measured(unknown)
    assert orientation_measured(tracker_covariance(TrackerConfig()))  # noise-free: exact


def test_tracker_rate_must_be_a_whole_number_of_ticks():
    assert TrackerConfig(rate=250.0).every(1_000_000) == 4
    assert TrackerConfig(rate=1000.0).every(1_000_000) == 1
    with pytest.raises(SensorConfigError, match=r'plant\.tracker\.rate = 300 Hz must divide'):
        TrackerConfig(rate=300.0).every(1_000_000)
    with pytest.raises(SensorConfigError, match='must divide'):
        TrackerConfig(rate=2000.0).every(1_000_000)
    with pytest.raises(SensorConfigError, match=r'plant\.tracker\.noise_position'):
        TrackerConfig(noise_position=-1.0)


def test_perturbation_is_seeded_and_bounded():
    g = PRESET.geometry
    a = perturbed_geometry(g, seed=11, joint_amplitude=5e-4, offset_amplitude=1e-3)
    b = perturbed_geometry(g, seed=11, joint_amplitude=5e-4, offset_amplitude=1e-3)
    c = perturbed_geometry(g, seed=12, joint_amplitude=5e-4, offset_amplitude=1e-3)
    assert_allclose(a.base_points, b.base_points, rtol=0, atol=0)
    assert np.abs(a.base_points - c.base_points).max() > 1e-5
    for got, nominal, amplitude in (
        (a.base_points, g.base_points, 5e-4),
        (a.platform_points, g.platform_points, 5e-4),
        (a.leg_offsets, g.leg_offsets, 1e-3),
    ):
        d = np.abs(got - nominal)
        assert d.max() <= amplitude and d.max() > 0.5 * amplitude
    assert_allclose(a.sensor_gains, 1.0)
    params = true_machine_parameters(a)
    assert len(params['plant.true.base_points']) == 18
    assert len(params['plant.true.leg_offsets']) == 6


def test_the_perturbed_preset_file_loads_as_the_machine_as_built(tmp_path):
    path = tmp_path / 'true.yaml'
    written = write_perturbed_preset(path, PRESET, seed=5, gain_amplitude=2e-4)
    again = load_preset(path)
    expected = perturbed_geometry(PRESET.geometry, 5, gain_amplitude=2e-4)
    for got in (written.geometry, again.geometry):
        assert_allclose(got.base_points, expected.base_points, rtol=0, atol=0)
        assert_allclose(got.platform_points, expected.platform_points, rtol=0, atol=0)
        assert_allclose(got.leg_offsets, expected.leg_offsets, rtol=0, atol=0)
        assert_allclose(got.sensor_gains, expected.sensor_gains, rtol=0, atol=0)
    assert again.name == 'inria_left_hand_as_built_seed5'
    assert again.platform.mass == PRESET.platform.mass  # everything but the geometry kept
    assert again.raw['perturbation']['seed'] == 5
