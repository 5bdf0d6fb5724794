"""``dk_observer`` node: measured leg lengths → platform pose and twist (direct kinematics).

Event-driven on ``legs/joint_states``: each measurement is answered by ``platform/pose_estimate``
and ``platform/twist_estimate`` with the measurement's stamp. ``observer/status`` carries the
iterations, residual, certified radius, assembly-mode sign and the reason of any failure; it is
published at ``status_period`` (sim time) and at once on every change of verdict. A measurement
with wrong joint names or sizes, NaN, a stamp older than the last one, or one that is stale
against the node's clock gets a status and no pose; the node keeps running.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hexapod_kinematics import conversions as cv
from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.jacobian import platform_twist
from hexapod_kinematics.nodes.common import (
    COMMAND_QOS,
    LOOP_PUB_QOS,
    LOOP_SUB_QOS,
    declare,
    declare_robot,
    run_node,
)


class DirectKinematicsObserver(Node):
    """Thin shell over ``DirectKinematics``: convert, solve, publish."""

    def __init__(self, **kwargs):
        super().__init__('dk_observer', **kwargs)
        self.preset = declare_robot(self)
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
            ),
            backend=declare(
                self,
                'observer.backend',
                'compiled',
                "'compiled' (numba kernel) or 'numpy' (the reference implementation)",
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
        self.last_stamp = -1
        self.last_status_ns = -(1 << 62)
        self.last_level = ''
        self.window = _Window()
        self.pose_msg = PoseStamped()
        self.twist_msg = TwistStamped()
        self.status_msg = DiagnosticStatus()
        self.pose_pub = self.create_publisher(PoseStamped, 'platform/pose_estimate', LOOP_PUB_QOS)
        self.twist_pub = self.create_publisher(
            TwistStamped, 'platform/twist_estimate', LOOP_PUB_QOS
        )
        self.status_pub = self.create_publisher(DiagnosticStatus, 'observer/status', COMMAND_QOS)
        self.create_subscription(
            JointState, 'legs/joint_states', self.on_joint_states, LOOP_SUB_QOS
        )

    def on_joint_states(self, msg: JointState) -> None:
        try:
            stamp, lengths, rates, _ = cv.legs_from_joint_state(msg, require_velocity=True)
        except cv.MessageError as exc:
            self._fail(cv.stamp_to_ns(msg.header.stamp), 'rejected', f'bad measurement: {exc}')
            return
        if stamp < self.last_stamp:
            self._fail(
                stamp, 'rejected', f'out-of-order stamp {stamp} ns < last {self.last_stamp} ns'
            )
            return
        if self.stale_timeout_ns:
            now = self.get_clock().now().nanoseconds
            if now - stamp > self.stale_timeout_ns:
                self._fail(
                    stamp, 'rejected', f'stale measurement: {(now - stamp) * 1e-9:.3f} s old'
                )
                return
        result = self.solver.solve(lengths)
        if not result.converged:
            self._fail(stamp, result.reason, f'direct kinematics failed: {result.reason}', result)
            return
        self.last_stamp = stamp
        twist = platform_twist(self.preset.geometry, result.position, result.rotation, rates)
        cv.pose_stamped(result.position, result.rotation, stamp, out=self.pose_msg)
        cv.twist_stamped(twist, stamp, out=self.twist_msg)
        self.pose_pub.publish(self.pose_msg)
        self.twist_pub.publish(self.twist_msg)
        self.window.add(result)
        if self.last_level != 'OK' or stamp - self.last_status_ns >= self.status_period_ns:
            self._publish_status(stamp, 'OK', 'converged', result)

    def _fail(self, stamp: int, reason: str, message: str, result=None) -> None:
        self.window.failures += 1
        self.get_logger().warning(message, throttle_duration_sec=1.0)
        self._publish_status(stamp, 'ERROR', message, result, reason)

    def _publish_status(self, stamp, level, message, result=None, reason='converged') -> None:
        w = self.window
        values = {
            'stamp_ns': stamp,
            'converged': level == 'OK',
            'reason': reason,
            'iterations': result.iterations if result is not None else -1,
            'residual': result.residual if result is not None else math.nan,
            'certified_radius': result.certified_radius if result is not None else math.nan,
            'assembly_mode_sign': result.assembly_mode_sign if result is not None else 0,
            'window_solves': w.solves,
            'window_iterations_max': w.iterations_max,
            'window_residual_max': w.residual_max,
            'window_certified_radius_min': w.radius_min,
            'failures': w.failures,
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
        self.reset()

    def reset(self) -> None:
        self.solves = 0
        self.iterations_max = 0
        self.residual_max = 0.0
        self.radius_min = math.inf

    def add(self, result) -> None:
        self.solves += 1
        self.iterations_max = max(self.iterations_max, result.iterations)
        self.residual_max = max(self.residual_max, result.residual)
        if np.isfinite(result.certified_radius):
            self.radius_min = min(self.radius_min, result.certified_radius)


def main(args=None) -> int:
    return run_node(DirectKinematicsObserver, args)


if __name__ == '__main__':
    raise SystemExit(main())
