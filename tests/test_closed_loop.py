"""The closed loop of DESIGN.md's graph, as real executables over DDS (issue 4).

trajectory -> (guard) -> ik -> controller <- dk_observer <- plant, started by the venv launcher
(``bringup``) or node by node, in lockstep with ideal sensors, read back from the plant's MCAP.
"""

from __future__ import annotations

import math
import os
import signal
import textwrap
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from hexapod_control.bringup import write_overrides
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import COMMAND_QOS
from hexapod_kinematics.rotations import euler_zxz_to_matrix, matrix_to_quaternion
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
HOME = PRESET.geometry.home_position
PARAMS = Path(__file__).resolve().parents[1] / 'config' / 'hexapod.yaml'

CIRCLE = textwrap.dedent("""\
    start_time: 0.2
    steps:
      - circle:
          center: [0.0, 0.0, 0.536]
          radius: 0.015
          tilt_deg: 12.0
          tilt_azimuth_deg: 30.0
          period: 1.3
          turns: 2
          ramp: 0.5
          wobble_deg: 4.0
          torsion_deg: 3.0
          waypoint_dt: 0.01
    """)


def _program(tmp_path, text, name='program.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _messages(log, topic):
    return [deserialize(m) for m in LogReader(log).messages(topics=[topic])]


def peak_force_against_applied(log) -> list[tuple[float, float, float]]:
    """(command time s, the guard's predicted peak leg force N from its validation, the largest
    |leg force| the plant applied while that command ran N) for every command accepted in the
    log (trajectory/status 'accepted' with ``peak_leg_force``, until the next one)."""
    accepted = []
    for st in _messages(log, '/hexapod/trajectory/status'):
        values = cv.status_values(st)
        if values.get('kind') == 'accepted' and 'peak_leg_force' in values:
            accepted.append((float(values['time']), float(values['peak_leg_force'])))
    accepted.sort()
    applied = [
        (cv.stamp_to_ns(js.header.stamp) * 1e-9, float(np.abs(js.effort).max()))
        for js in _messages(log, '/hexapod/legs/joint_states')
        if len(js.effort) == 6
    ]
    t_applied = np.array([a[0] for a in applied])
    f_applied = np.array([a[1] for a in applied])
    out = []
    for k, (t0, peak) in enumerate(accepted):
        t1 = accepted[k + 1][0] if k + 1 < len(accepted) else math.inf
        inside = (t_applied >= t0) & (t_applied < t1)
        out.append((t0, peak, float(f_applied[inside].max())))
    return out


def _assert_predicted_peaks_cover_the_applied_forces(log, commands: int):
    """The guard's force layer is the machine's dynamics (issue 12 part 2): its predicted peak is
    never below what the plant applied by more than 2 %."""
    rows = peak_force_against_applied(log)
    assert len(rows) == commands, rows
    shortfall = max((applied - peak) / applied for _, peak, applied in rows)
    assert shortfall <= 0.02, rows
    return shortfall


def test_demo_trajectory_is_tracked_within_10um(graph):
    m = graph.run(program='demo_program.yaml', duration=7.0, without=('guard',))
    assert m['tracking_samples'] >= 7000
    assert m['position_error_rms_m'] <= 10e-6, m
    assert m['orientation_error_rms_rad'] <= 1e-4, m
    assert m['deadline_misses'] == 0, m
    assert m['dk_iterations_max'] <= 4
    # The certificate held on every tick (issue 12): every solve certified, none refused.
    assert m['dk_solves'] >= 7000 and m['dk_uncertified'] == 0, m
    assert m['dk_certificate_margin_min_m'] > 1e-3, m
    _assert_predicted_peaks_cover_the_applied_forces(m['log'], commands=5)


def _random_program(tmp_path, seed: int, moves: int) -> tuple[str, float]:
    """A program of random pose moves over the workspace, each accepted by the guard's validator
    from where the previous one ends (the trajectory node validates them again)."""
    from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
    from hexapod_kinematics.guard import GuardConfig, validate_path
    from hexapod_kinematics.rotations import exp_so3, matrix_to_euler_zxz

    config = GuardConfig.from_preset(PRESET)
    g, ws = PRESET.geometry, PRESET.workspace
    limits = TrajectoryLimits.from_mapping(PRESET.raw['motion'])
    generator = TrajectoryGenerator(
        limits, 1e-3, g.home_position, g.home_rotation, lambda path: validate_path(config, path)
    )
    rng = np.random.default_rng(seed)
    steps, t = [], 0.2
    while len(steps) < moves:
        r, a = ws['position_radius'] * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        p = g.home_position + np.array([r * math.cos(a), r * math.sin(a), 0.0])
        p[2] = rng.uniform(ws['position_z_min'], ws['position_z_max'])
        tilt, az = 0.5 * ws['tilt_max'] * rng.uniform(), rng.uniform(0, 2 * math.pi)
        R = exp_so3(np.array([math.cos(az) * tilt, math.sin(az) * tilt, rng.uniform(-0.3, 0.3)]))
        result = generator.command_pose(t, p, R)
        if not result.accepted:
            continue
        t += result.duration
        generator.update(t)
        angles = [float(x) for x in matrix_to_euler_zxz(R)]
        steps.append({'pose': {'position': [float(x) for x in p], 'orientation_zxz': angles}})
    text = yaml.safe_dump({'start_time': 0.2, 'steps': steps})
    return _program(tmp_path, text, f'random{seed}.yaml'), t


def test_the_guards_predicted_peak_leg_force_covers_the_plants_on_random_motions(graph, tmp_path):
    """Random admissible moves through the real graph (guard included): for each command, the
    peak leg force the guard's validation predicts before the motion is at least 98 % of the
    largest force the plant applied while it ran."""
    program, end = _random_program(tmp_path, seed=3, moves=6)
    m = graph.run(program=program, duration=end + 0.3, layout='composed')
    assert m['deadline_misses'] == 0, m
    _assert_predicted_peaks_cover_the_applied_forces(m['log'], commands=6)


def test_a_move_over_the_force_limit_only_through_leg_inertia_is_rejected_before_motion(
    graph, tmp_path, rclpy_context, spin
):
    """Actuators rated 10 N (limits.leg_force_max): a 20 mm lateral move needs 13.7 N in the
    closed chain, 7.2 N if the legs were massless. The trajectory node's validation (the guard's
    validator) rejects it before any motion, naming the force layer; the platform stays home."""
    from hexapod_control.trajectory_generator import TrajectoryGenerator, TrajectoryLimits
    from hexapod_kinematics.geometry import find_config_file
    from hexapod_kinematics.guard import GuardConfig, validate_path

    data = yaml.safe_load(find_config_file('robots/inria_left_hand.yaml').read_text())
    data['limits']['leg_force_max'] = 10.0
    preset_file = tmp_path / 'weak_actuators.yaml'
    preset_file.write_text(yaml.safe_dump(data))
    target = HOME + np.array([0.02, 0.0, 0.0])
    # The same move planned here: only the legs' inertia takes it over the limit.
    weak = load_preset(str(preset_file))
    limits = TrajectoryLimits.from_mapping(weak.raw['motion'])
    path = (
        TrajectoryGenerator(limits, 1e-3, HOME, np.eye(3), None)
        .command_pose(0.0, target, np.eye(3))
        .path
    )
    real = validate_path(GuardConfig.from_preset(weak), path)
    massless = validate_path(GuardConfig.from_preset(weak, legs=None), path)
    assert massless.accepted and massless.peak_leg_force < 10.0 < real.peak_leg_force
    assert not real.accepted and real.layer == 'actuator_limits'
    log = graph.start(duration=4.0, sets=(f'*:robot.preset={preset_file}',))
    client = Client(rclpy_context)
    try:
        assert spin(
            client.ex,
            lambda: (
                client.sim >= 200_000_000
                and client.pose_pub.get_subscription_count() > 0
                and client.status_sub.get_publisher_count() > 0
            ),
            timeout=180,
        ), 'the graph did not start'
        msg = PoseStamped()
        msg.header.frame_id = 'hexapod_base'
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in target)
        msg.pose.orientation.w = 1.0
        client.pose_pub.publish(msg)
        assert spin(client.ex, lambda: 'rejected' in client.kinds(), timeout=30), client.kinds()
    finally:
        client.close()
    assert graph.wait() == 0, graph.processes.output(graph.current_name)[-3000:]
    rejected = next(s for s in client.statuses if cv.status_values(s)['kind'] == 'rejected')
    assert 'layer actuator_limits (force leg_' in rejected.message, rejected.message
    assert 'accepted' not in client.kinds()
    truth = [cv.pose_from_msg(t.pose)[0] for t in _messages(log, '/hexapod/platform/pose_truth')]
    assert len(truth) > 1000 and np.abs(np.array(truth) - HOME).max() < 1e-5


def test_computed_torque_beats_pd_tenfold_on_the_fast_circle(graph, tmp_path):
    program = _program(tmp_path, CIRCLE)
    runs = {}
    for mode in ('computed_torque', 'pd'):
        runs[mode] = graph.run(
            program=program,
            duration=3.5,
            without=('guard',),
            layout='composed',
            sets=(f'controller:controller.mode={mode}',),
            name=mode,
        )
    ct, pd = runs['computed_torque'], runs['pd']
    ratio = pd['position_error_rms_m'] / ct['position_error_rms_m']
    assert ratio >= 10.0, (ct['position_error_rms_m'], pd['position_error_rms_m'])
    assert pd['orientation_error_rms_rad'] / ct['orientation_error_rms_rad'] >= 10.0


def test_payload_mismatch_of_20_percent_stays_within_100um(graph):
    # The plant carries 1 kg that the controller's own model believes is 0.8 kg.
    m = graph.run(
        program='demo_program.yaml',
        duration=7.0,
        without=('guard',),
        layout='composed',
        sets=('plant:payload.mass=1.0', 'controller:model.payload_mass=0.8'),
    )
    assert m['position_error_rms_m'] <= 100e-6, m
    assert m['position_error_max_m'] <= 500e-6, m


def test_lockstep_gives_the_same_effort_stream_in_every_layout(graph):
    """Lockstep is deterministic: one process per node, the split (plant | controller stack,
    pinned to a core each) and the composed layout give the same commands, bit for bit."""
    layouts = ('processes', 'split', 'composed')
    logs = []
    for layout in layouts:
        logs.append(
            graph.start(
                program='demo_program.yaml', duration=2.5, layout=layout, name=f'det_{layout}'
            )
        )
        assert graph.wait() == 0, graph.processes.output(graph.current_name)[-3000:]
    streams = []
    for log in logs:
        cmds = _messages(log, '/hexapod/legs/effort_command')
        streams.append({cv.stamp_to_ns(c.header.stamp): tuple(c.effort) for c in cmds})
    a = streams[0]
    assert len(a) >= 2500
    for layout, b in zip(layouts[1:], streams[1:], strict=True):
        assert set(a) == set(b), layout
        differ = [s for s in a if a[s] != b[s]]
        assert not differ, f'{layout}: {len(differ)} commands differ from processes'
    assert max(np.abs(v).max() for v in a.values()) > 1.0  # a real stream, not zeros


def test_killing_the_observer_holds_within_50ms(node_processes, tmp_path, rclpy_context, spin):
    log = tmp_path / 'kill.mcap'
    overrides = write_overrides(
        {
            'trajectory': {'trajectory.program': 'demo_program.yaml'},
            'plant': {
                'timing.duration': 2.5,
                'recording.path': str(log),
                'timing.lockstep_timeout': 0.05,
            },
        }
    )
    common = [
        '--ros-args',
        '-r',
        '__ns:=/hexapod',
        '--params-file',
        str(PARAMS),
        '--params-file',
        str(overrides),
        '-r',
        'platform/reference_safe:=platform/reference',
    ]
    for name in ('dk_observer', 'controller', 'ik', 'trajectory', 'plant'):
        node_processes.start(name, [name, *common])
    probe = rclpy.create_node('probe', context=rclpy_context)
    ex = make_executor('events', context=rclpy_context)
    ex.add_node(probe)
    sim = [0]
    probe.create_subscription(
        Clock, '/clock', lambda m: sim.__setitem__(0, cv.stamp_to_ns(m.clock)), 10
    )
    try:
        assert spin(ex, lambda: sim[0] >= 1_300_000_000, timeout=180), 'the run did not start'
        observer = next(p for n, p, _ in node_processes.procs if n == 'dk_observer')
        os.killpg(observer.pid, signal.SIGKILL)
        plant = next(p for n, p, _ in node_processes.procs if n == 'plant')
        assert spin(ex, lambda: plant.poll() is not None, timeout=120), 'plant did not finish'
        assert plant.returncode == 0, node_processes.output('plant')[-3000:]
    finally:
        ex.shutdown()
        probe.destroy_node()
    estimates = _messages(log, '/hexapod/platform/pose_estimate')
    last_estimate = max(cv.stamp_to_ns(e.header.stamp) for e in estimates)
    statuses = _messages(log, '/hexapod/controller/status')
    holds = [
        int(cv.status_values(s)['stamp_ns'])
        for s in statuses
        if cv.status_values(s).get('mode') == 'hold'
    ]
    assert holds, 'the controller never went to hold'
    delay = (min(holds) - last_estimate) * 1e-9
    assert 0.0 < delay <= 0.050, f'hold {delay * 1e3:.1f} ms after the last estimate'
    g = PRESET.geometry
    truth = _messages(log, '/hexapod/platform/pose_truth')
    after = [t for t in truth if cv.stamp_to_ns(t.header.stamp) >= last_estimate]
    assert len(after) > 500
    for t in truth:
        p, R = cv.pose_from_msg(t.pose)
        rho = leg_lengths(g, p, R)  # independent IK of the true pose
        assert np.all(rho >= g.leg_length_min) and np.all(rho <= g.leg_length_max), rho
    p_end = cv.pose_from_msg(after[-1].pose)[0]
    p_kill = cv.pose_from_msg(after[0].pose)[0]
    assert np.linalg.norm(p_end - p_kill) < 2e-3, 'the held platform drifted'


def test_an_uncertified_estimate_holds_the_legs_and_stops_the_guard(graph):
    """observer.uncertified = hold (the default) through the real graph: a motion bound the
    uniqueness ball cannot hold at 1 kHz (observer.velocity_max 10 m/s, 10 rad/s) makes every
    estimate after the certified start uncertified. The controller holds on the very tick the
    observer withholds, the guard stops, each status says why, and the plant stays in lockstep
    with the platform at rest."""
    m = graph.run(
        program='demo_program.yaml',
        duration=1.0,
        layout='composed',
        sets=('dk_observer:observer.velocity_max=[10.0, 10.0, 10.0, 10.0, 10.0, 10.0]',),
    )
    log = m['log']
    assert m['deadline_misses'] == 0, m
    refused = [
        s
        for s in _messages(log, '/hexapod/observer/status')
        if cv.status_values(s).get('reason') == 'uncertified'
    ]
    assert refused and all(s.level == DiagnosticStatus.ERROR for s in refused)
    first = min(int(cv.status_values(s)['stamp_ns']) for s in refused)
    assert 'estimate not certified' in refused[0].message and 'action: hold' in refused[0].message
    assert m['dk_uncertified'] >= 900 and m['dk_solves'] >= 900, m
    estimates = [cv.stamp_to_ns(e.header.stamp) for e in _messages(
        log, '/hexapod/platform/pose_estimate')]  # fmt: skip
    assert estimates and max(estimates) < first  # only the certified start was published
    holds = [
        s
        for s in _messages(log, '/hexapod/controller/status')
        if cv.status_values(s).get('mode') == 'hold'
    ]
    assert holds and 'estimate not certified' in holds[0].message
    assert min(int(cv.status_values(s)['stamp_ns']) for s in holds) == first
    commands = {
        cv.stamp_to_ns(c.header.stamp) for c in _messages(log, '/hexapod/legs/effort_command')
    }
    assert first in commands  # the withheld tick itself was answered (with the hold)
    stops = [
        st
        for arr in _messages(log, '/hexapod/guard/state')
        for st in arr.status
        if st.name == 'guard' and 'pose estimate refused by the observer' in st.message
    ]
    assert stops and cv.status_values(stops[0])['latched'] == 'True'
    truth = [cv.pose_from_msg(t.pose)[0] for t in _messages(log, '/hexapod/platform/pose_truth')]
    assert len(truth) >= 900 and np.abs(np.array(truth) - HOME).max() < 1e-4


class Client:
    """A user: sends commands over topics, reads trajectory/status."""

    def __init__(self, context):
        self.node = rclpy.create_node('client', namespace='hexapod', context=context)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.sim = 0
        self.statuses = []
        self.node.create_subscription(Clock, '/clock', self._clock, 10)
        self.status_sub = self.node.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QOS
        )
        self.pose_pub = self.node.create_publisher(
            PoseStamped, 'platform/target_pose', COMMAND_QOS
        )
        self.traj_pub = self.node.create_publisher(
            MultiDOFJointTrajectory, 'platform/trajectory', COMMAND_QOS
        )

    def _clock(self, msg):
        self.sim = cv.stamp_to_ns(msg.clock)

    def kinds(self):
        return [cv.status_values(s)['kind'] for s in self.statuses]

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def test_commands_over_topics_are_validated_and_tracked(graph, rclpy_context, spin, tmp_path):
    log = graph.start(duration=4.0, without=('guard',), layout='processes')
    client = Client(rclpy_context)
    try:
        assert spin(
            client.ex,
            lambda: (
                client.sim >= 200_000_000
                and client.pose_pub.get_subscription_count() > 0
                and client.status_sub.get_publisher_count() > 0
            ),  # or a status could be missed
            timeout=180,
        )
        target = HOME + np.array([0.008, -0.006, 0.01])
        R_target = euler_zxz_to_matrix(0.3, 0.12, -0.3)
        bad = PoseStamped()
        bad.header.frame_id = 'world'
        bad.pose.orientation.w = 1.0
        client.pose_pub.publish(bad)
        nan = cv.pose_stamped(target, R_target, 0)
        nan.pose.position.x = float('nan')
        client.pose_pub.publish(nan)
        client.pose_pub.publish(cv.pose_stamped(target, R_target, 0))
        assert spin(client.ex, lambda: client.kinds().count('done') >= 1, timeout=120), (
            client.kinds()
        )
        kinds = client.kinds()
        assert kinds.count('rejected') >= 2 and 'accepted' in kinds, kinds
        rejections = [s.message for s in client.statuses if s.level == DiagnosticStatus.ERROR]
        assert any('frame_id' in r for r in rejections), rejections
        # waypoints: a small square in 1.2 s, back at the target
        traj = MultiDOFJointTrajectory()
        traj.header.frame_id = cv.BASE_FRAME
        traj.joint_names = [cv.PLATFORM_JOINT]
        for i, (dx, dy) in enumerate([(0.004, 0), (0.004, 0.004), (0, 0.004), (0, 0)], start=1):
            pt = MultiDOFJointTrajectoryPoint()
            pt.transforms = [cv.transform_to_msg(target + np.array([dx, dy, 0.0]), R_target)]
            pt.time_from_start = cv.ns_to_duration(i * 300_000_000)
            traj.points.append(pt)
        client.traj_pub.publish(traj)
        assert spin(client.ex, lambda: client.kinds().count('done') >= 2, timeout=120), (
            client.kinds()
        )
        assert graph.wait() == 0, graph.processes.output(graph.current_name)[-4000:]
    finally:
        client.close()
    truth = _messages(log, '/hexapod/platform/pose_truth')
    p, R = cv.pose_from_msg(truth[-1].pose)
    np.testing.assert_allclose(p, target, atol=20e-6)
    q = matrix_to_quaternion(R)
    assert abs(abs(q @ matrix_to_quaternion(R_target)) - 1.0) < 1e-8
    from hexapod_sim.report import compute_metrics

    m = compute_metrics(log)
    assert m['position_error_rms_m'] <= 10e-6, m
