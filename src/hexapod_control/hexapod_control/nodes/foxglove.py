"""``foxglove`` node: the live view. Serves the namespace's topics (and ``/clock``,
``/diagnostics``) over the Foxglove WebSocket protocol, as ``foxglove_bridge`` does on a ROS
install: open Foxglove, "Open connection", "Foxglove WebSocket", ``ws://127.0.0.1:8765``, and
the layout ``config/foxglove/hexapod.json``.

Each topic of the graph is a channel of ``foxglove-sdk``'s WebSocket server with its ``ros2msg``
schema (the full concatenated definition, :mod:`hexapod_kinematics.msgdefs`) and message
encoding ``cdr``: the app decodes the messages itself, and the node forwards the CDR bytes it
takes from DDS without decoding them. New topics are advertised within
``foxglove.discovery_period``; topics that leave the graph are unadvertised.

Cost: the node subscribes over DDS only to the topics some client subscribes to (the server's
``on_subscribe`` / ``on_unsubscribe``), so without a client it takes nothing from the graph.
Its subscriptions are best effort (a reliable loop publisher never keeps or resends a sample
for it), keep the newest ``foxglove.depth`` messages, and are taken every
``foxglove.poll_period`` on a node no executor dispatches (a take costs a few µs, a callback
tens). It always runs in a process of its own (``bringup --with foxglove`` in every layout), so
it never shares a thread with the loop.

Time: the graph runs on sim time, so each message goes out with its header stamp as log time
(or the newest stamp seen, for types without one); while any client subscribes, the node also
follows ``/clock`` and sends it as the server time (``broadcast_time``, the ``time``
capability), as ``foxglove_bridge`` does under ``use_sim_time``. A recorded log has the same
time axis, so one layout serves both.

Parameters: ``foxglove.address`` (default 127.0.0.1: this host only; 0.0.0.0 serves every
interface, with no authentication), ``foxglove.port`` (8765; 0 picks a free port, logged),
``foxglove.discovery_period``, ``foxglove.poll_period``, ``foxglove.depth``. A port in use is a
configuration error (exit 2) naming the address.
"""

from __future__ import annotations

import contextlib
import time

import foxglove
import rclpy
from foxglove.websocket import Capability
from rclpy.node import Node

from hexapod_control.live_view import ClientSubscriptions, LogTimes
from hexapod_kinematics import msgdefs
from hexapod_kinematics.ros import cdr, topics
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.params import ConfigError, declare

TIME_BROADCAST_PERIOD_NS = 50_000_000
"""Wall ns between two server-time frames (``/clock`` ticks at up to several kHz)."""


class _Listener:
    """The server's callbacks (``foxglove.websocket.ServerListener``), on the server's thread:
    they only queue the event."""

    def __init__(self, subscriptions: ClientSubscriptions):
        self.client_subscriptions = subscriptions

    def on_subscribe(self, _client, channel) -> None:
        self.client_subscriptions.subscribe(channel.id)

    def on_unsubscribe(self, _client, channel) -> None:
        self.client_subscriptions.unsubscribe(channel.id)


class FoxgloveNode(Node):
    """Thin shell over ``foxglove.start_server``, ``ClientSubscriptions`` and ``LogTimes``."""

    def __init__(self, **kwargs):
        super().__init__('foxglove', **kwargs)
        address = declare(
            self,
            'foxglove.address',
            '127.0.0.1',
            'address the WebSocket server binds to (127.0.0.1: this host only; 0.0.0.0: every '
            'interface, unauthenticated)',
        )
        port = declare(
            self,
            'foxglove.port',
            8765,
            'TCP port of the WebSocket server (0: any free port, logged)',
            0,
            65535,
        )
        discovery = declare(
            self,
            'foxglove.discovery_period',
            1.0,
            'wall time between graph scans for new and vanished topics, s',
            0.05,
            60.0,
        )
        poll = declare(
            self,
            'foxglove.poll_period',
            0.02,
            'wall time between takes of the subscribed topics (what waited is sent), s',
            0.001,
            1.0,
        )
        self.depth = declare(
            self,
            'foxglove.depth',
            500,
            'keep-last depth of each forwarding subscription, messages (enough for one poll '
            'period of the fastest topic)',
            1,
            100000,
        )
        namespace = self.get_namespace().strip('/')
        self.selection = topics.TopicSelection(namespace or None)
        self.client_subscriptions = ClientSubscriptions()
        self.times = LogTimes()
        self.channels: dict[str, foxglove.Channel] = {}  # topic -> channel
        self.offers: dict[int, tuple[topics.TopicOffer, bool]] = {}  # id -> (offer, stamped)
        self.forwarding: dict[int, tuple[object, foxglove.Channel, bool]] = {}
        self.clock_channel: int | None = None
        self.skipped: set[str] = set()
        self._next_time_broadcast = 0
        self.forwarded = 0
        self._closed = False
        # Forwarding subscriptions live on a node no executor spins: ``poll`` takes from them.
        self.taker = rclpy.create_node(
            f'{self.get_name()}_taker',
            namespace=self.get_namespace(),
            context=self.context,
            start_parameter_services=False,
        )
        self.sdk_context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=f'hexapod /{namespace}',
                host=address,
                port=port,
                capabilities=[Capability.Time],
                server_listener=_Listener(self.client_subscriptions),
                context=self.sdk_context,
            )
        except RuntimeError as exc:
            self.taker.destroy_node()
            raise ConfigError(
                f'foxglove.address/foxglove.port: cannot serve on {address}:{port}: {exc}'
            ) from None
        self.url = f'ws://{address}:{self.server.port}'
        self.discover()
        self.create_timer(discovery, self.discover)
        self.create_timer(poll, self.poll)
        self.get_logger().info(
            f'live view on {self.url} (Foxglove: Open connection, Foxglove WebSocket): '
            f'{len(self.channels)} topics of /{namespace}, more as they appear'
        )

    # --- channels: one per topic of the graph ------------------------------------------------

    def discover(self) -> None:
        """Advertise the graph's new topics, unadvertise the ones that left it."""
        if self._closed:
            return
        listed = dict(topics.graph_topics(self, self.selection))
        for topic in [t for t in self.channels if t not in listed]:
            self._close_channel(topic)
        for topic, types in listed.items():
            if topic in self.channels or topic in self.skipped:
                continue
            try:
                found = topics.offer(self, topic, types)
                if found is None:  # only subscribers so far
                    continue
                definition = msgdefs.message_definition(found.type_name)
            except (topics.TopicError, msgdefs.MessageDefinitionError) as exc:
                self.skipped.add(topic)
                self.get_logger().warning(f'not serving {topic}: {exc}')
                continue
            channel = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=found.type_name, encoding='ros2msg', data=definition.encode()
                ),
                message_encoding='cdr',
                context=self.sdk_context,
            )
            self.channels[topic] = channel
            self.offers[channel.id()] = (found, msgdefs.starts_with_stamp(definition))
            if topic == '/clock':
                self.clock_channel = channel.id()

    def _close_channel(self, topic: str) -> None:
        channel = self.channels.pop(topic)
        cid = channel.id()
        self._stop(cid)
        self.offers.pop(cid, None)
        self.client_subscriptions.forget(cid)
        if cid == self.clock_channel:
            self.clock_channel = None
        channel.close()

    # --- forwarding: DDS subscriptions for exactly the channels clients want -----------------

    def poll(self) -> None:
        """Follow the clients' subscriptions, then send what waits on every forwarded topic."""
        if self._closed:
            return
        wanted = {cid for cid in self.client_subscriptions.update() if cid in self.offers}
        if wanted and self.clock_channel is not None:
            wanted.add(self.clock_channel)  # the time of unstamped messages, the server time
        for cid in [c for c in self.forwarding if c not in wanted]:
            self._stop(cid)
        for cid in sorted(wanted - set(self.forwarding)):
            self._start(cid)
        clock = self.forwarding.get(self.clock_channel)
        if clock is not None:  # first: its stamps time the unstamped messages that follow
            self._send(*clock)
        for cid, entry in self.forwarding.items():
            if cid != self.clock_channel:
                self._send(*entry)
        if clock is not None and self.times.latest:
            now = time.monotonic_ns()
            if now >= self._next_time_broadcast:
                self._next_time_broadcast = now + TIME_BROADCAST_PERIOD_NS
                self.server.broadcast_time(self.times.latest)

    def _send(self, sub, channel: foxglove.Channel, stamped: bool) -> None:
        times = self.times
        for data in topics.take_raw(sub):
            t = times.latest
            if stamped:
                with contextlib.suppress(cdr.CdrError):  # then the newest stamp seen
                    t = times.stamped(cdr.read_stamp(data))
            channel.log(data, log_time=t)
            self.forwarded += 1

    def _start(self, cid: int) -> None:
        found, stamped = self.offers[cid]
        sub = topics.subscribe_raw(self.taker, found, _never_called, self.depth, best_effort=True)
        self.forwarding[cid] = (sub, self.channels[found.topic], stamped)
        clients = self.client_subscriptions.counts.get(cid, 0)
        self.get_logger().info(f'forwarding {found.topic} ({clients} client subscriptions)')

    def _stop(self, cid: int) -> None:
        entry = self.forwarding.pop(cid, None)
        if entry is not None:
            self.taker.destroy_subscription(entry[0])
            self.get_logger().info(f'no client on {self.offers[cid][0].topic}: unsubscribed')

    def close(self) -> None:
        """Stop the server and drop every subscription (idempotent; run_node calls it)."""
        if self._closed:
            return
        self._closed = True
        self.get_logger().info(
            f'live view closed: {self.forwarded} messages forwarded, '
            f'{time.process_time():.2f} s of CPU in this process'
        )
        try:
            for cid in list(self.forwarding):
                self.taker.destroy_subscription(self.forwarding.pop(cid)[0])
            for channel in self.channels.values():
                channel.close()
            self.taker.destroy_node()
        except Exception as exc:  # the context may be gone already (SIGINT)
            self.get_logger().warning(f'closing the live view: {exc!r}')
        finally:
            self.server.stop()


def _never_called(_data) -> None:  # the callback of a polled subscription (no executor)
    raise AssertionError('a polled live-view subscription was dispatched by an executor')


def main(args=None) -> int:
    return run_node(FoxgloveNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
