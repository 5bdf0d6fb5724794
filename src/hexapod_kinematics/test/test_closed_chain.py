"""ClosedChainModel: loop closure, the twist/acceleration conventions, dynamics cross-checks."""

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.dynamics.closed_chain import (
    ClosedChainModel,
    ModelInputError,
    SingularConfigurationError,
)
from hexapod_kinematics.geometry import LegInertia, RigidBodyInertia, load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian, leg_accelerations
from hexapod_kinematics.rotations import exp_so3

PRESETS = ('inria_left_hand', 'pi_h811')


@pytest.fixture(scope='module', params=PRESETS)
def setup(request):
    preset = load_preset(request.param)
    return preset, ClosedChainModel(preset)


def random_state(preset, rng, scale=1.0):
    """A pose inside the preset's workspace and a random twist/twist rate."""
    g = preset.geometry
    span = 0.3 * (g.leg_length_max - g.leg_length_min).min()
    p = g.home_position + rng.uniform(-span, span, 3)
    R = exp_so3(rng.uniform(-0.15, 0.15, 3)) @ g.home_rotation
    W = scale * np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.5, 3)]
    Wd = scale * np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 5.0, 3)]
    return p, R, W, Wd


def pose_path(p, R, W, Wd, t):
    """A pose path through (p, R) with twist W and twist rate Wd at t = 0 (to second order)."""
    return p + W[:3] * t + 0.5 * Wd[:3] * t * t, exp_so3(W[3:] * t + 0.5 * Wd[3:] * t * t) @ R


def test_configuration_closes_every_loop_and_has_the_right_leg_lengths(setup):
    preset, model = setup
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, R, _, _ = random_state(preset, rng)
        q = model.configuration(p, R)
        assert model.closure_error(q) < 1e-12
        assert_allclose(
            q[model.actuated_configuration_indices], leg_lengths(preset.geometry, p, R)
        )
        assert_allclose(q[:3], p)
        assert_allclose(pin.Quaternion(q[3:7]).toRotationMatrix(), R, atol=1e-14)


def test_u_joint_angles_are_zero_at_home_and_small_over_the_workspace(setup):
    preset, model = setup
    g = preset.geometry
    q = model.configuration(g.home_position, g.home_rotation)
    assert_allclose(q[7::3], 0.0, atol=1e-12)
    assert_allclose(q[8::3], 0.0, atol=1e-12)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(50):
        p, R, _, _ = random_state(preset, rng)
        q = model.configuration(p, R)
        worst = max(worst, np.abs(q[7::3]).max(), np.abs(q[8::3]).max())
    assert worst < np.radians(30.0)  # gimbal lock is at 90°


def test_velocity_is_the_derivative_of_the_configuration(setup):
    preset, model = setup
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(5):
        p, R, W, Wd = random_state(preset, rng)
        v = model.velocity(p, R, W)
        q_plus = model.configuration(*pose_path(p, R, W, Wd, h))
        q_minus = model.configuration(*pose_path(p, R, W, Wd, -h))
        v_fd = pin.difference(model.model, q_minus, q_plus) / (2 * h)
        assert_allclose(v, v_fd, atol=1e-7 * max(1.0, np.abs(v).max()))


def test_velocity_gradient_spans_the_constraint_null_space(setup):
    preset, model = setup
    rng = np.random.default_rng(3)
    p, R, W, _ = random_state(preset, rng)
    G = model.velocity_gradient(p, R)
    assert_allclose(G @ W, model.velocity(p, R, W), atol=1e-14)
    Jc = model.constraint_jacobian(model.configuration(p, R))
    assert_allclose(Jc @ G, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(G) == 6
    assert_allclose(G[model.actuated_velocity_indices], inverse_jacobian(preset.geometry, p, R))


def test_joint_accelerations_are_the_derivative_of_the_velocity(setup):
    preset, model = setup
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(5):
        p, R, W, Wd = random_state(preset, rng)
        a = model.joint_accelerations(p, R, W, Wd)
        # Along the path, W(t) = W + Wd t to first order (Ω(t) of exp(Ω t + ½ α t²) R is Ω + α t).
        v_plus = model.velocity(*pose_path(p, R, W, Wd, h), W + h * Wd)
        v_minus = model.velocity(*pose_path(p, R, W, Wd, -h), W - h * Wd)
        a_fd = (v_plus - v_minus) / (2 * h)
        # The free-flyer block is the derivative of the *local* velocity [Rᵀ V, Rᵀ Ω].
        assert_allclose(a, a_fd, atol=1e-6 * max(1.0, np.abs(a).max()))
        assert_allclose(
            a[model.actuated_velocity_indices],
            leg_accelerations(preset.geometry, p, R, W, Wd),
            atol=1e-12,
        )


def test_twist_conventions_match_pinocchio_frame_quantities(setup):
    """V_C, Ω and the classical acceleration a_C of C, read back from Pinocchio in the world."""
    preset, model = setup
    rng = np.random.default_rng(5)
    p, R, W, Wd = random_state(preset, rng, scale=3.0)
    q = model.configuration(p, R)
    v = model.velocity(p, R, W)
    a = model.joint_accelerations(p, R, W, Wd)
    m, d = model.model, model.data
    pin.forwardKinematics(m, d, q, v, a)
    jid = model.platform_joint
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    vel = pin.getVelocity(m, d, jid, frame)
    assert_allclose(vel.linear, W[:3], atol=1e-14)
    assert_allclose(vel.angular, W[3:], atol=1e-14)
    acc = pin.getClassicalAcceleration(m, d, jid, frame)
    assert_allclose(acc.linear, Wd[:3], atol=1e-12)
    assert_allclose(acc.angular, Wd[3:], atol=1e-12)
    # ... and the spatial acceleration differs by ω × v (the pitfall the model converts for).
    spatial = pin.getAcceleration(m, d, jid, frame).linear
    assert np.abs(spatial - Wd[:3]).max() > 1e-3


def test_joint_accelerations_satisfy_the_acceleration_constraint(setup):
    """Classical accelerations of each leg tip and of its anchor B_i are equal."""
    preset, model = setup
    rng = np.random.default_rng(6)
    p, R, W, Wd = random_state(preset, rng, scale=3.0)
    q = model.configuration(p, R)
    v = model.velocity(p, R, W)
    a = model.joint_accelerations(p, R, W, Wd)
    m, d = model.model, model.data
    pin.forwardKinematics(m, d, q, v, a)
    jp = model.platform_joint
    for i, (_, _, pz) in enumerate(model.leg_joints):
        tip = d.oMi[pz].rotation @ pin.classicAcceleration(d.v[pz], d.a[pz], pin.SE3.Identity())
        anchor = pin.SE3(np.eye(3), preset.geometry.platform_points[i])
        b = d.oMi[jp].rotation @ pin.classicAcceleration(d.v[jp], d.a[jp], anchor)
        assert_allclose(tip, b, atol=1e-12 * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize('with_wrench', [False, True], ids=['no_wrench', 'wrench'])
def test_forward_and_inverse_dynamics_round_trip(setup, with_wrench):
    preset, model = setup
    rng = np.random.default_rng(7)
    hold = model.gravity_forces(preset.geometry.home_position, preset.geometry.home_rotation)
    scale = np.abs(hold).max()
    for _ in range(10):
        p, R, W, _ = random_state(preset, rng, scale=2.0)
        f = hold + scale * rng.normal(0, 0.5, 6)
        wrench = rng.normal(0, scale, 6) if with_wrench else None
        Wd = model.forward_dynamics(p, R, W, f, wrench)
        assert_allclose(model.inverse_dynamics(p, R, W, Wd, wrench), f, atol=1e-9 * scale)


def test_the_reduced_forward_dynamics_equals_pinocchios_constrained_dynamics(setup):
    """The 6 × 6 virtual-power system (M_W Ẇ = Gᵀ (τ − rnea(q, v, a₀))) against
    ``pin.constraintDynamics`` on the 24-DOF tree with its 18 closure rows: two algorithms."""
    preset, model = setup
    rng = np.random.default_rng(11)
    for _ in range(50):
        p, R, W, _ = random_state(preset, rng)
        f = rng.uniform(-200.0, 200.0, 6)
        wrench = rng.uniform(-20.0, 20.0, 6)
        for ext in (None, wrench):
            reduced = model._forward(p, R, W, f, ext, np.empty(6)).copy()
            constrained = model._forward_constrained(p, R, W, f, ext, np.empty(6)).copy()
            assert_allclose(
                reduced, constrained, rtol=1e-11, atol=1e-11 * np.abs(constrained).max()
            )


def test_inverse_dynamics_equals_the_kkt_solve_with_the_constraint_jacobian(setup):
    """[Sᵀ Jcᵀ] [f; λ] = τ_tree − τ_ext (environment-verified §2.2)."""
    preset, model = setup
    rng = np.random.default_rng(8)
    S = np.zeros((6, model.nv))
    S[range(6), model.actuated_velocity_indices] = 1.0
    for _ in range(5):
        p, R, W, Wd = random_state(preset, rng, scale=2.0)
        wrench = rng.normal(0, 1.0, 6)
        f = model.inverse_dynamics(p, R, W, Wd, wrench)
        q = model.configuration(p, R)
        tau = pin.rnea(model.model, model.data, q, model.velocity(p, R, W),
                       model.joint_accelerations(p, R, W, Wd))  # fmt: skip
        tau_ext = np.zeros(model.nv)
        tau_ext[:3], tau_ext[3:6] = R.T @ wrench[:3], R.T @ wrench[3:]
        Jc = model.constraint_jacobian(q)
        sol = np.linalg.solve(np.vstack([S, Jc]).T, tau - tau_ext)
        assert_allclose(f, sol[:6], atol=1e-9 * max(1.0, np.abs(f).max()))


def test_inverse_dynamics_is_affine_in_the_twist_rate_with_the_reduced_mass_matrix(setup):
    """J⁻ᵀ (f(Ẇ) − f(0)) = M_W Ẇ, M_W = Gᵀ M G from crba (independent of rnea)."""
    preset, model = setup
    rng = np.random.default_rng(9)
    p, R, W, Wd = random_state(preset, rng, scale=2.0)
    MW = model.reduced_mass_matrix(p, R)
    assert_allclose(MW, MW.T, atol=1e-14)
    assert np.linalg.eigvalsh(MW).min() > 0.0
    J_inv = model.inverse_jacobian(p, R)
    df = model.inverse_dynamics(p, R, W, Wd) - model.inverse_dynamics(p, R, W, np.zeros(6))
    assert_allclose(J_inv.T @ df, MW @ Wd, atol=1e-10 * np.abs(MW @ Wd).max())
    ke, _ = model.energy(p, R, W)
    assert_allclose(ke, 0.5 * W @ MW @ W, rtol=1e-12)


def test_power_balance_along_forward_dynamics(setup):
    """dE/dt = f·ρ̇ + 𝓕_ext·W along a trajectory of the forward dynamics (energy check)."""
    preset, model = setup
    rng = np.random.default_rng(10)
    p, R, W, _ = random_state(preset, rng, scale=2.0)
    f = model.gravity_forces(p, R) * (1.0 + rng.normal(0, 0.2, 6))
    wrench = rng.normal(0, 0.5, 6)
    Wd = model.forward_dynamics(p, R, W, f, wrench)
    h = 1e-5

    def energy_at(t):
        pt, Rt = pose_path(p, R, W, Wd, t)
        return sum(model.energy(pt, Rt, W + t * Wd))

    dE = (energy_at(h) - energy_at(-h)) / (2 * h)
    _, rho_dot = model.leg_lengths_and_rates(p, R, W)
    power = f @ rho_dot + wrench @ W
    assert_allclose(dE, power, rtol=1e-6, atol=1e-9)


def test_holding_forces_give_zero_acceleration_and_support_the_weight(setup):
    preset, model = setup
    g = preset.geometry
    f = model.gravity_forces(g.home_position, g.home_rotation)
    Wd = model.forward_dynamics(g.home_position, g.home_rotation, np.zeros(6), f)
    assert_allclose(Wd, 0.0, atol=1e-12)
    # Massless legs: J⁻ᵀ f is exactly minus the platform's weight wrench about C.
    massless = LegInertia(
        RigidBodyInertia(0.0, np.zeros(3), np.diag([1e-3, 1e-3, 0.0])),
        RigidBodyInertia(1e-9, np.zeros(3), np.zeros((3, 3))),
    )
    light = ClosedChainModel(preset, legs=massless)
    f = light.gravity_forces(g.home_position, g.home_rotation)
    m = preset.platform.mass + preset.payload.mass
    com = preset.platform.mass * preset.platform.com + preset.payload.mass * preset.payload.com
    com = g.home_rotation @ com / m
    weight = m * preset.gravity
    wrench = inverse_jacobian(g, g.home_position, g.home_rotation).T @ f
    assert_allclose(wrench[:3], -weight, rtol=1e-7, atol=1e-9)
    assert_allclose(wrench[3:], -np.cross(com, weight), rtol=1e-7, atol=1e-9)


def test_payload_override_adds_its_weight(setup):
    preset, model = setup
    g = preset.geometry
    payload = RigidBodyInertia(2.0, np.array([0.01, 0.0, 0.05]), np.diag([1e-3, 1e-3, 1e-3]))
    heavy = ClosedChainModel(preset, payload=payload)
    J_inv = inverse_jacobian(g, g.home_position, g.home_rotation)
    base = model.gravity_forces(g.home_position, g.home_rotation)
    df = heavy.gravity_forces(g.home_position, g.home_rotation) - base
    weight_change = 2.0 * preset.gravity - preset.payload.mass * preset.gravity
    assert_allclose((J_inv.T @ df)[:3], -weight_change, rtol=1e-9, atol=1e-12)


def test_gravity_override():
    preset = load_preset('inria_left_hand')
    g = preset.geometry
    model = ClosedChainModel(preset, gravity=[0.0, 0.0, 0.0])
    assert_allclose(model.gravity_forces(g.home_position, g.home_rotation), 0.0, atol=1e-14)
    _, pe = model.energy(g.home_position, g.home_rotation, np.zeros(6))
    assert pe == 0.0


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        ((np.array([0.0, 0.0, np.nan]), np.eye(3)), 'non-finite'),
        ((np.zeros(2), np.eye(3)), r'position p must have shape \(3,\)'),
        ((np.zeros(3), np.eye(3) * 1.01), 'not a rotation'),
        ((np.zeros(3), np.diag([1.0, 1.0, -1.0])), 'reflection'),
        ((np.zeros(3), np.eye(4)), r'rotation R must have shape \(3, 3\)'),
    ],
    ids=['nan_position', 'short_position', 'scaled_rotation', 'reflection', 'rotation_4x4'],
)
def test_bad_poses_raise(args, match):
    preset = load_preset('inria_left_hand')
    model = ClosedChainModel(preset)
    p = preset.geometry.home_position + args[0] if args[0].shape == (3,) else args[0]
    with pytest.raises(ModelInputError, match=match):
        model.configuration(p, args[1])


def test_bad_dynamics_inputs_raise():
    preset = load_preset('inria_left_hand')
    model = ClosedChainModel(preset)
    p, R = preset.geometry.home_position, np.eye(3)
    z = np.zeros(6)
    with pytest.raises(ModelInputError, match='leg_forces has a non-finite'):
        model.forward_dynamics(p, R, z, np.r_[1.0, 1.0, np.inf, 1.0, 1.0, 1.0])
    with pytest.raises(ModelInputError, match=r'leg_forces must have shape \(6,\)'):
        model.forward_dynamics(p, R, z, np.ones(5))
    with pytest.raises(ModelInputError, match='twist W has a non-finite'):
        model.forward_dynamics(p, R, np.r_[np.nan, z[1:]], np.ones(6))
    with pytest.raises(ModelInputError, match='twist rate W_dot has a non-finite'):
        model.inverse_dynamics(p, R, z, np.r_[z[1:], np.nan])
    with pytest.raises(ModelInputError, match='external_wrench has a non-finite'):
        model.inverse_dynamics(p, R, z, z, np.r_[z[1:], np.nan])
    with pytest.raises(ModelInputError, match='external_wrench must have shape'):
        model.forward_dynamics(p, R, z, np.ones(6), np.zeros(3))
    with pytest.raises(ValueError, match='legs: give one LegInertia or 6'):
        ClosedChainModel(preset, legs=[preset.leg] * 5)


def test_gimbal_lock_is_reported():
    preset = load_preset('inria_left_hand')
    model = ClosedChainModel(preset)
    g = preset.geometry
    # Put leg 1 along the x axis of its U-joint base frame (90° from its home direction).
    x0 = model.leg_base_rotations[0][:, 0]
    p = g.base_points[0] + 0.5 * x0 - g.platform_points[0]
    with pytest.raises(SingularConfigurationError, match='gimbal lock'):
        model.configuration(p, np.eye(3))
