"""The live view (``bringup --with foxglove``) seen by a real WebSocket client speaking the
Foxglove protocol (``foxglove_client``): what it serves is what the plant records, and no
client input stops it or the graph.

The node serves on a free port (``foxglove.port=0``) and logs its URL, which the tests read.
The graph runs a long lockstep program that the test stops (SIGINT) once its client has seen
enough, so that no result depends on how fast a loaded host starts the live view's process.
"""

from __future__ import annotations

import re
import socket
import time

import pytest
from foxglove_client import FoxgloveClient, decoder
from websockets.exceptions import InvalidStatus

from hexapod_sim.mcap_log import LogReader, decoded_messages
from hexapod_sim.report import compute_metrics

JS = '/hexapod/legs/joint_states'
POSE = '/hexapod/platform/pose_estimate'
LIVE = ('foxglove:foxglove.port=0', 'foxglove:foxglove.discovery_period=0.2')
_URL = re.compile(r'live view on (ws://[\d.]+:\d+)')


def _url(graph, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = _URL.search(graph.processes.output(graph.current_name))
        if m:
            return m.group(1)
        assert graph.current.poll() is None, graph.processes.output(graph.current_name)[-3000:]
        time.sleep(0.1)
    raise AssertionError(f'no live view URL in the output within {timeout} s')


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _count(client: FoxgloveClient, subscription: int) -> int:
    return sum(1 for m in client.messages if m.subscription == subscription)


def _stop(graph) -> str:
    """The graph was still running, live view included; stop it as a user would (SIGINT)."""
    assert graph.current.poll() is None, graph.processes.output(graph.current_name)[-4000:]
    rc = graph.processes.stop(graph.current_name)
    out = graph.processes.output(graph.current_name)
    assert rc == 0, out[-4000:]
    assert 'extra foxglove exited' not in out, out[-4000:]
    return out


def test_a_live_client_receives_what_the_log_records(graph):
    log = graph.start(
        layout='composed',
        duration=60.0,
        program='demo_program.yaml',
        extras=('foxglove',),
        sets=LIVE,
    )
    with FoxgloveClient(_url(graph)) as client:
        channels = client.wait_for_channels((JS, POSE), 60.0)
        assert 'time' in client.server_info['capabilities']
        client.subscribe({1: channels[JS]['id'], 2: channels[POSE]['id']})
        enough = client.pump_until(lambda: min(_count(client, 1), _count(client, 2)) >= 300, 90.0)
        assert enough, (_count(client, 1), _count(client, 2), client.statuses)
        client.pump_until(lambda: client.times, 10.0)
        _stop(graph)
    received = {JS: {}, POSE: {}}
    for sub, topic in ((1, JS), (2, POSE)):
        decode = decoder(channels[topic])
        for m in client.messages:
            if m.subscription == sub:
                msg = decode(m.data)
                assert m.log_time_ns == _stamp(msg), 'log time = header stamp (sim time)'
                received[topic][_stamp(msg)] = (m.data, msg)
    with LogReader(log) as reader:
        logged = {
            topic: {_stamp(msg): (m.data, msg) for m, msg in decoded_messages(reader, topic)}
            for topic in (JS, POSE)
        }
    for topic in (JS, POSE):
        got, want = received[topic], logged[topic]
        assert len(got) >= 100, f'{topic}: {len(got)} messages received, {len(want)} logged'
        assert set(got) <= set(want), f'{topic}: stamps the log does not have'
        for stamp, (data, msg) in got.items():
            assert data == want[stamp][0], f'{topic} @ {stamp}: other bytes than the log'
            ref = want[stamp][1]
            if topic == JS:
                assert list(msg.name) == [f'leg_{i}' for i in range(1, 7)]
                assert list(msg.position) == list(ref.position)
                assert list(msg.effort) == list(ref.effort)
            else:
                assert msg.header.frame_id == ref.header.frame_id == 'hexapod_base'
                assert msg.pose.position.z == ref.pose.position.z
    assert client.times, 'no server time'
    assert 0 < max(client.times) <= max(received[JS]) + 1_000_000_000, 'server time = sim time'


def test_garbage_from_clients_gets_a_status_and_the_graph_runs_on(graph):
    log = graph.start(layout='processes', duration=60.0, extras=('foxglove',), sets=LIVE)
    url = _url(graph)
    with pytest.raises(InvalidStatus):  # the protocol of older servers: HTTP 400
        FoxgloveClient(url, subprotocol='foxglove.websocket.v1')
    rude = FoxgloveClient(url)
    rude.pump_until(lambda: rude.channels, 30.0)
    rude.subscribe({1: next(iter(rude.channels))})
    rude.ws.socket.shutdown(socket.SHUT_RDWR)  # gone without a closing handshake
    rude.ws.socket.close()
    with FoxgloveClient(url) as client:
        channels = client.wait_for_channels((JS,), 60.0)
        for frame in (
            b'\x00garbage',
            b'\x01\x02',
            b'',
            'not json',
            '{"op": "no_such_op"}',
            '{"op": "subscribe", "subscriptions": "everything"}',
            {'op': 'subscribe', 'subscriptions': [{'id': 7, 'channelId': 987654}]},
            {'op': 'unsubscribe', 'subscriptionIds': [12345]},
        ):
            client.send(frame)

        def answers() -> str:
            return ' | '.join(s['message'] for s in client.statuses)

        client.pump_until(lambda: re.search('unknown channel', answers(), re.I), 10.0)
        text = answers()
        assert re.search('binary opcode', text, re.I), text
        assert re.search('invalid message', text, re.I), text
        assert re.search('unknown channel', text, re.I), text
        client.subscribe({3: channels[JS]['id']})  # a valid subscription still works
        assert client.pump_until(lambda: len(client.messages) >= 200, 60.0), client.statuses
        assert {m.subscription for m in client.messages} == {3}
        decode = decoder(channels[JS])
        first, last = (decode(client.messages[i].data) for i in (0, -1))
        assert list(last.name) == [f'leg_{i}' for i in range(1, 7)]
        assert _stamp(last) > _stamp(first), 'the loop went on ticking'
        _stop(graph)
    metrics = compute_metrics(log)  # the log of the run, finalised on SIGINT
    assert metrics['ticks'] * 1_000_000 >= _stamp(last), metrics
