"""The log written by a process of its own: ``LogSink`` hands raw CDR bytes to a writer process.

Why: building MCAP records and compressing chunks in Python costs ~5-10 µs a message; on the
loop's thread at ~10 messages a tick that is most of a 1 kHz tick's slack, and in lockstep it
slows every tick. ``LogSink`` has the interface the recorder uses (``add_channel``, ``write``,
``flush_if_due``, ``finish``) but only frames each message (~0.5 µs) and writes what is queued
to a pipe every few ticks (one ``writev``); the writer process (``python -m
hexapod_sim.mcap_log.sink``, no ROS import) feeds a ``LogWriter`` on the other core.

Nothing recorded is lost when the owner stops: ``finish`` sends everything, then waits for the
writer to finalise the file. If the owner is killed (SIGKILL), the writer reads to the end of
the pipe and finalises the file all the same (only what was still in the owner's buffer, at
most ``flush_interval_ns``, is lost). The writer ignores SIGINT and SIGTERM: a Ctrl-C or a
SIGTERM sent to the whole process group stops the owner, whose shutdown then ends the log.

Wire format (little endian), one record after the other on the writer's stdin:

- ``C`` channel: u16 id, u32 length, UTF-8 JSON {topic, type_name, qos_profiles, type_hash}
- ``M`` message: u16 channel, i64 log time ns, i64 publish time ns (-1: the header stamp for
  stamped types, else the log time), u32 length, then the CDR bytes
- ``F`` finish: the writer finalises the log and exits 0
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import fcntl
import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hexapod_kinematics import msgdefs
from hexapod_sim.mcap_log.errors import LogError
from hexapod_sim.mcap_log.stamps import publish_time_ns, starts_with_stamp
from hexapod_sim.mcap_log.writer import LogWriter

_CHANNEL = struct.Struct('<cHI')
_MESSAGE = struct.Struct('<cHqqI')
_FINISH = b'F'
DERIVE = -1
"""``publish_time_ns`` for "the header stamp when the type has one, else the log time"."""
F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux); Python 3.12 does not export it everywhere
PIPE_SIZE = 1 << 20
MAX_BACKLOG = 64 << 20
"""Bytes the owner keeps when the pipe is full before it blocks (never drops a message)."""
IOV_MAX = 1024
SEND_BYTES = 256 << 10
"""The most one ``writev`` offers (~50 µs of copying): a backlog drains over several calls."""


class LogSink:
    """The owner's side: the recorder's writer interface in front of a writer process.

    ``path``, ``compression``, ``chunk_size``, ``chunk_interval_ns`` and ``custom_data`` are
    those of ``LogWriter``. A log that cannot be created is a ``LogError`` here, at once.
    ``flush_if_due`` sends what is queued once it holds ``flush_bytes`` or is
    ``flush_interval_ns`` old (one syscall for many messages; the writer then lags at most that).
    ``write(..., publish_time_ns=None)`` lets the writer take the header stamp of stamped types.
    """

    derives_publish_time = True

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = 'zstd',
        chunk_size: int = 1 << 20,
        chunk_interval_ns: int = 1_000_000_000,
        custom_data: Mapping[str, str] | None = None,
        python: str = sys.executable,
        start_timeout_s: float = 30.0,
        flush_bytes: int = 32 << 10,
        flush_interval_ns: int = 10_000_000,
    ):
        self.path = Path(path)
        if self.path.exists():
            raise LogError(f'{self.path}: exists; a log is never overwritten')
        argv = [python, '-m', 'hexapod_sim.mcap_log.sink', str(self.path)]
        argv += ['--compression', compression, '--chunk-size', str(int(chunk_size))]
        argv += ['--chunk-interval-ns', str(int(chunk_interval_ns))]
        argv += ['--custom-data', json.dumps(dict(custom_data or {}))]
        self._proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ)
        )
        self._fd = self._proc.stdin.fileno()
        with contextlib.suppress(OSError):
            fcntl.fcntl(self._fd, F_SETPIPE_SZ, PIPE_SIZE)
        os.set_blocking(self._fd, False)
        self._parts: list[bytes] = []  # framed records not yet in the pipe
        self._queued = 0  # their bytes
        self._last_flush = time.monotonic_ns()
        self.flush_bytes = int(flush_bytes)
        self.flush_interval_ns = int(flush_interval_ns)
        self._topics: dict[int, str] = {}
        self._ids: dict[str, int] = {}
        self._types: dict[int, str] = {}
        self._definitions: dict[str, str] = {}
        self._count = 0
        self._finished = False
        self._ready(start_timeout_s)

    def _ready(self, timeout_s: float) -> None:
        """Wait for the writer's one-line greeting (it created the file) or its error."""
        line = b''
        deadline = time.monotonic() + timeout_s
        stderr = self._proc.stderr
        os.set_blocking(stderr.fileno(), False)
        while time.monotonic() < deadline:
            with contextlib.suppress(BlockingIOError, TypeError):
                line += stderr.read() or b''
            if b'\n' in line or self._proc.poll() is not None:
                break
            time.sleep(0.005)
        os.set_blocking(stderr.fileno(), True)
        if not line.startswith(b'ready'):
            self._proc.kill()
            self._proc.wait()
            text = line.decode(errors='replace').strip() or 'no answer'
            raise LogError(f'{self.path}: the log writer did not start: {text}')

    # --- the recorder's writer interface ----------------------------------------------------

    def add_channel(
        self,
        topic: str,
        type_name: str,
        qos_profiles: Sequence[Mapping[str, Any]] = (),
        *,
        type_hash: str | None = None,
    ) -> int:
        """Register ``topic`` of ``type_name``; returns its channel id (as ``LogWriter``)."""
        type_name = msgdefs.normalize_type_name(type_name)
        if not topic.startswith('/'):
            raise LogError(f'{self.path}: topic {topic!r} must be fully qualified (start with /)')
        if topic in self._ids:
            cid = self._ids[topic]
            if self._types[cid] != type_name:
                raise LogError(
                    f'{self.path}: topic {topic} is already recorded as {self._types[cid]}, '
                    f'not {type_name}'
                )
            return cid
        if type_name not in self._definitions:
            self._definitions[type_name] = msgdefs.message_definition(type_name)
        cid = len(self._ids) + 1
        self._ids[topic] = cid
        self._topics[cid] = topic
        self._types[cid] = type_name
        body = json.dumps(
            {
                'topic': topic,
                'type_name': type_name,
                'qos_profiles': [dict(p) for p in qos_profiles],
                'type_hash': type_hash,
            }
        ).encode()
        self._queue(_CHANNEL.pack(b'C', cid, len(body)), body)
        return cid

    def channel_id(self, topic: str) -> int | None:
        return self._ids.get(topic)

    def channel_topic(self, channel_id: int) -> str:
        return self._topics[channel_id]

    def definition(self, type_name: str) -> str:
        return self._definitions[msgdefs.normalize_type_name(type_name)]

    def write(
        self, channel: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None
    ) -> None:
        """Queue one CDR message (not decoded) for the writer (sent by ``flush_if_due``)."""
        if self._finished:
            raise LogError(f'{self.path}: the log is finished')
        pt = DERIVE if publish_time_ns is None else publish_time_ns
        parts = self._parts
        parts.append(_MESSAGE.pack(b'M', channel, log_time_ns, pt, len(data)))
        parts.append(data)
        self._queued += len(data) + _MESSAGE.size
        self._count += 1

    def tap_for(self, channel: int, clock):
        """``write(channel, clock(), data)`` as one closure (a loop publisher's tap: the same
        record, without the bound-method and partial calls per message)."""
        parts, pack, size = self._parts, _MESSAGE.pack, _MESSAGE.size

        def tap(data: bytes) -> None:
            if self._finished:
                raise LogError(f'{self.path}: the log is finished')
            parts.append(pack(b'M', channel, clock(), DERIVE, len(data)))
            parts.append(data)
            self._queued += len(data) + size
            self._count += 1

        return tap

    def _queue(self, *parts: bytes) -> None:
        self._parts.extend(parts)
        self._queued += sum(len(p) for p in parts)

    def flush_if_due(self) -> bool:
        """Send what is queued when it is big or old enough (without blocking while the backlog
        is small); True if something was sent."""
        if self._finished or not self._parts:
            return False
        now = time.monotonic_ns()
        if self._queued < self.flush_bytes and now - self._last_flush < self.flush_interval_ns:
            return False
        self._last_flush = now
        self._send(block=self._queued > MAX_BACKLOG)
        return True

    def flush(self) -> None:
        """Send everything queued now (blocking if the pipe is full)."""
        if self._parts:
            self._send(block=True)

    def _send(self, block: bool) -> None:
        """``writev`` queued records: one call of at most ``IOV_MAX`` parts and ``SEND_BYTES``
        (so no flush copies or waits much; a backlog drains over several), or with ``block``
        everything, waiting while the pipe is full. Nothing is joined: a partial write keeps the
        unsent parts as they are and slices only the one cut in two."""
        parts = self._parts
        start = 0  # parts[:start] are in the pipe
        try:
            while start < len(parts):
                batch, size = [], 0
                for part in itertools.islice(parts, start, start + IOV_MAX):
                    batch.append(part)
                    size += len(part)
                    if size >= SEND_BYTES:
                        break
                try:
                    sent = os.writev(self._fd, batch)
                except BlockingIOError:
                    sent = 0
                except OSError as exc:  # the writer died (EPIPE): say so, with its last words
                    why = self._last_words(exc)
                    raise LogError(f'{self.path}: the log writer failed: {why}') from None
                self._queued -= sent
                for part in batch:
                    if sent < len(part):
                        if sent:  # cut in two: keep its tail in its place
                            parts[start] = memoryview(part)[sent:]
                        break
                    sent -= len(part)
                    start += 1
                if not block:
                    return
                if start < len(parts) and sent == 0:
                    time.sleep(0.0005)  # the pipe is full: the writer is behind
        finally:
            del parts[:start]

    def _last_words(self, exc: OSError) -> str:
        with contextlib.suppress(Exception):
            self._proc.wait(timeout=5)
            err = self._proc.stderr.read().decode(errors='replace').strip()
            if err:
                return err.splitlines()[-1]
        return errno.errorcode.get(exc.errno, str(exc))

    @property
    def message_count(self) -> int:
        """Messages handed to the writer so far."""
        return self._count

    @property
    def pending(self) -> int:
        """Bytes queued here, not yet in the pipe."""
        return self._queued

    @property
    def finished(self) -> bool:
        return self._finished

    def finish(self, timeout_s: float = 60.0) -> Path:
        """Send everything and the finish record, wait for the writer to finalise the file.
        Idempotent. Raises ``LogError`` if the writer failed."""
        if self._finished:
            return self.path
        self._finished = True
        self._queue(_FINISH)
        os.set_blocking(self._fd, True)
        try:
            self._send(block=True)
        finally:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
        try:
            code = self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            raise LogError(
                f'{self.path}: the log writer did not finish in {timeout_s} s'
            ) from None
        if code != 0:
            err = self._proc.stderr.read().decode(errors='replace').strip()
            raise LogError(f'{self.path}: the log writer failed (exit {code}): {err[-500:]}')
        return self.path

    close = finish


# --- the writer process ---------------------------------------------------------------------


READ_BYTES = 1 << 20


def serve(stream, writer: LogWriter) -> bool:
    """Write what ``stream`` carries into ``writer``; True if it ended with the finish record
    (False: the owner went away first). Finishing the log is the caller's.

    The pipe is read in blocks of up to ``READ_BYTES`` and the records parsed out of each block
    (one ``read`` for hundreds of messages, not three a message)."""
    stamped: dict[int, bool] = {}
    ids: dict[int, int] = {}
    write = writer.write
    unpack_message, unpack_channel = _MESSAGE.unpack_from, _CHANNEL.unpack_from
    head_m, head_c = _MESSAGE.size, _CHANNEL.size
    buf = b''
    read = getattr(stream, 'read1', stream.read)
    while True:
        block = read(READ_BYTES)
        if not block:
            return False  # the end of the pipe: the owner is gone (a partial record is lost)
        buf = buf + block if buf else block
        pos, end = 0, len(buf)
        while pos < end:
            kind = buf[pos]
            if kind == 77:  # b'M'
                if end - pos < head_m:
                    break
                _, cid, log_time, publish_time, n = unpack_message(buf, pos)
                stop = pos + head_m + n
                if stop > end:
                    break
                data = buf[pos + head_m : stop]
                if publish_time == DERIVE:
                    publish_time = publish_time_ns(data, log_time) if stamped[cid] else log_time
                write(ids[cid], log_time, data, publish_time)
                pos = stop
            elif kind == 67:  # b'C'
                if end - pos < head_c:
                    break
                _, cid, n = unpack_channel(buf, pos)
                stop = pos + head_c + n
                if stop > end:
                    break
                spec = json.loads(buf[pos + head_c : stop])
                ids[cid] = writer.add_channel(
                    spec['topic'],
                    spec['type_name'],
                    spec['qos_profiles'],
                    type_hash=spec['type_hash'],
                )
                stamped[cid] = starts_with_stamp(writer.definition(spec['type_name']))
                pos = stop
            elif kind == 70:  # b'F'
                return True
            else:
                raise LogError(f'corrupt log stream: record type {bytes([kind])!r}')
        buf = buf[pos:]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='hexapod_sim.mcap_log.sink', description=__doc__)
    p.add_argument('path')
    p.add_argument('--compression', default='zstd')
    p.add_argument('--chunk-size', type=int, default=1 << 20)
    p.add_argument('--chunk-interval-ns', type=int, default=1_000_000_000)
    p.add_argument('--custom-data', default='{}')
    opts = p.parse_args(argv)
    for sig in (signal.SIGINT, signal.SIGTERM):  # the owner's shutdown ends the log
        signal.signal(sig, signal.SIG_IGN)
    try:
        writer = LogWriter(
            opts.path,
            compression=opts.compression,
            chunk_size=opts.chunk_size,
            chunk_interval_ns=opts.chunk_interval_ns,
            custom_data=json.loads(opts.custom_data),
            background=False,
        )
    except LogError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        return 2
    print('ready', file=sys.stderr, flush=True)
    try:
        serve(sys.stdin.buffer, writer)
    except Exception as exc:  # write what came before, then say what went wrong
        print(f'error: {exc!r}', file=sys.stderr, flush=True)
        with contextlib.suppress(Exception):
            writer.finish()
        return 1
    writer.finish()
    return 0


if __name__ == '__main__':
    sys.exit(main())
