"""The log reader: opens and checks a log and iterates its messages in log-time order. A file
whose writer was killed (no footer or summary, which ``mcap``'s indexed reader needs) is read
with ``mcap``'s own sequential :class:`~mcap.stream_reader.StreamReader` instead, keeping every
complete chunk. No ROS import."""

from __future__ import annotations

import contextlib
import operator
import struct
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from hexapod_sim.mcap_log.errors import LogError, LogTruncatedWarning
from hexapod_sim.mcap_log.rosbag2 import qos_profiles_from_yaml

MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEADER = struct.Struct('<BQ')  # opcode, length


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


@dataclass
class Scan:
    """What a sequential read of a log found: its records in file order, up to the footer or to
    the first record the file holds only part of (or that is damaged). Messages are those of
    top-level Message records and of every complete chunk."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete_chunks: int = 0
    stopped: str | None = None
    """Why the read ended before a footer; None if it reached one."""


class _IncompleteRecordError(Exception):
    """The file ends inside the record being read."""


class _WholeReads:
    """A file whose ``read(n)`` returns n bytes or raises :class:`_IncompleteRecordError`,
    never fewer, and that counts its position: the StreamReader then parses no record the file
    holds only part of (nor allocates the length a damaged one claims), and the caller knows
    where each record ends."""

    __slots__ = ('file', 'pos', 'size')

    def __init__(self, file: BinaryIO, size: int):
        self.file, self.pos, self.size = file, 0, size

    def read(self, n: int) -> bytes:
        if self.pos + n > self.size:
            raise _IncompleteRecordError
        data = self.file.read(n)
        if len(data) != n:  # the file shrank while being read
            raise _IncompleteRecordError
        self.pos += n
        return data


def _why_incomplete(source: _WholeReads, start: int) -> str:
    """Why the record at ``start`` could not be read whole: the file ends inside it (a killed
    writer), or its fields claim more bytes than its own length (damage)."""
    left = source.size - start
    if left == 0:
        return f'the file ends after a complete record at offset {start}'
    if left < 9:
        return f'the file ends {left} bytes into a record header at {start}'
    source.file.seek(start)
    opcode, length = _RECORD_HEADER.unpack(source.file.read(9))
    if 9 + length > left:
        return (
            f'record (opcode 0x{opcode:02x}) at offset {start} needs {length} bytes, '
            f'the file has {left - 9}'
        )
    return f'damaged record (opcode 0x{opcode:02x}) at offset {start}: its fields overrun it'


def _scan(records: Iterator, source: _WholeReads) -> Scan:
    """Read ``records`` (a StreamReader's, emitting chunks, past the header) to the end."""
    scan = Scan()
    while True:
        start = source.pos
        try:
            record = next(records)
        except StopIteration:
            break
        except _IncompleteRecordError:
            scan.stopped = _why_incomplete(source, start)
            break
        except Exception as exc:  # a length, a string or a compression that makes no sense
            scan.stopped = f'damaged record at offset {start}: {type(exc).__name__}: {exc}'
            break
        if isinstance(record, Footer):
            break
        inner = (record,)
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as exc:
                scan.stopped = f'damaged chunk at offset {start}: {type(exc).__name__}: {exc}'
                break
            scan.complete_chunks += 1
        for r in inner:
            if isinstance(r, Message):
                scan.messages.append(r)
            elif isinstance(r, Schema):
                scan.schemas[r.id] = r
            elif isinstance(r, Channel):
                scan.channels[r.id] = r
            elif isinstance(r, Metadata):
                scan.metadata.append(r)
    return scan


class LogReader:
    """Opens and checks an MCAP log; iterates its messages in log-time order.

    Raises LogError (naming the file) for a missing, empty, non-MCAP or non-``ros2`` file. A file
    whose footer/summary is missing or damaged (writer killed) is read sequentially, keeping
    every complete chunk; ``truncated`` is then True and a LogTruncatedWarning is issued.

    Attributes
    ----------
    path : Path
    profile, library : str
        From the MCAP header.
    truncated : bool
        No usable summary: messages come from ``scan``, counts from what was recovered.
    scan : Scan or None
        The sequential read of a truncated file (its records in file order); None otherwise.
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
        self.scan: Scan | None = None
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
        self._file.seek(0)
        source = _WholeReads(self._file, self.size)
        records = StreamReader(source, emit_chunks=True, record_size_limit=None).records
        try:
            header = next(records)
        except Exception:  # incomplete or damaged
            header = None
        if not isinstance(header, Header):
            raise LogError(f'{self.path}: truncated or damaged before the end of the MCAP header')
        self.profile, self.library = header.profile, header.library
        if self.profile != 'ros2':
            raise LogError(f'{self.path}: MCAP profile is {self.profile!r}, expected "ros2"')
        summary, reason = self._read_summary()
        if summary is not None:
            self._from_summary(summary)
            return
        self.truncated = True
        self._warn(
            f'{self.path}: summary missing ({reason}); the writer was probably killed. '
            'Reading every complete chunk by a linear scan.',
            LogTruncatedWarning,
        )
        self._file.seek(source.pos)  # where the stream left off before the summary was sought
        self._from_scan(_scan(records, source))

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

    def _from_summary(self, summary) -> None:
        self._schemas: dict[int, Schema] = dict(summary.schemas)
        self._channels: dict[int, Channel] = dict(summary.channels)
        stats: Statistics = summary.statistics
        self.message_count = stats.message_count
        self.start_time_ns = stats.message_start_time if stats.message_count else 0
        self.end_time_ns = stats.message_end_time if stats.message_count else 0
        self._build_topics(stats.channel_message_counts)
        self._sorted: list[Message] | None = None
        with contextlib.suppress(Exception):
            for md in self._reader.iter_metadata():
                self._take_metadata(md)

    def _from_scan(self, scan: Scan) -> None:
        self.scan = scan
        self._schemas, self._channels = scan.schemas, scan.channels
        for md in scan.metadata:
            self._take_metadata(md)
        if scan.stopped:
            self._warn(
                f'{self.path}: {scan.stopped}; {scan.complete_chunks} complete chunks recovered.'
            )
        known = [m for m in scan.messages if m.channel_id in self._channels]
        if len(known) != len(scan.messages):
            self._warn(
                f'{self.path}: {len(scan.messages) - len(known)} messages of unknown channels'
            )
        # log-time order, ties in file (= write) order: the sort is stable
        self._sorted = sorted(known, key=operator.attrgetter('log_time'))
        counts: dict[int, int] = {}
        for m in known:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        self.message_count = len(known)
        self.start_time_ns = self._sorted[0].log_time if known else 0
        self.end_time_ns = self._sorted[-1].log_time if known else 0
        self._build_topics(counts)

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
        if self._sorted is not None:
            ids = None if wanted is None else {self.topics[t].channel_id for t in wanted}
            for m in self._sorted:
                t = m.log_time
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
