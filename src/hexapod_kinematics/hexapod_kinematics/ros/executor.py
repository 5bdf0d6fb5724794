"""Executors and ``main()`` of every hexapod node: the same shape everywhere.

A node declares parameters (with descriptors and units), builds its core from them once, creates
pubs/subs, and converts and delegates in callbacks; ``run_node`` is its Jazzy ``main()``.

Shutdown: SIGINT and SIGTERM are a request to stop (``stop_requested``), not an exception. rclpy's
own handlers shut the context down from inside the signal handler, so callbacks still being
dispatched failed with "publisher's context is invalid", a second signal raised KeyboardInterrupt
inside ``destroy_node``, and nodes frozen by ``tune_garbage_collector`` outlived the interpreter
(``nanobind: leaked ... ruckig``). Here the loop finishes the callback it is in, sees the request
at its next check (within its wait timeout, <= 0.1 s), and ``run_graph`` tears down in order: the
nodes' ``close()`` (the plant finalises its log), the executor, the nodes, a collection of what
start-up froze, then the context. Repeated signals during that are ignored; exit code 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hexapod_kinematics.geometry import PresetError
from hexapod_kinematics.ros.graph_check import SecondGraphCheck
from hexapod_kinematics.ros.params import ConfigError, freeze_parameters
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


class StopRequest:
    """SIGINT/SIGTERM recorded as a request to stop (module docstring); one per process."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = 0
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum != 0

    def _handle(self, signum, _frame) -> None:
        if not self.signum:
            self.signum = signum

    def install(self) -> None:
        """Handle SIGINT and SIGTERM here (main thread only; elsewhere nothing is installed)."""
        self.signum = 0
        try:
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        except ValueError:  # not the main thread: the caller stops the loop by other means
            self._previous.clear()

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()


STOP = StopRequest()


def stop_requested() -> bool:
    """True once this process got SIGINT or SIGTERM (under ``run_graph``)."""
    return STOP.signum != 0


def spin(executor, context=None, period: float = 0.1) -> None:
    """Dispatch callbacks until shutdown or a stop request (SIGINT/SIGTERM).

    ``EventsExecutor.spin()`` is broken in the 7.1.6 wheel (busy-loops, never dispatches, ignores
    SIGINT; reference/loop-limit.md finding 1), so both executors are driven by ``spin_once``.
    """
    ok = (lambda: context.ok()) if context is not None else rclpy.ok
    while STOP.signum == 0 and ok():
        executor.spin_once(timeout_sec=period)


def spin_until(executor, predicate, timeout: float, period: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or ``timeout`` s pass; its last value (a
    client's bounded wait: the command-line client, the tests, the fuzzer)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=period)
    return bool(predicate())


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
    clean shutdown on SIGINT/SIGTERM (module docstring). Returns the exit code (0, also after a
    signal; 2: a configuration error).

    A node with a ``run(executor)`` method (the plant, which drives time) gets the loop; without
    one the executor is spun. ``$HEXAPOD_PROFILE`` profiles every callback (``profiling``).
    """
    STOP.install()
    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    executor = profile = None
    code = 0
    check = SecondGraphCheck()  # a live twin of these nodes: refuse (ros/graph_check.py)
    try:
        try:
            for factory in factories:
                if STOP.requested:  # stopped while starting: build no more
                    break
                nodes.append(factory())
        except ValueError as exc:  # every configuration error is a ValueError subclass
            raise ConfigError(str(exc)) from None
        check.finish(nodes)
        for node in nodes:  # parameters are read at start: changing one later is refused
            freeze_parameters(node, getattr(node, 'LIVE_PARAMETERS', ()))
        executor = make_executor(kind)
        for node in nodes:
            executor.add_node(node)
        profile = CallbackProfile.from_environment(nodes)
        tune_garbage_collector()
        driver = next((n for n in nodes if hasattr(n, 'run')), None)
        if STOP.requested:
            pass
        elif driver is not None:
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
        nodes.clear()
        executor = profile = driver = None
        release_frozen_objects()
        rclpy.try_shutdown()
        STOP.restore()
    return code


def release_frozen_objects() -> None:
    """Collect what ``tune_garbage_collector`` froze (the destroyed nodes and their cores are
    cycles there): a compiled object still alive at interpreter exit is reported as a leak
    (``nanobind: leaked ... ruckig.Ruckig``)."""
    import gc

    gc.unfreeze()
    gc.collect()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """The ``main()`` of a node executable: ``--executor events|single``, then ROS arguments."""
    kind, argv = parse_executor(list(sys.argv if args is None else args))
    return run_graph([factory], argv, kind)
