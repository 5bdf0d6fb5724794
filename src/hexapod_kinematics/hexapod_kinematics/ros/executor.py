"""Executors and ``main()`` of every hexapod node: the same shape everywhere.

A node declares parameters (with descriptors and units), builds its core from them once, creates
pubs/subs, and converts and delegates in callbacks; ``run_node`` is its Jazzy ``main()``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from hexapod_kinematics.geometry import PresetError
from hexapod_kinematics.ros.graph_check import SecondGraphCheck
from hexapod_kinematics.ros.params import ConfigError
from hexapod_kinematics.ros.profiling import CallbackProfile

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


def run_graph(factories: Sequence[Callable[[], Node]], argv: Sequence[str], kind: str) -> int:
    """The Jazzy ``main()`` of one process: init, build every node, one executor, spin, and a
    clean shutdown on SIGINT/SIGTERM. Returns the exit code (2: a configuration error).

    A node with a ``run(executor)`` method (the plant, which drives time) gets the loop; without
    one the executor is spun. ``$HEXAPOD_PROFILE`` profiles every callback (``profiling``).
    """
    rclpy.init(args=list(argv))
    nodes: list[Node] = []
    executor = profile = None
    code = 0
    check = SecondGraphCheck()  # a live twin of these nodes: refuse (ros/graph_check.py)
    try:
        try:
            for factory in factories:
                nodes.append(factory())
        except ValueError as exc:  # every configuration error is a ValueError subclass
            raise ConfigError(str(exc)) from None
        check.finish(nodes)
        executor = make_executor(kind)
        for node in nodes:
            executor.add_node(node)
        profile = CallbackProfile.from_environment(nodes)
        tune_garbage_collector()
        driver = next((n for n in nodes if hasattr(n, 'run')), None)
        if driver is not None:
            driver.run(executor)
        else:
            spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PresetError, ConfigError) as exc:
        print(f'[FATAL] configuration error: {exc}', file=sys.stderr, flush=True)
        code = 2
    finally:
        check.close()
        if profile is not None:
            profile.stop()
        for node in reversed(nodes):
            if hasattr(node, 'close'):
                node.close()
        if profile is not None:
            ticks = next((n.k_pub + 1 for n in nodes if hasattr(n, 'k_pub')), None)
            profile.write(ticks=ticks)
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """The ``main()`` of a node executable: ``--executor events|single``, then ROS arguments."""
    kind, argv = parse_executor(list(sys.argv if args is None else args))
    return run_graph([factory], argv, kind)
