"""Who sent a loop message: the publisher of each sample, and gates that admit only one.

A loop input must come from one publisher: the plant's commands from the controller that closed
the loop with it, the measurements from the plant, ``/clock`` from this graph's plant. Another
publisher on such a topic (a test tool, ``replay`` into a live graph, a second graph started on
the same domain and namespace) must neither drive the platform nor poison a node's state.

rclpy 7.1.6 does not say who sent a message: its message info has timestamps and sequence
numbers only (no publisher GID), and the ``EventsExecutor`` fails on message-info callbacks
(``SystemError``). rcl does: ``rcl_take_serialized_message`` fills ``rmw_message_info_t``, whose
``publisher_gid`` is the DDS writer's GUID, the ``endpoint_gid`` that
``Node.get_publishers_info_by_topic`` lists with the node's name. ``RclTaker`` calls it through
ctypes on a subscription that no executor spins.

``SourceGate`` sits beside a node's loop subscription (which the executor dispatches as before):

- fast path, one publisher matched since the gate last checked: admit (one ``take_event`` of the
  subscription's MATCHED status, ~0.8 µs: its cumulative ``total_count`` changes whenever any
  publisher matched since, so a publisher that came and went is never missed);
- otherwise each sample is attributed: a *shadow* subscription on the same topic (on a node of
  the gate's, never spun) receives the same samples, taken with their GIDs; the sample the
  callback got is found among them by its bytes. The gate admits one publisher: the first it saw
  alone on the topic (or, when several were there from the start, the one whose node is
  ``expected``; for ``/clock``, only a node of this namespace); later only a restart of that
  node (same name, new GID, the old one silent) takes its place. Every
  other publisher's samples are refused and counted in ``foreign`` (by GID, with its node name),
  for the node to report.

The fast path costs the matched-status take; the shadow subscription costs one more DDS
delivery per sample (no Python work) and is taken only while several publishers are matched.
"""

from __future__ import annotations

import ctypes
import dataclasses
import time
from collections import OrderedDict

import rclpy
from rclpy.event_handler import QoSSubscriptionEventType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile

GID_SIZE = 16
"""``RMW_GID_STORAGE_SIZE`` of rmw 7.x (Jazzy): the GID bytes rmw_fastrtps fills (the writer's
GUID prefix and entity id)."""
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
ATTRIBUTION_WAIT_NS = 2_000_000
"""How long a sample may take to reach the shadow after the callback's copy (the two readers of
one participant are filled one after the other by the same DDS thread: ~µs, but a loaded host
preempts that thread between the two; 0.3 ms was too short in a full suite run)."""
PENDING = 64
"""Shadow samples kept while their twin has not been dispatched yet."""
RESTART_SILENCE_NS = 200_000_000
"""A publisher of the admitted node's name takes the place of the admitted one after this much
wall time without a sample from it (a restarted node; a live one keeps its place)."""
LOOKUP_PERIOD_NS = 100_000_000
"""The least wall time between two graph queries for a publisher not yet in the graph cache."""


class _Gid(ctypes.Structure):
    _fields_ = [
        ('implementation_identifier', ctypes.c_char_p),
        ('data', ctypes.c_uint8 * GID_SIZE),
    ]


class _MessageInfo(ctypes.Structure):
    """rmw/types.h ``rmw_message_info_t`` (rmw 7.x)."""

    _fields_ = [
        ('source_timestamp', ctypes.c_int64),
        ('received_timestamp', ctypes.c_int64),
        ('publication_sequence_number', ctypes.c_uint64),
        ('reception_sequence_number', ctypes.c_uint64),
        ('publisher_gid', _Gid),
        ('from_intra_process', ctypes.c_bool),
    ]


class _Allocator(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_void_p) for n in ('allocate', 'deallocate', 'reallocate', 'zero', 'state')
    ]


class _Uint8Array(ctypes.Structure):
    """rcutils ``rcutils_uint8_array_t`` = ``rcl_serialized_message_t``."""

    _fields_ = [
        ('buffer', ctypes.POINTER(ctypes.c_uint8)),
        ('buffer_length', ctypes.c_size_t),
        ('buffer_capacity', ctypes.c_size_t),
        ('allocator', _Allocator),
    ]


_LIBS = None


def _libs():
    """(rcl, rcutils), loaded once; the rclpy extension has already loaded both."""
    global _LIBS
    if _LIBS is None:
        rcl = ctypes.CDLL('librcl.so')
        rcutils = ctypes.CDLL('librcutils.so')
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array),
            ctypes.c_size_t,
            ctypes.POINTER(_Allocator),
        ]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(_Uint8Array),
            ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p,
        ]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        _LIBS = (rcl, rcutils)
    return _LIBS


class IdentityUnavailableError(RuntimeError):
    """The rcl binding does not work here (another rmw, another struct layout)."""


class RclTaker:
    """Takes CDR samples with their publisher GID from an rclpy subscription that no executor
    spins (``take() -> (data, gid) | None``)."""

    def __init__(self, subscription, capacity: int = 1024):
        rcl, rcutils = _libs()
        self._take = rcl.rcl_take_serialized_message
        self._fini = rcutils.rcutils_uint8_array_fini
        self.subscription = subscription
        self._buf = _Uint8Array()
        allocator = rcutils.rcutils_get_default_allocator()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), capacity, allocator) != 0:
            raise IdentityUnavailableError('rcutils_uint8_array_init failed')
        self._info = _MessageInfo()
        self._buf_ref = ctypes.byref(self._buf)
        self._info_ref = ctypes.byref(self._info)
        self._gid_at = (
            ctypes.addressof(self._info) + _MessageInfo.publisher_gid.offset + (_Gid.data.offset)
        )
        self._rmw = rclpy.get_rmw_implementation_identifier().encode()
        self._checked = False
        self._closed = False

    def take(self) -> tuple[bytes, bytes] | None:
        """The oldest waiting sample (CDR bytes, 16-byte GID), or None when there is none."""
        handle = self.subscription.handle
        with handle:
            rc = self._take(handle.pointer, self._buf_ref, self._info_ref, None)
        if rc != RCL_RET_OK:
            if rc == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
                return None
            raise IdentityUnavailableError(f'rcl_take_serialized_message returned {rc}')
        if not self._checked:  # the struct layout is right if rmw names itself where expected
            if self._info.publisher_gid.implementation_identifier != self._rmw:
                raise IdentityUnavailableError(
                    'rmw_message_info_t layout differs from rmw 7.x: publisher identity off'
                )
            self._checked = True
        return (
            ctypes.string_at(self._buf.buffer, self._buf.buffer_length),
            ctypes.string_at(self._gid_at, GID_SIZE),
        )

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._fini(self._buf_ref)


UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
"""What rmw lists as the node of an endpoint whose participant's node info has not been
discovered yet (a node that has just started: its writer is matched before its name is known)."""


def publishers_by_gid(node: Node, topic: str) -> dict[bytes, str]:
    """{GID: node FQN} of the publishers the graph lists on ``topic`` (fully qualified), leaving
    out those whose node is not known yet (asked again later: a name cached as unknown would
    never match the restart of a known node)."""
    out = {}
    for info in node.get_publishers_info_by_topic(topic):
        if UNKNOWN_NODE in info.node_name:
            continue
        ns = info.node_namespace.rstrip('/')
        out[bytes(info.endpoint_gid)[:GID_SIZE]] = f'{ns}/{info.node_name}'
    return out


def fqn(namespace: str, name: str) -> str:
    """The fully qualified name of node ``name`` in ``namespace``."""
    return f'{namespace.rstrip("/")}/{name}'


@dataclasses.dataclass
class Foreign:
    """A publisher whose samples a gate refused."""

    name: str  # its node FQN ('?' while the graph does not list it yet)
    count: int = 0
    last_ns: int = 0  # wall time of the last refused sample


class SourceGate:
    """Admits a loop subscription's samples from one publisher only (module docstring).

    ``admit(data)`` for every sample the subscription's callback receives: True to use it.
    ``reason`` says why the last sample was refused; ``foreign`` lists the refused publishers;
    ``adopted_name`` is the node admitted (once known).
    """

    def __init__(
        self,
        node: Node,
        subscription,
        msg_type,
        *,
        expected: str | None = None,
        namespace: str | None = None,
        shadow_node: Node | None = None,
    ):
        """``subscription``: the node's loop subscription; ``expected``: the node FQN to admit when
        several publishers are there from the start; ``namespace``: admit only a node of this
        namespace (``/clock``, which the plants of other graphs on the domain publish too)."""
        self.node = node
        self.topic = subscription.topic_name
        self.expected = expected
        self.namespace = namespace
        with subscription.handle:
            self._matched = _rclpy.EventHandle(
                subscription.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MATCHED
            )
        self._take_status = self._matched.take_event
        self._own_shadow_node = shadow_node is None
        self.shadow_node = shadow_node or rclpy.create_node(
            f'{node.get_name()}_sources',
            namespace=node.get_namespace(),
            context=node.context,
            start_parameter_services=False,
        )
        qos = subscription.qos_profile
        depth = max(int(qos.depth), 10) if qos.history == HistoryPolicy.KEEP_LAST else qos.depth
        shadow_qos = QoSProfile(
            history=qos.history,
            depth=depth,
            reliability=qos.reliability,
            durability=qos.durability,
        )
        self.shadow = self.shadow_node.create_subscription(
            msg_type, self.topic, _never_called, shadow_qos, raw=True
        )
        try:
            self.taker = RclTaker(self.shadow)
        except (OSError, AttributeError, IdentityUnavailableError) as exc:
            self.taker = None
            self.unavailable = f'publisher identity unavailable: {exc}'
        else:
            self.unavailable = ''
        self._total = -1  # the MATCHED total_count the fast path was verified at
        self._fast = False
        self._adopted_seen_ns = 0
        self._pending: OrderedDict[bytes, bytes] = OrderedDict()  # shadow sample -> GID
        self.adopted: bytes | None = None
        self.adopted_name = ''
        self.names: dict[bytes, str] = {}  # GID -> node FQN, from the graph
        self._lookup_at = 0
        self.foreign: dict[bytes, Foreign] = {}
        self.refused = 0
        self.unattributed = 0  # admitted without attribution: the lone publisher's (admit)
        self.reason = ''
        self.events: list[str] = []  # adoptions and restarts, for the node to log

    # --- the per-sample check -----------------------------------------------------------------

    def admit(self, data: bytes) -> bool:
        """True if ``data`` (a sample the subscription's callback received) is to be used."""
        if self._fast and self._take_status().total_count == self._total:
            return True
        return self._admit_attributed(data)

    def _admit_attributed(self, data: bytes) -> bool:
        status = self._matched.take_event()
        if self._fast:  # leaving the fast path: a publisher matched since it was verified
            self._fast = False
            self._adopted_seen_ns = time.monotonic_ns()  # assume it alive until shown silent
        if self.taker is None:  # cannot tell who sent it: admit only a lone publisher
            if status.current_count == 1:
                return True
            return self._refuse(None, f'{status.current_count} publishers and {self.unavailable}')
        gid = self._attribute(data)
        if gid is None:
            # Its shadow twin did not arrive within ATTRIBUTION_WAIT_NS (a loaded host preempted
            # the DDS thread between the two readers). With one publisher matched and no other
            # ever seen, it can only be that one's: refusing it would drop a good sample (the
            # plant's first measurements while the gate leaves its fast path at start). Once a
            # foreign one was seen, only while the admitted one is alive (an attributed sample
            # of it within RESTART_SILENCE_NS): then the lone matched publisher is it.
            # Several matched: a dead one stays matched until its DDS lease ends (a SIGKILLed
            # node's, ~20 s, while its restart runs: found in the respawn test, where one in
            # tens of the new observer's estimates went unattributed and was refused, the
            # controller's estimate went stale and the platform drifted off its target). So
            # while the admitted one is alive and no other publisher was ever seen sending (the
            # refused samples of the admitted one itself, before it was adopted as a restart,
            # do not count), an unattributed sample is taken as the admitted one's; a publisher
            # that sends is attributed on most samples, and from its first one on this is
            # refused for good.
            recent = time.monotonic_ns() - self._adopted_seen_ns < RESTART_SILENCE_NS
            alone = self.adopted is not None and all(g == self.adopted for g in self.foreign)
            if (status.current_count == 1 and (not self.foreign or recent)) or (recent and alone):
                self.unattributed += 1
                return True
            return self._refuse(None, 'sample not attributable to a publisher')
        if gid == self.adopted:
            self._adopted_seen_ns = time.monotonic_ns()
        elif not self._adopt(gid, status.current_count):
            name = self._name(gid)
            return self._refuse(
                gid,
                f'from {name}: this input is taken only from {self.adopted_name or self.expected}',
            )
        pending = self._pending
        if status.current_count == 1 and all(g == self.adopted for g in pending.values()):
            pending.clear()  # nothing of another publisher waits: back to the fast path
            self._total, self._fast = status.total_count, True
        return True

    def _adopt(self, gid: bytes, publishers: int) -> bool:
        """May ``gid`` become the admitted publisher? The first one alone (or the expected one),
        or a restart of the admitted node: the same node name, once the old publisher has been
        silent for ``RESTART_SILENCE_NS`` (a live one keeps its place)."""
        name = self._name(gid)
        if self.adopted is None:
            if self.namespace is not None and not name.startswith(self.namespace + '/'):
                return False  # unknown yet, or of another namespace
            ok = publishers == 1 or (self.expected is not None and name == self.expected)
            if ok:
                self.adopted, self.adopted_name = gid, name
                self._adopted_seen_ns = time.monotonic_ns()
                self.events.append(f'{self.topic}: taken from {name}')
            return ok
        if self.adopted_name in ('', '?'):
            self.adopted_name = self._name(self.adopted)
        silent = time.monotonic_ns() - self._adopted_seen_ns > RESTART_SILENCE_NS
        if name != '?' and name == self.adopted_name and silent:
            self.events.append(f'{self.topic}: {name} restarted, taken from its new publisher')
            self.adopted = gid
            self._adopted_seen_ns = time.monotonic_ns()
            return True
        return False

    def _refuse(self, gid: bytes | None, reason: str) -> bool:
        self.refused += 1
        self.reason = reason
        if gid is not None:
            f = self.foreign.get(gid)
            if f is None:
                f = self.foreign[gid] = Foreign(self._name(gid))
            elif f.name == '?':
                f.name = self._name(gid)
            f.count += 1
            f.last_ns = time.monotonic_ns()
        return False

    def _attribute(self, data: bytes) -> bytes | None:
        """The GID of the sample whose bytes are ``data``, from the shadow subscription."""
        gid = self._pending.pop(data, None)
        if gid is not None:
            return gid
        deadline = 0
        while True:
            got = self.taker.take()
            if got is None:
                if deadline == 0:
                    deadline = time.perf_counter_ns() + ATTRIBUTION_WAIT_NS
                elif time.perf_counter_ns() > deadline:
                    return None
                continue
            sample, gid = got
            if sample == data:
                return gid
            self._pending[sample] = gid  # its twin has not been dispatched yet
            if len(self._pending) > PENDING:
                self._pending.popitem(last=False)

    def _name(self, gid: bytes) -> str:
        """The node FQN of publisher ``gid`` ('?' while the graph does not list it)."""
        name = self.names.get(gid)
        if name is not None:
            return name
        now = time.monotonic_ns()
        if now >= self._lookup_at:
            self._lookup_at = now + LOOKUP_PERIOD_NS
            try:
                self.names.update(publishers_by_gid(self.node, self.topic))
            except Exception:
                return '?'
        return self.names.get(gid, '?')

    # --- reports ------------------------------------------------------------------------------

    def foreign_summary(self, within_ns: int = 0) -> str:
        """'name (count), ...' of the refused publishers (those refused in the last ``within_ns``
        of wall time, if given)."""
        now = time.monotonic_ns()
        items = [
            f'{f.name} ({f.count})'
            for f in self.foreign.values()
            if not within_ns or now - f.last_ns <= within_ns
        ]
        return ', '.join(items)

    def resolve(self) -> str:
        """The admitted node's FQN, looked up again if the graph did not list it yet."""
        if self.adopted is not None and self.adopted_name in ('', '?'):
            self.adopted_name = self._name(self.adopted)
        return self.adopted_name

    def pop_events(self) -> list[str]:
        events, self.events = self.events, []
        return events

    def close(self) -> None:
        if self.taker is not None:
            self.taker.close()
        try:
            if self._own_shadow_node:
                self.shadow_node.destroy_node()
            else:
                self.shadow_node.destroy_subscription(self.shadow)
        except Exception:
            pass


class GatedInput:
    """A subscription whose samples are taken from one publisher (a ``SourceGate``), for the
    inputs outside the loop's hot path that still change what a node does: a status that holds
    the loop, asks for a re-based reference or withholds an estimate, an estimate that places a
    reference. ``callback`` gets the decoded message (``decode``, the default) or the bytes; a
    refused sample is counted in ``gate.refused`` and logged (throttled) with ``log``; bytes that
    do not decode are logged and dropped."""

    def __init__(
        self,
        node: Node,
        msg_type,
        topic: str,
        callback,
        qos,
        *,
        expected: str,
        log,
        shadow_node: Node | None = None,
        decode: bool = True,
    ):
        self.msg_type = msg_type
        self.callback = callback
        self.log = log
        self.decode = decode
        self.closed = False
        self.subscription = node.create_subscription(msg_type, topic, self._on_data, qos, raw=True)
        self.gate = SourceGate(
            node, self.subscription, msg_type, expected=expected, shadow_node=shadow_node
        )

    def _on_data(self, data: bytes) -> None:
        if self.closed:  # a sample the executor had queued before the gate was closed
            return
        if not self.gate.admit(data):
            self.log('warning', f'{self.gate.topic} refused: {self.gate.reason}')
            return
        if not self.decode:
            self.callback(data)
            return
        from rclpy.serialization import deserialize_message

        try:
            msg = deserialize_message(data, self.msg_type)
        except Exception as exc:  # malformed bytes from the admitted publisher: nothing to use
            self.log('warning', f'{self.gate.topic}: malformed message ignored: {exc}')
            return
        self.callback(msg)

    def close(self) -> None:
        self.closed = True
        self.gate.close()


def _never_called(_data) -> None:  # pragma: no cover - the shadow node is never spun
    pass
