"""Issue 11, rows 1-7: what a hostile but realistic user does to a running graph, sent exactly so
to the real executables (bringup, or the node executables), and what the graph must do: a
status naming the reason, the graph still running, the platform inside its strokes, the log
readable (by the project's reader and by mcap's own, CRCs checked).

1. a target_pose stamped with the client's wall clock;
2. legs/joint_states from a second publisher, stamped 100 s ahead (and the stamp policy of the
   observer when the far stamps come from its only publisher);
3. legs/joint_states from a second publisher, stamped with the next tick;
4. a second publisher on legs/effort_command (1e9 N, then 0 N), stamped with the current tick;
5. a second graph started on the same domain and namespace;
6. a watchdog hold (the observer paused): visible on every status, commands refused while it
   lasts, controller/reset resumes from where the platform is, without a step;
7. 500 target_pose commands in 1 s.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from graph_user import GraphUser
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hexapod_control.bringup import write_overrides
from hexapod_control.servo_loop import ESTIMATE_WITHHELD
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.qos import (
    COMMAND_QOS,
    COMMAND_QUEUE_QOS,
    LATCHED_QOS,
    LOOP_PUB_QOS,
    LOOP_SUB_QOS,
)
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
HOME = G.home_position
PARAMS = Path(__file__).resolve().parents[1] / 'config' / 'hexapod.yaml'
LONG = 600.0  # s of sim time: the graph runs until the test stops it


class Client(GraphUser):
    """A user and a rogue publisher in one node: commands, statuses, foreign loop messages."""

    def __init__(self, context, name='client'):
        super().__init__(context, name, sim_start=-1)
        n = self.node
        self.statuses, self.observer, self.diagnostics, self.guard = [], [], [], []
        self.on_joints = None
        self.status_sub = n.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QUEUE_QOS
        )
        n.create_subscription(DiagnosticStatus, 'observer/status', self.observer.append, 100)
        n.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append, 100)
        n.create_subscription(DiagnosticArray, 'guard/state', self.guard.append, LATCHED_QOS)
        n.create_subscription(JointState, 'legs/joint_states', self._joints, LOOP_SUB_QOS)
        self.pose_pub = n.create_publisher(PoseStamped, 'platform/target_pose', COMMAND_QUEUE_QOS)
        self.reset_client = n.create_client(Trigger, 'controller/reset')

    def _joints(self, msg):
        if self.on_joints is not None:
            self.on_joints(msg)

    def wait_up(self, sim_ns=200_000_000):
        assert self.spin(
            lambda: (
                self.sim >= sim_ns
                and self.pose_pub.get_subscription_count() > 0
                and self.status_sub.get_publisher_count() > 0
            ),
            timeout=180,
        ), 'the graph did not start'

    def kinds(self):
        return [cv.status_values(s).get('kind') for s in self.statuses]

    def messages(self, kind):
        return [s.message for s in self.statuses if cv.status_values(s).get('kind') == kind]

    def plant(self):
        """The newest plant status values on /diagnostics."""
        for d in reversed(self.diagnostics):
            for s in d.status:
                if s.name == 'plant':
                    return s, cv.status_values(s)
        return None, {}

    def pose(self, p, stamp_ns=0, R=None):
        self.pose_pub.publish(cv.pose_stamped(np.asarray(p, float), G.home_rotation if R is None
                                              else R, stamp_ns))  # fmt: skip

    def move_and_wait(self, target, timeout=120):
        """A safe move over the topic: it must be accepted and done."""
        n = self.kinds().count('done')
        self.pose(target)
        assert self.spin(lambda: self.kinds().count('done') > n, timeout), self.kinds()[-5:]

    def call_reset(self):
        assert self.reset_client.wait_for_service(timeout_sec=30)
        future = self.reset_client.call_async(Trigger.Request())
        assert self.spin(future.done, 30)
        return future.result()


def _stop(graph) -> None:
    """SIGINT to the running bringup; the log must then be finalised."""
    assert graph.current.poll() is None, 'the graph stopped by itself'
    graph.processes.stop(graph.current_name, signal.SIGINT, timeout=60)


def _check_log(log: Path, *, end_stop_free=True) -> dict[str, list]:
    """The log reads back (the project's reader, and mcap's with CRCs checked, the same
    messages), and the true platform stayed inside its strokes; returns decoded messages by
    topic."""
    from mcap.reader import make_reader

    by_topic: dict[str, list] = {}
    with LogReader(log) as reader:
        assert not reader.truncated, f'{log}: not finalised'
        count = 0
        for m in reader.messages():
            by_topic.setdefault(m.topic, []).append(deserialize(m))
            count += 1
    with open(log, 'rb') as f:
        assert sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages()) == count
    truth = by_topic['/hexapod/platform/pose_truth']
    assert len(truth) > 100
    lo, hi = np.asarray(G.leg_length_min), np.asarray(G.leg_length_max)
    for m in truth:
        rho = leg_lengths(G, *cv.pose_from_msg(m.pose))
        assert np.all(rho >= lo) and np.all(rho <= hi), f'outside the strokes: {rho}'
    if end_stop_free:
        faults = {
            cv.status_values(s).get('fault', '')
            for d in by_topic['/diagnostics']
            for s in d.status
            if s.name == 'plant'
        }
        assert faults <= {''}, faults
    return by_topic


def _final_position(by_topic) -> np.ndarray:
    return cv.pose_from_msg(by_topic['/hexapod/platform/pose_truth'][-1].pose)[0]


def _never_held(by_topic) -> None:
    held = [
        s.message
        for s in by_topic.get('/hexapod/controller/status', [])
        if cv.status_values(s).get('mode') == 'hold'
    ]
    assert not held, held[:3]


# --- row 1 -----------------------------------------------------------------------------------


def test_row1_a_command_on_another_clock_is_rejected_and_the_graph_runs_on(graph, rclpy_context):
    log = graph.start(duration=LONG, layout='composed')
    c = Client(rclpy_context)
    try:
        c.wait_up()
        target = HOME + np.array([0.004, -0.003, 0.006])
        c.pose(target, stamp_ns=time.time_ns())  # the client's wall clock
        wall = RosClock(clock_type=ClockType.ROS_TIME).now().nanoseconds
        c.pose(target, stamp_ns=wall)  # get_clock().now() without use_sim_time
        c.pose(target, stamp_ns=c.sim + 100_000_000_000)  # sim time, but 100 s ahead
        assert c.spin(lambda: c.kinds().count('rejected') >= 3, 60), c.kinds()
        rejected = c.messages('rejected')
        assert all('ahead of the graph clock' in m for m in rejected), rejected
        assert sum('wall-clock time' in m for m in rejected) == 2, rejected
        assert graph.current.poll() is None, 'a stamp took the graph down'
        c.move_and_wait(target)  # stamp 0: now
        c.pose(HOME, stamp_ns=c.sim)  # on the graph clock: accepted as well
        assert c.spin(lambda: c.kinds().count('done') >= 2, 120), c.kinds()
        _stop(graph)
    finally:
        c.close()
    by_topic = _check_log(log)
    np.testing.assert_allclose(_final_position(by_topic), HOME, atol=20e-6)


# --- rows 2 and 3: measurements from a second publisher ----------------------------------------


def _foreign_measurements(graph, rclpy_context, shift_ns: int, count: int):
    """Publish ``count`` copies of the plant's measurements at ~100 Hz from the client, stamped
    ``shift_ns`` after the tick they copy; then a move must still be tracked."""
    log = graph.start(duration=LONG, layout='composed')
    c = Client(rclpy_context)
    rogue = c.node.create_publisher(JointState, 'legs/joint_states', LOOP_PUB_QOS)
    sent = []

    def copy(msg):
        if len(sent) < count and (not sent or time.monotonic() - sent[-1] >= 0.01):
            msg.header.stamp = cv.ns_to_stamp(cv.stamp_to_ns(msg.header.stamp) + shift_ns)
            rogue.publish(msg)
            sent.append(time.monotonic())

    try:
        c.wait_up()
        c.on_joints = copy
        assert c.spin(lambda: len(sent) >= count, 120), len(sent)
        c.on_joints = None
        c.spin(lambda: False, 0.3)
        refused = [s.message for s in c.observer if 'measurement refused' in s.message]
        assert any('from /hexapod/client' in m for m in refused), refused[:3]
        assert graph.current.poll() is None
        target = HOME + np.array([-0.005, 0.004, 0.004])
        c.move_and_wait(target)
        _, plant = c.plant()
        assert 'from the future' not in plant.get('last_rejection', ''), plant
        _stop(graph)
    finally:
        c.close()
    by_topic = _check_log(log)
    _never_held(by_topic)
    np.testing.assert_allclose(_final_position(by_topic), target, atol=20e-6)
    final = [s for d in by_topic['/diagnostics'] for s in d.status if s.name == 'plant'][-1]
    values = cv.status_values(final)
    assert int(values['brake_engagements']) == 0 and int(values['rejected_commands']) == 0, values
    statuses = by_topic['/hexapod/observer/status']
    assert int(cv.status_values(statuses[-1])['foreign_refused']) >= count // 2
    return by_topic


def test_row2_measurements_stamped_100s_ahead_are_refused_and_the_loop_runs_on(
    graph, rclpy_context
):
    _foreign_measurements(graph, rclpy_context, 100_000_000_000, 50)


def test_row3_measurements_stamped_with_the_next_tick_are_refused(graph, rclpy_context):
    _foreign_measurements(graph, rclpy_context, 1_000_000, 50)


def test_row2_stamps_far_from_the_stream_change_nothing_and_a_restarted_stream_is_followed(
    node_processes, rclpy_context
):
    """The stamp policy when the far stamps come from the observer's only publisher: a
    measurement 100 s ahead is rejected and the next good ones are solved as if it never came;
    a stream that restarts earlier (a new plant run) is followed after a few messages."""
    node_processes.start(
        'dk_observer',
        ['dk_observer', '--ros-args', '-r', '__ns:=/hexapod', '-p', 'observer.status_period:=0.0'],
    )
    c = Client(rclpy_context, 'probe')
    pub = c.node.create_publisher(JointState, 'legs/joint_states', LOOP_PUB_QOS)
    poses = set()
    c.node.create_subscription(
        PoseStamped,
        'platform/pose_estimate',
        lambda m: poses.add(cv.stamp_to_ns(m.header.stamp)),
        LOOP_SUB_QOS,
    )
    rho = leg_lengths(G, HOME, G.home_rotation)

    def send(stamp):
        pub.publish(cv.joint_state(stamp, rho, np.zeros(6), None))

    try:
        assert c.spin(lambda: pub.get_subscription_count() > 0, 60)
        t = 5_000_000_000
        for _ in range(200):  # the first measurement, once discovery is through
            send(t)
            if c.spin(lambda: t in poses, 0.05):
                break
        assert t in poses
        send(t + 100_000_000_000)
        for k in range(1, 6):
            send(t + k * 1_000_000)
        assert c.spin(lambda: t + 5_000_000 in poses, 10), sorted(poses)
        assert t + 100_000_000_000 not in poses
        assert any('ahead of the stream' in s.message for s in c.observer), [
            s.message for s in c.observer
        ]
        restart = [k * 1_000_000 for k in range(1, 5)]  # a new run: stamps from 0 again
        for s in restart:
            send(s)
            c.spin(lambda: False, 0.02)
        assert c.spin(lambda: restart[-1] in poses, 10), sorted(poses)[-5:]
        assert restart[0] not in poses and restart[1] not in poses  # the two that showed it
        node_processes.assert_alive()
    finally:
        c.close()


# --- row 4 -----------------------------------------------------------------------------------


def test_row4_a_second_publisher_on_the_command_topic_is_refused_and_named(graph, rclpy_context):
    log = graph.start(duration=LONG, layout='composed')
    c = Client(rclpy_context)
    rogue = c.node.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)
    sent = []

    def command(msg):  # answer the plant's measurement first, as the controller does
        force = 1e9 if len(sent) < 100 else 0.0
        if len(sent) < 200:
            rogue.publish(cv.joint_state(cv.stamp_to_ns(msg.header.stamp), effort=[force] * 6))
            sent.append(force)

    try:
        c.wait_up()
        c.on_joints = command
        assert c.spin(lambda: len(sent) >= 200, 120), len(sent)
        c.on_joints = None

        def named():
            _, v = c.plant()
            return '/hexapod/client' in v.get('foreign_publishers', '')

        assert c.spin(named, 60), c.plant()
        status, values = c.plant()
        assert status.level == DiagnosticStatus.WARN and 'commands refused from' in status.message
        assert values['commanded_by'] == '/hexapod/controller', values
        assert graph.current.poll() is None
        target = HOME + np.array([0.006, 0.002, -0.004])
        c.move_and_wait(target)
        _stop(graph)
    finally:
        c.close()
    by_topic = _check_log(log)
    final = [s for d in by_topic['/diagnostics'] for s in d.status if s.name == 'plant'][-1]
    values = cv.status_values(final)
    assert int(values['foreign_commands']) >= 150, values  # most arrive (a few before matching)
    assert int(values['brake_engagements']) == 0, values
    latched = [s for d in by_topic['/hexapod/guard/state'] for s in d.status if s.name == 'guard']
    assert all(cv.status_values(s)['latched'] == 'False' for s in latched)
    # the log has the rogue's commands too; the plant applied none: inside the strokes (above),
    # no brake, and the move afterwards was tracked
    np.testing.assert_allclose(_final_position(by_topic), target, atol=20e-6)


def test_rogue_statuses_the_loop_acts_on_are_refused(graph, rclpy_context):
    """A rogue publisher on observer/status (ERROR, reason 'uncertified', the current tick: it
    held the controller and stopped the guard) and on controller/status (mode 'hold', a resume
    request with a measured pose 20 mm away: it halted the trajectory and re-based its
    reference there) while the platform moves: refused by the controller, the guard and the
    trajectory node (taken from dk_observer and the controller only); no hold, no guard stop,
    the move tracked."""
    log = graph.start(duration=LONG, layout='composed')
    c = Client(rclpy_context)
    rogue_obs = c.node.create_publisher(DiagnosticStatus, 'observer/status', COMMAND_QOS)
    rogue_ctl = c.node.create_publisher(DiagnosticStatus, 'controller/status', COMMAND_QOS)
    far = (HOME + np.array([0.02, 0.0, 0.0])).tolist()
    sent = []

    def rogue(msg):
        stamp = cv.stamp_to_ns(msg.header.stamp)
        if len(sent) < 300 and stamp % 10_000_000 == 0:  # every 10 ms of sim time
            rogue_obs.publish(cv.diagnostic_status(
                'dk_observer', 'ERROR', 'rogue: estimate not certified',
                {'stamp_ns': stamp, 'reason': 'uncertified', 'estimate': 'withheld'},
            ))  # fmt: skip
            rogue_ctl.publish(cv.diagnostic_status(
                'controller', 'ERROR', 'hold: rogue',
                {'stamp_ns': stamp, 'mode': 'hold', 'hold_reason': 'rogue', 'resuming': True,
                 'resume_id': 1000 + len(sent), 'measured_position': far,
                 'measured_orientation': [0.0, 0.0, 0.0, 1.0]},
            ))  # fmt: skip
            sent.append(stamp)

    try:
        c.wait_up()
        c.on_joints = rogue
        target = HOME + np.array([0.004, -0.003, 0.002])
        c.move_and_wait(target)
        assert c.spin(lambda: len(sent) >= 300, 120), len(sent)
        c.on_joints = None
        target = HOME + np.array([-0.002, 0.003, -0.001])
        c.move_and_wait(target)  # commands are not refused as "held"

        def named():
            own = [s for s in c.controller if 'rogue' not in s.message]
            return own and '/hexapod/client' in cv.status_values(own[-1]).get(
                'foreign_publishers', ''
            )

        assert c.spin(named, 30), [s.message for s in c.controller[-3:]]
        assert graph.current.poll() is None
        _stop(graph)
    finally:
        c.close()
    # (a loaded host may hold the loop by itself: what matters is that no rogue status did)
    assert not [m for m in c.messages('held') if 'rogue' in m], c.messages('held')[:3]
    by_topic = _check_log(log)
    own = [s for s in by_topic['/hexapod/controller/status'] if 'commands' in cv.status_values(s)]
    assert own and not [s.message for s in own if 'rogue' in s.message]
    guard = [s for d in by_topic['/hexapod/guard/state'] for s in d.status if s.name == 'guard']
    assert guard and not [s.message for s in guard if 'rogue' in s.message]
    np.testing.assert_allclose(_final_position(by_topic), target, atol=20e-6)


# --- row 5 -----------------------------------------------------------------------------------


def test_row5_a_second_graph_on_the_same_domain_and_namespace_is_refused(graph, rclpy_context):
    log = graph.start(duration=LONG, layout='composed', name='first')
    c = Client(rclpy_context)
    try:
        c.wait_up()
        first = graph.current
        second = graph.start(duration=2.0, layout='composed', name='second')
        rc = graph.wait(timeout=120)
        out = graph.processes.output('second')
        assert rc == 2, out[-3000:]
        assert 'another hexapod graph is running in namespace /hexapod on ROS_DOMAIN_ID' in out
        assert 'another namespace' in out and 'another ROS_DOMAIN_ID' in out
        assert first.poll() is None, 'the running graph was harmed'
        graph.current, graph.current_name = first, 'first'
        target = HOME + np.array([0.0, 0.006, 0.005])
        c.move_and_wait(target)
        _, values = c.plant()
        assert values.get('foreign_commands') == '0' and values.get('other_clocks') == '', values
        _stop(graph)
    finally:
        c.close()
    by_topic = _check_log(log)
    _never_held(by_topic)
    np.testing.assert_allclose(_final_position(by_topic), target, atol=20e-6)
    assert not second.exists() or not [
        m for m in LogReader(second).messages(topics=['/hexapod/legs/effort_command'])
    ], 'the refused graph ran its loop'


# --- row 6 -----------------------------------------------------------------------------------


def test_row6_a_hold_is_visible_refuses_commands_and_resumes_from_the_platform(
    node_processes, tmp_path, rclpy_context
):
    """The observer paused (SIGSTOP, as a stalled process) during a move: the controller's
    watchdog holds the legs. Every status says so (controller, trajectory, guard), a new command
    is rejected "held by controller", controller/reset resumes: the reference restarts at the
    measured pose (no step: the forces stay small) and the interrupted move goes on."""
    log = tmp_path / 'hold.mcap'
    overrides = write_overrides(
        {
            'plant': {
                'timing.duration': LONG,
                'recording.path': str(log),
                'timing.lockstep_timeout': 0.02,
            },
        }
    )
    common = ['--ros-args', '-r', '__ns:=/hexapod', '--params-file', str(PARAMS)]
    common += ['--params-file', str(overrides)]
    for name in ('dk_observer', 'controller', 'ik', 'guard', 'trajectory', 'plant'):
        node_processes.start(name, [name, *common])
    observer = next(p for n, p, _ in node_processes.procs if n == 'dk_observer')
    c = Client(rclpy_context)
    try:
        c.wait_up(300_000_000)
        target = HOME + np.array([0.012, -0.006, 0.008])
        c.pose(target)
        assert c.spin(lambda: 'accepted' in c.kinds(), 60), c.kinds()
        t_accept = c.sim
        assert c.spin(lambda: c.sim >= t_accept + 150_000_000, 60)  # moving
        os.killpg(observer.pid, signal.SIGSTOP)
        try:
            assert c.spin(lambda: 'held' in c.kinds(), 60), c.kinds()
        finally:
            os.killpg(observer.pid, signal.SIGCONT)
        held = c.messages('held')[-1]
        assert 'held by controller: estimate stale' in held, held
        assert 'interrupted' in c.kinds() or 'interrupted' in held

        def holds():
            return [s for s in c.controller if cv.status_values(s).get('mode') == 'hold']

        # the trajectory's 'held' answers the controller's status, but the two reach this client
        # over two writers, in either order: spin until the controller's is in too
        assert c.spin(lambda: bool(holds()), 10), [s.message for s in c.controller]
        hold = holds()
        assert 'estimate stale' in hold[0].message
        c.pose(HOME)
        assert c.spin(lambda: any('held by controller' in m for m in c.messages('rejected')), 30)

        def guard_reports():
            for d in c.guard:
                for s in d.status:
                    if s.name == 'guard' and 'estimate stale' in cv.status_values(s).get(
                        'controller', ''
                    ):
                        return True
            return False

        assert c.spin(guard_reports, 30), [d.status[0].message for d in c.guard[-3:]]
        node_processes.assert_alive()
        for _ in range(50):  # until the resumed observer has caught up with the held loop
            answer = c.call_reset()
            if answer.success:
                break
            # the estimate is stale, the observer may have withheld one after its stall (it
            # certifies again by itself), or a leg still moves
            assert any(
                why in answer.message for why in ('still stale', 'still moving', ESTIMATE_WITHHELD)
            ), answer.message
            c.spin(lambda: False, 0.1)
        assert answer.success and 'measured pose' in answer.message, answer.message
        assert c.spin(lambda: 'resumed' in c.kinds(), 60), c.kinds()
        assert 'restarted' in c.kinds()
        n_done = c.kinds().count('done')
        assert c.spin(lambda: c.kinds().count('done') > n_done, 120), c.kinds()  # it went on
        node_processes.assert_alive()
    finally:
        c.close()
    node_processes.stop('plant', signal.SIGINT, timeout=60)
    by_topic = _check_log(log)
    np.testing.assert_allclose(_final_position(by_topic), target, atol=20e-6)
    # no step at the resume: the reference of the tick the controller resumed at is where the
    # platform was, and the forces stay far from the 300 N limit (a resume onto a reference
    # 10 mm away saturates)
    modes = [
        (int(cv.status_values(s)['stamp_ns']), cv.status_values(s)['mode'])
        for s in by_topic['/hexapod/controller/status']
    ]
    i_hold = next(i for i, (_, m) in enumerate(modes) if m == 'hold')
    t_resumed = next(t for t, m in modes[i_hold:] if m != 'hold')
    refs = {
        cv.stamp_to_ns(r.header.stamp): r for r in by_topic['/hexapod/platform/reference_safe']
    }
    truth = {cv.stamp_to_ns(m.header.stamp): m for m in by_topic['/hexapod/platform/pose_truth']}
    p_ref = cv.transform_from_msg(refs[t_resumed].points[0].transforms[0])[0]
    p_true = cv.pose_from_msg(truth[t_resumed].pose)[0]
    assert np.linalg.norm(p_ref - p_true) < 1e-4, (p_ref, p_true)
    p_interrupted = cv.pose_from_msg(truth[modes[i_hold][0]].pose)[0]
    assert np.linalg.norm(p_interrupted - target) > 1e-3, 'the hold came after the move'
    efforts = np.array(
        [
            m.effort
            for m in by_topic['/hexapod/legs/effort_command']
            if cv.stamp_to_ns(m.header.stamp) > t_resumed
        ]
    )
    assert np.abs(efforts).max() < 60.0, np.abs(efforts).max()


# --- row 7 -----------------------------------------------------------------------------------


def _jog(n: int) -> np.ndarray:
    """``n`` targets along a 6 mm line: a client jogging the platform with target_pose (each
    command a little further, so the newest one always wins)."""
    return HOME + np.outer(np.linspace(0.0, 1.0, n), [0.006, -0.003, 0.003])


def _burst(c: Client, targets, period_s=0.002) -> tuple[list[str], float]:
    """Send ``targets`` as target_pose commands, one every ``period_s``; wait for their answers;
    returns the kinds of the statuses that answered them and the time the burst took."""
    before = len(c.statuses)
    t0 = time.monotonic()
    for i, p in enumerate(targets):
        while time.monotonic() < t0 + i * period_s:
            c.ex.spin_once(timeout_sec=0.0)
        c.pose(p)
    took = time.monotonic() - t0

    def answers():
        kinds = [cv.status_values(s).get('kind') for s in c.statuses[before:]]
        return [k for k in kinds if k in ('accepted', 'rejected', 'superseded')]

    assert c.spin(lambda: len(answers()) >= len(targets), 120), len(answers())
    c.spin(lambda: False, 0.2)  # nothing more may come
    last = [s for s in c.statuses[before:] if cv.status_values(s).get('kind') == 'accepted'][-1]
    cid = cv.status_values(last)['command_id']
    assert c.spin(
        lambda: any(
            cv.status_values(s).get('kind') == 'done' and cv.status_values(s)['command_id'] == cid
            for s in c.statuses
        ),
        120,
    ), c.kinds()[-5:]
    return answers(), took


def test_row7_a_burst_of_500_commands_in_1s_lockstep_every_one_planned(graph, rclpy_context):
    """Lockstep has no deadline: every command of the burst is planned and validated, each gets
    its verdict, the loop never holds or brakes, the platform ends at the last one."""
    log = graph.start(duration=LONG, layout='composed')
    c = Client(rclpy_context)
    targets = _jog(500)
    try:
        c.wait_up()
        kinds, took = _burst(c, targets)
        assert len(kinds) == 500 and kinds.count('accepted') == 500, set(kinds)
        assert graph.current.poll() is None
        _stop(graph)
    finally:
        c.close()
    assert took < 1.5, f'the client needed {took:.2f} s to send the burst'
    by_topic = _check_log(log)
    _never_held(by_topic)
    final = [s for d in by_topic['/diagnostics'] for s in d.status if s.name == 'plant'][-1]
    assert int(cv.status_values(final)['brake_engagements']) == 0, cv.status_values(final)
    np.testing.assert_allclose(_final_position(by_topic), targets[-1], atol=20e-6)


def test_row7_a_burst_of_500_commands_in_1s_realtime_the_newest_wins(graph, rclpy_context):
    """Realtime, where the burst starved the loop: at most one plan per period, the commands it
    overtook answered 'superseded'; every command answered, the platform ends at the last."""
    log = graph.start(
        duration=LONG,
        layout='composed',
        mode='realtime',
        # made tolerant of this shared VM's stalls (tens of ms, several a second: the answer to a
        # tick then comes ticks late), which the test is not about: a watchdog that waits
        # longer, and a bandwidth whose phase margin survives a few ticks of delay (at 20 Hz,
        # 250 Hz with a third of the ticks missed diverged into an end stop, burst or not)
        sets=(
            '*:timing.rate=250',
            'controller:controller.estimate_timeout=0.3',
            'controller:controller.reference_timeout=0.3',
            'controller:controller.bandwidth=8.0',
        ),
    )
    c = Client(rclpy_context)
    targets = _jog(500)
    try:
        c.wait_up(500_000_000)
        kinds, took = _burst(c, targets)
        assert len(kinds) == 500, set(kinds)
        # planning goes on through the burst (a plan at most every command_period, in the
        # planner process at nice 19: how many depends on the host), the rest superseded
        assert kinds.count('superseded') > 300 and kinds.count('accepted') >= 5, {
            k: kinds.count(k) for k in set(kinds)
        }
        assert graph.current.poll() is None
        _stop(graph)
    finally:
        c.close()
    assert took < 1.5, f'the client needed {took:.2f} s to send the burst'
    by_topic = _check_log(log)
    _never_held(by_topic)
    np.testing.assert_allclose(_final_position(by_topic), targets[-1], atol=50e-6)
