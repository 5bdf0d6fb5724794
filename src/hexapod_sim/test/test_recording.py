"""The ROS-side recorder over real DDS: what it subscribes to (namespace, late topics, latched
topics, QoS, type hashes), what it writes (log and publish times, own messages), and what a
recording process leaves behind when it is stopped with SIGTERM or killed with SIGKILL.

Run as a script, this file is the publisher and the recorder process of the process tests:
``python test_recording.py publish <rate_hz> <seconds>``, ``python test_recording.py record OUT``
(a ``TopicRecorder`` on a node of its own, like ``ros2 bag record`` of the namespace).
"""

from __future__ import annotations

import signal
import sys
import time
import warnings
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hexapod_sim import msgdefs
from hexapod_sim.mcap_log import LogReader, LogTruncatedWarning, LogWriter
from hexapod_sim.ros.recorder import (
    TopicRecorder,
    deserialize,
    message_class,
    qos_to_dict,
    recording_qos,
    replay_qos,
    type_name_of,
)

NS = 1_000_000_000
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _executor(context, *nodes):
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    return ex


class FakeSimClock:
    """A plant-like clock: 1 ms per call, so log times are known exactly."""

    def __init__(self):
        self.t = 5 * NS

    def __call__(self) -> int:
        self.t += 1_000_000
        return self.t


@pytest.mark.parametrize('polled', [False, True], ids=['callbacks', 'polled'])
def test_recorder_over_dds(rclpy_context, spin, tmp_path, polled):
    """Both ways of receiving: executor callbacks, and polled (the plant's: the recorder's node
    is in no executor; ``drain``/``maintain`` take what is waiting, the deferred writer writes
    it in ``flush_if_due``)."""
    import rclpy

    pub_node = rclpy.create_node('probe', namespace='hexapod', context=rclpy_context)
    rec_node = rclpy.create_node('rec', context=rclpy_context)
    # latched before the recorder exists: transient-local must still deliver it
    guard = pub_node.create_publisher(DiagnosticArray, 'guard/state', LATCHED)
    verdict = DiagnosticArray(status=[DiagnosticStatus(name='guard', message='ok')])
    verdict.header.stamp.sec = 7
    guard.publish(verdict)
    pose_pub = pub_node.create_publisher(PoseStamped, 'platform/pose_truth', 50)
    clock_pub = pub_node.create_publisher(Clock, '/clock', 10)
    outside = pub_node.create_publisher(String, '/elsewhere/chatter', 10)
    pub_node.create_publisher(  # best effort
        JointState,
        'legs/joint_states',
        QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    own_pub = rec_node.create_publisher(PoseStamped, '/hexapod/platform/own', 10)
    clock = FakeSimClock()
    if polled:
        writer = LogWriter(tmp_path / 'rec.mcap', background=False, deferred=True)
        ex = _executor(rclpy_context, pub_node)
    else:
        writer = LogWriter(tmp_path / 'rec.mcap')
        ex = _executor(rclpy_context, pub_node, rec_node)
    rec = TopicRecorder(
        rec_node,
        writer,
        'hexapod',
        discovery_period=0.1,
        clock=clock,
        own=[own_pub],
        polled=polled,
    )

    def spin(executor, predicate, timeout, _spin=spin):
        def step():
            if polled:
                rec.drain()
                rec.maintain(time.monotonic_ns())
                writer.flush_if_due()
            return predicate()

        return _spin(executor, step, timeout)

    want = {
        '/hexapod/guard/state',
        '/hexapod/platform/pose_truth',
        '/clock',
        '/hexapod/legs/joint_states',
    }
    assert spin(ex, lambda: want <= set(rec.topics), 10.0), rec.topics
    assert '/elsewhere/chatter' not in rec.topics and '/rosout' not in rec.topics
    assert spin(ex, lambda: writer.topic_counts().get('/hexapod/guard/state') == 1, 5.0)
    # a topic that appears after the recorder started is found by the periodic scan
    late = pub_node.create_publisher(PoseStamped, 'platform/pose_estimate', 10)
    assert spin(ex, lambda: '/hexapod/platform/pose_estimate' in rec.topics, 5.0)
    assert spin(
        ex,
        lambda: pose_pub.get_subscription_count() == 1 and late.get_subscription_count() == 1,
        5.0,
    )
    sent = []
    for k in range(300):
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = 100 + k // 1000, (k % 1000) * 1_000_000
        m.pose.position.x = float(k)
        pose_pub.publish(m)
        sent.append(m)
        if k % 50 == 0:
            c = Clock()
            c.clock.sec = k
            clock_pub.publish(c)
            outside.publish(String(data='not recorded'))
            late.publish(m)
        ex.spin_once(timeout_sec=0.0)
    if polled:  # nothing is taken until the owner drains: all 300 wait in the queue
        assert writer.topic_counts()['/hexapod/platform/pose_truth'] == 0
    assert spin(ex, lambda: writer.topic_counts()['/hexapod/platform/pose_truth'] == 300, 5.0)
    assert spin(ex, lambda: writer.topic_counts()['/clock'] == 6, 2.0)
    # own messages: no DDS round trip, and no duplicate through a subscription
    own = PoseStamped()
    own.header.stamp.sec = 42
    data = serialize_message(own)
    own_pub.publish(data)
    rec.record_own(own_pub, data=data)
    rec.record_own('platform/relative', PoseStamped, own)  # resolved in the node's namespace
    spin(ex, lambda: False, 0.2)
    reported_hash = str(
        pub_node.get_publishers_info_by_topic('/hexapod/platform/pose_truth')[0].topic_type_hash
    )
    rec.close()
    rec.close()  # idempotent
    assert writer.finished

    with LogReader(writer.path) as r:
        topics = r.topics
        assert set(topics) == want | {
            '/hexapod/platform/pose_estimate',
            '/hexapod/platform/own',
            '/platform/relative',
        }
        assert topics['/hexapod/platform/own'].message_count == 1
        assert topics['/platform/relative'].message_count == 1
        qos = topics['/hexapod/guard/state'].offered_qos_profiles
        assert [(q['reliability'], q['durability']) for q in qos] == [
            ('reliable', 'transient_local')
        ]
        assert (
            topics['/hexapod/legs/joint_states'].offered_qos_profiles[0]['reliability']
            == 'best_effort'
        )
        assert topics['/hexapod/platform/own'].offered_qos_profiles[0]['depth'] == 10
        # the hash the DDS graph reports == the installed one == the one in the channel metadata
        assert reported_hash == msgdefs.type_hash('geometry_msgs/msg/PoseStamped')
        assert topics['/hexapod/platform/pose_truth'].type_hash == reported_hash
        poses = list(r.messages('/hexapod/platform/pose_truth'))
        assert [deserialize(m) for m in poses] == sent  # nothing lost, nothing reordered
        # log time from the recorder's clock, publish time = the header stamp from the CDR
        times = [m.log_time_ns for m in r.messages()]
        assert all(5 * NS < t <= clock.t for t in times)
        if polled:  # one clock reading per drain: the messages of one drain share it
            pose_times = [m.log_time_ns for m in poses]
            assert pose_times == sorted(pose_times)
        else:  # one reading per message
            assert len(set(times)) == len(times)
        assert [m.publish_time_ns for m in poses] == [
            s.header.stamp.sec * NS + s.header.stamp.nanosec for s in sent
        ]
        (latched,) = r.messages('/hexapod/guard/state')
        assert deserialize(latched) == verdict and latched.publish_time_ns == 7 * NS
    with AnyReader([writer.path]) as ar:
        assert ar.message_count == r.message_count
    for n in (pub_node, rec_node):
        n.destroy_node()
    ex.shutdown()


def test_qos_conversions():
    p = QoSProfile(depth=7, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    d = qos_to_dict(p)
    assert d['history'] == 'keep_last' and d['depth'] == 7
    assert (d['reliability'], d['durability'], d['liveliness']) == (
        'reliable',
        'transient_local',
        'system_default',
    )
    assert d['deadline'] == {'sec': 0, 'nsec': 0}
    back = replay_qos([d])
    assert back.durability == DurabilityPolicy.TRANSIENT_LOCAL and back.depth == 7
    volatile = replay_qos([qos_to_dict(QoSProfile(depth=3))])
    assert volatile.durability == DurabilityPolicy.VOLATILE and volatile.depth == 100
    mixed = replay_qos(
        [d, qos_to_dict(QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))]
    )
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    assert mixed.durability == DurabilityPolicy.VOLATILE
    assert replay_qos([]).reliability == ReliabilityPolicy.RELIABLE
    sub = recording_qos([p, QoSProfile(depth=1)], depth=123)
    assert sub.depth == 123 and sub.durability == DurabilityPolicy.VOLATILE
    assert sub.reliability == ReliabilityPolicy.RELIABLE
    assert recording_qos([p]).durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_message_classes_from_type_names():
    assert message_class('geometry_msgs/msg/PoseStamped') is PoseStamped
    assert message_class('sensor_msgs/JointState') is JointState
    assert type_name_of(DiagnosticArray) == 'diagnostic_msgs/msg/DiagnosticArray'
    with pytest.raises(msgdefs.MessageDefinitionError, match='not importable'):
        message_class('geometry_msgs/msg/NoSuchType')


# --- recording processes ------------------------------------------------------------------------

POSE_TOPIC = '/hexapod/platform/pose_truth'


def _start_graph(node_processes, out: Path, rate_hz: int, seconds: float):
    node_processes.start(
        'publisher', [sys.executable, __file__, 'publish', str(rate_hz), str(seconds)]
    )
    rec = node_processes.start(
        'recorder',
        [sys.executable, __file__, 'record', str(out)],
    )
    deadline = time.monotonic() + 20.0
    while 'recording to' not in node_processes.output('recorder'):
        assert time.monotonic() < deadline, node_processes.output('recorder')
        node_processes.assert_alive()
        time.sleep(0.05)
    return rec


def _wait_for_messages(path: Path, minimum_bytes: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists() or path.stat().st_size < minimum_bytes:
        assert time.monotonic() < deadline, 'the recorder wrote no chunk'
        time.sleep(0.05)


@pytest.mark.system
def test_sigterm_leaves_a_finalised_indexed_log(node_processes, tmp_path):
    out = tmp_path / 'term.mcap'
    _start_graph(node_processes, out, 200, 30.0)
    _wait_for_messages(out, 1000)  # the first chunk is out
    time.sleep(0.3)
    assert node_processes.stop('recorder', signal.SIGTERM) == 0, node_processes.output('recorder')
    assert 'wrote' in node_processes.output('recorder')
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # a finalised file reads without any warning
        with LogReader(out, validate_crcs=True) as r:
            assert not r.truncated
            md = r.rosbag2_metadata
            poses = [deserialize(m) for m in r.messages(POSE_TOPIC)]
    assert md['message_count'] == r.message_count > 0
    assert {t['topic_metadata']['name'] for t in md['topics_with_message_count']} >= {
        POSE_TOPIC,
        '/hexapod/guard/state',
    }
    seq = [int(p.pose.position.x) for p in poses]
    assert seq == list(range(seq[0], seq[0] + len(seq)))  # reliable: no gap
    with AnyReader([out]) as ar:
        assert ar.message_count == r.message_count


@pytest.mark.system
def test_sigkill_keeps_every_message_older_than_the_last_chunk(node_processes, tmp_path):
    out = tmp_path / 'kill.mcap'
    _start_graph(node_processes, out, 200, 30.0)
    _wait_for_messages(out, 1000)  # the first chunk (~1 s of 200 Hz poses) is out
    time.sleep(1.6)  # one more closed, one open
    killed_at = time.time_ns()
    node_processes.stop('recorder', signal.SIGKILL)
    with pytest.warns(LogTruncatedWarning, match='summary missing'):
        r = LogReader(out)
    with r:
        assert r.truncated and r.rosbag2_metadata is None
        poses = list(r.messages(POSE_TOPIC))
        # log time = the recorder's ROS (system) clock: the open chunk held <= 1 s of it,
        # plus the discovery tick that closes a quiet chunk (0.5 s) and scheduling slack
        assert r.end_time_ns >= killed_at - int(2.0 * NS)
    seq = [int(deserialize(m).pose.position.x) for m in poses]
    assert len(seq) > 100
    assert seq == list(range(seq[0], seq[0] + len(seq)))  # a complete prefix, no holes


def _publisher_main(rate_hz: float, seconds: float) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init()
    node = rclpy.create_node('publisher', namespace='hexapod')
    guard = node.create_publisher(DiagnosticArray, 'guard/state', LATCHED)
    guard.publish(DiagnosticArray(status=[DiagnosticStatus(name='guard', message='latched')]))
    pub = node.create_publisher(PoseStamped, 'platform/pose_truth', 100)
    msg = PoseStamped()
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    k = 0
    try:
        while rclpy.ok() and time.monotonic() - t0 < seconds:
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.pose.position.x = float(k)
            pub.publish(msg)
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _recorder_main(path: str) -> int:
    """Record ``/hexapod/*``, ``/clock`` and ``/diagnostics`` to ``path`` until SIGINT/SIGTERM."""
    from rclpy.node import Node

    from hexapod_kinematics.ros.executor import run_node

    class Recorder(Node):
        def __init__(self):
            super().__init__('recorder')
            self.writer = LogWriter(path)
            self.recorder = TopicRecorder(self, self.writer)
            self.get_logger().info(f'recording to {path}')

        def close(self) -> None:
            self.recorder.close()
            self.get_logger().info(f'wrote {self.writer.message_count} messages to {path}')

    return run_node(Recorder, ['recorder'])


if __name__ == '__main__':
    if sys.argv[1:2] == ['publish']:
        sys.exit(_publisher_main(float(sys.argv[2]), float(sys.argv[3])))
    if sys.argv[1:2] == ['record']:
        sys.exit(_recorder_main(sys.argv[2]))
