"""The guard in the running graph (issue 5): unsafe commands are rejected before any motion with
the layer named, nothing unsafe reaches the legs, a reference that runs into a limit is braked to
a controlled stop, the fault latches, and ``guard/reset`` clears it only once it has cleared."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from hexapod_control.bringup import write_overrides
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import Evaluator, GuardConfig
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import COMMAND_QOS, LATCHED_QOS, LOOP_PUB_QOS
from hexapod_kinematics.rotations import euler_zxz_to_matrix, rotation_angle_between
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
HOME = G.home_position
PARAMS = Path(__file__).resolve().parents[1] / 'config' / 'hexapod.yaml'


def _messages(log, topic):
    return [deserialize(m) for m in LogReader(log).messages(topics=[topic])]


class Client:
    def __init__(self, context):
        self.node = rclpy.create_node('client', namespace='hexapod', context=context)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.sim = -1
        self.statuses, self.validations, self.states = [], [], []
        n = self.node
        n.create_subscription(Clock, '/clock', self.on_clock, 10)
        self.status_sub = n.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QOS
        )
        self.validation_sub = n.create_subscription(
            DiagnosticStatus, 'guard/validation', self.validations.append, COMMAND_QOS
        )
        n.create_subscription(DiagnosticArray, 'guard/state', self.states.append, LATCHED_QOS)
        self.pose_pub = n.create_publisher(PoseStamped, 'platform/target_pose', COMMAND_QOS)
        self.traj_pub = n.create_publisher(
            MultiDOFJointTrajectory, 'platform/trajectory', COMMAND_QOS
        )
        self.validate_pub = n.create_publisher(PoseStamped, 'guard/validate', COMMAND_QOS)
        self.on_tick = None

    def on_clock(self, msg):
        self.sim = cv.stamp_to_ns(msg.clock)
        if self.on_tick is not None:
            self.on_tick(self.sim)

    def rejected(self):
        return [s.message for s in self.statuses if s.level == DiagnosticStatus.ERROR]

    def kinds(self):
        return [cv.status_values(s)['kind'] for s in self.statuses]

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def _pose(p, R):
    return cv.pose_stamped(np.asarray(p, float), R, 0)


def test_unsafe_commands_are_rejected_and_nothing_unsafe_reaches_the_legs(
    graph, rclpy_context, spin
):
    log = graph.start(duration=6.0, layout='processes')
    c = Client(rclpy_context)
    try:
        assert spin(
            c.ex,
            lambda: (
                c.sim >= 100_000_000
                and c.pose_pub.get_subscription_count()
                and c.validate_pub.get_subscription_count()
                # the answers are volatile: their readers must be matched before we ask
                and c.status_sub.get_publisher_count()
                and c.validation_sub.get_publisher_count()
            ),
            timeout=180,
        ), 'graph not up'
        eye = np.eye(3)
        # would a move be accepted? (PI's VMO?) -- answered without moving
        c.validate_pub.publish(_pose(HOME + np.array([0.0, 0.0, 0.005]), eye))
        c.validate_pub.publish(_pose(HOME + np.array([0.0, 0.0, 0.06]), eye))
        assert spin(c.ex, lambda: len(c.validations) >= 2, timeout=30)
        answers = {cv.status_values(v)['accepted']: v for v in c.validations}
        assert 'True' in answers and 'False' in answers
        assert cv.status_values(answers['False'])['layer'] in ('leg_stroke', 'workspace')
        twist90 = euler_zxz_to_matrix(math.pi / 2, 0, 0)
        cases = [
            ('leg_stroke|workspace', _pose(HOME + np.array([0, 0, 0.045]), eye)),  # legs > 0.57 m
            ('workspace', _pose(HOME + np.array([0.045, 0, 0]), eye)),  # outside the cylinder
            # a 40 deg tilt: on this robot the legs run out (at ~26 deg) before the tilt bound
            ('leg_stroke|workspace', _pose(HOME, euler_zxz_to_matrix(0.0, math.radians(40), 0.0))),
            # 90 deg torsion: the legs cross their stroke before the workspace bound is named
            ('workspace|singularity|leg_stroke', _pose(HOME, twist90)),
            ('frame_id', cv.pose_stamped(HOME, eye, 0, frame_id='world')),
            ('NaN or Inf', _pose([math.nan, 0, 0.533], eye)),
        ]
        for _, msg in cases:
            c.pose_pub.publish(msg)
        n_bad = len(cases)
        assert spin(c.ex, lambda: len(c.rejected()) >= n_bad, timeout=60), c.rejected()
        # a waypoint path whose ends are fine but whose middle leaves the workspace
        traj = MultiDOFJointTrajectory()
        traj.header.frame_id = cv.BASE_FRAME
        traj.joint_names = [cv.PLATFORM_JOINT]
        for i, dz in enumerate((0.025, 0.036, 0.0), start=1):
            pt = MultiDOFJointTrajectoryPoint()
            pt.transforms = [cv.transform_to_msg(HOME + np.array([0, 0, dz]), eye)]
            pt.time_from_start = cv.ns_to_duration(i * 1_200_000_000)
            traj.points.append(pt)
        c.traj_pub.publish(traj)
        assert spin(c.ex, lambda: len(c.rejected()) >= n_bad + 1, timeout=60), c.rejected()
        # then a safe move, which runs to its end
        target = HOME + np.array([0.006, -0.004, 0.008])
        c.pose_pub.publish(_pose(target, euler_zxz_to_matrix(0.2, 0.1, -0.2)))
        assert spin(c.ex, lambda: 'done' in c.kinds(), timeout=120), c.kinds()
        assert graph.wait() == 0, graph.processes.output(graph.current_name)[-4000:]
    finally:
        c.close()
    rejected = [s for s in c.statuses if s.level == DiagnosticStatus.ERROR]
    layers = [r.message for r in rejected]
    for (expected, _), message in zip(cases, layers, strict=False):
        assert any(e in message for e in expected.split('|')), (expected, message)
    assert any('workspace' in m or 'leg_stroke' in m for m in layers[n_bad:]), layers
    assert c.kinds().count('accepted') == 1
    # The log: every safe reference inside every layer; the true pose inside its limits.
    evaluator = Evaluator(GuardConfig.from_preset(PRESET))
    safe = _messages(log, '/hexapod/platform/reference_safe')
    assert len(safe) >= 5000
    for m in safe[::10]:
        p, R = cv.transform_from_msg(m.points[0].transforms[0])
        report = evaluator.check(p, R)
        assert report.ok, report.describe()
    for m in _messages(log, '/hexapod/platform/pose_truth'):
        p, R = cv.pose_from_msg(m.pose)
        rho = leg_lengths(G, p, R)  # independent IK of the true pose
        assert np.all(rho >= G.leg_length_min) and np.all(rho <= G.leg_length_max)
        assert rotation_angle_between(R, np.eye(3)) < math.radians(30)
    final = cv.pose_from_msg(_messages(log, '/hexapod/platform/pose_truth')[-1].pose)[0]
    np.testing.assert_allclose(final, target, atol=20e-6)


def test_a_reference_running_into_a_limit_is_braked_latched_and_reset(
    node_processes, tmp_path, rclpy_context, spin
):
    """No trajectory node: the test publishes references that drive up at 5 cm/s into the leg
    stroke. The guard must substitute a controlled stop (continuous, within the limits), latch,
    refuse a reset while the references still push outward, and accept it once they are back at
    the held pose at rest."""
    log = tmp_path / 'brake.mcap'
    overrides = write_overrides({'plant': {'timing.duration': 3.0, 'recording.path': str(log)}})
    common = [
        '--ros-args',
        '-r',
        '__ns:=/hexapod',
        '--params-file',
        str(PARAMS),
        '--params-file',
        str(overrides),
    ]
    for name in ('dk_observer', 'controller', 'ik', 'guard', 'plant'):
        node_processes.start(name, [name, *common])
    c = Client(rclpy_context)
    ref_pub = c.node.create_publisher(MultiDOFJointTrajectory, 'platform/reference', LOOP_PUB_QOS)
    reset = c.node.create_client(Trigger, 'guard/reset')
    state = {'hold_at': None, 'safe': None}
    v, a, t0 = 0.05, 2.0, 0.2  # m/s, m/s^2, s

    def on_safe(msg):
        state['safe'] = cv.transform_from_msg(msg.points[0].transforms[0])[0]

    c.node.create_subscription(MultiDOFJointTrajectory, 'platform/reference_safe', on_safe, 10)

    def reference(k_ns):
        t = k_ns * 1e-9
        zero = np.zeros(6)
        if state['hold_at'] is not None:  # back: the held pose, at rest
            return cv.reference_to_msg(k_ns, state['hold_at'], G.home_rotation, zero, zero)
        # from rest at t0, accelerate at a (within the limits) to v, then cruise outward
        tau = min(max(t - t0, 0.0), v / a)
        z = HOME[2] + 0.5 * a * tau**2 + v * max(t - t0 - v / a, 0.0)
        twist = np.array([0, 0, a * tau, 0, 0, 0])
        return cv.reference_to_msg(k_ns, np.array([0, 0, z]), G.home_rotation, twist, zero)

    def on_tick(k_ns):
        for stamp in (k_ns, k_ns + 1_000_000):  # a tick ahead, like the trajectory node
            ref_pub.publish(reference(stamp))

    def summary(key):
        return [cv.status_values(a.status[0]).get(key) for a in c.states]

    c.on_tick = on_tick
    try:
        assert spin(c.ex, lambda: 'True' in summary('latched'), timeout=180), summary('mode')
        fut = reset.call_async(Trigger.Request())
        assert spin(c.ex, fut.done, timeout=30)
        assert not fut.result().success, 'reset accepted while the reference still pushes out'
        assert spin(c.ex, lambda: 'stopped' in summary('mode'), timeout=60), summary('mode')
        state['hold_at'] = state['safe']  # where the guard stopped: come back there, at rest
        accepted = False
        for _ in range(50):
            spin(c.ex, lambda: False, timeout=0.1)
            fut = reset.call_async(Trigger.Request())
            spin(c.ex, fut.done, timeout=10)
            if fut.result() is not None and fut.result().success:
                accepted = True
                break
        assert accepted, f'reset refused after the condition cleared: {fut.result()}'
        assert spin(c.ex, lambda: summary('mode')[-1] == 'passing', timeout=60), summary('mode')
        plant = next(p for n, p, _ in node_processes.procs if n == 'plant')
        assert spin(c.ex, lambda: plant.poll() is not None, timeout=120)
        assert plant.returncode == 0
    finally:
        c.close()
    by_stamp = {}  # one safe reference per tick (answers to repeated ticks are duplicates)
    for m in _messages(log, '/hexapod/platform/reference_safe'):
        by_stamp[cv.stamp_to_ns(m.header.stamp)] = cv.reference_from_msg(m)
    stamps = np.array(sorted(by_stamp))
    assert len(stamps) >= 2000 and np.all(np.diff(stamps) == 1_000_000)
    refs = [by_stamp[k] for k in stamps]
    rho = np.array([leg_lengths(G, p, R) for _, p, R, _, _ in refs])
    assert np.all(rho <= G.leg_length_max) and np.all(rho >= G.leg_length_min)
    z = np.array([p[2] for _, p, _, _, _ in refs])
    assert np.max(np.abs(np.diff(z))) < v * 1e-3 * 1.01, 'the safe reference jumped'
    rho_dot = np.array([inverse_jacobian(G, p, R) @ tw for _, p, R, tw, _ in refs])
    a_max = float(PRESET.limits['leg_acceleration_max'][0])
    assert np.max(np.abs(np.diff(rho_dot, axis=0))) / 1e-3 <= a_max * 1.01, 'braked too hard'
    assert np.max(z) > HOME[2] + 0.01, 'never moved: the brake was not exercised'
    assert np.all(refs[-1][3] == 0.0), 'not at rest at the end'
    for m in _messages(log, '/hexapod/platform/pose_truth'):
        r = leg_lengths(G, *cv.pose_from_msg(m.pose))
        assert np.all(r <= G.leg_length_max) and np.all(r >= G.leg_length_min), r
