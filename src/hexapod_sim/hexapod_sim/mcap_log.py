"""MCAP logs that ``ros2 bag``, Foxglove, ``rosbags`` and ``mcap_ros2`` read unchanged: a writer
and a validating reader. No ROS import (the ROS side is ``nodes/recording.py``).

File layout (what :class:`LogWriter` writes; DESIGN.md "Logs (MCAP)", reference/peers.md §4):

- MCAP header profile ``ros2``, library ``hexapod-mcap-log/<version> mcap-python/<version>``.
- One schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the full
  concatenated definition exactly as rosbag2 writes it (:mod:`hexapod_sim.msgdefs`).
- One channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (a YAML list
  of QoS dicts in rosbag2's metadata-version-9 format, the Jazzy one, see
  :func:`qos_profile`) and ``topic_type_hash`` (the RIHS01 hash rosidl generated for the type;
  omitted when the type description is not installed).
- Messages in zstd (or lz4) chunks, each with message indexes. A chunk is closed when it holds
  ``chunk_size`` bytes (1 MiB), when the next message would make it span more than
  ``chunk_interval_ns`` (1 s) of log time, or when it has been open that long in wall time; so a
  process killed with SIGKILL loses at most the open chunk, at most ~1 s of messages (plus the
  few ms still queued for the writer thread).
- At :meth:`LogWriter.finish`: a Metadata record named ``rosbag2`` with key
  ``serialized_metadata`` (the BagMetadata YAML rosbag2 Jazzy writes, version 9: see
  :meth:`LogWriter.rosbag2_metadata`), then the summary section: schemas, channels, Statistics
  (rosbag2_storage_mcap reads message counts, start time and duration from it), chunk and metadata
  indexes, summary offsets, footer.

Timestamps are integer nanoseconds. ``log_time`` is when the recorder received (or produced) the
message on its clock, ``publish_time`` when the publisher sent it (see nodes/recording.py for the
clocks the recorder uses). Payloads are never decoded on the write path; by default a writer
thread builds the records and compresses the chunks, so the caller's cost is a queue append.

Pitfall: ``rclpy.serialization.serialize_message`` returns the rmw's *estimated* length, which
for some messages with an empty float64 sequence (an effort-only JointState, a
JointTrajectoryPoint without efforts) is 8 bytes longer than the CDR: mcap_ros2, rclpy and
Foxglove ignore the tail, rosbags refuses the message ("CDR message size mismatch"). Bytes taken
from DDS (raw subscriptions) are exact.

:class:`LogReader` opens a log, checks it (missing, empty, not MCAP, wrong profile: ``LogError``
naming the file), and iterates ``(topic, type_name, data, log_time_ns, publish_time_ns)`` in
log-time order. A file without a valid footer/summary (the writing process was killed) is not an
error: every message of every complete chunk is recovered by a linear scan, with a
``LogTruncatedWarning`` saying the summary is missing.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import datetime as _dt
import io
import os
import struct
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import mcap
import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as _McapWriter

from hexapod_sim import msgdefs

__all__ = [
    'LIBRARY',
    'LogError',
    'LogMessage',
    'LogReader',
    'LogTruncatedWarning',
    'LogWriter',
    'TopicInfo',
    'decoded_messages',
    'default_log_path',
    'qos_profile',
    'qos_profiles_from_yaml',
    'qos_profiles_to_yaml',
]

LIBRARY = f'hexapod-mcap-log/0.1.0 mcap-python/{mcap.__version__}'
MAGIC = b'\x89MCAP0\r\n'
ROSBAG2_METADATA_VERSION = 9  # rosbag2 Jazzy (0.26.x): QoS policies as strings
ROS_DISTRO = 'jazzy'
DURATION_INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE = {9223372036 s, 854775807 ns}
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, two stamps
_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


class LogError(ValueError):
    """A log cannot be written or read; the text names the file and the problem."""


class LogTruncatedWarning(UserWarning):
    """A log has no summary section (its writer was killed): messages come from a linear scan."""


# --- QoS profiles in rosbag2's format ---------------------------------------------------------

# rmw enum value -> the string of rmw_qos_*_policy_to_str (rmw/qos_string_conversions.c)
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {
    0: 'system_default',
    1: 'reliable',
    2: 'best_effort',
    3: 'unknown',
    4: 'best_available',
}
_DURABILITY = {
    0: 'system_default',
    1: 'transient_local',
    2: 'volatile',
    3: 'unknown',
    4: 'best_available',
}
# 2 is the deprecated MANUAL_BY_NODE, which has no string
_LIVELINESS = {
    0: 'system_default',
    1: 'automatic',
    3: 'manual_by_topic',
    4: 'unknown',
    5: 'best_available',
}


def _rmw_time(ns: int) -> dict[str, int]:
    ns = int(ns)
    if ns < 0:
        raise LogError(f'QoS duration must be >= 0 ns, got {ns}')
    sec, nsec = divmod(min(ns, DURATION_INFINITE_NS), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_profile(
    history: str = 'keep_last',
    depth: int = 10,
    reliability: str = 'reliable',
    durability: str = 'volatile',
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: str = 'automatic',
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile as rosbag2 serialises it for Jazzy (metadata version 9).

    rosbag2_storage ``qos.cpp`` (``convert<Rosbag2QoS>::encode`` with version 9): the policies are
    the strings of ``rmw_qos_*_policy_to_str`` (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ...), durations are ``{sec, nsec}`` maps (0/0 = unspecified, the middleware
    default; 9223372036/854775807 = infinite), keys in this order::

        - history: keep_last
          depth: 10
          reliability: reliable
          durability: volatile
          deadline: {sec: 0, nsec: 0}
          lifespan: {sec: 0, nsec: 0}
          liveliness: automatic
          liveliness_lease_duration: {sec: 0, nsec: 0}
          avoid_ros_namespace_conventions: false

    Endpoints discovered on the DDS graph report history ``unknown``, depth 0 and infinite
    durations; that is what rosbag2 records for them, and what the recorder records too.
    """
    for value, allowed, what in (
        (history, _HISTORY, 'history'),
        (reliability, _RELIABILITY, 'reliability'),
        (durability, _DURABILITY, 'durability'),
        (liveliness, _LIVELINESS, 'liveliness'),
    ):
        if value not in allowed.values():
            raise LogError(f'QoS {what} must be one of {tuple(allowed.values())}, got {value!r}')
    if int(depth) < 0:
        raise LogError(f'QoS depth must be >= 0, got {depth}')
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _rmw_time(deadline_ns),
        'lifespan': _rmw_time(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _rmw_time(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_to_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The channel-metadata string: a YAML block sequence of QoS dicts ('' for none, as rosbag2
    writes an empty vector)."""
    if not profiles:
        return ''
    return yaml.safe_dump(
        [dict(p) for p in profiles], sort_keys=False, default_flow_style=False
    ).rstrip('\n')


def qos_profiles_from_yaml(text: str) -> list[dict[str, Any]]:
    """Parse ``offered_qos_profiles`` channel metadata (version 9 strings, or the integer policies
    of older rosbag2 versions, mapped to their names)."""
    if not text or not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise LogError(f'offered_qos_profiles is not a YAML list: {text[:80]!r}')
    out = []
    for item in items:
        prof = dict(item)
        for key, names in (
            ('history', _HISTORY),
            ('reliability', _RELIABILITY),
            ('durability', _DURABILITY),
            ('liveliness', _LIVELINESS),
        ):
            v = prof.get(key)
            if isinstance(v, int) and not isinstance(v, bool):
                prof[key] = names.get(v, 'unknown')
        out.append(prof)
    return out


# --- header stamps in raw CDR ----------------------------------------------------------------

_STAMP_FIELD_TYPES = ('std_msgs/Header', 'std_msgs/msg/Header', 'Header')
_TIME_FIELD_TYPES = ('builtin_interfaces/Time', 'builtin_interfaces/msg/Time')


def starts_with_stamp(definition: str) -> bool:
    """True if the first field of a ros2msg definition is a ``std_msgs/Header`` (whose first
    field is the stamp) or a ``builtin_interfaces/Time``: then the serialised message starts with
    the stamp and :func:`cdr_stamp_ns` reads it without decoding."""
    for line in definition.split('\n'):
        if line.startswith('=' * 10):
            return False
        words = line.split('#', 1)[0].split()
        if len(words) < 2 or '=' in line.split('#', 1)[0]:  # blank, comment, constant
            continue
        return words[0] in _STAMP_FIELD_TYPES or words[0] in _TIME_FIELD_TYPES
    return False


_LE = struct.Struct('<iI')
_BE = struct.Struct('>iI')


def cdr_stamp_ns(data: bytes) -> int:
    """The leading ``builtin_interfaces/Time`` of a CDR payload (after the 4-byte encapsulation
    header, whose 2nd byte gives the byte order), in ns. Only meaningful when
    :func:`starts_with_stamp` holds for the type."""
    sec, nsec = (_LE if data[1] & 1 else _BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


# --- writer -------------------------------------------------------------------------------------


def default_log_path(directory: str | Path = 'runs', now: _dt.datetime | None = None) -> Path:
    """``<directory>/<UTC stamp>.mcap``, e.g. ``runs/20250102T030405.678Z.mcap``; a ``-1``,
    ``-2``... suffix is added if that name exists. The directory is not created here."""
    now = now or _dt.datetime.now(_dt.UTC)
    now = now.astimezone(_dt.UTC)
    stamp = now.strftime('%Y%m%dT%H%M%S') + f'.{now.microsecond // 1000:03d}Z'
    directory = Path(directory)
    path = directory / f'{stamp}.mcap'
    k = 1
    while path.exists():
        path = directory / f'{stamp}-{k}.mcap'
        k += 1
    return path


@dataclass
class _ChannelRecord:
    topic: str
    type_name: str
    qos_profiles: list[dict[str, Any]]
    type_hash: str | None
    count: int = 0


class LogWriter:
    """Writes one MCAP log (see the module docstring for the layout). Thread-safe.

    Parameters
    ----------
    path : str or Path
        The file to create; its directory is created. An existing file is never overwritten.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Close a chunk when it holds this many (uncompressed) bytes.
    chunk_interval_ns : int
        No chunk spans more than this much log time, nor stays open longer than this much wall
        time; after SIGKILL every message older than the open chunk is readable. Default 1 s.
    custom_data : mapping of str to str, optional
        Goes into the rosbag2 metadata's ``custom_data``.
    library : str
        MCAP header library string.
    background : bool
        Default True: :meth:`write` only queues the message (about 0.5 µs); a writer thread
        builds the records, closes chunks by size and age, and compresses them. Inline
        (False), a write costs ~5 µs and the write that closes a 1 MiB chunk blocks for the
        compression, 2-12 ms here: too long for a 1 kHz loop.
    deferred : bool
        Only without ``background``: :meth:`write` queues (as in background mode) and the owner
        writes the queue into the file when it has time, with :meth:`flush_if_due`. For a loop
        that has slack every tick (the plant): no second thread contending for the GIL, and
        with small chunks (64 KiB: ~0.5 ms to close) no call blocks for long.
    switch_interval_s : float or None
        The writer thread holds the GIL while it builds records (~4 µs a message); with
        CPython's default 5 ms switch interval a loop thread waking up could wait that long for
        it. In background mode the interpreter's switch interval (process-wide) is lowered to
        this (0.2 ms) if it is larger; None leaves it alone. bench/bench_recorder.py measures
        the effect on a 1 kHz loop.

    Use as a context manager, or call :meth:`finish`. If the process exits normally without
    either, an ``atexit`` hook finishes the file.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = 'zstd',
        chunk_size: int = 1 << 20,
        chunk_interval_ns: int = 1_000_000_000,
        custom_data: Mapping[str, str] | None = None,
        library: str = LIBRARY,
        background: bool = True,
        deferred: bool = False,
        switch_interval_s: float | None = 2e-4,
    ):
        if deferred and background:
            raise LogError('deferred writing is for background=False')
        if compression not in _COMPRESSION:
            raise LogError(
                f'compression must be one of {sorted(_COMPRESSION)}, got {compression!r}'
            )
        if chunk_size <= 0 or chunk_interval_ns <= 0:
            raise LogError('chunk_size and chunk_interval_ns must be > 0')
        self.path = Path(path)
        self.compression = compression
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._chunk_size = int(chunk_size)
        self._chunk_interval_ns = int(chunk_interval_ns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, 'xb')  # noqa: SIM115 - closed by finish()
        except FileExistsError:
            raise LogError(f'{self.path}: exists; a log is never overwritten') from None
        except OSError as exc:
            raise LogError(f'{self.path}: cannot create: {exc.strerror}') from None
        # Chunks are closed here (by size and by time), not by mcap's size rule.
        self._mcap = _McapWriter(
            self._file,
            chunk_size=1 << 62,
            compression=_COMPRESSION[compression],
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        self._mcap.start(profile='ros2', library=library)
        self._lock = threading.Lock()  # guards the mcap writer and the counters
        self._drain_lock = threading.Lock()  # one drainer at a time: file order = queue order
        self._schemas: dict[str, int] = {}
        self._definitions: dict[str, str] = {}
        self._channels: dict[int, _ChannelRecord] = {}
        self._topic_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._chunk_bytes = 0
        self._chunk_lo: int | None = None  # log-time span of the open chunk
        self._chunk_hi: int | None = None
        self._chunk_wall0 = 0
        self._chunks_closed = 0
        self._finished = False
        self._error: BaseException | None = None
        self._pending: collections.deque = collections.deque()
        self._thread: threading.Thread | None = None
        self._queued = bool(background or deferred)  # write() appends to _pending
        if background:
            if switch_interval_s is not None and sys.getswitchinterval() > switch_interval_s:
                sys.setswitchinterval(switch_interval_s)
            self._stop = threading.Event()
            self._thread = threading.Thread(
                target=self._run, name=f'mcap-writer {self.path.name}', daemon=True
            )
            self._thread.start()
        atexit.register(self._finish_at_exit)

    # -- channels ---------------------------------------------------------------------------

    def add_channel(
        self,
        topic: str,
        type_name: str,
        qos_profiles: Sequence[Mapping[str, Any]] = (),
        *,
        type_hash: str | None = None,
        definition: str | None = None,
    ) -> int:
        """Register ``topic`` (fully qualified, e.g. ``/hexapod/legs/joint_states``) of
        ``type_name`` (``pkg/msg/Type``); return its channel id (the existing one if the topic is
        already registered with that type).

        ``qos_profiles``: the publishers' offered profiles (:func:`qos_profile` dicts).
        ``type_hash``: RIHS01 hash; looked up from the installed type description when None and
        omitted if there is none. ``definition``: the ros2msg text (default: built from the
        installed ``.msg`` files; MessageDefinitionError if they are missing).
        """
        type_name = msgdefs.normalize_type_name(type_name)
        if not topic.startswith('/'):
            raise LogError(f'{self.path}: topic {topic!r} must be fully qualified (start with /)')
        with self._lock:
            self._check_open()
            if topic in self._topic_ids:
                cid = self._topic_ids[topic]
                if self._channels[cid].type_name != type_name:
                    raise LogError(
                        f'{self.path}: topic {topic} is already recorded as '
                        f'{self._channels[cid].type_name}, not {type_name}'
                    )
                return cid
            sid = self._schemas.get(type_name)
            if sid is None:
                text = (
                    definition if definition is not None else msgdefs.message_definition(type_name)
                )
                sid = self._mcap.register_schema(type_name, 'ros2msg', text.encode('utf-8'))
                self._schemas[type_name] = sid
                self._definitions[type_name] = text
            if type_hash is None:
                with contextlib.suppress(msgdefs.MessageDefinitionError):
                    type_hash = msgdefs.type_hash(type_name)
            profiles = [dict(p) for p in qos_profiles]
            metadata = {'offered_qos_profiles': qos_profiles_to_yaml(profiles)}
            if type_hash:
                metadata['topic_type_hash'] = type_hash
            cid = self._mcap.register_channel(topic, 'cdr', sid, metadata)
            self._sequence[cid] = 0
            self._channels[cid] = _ChannelRecord(topic, type_name, profiles, type_hash)
            self._topic_ids[topic] = cid
            return cid

    def channel_id(self, topic: str) -> int | None:
        """The channel id of ``topic``, None if it is not registered."""
        return self._topic_ids.get(topic)

    def channel_topic(self, channel_id: int) -> str:
        """The topic of a registered channel."""
        return self._channels[channel_id].topic

    def definition(self, type_name: str) -> str:
        """The ros2msg text registered for ``type_name`` (a channel of it must exist)."""
        return self._definitions[msgdefs.normalize_type_name(type_name)]

    # -- the hot path -----------------------------------------------------------------------

    def write(
        self,
        topic_or_channel: str | int,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one CDR-serialised message (not decoded). ``publish_time_ns`` defaults to
        ``log_time_ns``. Raises LogError on an unknown topic, a finished log, or a failed
        writer thread."""
        cid = (
            topic_or_channel
            if type(topic_or_channel) is int
            else self._topic_ids.get(topic_or_channel)
        )
        if cid not in self._channels or self._finished or self._error is not None:
            self._check_open()
            raise LogError(f'{self.path}: no channel {topic_or_channel!r}; add_channel first')
        item = (
            cid,
            log_time_ns,
            data,
            log_time_ns if publish_time_ns is None else publish_time_ns,
        )
        if self._queued:
            self._pending.append(item)  # deque.append is atomic: no lock on the hot path
        else:
            with self._lock:
                self._add(item)

    def _add(self, item) -> None:
        """Write one queued message into the open chunk (caller holds ``_lock``)."""
        cid, log_time_ns, data, publish_time_ns = item
        # A message that would stretch the open chunk beyond the interval (of log time, or of
        # wall time since it opened) goes into a new one: no chunk spans more.
        iv = self._chunk_interval_ns
        if self._chunk_lo is not None and (
            log_time_ns - self._chunk_lo > iv
            or self._chunk_hi - log_time_ns > iv
            or time.monotonic_ns() - self._chunk_wall0 >= iv
        ):
            self._close_chunk()
        seq = self._sequence[cid] + 1
        self._sequence[cid] = seq
        self._channels[cid].count += 1
        self._mcap.add_message(cid, log_time_ns, data, publish_time_ns, seq)
        self._message_count += 1
        if self._start_ns is None:
            self._start_ns = self._end_ns = log_time_ns
        elif log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        elif log_time_ns > self._end_ns:
            self._end_ns = log_time_ns
        if self._chunk_lo is None:
            self._chunk_lo = self._chunk_hi = log_time_ns
            self._chunk_wall0 = time.monotonic_ns()
        elif log_time_ns < self._chunk_lo:
            self._chunk_lo = log_time_ns
        elif log_time_ns > self._chunk_hi:
            self._chunk_hi = log_time_ns
        self._chunk_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._chunk_bytes >= self._chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        self._mcap.flush()  # finalises the chunk, writes it and its message indexes, flushes
        self._chunks_closed += 1
        self._chunk_bytes = 0
        self._chunk_lo = self._chunk_hi = None

    def _drain(self) -> None:
        """Write every queued message (in queue order)."""
        with self._drain_lock:
            pending, lock, add = self._pending, self._lock, self._add
            while pending:
                item = pending.popleft()
                with lock:
                    add(item)

    def _close_if_old(self) -> bool:
        with self._lock:
            if (
                self._chunk_lo is not None
                and time.monotonic_ns() - self._chunk_wall0 >= self._chunk_interval_ns
            ):
                self._close_chunk()
                return True
        return False

    def _run(self) -> None:
        """The writer thread: drain the queue every few ms, close chunks that got old."""
        try:
            while not self._stop.wait(0.002):  # short bursts: the GIL is held briefly
                self._drain()
                self._close_if_old()
            self._drain()
        except BaseException as exc:  # disk full, ...: fail the next write, not silently
            self._error = exc

    def flush_if_due(self) -> bool:
        """Close the open chunk if it has been open for ``chunk_interval_ns`` of wall time (the
        writer thread does this by itself; inline, call it from a timer so that a quiet period
        does not keep messages in memory). True if a chunk was closed."""
        if self._finished:
            return False
        self._drain()
        return self._close_if_old()

    def flush(self) -> None:
        """Write everything queued, close the open chunk and flush the file."""
        self._check_open()
        self._drain()
        with self._lock:
            if self._chunk_lo is not None:
                self._close_chunk()
            else:
                self._file.flush()

    # -- finishing --------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        """Messages written to the file so far (queued ones not yet: see ``pending``)."""
        return self._message_count

    @property
    def pending(self) -> int:
        """Messages queued for the writer thread."""
        return len(self._pending)

    @property
    def chunks_closed(self) -> int:
        """Chunks written so far."""
        return self._chunks_closed

    @property
    def finished(self) -> bool:
        return self._finished

    def topic_counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        with self._lock:
            return {r.topic: r.count for r in self._channels.values()}

    def rosbag2_metadata(self) -> dict[str, Any]:
        """The BagMetadata rosbag2 Jazzy serialises (``rosbag2_storage/yaml.hpp``
        ``convert<BagMetadata>::encode``, metadata version 9), as a dict in rosbag2's key order.

        ``compression_format``/``compression_mode`` are empty: chunk compression is MCAP's own,
        not rosbag2 compression. ``relative_file_paths`` and ``files`` name this file alone.
        """
        start = self._start_ns or 0
        duration = (self._end_ns - self._start_ns) if self._start_ns is not None else 0
        name = self.path.name
        return {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._message_count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': r.topic,
                        'type': r.type_name,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': [dict(p) for p in r.qos_profiles],
                        'type_description_hash': r.type_hash or '',
                    },
                    'message_count': r.count,
                }
                for r in self._channels.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [
                {
                    'path': name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': self._message_count,
                }
            ],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def finish(self) -> Path:
        """Write everything queued, the last chunk, the rosbag2 metadata, the summary and the
        footer; close the file (fsynced). Idempotent. Returns the path."""
        if self._finished:
            return self.path
        self._finished = True  # no new writes from here on
        if self._thread is not None:
            self._stop.set()
            if self._thread is not threading.current_thread():
                self._thread.join()
        with self._lock:
            try:
                if self._error is None:
                    self._finish_file()
            except Exception as exc:  # the file is unusable; say so below
                self._error = exc
            finally:
                self._file.close()
                atexit.unregister(self._finish_at_exit)
        if self._error is not None:
            raise LogError(f'{self.path}: writing failed: {self._error!r}')
        return self.path

    close = finish

    def _finish_file(self) -> None:
        while self._pending:
            self._add(self._pending.popleft())
        if self._chunk_lo is not None:
            self._close_chunk()
        text = yaml.safe_dump(self.rosbag2_metadata(), sort_keys=False, default_flow_style=False)
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': text})
        self._mcap.finish()
        self._file.flush()
        with contextlib.suppress(OSError):
            os.fsync(self._file.fileno())

    def _finish_at_exit(self) -> None:
        with contextlib.suppress(Exception):
            self.finish()

    def _check_open(self) -> None:
        if self._finished:
            raise LogError(f'{self.path}: the log is finished; no more writes')
        if self._error is not None:
            raise LogError(f'{self.path}: writing failed: {self._error!r}')

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.finish()


# --- reader -------------------------------------------------------------------------------------


class LogMessage(NamedTuple):
    """One recorded message: CDR payload and its two timestamps (ns)."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass(frozen=True)
class TopicInfo:
    """What a log holds about one topic."""

    topic: str
    type_name: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str | None = None
    definition: str = ''
    channel_id: int = 0


class LogReader:
    """Opens and checks an MCAP log; iterates its messages in log-time order.

    Raises LogError (naming the file) for a missing, empty, non-MCAP or non-``ros2`` file. A file
    whose footer/summary is missing or damaged (writer killed) is read by a linear scan that
    keeps every complete chunk; ``truncated`` is then True and a LogTruncatedWarning is issued.

    Attributes
    ----------
    path : Path
    profile, library : str
        From the MCAP header.
    truncated : bool
        No usable summary: messages come from the scan, counts from what was recovered.
    warnings : list of str
        Every problem found (also issued as warnings).
    topics : dict of str to TopicInfo
    message_count, start_time_ns, end_time_ns : int
        From the Statistics record (or the scan). Times are 0 for an empty log.
    rosbag2_metadata : dict or None
        The parsed ``rosbag2`` / ``serialized_metadata`` YAML, None when absent.
    """

    def __init__(self, path: str | Path, *, validate_crcs: bool = False):
        self.path = Path(path)
        self.warnings: list[str] = []
        self.truncated = False
        self.rosbag2_metadata: dict[str, Any] | None = None
        self._validate_crcs = validate_crcs
        if not self.path.exists():
            raise LogError(f'{self.path}: no such file')
        if not self.path.is_file():
            raise LogError(f'{self.path}: not a regular file')
        self.size = self.path.stat().st_size
        if self.size == 0:
            raise LogError(f'{self.path}: empty file (0 bytes), not an MCAP log')
        self._file = open(self.path, 'rb')  # noqa: SIM115 - closed by close()
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    def _open(self) -> None:
        magic = self._file.read(len(MAGIC))
        if magic != MAGIC:
            raise LogError(f'{self.path}: not an MCAP file (bad magic {magic[:8]!r})')
        header = self._read_record_at(len(MAGIC))
        if not isinstance(header, Header):
            raise LogError(f'{self.path}: truncated or damaged before the end of the MCAP header')
        self.profile, self.library = header.profile, header.library
        if self.profile != 'ros2':
            raise LogError(f'{self.path}: MCAP profile is {self.profile!r}, expected "ros2"')
        summary, reason = self._read_summary()
        if summary is None:
            self.truncated = True
            self._warn(
                f'{self.path}: summary missing ({reason}); the writer was probably killed. '
                'Reading every complete chunk by a linear scan.',
                LogTruncatedWarning,
            )
            self._scan()
        else:
            self._from_summary(summary)

    def _read_summary(self):
        """(summary, None) for a complete, indexed file; (None, why not) otherwise."""
        self._file.seek(max(0, self.size - len(MAGIC)))
        if self.size < 2 * len(MAGIC) or self._file.read(len(MAGIC)) != MAGIC:
            return None, 'the file does not end with the MCAP magic: no footer'
        try:
            self._file.seek(0)
            self._reader = make_reader(self._file, validate_crcs=self._validate_crcs)
            summary = self._reader.get_summary()
        except Exception as exc:  # any damage at the end of the file means: scan
            return None, f'no valid footer/summary ({type(exc).__name__}: {exc})'
        if summary is None:
            return None, 'the footer points to no summary section'
        if summary.statistics is None:
            return None, 'the summary has no Statistics record'
        if not summary.chunk_indexes and summary.statistics.message_count:
            return None, 'the summary has no chunk index'
        return summary, None

    # -- indexed files ------------------------------------------------------------------------

    def _from_summary(self, summary) -> None:
        self._schemas: dict[int, Schema] = dict(summary.schemas)
        self._channels: dict[int, Channel] = dict(summary.channels)
        stats: Statistics = summary.statistics
        self.message_count = stats.message_count
        self.start_time_ns = stats.message_start_time if stats.message_count else 0
        self.end_time_ns = stats.message_end_time if stats.message_count else 0
        self._build_topics(stats.channel_message_counts)
        self._scanned: list[tuple[int, int, Message]] | None = None
        with contextlib.suppress(Exception):
            for md in self._reader.iter_metadata():
                self._take_metadata(md)

    # -- killed writers -------------------------------------------------------------------------

    def _read_record_at(self, pos: int):
        """Parse the top-level record at ``pos``; None if it does not fit in the file."""
        if pos + 9 > self.size:
            return None
        self._file.seek(pos)
        opcode, length = struct.unpack('<BQ', self._file.read(9))
        if pos + 9 + length > self.size:
            return None
        body = self._file.read(length)
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.HEADER:
            return Header.read(stream)
        return opcode, length, body

    def _scan(self) -> None:
        self._schemas, self._channels = {}, {}
        messages: list[tuple[int, int, Message]] = []
        pos = len(MAGIC)
        order = 0
        stopped = None
        complete_chunks = 0
        while True:
            if pos + 9 > self.size:
                stopped = (
                    f'the file ends after a complete record at offset {pos}'
                    if pos == self.size
                    else f'the file ends {self.size - pos} bytes into a record header at {pos}'
                )
                break
            self._file.seek(pos)
            opcode, length = struct.unpack('<BQ', self._file.read(9))
            end = pos + 9 + length
            if end > self.size:
                stopped = (
                    f'record (opcode 0x{opcode:02x}) at offset {pos} needs {length} bytes, '
                    f'the file has {self.size - pos - 9}'
                )
                break
            body = self._file.read(length)
            stream = ReadDataStream(io.BytesIO(body))
            try:
                if opcode == Opcode.CHUNK:
                    records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    complete_chunks += 1
                elif opcode == Opcode.SCHEMA:
                    records = [Schema.read(stream)]
                elif opcode == Opcode.CHANNEL:
                    records = [Channel.read(stream)]
                elif opcode == Opcode.MESSAGE:
                    records = [Message.read(stream, length)]
                elif opcode == Opcode.METADATA:
                    self._take_metadata(Metadata.read(stream))
                    records = []
                elif opcode == Opcode.FOOTER:
                    Footer.read(stream)
                    break
                else:
                    records = []
            except Exception as exc:
                stopped = f'damaged record (opcode 0x{opcode:02x}) at offset {pos}: {exc}'
                break
            for r in records:
                if isinstance(r, Schema):
                    self._schemas[r.id] = r
                elif isinstance(r, Channel):
                    self._channels[r.id] = r
                elif isinstance(r, Message):
                    messages.append((r.log_time, order, r))
                    order += 1
            pos = end
        if stopped:
            self._warn(f'{self.path}: {stopped}; {complete_chunks} complete chunks recovered.')
        messages.sort(key=lambda t: (t[0], t[1]))
        known = [m for m in messages if m[2].channel_id in self._channels]
        if len(known) != len(messages):
            self._warn(f'{self.path}: {len(messages) - len(known)} messages of unknown channels')
        self._scanned = known
        counts: dict[int, int] = {}
        for _, _, m in known:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        self.message_count = len(known)
        self.start_time_ns = known[0][0] if known else 0
        self.end_time_ns = max((t for t, _, _ in known), default=0)
        self._build_topics(counts)

    # -- common ----------------------------------------------------------------------------------

    def _warn(self, text: str, category=UserWarning) -> None:
        self.warnings.append(text)
        warnings.warn(text, category, stacklevel=3)

    def _take_metadata(self, md: Metadata) -> None:
        if md.name != 'rosbag2' or 'serialized_metadata' not in md.metadata:
            return
        try:
            self.rosbag2_metadata = yaml.safe_load(md.metadata['serialized_metadata'])
        except yaml.YAMLError as exc:
            self._warn(f'{self.path}: rosbag2 serialized_metadata is not YAML: {exc}')

    def _build_topics(self, counts: Mapping[int, int]) -> None:
        self.topics: dict[str, TopicInfo] = {}
        for cid, ch in sorted(self._channels.items()):
            schema = self._schemas.get(ch.schema_id)
            if schema is None:
                self._warn(f'{self.path}: channel {ch.topic} has no schema (id {ch.schema_id})')
                type_name, definition = '', ''
            else:
                type_name = schema.name
                definition = schema.data.decode('utf-8', errors='replace')
                if schema.encoding != 'ros2msg':
                    self._warn(f'{self.path}: schema {schema.name} is {schema.encoding!r}')
            if ch.message_encoding != 'cdr':
                self._warn(f'{self.path}: channel {ch.topic} is {ch.message_encoding!r}, not cdr')
            try:
                qos = qos_profiles_from_yaml(ch.metadata.get('offered_qos_profiles', ''))
            except (LogError, yaml.YAMLError, TypeError, ValueError) as exc:
                self._warn(f'{self.path}: channel {ch.topic}: bad offered_qos_profiles: {exc}')
                qos = []
            if 'offered_qos_profiles' not in ch.metadata:
                self._warn(f'{self.path}: channel {ch.topic} has no offered_qos_profiles')
            if ch.topic in self.topics:
                self._warn(f'{self.path}: topic {ch.topic} has more than one channel')
                continue
            self.topics[ch.topic] = TopicInfo(
                topic=ch.topic,
                type_name=type_name,
                message_count=int(counts.get(cid, 0)),
                offered_qos_profiles=qos,
                type_hash=ch.metadata.get('topic_type_hash') or None,
                definition=definition,
                channel_id=cid,
            )

    @property
    def duration_ns(self) -> int:
        return self.end_time_ns - self.start_time_ns

    def schema(self, type_name: str) -> Schema | None:
        """The MCAP schema record of ``type_name``."""
        for s in self._schemas.values():
            if s.name == type_name:
                return s
        return None

    def messages(
        self,
        topics: Iterable[str] | str | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogMessage]:
        """Messages in log-time order (ties in file order).

        ``topics``: only these (fully qualified) topics; ``start_ns``/``end_ns``: log-time bounds,
        both inclusive (absolute ns, as in the file).
        """
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := wanted - set(self.topics)):
            raise LogError(f'{self.path}: no such topics {sorted(unknown)}')
        type_of = {
            cid: self._schemas[ch.schema_id].name if ch.schema_id in self._schemas else ''
            for cid, ch in self._channels.items()
        }
        if self._scanned is not None:
            ids = None if wanted is None else {self.topics[t].channel_id for t in wanted}
            for t, _, m in self._scanned:
                if ids is not None and m.channel_id not in ids:
                    continue
                if (start_ns is not None and t < start_ns) or (end_ns is not None and t > end_ns):
                    continue
                ch = self._channels[m.channel_id]
                yield LogMessage(ch.topic, type_of[m.channel_id], m.data, t, m.publish_time)
            return
        for _, ch, m in self._reader.iter_messages(
            topics=None if wanted is None else sorted(wanted),
            log_time_order=True,
            starting_at=start_ns,
            ending_at=end_ns,
        ):
            yield LogMessage(ch.topic, type_of[ch.id], m.data, m.log_time, m.publish_time)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def decoded_messages(
    reader: LogReader, topics: Iterable[str] | str | None = None, **kwargs
) -> Iterator[tuple[LogMessage, Any]]:
    """``(message, decoded)`` pairs, decoded by mcap_ros2's DecoderFactory from the log's own
    ros2msg schemas (dynamic classes with the message's fields, not rclpy types; for rclpy
    objects see ``hexapod_sim.ros.recorder.deserialize``). ``kwargs`` go to
    :meth:`LogReader.messages`."""
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[str, Any] = {}
    for m in reader.messages(topics, **kwargs):
        dec = decoders.get(m.type_name)
        if dec is None:
            schema = reader.schema(m.type_name)
            dec = factory.decoder_for('cdr', schema)
            if dec is None:
                raise LogError(f'{reader.path}: cannot decode {m.type_name} (schema {schema})')
            decoders[m.type_name] = dec
        yield m, dec(m.data)
