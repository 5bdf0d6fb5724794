"""``recover`` (core, no DDS): a log cut as a killed writer leaves it becomes a finalised file
that mcap's indexed reader, mcap_ros2 and rosbags read, holding exactly the messages of the
complete chunks with their schemas, channel metadata, times and sequence numbers; bad input gets
a clear error, a complete input a note. The plant killed for real: tests/test_plant_node.py."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

from hexapod_sim.mcap_log import LogReader, LogWriter, qos_profile
from hexapod_sim.mcap_log.recover import default_output, main, recover

NS = 1_000_000_000
STOCK_READER_FAILURES = (McapError, UnicodeDecodeError, struct.error, ValueError, EOFError)
T0 = 1_700_000_000 * NS
TYPES = {
    '/clock': ('rosgraph_msgs/msg/Clock', Clock),
    '/hexapod/platform/pose_truth': ('geometry_msgs/msg/PoseStamped', PoseStamped),
    '/hexapod/guard/state': ('diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray),
}


def _messages(seconds: float = 2.5, rate_hz: int = 400):
    rng = np.random.default_rng(3)
    out = []
    for k in range(int(seconds * rate_hz)):
        t = T0 + k * NS // rate_hz
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(t, NS)
        out.append(('/clock', c, t))
        p = PoseStamped()
        p.header.stamp = c.clock
        p.header.frame_id = 'hexapod_base'
        p.pose.position.x, p.pose.position.y, p.pose.position.z = rng.standard_normal(3).tolist()
        p.pose.orientation.w = 1.0
        out.append(('/hexapod/platform/pose_truth', p, t + 20_000))
        if k % 100 == 0:
            d = DiagnosticArray()
            d.header.stamp = c.clock
            d.status = [DiagnosticStatus(name='guard', message=f'tick {k}')]
            out.append(('/hexapod/guard/state', d, t + 30_000))
    return out


@pytest.fixture(scope='module')
def full_log(tmp_path_factory):
    path = tmp_path_factory.mktemp('recover') / 'run.mcap'
    qos = {'/hexapod/guard/state': [qos_profile(depth=1, durability='transient_local')]}
    with LogWriter(path, custom_data={'run': 'unit'}) as w:
        for topic, (type_name, _) in TYPES.items():
            w.add_channel(topic, type_name, qos.get(topic, [qos_profile()]))
        for topic, msg, t in _messages():
            w.write(topic, t, serialize_message(msg), t - 5000)
    return path


def _records(path: Path):
    """(schemas by name, channels by topic, messages in file order) of a finalised log."""
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        messages = [
            (ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    schemas = {s.name: (s.encoding, s.data) for s in summary.schemas.values()}
    channels = {
        c.topic: (c.message_encoding, summary.schemas[c.schema_id].name, c.metadata)
        for c in summary.channels.values()
    }
    return schemas, channels, messages, chunks, summary


def _cuts(full_log: Path):
    _, _, messages, chunks, _ = _records(full_log)
    assert len(chunks) == 3  # 1 s chunks of 2.5 s
    size = full_log.stat().st_size
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    counts = [sum(1 for m in messages if c.message_start_time <= m[1] <= c.message_end_time)
              for c in chunks]  # fmt: skip
    # in the second chunk, just after it (into its message index), only the summary lost
    return [
        (chunks[1].chunk_start_offset + chunks[1].chunk_length // 2, counts[0]),
        (ends[1] + 5, counts[0] + counts[1]),
        (size - 40, len(messages)),
    ]


@pytest.mark.parametrize('which', [0, 1, 2], ids=['mid-chunk', 'after-chunk', 'summary-only'])
def test_recovered_log_holds_the_complete_chunks_for_every_reader(full_log, tmp_path, which):
    cut, n = _cuts(full_log)[which]
    schemas, channels, messages, _, _ = _records(full_log)
    killed = tmp_path / 'killed.mcap'
    killed.write_bytes(full_log.read_bytes()[:cut])
    # why recover: mcap refuses it. How depends on the bytes the cut leaves where it looks for
    # the footer (the writer's chunk layout varies between runs): a clean McapError, or a record
    # parsed from garbage failing on its first field.
    with open(killed, 'rb') as f, pytest.raises(STOCK_READER_FAILURES):
        list(make_reader(f).iter_messages())

    result = recover(killed)
    out = result.output
    assert out == tmp_path / 'killed.recovered.mcap' and result.message_count == n
    assert any('summary missing' in w for w in result.warnings)
    # mcap's indexed reader, CRCs checked: the same schemas, channels (metadata verbatim) and the
    # first n messages in file order with both times and their sequence numbers
    got_schemas, got_channels, got, _, summary = _records(out)
    assert got_schemas == schemas and got_channels == channels
    assert got == messages[:n]
    with open(out, 'rb') as f:
        header = make_reader(f).get_header()
    assert header.profile == 'ros2'
    st = summary.statistics
    assert st.message_count == n and st.metadata_count == 1
    assert (st.message_start_time, st.message_end_time) == (
        min(m[1] for m in messages[:n]),
        max(m[1] for m in messages[:n]),
    )
    # the rosbag2 record, recomputed for what was recovered (custom_data only if it survived)
    with open(out, 'rb') as f:
        (record,) = make_reader(f).iter_metadata()
    md = yaml.safe_load(record.metadata['serialized_metadata'])
    assert record.name == 'rosbag2' and md['version'] == 9
    assert md['message_count'] == n and md['relative_file_paths'] == [out.name]
    counts = {
        t['topic_metadata']['name']: t['message_count'] for t in md['topics_with_message_count']
    }
    assert counts == {topic: sum(m[0] == topic for m in messages[:n]) for topic in TYPES}
    guard = next(
        t['topic_metadata']
        for t in md['topics_with_message_count']
        if t['topic_metadata']['name'] == '/hexapod/guard/state'
    )
    assert guard['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert md['custom_data'] == ({'run': 'unit'} if which == 2 else None)
    # mcap_ros2 decodes every message from the file's own schemas
    with open(out, 'rb') as f:
        decoded = list(
            make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        )
    assert len(decoded) == n
    assert all(d.clock.sec == m.log_time // NS for _, _, m, d in decoded if hasattr(d, 'clock'))
    # rosbags reads the bare file: counts, types, every message deserialised
    with AnyReader([out]) as ar:
        assert ar.message_count == n
        assert {c.topic: c.msgtype for c in ar.connections} == {t: v[0] for t, v in TYPES.items()}
        stamps = [(c.topic, t, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]
    assert sorted((topic, t) for topic, t, _ in stamps) == sorted(
        (m[0], m[1]) for m in messages[:n]
    )
    # and our reader sees a complete log with the messages rclpy wrote
    with LogReader(out, validate_crcs=True) as r:
        assert not r.truncated and not r.warnings and r.message_count == n
        for m in r.messages('/clock'):
            assert deserialize_message(m.data, Clock).clock.sec == m.log_time_ns // NS


def test_cli_recovers_notes_complete_logs_and_refuses_bad_input(full_log, tmp_path, capsys):
    killed = tmp_path / 'k.mcap'
    killed.write_bytes(full_log.read_bytes()[: full_log.stat().st_size // 2])
    out = tmp_path / 'sub' / 'fixed.mcap'
    assert main([str(killed), '-o', str(out)]) == 0
    captured = capsys.readouterr()
    assert f'recover: wrote {out}:' in captured.out and 'summary missing' in captured.err
    with open(out, 'rb') as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) > 0
    # never overwritten, never the input
    assert main([str(killed), '-o', str(out)]) == 2
    assert 'exists; a log is never overwritten' in capsys.readouterr().err
    assert main([str(killed), '-o', str(killed)]) == 2
    assert 'is the input' in capsys.readouterr().err
    # a complete log: a note, nothing written
    assert main([str(full_log), '-o', str(tmp_path / 'copy.mcap')]) == 0
    assert 'is complete' in capsys.readouterr().out
    assert not (tmp_path / 'copy.mcap').exists()
    # not MCAP, missing, empty, another profile: a clear error naming the file, exit 2
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'PK\x03\x04 a zip, not a log')
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    other = tmp_path / 'json.mcap'
    from mcap.writer import Writer

    with open(other, 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='x')
    for path, text in (
        (bad, 'not an MCAP file'),
        (tmp_path / 'missing.mcap', 'no such file'),
        (empty, 'empty file'),
        (other, 'expected "ros2"'),
    ):
        assert main([str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f'recover: error: {path}: ') and text in err
        assert 'Traceback' not in err
    assert default_output('a/run.mcap') == Path('a/run.recovered.mcap')
    assert default_output('log.bin') == Path('log.bin.recovered.mcap')
