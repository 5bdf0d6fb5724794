"""Leg sensor models of the simulated plant: length encoder, rate, force; no ROS.

Each channel is ``quantise(true + noise)``: seeded Gaussian noise (standard deviation, SI units)
on the analog value, then rounding to the resolution (the encoder/ADC step), so quantisation
also applies to the noise as on a real encoder. A zero standard deviation or a zero resolution
switches that part off; the default ``SensorConfig()`` is ideal (exact values, no random draws).
Draws happen only for channels with noise, in the fixed order length, rate, force, so a run
is reproducible from ``seed`` (``LegSensors.reset`` restarts the sequence).

The rate channel models a velocity measurement (e.g. a motor tachometer or an observer in the
drive) as true rate + noise, not an encoder difference.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexapod_kinematics.geometry import N_LEGS, RobotPreset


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
    """Applies a ``SensorConfig`` to true leg values; owns the seeded random generator."""

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = SensorConfig() if config is None else config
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
