"""PlantSimulator physics: loop closure, energy, statics, actuators, brake, sensors, bad input."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import RigidBodyInertia, load_preset
from hexapod_kinematics.rotations import exp_so3
from hexapod_sim import plant_kernels as kern
from hexapod_sim.plant import PlantConfig, PlantConfigError, PlantInputError, PlantSimulator
from hexapod_sim.sensors import LegSensors, SensorConfig, SensorConfigError

INTEGRATORS = ('semi_implicit_euler', 'rk4')
W_MOVING = np.array([0.02, -0.015, 0.01, 0.4, -0.3, 0.5])  # m/s, rad/s


@pytest.fixture(scope='module')
def left_hand():
    return load_preset('inria_left_hand')


def holding_forces(sim):
    return sim.model.gravity_forces(sim.position, sim.rotation)


def test_loop_closure_over_60_s_of_motion(left_hand):
    """Leg-space PD around the holding forces tracking 2 mm / 1.3 Hz sinusoids for 60 s: the
    tree configuration stays closed to rounding (the legs are a projection of the pose)."""
    sim = PlantSimulator(left_hand, PlantConfig())
    f_hold = holding_forces(sim)
    rho0, _ = sim.leg_lengths_and_rates()
    phase = np.arange(6) * np.pi / 3
    kp, kd = 2e3, 60.0
    worst, excursion = 0.0, 0.0
    for k in range(60_000):
        t = k * sim.dt
        ref = rho0 + 0.002 * np.sin(2 * np.pi * 1.3 * t + phase)
        rho, rhod = sim.measure()[:2]
        sim.step(f_hold + kp * (ref - rho) - kd * rhod)
        if k % 500 == 0:
            worst = max(worst, sim.closure_error())
            excursion = max(
                excursion, np.abs(sim.position - left_hand.geometry.home_position).max()
            )
    assert sim.time == pytest.approx(60.0)
    assert worst <= 1e-6
    assert worst < 1e-12  # in fact rounding: exact projection, no drift
    assert excursion > 5e-4  # it did move
    R = sim.rotation
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12  # exp-map updates keep R orthonormal


@pytest.mark.parametrize('integrator', INTEGRATORS)
def test_energy_is_conserved_without_friction_actuation_and_gravity(left_hand, integrator):
    # free flight through the whole workspace: the end stops would (rightly) brake it
    cfg = PlantConfig(integrator=integrator, gravity=(0.0, 0.0, 0.0), end_stops=False)
    sim = PlantSimulator(left_hand, cfg)
    sim.reset(W=W_MOVING)
    e0 = sum(sim.energy())
    assert e0 > 0.0
    worst = 0.0
    for _ in range(2000):
        sim.step(np.zeros(6))
        worst = max(worst, abs(sum(sim.energy()) - e0) / e0)
    assert worst < 1e-3
    assert np.linalg.norm(sim.position - left_hand.geometry.home_position) > 0.01  # it moved
    if integrator == 'rk4':
        assert worst < 1e-8


@pytest.mark.parametrize('preset_name', ['inria_left_hand', 'pi_h811'])
@pytest.mark.parametrize('integrator', INTEGRATORS)
def test_holding_forces_keep_the_platform_still(preset_name, integrator):
    preset = load_preset(preset_name)
    sim = PlantSimulator(preset, PlantConfig(integrator=integrator))
    g = preset.geometry
    p0 = g.home_position + np.array([0.2, -0.1, 0.1]) * g.stroke.min()
    R0 = exp_so3(np.array([0.03, -0.02, 0.05]))
    sim.reset(p0, R0)
    f = holding_forces(sim)
    for _ in range(1000):
        sim.step(f)
    assert np.linalg.norm(sim.position - p0) < 1e-6
    assert np.abs(sim.rotation - R0).max() < 1e-6
    assert_allclose(sim.applied_forces, f)


def test_force_step_moves_the_platform_the_right_way(left_hand):
    sim = PlantSimulator(left_hand, PlantConfig())
    f = holding_forces(sim)
    for _ in range(200):
        sim.step(f + 0.5)  # every leg pushes 0.5 N more: the platform rises
    rho, rhod, applied = sim.measure()
    g = left_hand.geometry
    assert sim.position[2] > left_hand.geometry.home_position[2] + 1e-4
    assert np.all(rhod > 0.0)
    assert_allclose(applied, f + 0.5)
    # Pulling one leg shortens it.
    sim.reset()
    f_pull = holding_forces(sim)
    f_pull[2] -= 1.0
    rho_start, _ = sim.leg_lengths_and_rates()
    for _ in range(100):
        sim.step(f_pull)
    rho_end, _ = sim.leg_lengths_and_rates()
    assert rho_end[2] < rho_start[2] - 1e-5
    assert np.all((g.leg_length_min < rho) & (rho < g.leg_length_max))


def test_reduced_state_plant_agrees_with_full_coordinate_integration(left_hand):
    """Independent check of the projection: RK4 on Pinocchio's full (q, v) with
    constraintDynamics and pin.integrate (no projection, loops held by the dynamics only)
    against the plant's RKMK4 on (p, R, W) over 0.3 s of motion, same dt."""
    dt = 1e-3
    sim = PlantSimulator(left_hand, PlantConfig(integrator='rk4'))
    W0 = np.array([0.01, -0.02, 0.015, 0.2, -0.1, 0.3])
    sim.reset(W=W0)
    model = sim.model
    f = holding_forces(sim) * np.array([1.1, 0.9, 1.05, 0.95, 1.0, 1.2])
    q = model.configuration(sim.position, sim.rotation)
    v = model.velocity(sim.position, sim.rotation, W0)
    tau = np.zeros(model.nv)
    tau[model.actuated_velocity_indices] = f
    m, d = model.model, model.data

    def acc(q, v):
        return pin.constraintDynamics(
            m, d, q, v, tau, model.constraint_models, model.constraint_datas,
            model.proximal_settings,
        ).copy()  # fmt: skip

    for _ in range(300):
        k1v, k1a = v, acc(q, v)
        q2, v2 = pin.integrate(m, q, 0.5 * dt * k1v), v + 0.5 * dt * k1a
        k2v, k2a = v2, acc(q2, v2)
        q3, v3 = pin.integrate(m, q, 0.5 * dt * k2v), v + 0.5 * dt * k2a
        k3v, k3a = v3, acc(q3, v3)
        q4, v4 = pin.integrate(m, q, dt * k3v), v + dt * k3a
        k4v, k4a = v4, acc(q4, v4)
        q = pin.integrate(m, q, dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))
        v = v + dt / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
        sim.step(f)
    moved = np.linalg.norm(sim.position - left_hand.geometry.home_position)
    assert moved > 1e-3
    assert_allclose(q[:3], sim.position, atol=1e-8)
    assert_allclose(pin.Quaternion(q[3:7]).toRotationMatrix(), sim.rotation, atol=1e-8)
    R = sim.rotation
    assert_allclose(np.r_[R @ v[:3], R @ v[3:6]], sim.twist, atol=1e-7)
    assert model.closure_error(q) < 1e-7  # the full-coordinate run drifts a little


def test_saturation_clips_the_command(left_hand):
    cfg = PlantConfig(force_max=5.0)
    sim = PlantSimulator(left_hand, cfg)
    ref = PlantSimulator(left_hand, cfg)
    cmd = np.array([1e6, -1e6, 3.0, -3.0, 10.0, 2.0])
    sim.step(cmd)
    ref.step(np.clip(cmd, -5.0, 5.0))
    assert_allclose(sim.applied_forces, [5.0, -5.0, 3.0, -3.0, 5.0, 2.0])
    assert_allclose(sim.twist, ref.twist, atol=1e-15)
    per_leg = PlantSimulator(left_hand, PlantConfig(force_max=[1, 2, 3, 4, 5, 6]))
    per_leg.step(np.full(6, 100.0))
    assert_allclose(per_leg.applied_forces, [1, 2, 3, 4, 5, 6])


def test_config_from_preset_reads_the_actuator_section(left_hand):
    cfg = PlantConfig.from_preset(left_hand, integrator='rk4')
    assert cfg.force_max == (300.0,) * 6
    assert cfg.integrator == 'rk4'
    assert not cfg.has_friction


@pytest.mark.parametrize('integrator', INTEGRATORS)
@pytest.mark.parametrize(
    ('viscous', 'coulomb', 'v_c'),
    [(5.0, 0.0, 1e-3), (0.0, 2.0, 1e-3), (0.0, 50.0, 1e-6), (20.0, 5.0, 1e-4)],
    ids=['viscous', 'coulomb', 'stiff_coulomb', 'both'],
)
def test_friction_dissipates_energy_and_is_stable(left_hand, integrator, viscous, coulomb, v_c):
    """No gravity, no actuation, a moving start: energy decreases monotonically to ~0. The stiff
    case (F_c/v_c = 5e7 N·s/m) would explode with explicit friction at dt = 1 ms."""
    cfg = PlantConfig(
        integrator=integrator, gravity=(0.0, 0.0, 0.0), viscous_friction=viscous,
        coulomb_friction=coulomb, coulomb_velocity=v_c,
    )  # fmt: skip
    sim = PlantSimulator(left_hand, cfg)
    sim.reset(W=W_MOVING)
    energies = [sum(sim.energy())]
    for _ in range(1000):
        sim.step(np.zeros(6))
        energies.append(sum(sim.energy()))
    e = np.array(energies)
    # Monotone up to the frictionless integrator's own energy ripple (~1e-7 relative).
    assert np.all(np.diff(e) <= 1e-6 * e[0])
    assert e[-1] < 0.8 * e[0]  # yaw barely changes leg lengths: weakly damped, slow decay
    assert np.all(np.isfinite(sim.twist))
    # Friction opposes motion: backward Euler evaluates it at the new twist, with the J⁻¹ of
    # the pose the step started from (semi-implicit Euler).
    if integrator == 'semi_implicit_euler':
        sim.reset(W=W_MOVING)
        J_inv = sim.model.inverse_jacobian(sim.position, sim.rotation)
        sim.step(np.zeros(6))
        assert np.all(sim.applied_forces * (J_inv @ sim.twist) <= 0.0)
        assert np.any(sim.applied_forces != 0.0)


@pytest.mark.parametrize('coulomb_velocity', [1e-2, 1e-4, 1e-7])
def test_friction_step_solves_backward_euler(left_hand, coulomb_velocity):
    """The kernel's W⁺ satisfies M_W (W⁺ − W) = dt J⁻ᵀ f_fr(J⁻¹ W⁺) and loses energy."""
    model = PlantSimulator(left_hand, PlantConfig()).model
    rng = np.random.default_rng(11)
    dt = 1e-3
    visc, coul = rng.uniform(0, 20, 6), rng.uniform(0, 30, 6)
    for _ in range(5):
        p = left_hand.geometry.home_position + rng.uniform(-0.01, 0.01, 3)
        R = exp_so3(rng.uniform(-0.1, 0.1, 3))
        MW, J_inv = model.reduced_mass_matrix(p, R), model.inverse_jacobian(p, R)
        W = rng.normal(0, 0.05, 6)
        W_new, f = np.zeros(6), np.zeros(6)
        status = kern.friction_correction(dt, MW, J_inv, W, visc, coul, coulomb_velocity, W_new, f)
        assert status == kern.OK
        u = J_inv @ W_new
        assert_allclose(f, -visc * u - coul * np.tanh(u / coulomb_velocity), atol=1e-12)
        assert_allclose(MW @ (W_new - W), dt * J_inv.T @ f, atol=1e-10 * np.abs(f).max() * dt)
        assert np.all(f * u <= 0.0)
        assert W_new @ MW @ W_new <= W @ MW @ W


def test_brake_holds_and_removes_velocity(left_hand):
    sim = PlantSimulator(left_hand, PlantConfig())
    sim.reset(W=W_MOVING * 0.1)
    for _ in range(50):
        sim.step(np.zeros(6))
    p_brake, R_brake = sim.position, sim.rotation
    sim.set_brake(True)
    assert sim.brake_engaged
    assert_allclose(sim.twist, 0.0)
    assert sim.energy()[0] == 0.0
    hold = sim.model.gravity_forces(p_brake, R_brake)
    for _ in range(1000):
        sim.step(np.array([100.0, -100.0, 50.0, 0.0, 0.0, 0.0]))
    assert_allclose(sim.position, p_brake, atol=0.0)
    assert_allclose(sim.rotation, R_brake, atol=0.0)
    _, rates, applied = sim.measure()
    assert_allclose(rates, 0.0, atol=1e-15)
    assert_allclose(applied, hold, rtol=1e-12)
    assert sim.time == pytest.approx(1.05)
    sim.set_brake(False)
    for _ in range(100):
        sim.step(np.zeros(6))  # released and unpowered: it falls
    assert sim.position[2] < p_brake[2] - 1e-3


def _push_up(sim, force=200.0, steps=3000):
    """Holding forces plus ``force`` N on every leg: the platform accelerates up. Returns the
    leg rates measured before the last step."""
    f = holding_forces(sim) + force
    rates = np.zeros(6)
    for _ in range(steps):
        rates = sim.measure()[1]
        sim.step(f)
        if sim.brake_engaged:
            break
    return rates


def test_end_stop_brakes_at_the_stroke_end(left_hand):
    g = left_hand.geometry
    sim = PlantSimulator(left_hand, PlantConfig())
    rates = _push_up(sim)
    assert sim.brake_engaged, 'the push should have reached the upper end stop'
    tripped = sim.end_stop_legs
    assert tripped.any()
    rho, _, _ = sim.measure()
    over = rho - np.asarray(g.leg_length_max)
    assert (over[tripped] > 0.0).all()
    assert (over[~tripped] <= 0.0).all()
    # braked at once: at most one step's travel past the stop (with the step's acceleration)
    assert (over[tripped] <= 1.1 * np.abs(rates[tripped]) * sim.dt).all()
    p_stop, t_stop = sim.position, sim.time
    for _ in range(100):
        sim.step(holding_forces(sim) + 200.0)  # still pushing: it stays
    assert_allclose(sim.position, p_stop, atol=0.0)
    assert sim.time == pytest.approx(t_stop + 0.1)
    # released: pushing further out trips again at once; pulling back in is allowed
    sim.set_brake(False)
    sim.step(holding_forces(sim) + 200.0)
    assert sim.brake_engaged and sim.end_stop_legs.any()  # after one step from rest
    p_stop = sim.position
    sim.set_brake(False)
    for _ in range(10):  # (the stroke is 7 cm: 30 ms of this reaches the lower stop)
        sim.step(holding_forces(sim) - 50.0)
    assert not sim.brake_engaged
    assert sim.position[2] < p_stop[2]
    sim.reset()
    assert not sim.brake_engaged and not sim.end_stop_legs.any()


def test_without_end_stops_the_legs_go_past_the_stroke(left_hand):
    g = left_hand.geometry
    sim = PlantSimulator(left_hand, PlantConfig(end_stops=False))
    _push_up(sim, steps=400)
    assert not sim.brake_engaged
    rho, _, _ = sim.measure()
    assert (rho > np.asarray(g.leg_length_max)).any()
    assert not sim.end_stop_legs.any()


def test_hold_step_advances_time_braked(left_hand):
    sim = PlantSimulator(left_hand, PlantConfig())
    sim.reset(W=W_MOVING * 0.1)
    p0 = sim.position
    sim.hold_step()
    assert sim.brake_engaged
    assert sim.time == pytest.approx(sim.dt)
    assert_allclose(sim.position, p0, atol=0.0)
    assert_allclose(sim.twist, 0.0)


def test_sensor_quantisation_and_noise_are_configurable_and_reproducible(left_hand):
    res = 1e-5
    sensors = SensorConfig(length_resolution=res, rate_noise_std=1e-4, force_noise_std=0.1, seed=7)
    a = PlantSimulator(left_hand, PlantConfig(sensors=sensors))
    b = PlantSimulator(left_hand, PlantConfig(sensors=sensors))
    c = PlantSimulator(left_hand, PlantConfig(sensors=dataclasses.replace(sensors, seed=8)))
    ideal = PlantSimulator(left_hand, PlantConfig())
    f = holding_forces(a) + 0.2
    runs = {name: [] for name in 'abc'}
    for _ in range(200):
        for name, sim in zip('abc', (a, b, c), strict=True):
            sim.step(f)
            runs[name].append(np.concatenate(sim.measure()))
        ideal.step(f)
    ra, rb, rc = (np.array(runs[k]) for k in 'abc')
    assert np.array_equal(ra, rb)  # same seed: identical
    assert not np.array_equal(ra, rc)  # other seed: different noise
    lengths = ra[:, :6]
    assert_allclose(lengths / res, np.round(lengths / res), atol=1e-6)  # quantised
    rho_true, rhod_true = ideal.leg_lengths_and_rates()
    assert np.abs(lengths[-1] - rho_true).max() <= 0.5 * res + 1e-12
    # Noise statistics over the run (rate and force channels).
    noise = ra[-1, 6:12] - rhod_true
    assert np.abs(noise).max() < 6e-4
    force_noise = ra[:, 12:] - (f)
    assert 0.07 < force_noise.std() < 0.13
    # Reset restarts the noise sequence.
    a.reset()
    b.reset()
    assert np.array_equal(np.concatenate(a.measure()), np.concatenate(b.measure()))


def test_ideal_sensors_return_the_truth(left_hand):
    sim = PlantSimulator(left_hand, PlantConfig())
    f = holding_forces(sim) + 0.3
    for _ in range(20):
        sim.step(f)
    rho, rhod, applied = sim.measure()
    rho_true, rhod_true = sim.leg_lengths_and_rates()
    assert np.array_equal(rho, rho_true) and np.array_equal(rhod, rhod_true)
    assert np.array_equal(applied, f)


def test_sensor_config_from_preset(left_hand):
    cfg = SensorConfig.from_preset(left_hand, seed=3)
    assert cfg.length_resolution == 1e-5 and cfg.force_noise_std == 0.15 and cfg.seed == 3
    assert not cfg.ideal and SensorConfig().ideal
    out = LegSensors(cfg).measure(np.full(6, 0.5371234), np.zeros(6), np.zeros(6))
    assert_allclose(out[0], 0.53712, atol=1e-12)


@pytest.mark.parametrize(
    ('command', 'match'),
    [
        (np.r_[np.ones(5), np.nan], 'leg_force_command has a non-finite'),
        (np.r_[np.ones(5), np.inf], 'leg_force_command has a non-finite'),
        (np.ones(5), r'leg_force_command must have shape \(6,\)'),
        (np.ones((2, 6)), r'leg_force_command must have shape \(6,\)'),
        (['a'] * 6, 'not an array of numbers'),
    ],
    ids=['nan', 'inf', 'five', 'matrix', 'strings'],
)
def test_bad_commands_raise_and_leave_the_state_unchanged(left_hand, command, match):
    sim = PlantSimulator(left_hand, PlantConfig())
    sim.reset(W=W_MOVING * 0.1)
    sim.step(np.ones(6))
    before = (sim.position, sim.twist, sim.steps)
    with pytest.raises(PlantInputError, match=match):
        sim.step(command)
    assert_allclose(sim.position, before[0], atol=0)
    assert_allclose(sim.twist, before[1], atol=0)
    assert sim.steps == before[2]
    assert issubclass(PlantInputError, ValueError)


def test_bad_wrench_state_and_config_raise(left_hand):
    sim = PlantSimulator(left_hand, PlantConfig())
    with pytest.raises(PlantInputError, match='external_wrench has a non-finite'):
        sim.step(np.ones(6), np.r_[np.zeros(5), np.nan])
    with pytest.raises(PlantInputError, match='external_wrench must have shape'):
        sim.step(np.ones(6), np.zeros(3))
    with pytest.raises(PlantInputError, match='not a rotation'):
        sim.reset(R=2 * np.eye(3))
    with pytest.raises(PlantInputError, match='twist W has a non-finite'):
        sim.reset(W=np.full(6, np.nan))
    with pytest.raises(PlantInputError, match=r'position p must have shape'):
        sim.reset(p=np.zeros(4))
    for kwargs, match in (
        ({'dt': 0.0}, 'dt'),
        ({'dt': float('nan')}, 'dt'),
        ({'integrator': 'euler'}, 'integrator'),
        ({'force_max': -1.0}, 'force_max'),
        ({'viscous_friction': [1, 2]}, 'viscous_friction'),
        ({'coulomb_friction': -0.1}, 'coulomb_friction'),
        ({'coulomb_velocity': 0.0}, 'coulomb_velocity'),
        ({'gravity': [0, 0]}, 'gravity'),
    ):
        with pytest.raises(PlantConfigError, match=match):
            PlantConfig(**kwargs)
    with pytest.raises(SensorConfigError, match=r'sensors\.length_noise_std'):
        SensorConfig(length_noise_std=-1.0)


def test_payload_in_config_changes_the_holding_forces(left_hand):
    payload = RigidBodyInertia(1.0, np.zeros(3), 1e-3 * np.eye(3))
    heavy = PlantSimulator(left_hand, PlantConfig(payload=payload))
    light = PlantSimulator(left_hand, PlantConfig())
    f_heavy, f_light = holding_forces(heavy), holding_forces(light)
    assert np.all(f_heavy > f_light)
    for _ in range(100):
        heavy.step(f_light)  # too weak for the payload: it sinks
    assert heavy.position[2] < left_hand.geometry.home_position[2] - 1e-4


def _marker_array(g, radius, cylinder, t_ns, p, R):
    """The machine's MarkerArray built field by field with rclpy (the oracle of the fast path)."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    Bw = p + g.platform_points @ R.T
    legs = Bw - g.base_points
    split = g.base_points + cylinder * legs / np.linalg.norm(legs, axis=1)[:, None]
    closed = [*range(6), 0]
    outlines = (g.base_points[closed], Bw[closed])
    cylinders = np.stack([g.base_points, split], axis=1).reshape(12, 3)
    rods = np.stack([split, Bw], axis=1).reshape(12, 3)
    specs = [
        ('base', Marker.LINE_STRIP, (0.5, 0.5, 0.5, 1.0), 0.004, outlines[0]),
        ('platform', Marker.LINE_STRIP, (0.1, 0.4, 0.9, 1.0), 0.004, outlines[1]),
        ('cylinders', Marker.LINE_LIST, (0.8, 0.5, 0.1, 1.0), 2 * radius, cylinders),
        ('rods', Marker.LINE_LIST, (0.8, 0.8, 0.8, 1.0), radius, rods),
    ]
    msg = MarkerArray()
    for i, (ns, kind, rgba, width, points) in enumerate(specs):
        m = Marker(ns=ns, id=i, type=kind, action=Marker.ADD)
        m.header.frame_id = 'hexapod_base'
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        m.pose.orientation.w = 1.0
        m.scale.x = width
        m.color.r, m.color.g, m.color.b, m.color.a = rgba
        m.points = [Point(x=x, y=y, z=z) for x, y, z in points.tolist()]
        msg.markers.append(m)
    return msg


def test_marker_bytes_are_rclpys_bytes_of_the_machine():
    """The plant's MarkerArray fast path writes, for any pose, exactly the bytes rclpy
    serialises for the machine's markers, except the alignment padding (rclpy leaves it
    uninitialised, the fast path writes zeros)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from hexapod_sim.ros.markers import MarkerBuilder

    g = load_preset('inria_left_hand').geometry
    builder = MarkerBuilder(g.base_points, g.platform_points, 0.01, 0.25)
    enc = builder.encoder
    spans = sorted(enc.constant + enc.variable)
    padding = np.ones(len(enc.buf), bool)
    for a, b in spans:
        padding[a:b] = False
    assert 0 < padding.sum() < 200  # after strings and before float64s and bools
    rng = np.random.default_rng(11)
    for k in range(8):
        p = g.home_position + rng.normal(0.0, 0.02, 3)
        R = exp_so3(rng.normal(0.0, 0.2, 3))
        t_ns = int(rng.integers(0, 2**40)) if k else 0
        ours = builder.encode(t_ns, p, R)
        want = serialize_message(_marker_array(g, 0.01, 0.25, t_ns, p, R))
        assert len(ours) == len(want)
        for a, b in spans:
            assert ours[a:b] == want[a:b], (k, a, b)
        assert not np.frombuffer(ours, np.uint8)[padding].any()
        assert deserialize_message(ours, MarkerArray) == deserialize_message(want, MarkerArray)
