"""The plant as a separate process over DDS (issue 3): it holds under statics holding forces and
moves the right way after a step, bad commands are rejected and the previous one held, silence
engages the brake, and the MCAP holds every message sent and received; killed with SIGKILL alone,
its log writer process still finalises the log; killed with its writer (the process group), the
log loses at most the last chunk and ``recover`` makes it readable by every MCAP reader."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, LOOP_SUB_QOS
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
HOME = PRESET.geometry.home_position
HOLD = ClosedChainModel(PRESET).gravity_forces(HOME, PRESET.geometry.home_rotation)
STEP = 2.0  # N added to every leg after t_step: the platform must accelerate upward


class Probe:
    """Answers each measurement with ``policy(t, lengths, rates) -> forces or None``."""

    def __init__(self, context, policy):
        self.node = rclpy.create_node('probe', namespace='hexapod', context=context)
        self.executor = make_executor('events', context=context)
        self.executor.add_node(self.node)
        self.policy = policy
        self.pub = self.node.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)
        self.received, self.sent, self.truth, self.diagnostics = [], [], {}, []
        self.node.create_subscription(
            JointState, 'legs/joint_states', self.on_joints, LOOP_SUB_QOS
        )
        self.node.create_subscription(
            PoseStamped, 'platform/pose_truth', self.on_truth, LOOP_SUB_QOS
        )
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, COMMAND_QOS
        )

    def on_joints(self, msg):
        self.received.append(msg)
        stamp, lengths, rates, _ = cv.legs_from_joint_state(msg, require_velocity=True)
        command = self.policy(stamp * 1e-9, lengths, rates)
        if command is not None:
            out = (
                command
                if isinstance(command, JointState)
                else cv.joint_state(stamp, effort=command)
            )
            out.header.stamp = msg.header.stamp
            self.pub.publish(out)
            self.sent.append(out)

    def on_truth(self, msg):
        self.truth[cv.stamp_to_ns(msg.header.stamp)] = cv.pose_from_msg(msg.pose)[0]

    def plant_status(self):
        return cv.status_values(self.diagnostics[-1].status[0]) if self.diagnostics else {}

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def _start_plant(node_processes, tmp_path, *extra):
    log = tmp_path / 'plant.mcap'
    node_processes.start(
        'plant',
        [
            'plant',
            '--ros-args',
            '-r',
            '__ns:=/hexapod',
            '-p',
            'use_sim_time:=false',
            '-p',
            f'recording.path:={log}',
            '-p',
            'plant.diagnostics_period:=0.1',
            *extra,
        ],
    )
    return log


def _run_until_exit(probe, node_processes, spin, timeout=120):
    proc = node_processes.procs[0][1]
    spin(probe.executor, lambda: proc.poll() is not None, timeout=timeout)
    assert proc.poll() == 0, node_processes.output('plant')[-3000:]
    spin(probe.executor, lambda: False, timeout=0.3)  # drain


def test_holds_then_moves_up_and_logs_every_message(node_processes, rclpy_context, spin, tmp_path):
    t_step = 1.0
    probe = Probe(rclpy_context, lambda t, *_: HOLD + (STEP if t >= t_step else 0.0))
    try:
        log = _start_plant(
            node_processes, tmp_path, '-p', 'timing.mode:=lockstep', '-p', 'timing.duration:=1.5'
        )
        _run_until_exit(probe, node_processes, spin)
        stamps = sorted(probe.truth)
        z = {s: probe.truth[s][2] for s in stamps}
        drift = max(np.linalg.norm(probe.truth[s] - HOME) for s in stamps if s <= t_step * 1e9)
        assert drift < 1e-6, f'platform drifted {drift:.3g} m under holding forces'
        end = stamps[-1]
        assert z[end] - HOME[2] > 1e-4, f'no upward motion after the step: dz = {z[end] - HOME[2]}'
        xy = np.linalg.norm(probe.truth[end][:2] - HOME[:2])
        assert xy < 0.05 * (z[end] - HOME[2]), 'a symmetric step moved the platform sideways'

        reader = LogReader(log)
        by_topic = {}
        for m in reader.messages():
            by_topic.setdefault(m.topic, []).append(m)
        cmds = {
            cv.stamp_to_ns(d.header.stamp): d
            for d in map(deserialize, by_topic['/hexapod/legs/effort_command'])
        }
        js = {
            cv.stamp_to_ns(d.header.stamp)
            for d in map(deserialize, by_topic['/hexapod/legs/joint_states'])
        }
        sent = {cv.stamp_to_ns(m.header.stamp): m for m in probe.sent}
        assert set(sent) <= set(cmds), (
            f'{len(set(sent) - set(cmds))} sent commands missing from the log'
        )
        for stamp, msg in sent.items():
            np.testing.assert_array_equal(np.asarray(cmds[stamp].effort), np.asarray(msg.effort))
        received = {cv.stamp_to_ns(m.header.stamp) for m in probe.received}
        assert received <= js, f'{len(received - js)} received measurements missing from the log'
        assert len(js) >= 1500
        assert '/clock' in by_topic and '/hexapod/platform/pose_truth' in by_topic
        assert '/diagnostics' in by_topic
        final = deserialize(by_topic['/diagnostics'][-1])
        values = cv.status_values(final.status[0])
        assert int(values['ticks']) >= 1500 and int(values['deadline_misses']) == 0
    finally:
        probe.close()


def test_rejects_bad_commands_and_holds_the_previous_one(
    node_processes, rclpy_context, spin, tmp_path
):
    def policy(t, *_):
        if 0.2 <= t < 0.25:
            bad = cv.joint_state(0, effort=HOLD + 50.0)  # a hard push if it were applied
            if t < 0.22:
                bad.name = ['leg_1', 'leg_2', 'leg_3', 'leg_4', 'leg_5', 'oops']
            elif t < 0.24:
                bad.effort = [math.nan] * 6
            else:
                bad.effort = [1.0] * 5
            return bad
        return HOLD

    probe = Probe(rclpy_context, policy)
    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=lockstep',
            '-p',
            'timing.duration:=0.4',
            '-p',
            'timing.lockstep_timeout:=0.01',
        )
        _run_until_exit(probe, node_processes, spin)
        drift = max(np.linalg.norm(p - HOME) for p in probe.truth.values())
        assert drift < 1e-6, f'a rejected command moved the platform: {drift:.3g} m'
        values = probe.plant_status()
        assert 48 <= int(values['rejected_commands']) <= 51, values
        assert (
            'effort has 5 values' in values['last_rejection']
            or 'effort' in values['last_rejection']
        )
        assert int(values['deadline_misses']) >= 50  # rejected answers are no answers
    finally:
        probe.close()


def test_silence_engages_the_brake_and_commands_release_it(
    node_processes, rclpy_context, spin, tmp_path
):
    probe = Probe(rclpy_context, lambda t, *_: None if 0.1 <= t < 0.3 else HOLD * 0.95)
    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=lockstep',
            '-p',
            'timing.duration:=0.5',
            '-p',
            'timing.lockstep_timeout:=0.005',
            '-p',
            'plant.command_timeout:=0.05',
        )
        _run_until_exit(probe, node_processes, spin)
        out = node_processes.output('plant')
        assert 'brake engaged' in out and 'brake released' in out, out[-2000:]
        # 95 % of the holding force: the platform sinks until the brake holds it, then sinks again.
        t_brake = sorted(s for s in probe.truth if 0.16e9 <= s <= 0.3e9)
        held = [probe.truth[s] for s in t_brake]
        assert np.ptp(np.array(held)[:, 2]) < 1e-12, 'the platform moved while braked'
        assert probe.truth[max(probe.truth)][2] < held[-1][2], 'commands did not release the brake'
    finally:
        probe.close()


def test_realtime_mode_runs_on_the_wall_clock(node_processes, rclpy_context, spin, tmp_path):
    probe = Probe(rclpy_context, lambda t, *_: HOLD)
    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=realtime',
            '-p',
            'timing.duration:=1.0',
            '-p',
            'timing.warmup:=0.1',
        )
        import time

        t0 = time.monotonic()
        _run_until_exit(probe, node_processes, spin)
        wall = time.monotonic() - t0
        values = probe.plant_status()
        assert values['mode'] == 'realtime'
        # the first 0.1 s run in lockstep and are not counted; the other 0.9 s on the wall clock
        assert 890 <= int(values['ticks']) <= 901, values['ticks']
        assert wall > 0.88, f'0.9 s of realtime simulation took {wall:.2f} s of wall time'
        assert float(values['latency_p50_us']) > 0.0
        # Timing quality is measured in bench/, not asserted here (shared, noisy VM).
        assert int(values['deadline_misses']) < int(values['ticks'])
    finally:
        probe.close()


def test_sigkill_loses_only_the_last_chunk_of_the_plant_log(
    node_processes, rclpy_context, spin, tmp_path
):
    """The plant's log writer process writes chunks closed by size or after 1 s of wall time:
    the plant and its writer killed together (SIGKILL to the process group), every message it
    published and every command it received more than a chunk interval before the kill is
    readable."""
    import signal
    import time

    from hexapod_sim.mcap_log import LogTruncatedWarning

    sent_at = {}  # stamp -> wall time the probe answered it

    def policy(t, *_):
        sent_at[round(t * 1e9)] = time.monotonic()
        return HOLD

    probe = Probe(rclpy_context, policy)
    try:
        log = _start_plant(
            node_processes, tmp_path, '-p', 'timing.mode:=realtime', '-p', 'timing.duration:=60.0'
        )
        assert spin(probe.executor, lambda: len(probe.sent) >= 3000, timeout=120)
        killed = time.monotonic()
        node_processes.stop('plant', signal.SIGKILL)
    finally:
        probe.close()
    with pytest.warns(LogTruncatedWarning):
        reader = LogReader(log)
    with reader:
        assert reader.truncated
        commands = [
            cv.stamp_to_ns(deserialize(m).header.stamp)
            for m in reader.messages(topics=['/hexapod/legs/effort_command'])
        ]
        joints = [
            cv.stamp_to_ns(deserialize(m).header.stamp)
            for m in reader.messages(topics=['/hexapod/legs/joint_states'])
        ]
    old = sorted(s for s, t in sent_at.items() if t < killed - 1.5)
    assert len(old) > 500
    assert set(old) <= set(commands), 'a command older than the open chunk was lost'
    # the plant's own messages: everything it published before the commands above (a realtime
    # tick it overslept is simulated but not published, so the probe's receipts are the truth)
    received = {cv.stamp_to_ns(m.header.stamp) for m in probe.received}
    assert {s for s in received if s <= old[-1]} <= set(joints)
    running = [j for j in joints if j > 0]  # tick 0 repeats during the start handshake
    assert running == sorted(set(running))


def test_sigkill_of_the_plant_alone_leaves_a_finalised_complete_log(
    node_processes, rclpy_context, spin, tmp_path
):
    """Killed with SIGKILL, the plant cannot finalise its log; its writer process can: it reads
    the pipe to its end and finalises the file, with every message the plant had handed over."""
    import os
    import signal
    import time

    probe = Probe(rclpy_context, lambda t, *_: HOLD)
    try:
        log = _start_plant(
            node_processes, tmp_path, '-p', 'timing.mode:=realtime', '-p', 'timing.duration:=60.0'
        )
        assert spin(probe.executor, lambda: len(probe.sent) >= 1500, timeout=120)
        plant = next(p for n, p, _ in node_processes.procs if n == 'plant')
        os.kill(plant.pid, signal.SIGKILL)  # the plant alone, not its process group
        plant.wait(timeout=10)
        spin(probe.executor, lambda: False, timeout=0.5)
    finally:
        probe.close()
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:  # the writer finalises after the end of the pipe
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            with LogReader(log) as reader:
                if not reader.truncated:
                    break
        time.sleep(0.2)
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # finalised: no truncation warning
        with LogReader(log) as reader:
            assert not reader.truncated
            joints = [
                cv.stamp_to_ns(deserialize(m).header.stamp)
                for m in reader.messages(topics=['/hexapod/legs/joint_states'])
            ]
    received = sorted({cv.stamp_to_ns(m.header.stamp) for m in probe.received})
    # every measurement the probe got is in the log, but the last ~10 ms the plant still held
    assert set(received[:-20]) <= set(joints)


def test_end_stop_latches_the_brake_until_plant_reset(
    node_processes, rclpy_context, spin, tmp_path
):
    """A probe pushes the platform up into the upper end stop: the limit switch brakes it, the
    fault is an ERROR on /diagnostics and holds whatever the commands say; after plant/reset a
    leg-space PD brings it back home."""
    from std_srvs.srv import Trigger

    g = PRESET.geometry
    rho_home = leg_lengths(g, HOME, g.home_rotation)
    state = {'phase': 'push'}

    def policy(t, lengths, rates):
        if state['phase'] == 'push':
            return HOLD + 200.0
        return HOLD + 2e3 * (rho_home - lengths) - 60.0 * rates  # back home

    probe = Probe(rclpy_context, policy)
    reset = probe.node.create_client(Trigger, 'plant/reset')

    def faulted():
        return 'end stop' in str(probe.plant_status().get('fault', ''))

    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=lockstep',
            '-p',
            'timing.duration:=4.0',
        )
        assert spin(probe.executor, faulted, timeout=60), node_processes.output('plant')[-3000:]
        status = probe.diagnostics[-1].status[0]
        assert status.level == DiagnosticStatus.ERROR, status
        assert probe.plant_status()['brake'] in ('True', True)
        state['phase'] = 'home'  # commands alone must not release the latched brake
        t_fault = cv.stamp_to_ns(probe.diagnostics[-1].header.stamp)
        spin(probe.executor, lambda: max(probe.truth) > t_fault + 0.3e9, timeout=60)
        # (the diagnostic is stamped with the last tick published; the next one is braked)
        held = np.array([p for s, p in sorted(probe.truth.items()) if s > t_fault])
        assert np.ptp(held, axis=0).max() < 1e-12, 'the platform moved while the fault latched'
        assert held[0][2] > HOME[2] + 0.01, 'it should have stopped near the top of its stroke'
        lengths = leg_lengths(g, held[0], g.home_rotation)
        assert (lengths > np.asarray(g.leg_length_max) - 1e-3).any()

        assert reset.wait_for_service(timeout_sec=10)
        future = reset.call_async(Trigger.Request())
        assert spin(probe.executor, future.done, timeout=30)
        assert future.result().success and 'end stop' in future.result().message
        _run_until_exit(probe, node_processes, spin)
        end = probe.truth[max(probe.truth)]
        assert np.linalg.norm(end - HOME) < 1e-3, f'not back home after the reset: {end - HOME}'
        assert not faulted(), probe.plant_status()
    finally:
        probe.close()


class LateProbe(Probe):
    """A probe whose policy may answer an older measurement: ``policy(t, lengths, rates)``
    returns forces (answering this measurement), ``(stamp_ns, forces)`` or None."""

    def on_joints(self, msg):
        self.received.append(msg)
        stamp, lengths, rates, _ = cv.legs_from_joint_state(msg, require_velocity=True)
        command = self.policy(stamp * 1e-9, lengths, rates)
        if command is None:
            return
        answered, forces = command if isinstance(command, tuple) else (stamp, command)
        out = cv.joint_state(answered, effort=forces)
        self.pub.publish(out)
        self.sent.append(out)


def _held(probe, start_ns, end_ns):
    """(n, largest range of any coordinate) of the true positions in [start_ns, end_ns]."""
    held = np.array([p for s, p in sorted(probe.truth.items()) if start_ns <= s <= end_ns])
    return len(held), float(np.ptp(held, axis=0).max()) if len(held) else 0.0


def test_a_late_command_does_not_release_the_brake_of_a_starved_loop(
    node_processes, rclpy_context, spin, tmp_path
):
    """The loop starves (no command for command_timeout: the brake engages); then a command
    comes that answers a measurement from before the brake (computed for the platform in
    motion; here a 150 N push): it is held but does not release the brake, the platform stays
    where the brake stopped it. Commands answering the braked measurements in time release it.
    (Before: the late command released the brake and pushed the platform open-loop until the
    next timeout; on a loaded host the fuzzer drove it into its stops that way.)"""
    seen = {}

    def policy(t, lengths, rates):
        seen[round(t * 1e3)] = t
        if t < 0.2:
            return HOLD
        if t < 0.35:
            return None  # starved
        if t < 0.352:
            return (220_000_000, HOLD + 150.0)  # answers tick 0.220 s, before the brake
        if t < 0.45:
            return None
        return HOLD  # answering in time again

    probe = LateProbe(rclpy_context, policy)
    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=lockstep',
            '-p',
            'timing.duration:=0.7',
            '-p',
            'timing.lockstep_timeout:=0.003',
            '-p',
            'plant.command_timeout:=0.05',
        )
        _run_until_exit(probe, node_processes, spin)
        out = node_processes.output('plant')
        # braked from ~0.25 s (0.05 s after the last command) until the probe answers at 0.45 s
        n, moved = _held(probe, 260_000_000, 450_000_000)
        assert n > 20 and moved < 1e-12, f'the platform moved {moved} m while braked'
        assert 'brake engaged' in out, out[-3000:]
        assert 'brake kept engaged' in out and 'before the brake engaged' in out, out[-3000:]
        assert 'commands resumed: brake released' in out, out[-3000:]
        t_end = max(probe.truth)
        assert np.linalg.norm(probe.truth[t_end] - HOME) < 1e-3, probe.truth[t_end] - HOME
    finally:
        probe.close()


def test_plant_reset_is_refused_while_the_loop_is_starved(
    node_processes, rclpy_context, spin, tmp_path
):
    """An end stop latched (a probe pushed the platform up into it), then the loop starves: the
    fuzzer's situation on a loaded host. plant/reset is refused, saying why and what to do; the
    brake stays on and the platform where it stopped. A command that answers a measurement
    older than plant.release_lag does not make it live either. Once commands answer the braked
    measurements in time, plant/reset clears the fault and a leg PD brings the platform home.
    (Before: every reset released the brake into the silent loop; gravity and the held command
    moved the legs further out, tripping the switch again, hundreds of times.)"""
    from std_srvs.srv import Trigger

    g = PRESET.geometry
    rho_home = leg_lengths(g, HOME, g.home_rotation)
    state = {'phase': 'push', 'late': None}
    last = {}

    def policy(t, lengths, rates):
        last['t'] = t
        if state['phase'] == 'push':
            return HOLD + 200.0
        if state['phase'] == 'silent':
            return None
        if state['phase'] == 'late':  # one command, for a measurement 20 ms old
            state['phase'] = 'silent'
            return (round((t - 0.02) * 1e9 / 1e6) * 1_000_000, HOLD)
        return HOLD + 2e3 * (rho_home - lengths) - 60.0 * rates  # back home

    probe = LateProbe(rclpy_context, policy)
    reset = probe.node.create_client(Trigger, 'plant/reset')

    def faulted():
        return 'end stop' in str(probe.plant_status().get('fault', ''))

    def call_reset():
        assert reset.wait_for_service(timeout_sec=10)
        future = reset.call_async(Trigger.Request())
        assert spin(probe.executor, future.done, timeout=30)
        return future.result()

    try:
        _start_plant(
            node_processes,
            tmp_path,
            '-p',
            'timing.mode:=lockstep',
            '-p',
            'timing.duration:=6.0',
            '-p',
            'timing.lockstep_timeout:=0.003',
        )
        assert spin(probe.executor, faulted, timeout=60), node_processes.output('plant')[-3000:]
        state['phase'] = 'silent'
        t_fault = cv.stamp_to_ns(probe.diagnostics[-1].header.stamp)
        spin(probe.executor, lambda: max(probe.truth) > t_fault + 0.2e9, timeout=60)
        answer = call_reset()
        assert not answer.success, answer.message
        assert 'refused' in answer.message and 'stays latched' in answer.message, answer.message
        assert 'then plant/reset' in answer.message, answer.message
        state['phase'] = 'late'
        spin(probe.executor, lambda: state['phase'] == 'silent', timeout=30)
        answer = call_reset()
        assert not answer.success and 'not keeping up' in answer.message, answer.message
        t_refused = max(probe.truth)
        spin(probe.executor, lambda: max(probe.truth) > t_refused + 0.2e9, timeout=60)
        n, moved = _held(probe, t_fault + 10_000_000, max(probe.truth))
        assert n > 20 and moved < 1e-12, f'the platform moved {moved} m while latched'
        assert faulted(), probe.plant_status()

        state['phase'] = 'home'
        spin(probe.executor, lambda: max(probe.truth) > t_refused + 0.4e9, timeout=60)
        answer = call_reset()
        assert answer.success and 'end stop' in answer.message, answer.message
        _run_until_exit(probe, node_processes, spin)
        end = probe.truth[max(probe.truth)]
        assert np.linalg.norm(end - HOME) < 1e-3, f'not back home after the reset: {end - HOME}'
        assert not faulted(), probe.plant_status()
        out = node_processes.output('plant')
        assert out.count('; latched until plant/reset') == 1, out[-3000:]  # tripped once
    finally:
        probe.close()


def test_recover_rewrites_the_killed_plant_log_for_every_reader(
    node_processes, rclpy_context, spin, tmp_path
):
    """Issue 11, row 9: the plant killed with SIGKILL leaves a log without footer or summary,
    which mcap's indexed reader refuses. The ``recover`` console script rewrites it into a
    finalised log that mcap (CRCs checked), mcap_ros2 and rosbags read, holding what the plant
    recorded before the kill: every command the probe sent up to the last one recovered and
    nothing else, every measurement the probe received up to then, at most the last chunk lost."""
    import signal
    import struct
    import subprocess
    import sys
    import time
    import warnings
    from pathlib import Path

    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    sent_at = {}  # stamp -> wall time the probe answered it

    def policy(t, *_):
        sent_at[round(t * 1e9)] = time.monotonic()
        return HOLD

    probe = Probe(rclpy_context, policy)
    try:
        log = _start_plant(
            node_processes, tmp_path, '-p', 'timing.mode:=realtime', '-p', 'timing.duration:=60.0'
        )
        assert spin(probe.executor, lambda: len(probe.sent) >= 3000, timeout=120)
        killed = time.monotonic()
        node_processes.stop('plant', signal.SIGKILL)
    finally:
        probe.close()
    # mcap's stock reader refuses it: a clean McapError, or (where the cut leaves garbage where
    # it looks for the footer) a record parsed from garbage failing on its first field
    refused = (McapError, UnicodeDecodeError, struct.error, ValueError, EOFError)
    with open(log, 'rb') as f, pytest.raises(refused):
        list(make_reader(f).iter_messages())

    out = tmp_path / 'recovered.mcap'
    run = subprocess.run(
        [str(Path(sys.prefix) / 'bin' / 'recover'), str(log), '-o', str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'summary missing' in run.stderr and f'wrote {out}' in run.stdout

    # exactly what the project's scan of the killed log finds, now through mcap's index
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)  # truncated: the point of the test
        scanned = LogReader(log)
    with scanned:
        want = sorted(
            (m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in scanned.messages()
        )
        topics = {t: (i.type_name, i.offered_qos_profiles) for t, i in scanned.topics.items()}
    assert len(want) > 5000
    with open(out, 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        assert reader.get_summary().statistics.message_count == len(want)
        got, stamps = [], {}
        for _, ch, m, decoded in reader.iter_decoded_messages(log_time_order=False):
            got.append((ch.topic, m.log_time, m.publish_time, m.data))
            if ch.topic in ('/hexapod/legs/effort_command', '/hexapod/legs/joint_states'):
                stamp = decoded.header.stamp
                stamps.setdefault(ch.topic, []).append(stamp.sec * 10**9 + stamp.nanosec)
    assert sorted(got) == want
    with AnyReader([out]) as ar:
        assert ar.message_count == len(want)
        assert {c.topic: c.msgtype for c in ar.connections} == {t: v[0] for t, v in topics.items()}
        assert sum(1 for c, _, raw in ar.messages() if ar.deserialize(raw, c.msgtype)) == len(want)
    with LogReader(out, validate_crcs=True) as r:  # complete now, QoS kept
        assert not r.truncated and not r.warnings
        assert {t: (i.type_name, i.offered_qos_profiles) for t, i in r.topics.items()} == topics

    # a prefix of what was published: the commands exactly, up to the last one recovered
    commands = stamps['/hexapod/legs/effort_command']
    sent = {cv.stamp_to_ns(m.header.stamp) for m in probe.sent}
    assert set(commands) == {s for s in sent if s <= max(commands)}
    received = {cv.stamp_to_ns(m.header.stamp) for m in probe.received}
    joints = stamps['/hexapod/legs/joint_states']
    assert {s for s in received if s <= max(commands)} <= set(joints)
    # ... losing at most the last chunk (64 KiB or 1 s of wall time, plus scheduling slack)
    old = {s for s, t in sent_at.items() if t < killed - 1.5}
    assert len(old) > 500 and old <= set(commands)
