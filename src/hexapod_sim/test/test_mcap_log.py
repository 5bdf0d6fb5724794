"""The MCAP writer and reader (core, no DDS): files that mcap_ros2 and rosbags both read, with the
rosbag2 metadata, QoS, hashes, Statistics and chunk timing they should carry, and the reader's
errors and its recovery of files whose writer was killed.

Payloads are real rclpy CDR (``serialize_message``); messages are compared decoded, never as
bytes (rclpy leaves CDR padding uninitialised). Messages avoid empty float64 sequences: for those
rclpy's ``serialize_message`` returns the rmw's *estimated* length, up to 8 bytes too long, which
rosbags refuses (the bytes DDS puts on the wire are exact).
"""

from __future__ import annotations

import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hexapod_sim import msgdefs
from hexapod_sim.mcap_log import (
    LogError,
    LogReader,
    LogTruncatedWarning,
    LogWriter,
    cdr_stamp_ns,
    decoded_messages,
    default_log_path,
    qos_profile,
    qos_profiles_from_yaml,
    starts_with_stamp,
)

NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # an epoch-like log time
POSE, JS, CLOCK, GUARD = (
    '/hexapod/platform/pose_truth',
    '/hexapod/legs/joint_states',
    '/clock',
    '/hexapod/guard/state',
)
TYPES = {
    POSE: 'geometry_msgs/msg/PoseStamped',
    JS: 'sensor_msgs/msg/JointState',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    GUARD: 'diagnostic_msgs/msg/DiagnosticArray',
}
CLASSES = {POSE: PoseStamped, JS: JointState, CLOCK: Clock, GUARD: DiagnosticArray}
QOS = {
    POSE: [qos_profile(depth=50)],
    JS: [qos_profile(history='unknown', depth=0, deadline_ns=2**63 - 1)],  # as DDS reports
    CLOCK: [qos_profile(depth=10, reliability='best_effort')],
    GUARD: [qos_profile(depth=1, durability='transient_local')],
}
CONTRACT_TYPES = [
    'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/TwistStamped',
    'sensor_msgs/msg/JointState',
    'trajectory_msgs/msg/MultiDOFJointTrajectory',
    'trajectory_msgs/msg/JointTrajectory',
    'diagnostic_msgs/msg/DiagnosticStatus',
    'diagnostic_msgs/msg/DiagnosticArray',
    'rosgraph_msgs/msg/Clock',
    'visualization_msgs/msg/MarkerArray',
]


def _stamp(msg_header_or_clock, ns: int) -> None:
    msg_header_or_clock.sec, msg_header_or_clock.nanosec = divmod(ns, NS)


def make_messages(seconds: float = 2.5, rate_hz: int = 1000, seed: int = 1):
    """(topic, msg, log_time_ns) of a realistic plant-like stream, log time = stamp + jitter."""
    rng = np.random.default_rng(seed)
    out = []
    n = int(seconds * rate_hz)
    dt = NS // rate_hz
    for k in range(n):
        stamp = T0 + k * dt
        clock = Clock()
        _stamp(clock.clock, stamp)
        out.append((CLOCK, clock, stamp))
        js = JointState(name=[f'leg_{i}' for i in range(1, 7)])
        _stamp(js.header.stamp, stamp)
        js.position = (0.6 + 0.01 * rng.standard_normal(6)).tolist()
        js.velocity = rng.standard_normal(6).tolist()
        js.effort = (100.0 * rng.standard_normal(6)).tolist()
        out.append((JS, js, stamp + int(rng.integers(10_000, 200_000))))
        pose = PoseStamped()
        pose.header.frame_id = 'hexapod_base'
        _stamp(pose.header.stamp, stamp)
        p = rng.standard_normal(3) * 0.01
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p.tolist()
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = q.tolist()
        out.append((POSE, pose, stamp + int(rng.integers(10_000, 200_000))))
        if k in (0, n // 2):
            arr = DiagnosticArray()
            _stamp(arr.header.stamp, stamp)
            arr.status = [
                DiagnosticStatus(
                    level=DiagnosticStatus.OK,
                    name='guard',
                    message=f'verdict {k}',
                    values=[KeyValue(key='margin', value=f'{rng.random():.9g}')],
                )
            ]
            out.append((GUARD, arr, stamp + 1000))
    return out


def write_log(path: Path, messages, compression: str = 'zstd', **kwargs) -> Path:
    with LogWriter(path, compression=compression, custom_data={'run': 'unit'}, **kwargs) as w:
        for topic in (CLOCK, JS, POSE, GUARD):
            w.add_channel(topic, TYPES[topic], QOS[topic])
        for topic, msg, t in messages:
            w.write(topic, t, serialize_message(msg), t - 5000)
    return path


@pytest.fixture(scope='module')
def sent():
    return make_messages()


@pytest.fixture(
    scope='module',
    params=[('zstd', True), ('lz4', True), ('none', False)],
    ids=['zstd-background', 'lz4-background', 'none-inline'],
)
def log(request, tmp_path_factory, sent):
    compression, background = request.param
    return write_log(
        tmp_path_factory.mktemp('log') / 'run.mcap', sent, compression, background=background
    )


def by_topic(messages):
    out: dict[str, list] = {}
    for topic, msg, t in messages:
        out.setdefault(topic, []).append((msg, t))
    return out


# --- message definitions ------------------------------------------------------------------------


def test_posestamped_definition_has_rosbag2s_layout():
    text = msgdefs.message_definition('geometry_msgs/msg/PoseStamped')
    share = msgdefs.share_dirs()[-1]
    root = (share / 'geometry_msgs/msg/PoseStamped.msg').read_text()
    assert text.startswith(root)  # the root file verbatim, comments included
    parts = text[len(root) :].split('\n' + '=' * 80 + '\nMSG: ')
    assert parts[0] == ''
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    # rosbag2: depth first, each file's dependencies in sorted order, each type once
    assert names == [
        'geometry_msgs/Pose',
        'geometry_msgs/Point',
        'geometry_msgs/Quaternion',
        'std_msgs/Header',
        'builtin_interfaces/Time',
    ]
    for name, part in zip(names, parts[1:], strict=True):
        pkg, typ = name.split('/')
        assert part.split('\n', 1)[1] == (share / pkg / 'msg' / f'{typ}.msg').read_text()


@pytest.mark.parametrize('type_name', CONTRACT_TYPES)
def test_definition_parses_to_the_jazzy_types_and_hashes_to_the_installed_hash(type_name):
    text = msgdefs.message_definition(type_name)
    parsed = get_types_from_msg(text, type_name)  # rosbags' own .msg parser
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for name, (_, fields) in parsed.items():
        assert [f[0] for f in fields] == [f[0] for f in jazzy.fielddefs[name][1]], name
    store = get_typestore(Stores.EMPTY)
    store.register(parsed)
    # rosbags' independent RIHS01 (REP-2016) of our text == rosidl's hash == our recomputation
    assert store.hash_rihs01(type_name) == msgdefs.type_hash(type_name)
    assert msgdefs.recompute_type_hash(type_name) == msgdefs.type_hash(type_name)
    assert msgdefs.message_definition(type_name) is text  # cached


def test_unknown_type_names_the_type():
    with pytest.raises(msgdefs.MessageDefinitionError, match='no_such_msgs/msg/Thing'):
        msgdefs.message_definition('no_such_msgs/msg/Thing')
    with pytest.raises(msgdefs.MessageDefinitionError, match='not <package>'):
        msgdefs.message_definition('PoseStamped')


@pytest.mark.parametrize(
    ('type_name', 'stamped'),
    [
        ('geometry_msgs/msg/PoseStamped', True),
        ('rosgraph_msgs/msg/Clock', True),
        ('diagnostic_msgs/msg/DiagnosticArray', True),
        ('diagnostic_msgs/msg/DiagnosticStatus', False),  # constants first, no header
        ('visualization_msgs/msg/MarkerArray', False),
        ('geometry_msgs/msg/Pose', False),
    ],
)
def test_stamp_is_read_from_cdr_without_decoding(type_name, stamped):
    assert starts_with_stamp(msgdefs.message_definition(type_name)) is stamped
    if stamped:
        pkg, _, name = type_name.split('/')
        msg = getattr(__import__(f'{pkg}.msg', fromlist=[name]), name)()
        t = msg.clock if name == 'Clock' else msg.header.stamp
        t.sec, t.nanosec = 1_234_567, 890_123_456
        assert cdr_stamp_ns(serialize_message(msg)) == 1_234_567 * NS + 890_123_456


# --- written files, read by two independent readers ----------------------------------------------


def test_header_schemas_and_channel_metadata(log):
    with open(log, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    assert header.library.startswith('hexapod-mcap-log/')
    assert {s.name: s.encoding for s in summary.schemas.values()} == {
        t: 'ros2msg' for t in TYPES.values()
    }
    for s in summary.schemas.values():
        assert s.data.decode() == msgdefs.message_definition(s.name)
    by_name = {c.topic: c for c in summary.channels.values()}
    assert set(by_name) == set(TYPES)
    for topic, ch in by_name.items():
        assert ch.message_encoding == 'cdr'
        assert summary.schemas[ch.schema_id].name == TYPES[topic]
        assert yaml.safe_load(ch.metadata['offered_qos_profiles']) == QOS[topic]
        assert ch.metadata['topic_type_hash'] == msgdefs.type_hash(TYPES[topic])


def test_statistics_and_chunk_timing(log, sent):
    with open(log, 'rb') as f:
        summary = make_reader(f).get_summary()
    st = summary.statistics
    counts = {t: len(v) for t, v in by_topic(sent).items()}
    assert st.message_count == len(sent)
    ids = {c.topic: c.id for c in summary.channels.values()}
    assert {t: st.channel_message_counts[ids[t]] for t in counts} == counts
    assert st.message_start_time == min(t for _, _, t in sent)
    assert st.message_end_time == max(t for _, _, t in sent)
    assert st.metadata_count == 1
    # chunks close every 1 s of log time: 2.5 s of messages -> 3 chunks, none spanning > 1 s
    assert st.chunk_count == len(summary.chunk_indexes) == 3
    for ci in summary.chunk_indexes:
        assert ci.message_end_time - ci.message_start_time <= NS
        assert ci.message_index_length > 0
    assert summary.metadata_indexes[0].name == 'rosbag2'


def test_rosbag2_metadata_record(log, sent):
    with open(log, 'rb') as f:
        records = list(make_reader(f).iter_metadata())
    assert [r.name for r in records] == ['rosbag2']
    md = yaml.safe_load(records[0].metadata['serialized_metadata'])
    times = [t for _, _, t in sent]
    assert list(md) == [
        'version',
        'storage_identifier',
        'duration',
        'starting_time',
        'message_count',
        'topics_with_message_count',
        'compression_format',
        'compression_mode',
        'relative_file_paths',
        'files',
        'custom_data',
        'ros_distro',
    ]
    assert md['version'] == 9
    assert md['storage_identifier'] == 'mcap'
    assert md['ros_distro'] == 'jazzy'
    assert md['message_count'] == len(sent)
    assert md['starting_time'] == {'nanoseconds_since_epoch': min(times)}
    assert md['duration'] == {'nanoseconds': max(times) - min(times)}
    assert md['compression_format'] == md['compression_mode'] == ''
    assert md['relative_file_paths'] == [log.name]
    assert md['files'][0]['path'] == log.name
    assert md['files'][0]['message_count'] == len(sent)
    assert md['custom_data'] == {'run': 'unit'}
    counts = {t: len(v) for t, v in by_topic(sent).items()}
    topics = {x['topic_metadata']['name']: x for x in md['topics_with_message_count']}
    for topic, x in topics.items():
        tm = x['topic_metadata']
        assert x['message_count'] == counts[topic]
        assert tm['type'] == TYPES[topic]
        assert tm['serialization_format'] == 'cdr'
        assert tm['offered_qos_profiles'] == QOS[topic]  # a YAML list (version 9), not a string
        assert tm['type_description_hash'] == msgdefs.type_hash(TYPES[topic])


def test_messages_decode_equal_with_rclpy_mcap_ros2_and_rosbags(log, sent):
    expected = by_topic(sent)
    # 1) our reader + rclpy: log-time order, both timestamps kept
    with LogReader(log, validate_crcs=True) as r:
        assert not r.truncated and not r.warnings
        got = list(r.messages())
    order = sorted(range(len(sent)), key=lambda i: sent[i][2])
    assert [(m.topic, m.log_time_ns) for m in got] == [(sent[i][0], sent[i][2]) for i in order]
    assert all(m.publish_time_ns == m.log_time_ns - 5000 for m in got)
    for m, i in zip(got, order, strict=True):
        assert deserialize_message(m.data, CLASSES[m.topic]) == sent[i][1]
    # 2) mcap_ros2 read_ros2_messages (dynamic classes from the file's schemas)
    decoded: dict[str, list] = {}
    for m in read_ros2_messages(str(log)):
        decoded.setdefault(m.channel.topic, []).append(m.ros_msg)
    for topic in expected:
        want = [msg for msg, _ in sorted(expected[topic], key=lambda x: x[1])]
        assert len(decoded[topic]) == len(want)
        for d, w in zip(decoded[topic], want, strict=True):
            assert_same(topic, d, w)
    # 3) rosbags AnyReader on the bare file, types parsed from the file's own schemas
    with AnyReader([log]) as ar:
        assert ar.message_count == len(sent)
        conns = {c.topic: c for c in ar.connections}
        assert {t: c.msgtype for t, c in conns.items()} == TYPES
        seen: dict[str, list] = {}
        for conn, t, raw in ar.messages():
            seen.setdefault(conn.topic, []).append((t, ar.deserialize(raw, conn.msgtype)))
        for topic in expected:
            want = sorted(expected[topic], key=lambda x: x[1])
            assert [t for t, _ in seen[topic]] == [t for _, t in want]
            for (_, d), (w, _) in zip(seen[topic], want, strict=True):
                assert_same(topic, d, w)
        qos = conns[GUARD].ext.offered_qos_profiles[0]
        assert qos.durability.name == 'TRANSIENT_LOCAL' and qos.depth == 1


def test_rosbags_rosbag2_reader_and_mcap_ros2_decoder_factory(log, sent):
    with Rosbag2Reader(log) as rr:
        assert rr.message_count == len(sent)
        assert rr.duration == max(t for *_, t in sent) - min(t for *_, t in sent) + 1
        assert {c.topic: c.msgcount for c in rr.connections} == {
            t: len(v) for t, v in by_topic(sent).items()
        }
    with open(log, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = sum(1 for _ in reader.iter_decoded_messages(topics=[JS]))
    assert n == len(by_topic(sent)[JS])


def _level(level) -> int:
    return int.from_bytes(level) if isinstance(level, bytes) else int(level)


def assert_same(topic: str, decoded, msg) -> None:
    """Field-by-field equality of a dynamically decoded message and the rclpy original."""
    if topic == CLOCK:
        assert (decoded.clock.sec, decoded.clock.nanosec) == (msg.clock.sec, msg.clock.nanosec)
        return
    h = decoded.header
    assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (
        msg.header.stamp.sec,
        msg.header.stamp.nanosec,
        msg.header.frame_id,
    )
    if topic == POSE:
        a, b = decoded.pose, msg.pose
        assert [a.position.x, a.position.y, a.position.z] == [
            b.position.x,
            b.position.y,
            b.position.z,
        ]
        assert [a.orientation.x, a.orientation.y, a.orientation.z, a.orientation.w] == [
            b.orientation.x,
            b.orientation.y,
            b.orientation.z,
            b.orientation.w,
        ]
    elif topic == JS:
        assert list(decoded.name) == list(msg.name)
        for field in ('position', 'velocity', 'effort'):
            np.testing.assert_array_equal(getattr(decoded, field), getattr(msg, field))
    else:
        assert [(s.name, s.message, _level(s.level)) for s in decoded.status] == [
            (s.name, s.message, _level(s.level)) for s in msg.status
        ]
        assert [(kv.key, kv.value) for kv in decoded.status[0].values] == [
            (kv.key, kv.value) for kv in msg.status[0].values
        ]


def test_reader_summary_topic_filter_and_time_window(log, sent):
    with LogReader(log) as r:
        assert r.message_count == len(sent)
        assert r.topics[JS].message_count == len(by_topic(sent)[JS])
        assert r.topics[GUARD].offered_qos_profiles == QOS[GUARD]
        assert r.topics[POSE].type_hash == msgdefs.type_hash(TYPES[POSE])
        assert r.rosbag2_metadata['message_count'] == len(sent)
        lo, hi = T0 + NS // 2, T0 + NS
        got = list(r.messages([JS, POSE], start_ns=lo, end_ns=hi))
        want = sorted((t, topic) for topic, _, t in sent if topic in (JS, POSE) and lo <= t <= hi)
        assert sorted((m.log_time_ns, m.topic) for m in got) == want
        assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)
        n = sum(1 for _ in decoded_messages(r, CLOCK, end_ns=T0 + 9 * NS // 1000))
        assert n == 10  # inclusive end
        with pytest.raises(LogError, match='no such topics'):
            list(r.messages('/hexapod/nope'))


# --- killed writers ----------------------------------------------------------------------------


@pytest.fixture(scope='module')
def zstd_log(tmp_path_factory, sent):
    return write_log(tmp_path_factory.mktemp('z') / 'full.mcap', sent, 'zstd')


def _chunks(path: Path):
    """Chunk indexes in file order, each with the number of messages it holds."""
    with open(path, 'rb') as f:
        chunks = sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )
        counts = []
        for c in chunks:
            f.seek(c.chunk_start_offset + 9)
            records = breakup_chunk(Chunk.read(ReadDataStream(f)))
            counts.append(sum(isinstance(x, Message) for x in records))
    return chunks, counts


def _cut_points(chunks, size: int, rng) -> list[int]:
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    pts = {chunks[0].chunk_start_offset, *ends, size - 1, size - 30}
    pts |= {e - 1 for e in ends} | {e + 5 for e in ends}
    pts |= {int(x) for x in rng.integers(chunks[0].chunk_start_offset, size, 8)}
    return sorted(pts)


def test_killed_writer_loses_only_the_open_chunk(zstd_log, tmp_path, sent):
    """Property over cut points: a file cut anywhere keeps exactly the messages of the chunks
    completed before the cut (all of them if only the summary is cut), with a warning that the
    summary is missing."""
    chunks, counts = _chunks(zstd_log)
    assert sum(counts) == len(sent)
    data = zstd_log.read_bytes()
    rng = np.random.default_rng(7)
    for cut in _cut_points(chunks, len(data), rng):
        path = tmp_path / f'cut{cut}.mcap'
        path.write_bytes(data[:cut])
        n_complete = sum(
            n
            for c, n in zip(chunks, counts, strict=True)
            if c.chunk_start_offset + c.chunk_length <= cut
        )
        # the reader's order: log time, ties in file (= write) order
        expected = sorted(sent[:n_complete], key=lambda x: x[2])
        with pytest.warns(LogTruncatedWarning, match='summary missing'):
            r = LogReader(path)
        with r:
            got = list(r.messages())
            assert r.truncated
            assert r.message_count == len(expected)
            assert sum(t.message_count for t in r.topics.values()) == len(expected)
        assert [(m.topic, m.log_time_ns) for m in got] == [(t, lt) for t, _, lt in expected]
        for m, (_, msg, _) in zip(got, expected, strict=True):
            assert deserialize_message(m.data, CLASSES[m.topic]) == msg
    # cut inside the last chunk: what is lost is that chunk alone, at most 1 s of log time
    path = tmp_path / 'last.mcap'
    path.write_bytes(data[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2])
    with pytest.warns(LogTruncatedWarning), LogReader(path) as r:
        assert r.message_count == len(sent) - counts[-1]
    lost = [t for _, _, t in sent[len(sent) - counts[-1] :]]
    assert max(lost) - min(lost) <= NS


def test_bad_files_give_a_log_error_naming_the_file(tmp_path, zstd_log):
    missing = tmp_path / 'missing.mcap'
    with pytest.raises(LogError, match=r'missing\.mcap: no such file'):
        LogReader(missing)
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    with pytest.raises(LogError, match=r'empty\.mcap: empty file'):
        LogReader(empty)
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'PK\x03\x04 this is a zip, not a log' * 4)
    with pytest.raises(LogError, match=r'bad\.mcap: not an MCAP file \(bad magic'):
        LogReader(bad)
    head = tmp_path / 'head.mcap'
    head.write_bytes(zstd_log.read_bytes()[:20])
    with pytest.raises(LogError, match=r'head\.mcap: truncated or damaged before the end'):
        LogReader(head)
    with pytest.raises(LogError, match='not a regular file'):
        LogReader(tmp_path)


def test_other_profiles_are_refused(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / 'json.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='x')
        w.finish()
    with pytest.raises(LogError, match=r'profile is .*expected "ros2"'):
        LogReader(path)


def test_header_only_file_is_an_empty_truncated_log(tmp_path):
    w = LogWriter(tmp_path / 'x.mcap')
    w.flush()
    data = w.path.read_bytes()
    w.finish()
    path = tmp_path / 'killed_at_start.mcap'
    path.write_bytes(data)
    with pytest.warns(LogTruncatedWarning), LogReader(path) as r:
        assert r.message_count == 0 and r.topics == {} and list(r.messages()) == []


# --- the writer's contract --------------------------------------------------------------------


def test_writer_refuses_bad_use(tmp_path):
    path = tmp_path / 'a.mcap'
    w = LogWriter(path)
    cid = w.add_channel(POSE, TYPES[POSE])
    assert w.add_channel(POSE, 'geometry_msgs/PoseStamped') == cid  # same topic, same type
    with pytest.raises(LogError, match='already recorded as geometry_msgs/msg/PoseStamped'):
        w.add_channel(POSE, TYPES[JS])
    with pytest.raises(LogError, match='fully qualified'):
        w.add_channel('platform/pose', TYPES[POSE])
    with pytest.raises(LogError, match='no channel'):
        w.write('/nope', 0, b'')
    with pytest.raises(LogError, match='reliability must be one of'):
        qos_profile(reliability='sometimes')
    with pytest.raises(msgdefs.MessageDefinitionError):
        w.add_channel('/x', 'no_such_msgs/msg/X')
    w.finish()
    w.finish()  # idempotent
    with pytest.raises(LogError, match='finished'):
        w.write(cid, 0, serialize_message(PoseStamped()))
    with pytest.raises(LogError, match='exists; a log is never overwritten'):
        LogWriter(path)
    with pytest.raises(LogError, match='compression must be one of'):
        LogWriter(tmp_path / 'b.mcap', compression='gzip')


@pytest.mark.parametrize('background', [True, False], ids=['background', 'inline'])
def test_concurrent_writers_lose_nothing(tmp_path, background):
    path = tmp_path / 'threads.mcap'
    w = LogWriter(path, chunk_size=4096, background=background)
    topics = [f'/hexapod/t{i}' for i in range(4)]
    for t in topics:
        w.add_channel(t, 'rosgraph_msgs/msg/Clock')
    n = 2000

    def work(i):
        c = Clock()
        for k in range(n):
            c.clock.sec, c.clock.nanosec = i, k
            w.write(topics[i], T0 + k * 1000, serialize_message(c))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    w.finish()
    with LogReader(path, validate_crcs=True) as r:
        assert r.message_count == 4 * n
        per = {
            t: sorted(deserialize_message(m.data, Clock).clock.nanosec for m in r.messages(t))
            for t in topics
        }
    assert all(v == list(range(n)) for v in per.values())
    with open(path, 'rb') as f:
        seqs = {}
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(ch.topic, []).append(m.sequence)
    assert all(sorted(s) == list(range(1, n + 1)) for s in seqs.values())  # per-channel sequence


def test_open_chunk_is_closed_by_wall_time(tmp_path):
    w = LogWriter(tmp_path / 'quiet.mcap', chunk_interval_ns=20_000_000, background=False)
    w.add_channel(CLOCK, TYPES[CLOCK])
    w.write(CLOCK, T0, serialize_message(Clock()))
    assert not w.flush_if_due()  # younger than 20 ms
    time.sleep(0.03)
    assert w.flush_if_due() and w.chunks_closed == 1
    size = w.path.stat().st_size
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', LogTruncatedWarning)
        with LogReader(w.path) as r:  # readable while still being written
            assert r.message_count == 1 and r.truncated
    w.finish()
    assert w.path.stat().st_size > size


def test_default_log_path_is_a_utc_stamp(tmp_path):
    import datetime as dt

    now = dt.datetime(2025, 1, 2, 3, 4, 5, 678_000, tzinfo=dt.UTC)
    p = default_log_path(tmp_path, now)
    assert p == tmp_path / '20250102T030405.678Z.mcap'
    p.write_bytes(b'')
    assert default_log_path(tmp_path, now) == tmp_path / '20250102T030405.678Z-1.mcap'


def test_old_integer_qos_profiles_are_read_as_names():
    text = (
        '- history: 1\n  depth: 10\n  reliability: 2\n  durability: 1\n'
        '  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 3\n'
        '  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false'
    )
    (p,) = qos_profiles_from_yaml(text)
    assert (p['history'], p['reliability'], p['durability'], p['liveliness']) == (
        'keep_last',
        'best_effort',
        'transient_local',
        'manual_by_topic',  # rmw value 3 (2 is the deprecated manual_by_node)
    )
    assert qos_profiles_from_yaml('') == []


def test_writer_thread_closes_quiet_chunks_by_itself(tmp_path):
    w = LogWriter(tmp_path / 'bg.mcap', chunk_interval_ns=50_000_000)
    w.add_channel(CLOCK, TYPES[CLOCK])
    w.write(CLOCK, T0, serialize_message(Clock()))
    deadline = time.monotonic() + 5.0
    while w.chunks_closed == 0:  # no further write, no call: the thread closes it
        assert time.monotonic() < deadline
        time.sleep(0.01)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', LogTruncatedWarning)
        with LogReader(w.path) as r:
            assert r.message_count == 1
    w.finish()


def test_a_failed_writer_thread_fails_the_next_write(tmp_path):
    w = LogWriter(tmp_path / 'fail.mcap', chunk_size=100)
    cid = w.add_channel(CLOCK, TYPES[CLOCK])
    w._file.close()  # the file goes away under the writer (as on a lost disk)
    data = serialize_message(Clock())
    deadline = time.monotonic() + 5.0
    with pytest.raises(LogError, match='writing failed'):
        while time.monotonic() < deadline:
            w.write(cid, T0, data)
            time.sleep(0.01)
    with pytest.raises(LogError, match='writing failed'):
        w.finish()
