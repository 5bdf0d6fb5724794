"""A real run replayed into a fresh graph domain (issue 3): the whole graph records a lockstep run
in one ROS domain; ``replay`` publishes that log into a second, empty domain while a recorder in
this test's process records it; the decoded messages of every replayed topic match the
original's."""

from __future__ import annotations

import os

import pytest

from hexapod_sim.mcap_log import LogReader, LogWriter
from hexapod_sim.ros.recorder import TopicRecorder, deserialize

pytestmark = pytest.mark.system


def _decoded(path):
    out: dict[str, list] = {}
    with LogReader(path) as r:
        for m in r.messages():
            out.setdefault(m.topic, []).append(deserialize(m))
    return out


def test_a_recorded_run_replayed_into_a_fresh_domain_records_the_same_messages(
    graph, node_processes, second_ros_env, tmp_path
):
    metrics = graph.run(duration=0.6, layout='composed', name='original')
    original = _decoded(metrics['log'])
    loop_topics = {
        '/clock',
        '/hexapod/legs/joint_states',
        '/hexapod/legs/effort_command',
        '/hexapod/platform/pose_estimate',
        '/hexapod/platform/reference_safe',
    }
    assert loop_topics <= set(original), sorted(original)
    assert len(original['/hexapod/legs/joint_states']) >= 550

    out = tmp_path / 'replayed.mcap'
    _record_while(out, second_ros_env, lambda: node_processes.start(
        'replay',
        ['replay', str(metrics['log']), '--wait', '20', '--rate', '0.5', '--progress', 'off'],
        env=second_ros_env,
    ), node_processes)  # fmt: skip

    replayed = _decoded(out)
    # the recorder's own /rosout and the replayed /parameter_events are not part of the run
    for topic, messages in original.items():
        assert topic in replayed, (topic, sorted(replayed))
        assert replayed[topic] == messages, (topic, len(messages), len(replayed[topic]))


def _record_while(out, env, start, node_processes, timeout: float = 120.0) -> None:
    """Record the second domain in this process while the process ``start()`` returns runs."""
    import time

    import rclpy
    from rclpy.experimental import EventsExecutor

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('recorder', context=context)
        recorder = TopicRecorder(node, LogWriter(out))
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        proc = start()
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert proc.poll() == 0, node_processes.output('replay')
        end = time.monotonic() + 1.0  # what is still on its way
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        recorder.close()
        executor.shutdown()
        node.destroy_node()
    finally:
        context.try_shutdown()
