"""The ROS side of MCAP logs: the recorder a node embeds (the plant) and the
rclpy helpers the logs need (message classes from type names, QoS <-> rosbag2 dicts, decoding
recorded messages into real rclpy objects).

``TopicRecorder`` records without decoding: ``raw=True`` subscriptions hand it CDR bytes that go
straight into :class:`hexapod_sim.mcap_log.LogWriter`. It finds topics by graph introspection
(``get_topic_names_and_types`` every ``discovery_period`` s), so topics that appear later are
recorded too, and subscribes to each with a QoS its publishers can match (rosbag2's
``adapt_request_to_offers``: reliable if every publisher is, transient-local if every publisher
is, so latched topics such as ``guard/state`` deliver their last sample; a deep keep-last history
so nothing is dropped). It records the publishers' offered QoS and type hash as channel metadata.
Which topics, their publishers' offers and the raw subscriptions are
:mod:`hexapod_kinematics.ros.topics`, shared with the live view.

Timestamps (decided here, documented in the log's ``custom_data``):

- ``log_time``: the recorder's clock when the message was received (or, for ``record_own``, when
  it was handed over). By default the node's ROS clock, i.e. sim time under ``use_sim_time``,
  which is what rosbag2 records; the plant passes its own simulated clock, so a lockstep log is in
  sim time.
- ``publish_time``: for types whose first field is a ``std_msgs/Header`` (or a
  ``builtin_interfaces/Time``, e.g. ``/clock``) the stamp read from the CDR bytes (8 bytes, no
  decoding); otherwise equal to ``log_time``. (The DDS source timestamp would need message-info
  callbacks, which the 7.1.6 ``EventsExecutor`` rejects with a SystemError.)

The owner finalises the file with :meth:`TopicRecorder.close` from its shutdown path (rclpy turns
SIGINT/SIGTERM into ``ExternalShutdownException``, ``run_node`` then calls ``node.close()``).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message

from hexapod_kinematics import msgdefs
from hexapod_kinematics.ros import topics as graph
from hexapod_kinematics.ros.topics import (  # noqa: F401 (re-exported: the recorder's API)
    DEFAULT_EXTRA_TOPICS,
    INFRASTRUCTURE_TOPICS,
    message_class,
    type_name_of,
)
from hexapod_sim.mcap_log import (
    DURATION_INFINITE_NS,
    LogMessage,
    LogWriter,
    publish_time_ns,
    qos_profile,
    starts_with_stamp,
)

# --- decoding ----------------------------------------------------------------------------------


def deserialize(message: LogMessage) -> Any:
    """A recorded message as a real rclpy message object (``rclpy.serialization``)."""
    return deserialize_message(message.data, message_class(message.type_name))


# --- QoS --------------------------------------------------------------------------------------

_HISTORY = {
    HistoryPolicy.SYSTEM_DEFAULT: 'system_default',
    HistoryPolicy.KEEP_LAST: 'keep_last',
    HistoryPolicy.KEEP_ALL: 'keep_all',
    HistoryPolicy.UNKNOWN: 'unknown',
}
_RELIABILITY = {
    ReliabilityPolicy.SYSTEM_DEFAULT: 'system_default',
    ReliabilityPolicy.RELIABLE: 'reliable',
    ReliabilityPolicy.BEST_EFFORT: 'best_effort',
    ReliabilityPolicy.UNKNOWN: 'unknown',
    ReliabilityPolicy.BEST_AVAILABLE: 'best_available',
}
_DURABILITY = {
    DurabilityPolicy.SYSTEM_DEFAULT: 'system_default',
    DurabilityPolicy.TRANSIENT_LOCAL: 'transient_local',
    DurabilityPolicy.VOLATILE: 'volatile',
    DurabilityPolicy.UNKNOWN: 'unknown',
    DurabilityPolicy.BEST_AVAILABLE: 'best_available',
}
_LIVELINESS = {
    LivelinessPolicy.SYSTEM_DEFAULT: 'system_default',
    LivelinessPolicy.AUTOMATIC: 'automatic',
    LivelinessPolicy.MANUAL_BY_TOPIC: 'manual_by_topic',
    LivelinessPolicy.UNKNOWN: 'unknown',
    LivelinessPolicy.BEST_AVAILABLE: 'best_available',
}


def qos_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """An rclpy QoSProfile as the rosbag2 (Jazzy) QoS dict of :func:`mcap_log.qos_profile`."""
    return qos_profile(
        history=_HISTORY.get(profile.history, 'unknown'),
        depth=profile.depth,
        reliability=_RELIABILITY.get(profile.reliability, 'unknown'),
        durability=_DURABILITY.get(profile.durability, 'unknown'),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=_LIVELINESS.get(profile.liveliness, 'unknown'),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


def _duration(d: dict | None) -> Duration:
    if not d:
        return Duration()
    ns = int(d.get('sec', 0)) * 1_000_000_000 + int(d.get('nsec', 0))
    return Duration(nanoseconds=min(ns, DURATION_INFINITE_NS))


def replay_qos(profiles: Sequence[dict[str, Any]], min_depth: int = 100) -> QoSProfile:
    """The publisher QoS that re-offers what the recorded publishers offered.

    Reliability and durability come from the recorded profiles (reliable / transient-local only if
    every recorded publisher offered it, as rosbag2's ``adapt_offer_to_recorded_offers``); history
    is keep-last, ``min_depth`` deep for volatile topics (so a reliable subscriber keeps up) and
    the recorded depth for transient-local ones (a late joiner gets what the original publisher
    latched). No profiles: reliable, volatile.
    """
    profiles = list(profiles)
    reliable = all(p.get('reliability') != 'best_effort' for p in profiles)
    latched = bool(profiles) and all(p.get('durability') == 'transient_local' for p in profiles)
    depths = [int(p.get('depth', 0)) for p in profiles if p.get('history') == 'keep_last']
    if latched:
        depth = max(depths, default=1) or 1
    else:
        depth = max([min_depth, *depths])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def recording_qos(publisher_profiles: Sequence[QoSProfile], depth: int = 1000) -> QoSProfile:
    """Subscription QoS that matches every publisher (rosbag2 ``adapt_request_to_offers``):
    reliable only if all publishers are reliable, transient-local only if all are; keep-last
    ``depth`` so a burst is not dropped before the executor takes it
    (:func:`hexapod_kinematics.ros.topics.subscription_qos`)."""
    return graph.subscription_qos(publisher_profiles, depth)


# --- the recorder -------------------------------------------------------------------------------


def _never_called(_data) -> None:  # the callback of a polled subscription (no executor)
    raise AssertionError('a polled recorder subscription was dispatched by an executor')


class TopicRecorder:
    """Records a node's view of the graph into a :class:`LogWriter`.

    Parameters
    ----------
    node : rclpy.node.Node
        The owner; subscriptions and the discovery timer live on it (and on its executor).
    writer : LogWriter
        The log; :meth:`close` finishes it.
    namespace : str or None
        Record every topic under ``/<namespace>/`` (default ``hexapod``); None: every topic.
    extra_topics : iterable of str
        Fully qualified topics recorded as well (default ``/clock``, ``/diagnostics``).
    depth : int
        Keep-last depth of the recording subscriptions.
    qos : QoSProfile, optional
        One subscription QoS for every topic instead of the one adapted to each topic's
        publishers (:func:`recording_qos`).
    discovery_period : float
        Seconds between graph scans (also when the writer's open chunk is checked for age).
    clock : callable returning int ns, optional
        The log-time clock; default the node's ROS time (sim time under ``use_sim_time``).
    exclude : iterable of str
        Fully qualified topics never recorded.
    own : iterable of Publisher
        The node's own publishers whose messages it hands over with :meth:`record_own`;
        declared before the first graph scan, so they are never also subscribed over DDS.
    polled : bool
        False (default): the subscriptions deliver through the node's executor, one callback a
        message, and a timer rescans the graph. True: ``node`` must be in no executor; the owner
        calls :meth:`drain` (takes every waiting message straight from each subscription, ~3 µs a
        message and ~1 µs an empty topic against ~30 µs an executor callback) and
        :meth:`maintain` (graph scan, chunk age) when it has time. The plant does this so that
        recording never sits between its publication and the command answering it. Messages
        wait in each subscription's keep-last ``depth`` queue until drained, so the owner must
        drain more often than ``depth`` messages arrive on one topic.
    """

    def __init__(
        self,
        node: Node,
        writer: LogWriter,
        namespace: str | None = 'hexapod',
        extra_topics: Iterable[str] = DEFAULT_EXTRA_TOPICS,
        *,
        depth: int = 1000,
        qos: QoSProfile | None = None,
        discovery_period: float = 0.5,
        clock: Callable[[], int] | None = None,
        exclude: Iterable[str] = (),
        own: Iterable[Publisher] = (),
        polled: bool = False,
    ):
        self.node = node
        self.polled = bool(polled)
        self._polled: list[tuple[Any, int, bool]] = []  # (subscription, channel, stamped)
        self._discovery_period_ns = int(discovery_period * 1e9)
        self._next_maintain = 0
        self.writer = writer
        self.selection = graph.TopicSelection(namespace, extra_topics, exclude)
        self.depth = int(depth)
        self.qos = qos
        self._fixed_clock = clock
        self._now = clock if clock is not None else self._ros_clock()
        self._subscriptions: dict[str, Any] = {}
        self._own: dict[Any, tuple[int, bool]] = {}  # topic/publisher -> (channel, stamped)
        self._skipped: set[str] = set()
        self._taps: list = []
        self._scan: list[tuple[str, list[str]]] = []  # maintain's scan still to do
        self._closed = False
        for publisher in own:
            self.add_own(publisher)
        self._timer = None if self.polled else node.create_timer(discovery_period, self._tick)
        self.discover()

    @property
    def topics(self) -> list[str]:
        """Topics being recorded (subscribed or own)."""
        own = [self.writer.channel_topic(c) for c, _ in self._own.values()]
        return sorted(set(self._subscriptions) | set(own))

    def owns(self, topic: str | Publisher) -> bool:
        """``topic`` (a name or Publisher) was declared with ``own``/:meth:`add_own`."""
        return topic in self._own

    def _ros_clock(self) -> Callable[[], int]:
        """The node's ROS time: its clock under ``use_sim_time``, else the system clock, which
        is what ROS time is then (``time.time_ns``: 0.1 µs a call against 3.5-7 µs for
        ``Clock.now()``; re-checked every discovery tick)."""
        if self.node.get_parameter('use_sim_time').value:
            ros_clock = self.node.get_clock()
            return lambda: ros_clock.now().nanoseconds
        return time.time_ns

    def _tick(self) -> None:
        if self._closed:
            return
        if self._fixed_clock is None:
            self._now = self._ros_clock()
        self.discover()
        self.writer.flush_if_due()

    def discover(self) -> list[str]:
        """Subscribe to every wanted topic that has a publisher now; return the new ones."""
        if self._closed:
            return []
        new = []
        for topic, types in self._candidates():
            if self._subscribe(topic, types):
                new.append(topic)
        return new

    def _candidates(self) -> list[tuple[str, list[str]]]:
        """The graph's wanted topics not recorded yet (one graph query)."""
        own_topics = {self.writer.channel_topic(c) for c, _ in self._own.values()}
        taken = (self._subscriptions, own_topics, self._skipped)
        return graph.graph_topics(
            self.node, self.selection, lambda topic: any(topic in t for t in taken)
        )

    def _subscribe(self, topic: str, types: list[str]) -> bool:
        """Record ``topic`` if it has a publisher (whose QoS the subscription adapts to)."""
        if topic in self._subscriptions:
            return False
        try:
            found = graph.offer(self.node, topic, types)
            if found is None:  # only subscribers so far: wait for a publisher's QoS
                return False
            cid = self.writer.add_channel(
                topic,
                found.type_name,
                [qos_to_dict(q) for q in found.qos_profiles],
                type_hash=found.type_hash,
            )
        except (msgdefs.MessageDefinitionError, ValueError) as exc:  # TopicError too
            self._skip(topic, str(exc))
            return False
        stamped = starts_with_stamp(self.writer.definition(found.type_name))
        callback = functools.partial(
            self._on_stamped if stamped else self._on_message, self.writer.write, cid
        )
        if self.polled:
            callback = _never_called
        sub = graph.subscribe_raw(self.node, found, callback, self.depth, self.qos)
        self._subscriptions[topic] = sub
        if self.polled:
            self._polled.append((sub, cid, stamped))
        return True

    def drain(self) -> int:
        """Polled mode: record every message waiting on every subscription; returns how many."""
        if self._closed:
            return 0
        now, write, n = self._now(), self.writer.write, 0
        for sub, cid, stamped in self._polled:
            for data in graph.take_raw(sub):
                write(cid, now, data, publish_time_ns(data, now) if stamped else now)
                n += 1
        return n

    def maintain(self, now_ns: int) -> list[str]:
        """Polled mode: rescan the graph once a ``discovery_period`` (``now_ns`` on any monotonic
        clock) one graph query per call, so that no call costs much (a full scan is ~1-2 ms
        here, more than a 1 kHz tick): the topic list in one call, then one candidate topic's
        publishers per call. Returns the topics newly subscribed."""
        if self._scan:
            topic, types = self._scan.pop()
            return [topic] if self._subscribe(topic, types) else []
        if now_ns < self._next_maintain:
            return []
        self._next_maintain = now_ns + self._discovery_period_ns
        if self._fixed_clock is None:
            self._now = self._ros_clock()
        self._scan = self._candidates()
        self.writer.flush_if_due()
        return []

    def unmatched(self) -> list[str]:
        """Recorded topics whose subscription has no matched publisher yet: once this is empty,
        nothing sent from now on is lost to discovery."""
        return [t for t, sub in self._subscriptions.items() if sub.get_publisher_count() == 0]

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.node.get_logger().warning(f'recorder: not recording {topic}: {why}')

    # The two hot-path callbacks: CDR bytes in, one write, nothing decoded.
    def _on_message(self, write, cid: int, data: bytes) -> None:
        t = self._now()
        write(cid, t, data, t)

    def _on_stamped(self, write, cid: int, data: bytes) -> None:
        t = self._now()
        write(cid, t, data, publish_time_ns(data, t))

    def record_own(
        self,
        topic: str | Publisher,
        msg_class: type | None = None,
        data: Any = None,
        *,
        log_time_ns: int | None = None,
        qos: QoSProfile | None = None,
    ) -> None:
        """Record a message the node itself publishes, without a DDS round trip.

        ``topic``: the Publisher (its name, type and QoS are used) or a topic name (relative names
        are resolved in the node's namespace; then give ``msg_class`` and optionally ``qos``).
        ``data``: the message or, cheapest, its CDR bytes: serialise once with
        ``serialize_message``, then ``publisher.publish(data)`` and
        ``record_own(publisher, data=data)``.
        Any DDS subscription the recorder holds on that topic is dropped, so nothing is recorded
        twice.
        """
        if self._closed:
            return
        entry = self._own.get(topic)
        if entry is None:
            entry = self.add_own(topic, msg_class, qos)
        cid, stamped = entry
        if not isinstance(data, bytes):
            data = serialize_message(data)
        t = self._now() if log_time_ns is None else log_time_ns
        self.writer.write(cid, t, data, publish_time_ns(data, t) if stamped else t)

    def add_own(
        self, topic: str | Publisher, msg_class: type | None = None, qos: QoSProfile | None = None
    ) -> tuple[int, bool]:
        """Declare an own topic (else the first ``record_own`` does it) and drop any DDS
        subscription the recorder holds on it; if the graph scan got there first, the channel
        keeps the QoS it recorded then. Returns (channel id, stamped)."""
        if topic in self._own:
            return self._own[topic]
        if isinstance(topic, Publisher):
            name, msg_class, qos = topic.topic_name, topic.msg_type, topic.qos_profile
        else:
            if msg_class is None:
                raise ValueError(f'record_own({topic!r}): give msg_class with a topic name')
            name = self.node.resolve_topic_name(topic)
        type_name = type_name_of(msg_class)
        profiles = [qos_to_dict(qos)] if qos is not None else []
        cid = self.writer.add_channel(name, type_name, profiles)
        sub = self._subscriptions.pop(name, None)
        if sub is not None:
            self._polled = [entry for entry in self._polled if entry[0] is not sub]
            self.node.destroy_subscription(sub)
        entry = (cid, starts_with_stamp(self.writer.definition(type_name)))
        self._own[topic] = entry
        return entry

    def tap(self, publishers: Iterable) -> None:
        """Record in-process loop publishers (``hexapod_kinematics.ros.tap.LoopPublisher``)
        through their taps: each message is written when it is published, with no DDS
        subscription (and any the graph scan made is dropped)."""
        derives = getattr(self.writer, 'derives_publish_time', False)
        for lp in publishers:
            cid, stamped = self.add_own(lp.publisher)
            if derives and self._fixed_clock is not None and hasattr(self.writer, 'tap_for'):
                lp.tap = self.writer.tap_for(cid, self._fixed_clock)  # what _tapped_derived does
            else:
                tapped = self._tapped_derived if derives else self._tapped
                lp.tap = functools.partial(tapped, cid, stamped)
            self._taps.append(lp)

    def _tapped(self, cid: int, stamped: bool, data: bytes) -> None:
        t = self._now()
        self.writer.write(cid, t, data, publish_time_ns(data, t) if stamped else t)

    def _tapped_derived(self, cid: int, _stamped: bool, data: bytes) -> None:
        self.writer.write(cid, self._now(), data)  # the writer reads the header stamp

    def close(self) -> None:
        """Stop recording and finish the log (idempotent)."""
        if self._closed:
            return
        for lp in self._taps:
            lp.tap = None
        if self.polled:  # what is still queued (the final drain)
            try:
                self.drain()
            except Exception as exc:  # a context already shut down: finish the file anyway
                print(f'recorder: final drain: {exc!r}', file=sys.stderr)
        self._closed = True
        try:  # the node or its context may already be gone at shutdown: finish the file anyway
            if self._timer is not None:
                self._timer.cancel()
                self.node.destroy_timer(self._timer)
            for sub in self._subscriptions.values():
                self.node.destroy_subscription(sub)
        except Exception as exc:
            print(f'recorder: while unsubscribing: {exc!r}', file=sys.stderr)
        finally:
            self._subscriptions.clear()
            self.writer.finish()
