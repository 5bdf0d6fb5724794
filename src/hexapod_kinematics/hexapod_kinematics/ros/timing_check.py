"""One clock for the whole graph: the plant reads every node's ``timing.rate`` and ``timing.mode``
over the standard parameter services before it starts, and refuses to start on a mismatch.

Every loop node turns the tick period into its own numbers (the controller's dt and feed-forward
interval, the trajectory's ticks, the guard's braking), and ``timing.mode`` sets their QoS and
whether the controller waits for the reference. A node at 1 kHz under a plant at 500 Hz runs, but
every one of those numbers is wrong by 2x and nothing says so (issue 11, row 13). The plant is the
clock, so it checks: once the loop has answered tick 0 (every loop node is up), it asks each node
of its namespace for both parameters (``rcl_interfaces/srv/GetParameters``); a node that does not
declare them (a client, a probe) is left alone, one that does not answer within ``timeout_s`` is
named in a warning. A mismatch is a ``ConfigError`` that names the nodes, their values and the
fix, so the plant exits 2 and the graph does not run.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node

from hexapod_kinematics.ros.params import ConfigError

NAMES = ['timing.rate', 'timing.mode']
RETRY_S = 0.5
"""s: a request not answered this long is sent again (within ``timeout_s``)."""
HELPER_SUFFIXES = ('_sources', '_recorder')
"""The graph's helper nodes (``ros.sources`` gates, the plant's recorder): no parameter services,
never asked (waiting for them would delay every start by ``timeout_s``)."""


def describe_mismatch(
    own: str, rate_hz: float, mode: str, peers: Mapping[str, tuple[float | None, str | None]]
) -> str | None:
    """Why the graph cannot run on one clock, or None.

    ``peers``: {node: (timing.rate Hz or None if undeclared, timing.mode or None)}. Rates are
    compared as tick periods in integer ns (what every node uses)."""
    period = round(1e9 / rate_hz)
    rates: dict[float, list[str]] = {}
    modes: dict[str, list[str]] = {}
    for name, (rate, node_mode) in sorted(peers.items()):
        if rate is not None and rate > 0 and round(1e9 / rate) != period:
            rates.setdefault(rate, []).append(name)
        if node_mode is not None and node_mode != mode:
            modes.setdefault(node_mode, []).append(name)
    problems = []
    if rates:
        others = '; '.join(f'{", ".join(n)} at {r:g} Hz' for r, n in sorted(rates.items()))
        problems.append(
            f'timing.rate: {own} ticks at {rate_hz:g} Hz but {others}: the graph runs on one '
            f"clock, give every node the same rate (bringup --set '*:timing.rate={rate_hz:g}')"
        )
    if modes:
        others = '; '.join(f'{", ".join(n)} in {m}' for m, n in sorted(modes.items()))
        problems.append(
            f'timing.mode: {own} runs in {mode} but {others}: give every node the same mode '
            f"(bringup --set '*:timing.mode={mode}')"
        )
    return '; '.join(problems) or None


class TimingCheck:
    """The asynchronous check of the module docstring, driven by ``update()`` from a loop that
    spins the node's executor; ``update`` returns True once done (raises ConfigError on a
    mismatch)."""

    def __init__(
        self,
        node: Node,
        rate_hz: float,
        mode: str,
        exclude: Iterable[str] = (),
        timeout_s: float = 2.0,
    ):
        self.node = node
        self.rate_hz = float(rate_hz)
        self.mode = mode
        self.exclude = {node.get_name(), *exclude}
        self.timeout_s = float(timeout_s)
        self.peers: dict[str, tuple[float | None, str | None]] = {}
        self.silent: list[str] = []
        self.done = False
        self._pending: dict[str, tuple] = {}  # name -> (client, future or None, sent at)
        self._deadline = None

    def update(self) -> bool:
        if self.done:
            return True
        now = time.monotonic()
        if self._deadline is None:
            self._deadline = now + self.timeout_s
            ns = self.node.get_namespace().rstrip('/')
            for name, node_ns in self.node.get_node_names_and_namespaces():
                if node_ns.rstrip('/') != ns or name in self.exclude:
                    continue
                if name.endswith(HELPER_SUFFIXES):
                    continue
                client = self.node.create_client(GetParameters, f'{ns}/{name}/get_parameters')
                self._pending[name] = (client, None, now)
        for name, (client, future, sent) in list(self._pending.items()):
            if future is not None and future.done():
                self.peers[name] = _values(future.result())
                self._finish(name)
            elif client.service_is_ready() and (future is None or now - sent >= RETRY_S):
                # asked (again): a request sent before the server knew this new client's
                # reader has its answer lost (discovery is not symmetric); asking is idempotent
                self._pending[name] = (client, client.call_async(GetParameters.Request(
                    names=NAMES)), now)  # fmt: skip
        if self._pending and now < self._deadline:
            return False
        self.silent = sorted(self._pending)
        for name in list(self._pending):
            self._finish(name)
        self.done = True
        if self.silent:
            self.node.get_logger().warning(
                f'timing check: no answer from {", ".join(self.silent)} in {self.timeout_s:g} s '
                '(their timing.rate and timing.mode are not checked)'
            )
        problem = describe_mismatch(self.node.get_name(), self.rate_hz, self.mode, self.peers)
        if problem:
            raise ConfigError(problem)
        return True

    def _finish(self, name: str) -> None:
        client, _, _ = self._pending.pop(name)
        self.node.destroy_client(client)


def _values(response) -> tuple[float | None, str | None]:
    if response is None or len(response.values) != len(NAMES):
        return None, None
    rate, mode = response.values
    r = None
    if rate.type == ParameterType.PARAMETER_DOUBLE:
        r = rate.double_value
    elif rate.type == ParameterType.PARAMETER_INTEGER:
        r = float(rate.integer_value)
    m = mode.string_value if mode.type == ParameterType.PARAMETER_STRING else None
    return r, m
