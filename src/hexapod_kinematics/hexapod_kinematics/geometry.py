"""The frozen description of one 6-UPS robot: anchors, limits, inertias, from a preset.

A preset is data (``config/robots/*.yaml``, SI units). ``load_preset`` validates it and every
failure names the field, because an opaque or silently wrong geometry is what users of the peers
complain about most (reference/peers.md §1.1, PI_ROS_Driver issue #3).

Conventions (DESIGN.md, "Units and frames"): leg i joins A_i (``base_points[i]``, base frame) to
B_i (``platform_points[i]``, platform frame); a pose ``(p, R)`` maps platform coordinates to
base coordinates, x_base = p + R x_platform; p is the position of the platform frame origin C.

Leg sensors (Merlet §10.3, the 42/48-parameter calibration model): leg i's length sensor reports
ρ_i^m, and the length |A_i B_i| is ``sensor_gains[i] · ρ_i^m + leg_offsets[i]`` (metres; with
gain 1, "true length = reported length + offset", the DESIGN.md contract). The nominal model has
offsets 0 and gains 1, so reported = geometric length; a calibrated preset carries the identified
values in ``geometry.leg_offsets`` / ``geometry.sensor_gains``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hexapod_kinematics.rotations import euler_zxz_to_matrix

N_LEGS = 6
LEG_NAMES = tuple(f'leg_{i}' for i in range(1, N_LEGS + 1))
"""Joint names of the legs on every topic (``legs/joint_states`` and friends)."""

DEFAULT_PRESET = 'inria_left_hand'
"""The robot every node and tool uses unless told otherwise (``robot.preset``)."""

MIN_ANCHOR_SEPARATION = 1e-4
"""Two anchor points closer than this (metres) coincide, unless the preset declares it."""


class PresetError(ValueError):
    """A robot preset or a geometry parameter is malformed; the message names the field."""


def _as_points(value: Any, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PresetError(f'{field}: not a list of numbers ({exc})') from None
    if arr.size != 3 * N_LEGS:
        raise PresetError(
            f'{field}: needs {N_LEGS} points of 3 coordinates (18 numbers), got {arr.size} numbers'
        )
    arr = arr.reshape(N_LEGS, 3)
    if not np.all(np.isfinite(arr)):
        raise PresetError(f'{field}: contains NaN or Inf')
    return arr


def _as_vector(value: Any, field: str, n: int = N_LEGS, positive: bool = False) -> np.ndarray:
    """A scalar (broadcast) or a list of ``n`` finite floats."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PresetError(f'{field}: not a number or list of numbers ({exc})') from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise PresetError(f'{field}: needs {n} values, got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise PresetError(f'{field}: contains NaN or Inf')
    if positive and np.any(arr <= 0.0):
        raise PresetError(f'{field}: every value must be > 0, got {arr.tolist()}')
    return arr


def _as_float(value: Any, field: str, minimum: float | None = None) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PresetError(f'{field}: not a number: {value!r}') from None
    if not math.isfinite(x):
        raise PresetError(f'{field}: must be finite, got {x}')
    if minimum is not None and x < minimum:
        raise PresetError(f'{field}: must be >= {minimum}, got {x}')
    return x


def _check_distinct(points: np.ndarray, field: str, allowed_pairs: set[tuple[int, int]]) -> None:
    for i in range(N_LEGS):
        for j in range(i + 1, N_LEGS):
            if (i, j) in allowed_pairs:
                continue
            if np.linalg.norm(points[i] - points[j]) < MIN_ANCHOR_SEPARATION:
                raise PresetError(
                    f'{field}: points {i + 1} and {j + 1} coincide '
                    f'({points[i].tolist()}); declare them in '
                    f'geometry.shared_{field.split(".")[-1]} '
                    'if the architecture really shares a joint'
                )


@dataclasses.dataclass(frozen=True, eq=False)
class HexapodGeometry:
    """Anchor points and leg-length limits: what every kinematics computation needs.

    Attributes
    ----------
    base_points : (6, 3) float, metres, base frame. A_i, the base U-joint centres.
    platform_points : (6, 3) float, metres, platform frame. B_i, the platform S-joint centres.
    leg_length_min, leg_length_max : (6,) float, metres. Length |A_i B_i| limits.
    home_position : (3,) float, metres. Position of C at the home pose.
    home_rotation : (3, 3) float. Orientation at the home pose (platform to base).
    leg_offsets : (6,) float, metres. Leg length when the sensor reads 0 (default 0).
    sensor_gains : (6,) float, > 0, dimensionless. Length per unit of reading (default 1):
        |A_i B_i| = sensor_gains[i] · reading_i + leg_offsets[i] (module docstring).
    """

    base_points: np.ndarray
    platform_points: np.ndarray
    leg_length_min: np.ndarray
    leg_length_max: np.ndarray
    home_position: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    home_rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    shared_base_points: tuple[tuple[int, int], ...] = ()
    shared_platform_points: tuple[tuple[int, int], ...] = ()
    leg_offsets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(N_LEGS))
    sensor_gains: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(N_LEGS))

    def __post_init__(self) -> None:
        A = _as_points(self.base_points, 'geometry.base_points')
        B = _as_points(self.platform_points, 'geometry.platform_points')
        lo = _as_vector(self.leg_length_min, 'limits.leg_length_min', positive=True)
        hi = _as_vector(self.leg_length_max, 'limits.leg_length_max', positive=True)
        bad = np.nonzero(lo >= hi)[0]
        if bad.size:
            i = int(bad[0])
            raise PresetError(
                f'limits.leg_length_min[{i}] = {lo[i]} must be < '
                f'limits.leg_length_max[{i}] = {hi[i]}'
            )
        _check_distinct(A, 'geometry.base_points', set(self.shared_base_points))
        _check_distinct(B, 'geometry.platform_points', set(self.shared_platform_points))
        p = _as_vector(self.home_position, 'geometry.home_position', n=3)
        R = np.asarray(self.home_rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
            raise PresetError('geometry.home_orientation: not a rotation')
        offsets = _as_vector(self.leg_offsets, 'geometry.leg_offsets')
        gains = _as_vector(self.sensor_gains, 'geometry.sensor_gains', positive=True)
        object.__setattr__(
            self, '_identity_sensors', bool(np.all(offsets == 0.0) and np.all(gains == 1.0))
        )
        for name, value in (
            ('base_points', A),
            ('platform_points', B),
            ('leg_length_min', lo),
            ('leg_length_max', hi),
            ('home_position', p),
            ('home_rotation', R),
            ('leg_offsets', offsets),
            ('sensor_gains', gains),
        ):
            value = np.array(value, dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def stroke(self) -> np.ndarray:
        """(6,) float, metres: leg_length_max − leg_length_min."""
        return self.leg_length_max - self.leg_length_min

    @property
    def reach(self) -> float:
        """float, metres: no reachable pose puts the platform origin farther than this from the
        base origin (p = A_i + leg_i − R B_i, so |p| <= max|A_i| + max leg_length_max +
        max|B_i|). A bound for refusing absurd commands, not the workspace."""
        return float(
            np.max(np.linalg.norm(self.base_points, axis=1))
            + np.max(self.leg_length_max)
            + np.max(np.linalg.norm(self.platform_points, axis=1))
        )

    @property
    def identity_sensors(self) -> bool:
        """True when readings are lengths (offsets 0, gains 1): the conversions are no-ops."""
        return self._identity_sensors

    def lengths_from_readings(self, readings, out: np.ndarray | None = None) -> np.ndarray:
        """(6,) m: leg lengths |A_i B_i| from sensor readings (6,) (gain · reading + offset)."""
        out = np.empty(N_LEGS) if out is None else out
        np.multiply(readings, self.sensor_gains, out=out)
        return np.add(out, self.leg_offsets, out=out)

    def rates_from_readings(self, rates, out: np.ndarray | None = None) -> np.ndarray:
        """(6,) m/s: leg rates from the sensors' rates (6,) (gain · rate)."""
        out = np.empty(N_LEGS) if out is None else out
        return np.multiply(rates, self.sensor_gains, out=out)

    def readings_from_lengths(self, lengths, out: np.ndarray | None = None) -> np.ndarray:
        """(6,) what the sensors read at leg lengths (6,) m: (length − offset) / gain."""
        out = np.empty(N_LEGS) if out is None else out
        np.subtract(lengths, self.leg_offsets, out=out)
        return np.divide(out, self.sensor_gains, out=out)

    def readings_from_rates(self, rates, out: np.ndarray | None = None) -> np.ndarray:
        """(6,) the sensors' rates at leg rates (6,) m/s: rate / gain."""
        out = np.empty(N_LEGS) if out is None else out
        return np.divide(rates, self.sensor_gains, out=out)

    def with_limits(self, leg_length_min, leg_length_max) -> HexapodGeometry:
        """The same anchors with other leg-length limits."""
        return dataclasses.replace(
            self, leg_length_min=leg_length_min, leg_length_max=leg_length_max
        )


@dataclasses.dataclass(frozen=True)
class RigidBodyInertia:
    """Mass (kg), centre of mass (3,) m in the body frame, inertia (3, 3) kg·m² about the COM."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def from_mapping(data: Mapping | None, field: str) -> RigidBodyInertia:
        data = dict(data or {})
        mass = _as_float(data.get('mass', 0.0), f'{field}.mass', minimum=0.0)
        com = _as_vector(data.get('com', [0.0, 0.0, 0.0]), f'{field}.com', n=3)
        raw = data.get('inertia', [0.0, 0.0, 0.0])
        arr = np.asarray(raw, dtype=float)
        if arr.size == 3:
            arr = np.diag(arr)
        elif arr.size == 9:
            arr = arr.reshape(3, 3)
        else:
            raise PresetError(f'{field}.inertia: give 3 principal values or a 3x3 matrix')
        if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, atol=1e-12):
            raise PresetError(f'{field}.inertia: must be a finite symmetric matrix')
        if np.min(np.linalg.eigvalsh(arr)) < -1e-12:
            raise PresetError(f'{field}.inertia: must be positive semidefinite')
        return RigidBodyInertia(mass, com, arr)

    def with_mass(self, mass: float, com=None) -> RigidBodyInertia:
        """The same body with another ``mass`` (kg) and optionally ``com`` (3,) m: the rotational
        inertia scales with the mass ratio (a point mass if this body has no mass)."""
        mass = _as_float(mass, 'mass', minimum=0.0)
        com = self.com if com is None else _as_vector(com, 'com', n=3)
        inertia = self.inertia * (mass / self.mass) if self.mass > 0.0 else np.zeros((3, 3))
        return RigidBodyInertia(mass, np.array(com, dtype=float), inertia)


@dataclasses.dataclass(frozen=True)
class LegInertia:
    """One leg as two bodies: the cylinder turns with the U joint, the rod slides in it.

    ``cylinder.com`` is measured from A_i along the leg axis (leg frame: z along A→B),
    ``rod.com`` from B_i back toward A_i (leg frame, so a rod COM below B has z < 0).
    """

    cylinder: RigidBodyInertia
    rod: RigidBodyInertia


@dataclasses.dataclass(frozen=True)
class RobotPreset:
    """Everything a preset file holds. Geometry: all nodes; the rest: plant, controller, guard."""

    name: str
    description: str
    source: str
    geometry: HexapodGeometry
    limits: dict[str, Any]
    workspace: dict[str, Any]
    platform: RigidBodyInertia
    payload: RigidBodyInertia
    leg: LegInertia
    gravity: np.ndarray
    actuator: dict[str, Any]
    sensors: dict[str, Any]
    raw: dict[str, Any]


def _home_rotation(geometry: Mapping, field: str) -> np.ndarray:
    angles = geometry.get('home_orientation_zxz', [0.0, 0.0, 0.0])
    psi, theta, phi = _as_vector(angles, f'{field}.home_orientation_zxz', n=3)
    return euler_zxz_to_matrix(psi, theta, phi)


def _pairs(value: Any, field: str) -> tuple[tuple[int, int], ...]:
    """1-based index pairs from YAML, returned 0-based."""
    out = []
    for item in value or []:
        if len(item) != 2:
            raise PresetError(f'{field}: each entry is a pair of leg numbers, got {item!r}')
        i, j = sorted(int(k) - 1 for k in item)
        if not (0 <= i < j < N_LEGS):
            raise PresetError(f'{field}: leg numbers are 1..6, got {item!r}')
        out.append((i, j))
    return tuple(out)


def geometry_from_mapping(data: Mapping) -> HexapodGeometry:
    """Build and validate the geometry from a preset's ``geometry`` and ``limits`` sections."""
    if not isinstance(data, Mapping):
        raise PresetError('preset: top level must be a mapping')
    geometry = data.get('geometry')
    limits = data.get('limits')
    if not isinstance(geometry, Mapping):
        raise PresetError('geometry: missing section')
    if not isinstance(limits, Mapping):
        raise PresetError('limits: missing section')
    for key in ('base_points', 'platform_points'):
        if key not in geometry:
            raise PresetError(f'geometry.{key}: missing')
    for key in ('leg_length_min', 'leg_length_max'):
        if key not in limits:
            raise PresetError(f'limits.{key}: missing')
    return HexapodGeometry(
        base_points=geometry['base_points'],
        platform_points=geometry['platform_points'],
        leg_length_min=limits['leg_length_min'],
        leg_length_max=limits['leg_length_max'],
        home_position=geometry.get('home_position', [0.0, 0.0, 0.0]),
        home_rotation=_home_rotation(geometry, 'geometry'),
        shared_base_points=_pairs(
            geometry.get('shared_base_points'), 'geometry.shared_base_points'
        ),
        shared_platform_points=_pairs(
            geometry.get('shared_platform_points'), 'geometry.shared_platform_points'
        ),
        leg_offsets=geometry.get('leg_offsets', 0.0),
        sensor_gains=geometry.get('sensor_gains', 1.0),
    )


def check_home_inside_limits(geometry: HexapodGeometry) -> None:
    """Raise ``PresetError`` if a leg is outside its limits at the home pose."""
    from hexapod_kinematics.inverse_kinematics import leg_lengths

    rho = leg_lengths(geometry, geometry.home_position, geometry.home_rotation)
    for i in range(N_LEGS):
        if not (geometry.leg_length_min[i] <= rho[i] <= geometry.leg_length_max[i]):
            raise PresetError(
                f'geometry.home_position: leg {i + 1} is {rho[i]:.6f} m at the home pose, outside '
                f'limits [{geometry.leg_length_min[i]:.6f}, {geometry.leg_length_max[i]:.6f}] m'
            )


def preset_from_mapping(data: Mapping) -> RobotPreset:
    """Validate a whole preset mapping (already parsed YAML)."""
    geometry = geometry_from_mapping(data)
    check_home_inside_limits(geometry)
    limits = dict(data['limits'])
    for key in ('leg_velocity_max', 'leg_acceleration_max', 'leg_force_max'):
        if key in limits:
            limits[key] = _as_vector(limits[key], f'limits.{key}', positive=True)
    for key in ('base_joint_half_angle', 'platform_joint_half_angle', 'leg_radius'):
        if key in limits:
            limits[key] = _as_float(limits[key], f'limits.{key}', minimum=0.0)
    inertia = data.get('inertia') or {}
    if not isinstance(inertia, Mapping):
        raise PresetError('inertia: must be a mapping')
    leg = inertia.get('leg') or {}
    gravity = _as_vector(inertia.get('gravity', [0.0, 0.0, -9.81]), 'inertia.gravity', n=3)
    return RobotPreset(
        name=str(data.get('name', 'unnamed')),
        description=str(data.get('description', '')),
        source=str(data.get('source', '')),
        geometry=geometry,
        limits=limits,
        workspace=dict(data.get('workspace') or {}),
        platform=RigidBodyInertia.from_mapping(inertia.get('platform'), 'inertia.platform'),
        payload=RigidBodyInertia.from_mapping(inertia.get('payload'), 'inertia.payload'),
        leg=LegInertia(
            cylinder=RigidBodyInertia.from_mapping(leg.get('cylinder'), 'inertia.leg.cylinder'),
            rod=RigidBodyInertia.from_mapping(leg.get('rod'), 'inertia.leg.rod'),
        ),
        gravity=gravity,
        actuator=dict(data.get('actuator') or {}),
        sensors=dict(data.get('sensors') or {}),
        raw=dict(data),
    )


def repository_config_dir() -> Path | None:
    """``<repo>/config`` when running from a source checkout (editable install), else None."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / 'config' / 'robots'
        if candidate.is_dir():
            return candidate.parent
    return None


AMENT_PACKAGES = Path('share', 'ament_index', 'resource_index', 'packages')


def installed_share_dir(package: str) -> Path | None:
    """``<prefix>/share/<package>`` of the first ``$AMENT_PREFIX_PATH`` prefix whose ament index
    registers ``package`` (the rule ``ament_index_python`` applies; read here without importing
    it, so the model of the machine needs no ROS), else None."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (Path(prefix) / AMENT_PACKAGES / package).is_file():
            return Path(prefix) / 'share' / package
    return None


def find_config_file(name: str, subdir: str = '') -> Path:
    """Resolve a config file: an existing path; ``$HEXAPOD_CONFIG_DIR``; the source checkout's
    ``config/``; the installed share directory of hexapod_kinematics (colcon/ROS installs).

    ``name`` may omit the ``.yaml`` suffix (``inria_left_hand`` → ``robots/inria_left_hand.yaml``
    with ``subdir='robots'``).
    """
    candidates = [Path(name)]
    filename = name if name.endswith(('.yaml', '.yml')) else f'{name}.yaml'
    roots: list[Path] = []
    if os.environ.get('HEXAPOD_CONFIG_DIR'):
        roots.append(Path(os.environ['HEXAPOD_CONFIG_DIR']))
    repo = repository_config_dir()
    if repo is not None:
        roots.append(repo)
    share = installed_share_dir('hexapod_kinematics')
    if share is not None:
        roots.append(share / 'config')
    for root in roots:
        candidates.append(root / subdir / filename)
    for c in candidates:
        if c.is_file():
            return c
    tried = ', '.join(str(c) for c in candidates)
    raise PresetError(f'config file {name!r} not found (tried {tried})')


def load_preset(name_or_path: str | os.PathLike) -> RobotPreset:
    """Load and validate ``config/robots/<name>.yaml`` (or a path)."""
    path = find_config_file(str(name_or_path), 'robots')
    with open(path, encoding='utf-8') as f:
        try:
            data = yaml.safe_load(f)
        except yaml.YAMLError as exc:
            raise PresetError(f'{path}: not valid YAML ({exc})') from None
    try:
        return preset_from_mapping(data)
    except PresetError as exc:
        raise PresetError(f'{path}: {exc}') from None
