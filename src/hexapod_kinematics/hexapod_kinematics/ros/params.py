"""Parameter declaration for every hexapod node: descriptors with units and ranges, the robot
preset and the DESIGN.md geometry contract, the graph's tick period."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from hexapod_kinematics.geometry import (
    DEFAULT_PRESET,
    HexapodGeometry,
    RobotPreset,
    check_home_inside_limits,
    load_preset,
)

TIMING_MODES = ('lockstep', 'realtime')


class ConfigError(ValueError):
    """A node parameter is invalid; the message names it."""


def describe(
    description: str,
    low: float | None = None,
    high: float | None = None,
    integer: bool = False,
    read_only: bool = True,
    dynamic: bool = False,
    choices: Sequence[str] = (),
) -> ParameterDescriptor:
    """ParameterDescriptor as ``ros2 param describe`` shows it: the description (with its unit),
    the range of a bounded number, the allowed values of an enumerated string (in
    ``additional_constraints``), and whether it is read-only."""
    d = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic)
    if low is not None and high is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high))
            ]
    if choices:
        d.additional_constraints = 'one of: ' + ', '.join(choices)
    return d


def declare(
    node: Node,
    name: str,
    default,
    description: str,
    low=None,
    high=None,
    *,
    choices: Sequence[str] = (),
    read_only: bool = True,
):
    """Declare one parameter and return its value, checked against its range or choices.

    A float parameter also takes an integer in a params file (``timing.rate: 500``), and a float
    list takes integers; anything else of the wrong type, a number outside ``[low, high]`` or a
    string not in ``choices`` is a ``ConfigError`` naming the parameter.
    """
    integer = isinstance(default, int) and not isinstance(default, bool)
    numeric = isinstance(default, float) or (
        isinstance(default, list) and default and all(isinstance(x, float) for x in default)
    )
    descriptor = describe(
        description, low, high, integer, read_only, dynamic=numeric, choices=choices
    )
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except Exception as exc:  # rclpy's parameter exceptions are not ValueErrors
        raise ConfigError(f'parameter {name}: {exc}') from None
    if numeric:
        try:
            value = [float(x) for x in value] if isinstance(default, list) else float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'parameter {name}: expected a number, got {value!r}') from None
    if low is not None and high is not None and not (low <= value <= high):
        raise ConfigError(f'parameter {name} = {value} outside [{low}, {high}]')
    if choices and value not in choices:
        raise ConfigError(f'parameter {name} must be one of {list(choices)}, got {value!r}')
    return value


def declare_int_list(node: Node, name: str, description: str) -> list[int]:
    """An integer-array parameter without a default (unset: ``[]``), e.g. a set of cores."""
    descriptor = ParameterDescriptor(
        description=description, read_only=True, type=ParameterType.PARAMETER_INTEGER_ARRAY
    )
    try:
        value = node.declare_parameter(name, Parameter.Type.INTEGER_ARRAY, descriptor).value
    except Exception as exc:  # rclpy's parameter exceptions are not ValueErrors
        raise ConfigError(f'parameter {name}: {exc}') from None
    return [int(v) for v in value] if value is not None else []


def declare_tick_period_ns(node: Node) -> int:
    """Declare ``timing.rate`` (the plant's tick rate, Hz; the graph shares one) and return the
    tick period in integer nanoseconds (tick k is at k · period)."""
    rate = declare(node, 'timing.rate', 1000.0, 'plant tick rate, Hz', 1.0, 100000.0)
    return round(1e9 / rate)


def declare_timing_mode(node: Node) -> str:
    """Declare ``timing.mode`` (the plant's timing, which the graph shares) and return it."""
    return declare(
        node,
        'timing.mode',
        'lockstep',
        "the plant's timing: 'lockstep' (deterministic) or 'realtime' (wall clock)",
        choices=TIMING_MODES,
    )


def declare_robot(node: Node) -> RobotPreset:
    """Declare ``robot.preset`` and the DESIGN.md geometry parameters; return the validated preset.

    The preset gives the defaults; ``geometry.base_points``, ``geometry.platform_points``
    (18 floats, m) and ``limits.leg_length_min/max`` (6 floats, m) in a params file override
    them. Clients read these four over the standard parameter services to compute the kinematics,
    with ``geometry.leg_offsets`` (6 floats, m) and ``geometry.sensor_gains`` (6): the length of
    leg i is gain_i · (its reading on ``legs/joint_states``) + offset_i (0 and 1 unless the preset
    is a calibrated one).
    """
    name = declare(
        node,
        'robot.preset',
        DEFAULT_PRESET,
        'robot preset: a name in config/robots/ or a path to a preset YAML file',
    )
    preset = load_preset(name)
    g = preset.geometry
    base = declare(
        node,
        'geometry.base_points',
        g.base_points.ravel().tolist(),
        '18 floats: (x, y, z) of A_1..A_6, the base joint centres, in metres, base frame',
    )
    platform = declare(
        node,
        'geometry.platform_points',
        g.platform_points.ravel().tolist(),
        '18 floats: (x, y, z) of B_1..B_6, the platform joint centres, in metres, platform frame',
    )
    lo = declare(
        node,
        'limits.leg_length_min',
        g.leg_length_min.tolist(),
        '6 floats: minimum length |A_i B_i| of each leg, metres',
    )
    hi = declare(
        node,
        'limits.leg_length_max',
        g.leg_length_max.tolist(),
        '6 floats: maximum length |A_i B_i| of each leg, metres',
    )
    home = declare(
        node,
        'geometry.home_position',
        g.home_position.tolist(),
        '3 floats: position of the platform origin C at the home pose, metres',
    )
    offsets = declare(
        node,
        'geometry.leg_offsets',
        g.leg_offsets.tolist(),
        '6 floats: leg length when its sensor reads 0, metres (length = gain * reading + offset)',
    )
    gains = declare(
        node,
        'geometry.sensor_gains',
        g.sensor_gains.tolist(),
        '6 floats: leg-length sensor gains, metres per metre read (length = gain * reading + '
        'offset)',
    )
    geometry = HexapodGeometry(
        base_points=base,
        platform_points=platform,
        leg_length_min=lo,
        leg_length_max=hi,
        home_position=home,
        home_rotation=g.home_rotation,
        shared_base_points=g.shared_base_points,
        shared_platform_points=g.shared_platform_points,
        leg_offsets=offsets,
        sensor_gains=gains,
    )
    check_home_inside_limits(geometry)
    return dataclasses.replace(preset, geometry=geometry)


def freeze_parameters(node: Node, live: Sequence[str] = ()) -> None:
    """Refuse a change, at run time, of any parameter but ``live``: every node reads its
    parameters when it starts, so a change would be accepted and silently do nothing, or worse
    (a ``use_sim_time`` switched on mid-run moves the node to whatever publishes ``/clock``; a
    rogue one with a negative time then kills it inside rclpy's TimeSource, found by the
    fuzzer). The answer names the parameter and what to do instead."""
    allowed = frozenset(live)

    def refuse(params) -> SetParametersResult:
        fixed = [p.name for p in params if p.name not in allowed]
        if not fixed:
            return SetParametersResult(successful=True)
        also = f' (at run time only {", ".join(sorted(allowed))})' if allowed else ''
        return SetParametersResult(
            successful=False,
            reason=f'{", ".join(fixed)}: read when the node starts; restart it with the new '
            f'value (bringup --set NODE:NAME=VALUE, or a params file){also}',
        )

    node.add_on_set_parameters_callback(refuse)
