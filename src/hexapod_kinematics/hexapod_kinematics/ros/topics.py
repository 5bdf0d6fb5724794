"""The graph's topics as a generic client sees them: which topics of a namespace exist, what
their publishers offer, and raw (``raw=True``, CDR bytes, nothing decoded) subscriptions whose
QoS matches every publisher. One implementation for every node that takes "all the topics":
the plant's recorder (``hexapod_sim.ros.recorder``) and the live view
(``hexapod_control.nodes.foxglove``).

- :class:`TopicSelection`: every topic under ``/<namespace>/`` plus a few global ones
  (``/clock``, ``/diagnostics``), never the per-node infrastructure topics.
- :func:`graph_topics`: the selected topics of the graph, one graph query.
- :func:`offer`: what the publishers of one topic offer (type, message class, QoS, type hash);
  None while the topic has no publisher.
- :func:`subscription_qos`: rosbag2's ``adapt_request_to_offers``.
- :func:`subscribe_raw`: the raw subscription with that QoS; :func:`take_raw`: what waits on
  one that no executor dispatches (a polled subscription: a take costs a few µs, an executor
  callback tens).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hexapod_kinematics import msgdefs

DEFAULT_EXTRA_TOPICS = ('/clock', '/diagnostics')
# Never taken unless asked for by name: per-node infrastructure topics.
INFRASTRUCTURE_TOPICS = frozenset(('/rosout', '/parameter_events'))


class TopicError(ValueError):
    """A topic that cannot be taken as it is (several types, a type that is not installed)."""


@functools.cache
def message_class(type_name: str) -> type:
    """``'geometry_msgs/msg/PoseStamped'`` -> the rclpy class (what
    ``rosidl_runtime_py.utilities.get_message`` does; that package is not on PyPI)."""
    pkg, ns, name = msgdefs.split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError) as exc:
        raise msgdefs.MessageDefinitionError(
            f'message type {type_name!r} is not importable ({exc})'
        ) from None


def type_name_of(msg_class: type) -> str:
    """``geometry_msgs.msg.PoseStamped`` -> ``'geometry_msgs/msg/PoseStamped'``."""
    pkg, ns = msg_class.__module__.split('.')[:2]
    return f'{pkg}/{ns}/{msg_class.__name__}'


class TopicSelection:
    """Which topics of the graph a client takes.

    ``namespace``: every topic under ``/<namespace>/`` (None or '': every topic);
    ``extra_topics``: fully qualified topics taken as well; ``exclude``: never taken. The
    infrastructure topics (``/rosout``, ``/parameter_events``) only when named in
    ``extra_topics``.
    """

    def __init__(
        self,
        namespace: str | None = 'hexapod',
        extra_topics: Iterable[str] = DEFAULT_EXTRA_TOPICS,
        exclude: Iterable[str] = (),
    ):
        ns = (namespace or '').strip('/')
        self.prefix = f'/{ns}/' if ns else '/'
        self.extra_topics = frozenset(extra_topics)
        self.exclude = frozenset(exclude)

    def __contains__(self, topic: str) -> bool:
        if topic in self.exclude:
            return False
        if topic in self.extra_topics:
            return True
        return topic.startswith(self.prefix) and topic not in INFRASTRUCTURE_TOPICS


def graph_topics(
    node: Node, selection: TopicSelection, skip: Callable[[str], bool] | None = None
) -> list[tuple[str, list[str]]]:
    """``(topic, types)`` of the graph's selected topics that ``skip`` does not refuse (one
    graph query, ~0.1-1 ms: callers on a loop thread spread their scans)."""
    return [
        (topic, types)
        for topic, types in node.get_topic_names_and_types()
        if topic in selection and not (skip is not None and skip(topic))
    ]


@dataclasses.dataclass(frozen=True)
class TopicOffer:
    """What the publishers of one topic offer."""

    topic: str
    type_name: str
    msg_class: type
    publishers: tuple[Any, ...]  # rclpy TopicEndpointInfo

    @property
    def qos_profiles(self) -> list[QoSProfile]:
        return [p.qos_profile for p in self.publishers]

    @property
    def type_hash(self) -> str | None:
        """The RIHS01 type hash the first publisher reports (None if it reports none)."""
        text = str(self.publishers[0].topic_type_hash) if self.publishers else ''
        return text if text.startswith('RIHS') else None


def offer(node: Node, topic: str, types: Sequence[str]) -> TopicOffer | None:
    """What the publishers of ``topic`` (with the ``types`` the graph lists for it) offer; None
    while it has none (only subscribers so far: wait for a publisher's QoS). Raises
    :class:`TopicError` when the topic has several types or its type is not installed."""
    infos = node.get_publishers_info_by_topic(topic)
    if not infos:
        return None
    if len(types) != 1:
        raise TopicError(f'has several types {list(types)}')
    try:
        cls = message_class(types[0])
    except msgdefs.MessageDefinitionError as exc:
        raise TopicError(str(exc)) from None
    return TopicOffer(topic, types[0], cls, tuple(infos))


def subscription_qos(
    publisher_profiles: Sequence[QoSProfile], depth: int = 1000, *, best_effort: bool = False
) -> QoSProfile:
    """Subscription QoS that matches every publisher (rosbag2 ``adapt_request_to_offers``):
    reliable only if all publishers are reliable, transient-local only if all are; keep-last
    ``depth`` so a burst is not dropped before the executor takes it.

    ``best_effort``: best effort even from reliable publishers (a viewer that must never make a
    loop publisher keep samples or resend them for it), except on latched topics, whose last
    sample a late joiner gets only reliably.
    """
    pubs = list(publisher_profiles)
    reliable = bool(pubs) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
    latched = bool(pubs) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
    if best_effort and not latched:
        reliable = False
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def subscribe_raw(
    node: Node,
    found: TopicOffer,
    callback: Callable[[bytes], None],
    depth: int,
    qos: QoSProfile | None = None,
    *,
    best_effort: bool = False,
):
    """A ``raw=True`` subscription to ``found.topic`` (the callback gets the CDR bytes) with
    ``qos`` or the QoS adapted to its publishers (:func:`subscription_qos`)."""
    qos = qos or subscription_qos(found.qos_profiles, depth, best_effort=best_effort)
    return node.create_subscription(found.msg_class, found.topic, callback, qos, raw=True)


def take_raw(sub) -> Iterator[bytes]:
    """The CDR bytes of every message waiting on a raw subscription, oldest first (for a
    subscription on a node no executor spins, polled by its owner)."""
    handle, msg_type = sub.handle, sub.msg_type
    while True:
        with handle:
            taken = handle.take_message(msg_type, True)
        if taken is None:
            return
        yield taken[0]
