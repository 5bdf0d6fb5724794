"""``controller`` node: computed-torque control of the legs (task space, see computed_torque.py).

Inputs, all stamped with plant ticks: ``platform/pose_estimate`` + ``platform/twist_estimate``
(dk_observer), ``platform/reference_safe`` (guard), ``legs/joint_states`` (plant; used by the
watchdog and by ``hold``). Output: ``legs/effort_command`` (JointState effort, N), stamped with
the measurement it answers, and ``controller/status``. ``controller/reset`` (std_srvs/Trigger)
leaves a watchdog hold once the inputs are fresh, without a step: the status asks for the
reference to restart at the measured pose (``resuming``, ``measured_position``,
``measured_orientation``; the trajectory node re-bases on it) and the loop resumes when it has.
Every change of mode is published on ``controller/status`` at once (the trajectory node and the
guard report a hold from it).

Inputs: measurements only from the plant (``ros.sources.SourceGate``) and in stamp order (older
ones, or ones more than ``controller.max_stamp_gap`` ahead, change nothing;
``hexapod_kinematics.stamps``); an estimate is answered only once its measurement has been seen;
a reference stamped more than ``controller.max_stamp_gap`` ahead of the measurements is refused.
A measurement more than ``controller.brake_timeout`` (the plant's ``plant.command_timeout``)
after the tick answered last holds at once: the plant braked meanwhile (``ServoLoop``).
``observer/status`` (dk_observer): an estimate withheld because its certificate refused it
(reason ``uncertified``) holds the legs at once. In realtime, no measurement at all for
``controller.measurement_timeout`` (steady clock, 0.2 s) while the node runs holds too
(``servo_loop.MeasurementSilence``: a cut link to the plant's host, a dead plant; the watchdog
alone runs at measurements and would not see it).

A thin shell: which tick to answer with which inputs, the watchdog and the modes are
``servo_loop.ServoLoop``; the control law is ``computed_torque.ComputedTorqueController``; a
tick seen again gets the same answer again (``hexapod_kinematics.tick_answers``). The loop path
reads and writes CDR bytes (``hexapod_kinematics.ros.cdr``).
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_control.computed_torque import MODES, ComputedTorqueController, Gains, HoldGains
from hexapod_control.servo_loop import Command, MeasurementSilence, ServoLoop
from hexapod_kinematics.dynamics import MODELS, build_model
from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import (
    declare,
    declare_robot,
    declare_tick_period_ns,
    declare_timing_mode,
)
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, loop_subscription_qos
from hexapod_kinematics.ros.sources import GatedInput, SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.rotations import matrix_to_quaternion
from hexapod_kinematics.stamps import AHEAD, OLD, REBASED, StampStream
from hexapod_kinematics.tick_answers import TickAnswers


class ControllerNode(Node):
    """Thin shell over ``ServoLoop`` and ``ComputedTorqueController``."""

    LIVE_PARAMETERS = ('controller.mode',)
    """Changed at run time (``set_parameters``); every other parameter is read at start."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        preset = declare_robot(self)
        self.period_ns = declare_tick_period_ns(self)
        timing_mode = declare_timing_mode(self)
        self.loop_qos = loop_subscription_qos(timing_mode)
        self.reference_qos = loop_subscription_qos(timing_mode, reference=True)
        mode = declare(
            self,
            'controller.mode',
            'computed_torque',
            'control law (changeable at run time)',
            choices=MODES,
            read_only=False,
        )
        model_kind = declare(
            self,
            'controller.model',
            'pinocchio',
            "dynamic model: 'pinocchio' (closed chain) or 'merlet' (book 9.3)",
            choices=MODELS,
        )
        payload_mass = declare(
            self,
            'model.payload_mass',
            float(preset.payload.mass),
            "the controller's own payload mass estimate, kg",
            0.0,
            1e5,
        )
        payload_com = declare(
            self,
            'model.payload_com',
            [float(x) for x in preset.payload.com],
            'payload centre of mass in the platform frame, m',
        )
        self.model = build_model(model_kind, preset, payload_mass, payload_com)
        gains = Gains.critically_damped(
            declare(
                self, 'controller.bandwidth', 20.0, 'closed-loop bandwidth (ζ = 1), Hz', 0.1, 200.0
            ),
            declare(
                self,
                'controller.integral_ratio',
                0.1,
                'K_i = ratio · ω³ (0: no integral)',
                0.0,
                1.0,
            ),
            declare(
                self,
                'controller.integral_limit',
                1e-3,
                'anti-windup bound on ∫e, m·s / rad·s',
                0.0,
                1.0,
            ),
        )
        hold = HoldGains(
            declare(
                self,
                'controller.hold_bandwidth',
                10.0,
                'bandwidth of the leg hold (watchdog, hold mode), Hz',
                0.1,
                100.0,
            )
        )
        force_limit = declare(
            self,
            'controller.force_limit',
            float(preset.actuator.get('force_max', 300.0)),
            'saturation of every leg force, N',
            0.0,
            1e7,
        )
        interval_limit = declare(
            self,
            'controller.interval_limit',
            0.35,
            'most ω·τ (rad), τ = 1.5 Δ - T the delay of answers Δ apart: past the tick the '
            'bandwidths fall as 1/τ, so a loop that answers late gets softer, not unstable',
            1e-3,
            10.0,
        )
        self.law = ComputedTorqueController(
            self.model,
            preset.geometry,
            gains,
            hold,
            force_limit,
            self.period_ns * 1e-9,
            interval_limit,
        )
        estimate_timeout_ns = int(
            1e9
            * declare(
                self,
                'controller.estimate_timeout',
                0.01,
                'estimate older than this → hold, s',
                0.0,
                10.0,
            )
        )
        reference_timeout_ns = int(
            1e9
            * declare(
                self,
                'controller.reference_timeout',
                0.05,
                'reference older than this → hold, s',
                0.0,
                10.0,
            )
        )
        wait = declare(
            self,
            'controller.wait_for_reference',
            'auto',
            "'auto' (wait in lockstep), 'true' or 'false'",
            choices=('auto', 'true', 'false'),
        )
        wait_for_reference = timing_mode == 'lockstep' if wait == 'auto' else wait == 'true'
        self.status_period_ns = int(1e9 * declare(
            self, 'controller.status_period', 0.1, 'period of controller/status, s (sim)',
            0.0, 60.0))  # fmt: skip
        max_gap_ns = int(1e9 * declare(
            self, 'controller.max_stamp_gap', 10.0,
            'a measurement or reference further ahead of the newest measurement is refused, s',
            1e-6, 3600.0))  # fmt: skip
        resume_timeout_ns = int(1e9 * declare(
            self, 'controller.resume_timeout', 1.0,
            'controller/reset: most sim time to wait for the reference at the measured pose, s',
            0.0, 60.0))  # fmt: skip
        following = (
            declare(self, 'controller.max_following_error', 0.01,
                    'computed_torque: a position error beyond this holds until controller/reset '
                    '(a following-error limit), m', 0.0, 1.0),
            declare(self, 'controller.max_following_angle', 0.1,
                    'the same for the orientation error, rad', 0.0, 3.2),
        )  # fmt: skip
        brake_timeout_ns = int(1e9 * declare(
            self, 'controller.brake_timeout', 0.05,
            "the plant's plant.command_timeout: a measurement this long (sim) after the tick "
            'answered last means the plant braked: hold until controller/reset, s (0: off)',
            0.0, 60.0))  # fmt: skip
        self.stream = StampStream(max_gap_ns)

        join_tolerance = (
            declare(
                self,
                'controller.join_position_tolerance',
                1e-3,
                'joining a running loop (a restarted controller) farther than this from the '
                'reference holds until controller/reset, m',
                0.0,
                1.0,
            ),
            declare(
                self,
                'controller.join_orientation_tolerance',
                1e-2,
                'the same for the orientation, rad',
                0.0,
                3.2,
            ),
        )
        self.loop = ServoLoop(
            self.law,
            self.period_ns,
            wait_for_reference,
            estimate_timeout_ns,
            reference_timeout_ns,
            mode,
            join_tolerance=join_tolerance,
            resume_timeout_ns=resume_timeout_ns,
            brake_timeout_ns=brake_timeout_ns,
            max_following_error=following if all(following) else None,
        )
        silence_s = declare(
            self,
            'controller.measurement_timeout',
            0.2,
            'realtime: no measurement for this long while the node runs (steady clock: a cut '
            'link, a dead plant) → hold; 0 = off, s',
            0.0,
            10.0,
        )
        self.silence = None
        if timing_mode == 'realtime' and silence_s > 0:
            period_s = silence_s / 4
            self.silence = MeasurementSilence(int(1e9 * silence_s), int(2e9 * period_s))
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(period_s, self.on_silence_check, clock=steady)
        self.answers = TickAnswers(depth=1)
        self.counts = {
            'commands': 0, 'hold_commands': 0, 'rejected_inputs': 0, 'saturated': 0,
            'foreign_refused': 0,
        }  # fmt: skip
        self.last_status_ns = -(1 << 62)
        self.encoder = cdr.JointStateEncoder(LEG_NAMES, position=False, velocity=False)
        self.status = DiagnosticStatus()
        self.log = ThrottledLog(self)

        self.pub = LoopPublisher(self, JointState, 'legs/effort_command', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, 'controller/status', COMMAND_QOS)
        subs = {}
        for msg_type, topic, callback in (
            (PoseStamped, 'platform/pose_estimate', self.on_pose),
            (TwistStamped, 'platform/twist_estimate', self.on_twist),
            (MultiDOFJointTrajectory, 'platform/reference_safe', self.on_reference),
            (JointState, 'legs/joint_states', self.on_joint_states),
        ):
            qos = self.reference_qos if topic == 'platform/reference_safe' else self.loop_qos
            subs[topic] = (self.create_subscription(msg_type, topic, callback, qos, raw=True),
                           msg_type)  # fmt: skip
        ns = self.get_namespace()
        self.gate = SourceGate(self, *subs['legs/joint_states'], expected=fqn(ns, 'plant'))
        # Every input that drives the legs from one publisher (issue 11, found by the fuzzer: a
        # rogue platform/reference_safe bypassed the guard and drove the platform into its lower
        # stops; a rogue estimate would move it as well): the guard's reference, the observer's
        # estimates. (Without the guard, the trajectory node is the reference's lone publisher.)
        shadow = self.gate.shadow_node
        self.input_gates = {
            topic: SourceGate(self, *subs[topic], expected=fqn(ns, source), shadow_node=shadow)
            for topic, source in (
                ('platform/reference_safe', 'guard'),
                ('platform/pose_estimate', 'dk_observer'),
                ('platform/twist_estimate', 'dk_observer'),
            )
        }
        self._reference_gate = self.input_gates['platform/reference_safe']
        self._pose_gate = self.input_gates['platform/pose_estimate']
        self._twist_gate = self.input_gates['platform/twist_estimate']
        # observer/status holds the loop (a withheld estimate): from dk_observer only (a rogue
        # 'uncertified' status held the legs and halted the trajectory)
        self.observer_status = GatedInput(
            self, DiagnosticStatus, 'observer/status', self.on_observer_status, COMMAND_QOS,
            expected=fqn(ns, 'dk_observer'), log=self.log, shadow_node=shadow,
        )  # fmt: skip
        self.create_service(Trigger, 'controller/reset', self.on_reset)
        self.add_on_set_parameters_callback(self.on_parameters)

    # --- inputs (CDR bytes) --------------------------------------------------------------------

    def on_reference(self, data: bytes) -> None:
        if not self._reference_gate.admit(data):
            self._foreign_input(self._reference_gate)
            return
        try:
            stamp, p, R, twist, accel = cv.reference_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'reference: {exc}')
            return
        newest = self.loop.newest_measurement_ns
        if newest >= 0 and stamp > newest + self.stream.max_gap_ns:
            self._reject(f'reference {self.stream.reason(AHEAD, stamp)}')
            return
        self._send(self.loop.reference(stamp, (p, R, twist, accel)))
        if self.loop.events:  # joining a running loop far from the reference holds here
            self._report_events(stamp)

    def on_pose(self, data: bytes) -> None:
        if not self._pose_gate.admit(data):
            self._foreign_input(self._pose_gate)
            return
        try:
            stamp, _, p, R = cv.pose_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'pose estimate: {exc}')
            return
        self.loop.pose(stamp, p, R)

    def on_twist(self, data: bytes) -> None:
        if not self._twist_gate.admit(data):
            self._foreign_input(self._twist_gate)
            return
        try:
            stamp, _, twist = cv.twist_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'twist estimate: {exc}')
            return
        if self.loop.mode == 'hold':  # the measurement was answered; the estimate shows the
            self.loop.twist(stamp, twist)  # observer alive (the watchdog, controller/reset)
            return
        again = self.answers.recall(stamp)
        if again is not None:  # a repeated tick (the plant's start handshake): the same answer
            self.pub.publish(again)
            return
        self._send(self.loop.twist(stamp, twist))
        if self.loop.events:
            self._report_events(stamp)

    def _foreign_input(self, gate) -> None:
        self.counts['foreign_refused'] += 1
        self.log('warning', f'{gate.topic} refused: {gate.reason}')

    def on_observer_status(self, msg: DiagnosticStatus) -> None:
        """dk_observer withheld an estimate its certificate refused: hold at once."""
        if msg.level != DiagnosticStatus.ERROR:
            return
        values = cv.status_values(msg)
        if values.get('reason') != 'uncertified':
            return
        try:
            stamp = int(values.get('stamp_ns', ''))
        except ValueError:
            self._reject(f'observer/status without a stamp: {msg.message}')
            return
        command = self.loop.estimate_refused(stamp, msg.message)
        if self.loop.events:
            self._report_events(stamp)
        self._send(command)

    def on_joint_states(self, data: bytes) -> None:
        if not self.gate.admit(data):
            self.counts['foreign_refused'] += 1
            self.log('warning', f'measurement refused: {self.gate.reason}')
            return
        try:
            stamp, lengths, rates, _ = cv.legs_from_joint_state_cdr(data, require_velocity=True)
        except cv.MessageError as exc:
            self._reject(f'joint states: {exc}')
            return
        stream = self.stream
        if not stream.advance(stamp):  # not the next tick(s): the stamp policy decides
            verdict = stream.classify(stamp)
            if verdict >= OLD:
                self._reject(f'joint states: {stream.reason(verdict, stamp)}')
                return
            if verdict == REBASED:
                self.get_logger().warning(
                    f'measurement stream moved from {stream.last} ns to {stamp} ns: following it'
                )
                self.loop.restart()
                self.answers.clear()
            stream.commit(stamp)
        if self.silence is not None:
            self.silence.measured(time.monotonic_ns())
        again = self.answers.recall(stamp) if self.loop.mode == 'hold' else None
        if again is not None:
            self.pub.publish(again)  # a repeated tick: the same answer again
            return
        command = self.loop.measurement(stamp, lengths, rates)
        if self.loop.events:
            self._report_events(stamp)
        self._send(command)

    def on_silence_check(self) -> None:
        """Realtime: no measurement for ``controller.measurement_timeout`` holds the legs."""
        self.loop.measurements_stopped(self.silence.update(time.monotonic_ns()))
        if self.loop.events:
            self._report_events(max(self.loop.newest_measurement_ns, 0))

    def _report_events(self, stamp: int) -> None:
        """Mode changes (hold, resuming, resumed) go to the log and to controller/status at
        once."""
        for event in self.loop.events:
            if event.startswith('hold'):
                self.get_logger().error(f'watchdog: holding the legs: {event[6:]}')
            else:
                self.get_logger().info(event)
        self.loop.events.clear()
        self._publish_status(stamp)

    # --- output --------------------------------------------------------------------------------

    def _send(self, command: Command | None) -> None:
        if command is None:
            return
        data = self.encoder.encode(command.stamp, effort=command.tau)
        self.pub.publish(data)
        self.answers.remember(command.stamp, data)
        self.counts['commands'] += 1
        self.counts['hold_commands'] += int(command.hold)
        self.counts['saturated'] += int(self.law.saturated)
        if command.stamp - self.last_status_ns >= self.status_period_ns:
            self._publish_status(command.stamp)

    def _reject(self, reason: str) -> None:
        self.counts['rejected_inputs'] += 1
        self.log('warning', f'rejected input: {reason}')

    def _publish_status(self, stamp: int) -> None:
        loop = self.loop
        level = 'ERROR' if loop.mode == 'hold' and loop.hold_reason else 'OK'
        message = f'hold: {loop.hold_reason}' if level == 'ERROR' else loop.mode
        if loop.resuming:
            level, message = (
                'WARN',
                f'hold: resuming {loop.resuming} once the reference is at the measured pose',
            )
        e = self.law.error
        values = {
            'stamp_ns': stamp, 'mode': loop.mode, 'hold_reason': loop.hold_reason,
            'resuming': bool(loop.resuming), 'resume_id': loop.resumes,
            'saturated': self.law.saturated,
            'answer_interval': loop.interval_ns * 1e-9,
            'bandwidth_scale': self.law.bandwidth_scale,
            'position_error': float(np.linalg.norm(e[:3])),
            'orientation_error': float(np.linalg.norm(e[3:])), **self.counts,
        }  # fmt: skip
        if loop.mode == 'hold':
            pose = loop.resume_pose if loop.resuming else loop.join.newest_pose()
            if pose[0] is not None:
                values['measured_position'] = [float(x) for x in pose[0]]
                values['measured_orientation'] = [float(x) for x in matrix_to_quaternion(pose[1])]
        gates = (self.gate, *self.input_gates.values(), self.observer_status.gate)
        foreign = [g.foreign_summary() for g in gates if g.foreign]
        if foreign:
            values['foreign_publishers'] = '; '.join(foreign)
        cv.diagnostic_status('controller', level, message, values, out=self.status)
        self.status_pub.publish(self.status)
        self.last_status_ns = stamp

    # --- services and parameters ---------------------------------------------------------------

    def on_reset(self, _request, response):
        configured = self.get_parameter('controller.mode').value
        response.success, response.message = self.loop.reset(configured)
        self.loop.events.clear()
        self.get_logger().info(f'controller/reset: {response.message}')
        self._publish_status(max(self.loop.newest_measurement_ns, 0))
        return response

    def on_parameters(self, params):
        for p in params:
            if p.name != 'controller.mode':
                continue
            if p.value not in MODES:
                return SetParametersResult(successful=False, reason=f'mode must be one of {MODES}')
            ok, why = self.loop.set_mode(p.value)
            self.loop.events.clear()
            if not ok:
                return SetParametersResult(
                    successful=False, reason=f'controller.mode: cannot leave the hold: {why}'
                )
            self.get_logger().info(f'controller.mode: {p.value} ({why})')
            self._publish_status(max(self.loop.newest_measurement_ns, 0))
        return SetParametersResult(successful=True)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
