"""Loop publishers with a tap: a recorder in the same process receives their bytes directly.

The loop's nodes publish CDR bytes (``cdr``). Published through a ``LoopPublisher``, the same
bytes also go to a tap, when one is attached: the plant's recorder attaches one to every loop
publisher of its process (all of them in the composed layout), so recording a message costs a
function call on the publishing thread instead of a DDS delivery to one more reader and a take
(~7 µs a message here), and nothing is decoded. Topics published in other processes are still
recorded over DDS.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile

Tap = Callable[[bytes], None]

_registry: weakref.WeakSet[LoopPublisher] = weakref.WeakSet()


class LoopPublisher:
    """A publisher of CDR bytes (``publish(data)``) with an optional tap."""

    __slots__ = ('__weakref__', '_handle', 'context', 'msg_type', 'publisher', 'tap', 'topic')

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile):
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self._handle = self.publisher.handle  # rclpy's own publish() ends in its publish_raw
        self.topic = self.publisher.topic_name  # fully qualified
        self.msg_type = msg_type
        self.context = node.context
        self.tap: Tap | None = None
        _registry.add(self)

    def publish(self, data: bytes) -> None:
        if type(data) is bytes:  # what Publisher.publish does for bytes, without its checks
            handle = self._handle
            with handle:
                handle.publish_raw(data)
        else:
            self.publisher.publish(data)  # a message object, or a TypeError
        tap = self.tap
        if tap is not None:
            tap(data)

    @property
    def qos_profile(self) -> QoSProfile:
        return self.publisher.qos_profile

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


def loop_publishers(context) -> list[LoopPublisher]:
    """The live loop publishers created in ``context`` (an ``rclpy.Context``)."""
    return [p for p in list(_registry) if p.context is context]
