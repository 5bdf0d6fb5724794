"""``guard`` node: the singularity and workspace guard between trajectory and ik.

Subscribes ``platform/reference`` (the trajectory's one-point reference per tick) and
``platform/pose_estimate`` (the measured pose), publishes ``platform/reference_safe`` (the
reference that passed every layer, or the controlled stop the guard substitutes), and
``guard/state`` (DiagnosticArray, transient local: per-layer margins and the verdict, at
``state_period`` and at once on every change of mode or fault).

A reference that violates a layer, or whose own braking would not stay inside every layer, or a
measured pose inside its stop band, starts a controlled stop within the velocity/acceleration
limits (no jump in the reference) and latches the fault; ``guard/reset`` (std_srvs/Trigger) clears
it only once the condition has cleared. ``guard/validate`` (PoseStamped in) answers "would a move
to this pose from the current reference be accepted?" on ``guard/validation`` (DiagnosticStatus),
without moving, like PI's ``VMO?``; each query is answered, in order, by a process of its own
(``ros.offload``: 4-13 ms a query, never on the loop's thread), at most ``MAX_QUERIES`` waiting.

A controller hold (``controller/status``) is reported on ``guard/state`` (``controller``, WARN)
while it lasts: the platform does not follow the reference then. The reference that restarts
at rest at the measured pose when the controller resumes passes the continuity check
(``RuntimeGuard``). ``observer/status``: an estimate the observer withholds because its
certificate refused it (reason ``uncertified``) stops the guard (source
``observer``) until the observer certifies again and ``guard/reset`` is called.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_kinematics.guard import GuardConfig, RuntimeGuard
from hexapod_kinematics.path import PathSample
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.offload import Offload, OffloadError
from hexapod_kinematics.ros.params import (
    declare,
    declare_robot,
    declare_tick_period_ns,
    declare_timing_mode,
)
from hexapod_kinematics.ros.qos import (
    COMMAND_QOS,
    LATCHED_QOS,
    LOOP_PUB_QOS,
    loop_subscription_qos,
)
from hexapod_kinematics.ros.sources import GatedInput, SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.tick_answers import TickAnswers

MAX_QUERIES = 32
"""guard/validate queries waiting for their answer; another one is refused as busy."""


class GuardNode(Node):
    """Thin shell over ``RuntimeGuard`` and ``would_accept``."""

    def __init__(self, **kwargs):
        super().__init__('guard', **kwargs)
        preset = declare_robot(self)
        mode = declare_timing_mode(self)
        self.loop_qos = loop_subscription_qos(mode)
        reference_qos = loop_subscription_qos(mode, reference=True)
        self.config = GuardConfig.from_preset(preset)
        self.period_ns = declare_tick_period_ns(self)
        g = preset.geometry
        self.guard = RuntimeGuard(
            self.config,
            initial=PathSample(g.home_position, g.home_rotation, np.zeros(6), np.zeros(6)),
        )
        self.state_period_ns = int(
            1e9
            * declare(
                self,
                'guard.state_period',
                0.1,
                'period of guard/state, s (sim); also on change',
                0.001,
                60.0,
            )
        )
        self.measured = None  # (stamp, p, R)
        self.estimate_fault = ''  # why the observer refuses its estimate ('' while certified)
        self.last_reference_ns = 0
        self.reference_pose = (g.home_position, g.home_rotation)
        self.last_state_ns = -(1 << 62)
        self.last_signature = None
        self.writer = cv.PoseWriter()
        self.answers = TickAnswers()  # a repeated tick gets the same answer again
        self.passed = 0
        self.log = ThrottledLog(self)
        self.substituted = 0
        self.pub = LoopPublisher(
            self, MultiDOFJointTrajectory, 'platform/reference_safe', LOOP_PUB_QOS
        )
        self.state_pub = self.create_publisher(DiagnosticArray, 'guard/state', LATCHED_QOS)
        self.validation_pub = self.create_publisher(
            DiagnosticStatus, 'guard/validation', COMMAND_QOS
        )
        reference_sub = self.create_subscription(
            MultiDOFJointTrajectory,
            'platform/reference',
            self.on_reference,
            reference_qos,
            raw=True,
        )
        pose_sub = self.create_subscription(
            PoseStamped, 'platform/pose_estimate', self.on_pose, self.loop_qos, raw=True
        )
        # Each input from one publisher (issue 11, found by the fuzzer: a rogue reference
        # stamped a tick back latched 'time runs backwards', and one far ahead moved the guard's
        # time line so that every real reference ran backwards after guard/reset).
        ns = self.get_namespace()
        self.reference_gate = SourceGate(
            self, reference_sub, MultiDOFJointTrajectory, expected=fqn(ns, 'trajectory')
        )
        self.pose_gate = SourceGate(
            self, pose_sub, PoseStamped, expected=fqn(ns, 'dk_observer'),
            shadow_node=self.reference_gate.shadow_node,
        )  # fmt: skip
        # Queries as bytes (a malformed one is answered too), answered by a process of its own
        # (``ros.offload``): a query costs milliseconds, which the loop's thread must not wait.
        self.queries = Offload(
            'hexapod_kinematics.guard.validate:query_handler', preset, name='guard-validate'
        )
        self.queries.start()  # it loads the compiled kernels while the graph starts
        self.create_subscription(
            PoseStamped, 'guard/validate', self.on_validate, COMMAND_QOS, raw=True
        )
        self.controller_hold = ''  # the controller's hold, as its status says
        # The statuses from their nodes only: a rogue 'uncertified' observer/status stopped
        # the guard (a braking reference); controller/status only names a hold in guard/state.
        shadow = self.reference_gate.shadow_node
        self.status_inputs = [
            GatedInput(
                self, DiagnosticStatus, topic, callback, COMMAND_QOS,
                expected=fqn(ns, source), log=self.log, shadow_node=shadow,
            )
            for topic, callback, source in (
                ('controller/status', self.on_controller_status, 'controller'),
                ('observer/status', self.on_observer_status, 'dk_observer'),
            )
        ]  # fmt: skip
        self.create_service(Trigger, 'guard/reset', self.on_reset)

    def on_pose(self, data: bytes) -> None:
        if not self.pose_gate.admit(data):
            self.log('warning', f'pose estimate refused: {self.pose_gate.reason}')
            return
        try:
            stamp, _, p, R = cv.pose_from_cdr(data)
        except cv.MessageError:
            return  # the observer reports its own failures
        self.measured = (stamp, p, R)

    def on_observer_status(self, msg: DiagnosticStatus) -> None:
        values = cv.status_values(msg)
        if msg.level == DiagnosticStatus.ERROR and values.get('reason') == 'uncertified':
            self.estimate_fault = msg.message
        elif values.get('estimate') == 'published':
            self.estimate_fault = ''

    def on_reference(self, data: bytes) -> None:
        if self.queries.in_flight:  # the answers to guard/validate, on the loop's clock
            self._answer_queries()
        if not self.reference_gate.admit(data):
            self.log('warning', f'reference refused: {self.reference_gate.reason}')
            return
        try:
            stamp, p, R, twist, accel = cv.reference_from_cdr(data)
        except cv.MessageError as exc:
            # A malformed reference is an input fault: the guard brakes from the last safe one.
            self.log('error', f'malformed reference: {exc}')
            stamp = self.last_reference_ns + self.period_ns
            nan = np.full(6, np.nan)
            p, R, twist, accel = nan[:3], np.full((3, 3), np.nan), nan, nan
        again = self.answers.recall(stamp)
        if again is not None:  # a repeated tick: the same answer again
            self.pub.publish(again)
            return
        self.last_reference_ns = max(self.last_reference_ns, stamp)
        measured = None
        if self.measured is not None and self.measured[0] <= stamp:
            measured = (self.measured[1], self.measured[2])
        # Most ticks: the reference passes and there is nothing to report (the fast path, the
        # same decision and state as update()); the state's ticks and anything else: update().
        fast = not self.estimate_fault and stamp - self.last_state_ns < self.state_period_ns
        if fast and self.guard.try_pass(stamp * 1e-9, p, R, twist, accel, measured):
            self._send(stamp, p, R, twist, accel)
            self.passed += 1
            return
        safe, state = self.guard.update(
            stamp * 1e-9, PathSample(p, R, twist, accel), measured, self.estimate_fault
        )
        if safe is not None:
            self._send(stamp, safe.position, safe.rotation, safe.twist, safe.acceleration)
            if state.mode == 'passing':
                self.passed += 1
            else:
                self.substituted += 1
        signature = (state.mode, state.latched, state.fault, self.controller_hold)
        if signature != self.last_signature or stamp - self.last_state_ns >= self.state_period_ns:
            if state.fault is not None and signature != self.last_signature:
                self.get_logger().error(f'guard stop: {state.fault.message}')
            self._publish_state(stamp, state)
            self.last_signature = signature

    def on_controller_status(self, msg: DiagnosticStatus) -> None:
        values = cv.status_values(msg)
        hold = ''
        if values.get('mode') == 'hold':
            hold = msg.message or 'hold'
        if hold != self.controller_hold:
            self.controller_hold = hold
            self.last_state_ns = -(1 << 62)  # the next reference publishes guard/state
            if hold:
                self.get_logger().warning(f'controller holds the legs ({hold})')

    def _send(self, stamp: int, p, R, twist, accel) -> None:
        data = self.writer.reference_bytes(stamp, p, R, twist, accel)
        self.pub.publish(data)
        self.answers.remember(stamp, data)
        self.reference_pose = (p, R)

    def _publish_state(self, stamp: int, state) -> None:
        level = 'ERROR' if state.latched else ('WARN' if state.warnings else 'OK')
        message = state.fault.message if state.fault is not None else state.mode
        if self.controller_hold:
            level = 'WARN' if level == 'OK' else level
            message = f'{message}; controller {self.controller_hold}: the platform does not follow'
        summary = cv.diagnostic_status(
            'guard',
            level,
            message,
            {
                'stamp_ns': stamp,
                'mode': state.mode,
                'latched': state.latched,
                'fault_layer': state.fault.layer if state.fault else '',
                'fault_margin': state.fault.margin if state.fault else 0.0,
                'warnings': ','.join(state.warnings),
                'output_ok': state.output_ok,
                'passed': self.passed,
                'substituted': self.substituted,
                'controller': self.controller_hold,
            },
        )
        statuses = [summary]
        if state.report is not None:
            layers = DiagnosticStatus(
                name='guard/layers',
                hardware_id='hexapod',
                level=summary.level,
                message=state.report.describe(),
            )
            layers.values = [KeyValue(key=k, value=v) for k, v in state.report.as_key_values()]
            statuses.append(layers)
        msg = DiagnosticArray()
        cv.ns_to_stamp(stamp, msg.header.stamp)
        msg.status = statuses
        self.state_pub.publish(msg)
        self.last_state_ns = stamp

    def on_validate(self, data: bytes) -> None:
        try:
            _, frame, p, R = cv.pose_from_cdr(data)
        except cv.MessageError as exc:
            self._validation('ERROR', f'rejected: {exc}', {'accepted': False, 'layer': 'input'})
            return
        if self.queries.in_flight >= MAX_QUERIES:
            self._validation(
                'ERROR',
                f'rejected: busy: {self.queries.in_flight} validations waiting; ask again later',
                {'accepted': False, 'layer': 'input'},
            )
            return
        self.queries.submit(None, (p, R, self.reference_pose, frame))
        self._answer_queries()

    def _answer_queries(self) -> None:
        for _, result in self.queries.poll():
            if isinstance(result, OffloadError):
                self._validation(
                    'ERROR', f'rejected: {result.message}', {'accepted': False, 'layer': 'input'}
                )
                continue
            values = {'accepted': result['accepted'], 'layer': result['layer'],
                      'bitmask': result['bitmask']}  # fmt: skip
            self._validation(
                'OK' if result['accepted'] else 'ERROR', result['reason'], values,
                result['key_values'],
            )  # fmt: skip

    def _validation(self, level: str, message: str, values: dict, more=()) -> None:
        status = cv.diagnostic_status('guard/validate', level, message, values)
        status.values += [KeyValue(key=k, value=v) for k, v in more]
        self.validation_pub.publish(status)

    def close(self) -> None:
        """End the validation process (run_graph calls this before destroying the node)."""
        self.queries.close()
        self.pose_gate.close()
        for status in self.status_inputs:
            status.close()
        self.reference_gate.close()

    def on_reset(self, _request, response):
        # The guard's time line is the reference stamps (a tick ahead of the clock).
        response.success, response.message = self.guard.reset(self.last_reference_ns * 1e-9)
        return response


def main(args=None) -> int:
    return run_node(GuardNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
