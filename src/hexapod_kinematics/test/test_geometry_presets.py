"""Presets: the book's Table 5.1 in metres, and validation errors that name the field."""

import copy
import math

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import (
    HexapodGeometry,
    PresetError,
    find_config_file,
    load_preset,
    preset_from_mapping,
)
from hexapod_kinematics.inverse_kinematics import leg_lengths

# Merlet Table 5.1 (seed L3306-L3314), centimetres.
TABLE_5_1_A = [
    [-12.758, 3.902, 0.0],
    [-9.758, 9.098, 0.0],
    [-3, -13, 0.0],
    [3, -13, 0.0],
    [9.758, 9.098, 0.0],
    [12.758, 3.902, 0.0],
]
TABLE_5_1_B = [
    [-7.8218, -1.052, 0.0],
    [-3, 7.3, 0.0],
    [-4.8218, -6.248, 0.0],
    [4.8218, -6.248, 0.0],
    [3, 7.3, 0.0],
    [7.8218, -1.052, 0.0],
]
PRESETS = ('inria_left_hand', 'pi_h811')


def _raw(name='inria_left_hand'):
    with open(find_config_file(name, 'robots'), encoding='utf-8') as f:
        return yaml.safe_load(f)


def test_inria_preset_is_table_5_1_in_metres():
    g = load_preset('inria_left_hand').geometry
    assert_allclose(g.base_points, np.array(TABLE_5_1_A) / 100, atol=1e-12)
    assert_allclose(g.platform_points, np.array(TABLE_5_1_B) / 100, atol=1e-12)
    assert_allclose(g.home_position, [0, 0, 0.533])  # seed L2716
    assert_allclose(g.leg_length_min, 0.50)  # seed L4654
    assert_allclose(g.leg_length_max, 0.57)


def test_table_5_1_derived_distances_match_the_digest():
    # Digest seed-ch5-7 §2.3: |OA_i| 13.3414-13.3417 cm, |CB_i| 7.8922-7.8924 cm, min 6.0 cm.
    A, B = np.array(TABLE_5_1_A), np.array(TABLE_5_1_B)
    assert np.all((np.linalg.norm(A, axis=1) > 13.3413) & (np.linalg.norm(A, axis=1) < 13.3418))
    assert np.all((np.linalg.norm(B, axis=1) > 7.8921) & (np.linalg.norm(B, axis=1) < 7.8925))
    for P in (A, B):
        d = [np.linalg.norm(P[i] - P[j]) for i in range(6) for j in range(i + 1, 6)]
        assert abs(min(d) - 6.0) < 1e-3


@pytest.mark.parametrize('name', PRESETS)
def test_presets_load_and_home_is_inside_the_limits(name):
    preset = load_preset(name)
    g = preset.geometry
    rho = leg_lengths(g, g.home_position, g.home_rotation)
    assert np.all(rho > g.leg_length_min) and np.all(rho < g.leg_length_max)
    assert preset.name == name and preset.source


def _mutate(path, value):
    data = copy.deepcopy(_raw())
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


BAD = [
    pytest.param(('geometry', 'base_points'), [[0, 0, 0]] * 5, 'geometry.base_points', id='5pts'),
    pytest.param(
        ('geometry', 'platform_points'),
        [[0, 0]] * 6,
        'geometry.platform_points: needs 6 points',
        id='2d-points',
    ),
    pytest.param(
        ('geometry', 'base_points'),
        [[math.nan, 0, 0], *TABLE_5_1_A[1:]],
        'geometry.base_points: contains NaN',
        id='nan',
    ),
    pytest.param(
        ('geometry', 'platform_points'),
        [[0.01, 0, 0], [0.01, 0, 0], [0.03, 0, 0], [0, 0.03, 0], [-0.03, 0, 0], [0, -0.03, 0]],
        'geometry.platform_points: points 1 and 2 coincide',
        id='coincident',
    ),
    pytest.param(
        ('limits', 'leg_length_min'), [0.6] * 6, r'limits.leg_length_min\[0\]', id='min>=max'
    ),
    pytest.param(
        ('limits', 'leg_length_max'),
        [0.5, 0.57, 0.57, 0.57, 0.57, math.inf],
        'limits.leg_length_max: contains NaN or Inf',
        id='inf-limit',
    ),
    pytest.param(
        ('limits', 'leg_length_min'), [0.5] * 5, 'limits.leg_length_min: needs 6', id='5lim'
    ),
    pytest.param(('limits', 'leg_length_min'), [-0.1] * 6, 'must be > 0', id='negative'),
    pytest.param(
        ('geometry', 'home_position'),
        [0, 0, 0.9],
        'geometry.home_position: leg 1',
        id='home-outside',
    ),
    pytest.param(
        ('geometry', 'home_position'), [0, 0], 'geometry.home_position: needs 3', id='home-size'
    ),
    pytest.param(('limits', 'leg_velocity_max'), 0.0, 'limits.leg_velocity_max', id='vmax'),
]


@pytest.mark.parametrize(('path', 'value', 'match'), BAD)
def test_malformed_preset_names_the_field(path, value, match):
    with pytest.raises(PresetError, match=match):
        preset_from_mapping(_mutate(path, value))


def test_missing_sections_are_named():
    data = _raw()
    del data['limits']
    with pytest.raises(PresetError, match='limits: missing section'):
        preset_from_mapping(data)
    data = _raw()
    del data['geometry']['platform_points']
    with pytest.raises(PresetError, match=r'geometry\.platform_points: missing'):
        preset_from_mapping(data)


def test_declared_shared_points_are_allowed():
    # The TSSM (Table 4.3, seed L2263) shares platform joints in pairs.
    B = [
        [0, 0.073, 0],
        [0, 0.073, 0],
        [0.048, -0.055, 0],
        [0.048, -0.055, 0],
        [-0.048, -0.055, 0],
        [-0.048, -0.055, 0],
    ]
    A = np.array(TABLE_5_1_A) / 100
    with pytest.raises(PresetError, match='coincide'):
        HexapodGeometry(A, B, 0.1, 0.9)
    g = HexapodGeometry(A, B, 0.1, 0.9, shared_platform_points=((0, 1), (2, 3), (4, 5)))
    assert g.platform_points.shape == (6, 3)
    assert not g.platform_points.flags.writeable


def test_a_non_rotation_home_orientation_is_rejected():
    A = np.array(TABLE_5_1_A) / 100
    B = np.array(TABLE_5_1_B) / 100
    with pytest.raises(PresetError, match='home_orientation: not a rotation'):
        HexapodGeometry(A, B, 0.1, 0.9, home_rotation=2 * np.eye(3))


def test_installed_share_dir_follows_the_ament_index(tmp_path, monkeypatch):
    from hexapod_kinematics.geometry import AMENT_PACKAGES, installed_share_dir

    empty, install = tmp_path / 'empty', tmp_path / 'install'
    (install / AMENT_PACKAGES).mkdir(parents=True)
    (install / AMENT_PACKAGES / 'hexapod_kinematics').touch()
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{empty}:{install}')
    assert installed_share_dir('hexapod_kinematics') == install / 'share' / 'hexapod_kinematics'
    assert installed_share_dir('hexapod_sim') is None
    monkeypatch.delenv('AMENT_PREFIX_PATH')
    assert installed_share_dir('hexapod_kinematics') is None


def test_leg_sensor_model_defaults_to_readings_equal_lengths():
    g = load_preset('inria_left_hand').geometry
    assert g.identity_sensors
    np.testing.assert_array_equal(g.leg_offsets, np.zeros(6))
    np.testing.assert_array_equal(g.sensor_gains, np.ones(6))
    rho = np.linspace(0.51, 0.56, 6)
    np.testing.assert_array_equal(g.lengths_from_readings(rho), rho)
    np.testing.assert_array_equal(g.readings_from_lengths(rho), rho)


def test_a_preset_with_leg_offsets_and_gains_converts_readings_both_ways():
    data = _raw()
    offsets = [1e-3, -2e-3, 0.5e-3, 0.0, -1e-4, 3e-4]
    gains = [1.0, 1.001, 0.999, 1.0, 1.0002, 0.9995]
    data['geometry']['leg_offsets'] = offsets
    data['geometry']['sensor_gains'] = gains
    g = preset_from_mapping(data).geometry
    assert not g.identity_sensors
    rng = np.random.default_rng(3)
    lengths = rng.uniform(0.5, 0.57, 6)
    readings = g.readings_from_lengths(lengths)
    # the contract: length = gain * reading + offset (gain 1: reported + offset)
    assert_allclose(np.asarray(gains) * readings + offsets, lengths, rtol=0, atol=1e-15)
    assert_allclose(g.lengths_from_readings(readings), lengths, rtol=0, atol=1e-15)
    rates = rng.standard_normal(6)
    assert_allclose(g.rates_from_readings(g.readings_from_rates(rates)), rates, rtol=1e-15)
    out = np.empty(6)
    assert g.lengths_from_readings(readings, out) is out  # in place, for the loop


@pytest.mark.parametrize(
    ('key', 'value', 'match'),
    [
        ('sensor_gains', [1, 1, 0, 1, 1, 1], r'geometry\.sensor_gains: every value must be > 0'),
        ('sensor_gains', [1, 1, 1], r'geometry\.sensor_gains: needs 6 values'),
        ('leg_offsets', [0, 0, float('nan'), 0, 0, 0], r'geometry\.leg_offsets: contains NaN'),
        ('leg_offsets', 'a lot', r'geometry\.leg_offsets: not a number'),
    ],
)
def test_bad_leg_sensor_values_name_the_field(key, value, match):
    data = _raw()
    data['geometry'][key] = value
    with pytest.raises(PresetError, match=match):
        preset_from_mapping(data)


def test_realtime_settings_are_applied_or_explained():
    """On the calling thread: the affinity it is given (or a warning), and a priority it may not
    have comes back as a warning, never an exception."""
    import os

    from hexapod_kinematics.realtime import RealtimeSettings, apply

    cores = sorted(os.sched_getaffinity(0))
    try:
        report = apply(RealtimeSettings(cpus=(cores[0],)))
        assert report.cpus == (cores[0],) and not report.warnings
        report = apply(RealtimeSettings(cpus=(10_000,)))
        assert report.warnings and 'not applied' in report.warnings[0]
    finally:
        os.sched_setaffinity(0, cores)
    with pytest.raises(ValueError, match='priority'):
        RealtimeSettings(priority=120)
    values = apply(RealtimeSettings()).as_values()
    assert values['realtime_priority'] == 0 and values['realtime_warnings'] == ''
