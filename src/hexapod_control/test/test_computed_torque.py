"""The computed-torque core: its compiled servo equals the numpy formulas, the model inversion
closes the loop exactly, and saturation, hold and bad model output behave."""

import math

import numpy as np
import pytest

from hexapod_control.computed_torque import ComputedTorqueController, Gains, HoldGains
from hexapod_control.servo_compiled import servo
from hexapod_kinematics.dynamics import build_model
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.rotations import exp_so3, log_so3

PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
RNG = np.random.default_rng(3)


@pytest.fixture(scope='module')
def model():
    return build_model('pinocchio', PRESET)


def _controller(model, bandwidth=20.0, ratio=0.1):
    return ComputedTorqueController(
        model, G, Gains.critically_damped(bandwidth, ratio), HoldGains(10.0), 300.0, 1e-3
    )


@pytest.mark.parametrize('angle', [1e-9, 1e-3, 0.5, 2.0, np.pi - 1e-4])
def test_compiled_servo_equals_the_numpy_reference(angle):
    kp, kd, ki = RNG.uniform(1, 100, (3, 6))
    for _ in range(20):
        p, p_d = RNG.standard_normal(3), RNG.standard_normal(3)
        R = exp_so3(RNG.standard_normal(3))
        axis = RNG.standard_normal(3)
        R_d = exp_so3(axis / np.linalg.norm(axis) * angle) @ R
        W, W_d, Wd_d = RNG.standard_normal((3, 6))
        integral = RNG.uniform(-1e-4, 1e-4, 6)
        e_ref = np.concatenate([p_d - p, log_so3(R_d @ R.T)])
        i_ref = np.clip(integral + e_ref * 1e-3, -1e-3, 1e-3)
        a_ref = Wd_d + kd * (W_d - W) + kp * e_ref + ki * i_ref
        accel, e = np.zeros(6), np.zeros(6)
        servo(p, R, W, p_d, R_d, W_d, Wd_d, kp, kd, ki, np.full(6, 1e-3), integral, 1e-3, accel, e)
        np.testing.assert_allclose(e, e_ref, atol=1e-9 * max(1.0, angle))
        np.testing.assert_allclose(integral, i_ref, atol=1e-12)
        np.testing.assert_allclose(accel, a_ref, rtol=1e-9, atol=1e-7)


def test_on_the_reference_the_law_is_pure_feedforward(model):
    c = _controller(model)
    p = G.home_position + np.array([0.004, -0.003, 0.008])
    R = exp_so3([0.05, -0.04, 0.1])
    W = np.array([0.01, -0.02, 0.005, 0.1, 0.05, -0.2])
    accel = np.array([0.3, -0.1, 0.2, 1.0, -2.0, 0.5])
    tau = c.computed_torque(p, R, W, p, R, W, accel)
    np.testing.assert_allclose(tau, model.inverse_dynamics(p, R, W, accel), rtol=1e-12)
    # and the plant's model under those forces gives back the reference acceleration
    np.testing.assert_allclose(model.forward_dynamics(p, R, W, tau), accel, atol=1e-8)


def test_saturation_and_non_finite_model_output(model):
    c = _controller(model)
    far = G.home_position + np.array([0.0, 0.0, 0.02])
    tau = c.computed_torque(
        G.home_position,
        G.home_rotation,
        np.zeros(6),
        far,
        G.home_rotation,
        np.zeros(6),
        np.full(6, 1e4),
    )
    assert c.saturated and np.all(np.abs(tau) <= 300.0 + 1e-12)
    out = c._saturate(np.array([np.nan, 1, 2, 3, 4, 5.0]))
    np.testing.assert_array_equal(out, c.hold_forces)
    assert c.saturated


def test_hold_is_a_stable_leg_pd_around_gravity(model):
    """A leg-space hold at 10 Hz: the discrete loop with one tick of delay converges."""
    c = _controller(model)
    from hexapod_sim.plant import PlantConfig, PlantSimulator

    sim = PlantSimulator(PRESET, PlantConfig())
    sim.reset(G.home_position + np.array([0.0, 0.0, 0.003]), G.home_rotation)
    lengths, rates, _ = sim.measure()
    c.engage_hold(lengths - 0.002, G.home_position, G.home_rotation)  # hold 2 mm shorter
    target = lengths - 0.002
    previous = c.hold(lengths, rates)
    for _ in range(1500):
        sim.step(previous)  # one tick of delay, like the loop
        lengths, rates, _ = sim.measure()
        previous = c.hold(lengths, rates)
    assert np.abs(lengths - target).max() < 2e-5
    assert np.abs(rates).max() < 1e-4


@pytest.mark.parametrize(('rate', 'every'), [(200.0, 3), (1000.0, 8)])
def test_a_loop_answering_late_gets_softer_instead_of_unstable(model, rate, every):
    """The real plant at ``rate``, the law answering every ``every`` ticks from the true state,
    each force applied from the last tick before the next answer (the realtime plant's pacing):
    at the configured 20 Hz the loop oscillates into the end stops; scheduled on the interval it
    settles a 1 mm error, never going farther."""
    from hexapod_sim.plant import PlantConfig, PlantSimulator

    T = 1.0 / rate

    def run(schedule: bool):
        c = ComputedTorqueController(
            model, G, Gains.critically_damped(20.0, 0.1), HoldGains(10.0), 300.0, T
        )
        sim = PlantSimulator(PRESET, PlantConfig(dt=T))
        sim.reset(G.home_position + np.array([0.0, 0.001, 0.0]), G.home_rotation)
        still = (G.home_position, G.home_rotation, np.zeros(6), np.zeros(6))
        tau, worst = c.gravity_home.copy(), 0.0
        for _ in range(int(2.0 * rate) // every):
            if schedule:
                c.schedule(every * T)
            command = c.computed_torque(sim.position, sim.rotation, sim.twist, *still)
            for i in range(every):
                if i == every - 1:
                    tau = command
                sim.step(tau)
                if sim.end_stop_legs.any():
                    return math.inf, math.inf, c
            worst = max(worst, np.linalg.norm(sim.position - G.home_position))
        return np.linalg.norm(sim.position - G.home_position), worst, c

    final, worst, law = run(schedule=False)
    assert final > 5e-3 and law.bandwidth_scale == 1.0  # unstable: it diverged or hit its stops
    final, worst, law = run(schedule=True)
    assert final < 5e-5 and worst < 1.05e-3, (final, worst)
    assert 0.1 < law.bandwidth_scale < 1.0 and law.hold_scale < 1.0


def test_at_the_tick_the_scheduled_gains_are_the_configured_ones(model):
    c = _controller(model)
    kp, kd = c._kp, c._kd
    c.schedule(1e-3)  # the tick
    c.schedule(2.5e-3)  # 1 kHz: r / ω = 2.8 ms covers a delay of 1.5 · 2.5 - 1 ms
    assert c._kp is kp and c._kd is kd and c.bandwidth_scale == 1.0
    c.schedule(10e-3)
    assert c.bandwidth_scale == pytest.approx(0.35 / (2.0 * np.pi * 20.0) / 14e-3)
    np.testing.assert_allclose(c._kp, kp * c.bandwidth_scale**2)
    c.schedule(1e-3)
    assert c._kp is kp and c._kd is kd
