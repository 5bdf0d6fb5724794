"""``ik`` node: platform reference → leg lengths, rates and accelerations.

Subscribes ``platform/reference_safe`` (one-point MultiDOFJointTrajectory; from the guard only,
``ros.sources.SourceGate``: another publisher's are refused and counted), publishes
``legs/reference`` (one-point JointTrajectory, same stamp) and ``ik/status``. A reference whose
legs leave their stroke, or that is malformed, is reported on ``ik/status`` and not passed on.

``legs/reference`` carries what the leg sensors should read (so it compares with
``legs/joint_states``): the lengths |A_i B_i| through the preset's sensor model, (length −
offset) / gain and rate / gain; the same numbers with the nominal model (offsets 0, gains 1). The
stroke check is on the lengths.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.ik_compiled import LegMotion
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros import loop_kernels as lk
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import declare, declare_robot, declare_timing_mode
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, loop_subscription_qos
from hexapod_kinematics.ros.sources import SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher


class InverseKinematicsNode(Node):
    """Thin shell over ``leg_kinematics`` / ``inverse_jacobian`` / ``leg_accelerations``."""

    def __init__(self, **kwargs):
        super().__init__('ik', **kwargs)
        self.preset = declare_robot(self)
        self.loop_qos = loop_subscription_qos(declare_timing_mode(self), reference=True)
        self.geometry = self.preset.geometry
        self.status_period_ns = int(
            1e9
            * declare(
                self, 'ik.status_period', 0.5, 'period of ik/status when all is well, s', 0.0, 60.0
            )
        )
        self.motion = LegMotion(self.geometry)
        self.sensor_model = None if self.geometry.identity_sensors else self.geometry
        self.encoder = cdr.LegsReferenceEncoder(LEG_NAMES)
        g = self.geometry
        ref = cdr.ReferenceEncoder(cv.BASE_FRAME, cv.PLATFORM_JOINT)  # the layout read
        self._motion = np.zeros((3, 6))
        self._kernel_args = (  # ros/loop_kernels.leg_references, fixed once
            ref.const, ref.spans, ref.stamp, ref.transform, ref.velocity, ref.acceleration,
            self.motion.A, self.motion.B,
            np.ascontiguousarray(g.leg_length_min, float),
            np.ascontiguousarray(g.leg_length_max, float),
            np.zeros(3), np.zeros((3, 3)), np.zeros(6), np.zeros(6), self._motion,
            self.encoder.view, self.encoder.stamp, np.array(self.encoder.offsets, np.int64),
        )  # fmt: skip
        self.status = DiagnosticStatus()
        self.last_status_ns = -(1 << 62)
        self.published = 0
        self.log = ThrottledLog(self)
        self.rejected = 0
        self.last_reason = ''
        self.pub = LoopPublisher(self, JointTrajectory, 'legs/reference', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, 'ik/status', COMMAND_QOS)
        sub = self.create_subscription(
            MultiDOFJointTrajectory,
            'platform/reference_safe',
            self.on_reference,
            self.loop_qos,
            raw=True,
        )
        # From the guard only: legs/reference is what the legs should read, in the log and for
        # any joint-space consumer; a rogue reference_safe wrote anything there (and ik/status).
        self.gate = SourceGate(
            self, sub, MultiDOFJointTrajectory, expected=fqn(self.get_namespace(), 'guard')
        )

    def on_reference(self, data: bytes) -> None:
        if not self.gate.admit(data):
            self.log('warning', f'reference refused: {self.gate.reason}')
            return
        if self.sensor_model is not None:  # a calibrated preset: readings from the lengths
            self._on_reference_generic(data)
            return
        code, stamp, leg = lk.leg_references(lk.as_bytes_view(data), *self._kernel_args)
        if code == 0:
            self._passed(stamp, bytes(self.encoder.buf))
        elif code == lk.OUTSIDE:
            self._outside(stamp, leg, self._motion[0])
        else:  # another layout, or refused: the generic path says why
            self._on_reference_generic(data)

    def _on_reference_generic(self, data: bytes) -> None:
        try:
            stamp, p, R, twist, accel = cv.reference_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(0, f'malformed reference: {exc}')
            return
        rho, rates, accelerations = self.motion(p, R, twist, accel)
        g = self.geometry
        outside = np.nonzero((rho < g.leg_length_min) | (rho > g.leg_length_max))[0]
        if outside.size:
            self._outside(stamp, int(outside[0]), rho)
            return
        if self.sensor_model is not None:  # lengths -> sensor readings (calibrated preset)
            rho = self.sensor_model.readings_from_lengths(rho)
            rates = self.sensor_model.readings_from_rates(rates)
            accelerations = self.sensor_model.readings_from_rates(accelerations)
        self._passed(stamp, self.encoder.encode(stamp, rho, rates, accelerations))

    def _outside(self, stamp: int, i: int, rho: np.ndarray) -> None:
        g = self.geometry
        self._reject(
            stamp,
            f'unreachable: leg {i + 1} would be {rho[i]:.6f} m, stroke '
            f'[{g.leg_length_min[i]:.6f}, {g.leg_length_max[i]:.6f}] m',
        )

    def _passed(self, stamp: int, data: bytes) -> None:
        self.pub.publish(data)
        self.published += 1
        if stamp - self.last_status_ns >= self.status_period_ns:
            self._status(stamp, 'OK', 'references passed on')

    def _reject(self, stamp: int, reason: str) -> None:
        self.rejected += 1
        self.last_reason = reason
        self.log('warning', reason)
        self._status(stamp, 'ERROR', reason)

    def _status(self, stamp: int, level: str, message: str) -> None:
        self.last_status_ns = stamp
        cv.diagnostic_status(
            'ik',
            level,
            message,
            {
                'stamp_ns': stamp,
                'published': self.published,
                'rejected': self.rejected,
                'last_rejection': self.last_reason,
                'foreign_refused': self.gate.refused,
                'foreign_publishers': self.gate.foreign_summary(),
            },
            out=self.status,
        )
        self.status_pub.publish(self.status)


def main(args=None) -> int:
    return run_node(InverseKinematicsNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
