"""The live view's policy, without DDS or a server: which topics to take from the graph, and
which time to give each forwarded message (the ``foxglove`` node feeds it and applies it).

- :class:`ClientSubscriptions`: the WebSocket server reports each client's subscribe and
  unsubscribe from its own thread; the node's executor thread asks, at its own pace, which
  channels have a client now, and takes exactly those topics from the graph (nothing at all
  without a client).
- :class:`LogTimes`: the graph runs on sim time (stamps are plant ticks), so a message's log
  time is its header stamp when its type starts with one, else the newest stamp seen (the
  ``/clock`` the view follows while any client subscribes): live plots and a recorded log of
  the same run then share one time axis.
"""

from __future__ import annotations

import collections
import threading


class ClientSubscriptions:
    """Per-channel client counts, fed from any thread, read on one.

    :meth:`subscribe` / :meth:`unsubscribe` (thread-safe and cheap: they only queue the event)
    come from the server's thread; :meth:`update` (on the node's thread) applies what was queued
    and returns the channels some client subscribes to now. An unsubscribe without a matching
    subscribe (e.g. of a channel :meth:`forget` dropped) is ignored.
    """

    def __init__(self):
        self._events: collections.deque[tuple[int, int]] = collections.deque()
        self._lock = threading.Lock()
        self.counts: dict[int, int] = {}

    def subscribe(self, channel: int) -> None:
        with self._lock:
            self._events.append((channel, 1))

    def unsubscribe(self, channel: int) -> None:
        with self._lock:
            self._events.append((channel, -1))

    def forget(self, channel: int) -> None:
        """The channel is gone (closed by the node): drop its count (the server also reports
        its clients' unsubscribes, which are then ignored)."""
        with self._lock:
            self._events.append((channel, 0))

    def update(self) -> set[int]:
        with self._lock:
            events = list(self._events)
            self._events.clear()
        for channel, delta in events:
            n = self.counts.get(channel, 0) + delta if delta else 0
            if n > 0:
                self.counts[channel] = n
            else:
                self.counts.pop(channel, None)
        return set(self.counts)


class LogTimes:
    """The log time of each forwarded message: its stamp (ns) when it has one, else the newest
    stamp seen on any forwarded topic (0 before the first)."""

    __slots__ = ('latest',)

    def __init__(self):
        self.latest = 0

    def stamped(self, stamp_ns: int) -> int:
        if stamp_ns > self.latest:
            self.latest = stamp_ns
        return stamp_ns

    def unstamped(self) -> int:
        return self.latest
