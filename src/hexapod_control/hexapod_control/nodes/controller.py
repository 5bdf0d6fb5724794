"""``controller`` node: computed-torque control of the legs (task space, see computed_torque.py).

Inputs, all stamped with plant ticks: ``platform/pose_estimate`` + ``platform/twist_estimate``
(dk_observer), ``platform/reference_safe`` (guard), ``legs/joint_states`` (plant; used by the
watchdog and by ``hold``). Output: ``legs/effort_command`` (JointState effort, N), stamped with
the measurement it answers, and ``controller/status``.

Joining by stamp: the command for tick k is computed from the estimate of tick k and the
references of ticks k and k+1 (the force is held over [t_k, t_k+1], so the feed-forward is the
interval's mean acceleration). In lockstep it waits for them, so no result depends on which
process ran first; in realtime it takes the newest reference not after tick k, and only ever
answers the newest estimate (a tick the loop fell behind on is not worth answering).

Watchdog: after the first command, a measurement whose estimate or reference is older than its
timeout switches to ``hold`` (legs held at their measured lengths, no direct kinematics needed);
the hold is latched until ``controller/reset`` (std_srvs/Trigger) while the inputs are fresh.
The loop path reads and writes CDR bytes (hexapod_kinematics.cdr).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_control.computed_torque import MODES, ComputedTorqueController, Gains, HoldGains
from hexapod_kinematics.dynamics import build_model
from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import (
    ConfigError,
    declare,
    declare_robot,
    declare_tick_period_ns,
    describe,
)
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, LOOP_SUB_QOS

BUFFER = 256


class ControllerNode(Node):
    """Thin shell over ``ComputedTorqueController``."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        preset = declare_robot(self)
        self.period_ns = declare_tick_period_ns(self)
        timing_mode = declare(self, 'timing.mode', 'lockstep', "'lockstep' or 'realtime'")
        self.mode = self.declare_parameter(
            'controller.mode', 'computed_torque',
            describe(f'control law, one of {MODES}', read_only=False),
        ).value  # fmt: skip
        if self.mode not in MODES:
            raise ConfigError(f'controller.mode must be one of {MODES}, got {self.mode!r}')
        model_kind = declare(
            self,
            'controller.model',
            'pinocchio',
            "dynamic model: 'pinocchio' (closed chain) or 'merlet' (book 9.3)",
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
        self.core = ComputedTorqueController(
            self.model, preset.geometry, gains, hold, force_limit, self.period_ns * 1e-9
        )
        self.estimate_timeout_ns = int(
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
        self.reference_timeout_ns = int(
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
        )
        self.wait_for_reference = timing_mode == 'lockstep' if wait == 'auto' else wait == 'true'
        self.status_period_ns = int(1e9 * declare(
            self, 'controller.status_period', 0.1, 'period of controller/status, s (sim)',
            0.0, 60.0))  # fmt: skip

        self.poses: OrderedDict[int, tuple] = OrderedDict()
        self.twists: OrderedDict[int, np.ndarray] = OrderedDict()
        self.references: OrderedDict[int, tuple] = OrderedDict()
        self.latest_reference_ns = -1
        self.latest_estimate_ns = -1
        self.last_answered_ns = -1
        self.last_twist_ns = -1  # the stamp of the last twist estimate (a repeat is re-answered)
        self.started = False
        self.hold_reason = ''
        self.measurement = None
        self.counts = {'commands': 0, 'hold_commands': 0, 'rejected_inputs': 0, 'saturated': 0}
        self.last_status_ns = -(1 << 62)
        self.encoder = cdr.JointStateEncoder(LEG_NAMES, position=False, velocity=False)
        self.last_command: bytes | None = None
        self.status = DiagnosticStatus()
        self.log = ThrottledLog(self)

        self.pub = self.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, 'controller/status', COMMAND_QOS)
        for msg_type, topic, callback in (
            (PoseStamped, 'platform/pose_estimate', self.on_pose),
            (TwistStamped, 'platform/twist_estimate', self.on_twist),
            (MultiDOFJointTrajectory, 'platform/reference_safe', self.on_reference),
            (JointState, 'legs/joint_states', self.on_joint_states),
        ):
            self.create_subscription(msg_type, topic, callback, LOOP_SUB_QOS, raw=True)
        self.create_service(Trigger, 'controller/reset', self.on_reset)
        self.add_on_set_parameters_callback(self.on_parameters)

    # --- inputs (CDR bytes) --------------------------------------------------------------------

    def on_reference(self, data: bytes) -> None:
        try:
            stamp, p, R, twist, accel = cv.reference_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'reference: {exc}')
            return
        _put(self.references, stamp, (p, R, twist, accel))
        self.latest_reference_ns = max(self.latest_reference_ns, stamp)
        self._try_answer()

    def on_pose(self, data: bytes) -> None:
        try:
            stamp, _, p, R = cv.pose_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'pose estimate: {exc}')
            return
        _put(self.poses, stamp, (p, R))

    def on_twist(self, data: bytes) -> None:
        try:
            stamp, _, twist = cv.twist_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(f'twist estimate: {exc}')
            return
        repeated = stamp == self.last_twist_ns
        self.last_twist_ns = stamp
        if repeated and stamp == self.last_answered_ns and self.last_command is not None:
            # A repeated tick (the plant's start handshake republishes tick 0 until it is
            # answered): the same answer again, not a new computation.
            self.pub.publish(self.last_command)
            return
        _put(self.twists, stamp, twist)
        if stamp in self.poses:
            self.latest_estimate_ns = max(self.latest_estimate_ns, stamp)
        self._try_answer()

    def on_joint_states(self, data: bytes) -> None:
        try:
            stamp, lengths, rates, _ = cv.legs_from_joint_state_cdr(data, require_velocity=True)
        except cv.MessageError as exc:
            self._reject(f'joint states: {exc}')
            return
        repeated = self.measurement is not None and stamp == self.measurement[0]
        self.measurement = (stamp, lengths, rates)
        if repeated and stamp == self.last_answered_ns and self.mode == 'hold':
            if self.last_command:
                self.pub.publish(self.last_command)  # a repeated tick: the same answer again
            return
        if stamp <= self.last_answered_ns or not (self.started or self.mode == 'hold'):
            return
        if self.mode != 'hold':
            if stamp - self.latest_estimate_ns > self.estimate_timeout_ns:
                age = (stamp - self.latest_estimate_ns) * 1e-9
                self._enter_hold(f'estimate stale ({age:.3f} s)')
            elif stamp - self.latest_reference_ns > self.reference_timeout_ns:
                age = (stamp - self.latest_reference_ns) * 1e-9
                self._enter_hold(f'reference stale ({age:.3f} s)')
        if self.mode == 'hold':
            self._publish(stamp, self.core.hold(lengths, rates), hold=True)

    # --- control -------------------------------------------------------------------------------

    def _try_answer(self) -> None:
        if self.mode == 'hold':
            return
        # The newest estimate that has both parts and is not answered yet.
        ready = [s for s in self.twists if s > self.last_answered_ns and s in self.poses]
        if not ready:
            return
        stamp = ready[-1]
        ref = self._reference_for(stamp)
        following = self.references.get(stamp + self.period_ns)
        if ref is None or (following is None and self.wait_for_reference):
            return  # lockstep: wait for the references of this tick and the next
        p, R = self.poses[stamp]
        twist = self.twists[stamp]
        p_d, R_d, twist_d, accel_d = ref
        if following is not None:
            # The force is held over [t_k, t_k+1]: feed forward the interval's mean acceleration.
            accel_d = 0.5 * (accel_d + following[3])
        if self.mode == 'computed_torque':
            tau = self.core.computed_torque(p, R, twist, p_d, R_d, twist_d, accel_d)
        else:
            tau = self.core.pd(p, R, twist, p_d, R_d, twist_d)
        self.started = True
        self._publish(stamp, tau, hold=False)

    def _reference_for(self, stamp: int):
        ref = self.references.get(stamp)
        if ref is not None or self.wait_for_reference:
            return ref
        older = [s for s in self.references if s <= stamp]
        return self.references[older[-1]] if older else None

    def _enter_hold(self, reason: str) -> None:
        self.mode = 'hold'
        self.hold_reason = reason
        lengths = self.measurement[1]
        pose = self.poses[next(reversed(self.poses))] if self.poses else (None, None)
        self.core.engage_hold(lengths, *pose)
        self.get_logger().error(f'watchdog: holding the legs: {reason}')
        self._publish_status(self.measurement[0])

    def _publish(self, stamp: int, tau: np.ndarray, hold: bool) -> None:
        self.last_command = self.encoder.encode(stamp, effort=tau)
        self.pub.publish(self.last_command)
        self.last_answered_ns = stamp
        self.counts['commands'] += 1
        self.counts['hold_commands'] += int(hold)
        self.counts['saturated'] += int(self.core.saturated)
        for buf in (self.poses, self.twists):
            while buf and next(iter(buf)) <= stamp:
                buf.popitem(last=False)
        while len(self.references) > 1 and next(iter(self.references)) < stamp:
            self.references.popitem(last=False)
        if stamp - self.last_status_ns >= self.status_period_ns:
            self._publish_status(stamp)

    def _reject(self, reason: str) -> None:
        self.counts['rejected_inputs'] += 1
        self.log('warning', f'rejected input: {reason}')

    def _publish_status(self, stamp: int) -> None:
        level = 'ERROR' if self.mode == 'hold' and self.hold_reason else 'OK'
        message = f'hold: {self.hold_reason}' if level == 'ERROR' else self.mode
        e = self.core.error
        values = {
            'stamp_ns': stamp, 'mode': self.mode, 'saturated': self.core.saturated,
            'position_error': float(np.linalg.norm(e[:3])),
            'orientation_error': float(np.linalg.norm(e[3:])), **self.counts,
        }  # fmt: skip
        cv.diagnostic_status('controller', level, message, values, out=self.status)
        self.status_pub.publish(self.status)
        self.last_status_ns = stamp

    # --- services and parameters ---------------------------------------------------------------

    def on_reset(self, _request, response):
        if self.mode != 'hold':
            response.success, response.message = True, f'not holding (mode {self.mode})'
            return response
        m = self.measurement
        fresh = m is not None and (
            m[0] - self.latest_estimate_ns <= self.estimate_timeout_ns
            and m[0] - self.latest_reference_ns <= self.reference_timeout_ns
        )
        if not fresh:
            response.success, response.message = False, f'inputs still stale: {self.hold_reason}'
            return response
        configured = self.get_parameter('controller.mode').value
        self.mode = 'computed_torque' if configured == 'hold' else configured
        self.hold_reason = ''
        self.core.release_hold()
        self.core.reset_integral()
        response.success, response.message = True, f'resumed {self.mode}'
        return response

    def on_parameters(self, params):
        for p in params:
            if p.name != 'controller.mode':
                continue
            if p.value not in MODES:
                return SetParametersResult(successful=False, reason=f'mode must be one of {MODES}')
            if p.value == 'hold':
                if self.measurement is not None:
                    self.core.engage_hold(self.measurement[1])
            else:
                self.core.release_hold()
                self.hold_reason = ''
            self.mode = p.value
        return SetParametersResult(successful=True)


def _put(buf: OrderedDict, stamp: int, value) -> None:
    buf[stamp] = value
    if len(buf) > BUFFER:
        buf.popitem(last=False)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
