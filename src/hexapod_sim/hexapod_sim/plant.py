"""The simulated 6-UPS plant, core only (no ROS): actuators, closed-chain dynamics, sensors.

State: the platform pose (p, R) and twist W = [V_C, Ω] (base frame), the six independent
coordinates of the closed chain and their rates, plus a step counter (time = steps · dt; no
clocks). The legs are reconstructed exactly from the pose by the closed-form IK at every
evaluation (``ClosedChainModel``), so loop closure is a *projection*: it holds to rounding
(~1e-16 m) at every step, with no drift and no Baumgarte stabilisation.

One ``step(leg_force_command)`` advances ``dt``:

1. Actuators: the command (6,) N (positive = extension) is saturated to ±``force_max``.
2. Friction on each prismatic joint, f_fr = −b ρ̇ − F_c tanh(ρ̇ / v_c): viscous b plus a
   *regularised* Coulomb force (tanh, regularisation velocity v_c). It is integrated by
   backward Euler at the current pose, M_W (W⁺ − W) = dt J⁻ᵀ f_fr(J⁻¹ W⁺) with M_W = Gᵀ M G
   the platform-space inertia, solved exactly as a strictly convex minimisation (damped
   Newton; ``plant_kernels.friction_correction``): stable for any dt and any v_c (a nearly ideal
   Coulomb law at dt = 1 ms), and it never adds kinetic energy. A regularised law cannot
   stick exactly: under a constant load below F_c a leg creeps at |ρ̇| ≈ v_c·atanh(load/F_c).
   Semi-implicit Euler applies friction to the updated velocity before the position update;
   RK4 applies it first, then the smooth step (Lie splitting, first order in the friction).
3. Dynamics Ẇ = forward_dynamics(p, R, W, f, external wrench) (Pinocchio ``constraintDynamics``)
   integrated by ``integrator``:
   * ``'semi_implicit_euler'`` (default): W⁺ = W + dt Ẇ, p⁺ = p + dt V⁺, R⁺ = exp(dt Ω⁺) R, the
     exact exponential map (R stays orthonormal). One dynamics call per step.
   * ``'rk4'``: Runge-Kutta-Munthe-Kaas of order 4 on (p, R, W) (R = exp(ξ) R_k,
     ξ̇ = dexp⁻¹_ξ Ω). Four dynamics calls per step; use it for energy-accurate runs.
4. Brake: when engaged (``set_brake(True)``) the actuators are locked, an ideal brake: engaging
   removes the velocity at once (W = 0, the kinetic energy is dissipated in the brake), and
   while engaged the platform does not move whatever the command; the legs then carry exactly
   the static holding forces, which is what ``measure`` reports as applied forces.

5. End stops (``end_stops``, default on): a leg that leaves its stroke
   [leg_length_min, leg_length_max] while moving outward trips its limit switch, as on a real
   machine: the brake engages at once (the step's pose is kept, at most one step's travel,
   |ρ̇|·dt, beyond the limit) and ``end_stop_legs`` names the legs. Releasing the brake is the
   owner's decision (the plant node latches it until ``plant/reset``); once released, a leg
   beyond its stop may move back inward, and trips again only if it moves further out.
   Passive-joint angle limits are not modelled: the guard keeps the joints inside them.

A step that cannot be integrated (the motion reached a singularity) raises
``SingularConfigurationError`` with the state unchanged; ``hold_step`` then advances time
braked, so an owner can keep the clock running and report the fault.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from hexapod_kinematics.dynamics.closed_chain import (
    ClosedChainModel,
    ModelInputError,
    as_array,
    raise_for_status,
)
from hexapod_kinematics.geometry import N_LEGS, RigidBodyInertia, RobotPreset
from hexapod_kinematics.primitives import quaternion_from_matrix
from hexapod_sim import plant_kernels as kern
from hexapod_sim.sensors import LegSensors, SensorConfig

INTEGRATORS = ('semi_implicit_euler', 'rk4')


class PlantConfigError(ValueError):
    """A plant parameter is invalid; the message names the field."""


class PlantInputError(ModelInputError):
    """A command, wrench or state given to the plant is malformed (shape, NaN/Inf, rotation)."""


def _per_leg(value, field: str, minimum: float, strict: bool) -> tuple[float, ...]:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (N_LEGS,))
    except (TypeError, ValueError):
        raise PlantConfigError(f'{field}: a number or {N_LEGS} numbers, got {value!r}') from None
    bad = (arr <= minimum) if strict else (arr < minimum)
    if np.any(np.isnan(arr)) or np.any(bad):
        rel = '>' if strict else '>='
        raise PlantConfigError(f'{field}: every value must be {rel} {minimum}, got {arr.tolist()}')
    return tuple(float(x) for x in arr)


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    """Frozen plant parameters (SI units).

    dt : s, integration step (default 1e-3, 1 kHz).
    integrator : ``'semi_implicit_euler'`` or ``'rk4'``.
    force_max : N, actuator saturation, scalar or per leg (inf = none).
    viscous_friction : N·s/m, per leg or scalar.
    coulomb_friction : N, per leg or scalar (regularised, see the module docstring).
    coulomb_velocity : m/s, tanh regularisation velocity v_c (> 0).
    sensors : SensorConfig (ideal by default).
    payload : RigidBodyInertia or None (None: the preset's payload).
    gravity : (3,) m/s² or None (None: the preset's gravity).
    end_stops : limit switches at the stroke ends engage the brake (module docstring).
    """

    dt: float = 1e-3
    integrator: str = 'semi_implicit_euler'
    force_max: float | Sequence[float] = math.inf
    viscous_friction: float | Sequence[float] = 0.0
    coulomb_friction: float | Sequence[float] = 0.0
    coulomb_velocity: float = 1e-3
    sensors: SensorConfig = dataclasses.field(default_factory=SensorConfig)
    payload: RigidBodyInertia | None = None
    gravity: Sequence[float] | None = None
    end_stops: bool = True

    def __post_init__(self) -> None:
        dt = float(self.dt)
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise PlantConfigError(f'dt: must be in (0, 0.1] s, got {self.dt!r}')
        object.__setattr__(self, 'dt', dt)
        if self.integrator not in INTEGRATORS:
            raise PlantConfigError(f'integrator: one of {INTEGRATORS}, got {self.integrator!r}')
        object.__setattr__(self, 'force_max', _per_leg(self.force_max, 'force_max', 0.0, True))
        for name in ('viscous_friction', 'coulomb_friction'):
            object.__setattr__(self, name, _per_leg(getattr(self, name), name, 0.0, False))
        vc = float(self.coulomb_velocity)
        if not (math.isfinite(vc) and vc > 0.0):
            raise PlantConfigError(f'coulomb_velocity: must be > 0 m/s, got {vc}')
        object.__setattr__(self, 'coulomb_velocity', vc)
        if not isinstance(self.sensors, SensorConfig):
            raise PlantConfigError('sensors: must be a SensorConfig')
        if self.gravity is not None:
            g = np.asarray(self.gravity, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise PlantConfigError(f'gravity: 3 finite numbers, got {self.gravity!r}')
            object.__setattr__(self, 'gravity', tuple(float(x) for x in g))

    @property
    def has_friction(self) -> bool:
        return any(self.viscous_friction) or any(self.coulomb_friction)

    @classmethod
    def from_preset(cls, preset: RobotPreset, **overrides) -> PlantConfig:
        """Actuator values from the preset's ``actuator`` section (``force_max``,
        ``viscous_friction``, ``coulomb_friction``, ``coulomb_velocity``), then ``overrides``."""
        values = {
            k: preset.actuator[k]
            for k in ('force_max', 'viscous_friction', 'coulomb_friction', 'coulomb_velocity')
            if k in preset.actuator
        }
        values.update(overrides)
        return cls(**values)


class PlantSimulator:
    """Closed-chain 6-UPS plant: ``reset``, ``step``, ``measure``, ``set_brake``.

    Parameters
    ----------
    preset : RobotPreset, the machine as built: its geometry (anchors, leg offsets, sensor
        gains) is what the dynamics, the end stops and the sensors use.
    config : PlantConfig, optional. Default ``PlantConfig.from_preset(preset)``.

    Not thread-safe; one instance per simulated robot.
    """

    def __init__(self, preset: RobotPreset, config: PlantConfig | None = None) -> None:
        self.preset = preset
        self.config = PlantConfig.from_preset(preset) if config is None else config
        cfg = self.config
        self.model = ClosedChainModel(preset, payload=cfg.payload, gravity=cfg.gravity)
        g = preset.geometry  # the machine as built: its sensors' offsets and gains too
        self.sensors = LegSensors(cfg.sensors, g.leg_offsets, g.sensor_gains)
        self._dt = cfg.dt
        self._rk4 = cfg.integrator == 'rk4'
        self._friction = cfg.has_friction
        self._fmax = np.array(cfg.force_max)
        self._visc = np.array(cfg.viscous_friction)
        self._coul = np.array(cfg.coulomb_friction)
        self._vc = cfg.coulomb_velocity
        # State and scratch (preallocated; the step commits new values only on success).
        self._p = np.zeros(3)
        self._R = np.eye(3)
        self._W = np.zeros(6)
        self._p_new = np.zeros(3)
        self._R_new = np.eye(3)
        self._W_new = np.zeros(6)
        self._W_fr = np.zeros(6)
        self._Wd = np.zeros(6)
        self._f_cmd = np.zeros(N_LEGS)
        self._f_fr = np.zeros(N_LEGS)
        self._applied = np.zeros(N_LEGS)
        self._K = np.zeros((4, 12))
        self._ps = np.zeros(3)
        self._Rs = np.eye(3)
        self._Ws = np.zeros(6)
        self._xis = np.zeros(3)
        self._zero6 = np.zeros(6)
        self._steps = 0
        self._brake = False
        g = preset.geometry
        self._end_stops = bool(cfg.end_stops)
        self._rho_min = np.asarray(g.leg_length_min, dtype=float)
        self._rho_max = np.asarray(g.leg_length_max, dtype=float)
        self._end_stop_legs = np.zeros(N_LEGS, dtype=bool)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, p=None, R=None, W=None) -> None:
        """Start again at pose (p, R) (default: the preset's home) with twist W (default 0).

        Time returns to 0, the brake is released, the sensor noise sequence restarts.
        """
        g = self.preset.geometry
        try:
            p = as_array(g.home_position if p is None else p, (3,), 'position p')
            R = as_array(g.home_rotation if R is None else R, (3, 3), 'rotation R')
            W = as_array(np.zeros(6) if W is None else W, (6,), 'twist W')
            self.model._kin(1, p, R, W, self._zero6)
        except ModelInputError as exc:
            raise PlantInputError(f'reset: {exc}') from None
        self._p[:] = p
        self._R[:] = R
        self._W[:] = W
        self._steps = 0
        self._brake = False
        self._end_stop_legs[:] = False
        self._applied[:] = 0.0
        self.sensors.reset()

    @property
    def dt(self) -> float:
        """s, the step."""
        return self._dt

    @property
    def steps(self) -> int:
        """Number of steps since ``reset``."""
        return self._steps

    @property
    def time(self) -> float:
        """s, simulated time = steps · dt."""
        return self._steps * self._dt

    @property
    def position(self) -> np.ndarray:
        """(3,) m, base frame: position of C."""
        return self._p.copy()

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3): platform to base."""
        return self._R.copy()

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) (x, y, z, w) of ``rotation``."""
        out = np.empty(4)
        quaternion_from_matrix(self._R, out, 0)
        return out

    @property
    def twist(self) -> np.ndarray:
        """(6,) [V_C m/s, Ω rad/s], base frame."""
        return self._W.copy()

    @property
    def brake_engaged(self) -> bool:
        return self._brake

    @property
    def end_stop_legs(self) -> np.ndarray:
        """(6,) bool: legs whose limit switch tripped (the brake engaged); kept until the next
        unbraked step or ``reset``."""
        return self._end_stop_legs.copy()

    @property
    def applied_forces(self) -> np.ndarray:
        """(6,) N: axial force the actuator, friction and brake put on each leg in the last
        step (saturated command + friction; the holding forces while braked)."""
        return self._applied.copy()

    def leg_lengths_and_rates(self) -> tuple[np.ndarray, np.ndarray]:
        """True ((6,) m, (6,) m/s) at the current state."""
        return self.model.leg_lengths_and_rates(self._p, self._R, self._W)

    def leg_lengths_out_of_range(self) -> np.ndarray:
        """(6,) bool: legs outside the preset's [leg_length_min, leg_length_max]."""
        rho, _ = self.leg_lengths_and_rates()
        return (rho < self._rho_min) | (rho > self._rho_max)

    def energy(self) -> tuple[float, float]:
        """(kinetic J, potential J) of the whole chain at the current state."""
        return self.model.energy(self._p, self._R, self._W)

    def closure_error(self) -> float:
        """m: largest leg-tip to platform-anchor distance of the current tree configuration,
        by Pinocchio's forward kinematics (independent of the IK that built it)."""
        return self.model.closure_error(self.model.configuration(self._p, self._R))

    def configuration(self) -> np.ndarray:
        """(25,) the current Pinocchio configuration (legs by closed-form IK)."""
        return self.model.configuration(self._p, self._R)

    # ------------------------------------------------------------------ commands
    def set_brake(self, engaged: bool) -> None:
        """Engage (True) or release (False) the ideal brake; engaging zeroes the twist."""
        self._brake = bool(engaged)
        if self._brake:
            self._W[:] = 0.0

    def _check(self, x, shape, name) -> np.ndarray:
        try:
            a = np.ascontiguousarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            raise PlantInputError(f'{name}: not an array of numbers') from None
        if a.shape != shape:
            raise PlantInputError(f'{name} must have shape {shape}, got {a.shape}')
        if not math.isfinite(float(a.sum())):
            raise PlantInputError(f'{name} has a non-finite component: {a.tolist()}')
        return a

    def step(self, leg_force_command, external_wrench=None) -> None:
        """Advance one ``dt`` under the leg force command (6,) N (positive = extension).

        external_wrench (6,) [F N, M N·m about C], base frame, on the platform (optional).
        Raises ``PlantInputError`` (a ``ValueError``) on a malformed input and
        ``SingularConfigurationError`` if the motion reached a singularity; the state is then
        unchanged.
        """
        cmd = self._check(leg_force_command, (N_LEGS,), 'leg_force_command')
        ext = None
        if external_wrench is not None:
            ext = self._check(external_wrench, (6,), 'external_wrench')
        raise_for_status(kern.saturate(cmd, self._fmax, self._f_cmd))
        if self._brake:
            # Locked legs: the structure holds the platform; the legs carry the statics.
            self.model._inverse(self._p, self._R, self._zero6, self._zero6, ext, self._applied)
            self._W[:] = 0.0
            self._steps += 1
            return
        if self._rk4:
            self._step_rk4(ext)
        else:
            self._step_euler(ext)
        self._p[:] = self._p_new
        self._R[:] = self._R_new
        self._W[:] = self._W_new
        np.add(self._f_cmd, self._f_fr, out=self._applied)
        self._steps += 1
        if self._end_stops:
            rho, rate = self.leg_lengths_and_rates()
            np.logical_or(
                (rho < self._rho_min) & (rate < 0.0),
                (rho > self._rho_max) & (rate > 0.0),
                out=self._end_stop_legs,
            )
            if self._end_stop_legs.any():
                self.set_brake(True)  # the limit switch: stop here

    def hold_step(self) -> None:
        """Advance ``dt`` with the brake engaged and the state kept, without the dynamics (after
        a ``SingularConfigurationError``: the clock keeps running while the owner reports it).
        The applied forces keep their last values."""
        self.set_brake(True)
        self._steps += 1

    def _friction_step(self, W_in: np.ndarray, W_out: np.ndarray) -> None:
        """Backward-Euler friction over dt at the pose of the last model evaluation."""
        MW = self.model._reduced_mass(self._R)
        raise_for_status(
            kern.friction_correction(
                self._dt, MW, self.model._jinv, W_in, self._visc, self._coul, self._vc,
                W_out, self._f_fr,
            )
        )  # fmt: skip

    def _step_euler(self, ext) -> None:
        dt = self._dt
        self.model._forward(self._p, self._R, self._W, self._f_cmd, ext, self._Wd)
        kern.velocity_update(dt, self._W, self._Wd, self._W_new)
        if self._friction:
            self._friction_step(self._W_new, self._W_new)
        kern.pose_update(dt, self._p, self._R, self._W_new, self._p_new, self._R_new)

    def _step_rk4(self, ext) -> None:
        dt = self._dt
        W0 = self._W
        if self._friction:
            self.model._kin(0, self._p, self._R, self._zero6, self._zero6)
            self._friction_step(self._W, self._W_fr)
            W0 = self._W_fr
        Kst = self._K
        for s, h in enumerate((0.0, 0.5 * dt, 0.5 * dt, dt)):
            kern.rk_stage_state(
                h, self._p, self._R, W0, Kst, s, self._ps, self._Rs, self._Ws, self._xis
            )
            self.model._forward(self._ps, self._Rs, self._Ws, self._f_cmd, ext, self._Wd)
            kern.rk_stage_slopes(self._xis, self._Ws, self._Wd, Kst, s)
        kern.rk4_finish(dt, self._p, self._R, W0, Kst, self._p_new, self._R_new, self._W_new)

    # ------------------------------------------------------------------ sensors
    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lengths (6,) m, rates (6,) m/s, applied forces (6,) N) through the sensor model: the
        readings (|A_i B_i| − leg_offsets) / sensor_gains of the preset's geometry, rates / gains.

        Applied force: the axial actuator force of the last step (see ``applied_forces``).
        """
        model = self.model
        model._kin(1, self._p, self._R, self._W, self._zero6)
        return self.sensors.measure(model._q[9::3], model._v[8::3], self._applied)
