"""The guard's frozen configuration: every limit of every layer, built once from a robot preset.

``GuardConfig.from_preset(preset)`` reads ``preset.limits`` and ``preset.workspace`` (SI units) and
the platform + payload inertia; ``GuardConfig.build(geometry, ...)`` takes explicit values (tests,
robots without a preset). The object also holds the flat float vector ``cf`` that the compiled
kernels read (``hexapod_kinematics.guard.kernel``), and per-slot warn and stop bands.

Choices made here (documented where they are used):

* **Characteristic length** L of the conditioning index: the RMS platform radius
  sqrt(mean |CB_i|²). The rotation columns of J⁻¹, CB_i × n_i, are lengths bounded by |CB_i|, so
  J_n⁻¹ = J⁻¹ diag(1, 1, 1, 1/L, 1/L, 1/L) is dimensionless with entries of order ≤ 1, and it maps
  [V_C, L Ω] (both velocities of platform points: L Ω is the speed of the S joints due to the
  rotation) to ρ̇. Because L is a length of the robot and not a number, 1/κ₂(J_n⁻¹) does not
  change with the unit system, which is Merlet's condition C4 (seed L4079) that the raw
  condition number fails (seed L3288, L4081-4083). The choice of L stays arbitrary (Park, seed
  L3290): the guard uses the index only as a graded warning/stop on a trend, with bands relative
  to its value at the home pose, and relies for the physical meaning on the static leg-force check
  (a force-based index that satisfies C3 and C4 for the configured load, digest §7.1 item 6).
  The book normalises by 53 cm, about the leg length (seed L3325); a leg length makes the rotation
  columns tiny (|CB|/ρ ≈ 0.15 on the left hand) and mostly measures that scale mismatch.
* **Assembly mode**: the sign of det J⁻¹ at the home pose (the known initial assembly, seed L4112).
* **Joint neutral axes** ``home``: the leg direction at the home pose, in the base frame for the U
  joints (pointing from A_i toward B_i) and in the platform frame for the S joints (from B_i toward
  A_i); ``vertical``: +z_base and −z_platform; or explicit (6, 3) arrays.
* **Interference**: pairs of legs that share a joint (``shared_*_points``) are excluded; the book's
  hypothesis d < |A_iA_j|, |B_iB_j| (seed L4577) is enforced for the others.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from hexapod_kinematics.dynamics import kernels as dk
from hexapod_kinematics.geometry import (
    N_LEGS,
    HexapodGeometry,
    LegInertia,
    RigidBodyInertia,
    RobotPreset,
)
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.inverse_kinematics import leg_kinematics

LAYERS = (
    'workspace',
    'leg_stroke',
    'joint_angle',
    'leg_interference',
    'singularity',
    'actuator_limits',
)
"""The guard's layers, in evaluation order (cheap and exact first). Stable strings."""
INPUT = 'input'
"""Pseudo-layer of malformed commands (NaN/Inf, non-unit quaternion, bad times, bad path)."""
LAYER_BITS = {
    'workspace': kn.B_WORKSPACE,
    'leg_stroke': kn.B_LEG_STROKE,
    'joint_angle': kn.B_JOINT_ANGLE,
    'leg_interference': kn.B_LEG_INTERFERENCE,
    'singularity': kn.B_SINGULARITY,
    'actuator_limits': kn.B_ACTUATOR_LIMITS,
    INPUT: 64,
}
"""Bits of the validation bitmask (Symétrie-style, reference/peers.md §2.2)."""
LAYER_SLICES = {
    'workspace': slice(kn.I_POSITION, kn.I_STROKE),
    'leg_stroke': slice(kn.I_STROKE, kn.I_BASE_JOINT),
    'joint_angle': slice(kn.I_BASE_JOINT, kn.I_PAIR),
    'leg_interference': slice(kn.I_PAIR, kn.I_ASSEMBLY),
    'singularity': slice(kn.I_ASSEMBLY, kn.I_VELOCITY),
    'actuator_limits': slice(kn.I_VELOCITY, kn.K),
}
SLOT_LAYER = np.empty(kn.K, dtype=np.int64)
for _i, _name in enumerate(LAYERS):
    SLOT_LAYER[LAYER_SLICES[_name]] = _i
del _i, _name

PAIR_LABELS = tuple(f'leg_{i + 1}/leg_{j + 1}' for i, j in kn.PAIRS)


def _slot_meta() -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[int, ...]]:
    checks, labels, units, index = [], [], [], []

    def add(check, label, unit, idx):
        checks.append(check)
        labels.append(label)
        units.append(unit)
        index.append(idx)

    add('position', 'position', 'm', -1)
    add('tilt', 'tilt', 'rad', -1)
    add('torsion', 'torsion', 'rad', -1)
    for i in range(N_LEGS):
        add('length', f'leg_{i + 1}', 'm', i)
    for i in range(N_LEGS):
        add('base_joint', f'leg_{i + 1}', 'rad', i)
    for i in range(N_LEGS):
        add('platform_joint', f'leg_{i + 1}', 'rad', i)
    for k in range(kn.N_PAIRS):
        add('distance', PAIR_LABELS[k], 'm', k)
    add('assembly_mode', 'det J⁻¹ sign', '1', -1)
    add('conditioning', '1/κ(J_n⁻¹)', '1', -1)
    for i in range(N_LEGS):
        add('static_force', f'leg_{i + 1}', 'N', i)
    for i in range(N_LEGS):
        add('velocity', f'leg_{i + 1}', 'm/s', i)
    for i in range(N_LEGS):
        add('acceleration', f'leg_{i + 1}', 'm/s²', i)
    for i in range(N_LEGS):
        add('force', f'leg_{i + 1}', 'N', i)
    return tuple(checks), tuple(labels), tuple(units), tuple(index)


SLOT_CHECK, SLOT_LABEL, SLOT_UNIT, SLOT_INDEX = _slot_meta()


class GuardConfigError(ValueError):
    """A guard limit is missing or malformed; the message names the field."""


def _vec(value: Any, field: str, n: int = N_LEGS, minimum: float | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GuardConfigError(f'{field}: not a number or list of numbers: {value!r}') from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    arr = arr.reshape(-1)
    if arr.shape != (n,):
        raise GuardConfigError(f'{field}: needs {n} values, got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise GuardConfigError(f'{field}: contains NaN or Inf')
    if minimum is not None and np.any(arr < minimum):
        raise GuardConfigError(f'{field}: every value must be >= {minimum}, got {arr.tolist()}')
    return arr


def _scalar(value: Any, field: str, minimum: float | None = None, allow_none=False) -> float:
    if value is None and allow_none:
        return math.inf
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise GuardConfigError(f'{field}: not a number: {value!r}') from None
    if not math.isfinite(x):
        raise GuardConfigError(f'{field}: must be finite, got {x}')
    if minimum is not None and x < minimum:
        raise GuardConfigError(f'{field}: must be >= {minimum}, got {x}')
    return x


def _unit_rows(arr: Any, field: str) -> np.ndarray:
    a = np.asarray(arr, dtype=float).reshape(-1)
    if a.size != 3 * N_LEGS or not np.all(np.isfinite(a)):
        raise GuardConfigError(f'{field}: needs 6 finite 3-vectors')
    a = a.reshape(N_LEGS, 3)
    norms = np.linalg.norm(a, axis=1)
    if np.any(norms < 1e-12):
        raise GuardConfigError(f'{field}: contains a zero vector')
    return a / norms[:, None]


def combined_inertia(bodies: Iterable[RigidBodyInertia]) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, COM (3,) m, inertia (3, 3) kg·m² about the COM) of rigid bodies fixed together
    (parallel-axis theorem), all in the same (platform) frame."""
    bodies = list(bodies)
    mass = float(sum(b.mass for b in bodies))
    if mass <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(b.mass * np.asarray(b.com, float) for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        d = np.asarray(b.com, float) - com
        inertia += np.asarray(b.inertia, float) + b.mass * ((d @ d) * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


@dataclasses.dataclass(frozen=True, eq=False)
class GuardConfig:
    """Limits of every guard layer, SI units. Build with ``from_preset`` or ``build``.

    Attributes (the arrays are read-only)
    ----------
    geometry : HexapodGeometry (anchors, leg-length limits, home pose).
    enabled : frozenset of layer names that are checked (the others report +inf margins).
    workspace_kind : 'cylinder', 'box' or 'none'.
    workspace_params : (6,) float. Cylinder: axis (x, y) m, radius m, z_min, z_max m, unused.
        Box: (x, y, z)_min, (x, y, z)_max m.
    tilt_max, torsion_max : rad (inf: unlimited). Tilt θ = angle(R e_z, e_z); torsion σ from
        Bonev's R = Rz(φ) Ry(θ) Rz(σ − φ) (digest seed-ch5-7 §4.2, with the −φ the book drops,
        seed L4245): σ = atan2(r21 − r12, r11 + r22) = 2 atan2(q_z, q_w), in (−π, π].
    base_half_angle, platform_half_angle : (6,) rad, cone half-angles.
    base_axes : (6, 3) unit, base frame. platform_axes : (6, 3) unit, platform frame.
    leg_radius : (6,) m. pair_active : (15,) bool, pairs (i, j), i < j, in ``kernel.PAIRS`` order.
    characteristic_length : m (see module docstring). assembly_sign : ±1.
    conditioning_warn, conditioning_stop : thresholds on 1/κ₂(J_n⁻¹).
    mass : kg; com : (3,) m, platform frame; inertia : (3, 3) kg·m² about the COM, platform axes
        (the platform with its payload). bodies : (13, 13) the closed chain's bodies (platform +
        payload, then each leg's cylinder and rod, ``dynamics.kernels.body_table``): the
        actuator layer's leg forces are the machine's dynamics (``dynamics.kernels.leg_forces``,
        the model of ``dynamics.closed_chain``), leg inertia included.
    gravity : (3,) m/s², base frame. external_wrench : (6,) [N, N·m about C], base frame.
    leg_force_max, leg_velocity_max, leg_acceleration_max : (6,) N, m/s, m/s².
    dynamic_force : bool, add the platform's inertial forces to the leg-force check along a path.
    brake_fraction : η in (0, 1]; the runtime brake uses at most η·leg_acceleration_max.
    warn_band, stop_band, measured_stop_band : (K,) per-slot margins (physical units) below which
        a slot warns / the guard stops (references and paths) / the guard stops (measured pose).
    home_values : dict of index values at the home pose (1/κ, σ_min, det J⁻¹).
    """

    geometry: HexapodGeometry
    enabled: frozenset
    workspace_kind: str
    workspace_params: np.ndarray
    tilt_max: float
    torsion_max: float
    base_half_angle: np.ndarray
    platform_half_angle: np.ndarray
    base_axes: np.ndarray
    platform_axes: np.ndarray
    leg_radius: np.ndarray
    pair_active: np.ndarray
    characteristic_length: float
    assembly_sign: float
    conditioning_warn: float
    conditioning_stop: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    bodies: np.ndarray
    gravity: np.ndarray
    external_wrench: np.ndarray
    leg_force_max: np.ndarray
    leg_velocity_max: np.ndarray
    leg_acceleration_max: np.ndarray
    dynamic_force: bool
    brake_fraction: float
    warn_band: np.ndarray
    stop_band: np.ndarray
    measured_stop_band: np.ndarray
    slot_scale: np.ndarray
    home_values: dict
    cf: np.ndarray
    enabled_bits: int
    base_frame_id: str = 'hexapod_base'
    # Validation (validate_path) and runtime parameters.
    validation_dt: float = 0.01
    peak_dt: float = 5e-4
    min_dt: float = 1e-6
    time_tolerance: float = 1e-3
    max_samples: int = 200_000
    max_duration: float = 86_400.0
    path_tolerance: float = 1e-6
    jump_position_tolerance: float = 1e-3
    jump_angle_tolerance: float = 1e-2
    resume_position_tolerance: float = 1e-4
    resume_angle_tolerance: float = 1e-3
    resume_speed_tolerance: float = 1e-4
    resume_rate_tolerance: float = 1e-3

    # ------------------------------------------------------------------ construction
    @staticmethod
    def from_preset(
        preset: RobotPreset,
        *,
        layers: Iterable[str] | None = None,
        external_wrench=None,
        **overrides,
    ) -> GuardConfig:
        """Guard limits from a preset's ``limits`` and ``workspace`` sections and its inertias.

        ``layers``: the layers to check (default: all six). ``external_wrench`` (6,) [N, N·m about
        C], base frame, added to gravity in the static and dynamic leg-force checks.
        ``overrides`` go to ``build`` (e.g. ``conditioning_stop=0.01``, ``validation_dt=0.005``).
        """
        lim = preset.limits
        mass, com, inertia = combined_inertia((preset.platform, preset.payload))
        kwargs = dict(
            workspace=preset.workspace,
            base_half_angle=lim.get('base_joint_half_angle'),
            platform_half_angle=lim.get('platform_joint_half_angle'),
            joint_neutral_axes=lim.get('joint_neutral_axes', 'home'),
            leg_radius=lim.get('leg_radius', 0.0),
            leg_force_max=lim.get('leg_force_max'),
            leg_velocity_max=lim.get('leg_velocity_max'),
            leg_acceleration_max=lim.get('leg_acceleration_max'),
            mass=mass,
            com=com,
            inertia=inertia,
            legs=preset.leg,
            gravity=preset.gravity,
            external_wrench=external_wrench,
            layers=layers,
        )
        kwargs.update(overrides)
        return GuardConfig.build(preset.geometry, **kwargs)

    @staticmethod
    def build(
        geometry: HexapodGeometry,
        *,
        workspace: Mapping | None = None,
        base_half_angle=None,
        platform_half_angle=None,
        joint_neutral_axes: Any = 'home',
        leg_radius=0.0,
        leg_force_max=None,
        leg_velocity_max=None,
        leg_acceleration_max=None,
        mass: float = 0.0,
        com=(0.0, 0.0, 0.0),
        inertia=None,
        legs=None,
        gravity=(0.0, 0.0, -9.81),
        external_wrench=None,
        layers: Iterable[str] | None = None,
        characteristic_length: float | None = None,
        assembly_sign: float | None = None,
        conditioning_warn: float | None = None,
        conditioning_stop: float | None = None,
        conditioning_warn_fraction: float = 0.4,
        conditioning_stop_fraction: float = 0.2,
        warn_fraction: float = 0.1,
        stop_band: Mapping[str, float] | None = None,
        measured_stop_band: Mapping[str, float] | None = None,
        dynamic_force: bool = True,
        brake_fraction: float = 0.9,
        **params,
    ) -> GuardConfig:
        """Explicit construction; every ``None`` limit disables that check (+inf margin).

        The conditioning bands default to ``*_fraction`` × 1/κ₂(J_n⁻¹) at the home pose (unit-free
        and robot-adapted); ``conditioning_warn``/``conditioning_stop`` set absolute values.
        ``warn_fraction``: warn when a slot's margin is below this fraction of its scale (half the
        stroke, the cone half-angle, the leg clearance, the limit itself for rates and forces).
        ``stop_band``/``measured_stop_band``: per-check absolute stop bands, keyed by check name
        (``length``, ``base_joint``, ``distance``, ... see ``SLOT_CHECK``); default 0 (the limit).
        ``params``: validation/runtime parameters (``validation_dt``, ``time_tolerance``, ...).
        ``legs``: a ``LegInertia`` (or six) for the legs' bodies in the leg-force check; None:
        massless legs (the platform alone).
        """
        if not isinstance(geometry, HexapodGeometry):
            raise GuardConfigError('geometry: must be a HexapodGeometry')
        enabled = frozenset(LAYERS if layers is None else layers)
        unknown = enabled - set(LAYERS)
        if unknown:
            raise GuardConfigError(f'layers: unknown {sorted(unknown)}; known {list(LAYERS)}')
        bits = 0
        for name in enabled:
            bits |= LAYER_BITS[name]
        A = geometry.base_points
        B = geometry.platform_points
        p_home, R_home = geometry.home_position, geometry.home_rotation
        legs_home = leg_kinematics(geometry, p_home, R_home)
        rb = np.linalg.norm(B, axis=1)

        # --- workspace
        ws = dict(workspace or {})
        kind, wparams = 'none', np.zeros(6)
        if 'position_radius' in ws:
            radius = _scalar(ws['position_radius'], 'workspace.position_radius', minimum=0.0)
            axis = _vec(ws.get('position_axis', p_home[:2]), 'workspace.position_axis', n=2)
            zmin = -math.inf
            zmax = math.inf
            if ws.get('position_z_min') is not None:
                zmin = _scalar(ws['position_z_min'], 'workspace.position_z_min')
            if ws.get('position_z_max') is not None:
                zmax = _scalar(ws['position_z_max'], 'workspace.position_z_max')
            if zmin >= zmax:
                raise GuardConfigError('workspace.position_z_min must be < position_z_max')
            kind, wparams = 'cylinder', np.array([axis[0], axis[1], radius, zmin, zmax, 0.0])
        elif 'position_box_min' in ws or 'position_box_max' in ws:
            lo = _vec(ws.get('position_box_min'), 'workspace.position_box_min', n=3)
            hi = _vec(ws.get('position_box_max'), 'workspace.position_box_max', n=3)
            if np.any(lo >= hi):
                raise GuardConfigError('workspace.position_box_min must be < position_box_max')
            kind, wparams = 'box', np.concatenate([lo, hi])
        tilt_max = _scalar(ws.get('tilt_max'), 'workspace.tilt_max', 0.0, allow_none=True)
        torsion_max = _scalar(ws.get('torsion_max'), 'workspace.torsion_max', 0.0, allow_none=True)

        # --- passive joints
        def half(value, field):
            if value is None:
                return np.full(N_LEGS, math.inf)
            h = _vec(value, field, minimum=0.0)
            if np.any(h > math.pi):
                raise GuardConfigError(f'{field}: a cone half-angle is at most π rad')
            return h

        base_half = half(base_half_angle, 'limits.base_joint_half_angle')
        platform_half = half(platform_half_angle, 'limits.platform_joint_half_angle')
        axes = joint_neutral_axes
        if isinstance(axes, str) and axes == 'home':
            base_axes = legs_home.directions.copy()
            platform_axes = (-legs_home.directions) @ R_home  # Rᵀ(−n) row-wise
        elif isinstance(axes, str) and axes == 'vertical':
            base_axes = np.tile([0.0, 0.0, 1.0], (N_LEGS, 1))
            platform_axes = np.tile([0.0, 0.0, -1.0], (N_LEGS, 1))
        elif isinstance(axes, Mapping):
            base_axes = _unit_rows(axes.get('base'), 'limits.joint_neutral_axes.base')
            platform_axes = _unit_rows(axes.get('platform'), 'limits.joint_neutral_axes.platform')
        else:
            raise GuardConfigError(
                "limits.joint_neutral_axes: 'home', 'vertical' or {base: 18 floats, "
                f'platform: 18 floats}}, got {axes!r}'
            )
        base_axes = base_axes / np.linalg.norm(base_axes, axis=1)[:, None]
        platform_axes = platform_axes / np.linalg.norm(platform_axes, axis=1)[:, None]

        # --- interference
        radius = _vec(leg_radius, 'limits.leg_radius', minimum=0.0)
        shared = set(geometry.shared_base_points) | set(geometry.shared_platform_points)
        pair_active = np.ones(kn.N_PAIRS, dtype=bool)
        clearance = np.empty(kn.N_PAIRS)
        pair_arm = np.empty(kn.N_PAIRS)
        for k, (i, j) in enumerate(kn.PAIRS):
            clearance[k] = radius[i] + radius[j]
            pair_arm[k] = max(rb[i], rb[j], float(np.linalg.norm(B[i] - B[j])))
            if (int(i), int(j)) in shared:
                pair_active[k] = False
                continue
            near = min(np.linalg.norm(A[i] - A[j]), np.linalg.norm(B[i] - B[j]))
            if clearance[k] > 0.0 and near <= clearance[k]:
                raise GuardConfigError(
                    f'limits.leg_radius: legs {i + 1} and {j + 1} have anchors {near:.4g} m '
                    f'apart, not more than their clearance {clearance[k]:.4g} m (the book '
                    'assumes d < |A_iA_j|, |B_iB_j|, seed L4577); declare a shared joint or '
                    'reduce the radius'
                )
        if 'leg_interference' not in enabled:
            pair_active[:] = False

        # --- singularity
        L = (
            float(np.sqrt(np.mean(rb**2)))
            if characteristic_length is None
            else _scalar(characteristic_length, 'characteristic_length', minimum=1e-9)
        )
        if L <= 0.0:
            raise GuardConfigError('characteristic_length: the platform points are all at C')
        Jn = np.hstack(
            [legs_home.directions, np.cross(legs_home.platform_arms, legs_home.directions) / L]
        )
        s = np.linalg.svd(Jn, compute_uv=False)
        det_home = float(np.linalg.det(Jn)) * L**3
        if s[-1] <= 1e-12 * s[0]:
            raise GuardConfigError('geometry.home_position: the home pose is singular')
        inv_cond_home = float(s[-1] / s[0])
        sign = (
            float(np.sign(det_home))
            if assembly_sign is None
            else float(np.sign(_scalar(assembly_sign, 'assembly_sign')))
        )
        if sign == 0.0:
            raise GuardConfigError('assembly_sign: must be +1 or -1')
        c_stop = (
            conditioning_stop_fraction * inv_cond_home
            if conditioning_stop is None
            else _scalar(conditioning_stop, 'conditioning_stop', 0.0)
        )
        c_warn = (
            conditioning_warn_fraction * inv_cond_home
            if conditioning_warn is None
            else _scalar(conditioning_warn, 'conditioning_warn', 0.0)
        )
        c_warn = max(c_warn, c_stop)

        # --- statics and actuators
        def limit(value, field):
            if value is None:
                return np.full(N_LEGS, math.inf)
            return _vec(value, field, minimum=0.0)

        f_max = limit(leg_force_max, 'limits.leg_force_max')
        v_max = limit(leg_velocity_max, 'limits.leg_velocity_max')
        a_max = limit(leg_acceleration_max, 'limits.leg_acceleration_max')
        mass = _scalar(mass, 'inertia.mass', minimum=0.0)
        com = _vec(com, 'inertia.com', n=3)
        inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, dtype=float)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise GuardConfigError('inertia.inertia: needs a finite 3x3 matrix')
        gravity = _vec(gravity, 'inertia.gravity', n=3)
        massless = RigidBodyInertia(0.0, np.zeros(3), np.zeros((3, 3)))
        if legs is None:
            legs = LegInertia(massless, massless)
        if not isinstance(legs, (list, tuple)):
            legs = (legs,) * N_LEGS
        if len(legs) != N_LEGS or not all(isinstance(x, LegInertia) for x in legs):
            raise GuardConfigError(f'inertia.leg: give one LegInertia or {N_LEGS} of them')
        bodies = dk.body_table(RigidBodyInertia(mass, com, inertia), massless, tuple(legs))
        wrench = np.zeros(6) if external_wrench is None else _vec(external_wrench, 'wrench', n=6)
        eta = _scalar(brake_fraction, 'brake_fraction', minimum=1e-3)
        if eta > 1.0:
            raise GuardConfigError('brake_fraction: must be in (0, 1]')
        # Bounds for the static-force change bound (kernel.change_bound).
        g_norm = float(np.linalg.norm(gravity))
        F_const = mass * gravity + wrench[:3]
        M_bar = mass * g_norm * float(np.linalg.norm(com)) + float(np.linalg.norm(wrench[3:]))
        force_bound = math.sqrt(float(F_const @ F_const) + (M_bar / L) ** 2)
        gravity_moment = mass * g_norm * float(np.linalg.norm(com)) / L

        # --- per-slot scales, warn and stop bands
        scale = np.ones(kn.K)
        if kind == 'cylinder':
            scale[kn.I_POSITION] = max(wparams[2], 1e-6)
        elif kind == 'box':
            scale[kn.I_POSITION] = max(float(np.min(wparams[3:] - wparams[:3])) / 2.0, 1e-6)
        scale[kn.I_TILT] = tilt_max if math.isfinite(tilt_max) else 1.0
        scale[kn.I_TORSION] = torsion_max if math.isfinite(torsion_max) else 1.0
        scale[kn.I_STROKE : kn.I_BASE_JOINT] = geometry.stroke / 2.0
        scale[kn.I_BASE_JOINT : kn.I_PLATFORM_JOINT] = np.where(
            np.isfinite(base_half), base_half, 1.0
        )
        scale[kn.I_PLATFORM_JOINT : kn.I_PAIR] = np.where(
            np.isfinite(platform_half), platform_half, 1.0
        )
        scale[kn.I_PAIR : kn.I_ASSEMBLY] = np.where(clearance > 0.0, clearance, 0.01)
        scale[kn.I_ASSEMBLY] = float(s[-1])
        scale[kn.I_CONDITIONING] = max(inv_cond_home - c_stop, 1e-9)
        for first, values in (
            (kn.I_STATIC_FORCE, f_max),
            (kn.I_VELOCITY, v_max),
            (kn.I_ACCELERATION, a_max),
            (kn.I_FORCE, f_max),
        ):
            scale[first : first + N_LEGS] = np.where(np.isfinite(values), values, 1.0)
        warn = warn_fraction * scale
        warn[kn.I_CONDITIONING] = c_warn - c_stop

        def bands(spec: Mapping[str, float] | None, field: str) -> np.ndarray:
            out = np.zeros(kn.K)
            for key, value in dict(spec or {}).items():
                slots = [k for k in range(kn.K) if SLOT_CHECK[k] == key]
                if not slots:
                    raise GuardConfigError(f'{field}: unknown check {key!r}')
                out[slots] = _scalar(value, f'{field}.{key}', minimum=0.0)
            return out

        stop = bands(stop_band, 'stop_band')
        measured = bands(measured_stop_band, 'measured_stop_band')

        # --- the kernel's flat vector
        cf = np.zeros(kn.CF_SIZE)

        def put(name, value):
            v = np.asarray(value, dtype=float).reshape(-1)
            cf[kn.OFFSETS[name] : kn.OFFSETS[name] + v.size] = v

        put('A', A)
        put('B', B)
        put('RHO_MIN', geometry.leg_length_min)
        put('RHO_MAX', geometry.leg_length_max)
        put('RB', rb)
        put('BASE_AXIS', base_axes)
        put('PLATFORM_AXIS', platform_axes)
        put('BASE_HALF', base_half)
        put('PLATFORM_HALF', platform_half)
        put('CLEARANCE', np.where(pair_active, clearance, -math.inf))
        put('PAIR_ARM', pair_arm)
        put('WS_KIND', {'none': kn.WS_NONE, 'cylinder': kn.WS_CYLINDER, 'box': kn.WS_BOX}[kind])
        put('WS', wparams)
        put('TILT_MAX', tilt_max)
        put('TORSION_MAX', torsion_max)
        put('CHAR_LENGTH', L)
        put('SIGN', sign)
        put('COND_STOP', c_stop)
        put('MASS', mass)
        put('COM', com)
        put('GRAVITY', gravity)
        put('F_EXT', wrench[:3])
        put('M_EXT', wrench[3:])
        put('INERTIA', inertia)
        put('F_MAX', f_max)
        put('V_MAX', v_max)
        put('A_MAX', a_max)
        put('DYNAMIC', 1.0 if dynamic_force else 0.0)
        put('BRAKE_FRACTION', eta)
        put('STOP', stop)
        put('FORCE_BOUND', force_bound)
        put('GRAVITY_MOMENT', gravity_moment)
        put('GEO', dk.leg_frames(geometry))
        put('BODIES', bodies)

        frozen = {}
        for name, value in (
            ('workspace_params', wparams),
            ('base_half_angle', base_half),
            ('platform_half_angle', platform_half),
            ('base_axes', base_axes),
            ('platform_axes', platform_axes),
            ('leg_radius', radius),
            ('pair_active', pair_active),
            ('com', com),
            ('inertia', inertia),
            ('bodies', bodies),
            ('gravity', gravity),
            ('external_wrench', wrench),
            ('leg_force_max', f_max),
            ('leg_velocity_max', v_max),
            ('leg_acceleration_max', a_max),
            ('warn_band', warn),
            ('stop_band', stop),
            ('measured_stop_band', measured),
            ('slot_scale', scale),
            ('cf', cf),
        ):
            value = np.array(value)
            value.setflags(write=False)
            frozen[name] = value
        known = {f.name for f in dataclasses.fields(GuardConfig)}
        bad = set(params) - known
        if bad:
            raise GuardConfigError(f'unknown guard parameters {sorted(bad)}')
        return GuardConfig(
            geometry=geometry,
            enabled=enabled,
            workspace_kind=kind,
            tilt_max=tilt_max,
            torsion_max=torsion_max,
            characteristic_length=L,
            assembly_sign=sign,
            conditioning_warn=c_warn,
            conditioning_stop=c_stop,
            mass=mass,
            dynamic_force=bool(dynamic_force),
            brake_fraction=eta,
            home_values={
                'inv_condition': inv_cond_home,
                'sigma_min': float(s[-1]),
                'det_inverse_jacobian': det_home,
            },
            enabled_bits=bits,
            **frozen,
            **params,
        )

    # ------------------------------------------------------------------ helpers
    def replace(self, **changes) -> GuardConfig:
        """A copy with validation/runtime parameters changed (not the limits: use ``build``)."""
        allowed = {
            'validation_dt',
            'peak_dt',
            'min_dt',
            'time_tolerance',
            'max_samples',
            'max_duration',
            'path_tolerance',
            'jump_position_tolerance',
            'jump_angle_tolerance',
            'resume_position_tolerance',
            'resume_angle_tolerance',
            'resume_speed_tolerance',
            'resume_rate_tolerance',
            'base_frame_id',
        }
        bad = set(changes) - allowed
        if bad:
            raise GuardConfigError(f'replace: {sorted(bad)} are limits; rebuild the config')
        return dataclasses.replace(self, **changes)

    @property
    def joint_cones_convex(self) -> bool:
        """True if every cone half-angle is ≤ π/2 (convex cones: exact straight-segment test)."""
        return bool(
            np.all(self.base_half_angle <= math.pi / 2)
            and np.all(self.platform_half_angle <= math.pi / 2)
        )
