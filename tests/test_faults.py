"""Faults of the graph itself (issue 11, rows 8-13), done to the real executables over DDS.

- Clean shutdown (row 11): SIGINT or SIGTERM to bringup, or SIGINT to its process group (Ctrl-C),
  in the composed, processes and split layouts: every node exits 0, nothing prints a traceback,
  a leak report or an invalid-context error, and the log is finalised.
- Node failure policy (row 10): without ``--respawn`` a dead node stops the graph cleanly (exit
  1, the node and its signal named, the others exit 0, the log finalised); with it the node is
  started again and rejoins the running loop, the platform held meanwhile (the plant brakes within
  ``plant.command_timeout`` of the controller's last command; the controller holds while the
  observer is gone), and the platform tracks a command afterwards.
- One clock (row 13): a plant at another ``timing.rate`` than the loop refuses to start (exit 2,
  the nodes and the fix named).
- Bounded work per command (row 8) and waypoints checked by name (row 12): 100,000 and 10,000
  point trajectories, bad velocities and a 1e300 position, composed in lockstep: each answered,
  no tick missed, no brake, no hold.
"""

from __future__ import annotations

import os
import re
import signal
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from graph_user import GraphUser
from mcap.reader import make_reader
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.qos import COMMAND_QOS
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
HOME = G.home_position
NOISE = re.compile(
    r'Traceback|KeyboardInterrupt|nanobind: leaked|context is invalid|Exception in|'
    r'ExternalShutdownException|Segmentation|core dumped'
)


class Client(GraphUser):
    """A user of the graph: commands over topics and services, and what the graph reports."""

    def __init__(self, context):
        super().__init__(context, 'fault_client')
        self.statuses: list[DiagnosticStatus] = []
        self.plant: list[tuple[int, dict]] = []
        self.watch_truth()
        n = self.node
        self.status_sub = n.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QOS
        )
        n.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, COMMAND_QOS)
        self.pose_pub = n.create_publisher(PoseStamped, 'platform/target_pose', COMMAND_QOS)
        self.traj_pub = n.create_publisher(
            MultiDOFJointTrajectory, 'platform/trajectory', COMMAND_QOS
        )

    def at(self, position, tolerance=0.3e-3, timeout=30):
        """True once the true platform position is within ``tolerance`` m of ``position``."""
        return self.spin(
            lambda: (
                self.truth is not None
                and np.linalg.norm(self.truth - np.asarray(position)) < tolerance
            ),
            timeout,
        )

    def _diagnostics(self, msg):
        for s in msg.status:
            if s.name == 'plant':
                self.plant.append((cv.stamp_to_ns(msg.header.stamp), cv.status_values(s)))

    def kinds(self):
        return [cv.status_values(s)['kind'] for s in self.statuses]

    def said(self):
        """What the trajectory node said, for a failure's message."""
        return [(cv.status_values(s)['kind'], s.message) for s in self.statuses]

    def wait_running(self, sim_ns=300_000_000, timeout=180):
        return self.spin(
            lambda: (
                self.sim >= sim_ns
                and self.pose_pub.get_subscription_count() > 0
                and self.status_sub.get_publisher_count() > 0
            ),
            timeout,
        )

    def trajectory_endpoints(self) -> set[bytes]:
        """GIDs of the trajectory node's command subscription and status publisher as matched
        here. A SIGKILLed node's endpoints stay matched until its DDS lease runs out, so a count
        says nothing about its successor: a new GID does."""
        topic = self.node.resolve_topic_name
        subs = self.node.get_subscriptions_info_by_topic(topic('platform/target_pose'))
        pubs = self.node.get_publishers_info_by_topic(topic('trajectory/status'))
        return {bytes(e.endpoint_gid) for e in subs if e.node_name == 'trajectory'} | {
            bytes(e.endpoint_gid) for e in pubs if e.node_name == 'trajectory'
        }

    def move(self, position, timeout=60):
        """Send a target pose; True once it is done. A watchdog hold of the loop's own (six
        processes at 200 Hz on a loaded 2-core VM miss ticks) is resumed as a user would: the
        interrupted command goes on after ``controller/reset``, a rejected one is sent again.
        What a kill does is checked by the caller, not here."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            seen = len(self.statuses)
            self.pose_pub.publish(cv.pose_stamped(np.asarray(position), np.eye(3), 0))
            while time.monotonic() < deadline:
                n = len(self.statuses)
                self.spin(lambda n=n: len(self.statuses) > n, 1.0)
                kinds = self.kinds()[seen:]
                if 'done' in kinds:
                    return True
                if 'rejected' in kinds or 'held' in kinds:
                    self.tracking(max(1.0, deadline - time.monotonic()))
                    if 'rejected' in kinds:
                        break  # send it again
                    seen = len(self.statuses)  # the interrupted command goes on
        return False


def _children(pid: int) -> dict[str, int]:
    """{executable name: pid} of the processes ``pid`` started (Linux /proc)."""
    out = {}
    try:
        kids = Path(f'/proc/{pid}/task/{pid}/children').read_text().split()
    except OSError:
        return out
    for kid in kids:
        try:
            argv = Path(f'/proc/{kid}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        words = [a.decode(errors='replace') for a in argv if a]
        if words and 'python' in Path(words[0]).name:  # re-executed by the rclpy wheels
            words = words[1:]
        if '--nodes' in words:  # a composed group (split layout): bringup --nodes a,b,...
            group = words[words.index('--nodes') + 1]
            out['stack' if 'controller' in group else 'plant'] = int(kid)
        elif words:
            out[Path(words[0]).name] = int(kid)
    return out


def _read_finalised(log: Path) -> int:
    """The log's message count through mcap's indexed reader (fails on an unfinalised log)."""
    with open(log, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, f'{log}: no summary'
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with LogReader(log) as r:
            assert not r.truncated
    return n


def _messages(log, topic):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        with LogReader(log) as r:
            return [deserialize(m) for m in r.messages(topics=[topic])]


def _assert_inside_strokes(log):
    for t in _messages(log, '/hexapod/platform/pose_truth'):
        p, R = cv.pose_from_msg(t.pose)
        rho = leg_lengths(G, p, R)
        assert np.all(rho >= G.leg_length_min) and np.all(rho <= G.leg_length_max), rho


# --- clean shutdown (row 11) -------------------------------------------------------------------

SHUTDOWNS = [
    # composed: every node of the one process gets the signal itself
    ('composed', signal.SIGINT, 'group'),
    ('composed', signal.SIGTERM, 'bringup'),
    ('composed', signal.SIGINT, 'bringup'),
    # processes and split: the launcher forwards it (bringup), or every child gets it twice,
    # from the terminal and from the launcher (group)
    ('processes', signal.SIGINT, 'group'),
    ('processes', signal.SIGTERM, 'bringup'),
    ('split', signal.SIGINT, 'group'),
    ('split', signal.SIGTERM, 'bringup'),
]
"""Each signal (SIGINT, SIGTERM, Ctrl-C to the group) in each layout where its path differs: the
nodes handle both signals alike, the launcher forwards both alike."""


@pytest.mark.parametrize(
    ('layout', 'sig', 'target'),
    SHUTDOWNS,
    ids=[f'{layout}-{sig.name}-{target}' for layout, sig, target in SHUTDOWNS],
)
def test_a_signal_stops_every_node_cleanly_and_finalises_the_log(
    graph, rclpy_context, layout, sig, target
):
    log = graph.start(layout=layout, duration=120.0, program='demo_program.yaml')
    client = Client(rclpy_context)
    try:
        assert client.spin(lambda: client.sim >= 200_000_000, 180), 'the loop did not start'
    finally:
        client.close()
    proc = graph.current
    if target == 'group':
        os.killpg(proc.pid, sig)  # Ctrl-C: the launcher and every node get it
    else:
        proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    out = graph.processes.output(graph.current_name)
    assert rc == 0, out[-4000:]
    assert not NOISE.search(out), NOISE.search(out).group(0) + '\n' + out[-4000:]
    if layout != 'composed':  # bringup reports every child's exit code
        codes = re.search(r'\[bringup\] exit codes: (.*)', out)
        assert codes, out[-3000:]
        assert all(c.split()[1] == '0' for c in codes.group(1).split(', ')), codes.group(1)
    assert 'log finalised' in out
    assert _read_finalised(log) > 1000


# --- node failure policy (row 10) --------------------------------------------------------------


def test_a_dead_node_stops_the_graph_cleanly_without_respawn(graph, rclpy_context):
    """Split layout, the controller stack SIGKILLed: bringup names it and how it died, stops the
    plant cleanly (exit 0, log finalised) and exits 1."""
    log = graph.start(layout='split', duration=120.0, mode='realtime', sets=('*:timing.rate=250',))
    client = Client(rclpy_context)
    try:
        assert client.wait_running(), 'the loop did not start'
    finally:
        client.close()
    proc = graph.current
    pids = _children(proc.pid)
    os.kill(pids['stack'], signal.SIGKILL)
    rc = proc.wait(timeout=60)
    out = graph.processes.output(graph.current_name)
    assert rc == 1, out[-3000:]
    assert 'node stack killed by SIGKILL; stopping the graph (--respawn restarts it)' in out
    assert re.search(r'exit codes: stack -9, plant 0', out), out[-2000:]
    assert not NOISE.search(out), out[-4000:]
    assert _read_finalised(log) > 200
    _assert_inside_strokes(log)


def test_respawned_nodes_rejoin_the_running_loop_and_the_platform_holds_meanwhile(
    graph, rclpy_context
):
    """Processes layout, realtime 250 Hz, ``--respawn``. At rest at a target 5 mm up and 4 mm to
    the side: the controller SIGKILLed -> the plant brakes within plant.command_timeout of its
    last command, the new controller releases it; the observer SIGKILLed -> the controller
    holds, the new observer's estimates and a reset resume it; the trajectory SIGKILLed -> the
    new one starts its reference at the measured pose (not at home); then a new target is
    tracked. One continuous, finalised log; the legs never leave their strokes."""
    T1 = HOME + np.array([0.004, 0.0, 0.005])
    T2 = HOME + np.array([-0.003, 0.002, 0.002])
    # The watchdog's timeouts at 10x the defaults: six processes on this 2-core VM at 200 Hz miss
    # ~30 % of their ticks under load, and a hold of its own would blur what a kill does.
    log = graph.start(
        duration=200.0,
        mode='realtime',
        sets=(
            '*:timing.rate=200',
            'controller:controller.estimate_timeout=0.1',
            'controller:controller.reference_timeout=0.3',
        ),
        extra=('--respawn',),
    )
    client = Client(rclpy_context)
    bringup = graph.current

    def respawned(name, old):
        return client.spin(lambda: _children(bringup.pid).get(name) not in (None, old), 30)

    try:
        assert client.wait_running(), 'the loop did not start'
        assert client.tracking(), client.recovery_story()
        assert client.move(T1) and client.at(T1), client.said()
        # 1. the controller: the plant brakes, the new controller takes over
        pids = _children(bringup.pid)
        last_ok = client.sim
        os.kill(pids['controller'], signal.SIGKILL)
        assert client.spin(
            lambda: any(v.get('brake') == 'True' and t > last_ok for t, v in client.plant), 30
        ), 'the plant did not brake'
        assert respawned('controller', pids['controller'])
        n = len(client.controller)
        assert client.spin(lambda: len(client.controller) > n, 60), 'no new controller'
        assert client.spin(lambda: client.plant[-1][1].get('brake') == 'False', 60)
        assert client.tracking(), client.recovery_story()
        assert client.at(T1), client.said()
        # 2. the observer: the controller holds, then resumes after a reset
        pids = _children(bringup.pid)
        os.kill(pids['dk_observer'], signal.SIGKILL)
        assert client.spin(
            lambda: cv.status_values(client.controller[-1]).get('mode') == 'hold', 30
        ), 'the controller did not hold'
        assert respawned('dk_observer', pids['dk_observer'])
        assert client.tracking(), client.recovery_story()
        assert client.at(T1), client.said()
        # 3. the trajectory: the new one starts at the measured pose, not at home
        pids = _children(bringup.pid)
        old = client.trajectory_endpoints()
        os.kill(pids['trajectory'], signal.SIGKILL)
        assert respawned('trajectory', pids['trajectory'])
        assert client.spin(
            lambda: 'joined a running loop' in graph.processes.output(graph.current_name), 60
        )
        # A command sent before the new node's subscription is matched here is lost (volatile,
        # as for any ROS client): wait for both of its endpoints, not for a count that still
        # holds the dead node's.
        assert client.spin(lambda: len(client.trajectory_endpoints() - old) == 2, 60), (
            'the new trajectory node is not matched'
        )
        assert client.tracking(), client.recovery_story()
        assert client.at(T1), client.said()
        assert client.move(T2) and client.at(T2, 0.2e-3), client.said()
        graph.processes.assert_alive()
    finally:
        client.close()
    bringup.send_signal(signal.SIGINT)
    rc = bringup.wait(timeout=60)
    out = graph.processes.output(graph.current_name)
    assert rc == 0, out[-4000:]
    for node in ('controller', 'dk_observer', 'trajectory'):
        assert f'node {node} killed by SIGKILL; respawning it' in out, out[-3000:]
        assert re.search(rf'{node} 0 \(respawned 1x\)', out), out[-2000:]
    joined = re.search(r'joined a running loop at [\d.]+ s: .* measured pose \[(.*)\] m', out)
    assert joined and np.allclose(
        [float(x) for x in joined.group(1).split(',')], T1, atol=0.3e-3
    ), out[-3000:]
    assert _read_finalised(log) > 10_000
    _assert_inside_strokes(log)
    # the brake came within command_timeout (0.05 s) + two ticks of the last command
    commands = sorted(
        cv.stamp_to_ns(c.header.stamp) for c in _messages(log, '/hexapod/legs/effort_command')
    )
    gaps = np.diff(commands)
    k = int(np.argmax(gaps))
    assert gaps[k] > 0.2e9, 'no gap in the commands while the controller was dead'
    brakes = [
        cv.stamp_to_ns(d.header.stamp)
        for d in _messages(log, '/diagnostics')
        for s in d.status
        if s.name == 'plant' and cv.status_values(s).get('brake') == 'True'
    ]
    first = min(b for b in brakes if b > commands[k])
    # at the plant's first tick past the timeout (two ticks of slack): a host that stalls the
    # plant itself moves that tick, so no tick of the plant may come between it and the brake
    due = commands[k] + 0.05e9 + 2 * 5_000_000
    measured = [
        cv.stamp_to_ns(m.header.stamp) for m in _messages(log, '/hexapod/legs/joint_states')
    ]
    late = [t for t in measured if due < t < first]
    assert first <= due or not late, ((first - commands[k]) * 1e-9, len(late))
    truth = _messages(log, '/hexapod/platform/pose_truth')
    p_end = cv.pose_from_msg(truth[-1].pose)[0]
    np.testing.assert_allclose(p_end, T2, atol=0.3e-3)  # reached within 0.2 mm, then stopped


# --- one clock for the graph (row 13) ----------------------------------------------------------


def test_a_plant_at_another_rate_than_the_loop_refuses_to_start(graph):
    """``--set plant:timing.rate=500`` with the other nodes at 1000 Hz (split layout: the plant
    reads the stack's parameters over DDS): the plant names the nodes and the fix and exits 2,
    bringup stops the graph and exits 2; nothing ran."""
    log = graph.start(layout='split', duration=5.0, sets=('plant:timing.rate=500',))
    rc = graph.wait(timeout=120)
    out = graph.processes.output(graph.current_name)
    assert rc == 2, out[-3000:]
    assert re.search(
        r'configuration error: timing\.rate: plant ticks at 500 Hz but controller, dk_observer, '
        r"guard, trajectory at 1000 Hz: .* \(bringup --set '\*:timing\.rate=500'\)",
        out,
    ), out[-3000:]
    assert 'plant exited with code 2 (a configuration error' in out
    assert 'loop closed' not in out
    assert not NOISE.search(out), out[-3000:]
    if log.exists():  # a log with no run in it, still finalised
        _read_finalised(log)


# --- bounded work per command (row 8) and bad waypoints named (row 12) -------------------------


def _points(n: int, dt: float, amplitude: float = 0.002):
    """n waypoints dt apart: x = amplitude sin^2(pi t / T) about home, at rest at both ends."""
    T = n * dt
    t = np.arange(1, n + 1) * dt
    p = np.tile(HOME, (n, 1))
    p[:, 0] += amplitude * np.sin(np.pi * t / T) ** 2
    p[-1] = HOME
    return t, p


def _trajectory(times, positions, velocities=None) -> MultiDOFJointTrajectory:
    from geometry_msgs.msg import Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = cv.BASE_FRAME
    msg.joint_names = [cv.PLATFORM_JOINT]
    eye = np.eye(3)
    for i, (t, p) in enumerate(zip(times, positions, strict=True)):
        pt = MultiDOFJointTrajectoryPoint()
        pt.transforms = [cv.transform_to_msg(p, eye)]
        pt.velocities = [Twist() for _ in range((velocities or {}).get(i, 0))]
        pt.time_from_start = cv.ns_to_duration(round(t * 1e9))
        msg.points.append(pt)
    return msg


def _tiled_cdr(n: int) -> bytes:
    """The CDR bytes of an n-point trajectory (1 ms apart, all at home), built by tiling a
    serialised point: a 100,000-point message in milliseconds instead of seconds. (The first
    point's doubles may sit 4 bytes earlier than the others': alignment counts from the start.)"""
    from rclpy.serialization import serialize_message

    zero = serialize_message(_trajectory([], []))
    one = serialize_message(_trajectory([1e-3], [HOME]))
    two = serialize_message(_trajectory([1e-3, 2e-3], [HOME, HOME]))
    stride = len(two) - len(one)  # the second point, and every one after it
    assert stride % 8 == 0
    body = np.tile(np.frombuffer(two[len(one) :], np.uint8), n - 1).reshape(n - 1, stride)
    ms = np.arange(2, n + 1, dtype=np.int64)
    stamp = np.zeros((n - 1, 2), np.uint32)
    stamp[:, 0], stamp[:, 1] = ms // 1000, (ms % 1000) * 1_000_000
    body[:, stride - 8 :] = stamp.view(np.uint8).reshape(n - 1, 8)
    count = np.uint32(n).tobytes()
    return zero[:-4] + count + one[len(zero) :] + body.tobytes()


def test_a_command_of_any_size_is_answered_without_stalling_the_loop(graph, rclpy_context):
    """Composed layout (every node on one thread), lockstep: a tick whose answer takes longer
    than timing.lockstep_timeout (0.5 s) is a deadline miss, so a stall shows whatever the load
    of the machine (realtime at 500 Hz, the issue's setting, also holds and brakes when the VM
    is just busy). A 100,000-point trajectory is refused by its size at once; a 10,000-point one
    (10 s of motion, 1 ms apart) is planned and validated by the trajectory node's planner
    process and accepted (it stalled the loop 0.67 s before, rejected; accepted, planning it
    takes ~10 s), then halted; waypoints with two twists, with velocities on one point only, a
    1e300 position as a pose and as a waypoint are refused naming the field, never with a
    planner error (row 12). Throughout: no deadline miss, no brake, no hold; then a pose is
    tracked."""
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import Trigger as Halt

    trace = graph.tmp_path / 'trace.npz'
    summary = graph.tmp_path / 'summary.json'
    graph.start(
        layout='composed',
        duration=600.0,
        sets=(f'plant:plant.trace_path={trace}', f'plant:plant.summary_path={summary}'),
    )
    huge = _tiled_cdr(100_000)
    big = _trajectory(*_points(10_000, 1e-3))
    check = deserialize_message(_tiled_cdr(3), MultiDOFJointTrajectory)
    assert [cv.duration_to_ns(q.time_from_start) for q in check.points] == [1e6, 2e6, 3e6]
    client = Client(rclpy_context)
    raw = client.node.create_publisher(MultiDOFJointTrajectory, 'platform/trajectory', COMMAND_QOS)
    halt = client.node.create_client(Halt, 'trajectory/halt')

    def answered(n):
        return client.spin(lambda: len(client.statuses) >= n, 120)

    try:
        assert client.wait_running(), 'the loop did not start'
        t_begin = client.sim
        raw.publish(huge)
        assert answered(1), client.kinds()
        assert client.statuses[-1].message == (
            'rejected: waypoints: 100000 waypoints > max_waypoints 20000'
        )
        t, p = _points(5, 0.2)
        bad = [
            (_trajectory(t, p, velocities={2: 2}), 'point 2: velocities: 2 twists'),
            (_trajectory(t, p, velocities={4: 1}), 'velocities given on 1 of 5 points (4)'),
            (_trajectory([1.0], [np.array([1e300, 0.0, 0.5])]), 'waypoint 0: position: '),
        ]
        for i, (msg, _) in enumerate(bad):  # one at a time: a newer command supersedes
            client.traj_pub.publish(msg)
            assert answered(2 + i), client.kinds()
        client.pose_pub.publish(cv.pose_stamped(np.array([0.0, 0.0, 1e300]), np.eye(3), 0))
        assert answered(5), client.kinds()
        got = [s.message for s in client.statuses[1:5]]
        for (_, why), message in zip(bad, got, strict=False):
            assert why in message, (why, got)
        assert 'position: [0.0, 0.0, 1e+300] m is 1e+300 m from the base origin' in got[3], got
        assert not any('planner' in m or 'ruckig' in m for m in got), got
        client.traj_pub.publish(big)
        assert answered(6), client.kinds()
        assert client.kinds()[-1] == 'accepted', client.statuses[-1].message
        assert halt.wait_for_service(timeout_sec=10)
        future = halt.call_async(Halt.Request())
        assert client.spin(future.done, 30) and future.result().success, future.result()
        assert client.spin(lambda: client.kinds().count('done') >= 1, 30), client.kinds()
        t_end = client.sim
        target = HOME + np.array([0.0, 0.003, 0.002])
        assert client.move(target) and client.at(target, 50e-6), client.kinds()
        holds = [s for s in client.controller if cv.status_values(s).get('mode') == 'hold']
        assert not holds, holds[0].message
        assert all(v.get('brake') == 'False' for _, v in client.plant), client.plant[-1]
        graph.processes.assert_alive()
    finally:
        client.close()
    proc = graph.current
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 0, graph.processes.output(graph.current_name)[-3000:]
    import json

    loop = json.loads(summary.read_text())
    assert loop['misses'] == 0 and loop['brake_engagements'] == 0, loop
    ticks = np.load(trace)
    published = ticks['published'].astype(np.int64)
    window = published[t_begin // 1_000_000 : t_end // 1_000_000]
    gaps = np.diff(window[window > 0])
    assert gaps.size > 1000
    p50, p99, top = np.median(gaps) * 1e-6, np.percentile(gaps, 99) * 1e-6, gaps.max() * 1e-6
    print(f'tick gaps while the commands came: p50 {p50:.2f} ms, p99 {p99:.2f}, max {top:.1f}')
