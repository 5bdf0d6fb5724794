"""What every hexapod node shares: QoS profiles, parameter declaration, executors, ``main()``.

The other packages' nodes import this module too, so a node is the same shape everywhere: declare
parameters (with descriptors and units), build the core from them once, create pubs/subs,
convert and delegate in callbacks.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hexapod_kinematics.geometry import (
    HexapodGeometry,
    PresetError,
    RobotPreset,
    check_home_inside_limits,
    load_preset,
)

DEFAULT_PRESET = 'inria_left_hand'

# Loop topics (joint states, estimates, commands, references): reliable, so a lockstep run never
# depends on a lost sample; a deep enough writer history that the recorder's reader never loses
# one either. Loop subscribers keep few samples and drop stale ones by stamp.
LOOP_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LOOP_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# User commands and statuses: reliable, a few deep.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Latched state (guard/state): a late joiner gets the last verdict.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class ConfigError(ValueError):
    """A node parameter is invalid; the message names it."""


def describe(
    description: str,
    low: float | None = None,
    high: float | None = None,
    integer: bool = False,
    read_only: bool = True,
    dynamic: bool = False,
) -> ParameterDescriptor:
    """ParameterDescriptor with a description (with its unit) and an optional range."""
    d = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic)
    if low is not None and high is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high))
            ]
    return d


def declare(node: Node, name: str, default, description: str, low=None, high=None):
    """Declare one parameter and return its value (checked against the range when given).

    A float parameter also takes an integer in a params file (``timing.rate: 500``), and a float
    list takes integers; anything else of the wrong type is a ``ConfigError`` naming it.
    """
    integer = isinstance(default, int) and not isinstance(default, bool)
    numeric = isinstance(default, float) or (
        isinstance(default, list) and default and all(isinstance(x, float) for x in default)
    )
    try:
        value = node.declare_parameter(
            name,
            default,
            describe(
                description,
                None if numeric else low,
                None if numeric else high,
                integer,
                dynamic=numeric,
            ),
        ).value
    except Exception as exc:  # rclpy's parameter exceptions are not ValueErrors
        raise ConfigError(f'parameter {name}: {exc}') from None
    if numeric:
        try:
            value = [float(x) for x in value] if isinstance(default, list) else float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'parameter {name}: expected a number, got {value!r}') from None
    if low is not None and high is not None and not (low <= value <= high):
        raise ConfigError(f'parameter {name} = {value} outside [{low}, {high}]')
    return value


def declare_tick_period_ns(node: Node) -> int:
    """Declare ``timing.rate`` (the plant's tick rate, Hz; the graph shares one) and return the
    tick period in integer nanoseconds (tick k is at k · period)."""
    rate = declare(node, 'timing.rate', 1000.0, 'plant tick rate, Hz', 1.0, 100000.0)
    return round(1e9 / rate)


def declare_robot(node: Node) -> RobotPreset:
    """Declare ``robot.preset`` and the DESIGN.md geometry parameters; return the validated preset.

    The preset gives the defaults; ``geometry.base_points``, ``geometry.platform_points``
    (18 floats, m) and ``limits.leg_length_min/max`` (6 floats, m) in a params file override
    them. Clients read these four over the standard parameter services to compute the kinematics.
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
    geometry = HexapodGeometry(
        base_points=base,
        platform_points=platform,
        leg_length_min=lo,
        leg_length_max=hi,
        home_position=home,
        home_rotation=g.home_rotation,
        shared_base_points=g.shared_base_points,
        shared_platform_points=g.shared_platform_points,
    )
    check_home_inside_limits(geometry)
    return dataclasses.replace(preset, geometry=geometry)


class ThrottledLog:
    """Log a message at most once per ``period`` s (wall clock), per level.

    rclpy's ``throttle_duration_sec`` still inspects the caller's stack frame on every call
    (~70 µs here), which is too much on a 1 kHz path; this checks the time first. Suppressed
    messages are counted and the count goes into the next one.
    """

    def __init__(self, node: Node, period: float = 1.0):
        self.logger = node.get_logger()
        self.period = float(period)
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, level: str, message: str) -> None:
        now = time.monotonic()
        if now - self.last.get(level, -1e9) < self.period:
            self.suppressed[level] = self.suppressed.get(level, 0) + 1
            return
        self.last[level] = now
        n = self.suppressed.pop(level, 0)
        text = f'{message} (+{n} similar suppressed)' if n else message
        # One call site per severity: rclpy refuses two severities from the same line.
        if level == 'error':
            self.logger.error(text)
        elif level == 'warning':
            self.logger.warning(text)
        else:
            self.logger.info(text)


# --- executors and main() ---------------------------------------------------------------------

EXECUTORS = ('events', 'single')


def make_executor(kind: str = 'events', context=None):
    """``rclpy.experimental.EventsExecutor`` (default, fastest here) or SingleThreadedExecutor.

    Never the MultiThreadedExecutor on the loop path (reference/loop-limit.md).
    """
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ConfigError(f'executor must be one of {EXECUTORS}, got {kind!r}')


def spin(executor, context=None, period: float = 0.1) -> None:
    """Dispatch callbacks until shutdown.

    ``EventsExecutor.spin()`` is broken in the 7.1.6 wheel (busy-loops, never dispatches, ignores
    SIGINT; reference/loop-limit.md finding 1), so both executors are driven by ``spin_once``.
    """
    ok = (lambda: context.ok()) if context is not None else rclpy.ok
    while ok():
        executor.spin_once(timeout_sec=period)


def parse_executor(argv: Sequence[str]) -> tuple[str, list[str]]:
    """Split ``--executor events|single`` off a command line (ROS arguments are left alone)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument('--executor', choices=EXECUTORS, default='events')
    known, rest = parser.parse_known_args(list(argv))
    return known.executor, rest


GC_THRESHOLDS = (50_000, 50, 100)
"""Generation-0 threshold raised from Python's 700 allocations: the loop allocates small
temporaries at ~10 kHz, and with the default every tick or two pays for a collection (and, now
and then, a multi-millisecond one of the older generations). Measured in the composed 1 kHz loop
here: deadline misses 913 -> 327 and p99 latency 11 ms -> 1.8 ms in back-to-back runs."""


def tune_garbage_collector(thresholds=GC_THRESHOLDS) -> None:
    """Collect and freeze what start-up allocated (never scanned again), then raise the
    thresholds. ``HEXAPOD_GC=default`` keeps Python's defaults; ``HEXAPOD_GC=a,b,c`` sets them."""
    import gc
    import os

    setting = os.environ.get('HEXAPOD_GC', '')
    if setting == 'default':
        return
    if setting:
        thresholds = tuple(int(x) for x in setting.split(','))
    gc.collect()
    gc.freeze()
    gc.set_threshold(*thresholds)


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """The Jazzy ``main()`` of one node: init, build, spin, and a clean shutdown on SIGINT/SIGTERM.

    A node with a ``run(executor)`` method (the plant, which drives time) gets the loop; others
    are spun. A configuration error is reported on stderr and gives exit code 2.
    """
    argv = list(sys.argv if args is None else args)
    kind, argv = parse_executor(argv)
    rclpy.init(args=argv)
    node = executor = None
    code = 0
    try:
        try:
            node = factory()
        except ValueError as exc:  # every configuration error is a ValueError subclass
            raise ConfigError(str(exc)) from None
        executor = make_executor(kind)
        executor.add_node(node)
        tune_garbage_collector()
        if hasattr(node, 'run'):
            node.run(executor)
        else:
            spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PresetError, ConfigError) as exc:
        print(f'[FATAL] configuration error: {exc}', file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None and hasattr(node, 'close'):
            node.close()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
