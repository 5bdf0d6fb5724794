"""``recover``: rewrite a log whose writer was killed into a finalised MCAP file.

    recover IN.mcap [-o OUT.mcap]

A writer killed with SIGKILL (or a lost machine) leaves no footer and no summary: ``mcap``'s
indexed reader (``make_reader(...).iter_messages()``), ``mcap_ros2``, ``rosbags`` and
``ros2 bag`` refuse such a file, and only :class:`~hexapod_sim.mcap_log.LogReader` reads it, by
a sequential scan. ``recover`` writes what that scan finds into a new file that every reader
takes: the same schemas (``ros2msg`` definitions) and channels (metadata verbatim:
``offered_qos_profiles``, ``topic_type_hash``), every message of every complete chunk in file
order with its log time, publish time and sequence number, a ``rosbag2`` metadata record
recomputed for what was recovered (``custom_data`` kept if the input still had the record),
then the summary (Statistics, chunk and metadata indexes) and the footer; profile ``ros2``. The
chunk that was open at the kill is lost: for the project's writers at most ~1 s of messages.

OUT defaults to ``IN`` with ``.recovered.mcap`` for ``.mcap``; an existing file is never
overwritten. A complete input is left alone (a note, nothing written). Exit status 0 when the
log was recovered or was already complete, 2 when it cannot be read or written (the message
names the file). No ROS import.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as _McapWriter

from hexapod_sim.mcap_log.errors import LogError
from hexapod_sim.mcap_log.reader import LogReader
from hexapod_sim.mcap_log.rosbag2 import BagTopic, bag_metadata, bag_metadata_yaml
from hexapod_sim.mcap_log.writer import LIBRARY


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` did."""

    source: Path
    output: Path | None
    """The finalised file; None when the input was already complete (nothing written)."""
    message_count: int
    complete_chunks: int
    stopped: str | None
    """Where and why the input's readable part ends (None: at a footer)."""
    warnings: tuple[str, ...] = ()
    """What the reader found wrong with the input."""


def default_output(path: str | Path) -> Path:
    """``run.mcap`` -> ``run.recovered.mcap`` (beside the input)."""
    path = Path(path)
    stem = path.name[: -len('.mcap')] if path.name.endswith('.mcap') else path.name
    return path.with_name(f'{stem}.recovered.mcap')


def recover(path: str | Path, output: str | Path | None = None) -> Recovery:
    """Rewrite the log ``path``, whose writer was killed, into ``output`` (default
    :func:`default_output`) as a finalised file (see the module docstring).

    Raises LogError (naming the file) when the input is not a readable ``ros2`` MCAP log or the
    output cannot be written. The reader's warnings about the input are returned in
    ``Recovery.warnings``, not issued.
    """
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # they are kept in reader.warnings
        reader = LogReader(path)
    with reader:
        scan = reader.scan
        if scan is None:  # footer and summary are there: every reader takes it as it is
            return Recovery(path, None, reader.message_count, 0, None, tuple(reader.warnings))
        out = Path(output) if output is not None else default_output(path)
        if out.resolve() == path.resolve():
            raise LogError(f'{out}: is the input; the recovered log must be a new file')
        custom_data = (reader.rosbag2_metadata or {}).get('custom_data') or None
        topics = [
            BagTopic(t.topic, t.type_name, t.offered_qos_profiles, t.type_hash)
            for t in reader.topics.values()
        ]
        _write(out, scan, topics, custom_data)
        return Recovery(
            path,
            out,
            sum(t.count for t in topics),
            scan.complete_chunks,
            scan.stopped,
            tuple(reader.warnings),
        )


def _write(out: Path, scan, topics: list[BagTopic], custom_data) -> None:
    """Write the scanned records into ``out`` (created; removed again if writing fails)."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        f = open(out, 'xb')  # noqa: SIM115 - closed below
    except FileExistsError:
        raise LogError(f'{out}: exists; a log is never overwritten') from None
    except OSError as exc:
        raise LogError(f'{out}: cannot create: {exc.strerror}') from None
    try:
        writer = _McapWriter(
            f, compression=CompressionType.ZSTD, index_types=IndexType.ALL, enable_crcs=True
        )
        writer.start(profile='ros2', library=LIBRARY)
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in scan.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
            )
            for cid, ch in scan.channels.items()
        }
        by_topic = {t.topic: t for t in topics}
        start = end = None
        count = 0
        for m in scan.messages:
            cid = channel_ids.get(m.channel_id)
            if cid is None:  # a message whose channel was never seen (the reader warned)
                continue
            writer.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
            topic = by_topic.get(scan.channels[m.channel_id].topic)
            if topic is not None:
                topic.count += 1
            count += 1
            start = m.log_time if start is None else min(start, m.log_time)
            end = m.log_time if end is None else max(end, m.log_time)
        metadata = bag_metadata(out.name, topics, count, start, end, custom_data)
        writer.add_metadata('rosbag2', {'serialized_metadata': bag_metadata_yaml(metadata)})
        writer.finish()
        f.flush()
        with contextlib.suppress(OSError):
            os.fsync(f.fileno())
    except BaseException as exc:
        f.close()
        out.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise LogError(f'{out}: writing failed: {exc}') from None
        raise
    f.close()


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``recover``: exit 0 (recovered, or already complete), 2 on an error."""
    p = argparse.ArgumentParser(
        prog='recover',
        description='Rewrite a log whose writer was killed (no footer/summary) into a '
        'finalised MCAP file that mcap, mcap_ros2, rosbags and ros2 bag read; the chunk open '
        'at the kill is lost.',
    )
    p.add_argument('file', help='the .mcap log')
    p.add_argument('-o', '--output', help='the finalised log (default: FILE with .recovered.mcap)')
    opts = p.parse_args(sys.argv[1:] if args is None else list(args))
    try:
        result = recover(opts.file, opts.output)
    except LogError as exc:
        print(f'recover: error: {exc}', file=sys.stderr)
        return 2
    for w in result.warnings:
        print(f'recover: warning: {w}', file=sys.stderr)
    if result.output is None:
        print(
            f'recover: {result.source} is complete (footer and summary present, '
            f'{result.message_count} messages); nothing to recover, nothing written'
        )
        return 0
    print(
        f'recover: wrote {result.output}: {result.message_count} messages from '
        f'{result.complete_chunks} complete chunks of {result.source}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
