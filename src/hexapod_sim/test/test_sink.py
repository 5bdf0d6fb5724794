"""The log writer process behind ``LogSink``: what it writes (the same log a ``LogWriter``
writes, header stamps as publish times), what it does when its owner is killed (finalises the
log with everything the owner had sent), and how its failures reach the owner."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.ros import cdr
from hexapod_sim.mcap_log import LogError, LogReader, qos_profile
from hexapod_sim.mcap_log.sink import LogSink

JS = '/hexapod/legs/joint_states'
MARKERS = '/hexapod/visualization/markers'


def _joint_state(k: int) -> bytes:
    z = np.full(6, float(k))
    return cdr.JointStateEncoder(LEG_NAMES).encode(k * 1_000_000 + 7, z, z, z)


def test_the_sink_writes_every_message_with_header_stamps_as_publish_times(tmp_path):
    path = tmp_path / 'sink.mcap'
    sink = LogSink(path, flush_bytes=4096)
    js = sink.add_channel(JS, 'sensor_msgs/msg/JointState', [qos_profile(depth=50)])
    clock = sink.add_channel('/clock', 'rosgraph_msgs/msg/Clock')
    assert sink.add_channel(JS, 'sensor_msgs/JointState') == js  # the same channel again
    with pytest.raises(LogError, match='already recorded as'):
        sink.add_channel(JS, 'geometry_msgs/msg/PoseStamped')
    for k in range(2000):
        sink.write(js, 1_000 + k, _joint_state(k))  # publish time: the header stamp
        sink.write(clock, 1_000 + k, cdr.ClockEncoder().encode(k), 5)  # given: kept
        sink.flush_if_due()
    assert sink.finish() == path and sink.finish() == path  # idempotent
    with LogReader(path) as r:
        assert not r.truncated and r.message_count == 4000
        stamps = [(m.log_time_ns, m.publish_time_ns) for m in r.messages(JS)]
        assert stamps == [(1_000 + k, k * 1_000_000 + 7) for k in range(2000)]
        assert {m.publish_time_ns for m in r.messages('/clock')} == {5}
        assert r.rosbag2_metadata['message_count'] == 4000
    with AnyReader([path]) as ar:
        assert ar.message_count == 4000


def test_a_log_that_exists_or_cannot_be_created_is_refused_at_once(tmp_path):
    (tmp_path / 'there.mcap').write_bytes(b'x')
    with pytest.raises(LogError, match='exists'):
        LogSink(tmp_path / 'there.mcap')
    (tmp_path / 'file').write_text('not a directory')
    with pytest.raises(LogError, match='did not start'):
        LogSink(tmp_path / 'file' / 'log.mcap')


def test_a_dead_writer_is_reported_to_the_owner(tmp_path):
    sink = LogSink(tmp_path / 'dead.mcap', flush_bytes=1)
    cid = sink.add_channel(JS, 'sensor_msgs/msg/JointState')
    os.kill(sink._proc.pid, signal.SIGKILL)
    sink._proc.wait()
    with pytest.raises(LogError, match='log writer failed'):
        for k in range(1000):  # the pipe fills or breaks: either way the owner hears of it
            sink.write(cid, k, _joint_state(k))
            sink.flush_if_due()
            sink.flush()


OWNER = textwrap.dedent(
    """
    import sys, time, numpy as np
    from hexapod_kinematics.geometry import LEG_NAMES
    from hexapod_kinematics.ros import cdr
    from hexapod_sim.mcap_log.sink import LogSink
    sink = LogSink(sys.argv[1])
    cid = sink.add_channel('/hexapod/legs/joint_states', 'sensor_msgs/msg/JointState')
    enc = cdr.JointStateEncoder(LEG_NAMES)
    for k in range(1000):
        z = np.full(6, float(k))
        sink.write(cid, k, enc.encode(k, z, z, z))
    sink.flush()
    print('sent', flush=True)
    time.sleep(60)
    """
)


def test_when_the_owner_is_killed_the_writer_finalises_everything_it_was_sent(tmp_path):
    path = tmp_path / 'orphan.mcap'
    owner = subprocess.Popen(
        [sys.executable, '-c', OWNER, str(path)], stdout=subprocess.PIPE, env=dict(os.environ)
    )
    try:
        assert owner.stdout.readline().strip() == b'sent'
        owner.kill()  # SIGKILL of the owner alone: its writer gets the end of the pipe
        owner.wait()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                with LogReader(path) as r:
                    if not r.truncated:
                        break
            except (LogError, Warning):
                pass
            time.sleep(0.1)
        with LogReader(path) as r:
            assert not r.truncated
            values = [m.data for m in r.messages(JS)]
        assert len(values) == 1000
    finally:
        if owner.poll() is None:
            owner.kill()
