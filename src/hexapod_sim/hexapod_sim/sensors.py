"""Sensor models of the simulated plant: leg length encoder, rate, force, and an external pose
tracker; no ROS.

Each channel is ``quantise(true + noise)``: seeded Gaussian noise (standard deviation, SI units)
on the analog value, then rounding to the resolution (the encoder/ADC step), so quantisation
also applies to the noise as on a real encoder. A zero standard deviation or a zero resolution
switches that part off; the default ``SensorConfig()`` is ideal (exact values, no random draws).
Draws happen only for channels with noise, in the fixed order length, rate, force, so a run
is reproducible from ``seed`` (``LegSensors.reset`` restarts the sequence).

The rate channel models a velocity measurement (e.g. a motor tachometer or an observer in the
drive) as true rate + noise, not an encoder difference.

Offsets and gains (the machine as built, Merlet §10.3): a length sensor reads
(|A_i B_i| − offset_i) / gain_i, so that |A_i B_i| = gain_i · reading + offset_i (with gain 1:
true length = reported length + offset, DESIGN.md); its rate channel reads rate / gain_i. Noise
and quantisation apply to the reading.

``PoseTracker``: an external measurement of the platform pose, like a laser tracker (Merlet
§10.3: full pose from three reflectors, or position only): the true (p, R) plus seeded Gaussian
noise, p_m = p + σ_p n_p, R_m = exp(σ_θ n_θ) R (n ~ N(0, I₃), the rotation noise about the base
axes), with the covariance that says so (``tracker_covariance``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexapod_kinematics.geometry import N_LEGS, RobotPreset
from hexapod_kinematics.rotations import exp_so3, matrix_to_quaternion

UNKNOWN_VARIANCE = 1e9
"""rad²: the orientation variances a position-only tracker reports (no information; the
convention of robot_localization-style fusion: a valid covariance, ignored in effect). Readers
take an orientation variance that is negative (the sensor_msgs ``-1`` convention) or ≥
``UNMEASURED_VARIANCE`` as "orientation not measured"."""
UNMEASURED_VARIANCE = 1.0
"""rad²: an orientation variance at or above this (σ ≥ 1 rad) carries no usable orientation."""


class SensorConfigError(ValueError):
    """A sensor parameter is invalid; the message names the field."""


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Sensor model parameters (all SI; 0 = ideal for that part).

    length_resolution : m, encoder quantum (Merlet L3316: 1/100 mm on the left hand).
    length_noise_std : m.
    rate_resolution, rate_noise_std : m/s.
    force_resolution, force_noise_std : N (force sensor in each leg, Merlet §8.4).
    seed : int, seed of ``numpy.random.default_rng``.
    """

    length_resolution: float = 0.0
    length_noise_std: float = 0.0
    rate_resolution: float = 0.0
    rate_noise_std: float = 0.0
    force_resolution: float = 0.0
    force_noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if field.name == 'seed':
                if not isinstance(self.seed, int | np.integer) or self.seed < 0:
                    raise SensorConfigError(f'sensors.seed: a non-negative int, got {self.seed!r}')
                continue
            value = getattr(self, field.name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise SensorConfigError(f'sensors.{field.name}: not a number: {value!r}') from None
            if not math.isfinite(x) or x < 0.0:
                raise SensorConfigError(f'sensors.{field.name}: must be finite and >= 0, got {x}')
            object.__setattr__(self, field.name, x)

    @property
    def ideal(self) -> bool:
        """True when every channel returns the exact value."""
        return all(
            getattr(self, f.name) == 0.0 for f in dataclasses.fields(self) if f.name != 'seed'
        )

    @classmethod
    def from_preset(cls, preset: RobotPreset, seed: int = 0) -> SensorConfig:
        """The preset's ``sensors`` section: ``length_resolution`` (m) as the encoder quantum,
        ``force_accuracy`` (N) as the force noise standard deviation; optional keys with the
        field names above override."""
        s = dict(preset.sensors)
        values = {f.name: s[f.name] for f in dataclasses.fields(cls) if f.name in s}
        if 'force_noise_std' not in values and 'force_accuracy' in s:
            values['force_noise_std'] = s['force_accuracy']
        values.setdefault('seed', seed)
        return cls(**values)


def _quantise(x: np.ndarray, resolution: float) -> None:
    if resolution > 0.0:
        np.multiply(np.round(x / resolution), resolution, out=x)


class LegSensors:
    """Applies a ``SensorConfig`` to true leg values; owns the seeded random generator.

    ``leg_offsets`` (6,) m and ``sensor_gains`` (6,) > 0: the sensors' offsets and gains (module
    docstring; default 0 and 1, readings = lengths).
    """

    def __init__(
        self,
        config: SensorConfig | None = None,
        leg_offsets: np.ndarray | None = None,
        sensor_gains: np.ndarray | None = None,
    ) -> None:
        self.config = SensorConfig() if config is None else config
        self._offsets = np.zeros(N_LEGS) if leg_offsets is None else np.array(leg_offsets, float)
        self._gains = np.ones(N_LEGS) if sensor_gains is None else np.array(sensor_gains, float)
        if self._offsets.shape != (N_LEGS,) or self._gains.shape != (N_LEGS,):
            raise SensorConfigError(f'leg offsets and gains need {N_LEGS} values each')
        if not (np.all(np.isfinite(self._offsets)) and np.all(self._gains > 0.0)):
            raise SensorConfigError('leg offsets must be finite and gains > 0')
        self._identity = bool(np.all(self._offsets == 0.0) and np.all(self._gains == 1.0))
        self._ideal = self.config.ideal
        self._rng = np.random.default_rng(self.config.seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the noise sequence (from ``seed``, default the config's)."""
        self._rng = np.random.default_rng(self.config.seed if seed is None else seed)

    def measure(
        self, lengths: np.ndarray, rates: np.ndarray, forces: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """((6,) m, (6,) m/s, (6,) N) measured from the true values (new arrays)."""
        c = self.config
        if not self._identity:
            lengths = (np.asarray(lengths, dtype=float) - self._offsets) / self._gains
            rates = np.asarray(rates, dtype=float) / self._gains
        if self._ideal:
            return (
                np.array(lengths, dtype=float),
                np.array(rates, dtype=float),
                np.array(forces, dtype=float),
            )
        out = []
        for x, std, res in (
            (lengths, c.length_noise_std, c.length_resolution),
            (rates, c.rate_noise_std, c.rate_resolution),
            (forces, c.force_noise_std, c.force_resolution),
        ):
            y = np.array(x, dtype=float)
            if y.shape != (N_LEGS,):
                raise ValueError(f'sensor input must have shape ({N_LEGS},), got {y.shape}')
            if std > 0.0:
                y += std * self._rng.standard_normal(N_LEGS)
            _quantise(y, res)
            out.append(y)
        return out[0], out[1], out[2]


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """The simulated pose tracker (SI units; ``rate`` 0 switches it off).

    rate : Hz, samples per second (a whole number of plant ticks apart, see ``every``).
    noise_position : m, standard deviation of each position coordinate.
    noise_orientation : rad, standard deviation of each component of the rotation noise.
    position_only : a tracker without orientation (one reflector): the message carries the
        identity quaternion and ``UNKNOWN_VARIANCE`` on the orientation diagonal.
    seed : int, seed of its ``numpy.random.default_rng`` (independent of the leg sensors').
    """

    rate: float = 0.0
    noise_position: float = 0.0
    noise_orientation: float = 0.0
    position_only: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ('rate', 'noise_position', 'noise_orientation'):
            value = getattr(self, name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise SensorConfigError(f'plant.tracker.{name}: not a number: {value!r}') from None
            if not math.isfinite(x) or x < 0.0:
                raise SensorConfigError(f'plant.tracker.{name}: must be finite and >= 0, got {x}')
            object.__setattr__(self, name, x)
        if not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise SensorConfigError(f'plant.tracker.seed: a non-negative int, got {self.seed!r}')

    @property
    def enabled(self) -> bool:
        return self.rate > 0.0

    def every(self, tick_period_ns: int) -> int:
        """Ticks between two samples: ``rate`` must divide the tick rate into whole ticks."""
        ticks = 1e9 / (self.rate * tick_period_ns)
        n = round(ticks)
        if n < 1 or abs(ticks - n) > 1e-6 * ticks:
            raise SensorConfigError(
                f'plant.tracker.rate = {self.rate:g} Hz must divide the tick rate '
                f'{1e9 / tick_period_ns:g} Hz into a whole number of ticks'
            )
        return n


def tracker_covariance(config: TrackerConfig) -> np.ndarray:
    """(36,) the 6x6 covariance of a tracker sample, row-major over (x, y, z, rotation about
    x, y, z), as ``geometry_msgs/PoseWithCovariance`` orders it: diagonal, the configured
    variances (orientation ``UNKNOWN_VARIANCE`` when ``position_only``)."""
    c = config
    var_r = UNKNOWN_VARIANCE if c.position_only else c.noise_orientation**2
    return np.diag([c.noise_position**2] * 3 + [var_r] * 3).ravel()


def orientation_measured(covariance) -> bool:
    """Does a ``PoseWithCovariance`` covariance (36,) say the orientation was measured? No when an
    orientation variance is negative (unknown), non-finite or ≥ ``UNMEASURED_VARIANCE``."""
    diag = np.asarray(covariance, dtype=float).reshape(6, 6).diagonal()[3:]
    return bool(np.all(np.isfinite(diag)) and np.all(diag >= 0.0)
                and np.all(diag < UNMEASURED_VARIANCE))  # fmt: skip


class PoseTracker:
    """Samples of the true platform pose through a ``TrackerConfig``.

    ``measure(p, R)`` returns (43,): position (3,) m, quaternion (x, y, z, w), covariance (36,),
    the layout of ``geometry_msgs/PoseWithCovariance``. Draws: 3 position normals then 3
    orientation normals, each only when its standard deviation is > 0 (reproducible from
    ``seed``; ``reset`` restarts the sequence).
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self._out = np.zeros(43)
        self._out[7:] = tracker_covariance(config)
        self._rng = np.random.default_rng(config.seed)

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.config.seed)

    def measure(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(43,) one sample at the true pose (p (3,) m, R (3, 3)), base frame (a new array)."""
        c = self.config
        out = self._out
        out[:3] = p
        if c.noise_position > 0.0:
            out[:3] += c.noise_position * self._rng.standard_normal(3)
        if c.position_only:
            out[3:7] = (0.0, 0.0, 0.0, 1.0)
        else:
            if c.noise_orientation > 0.0:
                R = exp_so3(c.noise_orientation * self._rng.standard_normal(3)) @ R
            out[3:7] = matrix_to_quaternion(R)
        return out.copy()
