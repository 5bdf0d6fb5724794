"""``dk_observer`` node: measured leg lengths → platform pose and twist (direct kinematics).

Event-driven on ``legs/joint_states``: each measurement is answered by ``platform/pose_estimate``
and ``platform/twist_estimate`` with the measurement's stamp. ``observer/status`` carries the
iterations, residual, certified radius, assembly-mode sign and the reason of any failure; it is
published at ``status_period`` (sim time) and at once on every change of verdict. A measurement
with wrong joint names or sizes, NaN, or one that is stale against the node's clock gets a
status and no pose; the node keeps running.

Stamps (``hexapod_kinematics.stamps.StampStream``): a measurement older than the newest one
solved, or more than ``observer.max_stamp_gap`` ahead of it, is rejected and changes nothing; a
stream that really moved (the plant restarted) is followed again after a few consecutive such
measurements. Source (``ros.sources.SourceGate``): measurements are taken from one publisher, the
plant (the first publisher alone on the topic); another one's (``replay`` into a live graph, a
test tool, a second graph) are refused and named on ``observer/status``.

The readings are sensor values: with a calibrated preset (``geometry.leg_offsets``,
``geometry.sensor_gains``) they become leg lengths gain · reading + offset (rates: gain · rate)
before the direct kinematics; with the nominal ones (0, 1) they are used as they are.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hexapod_kinematics.direct_kinematics import (
    BACKENDS,
    CONVERGED,
    METHODS,
    REASONS,
    DirectKinematics,
)
from hexapod_kinematics.dk_compiled import ERR_NONPOSITIVE
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros import loop_kernels as lk
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import declare, declare_robot, declare_timing_mode
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, loop_subscription_qos
from hexapod_kinematics.ros.sources import SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.stamps import AHEAD, OLD, REBASED, StampStream


class DirectKinematicsObserver(Node):
    """Thin shell over ``DirectKinematics``: convert, solve, publish."""

    def __init__(self, **kwargs):
        super().__init__('dk_observer', **kwargs)
        self.preset = declare_robot(self)
        self.loop_qos = loop_subscription_qos(declare_timing_mode(self))
        self.solver = DirectKinematics(
            self.preset.geometry,
            tolerance=declare(
                self,
                'observer.tolerance',
                1e-12,
                'stop when the max leg-length error is below this, m',
                1e-15,
                1e-3,
            ),
            max_iterations=declare(
                self, 'observer.max_iterations', 12, 'iteration cap per measurement', 1, 200
            ),
            method=declare(
                self,
                'observer.method',
                'quasi_newton',
                "'quasi_newton' (Jacobian kept between refreshes) or 'newton'",
                choices=METHODS,
            ),
            backend=declare(
                self,
                'observer.backend',
                'compiled',
                "'compiled' (numba kernel) or 'numpy' (the reference implementation)",
                choices=BACKENDS,
            ),
            certify=declare(
                self, 'observer.certify', True, 'compute the Kantorovich radius of every estimate'
            ),
        )
        self.stale_timeout_ns = int(
            1e9
            * declare(
                self,
                'observer.stale_timeout',
                0.1,
                'a measurement older than this against the node clock is stale, s (0: off)',
                0.0,
                60.0,
            )
        )
        self.status_period_ns = int(
            1e9
            * declare(
                self,
                'observer.status_period',
                0.01,
                'period of observer/status, s (sim time)',
                0.0,
                60.0,
            )
        )
        max_gap = declare(
            self,
            'observer.max_stamp_gap',
            10.0,
            'a measurement further ahead of the newest one is rejected, s',
            1e-6,
            3600.0,
        )
        g = self.preset.geometry
        self.sensor_model = None if g.identity_sensors else g
        self.lengths = np.zeros(6)
        self.rates = np.zeros(6)
        self._last = np.full(1, -1, dtype=np.int64)  # the last converged stamp (the kernel's)
        self.stream = StampStream(round(max_gap * 1e9), cell=self._last)
        self.max_gap_ns = self.stream.max_gap_ns
        self.last_foreign_status_ns = -(1 << 62)
        self.log = ThrottledLog(self)
        self.last_status_ns = -(1 << 62)
        self.last_level = ''
        self.window = _Window()
        self.writer = cv.PoseWriter()
        self.twist = np.zeros(6)
        # Staleness needs "now": the node's clock when it runs on sim time (/clock), else off.
        self.clocked = bool(self.get_parameter('use_sim_time').value)
        self.status_msg = DiagnosticStatus()
        # The compiled tick (ros/loop_kernels.observe): its arguments, fixed once.
        js, self._pose, self._twist = cv.JS3, self.writer.pose, self.writer.twist
        if self.solver.backend == 'compiled':
            self._observe = lk.observe
            self._observe_args = (
                js.const, js.spans, js.stamp, js.offsets[0], js.offsets[1], self._last,
                self.max_gap_ns, self.solver._buf, self.twist,
                self._pose.view, self._pose.stamp, self._pose.offset,
                self._twist.view, self._twist.stamp, self._twist.offset,
            )  # fmt: skip
        else:  # the numpy reference backend: the generic path
            self.clocked = True
        self.pose_pub = LoopPublisher(self, PoseStamped, 'platform/pose_estimate', LOOP_PUB_QOS)
        self.twist_pub = LoopPublisher(self, TwistStamped, 'platform/twist_estimate', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, 'observer/status', COMMAND_QOS)
        sub = self.create_subscription(
            JointState, 'legs/joint_states', self.on_joint_states, self.loop_qos, raw=True
        )
        self.gate = SourceGate(self, sub, JointState, expected=fqn(self.get_namespace(), 'plant'))

    def on_joint_states(self, data: bytes) -> None:
        if not self.gate.admit(data):
            self._foreign()
            return
        if not self.clocked and self.sensor_model is None:  # the whole tick, one compiled call
            code, stamp = self._observe(lk.as_bytes_view(data), *self._observe_args)
            if code == CONVERGED:
                self.pose_pub.publish(bytes(self._pose.buf))
                self.twist_pub.publish(bytes(self._twist.buf))
                self._converged(stamp)
                return
            if code == lk.OUT_OF_ORDER or code == lk.AHEAD:
                if self.stream.rejected(stamp) == REBASED:
                    self._rebase(stamp)
                    self.on_joint_states(data)
                else:
                    self._fail(stamp, 'rejected', self.stream.reason(
                        OLD if code == lk.OUT_OF_ORDER else AHEAD, stamp))  # fmt: skip
                return
            if code >= 0:  # the solve failed
                self._fail(stamp, REASONS[code], f'direct kinematics failed: {REASONS[code]}')
                return
            if code not in (lk.LAYOUT, lk.NON_FINITE, ERR_NONPOSITIVE):
                self._fail(self.last_stamp, 'rejected', f'bad measurement (code {code})')
                return
        self._observe_generic(data)  # another layout, or why it is refused, or sim time

    def _observe_generic(self, data: bytes) -> None:
        try:
            stamp, lengths, rates, _ = cv.legs_from_joint_state_cdr(data, require_velocity=True)
            if np.any(lengths <= 0.0):
                raise cv.MessageError(f'leg lengths must be > 0 m, got {lengths.tolist()}')
        except cv.MessageError as exc:
            self._fail(self.last_stamp, 'rejected', f'bad measurement: {exc}')
            return
        verdict = self.stream.classify(stamp)
        if verdict == REBASED:
            self._rebase(stamp)
        elif verdict >= OLD:
            self._fail(stamp, 'rejected', self.stream.reason(verdict, stamp))
            return
        if self.stale_timeout_ns and self.clocked:
            now = self.get_clock().now().nanoseconds
            if now - stamp > self.stale_timeout_ns:
                self._fail(
                    stamp, 'rejected', f'stale measurement: {(now - stamp) * 1e-9:.3f} s old'
                )
                return
        if self.sensor_model is not None:  # readings -> lengths |A_i B_i| (calibrated preset)
            lengths = self.sensor_model.lengths_from_readings(lengths, self.lengths)
            rates = self.sensor_model.rates_from_readings(rates, self.rates)
        code = self.solver.solve_into(lengths)
        if code != CONVERGED:
            self._fail(stamp, REASONS[code], f'direct kinematics failed: {REASONS[code]}')
            return
        self.last_stamp = stamp
        self.solver.twist_into(rates, self.twist)
        self.pose_pub.publish(
            self.writer.pose_bytes(stamp, self.solver.out_position, self.solver.out_rotation)
        )
        self.twist_pub.publish(self.writer.twist_bytes(stamp, self.twist))
        self._converged(stamp)

    @property
    def last_stamp(self) -> int:
        """The stamp of the last converged measurement (ns; -1 before the first)."""
        return int(self._last[0])

    @last_stamp.setter
    def last_stamp(self, stamp: int) -> None:
        self._last[0] = stamp

    def _rebase(self, stamp: int) -> None:
        """The measurements moved on (the plant restarted, or stalled longer than the gap):
        follow them from ``stamp``."""
        self.get_logger().warning(
            f'measurement stream moved from {self.last_stamp} ns to {stamp} ns: following it'
        )
        self.last_stamp = -1

    def _foreign(self) -> None:
        """A measurement from another publisher than the plant: refused, reported (at most
        once per status period of the plant's stream)."""
        self.window.foreign += 1
        for event in self.gate.pop_events():
            self.get_logger().info(event)
        self.log('warning', f'measurement refused: {self.gate.reason}')
        last = self.last_stamp
        if last - self.last_foreign_status_ns >= self.status_period_ns or last < 0:
            self.last_foreign_status_ns = last
            self._publish_status(last, 'WARN', f'measurement refused: {self.gate.reason}',
                                 reason='foreign')  # fmt: skip
            self.last_level = 'FOREIGN'  # the next good solve reports OK again

    def _converged(self, stamp: int) -> None:
        self.stream.accepted()
        self.window.add(self.solver)
        if self.last_level != 'OK' or stamp - self.last_status_ns >= self.status_period_ns:
            self._publish_status(stamp, 'OK', 'converged', self.solver)

    def _fail(self, stamp: int, reason: str, message: str, result=None) -> None:
        self.window.failures += 1
        self.log('warning', message)
        self._publish_status(stamp, 'ERROR', message, result, reason)

    def _publish_status(self, stamp, level, message, result=None, reason='converged') -> None:
        w = self.window
        values = {
            'stamp_ns': stamp,
            'converged': level != 'ERROR',
            'reason': reason,
            'iterations': result.out_iterations if result is not None else -1,
            'residual': result.out_residual if result is not None else math.nan,
            'certified_radius': result.out_certified_radius if result is not None else math.nan,
            'assembly_mode_sign': result.out_assembly_mode_sign if result is not None else 0,
            'window_solves': w.solves,
            'window_iterations_max': w.iterations_max,
            'window_residual_max': w.residual_max,
            'window_certified_radius_min': w.radius_min,
            'failures': w.failures,
            'foreign_refused': w.foreign,
            'foreign_publishers': self.gate.foreign_summary(),
        }
        cv.diagnostic_status('dk_observer', level, message, values, out=self.status_msg)
        self.status_pub.publish(self.status_msg)
        self.last_status_ns = stamp
        self.last_level = level
        w.reset()


class _Window:
    """Aggregates between two status messages (a decimated status shows the worst case)."""

    def __init__(self):
        self.failures = 0
        self.foreign = 0
        self.reset()

    def reset(self) -> None:
        self.solves = 0
        self.iterations_max = 0
        self.residual_max = 0.0
        self.radius_min = math.inf

    def add(self, solver) -> None:
        """Fold in the solver's last converged output."""
        out = solver.output
        self.solves += 1
        self.iterations_max = max(self.iterations_max, int(out[12]))
        self.residual_max = max(self.residual_max, float(out[13]))
        if out[15] == out[15]:  # not NaN
            self.radius_min = min(self.radius_min, float(out[15]))


def main(args=None) -> int:
    return run_node(DirectKinematicsObserver, args)


if __name__ == '__main__':
    raise SystemExit(main())
