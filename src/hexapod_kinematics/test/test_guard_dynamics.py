"""The guard's force layer is the machine's dynamics (issue 12 part 2): the closed chain of
``hexapod_kinematics.dynamics`` (platform with payload, every leg's cylinder and rod), computed in
the guard's compiled kernel, equals the model the controller computes with and the plant
integrates (Pinocchio), and the validator's predicted peak is the force along the reference.

The issue's numbers, home pose, 1.5 m/s² of lateral acceleration: the rigid-body platform alone
6.11 N, the book's model with J_i = 0.0389 kg m² 9.70 N, the closed chain 11.22 N.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hexapod_kinematics.dynamics import kernels as kern
from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
from hexapod_kinematics.dynamics.merlet import MerletModel
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import Evaluator, GuardConfig, validate_path
from hexapod_kinematics.path import GENERAL, PathSample, PathSegment
from hexapod_kinematics.rotations import exp_so3

PRESETS = ('inria_left_hand', 'pi_h811')


def _random_states(g, rng, n):
    for _ in range(n):
        p = g.home_position + rng.uniform(-1, 1, 3) * 0.3 * g.stroke.mean()
        R = exp_so3(rng.uniform(-0.25, 0.25, 3))
        yield p, R, rng.uniform(-0.3, 0.3, 6), rng.uniform(-6.0, 6.0, 6), rng.uniform(-3, 3, 6)


@pytest.mark.parametrize('preset_name', PRESETS)
def test_the_compiled_tree_forces_are_pinocchios_rnea(preset_name):
    preset = load_preset(preset_name)
    model = ClosedChainModel(preset)
    geo = kern.leg_frames(preset.geometry)
    np.testing.assert_array_equal(geo, model._geo)  # the same leg frames
    bodies = kern.body_table(model.platform, model.payload, model.legs)
    lw, q = np.zeros((6, kern.LW_SIZE)), np.zeros(25)
    v, a, jinv = np.zeros(24), np.zeros(24), np.zeros((6, 6))
    work, tau = np.zeros(32), np.zeros(24)
    for p, R, W, Wd, _ in _random_states(preset.geometry, np.random.default_rng(2), 100):
        assert kern.kinematics(2, p, R, W, Wd, geo, lw, q, v, a, jinv, 1e-6) == kern.OK
        kern.tree_forces(R, W, Wd, geo, lw, q, v, a, bodies, model.gravity, work, tau)
        ref = pin.rnea(model.model, model.data, q, v, a)
        np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize('preset_name', PRESETS)
def test_the_guards_leg_forces_are_the_closed_chain_inverse_dynamics(preset_name):
    """At random states, with an external wrench: the actuator layer's forces (aux) and margins
    are ClosedChainModel.inverse_dynamics, to rounding."""
    preset = load_preset(preset_name)
    model = ClosedChainModel(preset)
    for ext in (None, np.array([1.0, -2.0, 3.0, 0.05, -0.02, 0.01])):
        config = GuardConfig.from_preset(preset, external_wrench=ext)
        ev = Evaluator(config)
        rng = np.random.default_rng(5)
        for p, R, W, Wd, _ in _random_states(preset.geometry, rng, 60):
            report = ev.check(p, R, W, Wd)
            ref = model.inverse_dynamics(p, R, W, Wd, ext)
            np.testing.assert_allclose(report.dynamic_leg_forces, ref, rtol=0, atol=1e-10)
            force = report.layer('actuator_limits').margins[-6:]
            np.testing.assert_allclose(
                [mg.value for mg in force], config.leg_force_max - np.abs(ref), atol=1e-10
            )


def test_the_issues_numbers_at_home_with_lateral_acceleration():
    preset = load_preset('inria_left_hand')
    g = preset.geometry
    W, Wd = np.zeros(6), np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    guard = Evaluator(GuardConfig.from_preset(preset)).check(
        g.home_position, g.home_rotation, W, Wd
    )
    platform_only = Evaluator(GuardConfig.from_preset(preset, legs=None)).check(
        g.home_position, g.home_rotation, W, Wd
    )
    plant = ClosedChainModel(preset).inverse_dynamics(g.home_position, g.home_rotation, W, Wd)
    book = MerletModel.from_preset(preset).inverse_dynamics(
        g.home_position, g.home_rotation, W, Wd
    )
    assert np.abs(platform_only.dynamic_leg_forces).max() == pytest.approx(6.11, abs=0.005)
    assert np.abs(book).max() == pytest.approx(9.70, abs=0.005)
    assert np.abs(plant).max() == pytest.approx(11.22, abs=0.005)
    np.testing.assert_allclose(guard.dynamic_leg_forces, plant, atol=1e-12)


def test_statics_only_without_dynamic_force_include_the_legs_weight():
    preset = load_preset('inria_left_hand')
    g = preset.geometry
    ev = Evaluator(GuardConfig.from_preset(preset, dynamic_force=False))
    report = ev.check(g.home_position, g.home_rotation, np.ones(6), np.ones(6))
    gravity = ClosedChainModel(preset).gravity_forces(g.home_position, g.home_rotation)
    np.testing.assert_allclose(report.dynamic_leg_forces, gravity, atol=1e-12)


class _Swing:
    """A general path: C swings along x, x(t) = A (1 − cos 2πt/T)/2, for one period."""

    def __init__(self, origin, amplitude, period):
        self.o, self.A, self.T = np.asarray(origin, float), amplitude, period

    duration = property(lambda self: self.T)
    segments = property(lambda self: (PathSegment(0.0, self.T, GENERAL),))
    speed_bound = property(lambda self: (np.pi * self.A / self.T * (1 + 1e-9), 0.0))

    def sample(self, t):
        t = min(max(float(t), 0.0), self.T)
        w = 2 * np.pi / self.T
        x = 0.5 * self.A * (1 - np.cos(w * t))
        v = 0.5 * self.A * w * np.sin(w * t)
        acc = 0.5 * self.A * w * w * np.cos(w * t)
        return PathSample(
            self.o + np.array([x, 0.0, 0.0]),
            np.eye(3),
            np.array([v, 0, 0, 0, 0, 0.0]),
            np.array([acc, 0, 0, 0, 0, 0.0]),
        )


def test_the_predicted_peak_is_the_force_along_the_path_and_the_limit_holds_it():
    """The validator's peak_leg_force against the closed chain sampled every 0.1 ms along the
    path: within 0.1 % (the refinement around the peaks); a limit between the platform-only and
    the real peak rejects the path in the force layer, the platform-only model accepts it."""
    preset = load_preset('inria_left_hand')
    g = preset.geometry
    model = ClosedChainModel(preset)
    path = _Swing(g.home_position, 0.02, 0.5)  # peak 1.58 m/s²
    result = validate_path(GuardConfig.from_preset(preset), path)
    assert result.accepted, result.describe()
    dense = max(
        np.abs(model.inverse_dynamics(s.position, s.rotation, s.twist, s.acceleration)).max()
        for s in map(path.sample, np.arange(0.0, path.duration, 1e-4))
    )
    assert dense * (1 - 1e-3) <= result.peak_leg_force <= dense * (1 + 1e-9)
    assert f'peak leg force {result.peak_leg_force:.3f} N' in result.describe()
    assert ('peak_leg_force_n', f'{result.peak_leg_force:.6g}') in result.as_key_values()
    rigid = validate_path(GuardConfig.from_preset(preset, legs=None), path).peak_leg_force
    limit = 0.5 * (rigid + result.peak_leg_force)
    weak = GuardConfig.build(
        g,
        leg_force_max=limit,
        mass=preset.platform.mass,
        com=preset.platform.com,
        inertia=preset.platform.inertia,
        legs=preset.leg,
        gravity=preset.gravity,
    )
    rejected = validate_path(weak, path)
    assert not rejected.accepted and rejected.violation.layer == 'actuator_limits'
    assert rejected.violation.check == 'force'
    massless = GuardConfig.build(
        g,
        leg_force_max=limit,
        mass=preset.platform.mass,
        com=preset.platform.com,
        inertia=preset.platform.inertia,
        gravity=preset.gravity,
    )
    assert validate_path(massless, path).accepted


def test_leg_inertia_is_validated():
    preset = load_preset('inria_left_hand')
    with pytest.raises(Exception, match='LegInertia'):
        GuardConfig.build(preset.geometry, legs=[preset.leg] * 5)
