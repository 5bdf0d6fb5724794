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
leg-space PD around the gravity forces, so it needs no direct kinematics.
Every command is saturated at the actuator force limit.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from hexapod_kinematics.geometry import HexapodGeometry
from hexapod_kinematics.inverse_kinematics import leg_kinematics
from hexapod_kinematics.jacobian import inverse_jacobian_from_legs
from hexapod_kinematics.rotations import log_so3

MODES = ('computed_torque', 'pd', 'hold')


class DynamicModel(Protocol):
    """What the controller needs of a dynamic model (hexapod_sim.model / merlet_dynamics)."""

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
    """Leg-space hold: stiffness N/m and damping N·s/m per leg."""

    stiffness: float
    damping: float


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
    ):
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
        self.integral = np.zeros(6)
        self.hold_lengths: np.ndarray | None = None
        self.hold_forces = self.gravity_home.copy()
        self.saturated = False

    def reset_integral(self) -> None:
        self.integral[:] = 0.0

    def _error(self, p, R, twist, p_d, R_d, twist_d):
        e = np.concatenate([p_d - p, log_so3(R_d @ R.T)])
        e_dot = twist_d - twist
        g = self.gains
        self.integral = np.clip(self.integral + e * self.dt, -g.integral_limit, g.integral_limit)
        return e, e_dot

    def computed_torque(self, p, R, twist, p_d, R_d, twist_d, accel_d) -> np.ndarray:
        """(6,) N: leg forces from the model at the estimate for the servoed acceleration."""
        e, e_dot = self._error(p, R, twist, p_d, R_d, twist_d)
        g = self.gains
        accel = accel_d + g.kd * e_dot + g.kp * e + g.ki * self.integral
        return self._saturate(self.model.inverse_dynamics(p, R, twist, accel))

    def pd(self, p, R, twist, p_d, R_d, twist_d) -> np.ndarray:
        """(6,) N: PD through the constant home inertia, plus gravity compensation."""
        e, e_dot = self._error(p, R, twist, p_d, R_d, twist_d)
        g = self.gains
        wrench = self.task_inertia_home @ (g.kp * e + g.kd * e_dot + g.ki * self.integral)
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
        h = self.hold_gains
        tau = (
            self.hold_forces
            + h.stiffness * (self.hold_lengths - leg_lengths)
            - h.damping * leg_rates
        )
        return self._saturate(tau)

    def release_hold(self) -> None:
        self.hold_lengths = None

    def _saturate(self, tau: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(tau)):
            # A model failure must never reach the actuators: hold the gravity forces instead.
            tau = self.hold_forces.copy()
        clipped = np.clip(tau, -self.force_limit, self.force_limit)
        self.saturated = bool(np.any(clipped != tau))
        return clipped
