"""The plant node's parameters: declared with descriptors and units, read once into its cores
(``scheduler.TimingConfig``, ``plant.PlantConfig``, the machine as built, ``TrackerConfig``)."""

from __future__ import annotations

import dataclasses

import numpy as np
from rclpy.node import Node

from hexapod_kinematics.geometry import (
    PresetError,
    RobotPreset,
    check_home_inside_limits,
    load_preset,
)
from hexapod_kinematics.realtime import RealtimeSettings
from hexapod_kinematics.ros.params import ConfigError, declare, declare_int_list
from hexapod_kinematics.rotations import euler_zxz_to_matrix
from hexapod_sim.plant import INTEGRATORS, PlantConfig
from hexapod_sim.scheduler import TimingConfig
from hexapod_sim.sensors import SensorConfig, SensorConfigError, TrackerConfig

COMPRESSIONS = ('zstd', 'lz4', 'none')


def _ns(node: Node, name: str, default: float, description: str, low: float, high: float) -> int:
    """A duration parameter in s, returned in integer ns."""
    return round(1e9 * declare(node, name, default, description, low, high))


def declare_timing(node: Node, mode: str, period_ns: int, recording: bool) -> TimingConfig:
    """``timing.*`` (and ``plant.command_timeout`` is in ``declare_outputs``)."""
    warmup_s = declare(
        node,
        'timing.warmup',
        0.1,
        'realtime: the first s (sim) run in lockstep, not counted, so every node pays its '
        'first-call costs (compiled-kernel loads) before the deadlines start',
        0.0,
        60.0,
    )
    return TimingConfig(
        mode=mode,
        period_ns=period_ns,
        duration_ns=_ns(
            node, 'timing.duration', 0.0, 'simulated time to run, s (0: until stopped)', 0.0, 1e7
        ),
        lockstep_timeout_ns=_ns(
            node,
            'timing.lockstep_timeout',
            0.5,
            'lockstep: wall time to wait for a command before holding, s',
            1e-4,
            60.0,
        ),
        busy_wait_ns=_ns(
            node,
            'timing.busy_wait',
            1e-3,
            'realtime: poll this long before each tick (sleep before), s; none with '
            'SCHED_FIFO in effect (the kernel throttles a polling FIFO thread)',
            0.0,
            1.0,
        ),
        warmup_ticks=round(warmup_s * 1e9 / period_ns),
        pace_ticks=round(
            1e9
            * declare(
                node,
                'timing.pace_timeout',
                0.005,
                'realtime: while the last measurement is unanswered, later ticks are integrated '
                'but not published, for at most this long, s (sim; 0: publish every tick)',
                0.0,
                1.0,
            )
            / period_ns
        ),
        clock_after_answer=declare(
            node,
            'timing.clock_after_answer',
            True,
            'realtime: publish /clock t_k once tick k is answered (or at its deadline) instead of '
            'before the measurement',
        ),
        start_timeout_ns=_ns(
            node,
            'timing.start_timeout',
            120.0,
            'wall time to wait for the first command before starting anyway, s',
            0.0,
            1e5,
        ),
        recording=recording,
    )


def declare_realtime(node: Node) -> RealtimeSettings:
    """``timing.realtime_priority``, ``timing.cpu_affinity``, ``timing.lock_memory``: the loop
    thread's scheduling (``hexapod_kinematics.realtime``; refused settings are warnings)."""
    try:
        return RealtimeSettings(
            priority=declare(
                node,
                'timing.realtime_priority',
                0,
                'SCHED_FIFO priority of the loop thread, 1-98 (0: normal scheduling; needs '
                'CAP_SYS_NICE, else a warning)',
                0,
                98,
            ),
            cpus=tuple(
                declare_int_list(
                    node,
                    'timing.cpu_affinity',
                    'cores the loop thread may run on (unset: as the process)',
                )
            ),
            lock_memory=declare(
                node,
                'timing.lock_memory',
                False,
                'mlockall the process memory (no page faults on the loop; needs RLIMIT_MEMLOCK)',
            ),
        )
    except ValueError as exc:
        raise ConfigError(f'plant: {exc}') from None


def declare_plant(node: Node, preset: RobotPreset, period_ns: int):
    """The simulated machine: (PlantConfig, initial position (3,) m, initial rotation (3, 3))."""
    p0 = declare(
        node,
        'plant.initial_position',
        preset.geometry.home_position.tolist(),
        'initial position of the platform origin C, m, base frame',
    )
    zxz = declare(
        node,
        'plant.initial_orientation_zxz',
        [0.0, 0.0, 0.0],
        "initial orientation, the book's z-x-z Euler angles (psi, theta, phi), rad",
    )
    actuator = preset.actuator
    sensors = SensorConfig(
        length_resolution=declare(
            node,
            'sensors.length_resolution',
            0.0,
            'leg-length encoder quantum, m (0: ideal)',
            0.0,
            1.0,
        ),
        length_noise_std=declare(
            node,
            'sensors.length_noise_std',
            0.0,
            'leg-length noise standard deviation, m',
            0.0,
            1.0,
        ),
        rate_noise_std=declare(
            node,
            'sensors.rate_noise_std',
            0.0,
            'leg-rate noise standard deviation, m/s',
            0.0,
            10.0,
        ),
        force_noise_std=declare(
            node, 'sensors.force_noise_std', 0.0, 'leg-force noise standard deviation, N', 0.0, 1e4
        ),
        seed=declare(node, 'sensors.seed', 0, 'noise seed', 0, 2**31 - 1),
    )

    def per_leg(name: str, default: float, description: str) -> float:
        return declare(node, name, float(actuator.get(name.split('.')[1], default)), description,
                       0.0, 1e9)  # fmt: skip

    try:
        config = PlantConfig(
            dt=period_ns * 1e-9,
            integrator=declare(
                node, 'plant.integrator', 'rk4', 'the integrator', choices=INTEGRATORS
            ),
            force_max=per_leg('actuator.force_max', 1e6, 'force saturation of every leg, N'),
            viscous_friction=per_leg(
                'actuator.viscous_friction', 0.0, 'viscous friction of every leg, N s/m'
            ),
            coulomb_friction=per_leg(
                'actuator.coulomb_friction', 0.0, 'Coulomb friction of every leg, N'
            ),
            sensors=sensors,
            end_stops=declare(
                node,
                'plant.end_stops',
                True,
                'limit switches at the stroke ends engage the brake (latched until plant/reset)',
            ),
            payload=preset.payload.with_mass(
                declare(
                    node,
                    'payload.mass',
                    float(preset.payload.mass),
                    'true payload mass carried by the platform, kg',
                    0.0,
                    1e5,
                ),
                declare(
                    node,
                    'payload.com',
                    [float(x) for x in preset.payload.com],
                    'true payload centre of mass, platform frame, m',
                ),
            ),
        )
        return config, np.asarray(p0, dtype=float), euler_zxz_to_matrix(*zxz)
    except ValueError as exc:
        raise ConfigError(f'plant: {exc}') from None


@dataclasses.dataclass(frozen=True)
class PlantOutputs:
    """What the plant publishes besides the loop, and its safety timeout (ns)."""

    command_timeout_ns: int
    release_lag_ns: int
    """The brake is released (by a command after ``command_timeout``, or by ``plant/reset``
    after a fault) only on a command that answers a measurement taken with the brake on and at
    most this far behind the newest one: the controller saw the platform where it is now."""
    diagnostics_period_ns: int
    markers_period_ns: int
    trace_path: str
    summary_path: str


def declare_outputs(node: Node) -> PlantOutputs:
    return PlantOutputs(
        command_timeout_ns=_ns(
            node,
            'plant.command_timeout',
            0.05,
            'no command for this long (sim) engages the brake, s',
            1e-4,
            60.0,
        ),
        release_lag_ns=_ns(
            node,
            'plant.release_lag',
            0.01,
            'the brake is released only on a command answering a measurement taken braked and '
            'at most this far behind the newest, s (sim)',
            0.0,
            60.0,
        ),
        diagnostics_period_ns=_ns(
            node, 'plant.diagnostics_period', 0.5, '/diagnostics period, s (sim)', 0.01, 60.0
        ),
        markers_period_ns=_ns(
            node,
            'plant.markers_period',
            0.05,
            'period of visualization/markers, s (sim; 0: off)',
            0.0,
            60.0,
        ),
        trace_path=declare(
            node, 'plant.trace_path', '', 'write per-tick wall times (npz) for timing analysis'
        ),
        summary_path=declare(
            node, 'plant.summary_path', '', 'write the run loop statistics to this JSON file'
        ),
    )


def declare_recording(node: Node) -> tuple[str, str, str] | None:
    """(path, directory, compression) of the log, or None when recording is off."""
    if not declare(node, 'recording.enabled', True, 'record the graph to an MCAP file'):
        return None
    return (
        declare(node, 'recording.path', '', 'MCAP file (empty: <directory>/<UTC stamp>.mcap)'),
        declare(node, 'recording.directory', 'runs', 'directory of the default log path'),
        declare(
            node, 'recording.compression', 'zstd', 'MCAP chunk compression', choices=COMPRESSIONS
        ),
    )


def declare_true_machine(node: Node, preset: RobotPreset) -> RobotPreset:
    """``plant.true.*``: the machine as built, which the plant simulates (dynamics, end stops,
    sensors) while every other node keeps the geometry it believes (``geometry.*``).

    Defaults: the geometry of ``plant.true.preset`` when given (a preset file, e.g. one written
    by ``perturb-preset``), else this node's ``geometry.*`` (the nominal machine: offsets 0,
    gains 1). Returns ``preset`` with the true geometry (inertias and limits unchanged).
    """
    path = declare(
        node,
        'plant.true.preset',
        '',
        'a preset (name or path) whose geometry is the machine as built: the defaults of '
        'plant.true.* (empty: geometry.*, the nominal machine)',
    )
    try:
        source = load_preset(path).geometry if path else preset.geometry
    except PresetError as exc:
        raise ConfigError(f'plant.true.preset: {exc}') from None
    base = declare(
        node,
        'plant.true.base_points',
        source.base_points.ravel().tolist(),
        '18 floats: (x, y, z) of A_1..A_6 of the machine as built, m, base frame',
    )
    platform = declare(
        node,
        'plant.true.platform_points',
        source.platform_points.ravel().tolist(),
        '18 floats: (x, y, z) of B_1..B_6 of the machine as built, m, platform frame',
    )
    offsets = declare(
        node,
        'plant.true.leg_offsets',
        source.leg_offsets.tolist(),
        '6 floats, m: true leg length = gain * reported length + offset (gain 1: reported + '
        'offset)',
    )
    gains = declare(
        node,
        'plant.true.sensor_gains',
        source.sensor_gains.tolist(),
        '6 floats > 0: leg sensor gains, reported length = (true length - offset) / gain',
    )
    try:
        true = dataclasses.replace(
            preset.geometry,
            base_points=base,
            platform_points=platform,
            leg_offsets=offsets,
            sensor_gains=gains,
        )
    except PresetError as exc:
        raise ConfigError(str(exc).replace('geometry.', 'plant.true.')) from None
    try:
        check_home_inside_limits(true)
    except PresetError as exc:
        raise ConfigError(f'plant.true.*: the machine as built: {exc}') from None
    return dataclasses.replace(preset, geometry=true)


def declare_tracker(node: Node, period_ns: int) -> TrackerConfig:
    """``plant.tracker.*``: the simulated external pose tracker on ``platform/pose_measured``."""
    try:
        config = TrackerConfig(
            rate=declare(
                node,
                'plant.tracker.rate',
                0.0,
                'pose tracker samples per second on platform/pose_measured, Hz (0: off); a '
                'whole number of ticks apart',
                0.0,
                1e5,
            ),
            noise_position=declare(
                node,
                'plant.tracker.noise_position',
                0.0,
                'tracker position noise, standard deviation of each coordinate, m',
                0.0,
                1.0,
            ),
            noise_orientation=declare(
                node,
                'plant.tracker.noise_orientation',
                0.0,
                'tracker orientation noise, standard deviation about each base axis, rad',
                0.0,
                1.0,
            ),
            position_only=declare(
                node,
                'plant.tracker.position_only',
                False,
                'a tracker without orientation (identity quaternion, orientation variances 1e9)',
            ),
            seed=declare(node, 'plant.tracker.seed', 0, 'tracker noise seed', 0, 2**31 - 1),
        )
        if config.enabled:
            config.every(period_ns)
    except SensorConfigError as exc:
        raise ConfigError(str(exc)) from None
    return config
