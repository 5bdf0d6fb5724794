"""Computed-torque control of the 6-UPS in task space, its PD baseline, and hold.

Task space, because the reference, the error users care about, and the model's natural
coordinates are the platform pose. With the estimate (p, R, W) from the direct kinematics and the
reference (p_d, R_d, W_d, Ẇ_d):

    e   = [p_d − p ;  log(R_d Rᵀ)]                pose error, base frame (m, rad)
    ė   = W_d − W                                 twist error [V_C, Ω] (m/s, rad/s)
    Ẇ*  = Ẇ_d + K_d ė + K_p e + K_i ∫e dt         commanded platform acceleration
    τ   = ID(p, R, W, Ẇ*)                         leg forces from the closed-chain model

ID is the closed-chain inverse dynamics of the controller's own model (Pinocchio, or the book's
analytic model), so the error obeys ë + K_d ė + K_p e (+ K_i ∫e) = model error: the gains are
accelerations per unit error (1/s², 1/s, 1/s³), independent of the robot's inertia.

``pd`` is the baseline a user would otherwise run: the same gains through a constant inertia M₀
(the model's task-space inertia at the home pose) plus gravity compensation at the estimate,
τ = (J⁻ᵀ)⁻¹ M₀ (K_p e + K_d ė + K_i ∫e) + G(p, R): no feed-forward, no configuration-dependent
inertia, no Coriolis terms. ``hold`` keeps the legs at the lengths they had when it engaged, by a
leg-space PD around the gravity forces, so it needs no direct kinematics:
τ = G + M_ρ (ω² (ρ_hold − ρ) − 2ω ρ̇), with M_ρ = Jᵀ M₀ J the leg-space inertia at home (J =
(J⁻¹)⁻¹), so the hold has the same, well-damped, dynamics on every leg whatever the robot's size;
ω = 2π·hold bandwidth stays well inside the tick rate, so a tick of delay keeps it stable.
Every command is saturated at the actuator force limit.

Bandwidth against the answer interval (``schedule``): both loops are sampled, and what keeps a
sampled PD stable is ω·τ, the bandwidth times the delay from a measurement to its force (half the
hold included). At the tick that is T/2 (the plant integrates [t_k, t_k+1] with the answer to
t_k). When the loop cannot answer every tick (a busy host: realtime answers only the newest
estimate, and the plant paces its measurements to the answers), answers come Δ apart, each one
Δ − T late and held for Δ: τ = 1.5·Δ − T, and a bandwidth chosen for the tick becomes unstable.
Seen on a 2-core VM at load 10: 200 Hz answered every 2-3 ticks, 20 Hz computed torque oscillated
at its crossover (~40 Hz), reached the force limit within 40 ms and the platform fell into its
lower stops. So past the design delay ω falls as 1/τ: ω_eff = ω · min(1, max(T/2, r/ω) / τ), r =
``interval_limit`` (0.35 rad: ω_c·τ ≈ 0.72 rad, 35° of the critically damped PD's 76° phase
margin left), K_p ∝ ω², K_d ∝ ω, K_i ∝ ω³: softer, never unstable. At the tick (Δ = T) the gains
are exactly the configured ones, and at 1 kHz they stay so up to Δ = 2.5 ticks.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from hexapod_control.servo_compiled import saturate, servo
from hexapod_kinematics.geometry import HexapodGeometry
from hexapod_kinematics.inverse_kinematics import leg_kinematics
from hexapod_kinematics.jacobian import inverse_jacobian_from_legs

MODES = ('computed_torque', 'pd', 'hold')


class DynamicModel(Protocol):
    """What the controller needs of a dynamic model (``hexapod_kinematics.dynamics``)."""

    def inverse_dynamics(self, p, R, twist, accel) -> np.ndarray: ...

    def gravity_forces(self, p, R) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Gains:
    """Task-space gains per axis (x, y, z, rx, ry, rz): K_p 1/s², K_d 1/s, K_i 1/s³."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    integral_limit: np.ndarray
    """(6,) bound on |∫e dt| per axis (m·s, rad·s): anti-windup."""

    @staticmethod
    def critically_damped(
        bandwidth_hz: float, integral_ratio: float = 0.0, integral_limit: float = 1e-3
    ) -> Gains:
        """K_p = ω², K_d = 2ω (ζ = 1) with ω = 2π·bandwidth; K_i = integral_ratio · ω³."""
        if not (np.isfinite(bandwidth_hz) and bandwidth_hz > 0.0):
            raise ValueError(f'bandwidth must be > 0 Hz, got {bandwidth_hz}')
        w = 2.0 * np.pi * bandwidth_hz
        return Gains(
            np.full(6, w * w),
            np.full(6, 2.0 * w),
            np.full(6, integral_ratio * w**3),
            np.full(6, integral_limit),
        )


@dataclasses.dataclass(frozen=True)
class HoldGains:
    """Leg-space hold at ``bandwidth_hz`` (ζ = 1), scaled by the leg-space inertia at home."""

    bandwidth_hz: float


class ComputedTorqueController:
    """The control law; pure: ``update(...)`` takes the time step, no clocks."""

    def __init__(
        self,
        model: DynamicModel,
        geometry: HexapodGeometry,
        gains: Gains,
        hold_gains: HoldGains,
        force_limit,
        dt: float,
        interval_limit: float = 0.35,
    ):
        if not (interval_limit > 0.0):
            raise ValueError(f'interval_limit must be > 0 rad, got {interval_limit}')
        self.model = model
        self.geometry = geometry
        self.gains = gains
        self.hold_gains = hold_gains
        self.force_limit = np.broadcast_to(np.asarray(force_limit, dtype=float), (6,)).copy()
        if not (dt > 0.0):
            raise ValueError(f'dt must be > 0, got {dt}')
        self.dt = float(dt)
        home_p, home_R = geometry.home_position, geometry.home_rotation
        self.gravity_home = model.gravity_forces(home_p, home_R)
        # M₀: task-space inertia at home, from the model itself (columns = unit accelerations).
        J_inv = inverse_jacobian_from_legs(leg_kinematics(geometry, home_p, home_R))
        zero = np.zeros(6)
        tau = np.column_stack(
            [
                model.inverse_dynamics(home_p, home_R, zero, e) - self.gravity_home
                for e in np.eye(6)
            ]
        )
        self.task_inertia_home = J_inv.T @ tau
        J = np.linalg.inv(J_inv)
        w = 2.0 * np.pi * hold_gains.bandwidth_hz
        leg_inertia = J.T @ self.task_inertia_home @ J
        self.hold_stiffness = leg_inertia * w * w
        self.hold_damping = leg_inertia * 2.0 * w
        self.interval_limit = float(interval_limit)
        self.omega = float(np.sqrt(np.max(gains.kp)))
        self.hold_omega = w
        self.bandwidth_scale = 1.0  # ω_eff / ω of the servo (``schedule``)
        self.hold_scale = 1.0  # likewise for the hold
        self._kp, self._kd, self._ki = gains.kp, gains.kd, gains.ki
        self._hold_k, self._hold_c = self.hold_stiffness, self.hold_damping
        # the scheduled gains' buffers: rewritten in place, no allocation per answer
        self._scaled = [np.empty_like(a) for a in (gains.kp, gains.kd, gains.ki)]
        self._hold_scaled = [np.empty_like(a) for a in (self.hold_stiffness, self.hold_damping)]
        self.integral = np.zeros(6)
        self.error = np.zeros(6)
        self._accel = np.zeros(6)
        self._zero = np.zeros(6)
        self.hold_lengths: np.ndarray | None = None
        self.hold_forces = self.gravity_home.copy()
        self.saturated = False

    def reset_integral(self) -> None:
        self.integral[:] = 0.0

    def _scale(self, omega: float, interval_s: float) -> float:
        delay = 1.5 * interval_s - self.dt  # the answer's delay plus half its hold
        allowed = max(0.5 * self.dt, self.interval_limit / omega)
        return 1.0 if delay <= allowed else allowed / delay

    def schedule(self, interval_s: float) -> None:
        """Gains for answers ``interval_s`` apart (module docstring): the configured ones up to
        the design interval, then ω falling as 1/Δ, for the servo and the hold alike."""
        s = self._scale(self.omega, interval_s)
        if s != self.bandwidth_scale:
            self.bandwidth_scale = s
            g = self.gains
            if s == 1.0:
                self._kp, self._kd, self._ki = g.kp, g.kd, g.ki
            else:
                kp, kd, ki = self._scaled
                np.multiply(g.kp, s * s, out=kp)
                np.multiply(g.kd, s, out=kd)
                np.multiply(g.ki, s * s * s, out=ki)
                self._kp, self._kd, self._ki = kp, kd, ki
        h = self._scale(self.hold_omega, interval_s)
        if h != self.hold_scale:
            self.hold_scale = h
            if h == 1.0:
                self._hold_k, self._hold_c = self.hold_stiffness, self.hold_damping
            else:
                k, c = self._hold_scaled
                np.multiply(self.hold_stiffness, h * h, out=k)
                np.multiply(self.hold_damping, h, out=c)
                self._hold_k, self._hold_c = k, c

    def _error(self, p, R, twist, p_d, R_d, twist_d, accel_d=None):
        """Servo: the commanded acceleration (``accel_d`` given) and the pose error (6,)."""
        g = self.gains
        ff = self._zero if accel_d is None else accel_d
        servo(
            p,
            R,
            twist,
            p_d,
            R_d,
            twist_d,
            ff,
            self._kp,
            self._kd,
            self._ki,
            g.integral_limit,
            self.integral,
            self.dt,
            self._accel,
            self.error,
        )
        return self._accel

    def computed_torque(self, p, R, twist, p_d, R_d, twist_d, accel_d) -> np.ndarray:
        """(6,) N: leg forces from the model at the estimate for the servoed acceleration."""
        accel = self._error(p, R, twist, p_d, R_d, twist_d, accel_d)
        return self._saturate(self.model.inverse_dynamics(p, R, twist, accel))

    def pd(self, p, R, twist, p_d, R_d, twist_d) -> np.ndarray:
        """(6,) N: PD through the constant home inertia, plus gravity compensation."""
        servoed = self._error(p, R, twist, p_d, R_d, twist_d)  # K_d ė + K_p e + K_i ∫e
        wrench = self.task_inertia_home @ servoed
        J_inv = inverse_jacobian_from_legs(leg_kinematics(self.geometry, p, R))
        return self._saturate(np.linalg.solve(J_inv.T, wrench) + self.model.gravity_forces(p, R))

    def engage_hold(self, leg_lengths, p=None, R=None) -> None:
        """Freeze the hold target at the measured lengths; gravity forces at the last estimate."""
        self.hold_lengths = np.array(leg_lengths, dtype=float)
        if p is not None:
            self.hold_forces = self.model.gravity_forces(p, R)
        self.reset_integral()

    def hold(self, leg_lengths, leg_rates) -> np.ndarray:
        """(6,) N: leg-space PD to the frozen lengths around the held gravity forces."""
        if self.hold_lengths is None:
            self.engage_hold(leg_lengths)
        tau = (
            self.hold_forces
            + self._hold_k @ (self.hold_lengths - leg_lengths)
            - self._hold_c @ leg_rates
        )
        return self._saturate(tau)

    def release_hold(self) -> None:
        self.hold_lengths = None

    def _saturate(self, tau: np.ndarray) -> np.ndarray:
        """Clip at the force limit; a non-finite command (a model failure) must never reach the
        actuators: the held gravity forces go out instead."""
        out = np.empty(6)
        self.saturated = saturate(
            np.asarray(tau, dtype=float), self.force_limit, self.hold_forces, out
        )
        return out
