"""The machine as built: a seeded perturbation of a preset's geometry (for tests and demos), and
preset files (``config/robots/*.yaml`` schema) for a perturbed or a calibrated geometry.

Every preset written here loads with ``hexapod_kinematics.geometry.load_preset``, so any node
takes it as ``robot.preset`` (a path) and the plant as ``plant.true.preset``. The geometry
section carries the anchors and the leg sensors' ``leg_offsets`` (m) and ``sensor_gains``
(|A_i B_i| = gain · reading + offset).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hexapod_kinematics.geometry import (
    N_LEGS,
    HexapodGeometry,
    RobotPreset,
    check_home_inside_limits,
    load_preset,
)

JOINT_AMPLITUDE = 5e-4
"""m: the default perturbation of every joint-centre coordinate (±0.5 mm, uniform)."""
OFFSET_AMPLITUDE = 1e-3
"""m: the default leg-offset perturbation (±1 mm, uniform)."""


def perturbed_geometry(
    geometry: HexapodGeometry,
    seed: int,
    joint_amplitude: float = JOINT_AMPLITUDE,
    offset_amplitude: float = OFFSET_AMPLITUDE,
    gain_amplitude: float = 0.0,
) -> HexapodGeometry:
    """``geometry`` with every coordinate of A_i and B_i moved by U(±joint_amplitude) m, the
    leg offsets by U(±offset_amplitude) m and the sensor gains scaled by 1 + U(±gain_amplitude),
    from ``numpy.random.default_rng(seed)`` (draws in that order, all of them always)."""
    for name, value in (
        ('joint_amplitude', joint_amplitude),
        ('offset_amplitude', offset_amplitude),
        ('gain_amplitude', gain_amplitude),
    ):
        if not (np.isfinite(value) and value >= 0.0):
            raise ValueError(f'{name}: must be finite and >= 0, got {value!r}')
    if gain_amplitude >= 1.0:
        raise ValueError(f'gain_amplitude: must be < 1, got {gain_amplitude}')
    rng = np.random.default_rng(seed)
    dA = rng.uniform(-joint_amplitude, joint_amplitude, (N_LEGS, 3))
    dB = rng.uniform(-joint_amplitude, joint_amplitude, (N_LEGS, 3))
    do = rng.uniform(-offset_amplitude, offset_amplitude, N_LEGS)
    dg = rng.uniform(-gain_amplitude, gain_amplitude, N_LEGS)
    true = dataclasses.replace(
        geometry,
        base_points=geometry.base_points + dA,
        platform_points=geometry.platform_points + dB,
        leg_offsets=geometry.leg_offsets + do,
        sensor_gains=geometry.sensor_gains * (1.0 + dg),
    )
    check_home_inside_limits(true)
    return true


def true_machine_parameters(geometry: HexapodGeometry) -> dict[str, list[float]]:
    """The plant's ``plant.true.*`` parameters (the DESIGN.md contract) for ``geometry``."""
    return {
        'plant.true.base_points': geometry.base_points.ravel().tolist(),
        'plant.true.platform_points': geometry.platform_points.ravel().tolist(),
        'plant.true.leg_offsets': geometry.leg_offsets.tolist(),
        'plant.true.sensor_gains': geometry.sensor_gains.tolist(),
    }


def geometry_section(base: Mapping[str, Any], geometry: HexapodGeometry) -> dict[str, Any]:
    """A preset's ``geometry`` mapping ``base`` with the anchors, offsets and gains of
    ``geometry`` (full float precision)."""
    out = dict(base)
    out['base_points'] = [[float(c) for c in row] for row in geometry.base_points]
    out['platform_points'] = [[float(c) for c in row] for row in geometry.platform_points]
    out['leg_offsets'] = [float(x) for x in geometry.leg_offsets]
    out['sensor_gains'] = [float(x) for x in geometry.sensor_gains]
    return out


def write_preset(
    path: str | Path,
    preset: RobotPreset,
    geometry: HexapodGeometry,
    *,
    name: str,
    description: str,
    header: str,
    extra: Mapping[str, Any] | None = None,
) -> RobotPreset:
    """Write ``preset`` with ``geometry`` (and ``name``, ``description``, optional extra top-level
    sections) to ``path`` as a preset YAML with a comment ``header``; returns it loaded back
    (so a file that does not load is never left unnoticed)."""
    data = copy.deepcopy(dict(preset.raw))
    data['name'] = name
    data['description'] = description
    data['geometry'] = geometry_section(data.get('geometry') or {}, geometry)
    for key, value in (extra or {}).items():
        data[key] = value
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(
        data, sort_keys=False, default_flow_style=None, width=99, allow_unicode=True
    )
    comment = ''.join(f'# {line}'.rstrip() + '\n' for line in header.splitlines())
    path.write_text(comment + text, encoding='utf-8')
    return load_preset(path)


def write_perturbed_preset(
    path: str | Path,
    preset: RobotPreset,
    seed: int,
    joint_amplitude: float = JOINT_AMPLITUDE,
    offset_amplitude: float = OFFSET_AMPLITUDE,
    gain_amplitude: float = 0.0,
) -> RobotPreset:
    """A preset file of ``preset`` perturbed by ``perturbed_geometry``: the machine as built,
    for ``plant.true.preset`` (and as the truth the calibration is checked against)."""
    true = perturbed_geometry(preset.geometry, seed, joint_amplitude, offset_amplitude,
                              gain_amplitude)  # fmt: skip
    what = (
        f'{preset.name} as built: seed {seed}, joint centres ±{joint_amplitude * 1e3:g} mm, '
        f'leg offsets ±{offset_amplitude * 1e3:g} mm, gains ±{gain_amplitude:g} (uniform)'
    )
    return write_preset(
        path,
        preset,
        true,
        name=f'{preset.name}_as_built_seed{seed}',
        description=what,
        header=f'{what}.\nWritten by perturb-preset (hexapod_sim.calibration.machine); schema: '
        'config/robots/*.yaml.',
        extra={'perturbation': {
            'nominal': preset.name, 'seed': int(seed), 'joint_amplitude': joint_amplitude,
            'offset_amplitude': offset_amplitude, 'gain_amplitude': gain_amplitude,
        }},
    )  # fmt: skip
