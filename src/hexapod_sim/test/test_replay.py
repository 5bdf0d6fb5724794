"""``replay`` over DDS: a recorded log replayed into a graph and recorded again gives the same
decoded messages with the original timing; rate, window and topic selection; and the exit codes
and messages for bad, truncated and interrupted replays."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hexapod_sim.mcap_log import LogReader, LogWriter, qos_profile
from hexapod_sim.nodes.replay import EXIT_BAD_LOG, EXIT_TRUNCATED, describe, parse_args
from hexapod_sim.ros.recorder import TopicRecorder, deserialize

NS = 1_000_000_000
BIN = Path(sys.prefix) / 'bin'
POSE, EFFORT, GUARD, CLOCK = (
    '/hexapod/platform/pose_truth',
    '/hexapod/legs/effort_command',
    '/hexapod/guard/state',
    '/clock',
)


def _executor(context, *nodes):
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    return ex


def _record_original(context, spin, path: Path) -> None:
    """A probe publishes 1.5 s of 200 Hz poses, 100 Hz effort commands (effort only, as the
    controller sends them), 200 Hz /clock and one latched guard verdict; a recorder records."""
    import rclpy

    probe = rclpy.create_node('probe', namespace='hexapod', context=context)
    rec_node = rclpy.create_node('rec1', context=context)
    guard = probe.create_publisher(
        DiagnosticArray,
        'guard/state',
        QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
    )
    pose = probe.create_publisher(PoseStamped, 'platform/pose_truth', 50)
    effort = probe.create_publisher(JointState, 'legs/effort_command', 50)
    clock = probe.create_publisher(Clock, '/clock', 50)
    writer = LogWriter(path)
    ex = _executor(context, probe, rec_node)
    rec = TopicRecorder(rec_node, writer, 'hexapod', discovery_period=0.1)
    assert spin(
        ex, lambda: all(p.get_subscription_count() for p in (guard, pose, effort, clock)), 10.0
    )
    rng = np.random.default_rng(3)
    verdict = DiagnosticArray(
        status=[
            DiagnosticStatus(
                name='guard', message='ok', values=[KeyValue(key='margin', value='0.25')]
            )
        ]
    )
    guard.publish(verdict)
    t0 = time.monotonic()
    for k in range(300):
        stamp = 1000 * NS + k * 5_000_000
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, NS)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = rng.standard_normal(3).tolist()
        m.pose.orientation.w = 1.0
        pose.publish(m)
        c = Clock()
        c.clock = m.header.stamp
        clock.publish(c)
        if k % 2 == 0:
            e = JointState(name=[f'leg_{i}' for i in range(1, 7)])
            e.header.stamp = m.header.stamp
            e.effort = (100 * rng.standard_normal(6)).tolist()
            effort.publish(e)
        # irregular pacing (a 50 ms pause every 100 messages): replay must reproduce it
        pause = 0.05 if k % 100 == 99 else 0.0
        while time.monotonic() < t0 + (k + 1) * 0.005 + pause * ((k + 1) // 100):
            ex.spin_once(timeout_sec=0.001)
    want = {POSE: 300, CLOCK: 300, EFFORT: 150, GUARD: 1}
    assert spin(ex, lambda: all(writer.topic_counts().get(t) == n for t, n in want.items()), 5.0)
    rec.close()
    ex.shutdown()
    probe.destroy_node()
    rec_node.destroy_node()


def _record_replay(context, spin, node_processes, log: Path, out: Path, *args: str) -> str:
    """Replay ``log`` as a process while recording in-process into ``out``; return its output."""
    import rclpy

    rec_node = rclpy.create_node('rec2', context=context)
    writer = LogWriter(out)
    ex = _executor(context, rec_node)
    rec = TopicRecorder(rec_node, writer, 'hexapod', discovery_period=0.1)
    proc = node_processes.start('replay', [str(BIN / 'replay'), str(log), '--wait', '10', *args])
    assert spin(ex, lambda: proc.poll() is not None, 30.0), node_processes.output('replay')
    spin(ex, lambda: False, 0.3)  # drain what is still in flight
    rec.close()
    ex.shutdown()
    rec_node.destroy_node()
    out_text = node_processes.output('replay')
    assert proc.returncode == 0, out_text
    return out_text


def _by_topic(path: Path):
    with LogReader(path) as r:
        out: dict[str, list] = {}
        for m in r.messages():
            out.setdefault(m.topic, []).append((m.log_time_ns, deserialize(m)))
    return out


@pytest.fixture
def original(rclpy_context, spin, tmp_path):
    path = tmp_path / 'original.mcap'
    _record_original(rclpy_context, spin, path)
    return path


@pytest.mark.system
def test_replay_reproduces_messages_and_timing(
    original, rclpy_context, spin, node_processes, tmp_path
):
    out = tmp_path / 'replayed.mcap'
    text = _record_replay(rclpy_context, spin, node_processes, original, out)
    assert '/clock republished from the log' in text
    a, b = _by_topic(original), _by_topic(out)
    assert set(b) == set(a) == {POSE, EFFORT, GUARD, CLOCK}
    for topic in a:
        assert [m for _, m in b[topic]] == [m for _, m in a[topic]], topic  # decoded, not bytes
    # timing: offsets from the first message agree (loose: this shared VM stalls up to ~50 ms,
    # the replaying and the recording process both; 1-7 ms median measured with 2 busy cores)
    ta = np.array([t for t, _ in a[POSE]], float)
    tb = np.array([t for t, _ in b[POSE]], float)
    dev = np.abs((tb - tb[0]) - (ta - ta[0])) / 1e6  # ms
    stats = (np.median(dev), np.percentile(dev, 95), dev.max())
    assert np.median(dev) < 25.0 and np.percentile(dev, 95) < 100.0, stats
    span_a, span_b = (ta[-1] - ta[0]) / NS, (tb[-1] - tb[0]) / NS
    assert abs(span_b - span_a) < 0.15 + 0.05 * span_a, (span_a, span_b)
    # the original's pauses (>= 50 ms after messages 99 and 199) are reproduced
    gaps_a, gaps_b = np.diff(ta) / 1e6, np.diff(tb) / 1e6
    assert gaps_a[99] > 20.0 and gaps_a[199] > 20.0
    assert gaps_b[99] > 20.0 and gaps_b[199] > 20.0, (gaps_b[99], gaps_b[199])


@pytest.mark.system
def test_replay_rate_window_and_topic_selection(
    original, rclpy_context, spin, node_processes, tmp_path
):
    out = tmp_path / 'window.mcap'
    with LogReader(original) as r:
        t0 = r.start_time_ns
        expected = [m for m in r.messages(POSE) if t0 + NS // 2 <= m.log_time_ns <= t0 + NS]
    text = _record_replay(
        rclpy_context,
        spin,
        node_processes,
        original,
        out,
        '--rate', '2', '--start', '0.5', '--end', '1.0', '--exclude', '/clock', '--topics',
        POSE, 'hexapod/guard/state', CLOCK,
    )  # fmt: skip
    assert '/clock not republished' in text
    b = _by_topic(out)
    assert set(b) == {POSE}  # guard's only message is before --start, /clock excluded
    assert [m for _, m in b[POSE]] == [deserialize(m) for m in expected]
    span = (b[POSE][-1][0] - b[POSE][0][0]) / NS
    span_log = (expected[-1].log_time_ns - expected[0].log_time_ns) / NS
    assert abs(span - span_log / 2) < 0.1, (span, span_log)


# --- the CLI without a graph ------------------------------------------------------------------


def _small_log(path: Path, n: int = 60, period_ns: int = 5_000_000) -> Path:
    with LogWriter(path) as w:
        w.add_channel(POSE, 'geometry_msgs/msg/PoseStamped', [qos_profile(depth=10)])
        m = PoseStamped()
        for k in range(n):
            m.pose.position.x = float(k)
            w.write(POSE, 10 * NS + k * period_ns, serialize_message(m))
    return path


def _run(args, env, timeout=30.0):
    return subprocess.run(
        [str(BIN / 'replay'), *map(str, args)],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def test_bad_files_exit_2_naming_the_file(tmp_path, ros_env):
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a log at all\n' * 10)
    for path, why in (
        (tmp_path / 'missing.mcap', 'no such file'),
        (empty, 'empty file'),
        (junk, 'not an MCAP file'),
    ):
        res = _run([path], ros_env)
        assert res.returncode == EXIT_BAD_LOG
        assert f'replay: error: {path}: {why}' in res.stderr
    res = _run([_small_log(tmp_path / 'ok.mcap'), '--topics', '/nope'], ros_env)
    assert res.returncode == EXIT_BAD_LOG and "no topics ['/nope']" in res.stderr


def test_truncated_log_replays_what_is_readable_and_exits_3(tmp_path, ros_env):
    full = _small_log(tmp_path / 'full.mcap', n=3000, period_ns=1_000_000)  # 3 s: 3 chunks
    with open(full, 'rb') as f:
        last = max(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(full.read_bytes()[: last + 10])  # killed while writing the last chunk
    with pytest.warns(UserWarning), LogReader(cut) as r:
        readable = r.message_count
    assert 0 < readable < 3000
    res = _run([cut, '--wait', '0', '--rate', '50'], ros_env)
    assert res.returncode == EXIT_TRUNCATED, res.stderr
    assert 'summary missing' in res.stderr
    assert f'replayed {readable} messages' in res.stderr
    assert f'replayed the {readable} readable messages' in res.stderr


def test_info_and_argument_checks(tmp_path, capsys):
    log = _small_log(tmp_path / 'info.mcap')
    with LogReader(log) as r:
        text = describe(r)
    assert f'{POSE}  geometry_msgs/msg/PoseStamped  60' in text and 'duration:  0.295 s' in text
    with pytest.raises(SystemExit):
        parse_args([str(log), '--rate', '0'])
    with pytest.raises(SystemExit):
        parse_args([str(log), '--start', '2', '--end', '1'])
    assert 'must be > 0' in capsys.readouterr().err


@pytest.mark.system
def test_loop_runs_until_interrupted(tmp_path, node_processes):
    log = _small_log(tmp_path / 'loop.mcap', n=40)
    node_processes.start(
        'replay', [str(BIN / 'replay'), str(log), '--loop', '--wait', '0', '--rate', '4']
    )
    deadline = time.monotonic() + 20.0
    while node_processes.output('replay').count('replayed 40 messages') < 2:
        assert time.monotonic() < deadline, node_processes.output('replay')
        node_processes.assert_alive()
        time.sleep(0.05)
    assert node_processes.stop('replay', signal.SIGINT) == 0, node_processes.output('replay')
