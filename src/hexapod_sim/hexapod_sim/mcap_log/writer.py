"""The log writer: raw CDR messages into an MCAP file that ``ros2 bag``, Foxglove, ``rosbags``
and ``mcap_ros2`` read unchanged (the layout is in the package docstring). No ROS import."""

from __future__ import annotations

import atexit
import collections
import contextlib
import datetime as _dt
import os
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import mcap
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as _McapWriter

from hexapod_kinematics import msgdefs
from hexapod_sim.mcap_log.errors import LogError
from hexapod_sim.mcap_log.rosbag2 import (
    BagTopic,
    bag_metadata,
    bag_metadata_yaml,
    qos_profiles_to_yaml,
)

LIBRARY = f'hexapod-mcap-log/0.1.0 mcap-python/{mcap.__version__}'
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, two stamps
_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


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


class LogWriter:
    """Writes one MCAP log (the layout: :mod:`hexapod_sim.mcap_log`). Thread-safe.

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
        self._channels: dict[int, BagTopic] = {}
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
            self._channels[cid] = BagTopic(topic, type_name, profiles, type_hash)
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
        """The BagMetadata of this file as rosbag2 Jazzy serialises it
        (:func:`~hexapod_sim.mcap_log.rosbag2.bag_metadata`), with ``custom_data``."""
        return bag_metadata(
            self.path.name,
            self._channels.values(),
            self._message_count,
            self._start_ns,
            self._end_ns,
            self.custom_data,
        )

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
        text = bag_metadata_yaml(self.rosbag2_metadata())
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
