"""A real run replayed into a fresh graph domain (issue 3): the whole graph records a lockstep run
in one ROS domain; ``replay`` publishes that log into a second, empty domain while the standalone
recorder records it; the decoded messages of every replayed topic match the original's."""

from __future__ import annotations

import sys

import pytest

from hexapod_sim.mcap_log import LogReader
from hexapod_sim.nodes.recording import deserialize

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
    recorder = node_processes.start(
        'recorder',
        [sys.executable, '-m', 'hexapod_sim.nodes.recording', str(out)],
        env=second_ros_env,
    )
    replay = node_processes.start(
        'replay',
        ['replay', str(metrics['log']), '--wait', '20', '--rate', '0.5', '--progress', 'off'],
        env=second_ros_env,
    )
    assert replay.wait(timeout=120) == 0, node_processes.output('replay')
    assert recorder.poll() is None, node_processes.output('recorder')
    node_processes.stop('recorder', timeout=30)  # SIGINT: finalise the file
    assert recorder.returncode == 0, node_processes.output('recorder')

    replayed = _decoded(out)
    # the recorder's own /rosout and the replayed /parameter_events are not part of the run
    for topic, messages in original.items():
        assert topic in replayed, (topic, sorted(replayed))
        assert replayed[topic] == messages, (topic, len(messages), len(replayed[topic]))
