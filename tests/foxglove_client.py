"""A small client of the Foxglove WebSocket protocol (what the Foxglove app speaks to
``foxglove_bridge`` and to the ``foxglove`` node), for the tests and the live-view benchmark.

Frames (foxglove-sdk 0.30, subprotocol ``foxglove.sdk.v1``; older servers speak
``foxglove.websocket.v1``): JSON text frames ``serverInfo``, ``advertise`` (channels with
``id``, ``topic``, ``encoding``, ``schemaName``, ``schemaEncoding``, ``schema``),
``unadvertise``, ``status``; binary frames opcode 0x01 message data (uint32 subscription id,
uint64 log time ns, payload) and 0x02 time (uint64 ns). The client sends ``subscribe`` /
``unsubscribe`` as JSON.
"""

from __future__ import annotations

import json
import struct
import time
from typing import Any, NamedTuple

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01
TIME = 0x02
_MESSAGE_HEADER = struct.Struct('<BIQ')
_TIME = struct.Struct('<BQ')


class Message(NamedTuple):
    subscription: int
    log_time_ns: int
    data: bytes


class FoxgloveClient:
    """One connection; :meth:`pump` reads frames and files them by kind."""

    def __init__(self, url: str, subprotocol: str = SUBPROTOCOL, timeout: float = 10.0):
        self.ws = connect(url, subprotocols=[subprotocol], open_timeout=timeout, legacy=True)
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.messages: list[Message] = []
        self.times: list[int] = []
        self.closed = False

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.ws.close()

    def send(self, frame: bytes | str | dict) -> None:
        self.ws.send(json.dumps(frame) if isinstance(frame, dict) else frame)

    def subscribe(self, subscriptions: dict[int, int]) -> None:
        """``{subscription id: channel id}``."""
        items = [{'id': s, 'channelId': c} for s, c in subscriptions.items()]
        self.send({'op': 'subscribe', 'subscriptions': items})

    def unsubscribe(self, subscription_ids) -> None:
        self.send({'op': 'unsubscribe', 'subscriptionIds': list(subscription_ids)})

    def pump(self, timeout: float) -> bool:
        """Read one frame (waiting up to ``timeout`` s); False if none came or the server
        closed the connection."""
        try:
            frame = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get('op')
            if op == 'serverInfo':
                self.server_info = msg
            elif op == 'advertise':
                self.channels.update({c['id']: c for c in msg['channels']})
            elif op == 'unadvertise':
                for cid in msg['channelIds']:
                    self.channels.pop(cid, None)
            elif op == 'status':
                self.statuses.append(msg)
        elif frame[0] == MESSAGE_DATA:
            _, sub, t = _MESSAGE_HEADER.unpack_from(frame)
            self.messages.append(Message(sub, t, bytes(frame[_MESSAGE_HEADER.size :])))
        elif frame[0] == TIME:
            self.times.append(_TIME.unpack_from(frame)[1])
        return True

    def pump_until(self, predicate, timeout: float) -> bool:
        """Read frames until ``predicate()`` holds (True) or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0 or self.closed:
                return False
            self.pump(min(left, 0.5))
        return True

    def channel(self, topic: str) -> dict[str, Any] | None:
        return next((c for c in self.channels.values() if c['topic'] == topic), None)

    def wait_for_channels(self, topics, timeout: float) -> dict[str, dict[str, Any]]:
        """The advertised channels of ``topics`` (AssertionError naming the missing ones)."""
        topics = list(topics)
        self.pump_until(lambda: all(self.channel(t) for t in topics), timeout)
        missing = [t for t in topics if self.channel(t) is None]
        assert not missing, f'not advertised within {timeout} s: {missing}'
        return {t: self.channel(t) for t in topics}


def decoder(channel: dict[str, Any]):
    """A decoder of the channel's CDR payloads built from the schema the server advertised
    (``mcap_ros2``, as the Foxglove app decodes them)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    assert channel['encoding'] == 'cdr', channel
    assert channel['schemaEncoding'] == 'ros2msg', channel
    schema = Schema(
        id=1,
        name=channel['schemaName'],
        encoding='ros2msg',
        data=channel['schema'].encode(),
    )
    return DecoderFactory().decoder_for('cdr', schema)
