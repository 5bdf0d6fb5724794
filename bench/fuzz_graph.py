"""``make fuzz``: a seeded fuzzer against the running graph (issue 11, "Fuzz").

    .venv/bin/python bench/fuzz_graph.py [--per-input 1000] [--seed 1] [--layout composed]
                                         [--mode realtime] [--rate 200] [--only a,b]

It starts the whole graph (``bringup``) on a private ROS domain and sends ``--per-input``
malformed and boundary messages to every input topic and service of it, then checks what a
machine's user needs: no node exited, no end stop was hit (and the true pose never left the
strokes), every command was answered by a status, and afterwards, once every latch is reset,
the platform tracks a valid command. A table and a JSON line (``--json``) report it.

Inputs (what the graph's nodes subscribe or serve):

- commands, each answered on a status topic: ``platform/target_pose`` and ``platform/trajectory``
  (``trajectory/status``: accepted / rejected / superseded), ``guard/validate``
  (``guard/validation``);
- services, each answered by its response: ``trajectory/halt``, ``guard/reset``,
  ``controller/reset``, ``plant/reset``, ``observer/reset``, and every node's
  ``set_parameters``;
- streams, answered by nothing (a rogue publisher on the loop's topics): ``/clock``,
  ``legs/joint_states``, ``legs/effort_command``, ``platform/pose_estimate``,
  ``platform/twist_estimate``, ``platform/reference``, ``platform/reference_safe``, and the
  statuses the loop acts on: ``observer/status`` (an 'uncertified' one holds the controller and
  stops the guard) and ``controller/status`` (a hold halts the trajectory, a resume request
  re-bases its reference at the pose it names).

Messages: typed messages with random fields drawn around valid values and from boundary sets
(0, ±1e300, NaN, ±Inf, the smallest subnormal; stamps 0, now, a tick ahead, 100 s ahead, the
wall clock, negative, nanosec >= 1e9; frames '', 'world', 10,000 characters; joint names
shuffled, missing, repeated; arrays of 0-7 or 1,000 elements; non-unit and zero quaternions;
trajectories of 0 to 25,000 points), a fifth of them as raw bytes (a valid message cut short,
with flipped bytes, or random bytes), and bursts of 2-10 back to back. Commands are sent one
burst at a time, the next once the previous ones are answered (or 5 s passed), so an
unanswered command is a fault of the graph, not of a full queue.

The fuzzer is ``run(...)``; tests/test_fuzz.py runs it at 200 per input in ``make test``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
NS = 1_000_000_000
BOUNDARY = (0.0, -0.0, 1e300, -1e300, float('nan'), float('inf'), -float('inf'), 5e-324, 1e-300)
LEGS = [f'leg_{i}' for i in range(1, 7)]
HOME = np.array([0.0, 0.0, 0.533])
STREAMS = (
    '/clock',
    'legs/joint_states',
    'legs/effort_command',
    'platform/pose_estimate',
    'platform/twist_estimate',
    'platform/reference',
    'platform/reference_safe',
    'observer/status',
    'controller/status',
)
COMMANDS = ('platform/target_pose', 'platform/trajectory', 'guard/validate')
SERVICES = ('trajectory/halt', 'guard/reset', 'controller/reset', 'plant/reset', 'observer/reset')
NODES = ('trajectory', 'guard', 'ik', 'dk_observer', 'controller', 'plant')
PARAMETERS = (
    'controller.mode',
    'controller.bandwidth',
    'timing.rate',
    'timing.mode',
    'trajectory.max_waypoints',
    'robot.preset',
    'use_sim_time',
    'no.such.parameter',
    '',
)
INPUTS = (*COMMANDS, *STREAMS, *SERVICES, 'set_parameters')


class Draw:
    """Random fields: around valid values most of the time, boundary values otherwise."""

    def __init__(self, rng: np.random.Generator, period_ns: int):
        self.rng = rng
        self.period_ns = period_ns
        self.now_ns = 0

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def pick(self, items):
        return items[int(self.rng.integers(len(items)))]

    def number(self, typical: float, spread: float) -> float:
        if self.chance(0.15):
            return float(self.pick(BOUNDARY))
        return float(typical + spread * self.rng.standard_normal())

    def vector(self, typical, spread: float, n: int | None = None) -> list[float]:
        typical = np.broadcast_to(np.asarray(typical, float), (len(typical),))
        if n is None:
            n = len(typical)
            if self.chance(0.1):
                n = int(self.pick((0, 1, n - 1, n + 1, 1000)))
        return [self.number(typical[i % len(typical)], spread) for i in range(n)]

    def stamp_ns(self) -> int:
        k = self.now_ns
        return int(self.pick((
            0, k, k + self.period_ns, k - NS, k + 100 * NS, time.time_ns(), k - self.period_ns,
            int(self.rng.integers(0, 2**62)), 2**31 * NS - 1, -NS,
        )))  # fmt: skip

    def set_stamp(self, stamp) -> None:
        ns = self.stamp_ns()
        if self.chance(0.05):  # out-of-range fields (rclpy refuses some; caught by the caller)
            stamp.sec, stamp.nanosec = (
                int(self.pick((-(2**31), 2**31 - 1))),
                int(self.pick((0, 999_999_999))),
            )
            return
        sec, nanosec = divmod(ns, NS)
        stamp.sec = int(np.clip(sec, -(2**31), 2**31 - 1))
        stamp.nanosec = int(nanosec)

    def frame(self) -> str:
        if self.chance(0.7):
            return 'hexapod_base'
        return str(self.pick(('', 'world', 'hexapod_platform', 'x' * 10_000, 'hexapod_base ',
                              'hexapod_base\n', 'é\u2603')))  # fmt: skip

    def names(self) -> list[str]:
        if self.chance(0.6):
            return list(LEGS)
        choice = int(self.rng.integers(6))
        if choice == 0:
            return list(self.rng.permutation(LEGS))
        if choice == 1:
            return LEGS[:5]
        if choice == 2:
            return [*LEGS, 'leg_7']
        if choice == 3:
            return ['leg_1'] * 6
        if choice == 4:
            return []
        return ['', 'leg_x' * 200, *LEGS[2:]]

    def quaternion(self) -> list[float]:
        if self.chance(0.7):
            q = self.rng.standard_normal(4) * np.array([0.02, 0.02, 0.02, 1.0])
            return (q / np.linalg.norm(q)).tolist()
        return self.pick(([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0001],
                          self.vector([0, 0, 0, 1], 1.0, 4)))  # fmt: skip


# --- messages --------------------------------------------------------------------------------


def _pose(draw: Draw):
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    draw.set_stamp(m.header.stamp)
    m.header.frame_id = draw.frame()
    p = draw.vector(HOME, 0.004, 3)
    q = draw.quaternion()
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = q
    return m


def _twist_stamped(draw: Draw):
    from geometry_msgs.msg import TwistStamped

    m = TwistStamped()
    draw.set_stamp(m.header.stamp)
    m.header.frame_id = draw.frame()
    v = draw.vector([0.0] * 6, 0.01, 6)
    t = m.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = v
    return m


def _trajectory(draw: Draw, one_point: bool = False):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    m = MultiDOFJointTrajectory()
    draw.set_stamp(m.header.stamp)
    m.header.frame_id = draw.frame()
    m.joint_names = ['platform'] if draw.chance(0.8) else draw.pick(([], ['a', 'b'], ['x']))
    n = 1 if one_point and draw.chance(0.8) else int(draw.pick((0, 1, 2, 3, 5, 8, 20, 25_000)))
    if n == 25_000 and not draw.chance(0.2):
        n = 4
    t = 0.0
    step = draw.pick((0.05, 0.2, 0.5, -0.1, 0.0, 1e6))
    with_velocities = draw.chance(0.3)
    for _ in range(n):
        pt = MultiDOFJointTrajectoryPoint()
        tr = Transform()
        if n < 1000:
            x, y, z = draw.vector(HOME, 0.003, 3)
            qx, qy, qz, qw = draw.quaternion()
        else:
            (x, y, z), (qx, qy, qz, qw) = HOME, (0.0, 0.0, 0.0, 1.0)
        tr.translation.x, tr.translation.y, tr.translation.z = x, y, z
        tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = qx, qy, qz, qw
        count = 1 if draw.chance(0.9) else int(draw.pick((0, 2)))
        pt.transforms = [tr] * count
        if with_velocities or (n < 1000 and draw.chance(0.05)):
            tw = Twist()
            if n < 1000:
                v = draw.vector([0.0] * 6, 0.005, 6)
                tw.linear.x, tw.linear.y, tw.linear.z = v[:3]
                tw.angular.x, tw.angular.y, tw.angular.z = v[3:]
            pt.velocities = [tw] * (1 if draw.chance(0.9) else 2)
            if draw.chance(0.3):
                pt.accelerations = [tw]
        t += step if n >= 1000 else draw.pick((step, step, step, 0.0, -0.1))
        sec, nanosec = divmod(round(max(min(t, 2e9), -2e9) * NS), NS)
        pt.time_from_start.sec, pt.time_from_start.nanosec = int(sec), int(nanosec)
        m.points.append(pt)
    return m


def _joint_state(draw: Draw, effort: bool):
    from sensor_msgs.msg import JointState

    m = JointState()
    draw.set_stamp(m.header.stamp)
    m.header.frame_id = draw.frame() if draw.chance(0.2) else ''
    m.name = draw.names()
    n = len(m.name) if draw.chance(0.8) else int(draw.pick((0, 5, 7, 1000)))
    if effort:
        m.effort = draw.vector([20.0] * 6, 2.0, n)
        if draw.chance(0.3):
            m.position = draw.vector([0.53] * 6, 0.005, n)
    else:
        m.position = draw.vector([0.53] * 6, 0.003, n)
        m.velocity = draw.vector([0.0] * 6, 0.01, n if draw.chance(0.8) else 0)
        m.effort = draw.vector([20.0] * 6, 2.0, n) if draw.chance(0.5) else []
    return m


def _clock(draw: Draw):
    from rosgraph_msgs.msg import Clock

    m = Clock()
    draw.set_stamp(m.clock)
    return m


def _status(draw: Draw, node: str):
    """A DiagnosticStatus as dk_observer or the controller would send it, fields fuzzed: the
    ones the loop acts on (reason 'uncertified' at the current tick, mode 'hold', a resume
    request with a measured pose) most of the time."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    m = DiagnosticStatus()
    m.level = bytes([int(draw.pick((0, 1, 2, 2, 2, 3, 255)))])
    m.name = node if draw.chance(0.8) else str(draw.pick(('', 'x' * 5000, 'é\u2603')))
    m.message = str(draw.pick(('converged', 'hold: fuzz', '', 'x' * 10_000)))
    values = {'stamp_ns': str(draw.stamp_ns()) if draw.chance(0.9) else 'abc'}
    if node == 'dk_observer':
        values['reason'] = str(draw.pick(('uncertified', 'uncertified', 'converged', '')))
        values['estimate'] = str(draw.pick(('withheld', 'published', '')))
    else:
        p = draw.vector(HOME, 0.01, 3)
        values.update(
            mode=str(draw.pick(('hold', 'hold', 'computed_torque', 'pd', ''))),
            hold_reason=str(draw.pick(('fuzz', '', 'x' * 1000))),
            resuming=str(draw.pick(('True', 'False', 'true', ''))),
            resume_id=str(draw.pick((int(draw.rng.integers(0, 2**31)), -1, 'abc', ''))),
            measured_position=json.dumps(p) if draw.chance(0.9) else '[1, 2',
            measured_orientation=json.dumps(draw.quaternion()),
        )
    m.values = [KeyValue(key=k, value=v) for k, v in values.items() if draw.chance(0.95)]
    return m


MAKERS = {
    'platform/target_pose': _pose,
    'guard/validate': _pose,
    'platform/pose_estimate': _pose,
    'platform/twist_estimate': _twist_stamped,
    'platform/trajectory': _trajectory,
    'platform/reference': lambda d: _trajectory(d, one_point=True),
    'platform/reference_safe': lambda d: _trajectory(d, one_point=True),
    'legs/joint_states': lambda d: _joint_state(d, effort=False),
    'legs/effort_command': lambda d: _joint_state(d, effort=True),
    '/clock': _clock,
    'observer/status': lambda d: _status(d, 'dk_observer'),
    'controller/status': lambda d: _status(d, 'controller'),
}


def _types():
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    return {
        'platform/target_pose': PoseStamped,
        'guard/validate': PoseStamped,
        'platform/pose_estimate': PoseStamped,
        'platform/twist_estimate': TwistStamped,
        'platform/trajectory': MultiDOFJointTrajectory,
        'platform/reference': MultiDOFJointTrajectory,
        'platform/reference_safe': MultiDOFJointTrajectory,
        'legs/joint_states': JointState,
        'legs/effort_command': JointState,
        '/clock': Clock,
        'observer/status': DiagnosticStatus,
        'controller/status': DiagnosticStatus,
    }


def malformed(draw: Draw, data: bytes) -> bytes:
    """A serialised message broken as a hostile or buggy writer would."""
    rng = draw.rng
    choice = int(rng.integers(4))
    if choice == 0 and len(data) > 4:  # cut short
        return data[: int(rng.integers(4, len(data)))]
    if choice == 1:  # bytes flipped
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(len(b)))] = int(rng.integers(256))
        return bytes(b)
    if choice == 2:  # a valid header, then random bytes
        return b'\x00\x01\x00\x00' + rng.bytes(int(rng.integers(0, 400)))
    return rng.bytes(int(rng.integers(1, 200)))  # anything


# --- the run ---------------------------------------------------------------------------------


class Graph:
    """``bringup`` on a private domain, its output in a file."""

    def __init__(self, env, workdir: Path, layout: str, mode: str, rate: float):
        self.log = workdir / 'graph.mcap'
        self.out = workdir / 'bringup.log'
        argv = [
            str(Path(sys.prefix) / 'bin' / 'bringup'),
            '--layout',
            layout,
            '--set',
            f'*:timing.mode={mode}',
            '--set',
            f'*:timing.rate={rate:g}',
            '--set',
            'plant:timing.duration=0',
            '--set',
            f'plant:recording.path={self.log}',
        ]
        with open(self.out, 'wb') as f:
            self.proc = subprocess.Popen(
                argv, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True
            )

    def output(self) -> str:
        return self.out.read_text(errors='replace')

    def stop(self) -> int:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            return self.proc.wait()


class Observer:
    """The fuzzer's node: publishers for every input, what the graph answers and reports."""

    def __init__(self, context, period_ns: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger

        from hexapod_kinematics.ros.executor import make_executor
        from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS

        self.node = rclpy.create_node('fuzzer', namespace='hexapod', context=context)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.period_ns = period_ns
        self.sim = 0
        self.statuses = []
        self.validations = 0
        self.end_stops = []
        self.faults = []
        self.out_of_stroke = 0
        self.truth = None
        keep_all = QoSProfile(
            history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE
        )
        n = self.node
        # the graph's time from the plant's platform/pose_truth (the fuzzer publishes /clock too)
        self.status_sub = n.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, keep_all
        )
        n.create_subscription(DiagnosticStatus, 'guard/validation', self._validation, keep_all)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, keep_all)
        self.last = {}
        n.create_subscription(
            DiagnosticStatus, 'controller/status', self._remember('controller'), keep_all
        )
        n.create_subscription(DiagnosticArray, 'guard/state', self._guard, 10)
        n.create_subscription(PoseStamped, 'platform/pose_truth', self._truth, 10)
        types = _types()
        self.pubs = {}
        for topic, t in types.items():
            qos = COMMAND_QOS if topic in COMMANDS or topic.endswith('/status') else LOOP_PUB_QOS
            self.pubs[topic] = n.create_publisher(t, topic, qos)
        self.services = {s: n.create_client(Trigger, s) for s in SERVICES}
        from hexapod_kinematics.geometry import load_preset
        from hexapod_kinematics.inverse_kinematics import leg_lengths

        g = load_preset('inria_left_hand').geometry
        self._strokes = (g, leg_lengths)

    def _remember(self, name):
        def store(msg):
            self.last[name] = msg.message

        return store

    def _guard(self, msg):
        if msg.status:
            self.last['guard'] = msg.status[0].message

    def _validation(self, _msg):
        self.validations += 1

    def _diagnostics(self, msg):
        for s in msg.status:
            if s.name != 'plant':
                continue
            values = {kv.key: kv.value for kv in s.values}
            fault = values.get('fault', '')
            if fault:
                self.faults.append(fault)
                if 'end stop' in fault:
                    self.end_stops.append(fault)

    def _truth(self, msg):
        from hexapod_kinematics.rotations import quaternion_to_matrix

        self.sim = max(self.sim, msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
        p = msg.pose.position
        o = msg.pose.orientation
        pos = np.array([p.x, p.y, p.z])
        R = quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))
        g, leg_lengths = self._strokes
        rho = leg_lengths(g, pos, R)
        if np.any(rho < g.leg_length_min) or np.any(rho > g.leg_length_max):
            self.out_of_stroke += 1
        self.truth = pos

    def kinds(self):
        return [{kv.key: kv.value for kv in s.values}.get('kind') for s in self.statuses]

    def answered(self) -> int:
        return sum(k in ('accepted', 'rejected', 'superseded') for k in self.kinds())

    def spin(self, predicate, timeout: float) -> bool:
        from hexapod_kinematics.ros.executor import spin_until

        return spin_until(self.ex, predicate, timeout, period=0.005)

    def call(self, name: str, timeout: float = 10.0):
        from std_srvs.srv import Trigger

        client = self.services[name]
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(Trigger.Request())
        return future.result() if self.spin(future.done, timeout) else None

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def _final_command(
    obs: Observer, target: np.ndarray, attempts: int = 4, answers: list | None = None
) -> tuple[bool, float]:
    """Reset every latch, send a valid target pose, wait until the true pose is there (0.1 mm);
    again (a watchdog may hold on its own on a busy machine) up to ``attempts`` times. The
    resets' answers go to ``answers`` (service, success, message)."""
    from geometry_msgs.msg import PoseStamped

    answers = [] if answers is None else answers

    def reset(name):
        r = obs.call(name)
        answers.append((name, None, 'no answer') if r is None else (name, r.success, r.message))

    obs.spin(lambda: False, 1.0)
    for _ in range(attempts):
        for s in ('observer/reset', 'plant/reset'):
            reset(s)
        obs.spin(lambda: False, 0.3)  # a certified estimate again, then the guard and controller
        for s in ('guard/reset', 'controller/reset'):
            reset(s)
        obs.spin(lambda: False, 0.5)  # the reference restarts at the measured pose
        reset('guard/reset')  # a stop the platform did not follow clears at the measured pose
        obs.spin(lambda: False, 1.0)  # resumed
        pose = PoseStamped()
        pose.header.frame_id = 'hexapod_base'
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = target.tolist()
        pose.pose.orientation.w = 1.0
        before = obs.kinds().count('done')
        obs.pubs['platform/target_pose'].publish(pose)
        obs.spin(lambda b=before: obs.kinds().count('done') > b, 30.0)
        if obs.spin(
            lambda: obs.truth is not None and np.linalg.norm(obs.truth - target) < 1e-4, 10.0
        ):
            return True, float(np.linalg.norm(obs.truth - target))
    error = float(np.linalg.norm(obs.truth - target)) if obs.truth is not None else float('nan')
    return False, error


def _random_parameter(draw: Draw):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    p = Parameter(name=str(draw.pick(PARAMETERS)))
    v = ParameterValue()
    kind = int(draw.rng.integers(6))
    if kind == 0:
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, draw.number(100.0, 1e3)
    elif kind == 1:
        v.type, v.integer_value = (
            ParameterType.PARAMETER_INTEGER,
            int(draw.pick((0, -1, 2**63 - 1, 5))),
        )
    elif kind == 2:
        v.type, v.string_value = (
            ParameterType.PARAMETER_STRING,
            str(draw.pick(('pd', 'hold', 'computed_torque', 'torque', '', 'x' * 5000))),
        )
    elif kind == 3:
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, draw.chance(0.5)
    elif kind == 4:
        v.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        v.double_array_value = draw.vector([1.0] * 6, 1.0)
    else:
        v.type = ParameterType.PARAMETER_NOT_SET
    p.value = v
    return p


def run(
    env: dict,
    per_input: int = 200,
    seed: int = 1,
    layout: str = 'composed',
    mode: str = 'realtime',
    rate: float = 200.0,
    only: tuple[str, ...] = (),
    workdir: Path | None = None,
    log=print,
) -> dict:
    """Fuzz a fresh graph on ``env``'s ROS domain; returns the report (module docstring)."""
    import rclpy
    from rclpy.serialization import serialize_message

    workdir = Path(workdir or tempfile.mkdtemp(prefix='hexapod-fuzz-'))
    rng = np.random.default_rng(seed)
    period_ns = round(1e9 / rate)
    draw = Draw(rng, period_ns)
    inputs = [i for i in INPUTS if not only or i in only]
    report = {'seed': seed, 'per_input': per_input, 'layout': layout, 'mode': mode, 'rate': rate}
    sent = dict.fromkeys(inputs, 0)
    answered = dict.fromkeys(inputs, 0)
    unanswered = dict.fromkeys(inputs, 0)
    refused = dict.fromkeys(inputs, 0)  # publish() refused them: never sent
    graph = Graph(env, workdir, layout, mode, rate)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    obs = None
    t_start = time.monotonic()
    try:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env.get(
            'ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET'
        )
        obs = Observer(context, period_ns)
        if not obs.spin(
            lambda: (
                obs.sim >= 200_000_000
                and obs.pubs['platform/target_pose'].get_subscription_count() > 0
                and obs.status_sub.get_publisher_count() > 0
            ),
            180,
        ):
            raise RuntimeError(f'the graph did not start:\n{graph.output()[-3000:]}')
        log(f'graph running ({layout}, {mode} {rate:g} Hz); fuzzing {len(inputs)} inputs')
        from rcl_interfaces.srv import SetParameters

        param_clients = {
            n: obs.node.create_client(SetParameters, f'/hexapod/{n}/set_parameters') for n in NODES
        }
        order = [i for i in inputs for _ in range(per_input)]
        rng.shuffle(order)
        done = dict.fromkeys(inputs, 0)
        for name in order:
            if done[name] >= per_input:
                continue
            draw.now_ns = obs.sim
            if name in SERVICES:
                done[name] += 1
                sent[name] += 1
                response = obs.call(name, timeout=10.0)
                answered[name] += response is not None
                unanswered[name] += response is None
                continue
            if name == 'set_parameters':
                done[name] += 1
                sent[name] += 1
                client = param_clients[draw.pick(NODES)]
                if not client.wait_for_service(timeout_sec=5.0):
                    unanswered[name] += 1
                    continue
                request = SetParameters.Request(parameters=[_random_parameter(draw)])
                future = client.call_async(request)
                ok = obs.spin(future.done, 10.0)
                answered[name] += ok
                unanswered[name] += not ok
                continue
            burst = 1 if not draw.chance(0.1) else int(rng.integers(2, 11))
            burst = min(burst, per_input - done[name])
            before = obs.answered() if name != 'guard/validate' else obs.validations
            shown = []
            sent_before = sent[name]
            for _ in range(burst):
                try:
                    msg = MAKERS[name](draw)
                    data = serialize_message(msg)
                except Exception:  # a field rclpy refuses to set or serialise: a raw message
                    data = b'\x00\x01\x00\x00' + rng.bytes(int(rng.integers(0, 64)))
                if draw.chance(0.2):
                    data = malformed(draw, data)
                done[name] += 1
                try:
                    obs.pubs[name].publish(data)
                except Exception:  # e.g. Fast DDS refusing bytes it cannot frame: never sent
                    refused[name] += 1
                    continue
                shown.append(data[:120].hex())
                sent[name] += 1
            burst = sent[name] - sent_before  # the ones that went out
            if name in ('platform/target_pose', 'platform/trajectory'):
                ok = obs.spin(lambda b=before, n=burst: obs.answered() >= b + n, 20.0)
                got = min(obs.answered() - before, burst)
                answered[name] += got
                unanswered[name] += burst - got
                if not ok:
                    log(f'{name}: {burst - got} of a burst of {burst} unanswered after 20 s')
                    with open(workdir / 'unanswered.txt', 'a') as f:
                        f.write(f'{name} {len(shown)}: {" | ".join(shown)}\n')
            elif name == 'guard/validate':
                obs.spin(lambda b=before, n=burst: obs.validations >= b + n, 10.0)
                got = min(obs.validations - before, burst)
                answered[name] += got
                unanswered[name] += burst - got
            else:
                obs.spin(lambda: False, 0.002 * burst)
            if graph.proc.poll() is not None:
                break
        report['fuzz_seconds'] = round(time.monotonic() - t_start, 1)
        # afterwards: every latch reset, then a valid command must be tracked
        alive = graph.proc.poll() is None
        target = HOME + np.array([0.003, -0.002, 0.002])
        tracked = False
        error = float('nan')
        final_resets = []
        if alive:
            tracked, error = _final_command(obs, target, answers=final_resets)
        out = graph.output()
        exits = [
            line
            for line in out.splitlines()
            if line.startswith('[bringup]') and ('exited' in line or 'killed' in line)
        ]
        report.update(
            sent=sent,
            refused_by_sender=sum(refused.values()),
            answered=answered,
            unanswered=unanswered,
            messages=sum(sent.values()),
            graph_alive=alive,
            node_exits=len(exits) + (0 if alive else 1),
            exit_lines=exits[:5],
            end_stops=len(obs.end_stops),
            faults=sorted(set(obs.faults))[:5],
            out_of_stroke_samples=obs.out_of_stroke,
            final_command_tracked=tracked,
            final_error_m=error,
            final_resets=[(n, ok, m[:300]) for n, ok, m in final_resets[-8:]],
            tracebacks=out.count('Traceback'),
            last_status={
                'trajectory': obs.statuses[-1].message if obs.statuses else '',
                **obs.last,
            },
        )
    finally:
        if obs is not None:
            obs.close()
        context.try_shutdown()
        rc = graph.stop()
        report['graph_exit_code'] = rc
        report['workdir'] = str(workdir)
    return report


def table(report: dict) -> str:
    rows = ['| input | sent | answered | unanswered |', '|---|---|---|---|']
    for name in report['sent']:
        s, a, u = report['sent'][name], report['answered'][name], report['unanswered'][name]
        shown = '(stream)' if name in STREAMS else str(a)
        rows.append(f'| `{name}` | {s} | {shown} | {u if name not in STREAMS else ""} |')
    rows.append('')
    keys = ('messages', 'refused_by_sender', 'node_exits', 'end_stops', 'out_of_stroke_samples')
    keys += ('tracebacks',)
    keys += ('final_command_tracked', 'final_error_m', 'graph_exit_code', 'fuzz_seconds')
    for key in keys:
        rows.append(f'{key}: {report[key]}')
    if report.get('exit_lines'):
        rows.append('exits: ' + ' / '.join(report['exit_lines']))
    rows.append(f'last statuses: {report.get("last_status")}')
    if report.get('final_resets') and not report['final_command_tracked']:
        rows.append('final resets: ' + ' / '.join(map(str, report['final_resets'])))
    if report.get('faults'):
        rows.append('plant faults: ' + ' / '.join(report['faults']))
    return '\n'.join(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--per-input', type=int, default=1000)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--layout', default='composed', choices=('composed', 'processes', 'split'))
    p.add_argument('--mode', default='realtime', choices=('realtime', 'lockstep'))
    p.add_argument('--rate', type=float, default=200.0)
    p.add_argument('--only', default='', help='comma-separated inputs (default: all)')
    p.add_argument('--json', action='store_true', help='print the report as one JSON line too')
    opts = p.parse_args(argv)
    sys.path.insert(0, str(ROOT / 'src' / 'hexapod_kinematics'))
    from hexapod_kinematics.ros.domain import domain_env, private_domain

    with private_domain() as domain:
        report = run(
            domain_env(domain),
            opts.per_input,
            opts.seed,
            opts.layout,
            opts.mode,
            opts.rate,
            tuple(s for s in opts.only.split(',') if s),
        )
    print(table(report))
    if opts.json:
        print(json.dumps(report, default=str))
    ok = (
        report['node_exits'] == 0
        and report['end_stops'] == 0
        and report['out_of_stroke_samples'] == 0
        and not any(report['unanswered'].values())
        and report['final_command_tracked']
    )
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
