"""dk_observer as a separate process over DDS: it tracks the leg lengths of a moving pose, and
bad measurements get a status and no pose while the node keeps running (issue 2); its
certificate refuses an estimate that another assembly mode could be (issue 12)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from sensor_msgs.msg import JointState

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, LOOP_SUB_QOS
from hexapod_kinematics.rotations import exp_so3, rotation_angle_between

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
DT = 1e-3


def moving_pose(t: float):
    """A tilted circle with rotation about every axis, inside the left hand's limits."""
    g = PRESET.geometry
    w = 2.0 * math.pi * 1.5
    p = g.home_position + np.array(
        [0.012 * math.cos(w * t), 0.012 * math.sin(w * t), 0.004 * math.sin(2 * w * t)]
    )
    phi = np.array([0.06 * math.sin(w * t), 0.05 * math.cos(w * t), 0.08 * math.sin(0.5 * w * t)])
    return p, exp_so3(phi)


class Probe:
    def __init__(self, context):
        self.node = rclpy.create_node('probe', namespace='hexapod', context=context)
        self.executor = make_executor('events', context=context)
        self.executor.add_node(self.node)
        self.pub = self.node.create_publisher(JointState, 'legs/joint_states', LOOP_PUB_QOS)
        self.poses, self.twists, self.statuses = {}, {}, []
        self.node.create_subscription(
            PoseStamped,
            'platform/pose_estimate',
            lambda m: self.poses.__setitem__(cv.stamp_to_ns(m.header.stamp), m),
            LOOP_SUB_QOS,
        )
        self.node.create_subscription(
            TwistStamped,
            'platform/twist_estimate',
            lambda m: self.twists.__setitem__(cv.stamp_to_ns(m.header.stamp), m),
            LOOP_SUB_QOS,
        )
        self.node.create_subscription(
            DiagnosticStatus, 'observer/status', self.statuses.append, COMMAND_QOS
        )

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def observer(node_processes):
    node_processes.start(
        'dk_observer',
        [
            'dk_observer',
            '--ros-args',
            '-r',
            '__ns:=/hexapod',
            '-p',
            'use_sim_time:=false',
            '-p',
            'observer.stale_timeout:=0.0',
            '-p',
            'observer.status_period:=0.0',
        ],
    )
    return node_processes


def _wait_matched(probe, spin, node_processes):
    ok = spin(
        probe.executor,
        lambda: (
            probe.pub.get_subscription_count() > 0
            and probe.node.count_publishers('platform/pose_estimate') > 0
        ),
        timeout=60,
    )
    node_processes.assert_alive()
    assert ok, 'dk_observer did not come up'


def test_tracks_a_moving_pose_within_1e9(observer, rclpy_context, spin):
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, observer)
        g = PRESET.geometry
        n = 600
        truth = {}
        for k in range(1, n + 1):
            t = k * DT
            p, R = moving_pose(t)
            p2, R2 = moving_pose(t + 1e-6)
            twist = np.concatenate([(p2 - p) / 1e-6, _omega(R, R2, 1e-6)])
            rates = inverse_jacobian(g, p, R) @ twist
            stamp = round(t * 1e9)
            truth[stamp] = (p, R, twist)
            probe.pub.publish(cv.joint_state(stamp, leg_lengths(g, p, R), rates, np.zeros(6)))
            # pace like a plant: one measurement per answer (a bounded wait)
            spin(probe.executor, lambda s=stamp: s in probe.twists, timeout=2.0)
        spin(probe.executor, lambda: len(probe.twists) >= n, timeout=10)
        assert len(probe.poses) == n, f'{len(probe.poses)} of {n} estimates arrived'
        pos_err, rot_err, tw_err = [], [], []
        for stamp, (p, R, twist) in truth.items():
            pe, Re = cv.pose_from_msg(probe.poses[stamp].pose)
            pos_err.append(np.linalg.norm(pe - p))
            rot_err.append(rotation_angle_between(Re, R))
            tw_err.append(np.abs(cv.twist_from_msg(probe.twists[stamp].twist) - twist).max())
        assert max(pos_err) < 1e-9, max(pos_err)
        assert max(rot_err) < 1e-9, max(rot_err)
        assert max(tw_err) < 1e-6, max(tw_err)  # finite-difference truth of the twist
        ok = [s for s in probe.statuses if s.level == DiagnosticStatus.OK]
        assert ok, 'no observer/status received'
        values = cv.status_values(ok[-1])
        assert int(values['iterations']) <= 3
        assert float(values['residual']) <= 1e-12
        assert int(values['assembly_mode_sign']) in (-1, 1)
        assert float(values['certified_radius']) > 0.0
    finally:
        probe.close()


def test_bad_measurements_get_a_status_and_no_pose(observer, rclpy_context, spin):
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, observer)
        g = PRESET.geometry
        rho = leg_lengths(g, g.home_position, g.home_rotation)
        good = cv.joint_state(2_000_000, rho, np.zeros(6), np.zeros(6))
        probe.pub.publish(good)
        assert spin(probe.executor, lambda: 2_000_000 in probe.poses, timeout=10)
        bad = [
            ('joint names', _js(3_000_000, rho, names=['a', 'b', 'c', 'd', 'e', 'f'])),
            ('position has 5 values', _js(4_000_000, rho[:5])),
            ('non-finite', _js(5_000_000, np.r_[rho[:5], math.nan])),
            ('out-of-order', _js(1_000_000, rho)),
        ]
        for reason, msg in bad:
            probe.pub.publish(msg)

            def reported(reason=reason):
                return any(
                    s.level == DiagnosticStatus.ERROR and reason in s.message
                    for s in probe.statuses
                )

            assert spin(probe.executor, reported, timeout=10), (
                reason,
                [s.message for s in probe.statuses],
            )
        assert set(probe.poses) == {2_000_000}, 'a bad measurement produced a pose'
        probe.pub.publish(cv.joint_state(6_000_000, rho, np.zeros(6), np.zeros(6)))
        assert spin(probe.executor, lambda: 6_000_000 in probe.poses, timeout=10), 'node stopped'
        observer.assert_alive()
    finally:
        probe.close()


def test_a_calibrated_sensor_model_turns_readings_into_lengths(
    node_processes, rclpy_context, spin
):
    """geometry.leg_offsets / geometry.sensor_gains (a calibrated preset): the observer reads
    sensor values (length − offset) / gain and solves the direct kinematics on the lengths."""
    offsets = [1e-3, -2e-3, 0.5e-3, 0.0, -1e-3, 1.5e-3]
    gains = [1.0, 1.001, 0.999, 1.0, 1.0005, 0.9995]
    node_processes.start(
        'dk_observer',
        [
            'dk_observer', '--ros-args', '-r', '__ns:=/hexapod',
            '-p', 'observer.stale_timeout:=0.0', '-p', 'observer.status_period:=0.0',
            '-p', f'geometry.leg_offsets:={offsets}', '-p', f'geometry.sensor_gains:={gains}',
        ],
    )  # fmt: skip
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, node_processes)
        g = PRESET.geometry
        for k in range(1, 6):
            p, R = moving_pose(1e-3 * k)
            lengths = leg_lengths(g, p, R)
            readings = (lengths - np.asarray(offsets)) / np.asarray(gains)
            rates = np.full(6, 1e-3)
            stamp = k * 1_000_000
            probe.pub.publish(cv.joint_state(stamp, readings, rates, np.zeros(6)))
            assert spin(probe.executor, lambda s=stamp: s in probe.twists, timeout=10)
            pe, Re = cv.pose_from_msg(probe.poses[stamp].pose)
            assert np.linalg.norm(pe - p) < 1e-9
            assert rotation_angle_between(Re, R) < 1e-9
            # the twist from the leg rates gain * rate
            J = inverse_jacobian(g, pe, Re)
            twist = cv.twist_from_msg(probe.twists[stamp].twist)
            np.testing.assert_allclose(J @ twist, rates * np.asarray(gains), rtol=1e-9)
    finally:
        probe.close()


def _js(stamp, position, names=None):
    msg = cv.joint_state(stamp, position, np.zeros(len(position)), None)
    if names is not None:
        msg.name = names
    return msg


def _omega(R1, R2, dt):
    from hexapod_kinematics.rotations import log_so3

    return log_so3(R2 @ R1.T) / dt


def test_a_measurement_stale_against_sim_time_gets_a_status_and_no_pose(
    node_processes, rclpy_context, spin
):
    """On sim time the observer compares each stamp with /clock: older than stale_timeout is
    refused (a leg-length sample that sat in a queue must not become the pose of 'now')."""
    from rosgraph_msgs.msg import Clock

    node_processes.start(
        'dk_observer',
        [
            'dk_observer',
            '--ros-args',
            '-r',
            '__ns:=/hexapod',
            '-p',
            'use_sim_time:=true',
            '-p',
            'observer.stale_timeout:=0.01',
            '-p',
            'observer.status_period:=0.0',
        ],
    )
    probe = Probe(rclpy_context)
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    try:
        _wait_matched(probe, spin, node_processes)
        assert spin(probe.executor, lambda: clock.get_subscription_count() > 0, timeout=30)
        g = PRESET.geometry
        rho = leg_lengths(g, g.home_position, g.home_rotation)
        now = 5_000_000_000
        # the clock must have reached the node before the measurements it judges
        fresh = now - 5_000_000  # 5 ms old: inside the timeout
        for _ in range(200):
            clock.publish(Clock(clock=cv.ns_to_stamp(now)))
            probe.pub.publish(cv.joint_state(fresh, rho, np.zeros(6), None))
            if spin(probe.executor, lambda: fresh in probe.poses, timeout=0.05):
                break
        assert fresh in probe.poses, [s.message for s in probe.statuses]
        now += 1_000_000_000
        clock.publish(Clock(clock=cv.ns_to_stamp(now)))
        spin(probe.executor, lambda: False, timeout=0.5)
        stale = now - 200_000_000  # newer than the last accepted stamp, but 0.2 s old
        probe.pub.publish(cv.joint_state(stale, rho, np.zeros(6), None))

        def reported():
            return any(
                s.level == DiagnosticStatus.ERROR and 'stale measurement' in s.message
                for s in probe.statuses
            )

        assert spin(probe.executor, reported, timeout=10), [s.message for s in probe.statuses]
        assert stale not in probe.poses
        node_processes.assert_alive()
    finally:
        probe.close()


def test_the_certificate_withholds_what_could_be_another_assembly_mode(
    node_processes, rclpy_context, spin, tmp_path
):
    """A platform turning at its speed limit through the Table 5.1 robot's singularity (torsion
    −π/2 at the home position; a preset whose home pose is 30 mrad from it): plain Newton follows
    the mirror solution into the other assembly mode (computed here), while the observer publishes
    only true poses and withholds the rest with an ERROR status, reason ``uncertified``, that says
    why (the radius against what the motion bound needed)."""
    import yaml

    from hexapod_kinematics.direct_kinematics import DirectKinematics
    from hexapod_kinematics.geometry import find_config_file
    from hexapod_kinematics.rotations import rot_z

    phi_s = -math.pi / 2
    data = yaml.safe_load(find_config_file('robots/inria_left_hand.yaml').read_text())
    data['name'] = 'near_singular'
    data['geometry']['home_orientation_zxz'] = [phi_s + 0.0303, 0.0, 0.0]
    preset_file = tmp_path / 'near_singular.yaml'
    preset_file.write_text(yaml.safe_dump(data))
    node_processes.start(
        'dk_observer',
        [
            'dk_observer', '--ros-args', '-r', '__ns:=/hexapod',
            '-p', 'observer.stale_timeout:=0.0', '-p', 'observer.status_period:=0.0',
            '-p', f'robot.preset:={preset_file}',
        ],
    )  # fmt: skip
    g = PRESET.geometry
    n, rate = 60, 0.6  # rad/s, the preset's per-axis limit
    phi = phi_s + 0.0303 - rate * DT * np.arange(n)
    poses = [(g.home_position, rot_z(x)) for x in phi]
    rho = [leg_lengths(g, p, R) for p, R in poses]
    # What plain Newton would have published: a jump to the mirror solution.
    naive = DirectKinematics(g)
    naive.reset(*poses[0])
    wrong = set()
    for k, r in enumerate(rho):
        assert naive.solve_into(r) == 0
        if rotation_angle_between(naive.out_rotation, poses[k][1]) > 1e-4:
            wrong.add(k)
    assert wrong
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, node_processes)
        stamps = []
        for k, r in enumerate(rho):
            stamp = (k + 1) * 1_000_000
            stamps.append(stamp)
            probe.pub.publish(cv.joint_state(stamp, r, np.zeros(6), np.zeros(6)))

            def answered(s=stamp):
                return s in probe.poses or any(
                    cv.status_values(st).get('stamp_ns') == str(s) for st in probe.statuses
                )

            assert spin(probe.executor, answered, timeout=10), k
        node_processes.assert_alive()
        refused = {}
        for st in probe.statuses:
            values = cv.status_values(st)
            if values.get('reason') == 'uncertified':
                assert st.level == DiagnosticStatus.ERROR
                assert values['certified'] == 'False' and values['estimate'] == 'withheld'
                refused[int(values['stamp_ns'])] = st.message
        assert refused and not (set(refused) & set(probe.poses))
        assert {stamps[k] for k in wrong} <= set(refused), 'a wrong-mode estimate was published'
        for stamp, msg in probe.poses.items():
            p, R = cv.pose_from_msg(msg.pose)
            k = stamps.index(stamp)
            assert rotation_angle_between(R, poses[k][1]) < 1e-7, k
            assert np.abs(p - poses[k][0]).max() < 1e-7, k
        assert len(probe.poses) >= 3  # the far part was certified and published
        message = next(iter(refused.values()))
        assert 'estimate not certified' in message and 'uniqueness radius' in message
        assert 'needed' in message and 'action: hold' in message
    finally:
        probe.close()


def test_after_a_long_loss_observer_reset_certifies_from_the_home_pose(
    observer, rclpy_context, spin
):
    """Samples that stop for 1.2 s leave a motion box (96 mm at 0.08 m/s) no uniqueness ball
    holds: refused, and refused again however often the same lengths come. observer/reset
    (std_srvs/Trigger) certifies afresh by continuation from the home pose."""
    from std_srvs.srv import Trigger

    probe = Probe(rclpy_context)
    client = probe.node.create_client(Trigger, 'observer/reset')
    try:
        _wait_matched(probe, spin, observer)
        g = PRESET.geometry
        p = g.home_position + np.array([0.003, 0.0, 0.0])
        rho = leg_lengths(g, p, np.eye(3))

        def send(stamp):
            probe.pub.publish(cv.joint_state(stamp, rho, np.zeros(6), np.zeros(6)))

            def answered():
                return stamp in probe.poses or any(
                    cv.status_values(st).get('stamp_ns') == str(stamp) for st in probe.statuses
                )

            assert spin(probe.executor, answered, timeout=10), stamp

        send(1_000_000)
        assert 1_000_000 in probe.poses  # the start, from home
        send(1_201_000_000)
        send(1_202_000_000)
        assert not {1_201_000_000, 1_202_000_000} & set(probe.poses)
        values = cv.status_values(probe.statuses[-1])
        assert values['reason'] == 'uncertified' and float(values['motion_bound_dt']) >= 1.2
        assert spin(probe.executor, client.service_is_ready, timeout=10)
        future = client.call_async(Trigger.Request())
        assert spin(probe.executor, future.done, timeout=10)
        assert future.result().success, future.result().message
        send(1_203_000_000)
        assert 1_203_000_000 in probe.poses
        pe, _ = cv.pose_from_msg(probe.poses[1_203_000_000].pose)
        assert np.abs(pe - p).max() < 1e-9
    finally:
        probe.close()


def test_after_a_gap_in_the_samples_the_estimate_is_certified_again_by_continuation(
    observer, rclpy_context, spin
):
    """A moving platform (0.057 m/s, 0.3 rad/s: within the motion bound) whose samples stop for
    60 ms (a stalled host):
    the tracking test alone cannot certify the next one (the motion bound outgrew every ball),
    but nothing is ambiguous, so the observer continues from the last certified pose to the new
    lengths, publishes the true pose with a WARN status (reason ``recertified``) and tracks on;
    no ERROR, no withheld estimate."""
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, observer)
        g = PRESET.geometry
        ticks = [*range(0, 20), *range(80, 90)]  # ms: 60 ms without samples after tick 19
        for k in ticks:
            stamp = (k + 1) * 1_000_000
            p, R = moving_pose(0.5 * k * DT)
            rho = leg_lengths(g, p, R)
            probe.pub.publish(cv.joint_state(stamp, rho, np.zeros(6), np.zeros(6)))

            def answered(s=stamp):
                return s in probe.poses or any(
                    cv.status_values(st).get('stamp_ns') == str(s) for st in probe.statuses
                )

            assert spin(probe.executor, answered, timeout=10), k
        observer.assert_alive()
        for k in ticks:  # every sample answered with its true pose
            msg = probe.poses[(k + 1) * 1_000_000]
            p_est, R_est = cv.pose_from_msg(msg.pose)
            p, R = moving_pose(0.5 * k * DT)
            assert np.abs(p_est - p).max() < 1e-9 and rotation_angle_between(R_est, R) < 1e-9, k
        by_reason = {}
        for st in probe.statuses:
            v = cv.status_values(st)
            by_reason.setdefault(v.get('reason'), []).append((st, v))
        assert 'uncertified' not in by_reason
        (st, v), *_ = by_reason['recertified']
        assert st.level == DiagnosticStatus.WARN and v['stamp_ns'] == str(81 * 1_000_000)
        assert v['estimate'] == 'published' and '61.0 ms before' in st.message
    finally:
        probe.close()


def test_after_a_gap_a_pose_beyond_the_motion_bound_is_still_withheld(
    observer, rclpy_context, spin
):
    """Samples stop for 50 ms, then come back with the lengths of a pose 8 mm away: a true
    solution, which the continuation reaches, but 4 mm is all the platform can move in 50 ms
    (0.08 m/s): not the platform's pose, withheld with an ERROR, and the next consistent sample
    after it is certified again."""
    probe = Probe(rclpy_context)
    try:
        _wait_matched(probe, spin, observer)
        g = PRESET.geometry
        p0 = g.home_position + np.array([0.002, 0.0, 0.0])
        far = g.home_position + np.array([0.010, 0.0, 0.0])
        samples = [(k, p0) for k in range(10)] + [(60, far), (61, p0)]
        for k, p in samples:
            stamp = (k + 1) * 1_000_000
            probe.pub.publish(
                cv.joint_state(stamp, leg_lengths(g, p, np.eye(3)), np.zeros(6), np.zeros(6))
            )

            def answered(s=stamp):
                return s in probe.poses or any(
                    cv.status_values(st).get('stamp_ns') == str(s) for st in probe.statuses
                )

            assert spin(probe.executor, answered, timeout=10), k
        observer.assert_alive()
        assert 61_000_000 not in probe.poses  # the far pose: withheld
        (st,) = [s for s in probe.statuses if cv.status_values(s).get('stamp_ns') == '61000000']
        assert (
            st.level == DiagnosticStatus.ERROR and cv.status_values(st)['reason'] == 'uncertified'
        )
        p_est, _ = cv.pose_from_msg(probe.poses[62_000_000].pose)  # back where it was
        assert np.abs(p_est - p0).max() < 1e-9
    finally:
        probe.close()
