"""``dk_observer`` node: measured leg lengths → platform pose and twist (direct kinematics).

Event-driven on ``legs/joint_states``: each measurement is answered by ``platform/pose_estimate``
and ``platform/twist_estimate`` with the measurement's stamp. ``observer/status`` carries the
iterations, residual, certified radius, assembly-mode sign, the certificate's verdict and the
reason of any failure; it is published at ``status_period`` (sim time) and at once on every
change of verdict. A measurement with wrong joint names or sizes, NaN, a stamp older than the
last one, or one that is stale against the node's clock gets a status and no pose; the node keeps
running.

Stamps (``hexapod_kinematics.stamps.StampStream``): a measurement older than the newest one
solved, or more than ``observer.max_stamp_gap`` ahead of it, is rejected and changes nothing; a
stream that really moved (the plant restarted) is followed again after a few consecutive such
measurements. Source (``ros.sources.SourceGate``): measurements are taken from one publisher, the
plant (the first publisher alone on the topic); another one's (``replay`` into a live graph, a
test tool, a second graph) are refused and named on ``observer/status``.

The certificate decides (Merlet §4.6.1.3-4, seed L2675; ``hexapod_kinematics.certification``):
an estimate is *certified* when its ball of guaranteed uniqueness contains the last certified pose
plus the largest motion possible since then (``observer.velocity_max`` times the time between
the stamps), so no other assembly mode can be the platform's pose. The first measurement is
certified by continuation from the home pose (``DirectKinematics.start``). What an uncertified
estimate does is ``observer.uncertified``: ``hold`` (default) withholds it (no pose, no twist)
and publishes an ERROR status with reason ``uncertified``, on which the controller holds the
legs and the guard stops; ``publish`` sends it with a WARN status (and tracks on from it).
Refusals go on until an estimate is certified again; ``observer/reset`` (std_srvs/Trigger)
certifies afresh from the start assumption (continuation from the home pose at the next
measurement), the operator's way back after a long loss of samples.

Samples lost to a stalled host (or a respawned observer's first slow ticks) make the motion bound
grow with the time since the last certified pose until no ball holds it, although nothing is
ambiguous. So a refusal after a gap, when at least half of the samples expected since the last
certified one never came (``timing.rate``) and that one is at most ``observer.recertify_gap``
(1 s) old, is certified again by continuation from the last certified pose along the straight
path in leg space to the new lengths (``DirectKinematics.start``, each step certified by its own
uniqueness ball; at most ``RECERTIFY_STEPS``), provided the pose it reaches is within the
motion bound of the last certified one (else the continuation followed another branch than the
platform can have): the start assumption again (the platform did not cross a singularity in the
gap, which the guard's singularity margin keeps it from), published with a WARN status (reason
``recertified``). Refusals while the samples keep coming (an estimate near a singularity, a jump:
what the certificate is for) and after a longer loss (``observer/reset``) are withheld.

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
from std_srvs.srv import Trigger

from hexapod_kinematics.direct_kinematics import (
    BACKENDS,
    CONVERGED,
    METHODS,
    REASONS,
    TRACK_CERTIFIED,
    TRACK_NO_START,
    TRACK_OFF,
    TRACK_REFUSED,
    DirectKinematics,
)
from hexapod_kinematics.dk_compiled import ERR_NONPOSITIVE
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros import loop_kernels as lk
from hexapod_kinematics.ros.executor import run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import (
    ConfigError,
    declare,
    declare_robot,
    declare_tick_period_ns,
    declare_timing_mode,
)
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, loop_subscription_qos
from hexapod_kinematics.ros.sources import SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.rotations import rotation_angle_between
from hexapod_kinematics.stamps import AHEAD, OLD, REBASED, StampStream

RECERTIFY_STEPS = 16
"""The most continuation steps a re-certification takes (~1.3 ms each, on the loop's thread)."""


class DirectKinematicsObserver(Node):
    """Thin shell over ``DirectKinematics``: convert, solve, publish."""

    def __init__(self, **kwargs):
        super().__init__('dk_observer', **kwargs)
        self.preset = declare_robot(self)
        self.loop_qos = loop_subscription_qos(declare_timing_mode(self))
        motion = (self.preset.raw.get('motion') or {}).get('velocity_max')
        velocity_max = declare(
            self,
            'observer.velocity_max',
            [float(x) for x in motion] if motion is not None else [0.0] * 6,
            "the platform's largest speed per axis, x, y, z (m/s), rx, ry, rz (rad/s): the "
            "certificate's motion bound (default: the preset's motion.velocity_max)",
        )
        if len(velocity_max) != 6 or not all(math.isfinite(v) and v >= 0 for v in velocity_max):
            raise ConfigError(f'observer.velocity_max: 6 finite values >= 0, got {velocity_max}')
        length = declare(
            self,
            'observer.certificate_length',
            0.0,
            'metric of the uniqueness ball (dp, s dtheta): s in m/rad (0: chosen at the home '
            'pose for observer.velocity_max)',
            0.0,
            100.0,
        )
        self.period_ns = declare_tick_period_ns(self)
        self.refused_since = 0  # estimates refused since the last certified one
        self.recertify_gap_ns = int(
            1e9
            * declare(
                self,
                'observer.recertify_gap',
                1.0,
                'after a gap in the samples, a refused estimate at most this long after the last '
                'certified one is certified again by continuation from it, s (0: never)',
                0.0,
                10.0,
            )
        )
        self.uncertified = declare(
            self,
            'observer.uncertified',
            'hold',
            "an estimate the certificate refuses: 'hold' (withheld; the controller holds, the "
            "guard stops) or 'publish' (sent with a WARN status)",
            choices=('hold', 'publish'),
        )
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
                self,
                'observer.certify',
                True,
                'certify every estimate (Kantorovich radii and the tracking test; false: off)',
            ),
            velocity_max=velocity_max,
            certificate_length=length if length > 0.0 else None,
            accept_uncertified=self.uncertified == 'publish',
        )
        if motion is None and self.solver.settings['certify'] and not any(velocity_max):
            raise ConfigError(
                'observer.velocity_max: the preset has no motion.velocity_max; give the bound'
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
        # The kernel's stamps: [0] the last solved measurement (the StampStream's cell: the
        # stream's newest accepted stamp), [1] the last certified one (ns).
        self._last = np.full(2, -1, dtype=np.int64)
        self.stream = StampStream(round(max_gap * 1e9), cell=self._last)
        self.max_gap_ns = self.stream.max_gap_ns
        self.last_foreign_status_ns = -(1 << 62)
        self.tracked = self.solver.tracking_configured
        self.log = ThrottledLog(self)
        self.last_status_ns = -(1 << 62)
        self.last_level = ''
        self.last_reason = ''
        self.start_failed = ''  # why the certified start failed (latched until observer/reset)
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
        self.create_service(Trigger, 'observer/reset', self.on_reset)

    def on_joint_states(self, data: bytes) -> None:
        if not self.gate.admit(data):
            self._foreign()
            return
        if not self.clocked and self.sensor_model is None:  # the whole tick, one compiled call
            code, stamp = self._observe(lk.as_bytes_view(data), *self._observe_args)
            if code == CONVERGED or code == lk.UNCERTIFIED_KEPT:
                self.pose_pub.publish(bytes(self._pose.buf))
                self.twist_pub.publish(bytes(self._twist.buf))
                self._converged(stamp)
                return
            if code == lk.UNCERTIFIED:
                if self._recertifiable(stamp):  # decode, and certify again by continuation
                    self._observe_generic(data)
                else:
                    self._refused(stamp)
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
            if code not in (lk.LAYOUT, lk.NON_FINITE, ERR_NONPOSITIVE, lk.NO_START):
                self._fail(self.last_stamp, 'rejected', f'bad measurement (code {code})')
                return
        self._observe_generic(data)  # another layout, why it is refused, the start, sim time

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
        if self.tracked and not self.solver.certified_pose[2]:
            if not self.start_failed:
                start = self.solver.start(lengths, max_steps=256)
                if not start.certified:  # latched: a retry costs up to 256 steps
                    self.start_failed = (
                        f'estimate not certified: no certified start from the home pose '
                        f'({start.reason}; {start.steps} steps, t = {start.t:.3g}); '
                        f'observer/reset tries again'
                    )
            if self.start_failed:
                self.last_stamp = stamp
                self.window.failures += 1
                self.log('warning', self.start_failed)
                if self.last_reason != 'uncertified' or (
                    stamp - self.last_status_ns >= self.status_period_ns
                ):
                    self._publish_status(stamp, 'ERROR', self.start_failed, None, 'uncertified')
                return
            self._last[1] = stamp  # the start is the tracking test's first reference
        code = self.solver.solve_into(lengths)
        if code != CONVERGED:
            self._fail(stamp, REASONS[code], f'direct kinematics failed: {REASONS[code]}')
            return
        last = self._last
        last[0] = stamp
        gap = ''
        if self.tracked:
            verdict = self.solver.track((stamp - int(last[1])) * 1e-9)
            if verdict == TRACK_REFUSED and self.uncertified == 'hold':
                gap = self._recertify(stamp, lengths)
                if not gap:
                    self._refused(stamp)
                    return
            last[1] = stamp
        self.solver.twist_into(rates, self.twist)
        self.pose_pub.publish(
            self.writer.pose_bytes(stamp, self.solver.out_position, self.solver.out_rotation)
        )
        self.twist_pub.publish(self.writer.twist_bytes(stamp, self.twist))
        if gap:
            self._recertified(stamp, gap)
        else:
            self._converged(stamp)

    def _recertifiable(self, stamp: int) -> bool:
        """May a refused estimate of ``stamp`` be certified again by continuation (module
        docstring): samples were lost since the last certified one (at least half of those the
        rate gives never came), which is at most ``recertify_gap`` old?"""
        since = stamp - int(self._last[1])
        received = self.refused_since + 1  # this one too
        return (
            bool(self.recertify_gap_ns)
            and 0 < since <= self.recertify_gap_ns
            and 2 * received * self.period_ns < since
        )

    def _recertify(self, stamp: int, lengths: np.ndarray) -> str:
        """Certify the measurement by continuation from the last certified pose (the estimate
        ``track`` went back to); why, or '' (not ``_recertifiable``, or the continuation failed:
        refused)."""
        if not self._recertifiable(stamp):
            return ''
        since = (stamp - int(self._last[1])) * 1e-9
        since_ms = since * 1e3
        p_cert, R_cert, _ = self.solver.certified_pose
        start = self.solver.start(lengths, max_steps=RECERTIFY_STEPS)
        if not start.certified:
            self.log('warning', f'no certified continuation from the pose certified '
                     f'{since_ms:.1f} ms before ({start.reason}): refused')  # fmt: skip
            return ''
        # The pose it reached must be one the platform can have reached meanwhile (the motion
        # bound): else the continuation followed another branch than the platform did.
        p, R = self.solver.estimate
        v, w = self.solver.settings['translation_speed'], self.solver.settings['angular_speed']
        moved = np.abs(p - p_cert)
        turned = rotation_angle_between(R, R_cert)
        if np.any(moved > v * since + 1e-9) or turned > w * since + 1e-9:
            self.solver.restore_certified(p_cert, R_cert)
            self.log('warning', f'the continuation reached a pose {moved.max() * 1e3:.3f} mm / '
                     f'{turned * 1e3:.3f} mrad from the one certified {since_ms:.1f} ms before, '
                     'farther than the motion bound: refused')  # fmt: skip
            return ''
        self.solver.solve_into(lengths)  # the outputs (radius, mode sign) of the result
        return (
            f'estimate certified again by continuation from the last certified pose, '
            f'{since_ms:.1f} ms before ({start.steps} steps)'
        )

    def _recertified(self, stamp: int, why: str) -> None:
        self.refused_since = 0
        self.stream.accepted()
        self.window.add(self.solver)
        self.window.recertified += 1
        self.log('warning', why)
        self._publish_status(stamp, 'WARN', why, self.solver, 'recertified')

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
        if self.tracked:  # certify afresh (as observer/reset): the old certified pose is moot
            self.solver.reset()
            self.start_failed = ''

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
        self.refused_since = 0
        self.stream.accepted()
        self.window.add(self.solver)
        verdict = self.solver.out_verdict if self.tracked else TRACK_OFF
        if verdict == TRACK_REFUSED:  # observer.uncertified = publish: sent, with a warning
            self.window.uncertified += 1
            self.log('warning', self._why_uncertified())
            if self.last_level != 'WARN' or stamp - self.last_status_ns >= self.status_period_ns:
                self._publish_status(
                    stamp, 'WARN', self._why_uncertified(), self.solver, 'uncertified'
                )
            return
        if self.last_level != 'OK' or stamp - self.last_status_ns >= self.status_period_ns:
            self._publish_status(stamp, 'OK', 'converged', self.solver)

    def _refused(self, stamp: int) -> None:
        """The certificate refused the estimate of ``stamp``: withheld (observer.uncertified =
        hold); the ERROR status names why, and the controller and the guard act on it. Published
        at once on the first refusal, then at ``status_period`` while the refusals last."""
        self.window.add(self.solver)
        self.window.uncertified += 1
        self.window.failures += 1
        self.refused_since += 1
        self.stream.accepted()  # in order and solved: the stream is there (only not sent)
        message = self._why_uncertified()
        self.log('warning', message)
        if self.last_reason != 'uncertified' or (
            stamp - self.last_status_ns >= self.status_period_ns
        ):
            self._publish_status(stamp, 'ERROR', message, self.solver, 'uncertified')

    def on_reset(self, _request, response):
        """Certify again from the start assumption (the platform in the assembly mode of the home
        pose): the next measurement runs the continuation from the home pose (``start``)."""
        was = self.solver.certified_pose[2]
        self.solver.reset()
        self.start_failed = ''
        response.success = True
        response.message = (
            'the next measurement is certified by continuation from the home pose'
            + ('' if was else ' (no certified pose was held)')
        )
        return response

    def _why_uncertified(self) -> str:
        t = self.solver.tracking
        s = self.solver.certificate_length
        radius, need_t, need_w, dp, dtheta, dt = t[0], t[3], t[4], t[5], t[6], t[7]
        if radius != radius:
            ball = 'no uniqueness ball (singular or ill-conditioned J⁻¹)'
        else:
            ball = f'uniqueness radius {radius * 1e3:.4f} mm (s = {s:.4g} m/rad)'
        return (
            f'estimate not certified: {ball}; needed {need_t * 1e3:.4f} mm (translation) and '
            f'{need_w * 1e3:.4f} mm (rotation: {dtheta * 1e3:.4f} mrad from the last certified '
            f'pose plus the motion bound over {dt * 1e3:.3f} ms); the pose moved '
            f'{dp * 1e3:.4f} mm; action: {self.uncertified}'
        )

    def _fail(self, stamp: int, reason: str, message: str, result=None) -> None:
        self.window.failures += 1
        self.log('warning', message)
        self._publish_status(stamp, 'ERROR', message, result, reason)

    def _publish_status(self, stamp, level, message, result=None, reason='converged') -> None:
        w = self.window
        verdict = TRACK_OFF
        if result is not None and self.tracked:
            verdict = result.out_verdict
        elif reason == 'uncertified':
            verdict = TRACK_NO_START
        t = self.solver.tracking if result is not None else None
        values = {
            'stamp_ns': stamp,
            'converged': level == 'OK' or (reason == 'uncertified' and result is not None),
            'reason': reason,
            'iterations': result.out_iterations if result is not None else -1,
            'residual': result.out_residual if result is not None else math.nan,
            'certified_radius': result.out_certified_radius if result is not None else math.nan,
            'assembly_mode_sign': result.out_assembly_mode_sign if result is not None else 0,
            'certified': verdict == TRACK_CERTIFIED,
            'certificate': CERTIFICATE[verdict],
            'estimate': 'withheld' if level == 'ERROR' else 'published',
            'uniqueness_radius': t[0] if t is not None else math.nan,
            'certificate_margin': t[2] if t is not None else math.nan,
            'certificate_length': self.solver.certificate_length,
            'motion_bound_dt': t[7] if t is not None else math.nan,
            'window_solves': w.solves,
            'window_iterations_max': w.iterations_max,
            'window_residual_max': w.residual_max,
            'window_certified_radius_min': w.radius_min,
            'window_uncertified': w.uncertified,
            'window_recertified': w.recertified,
            'window_certificate_margin_min': w.margin_min,
            'failures': w.failures,
            'foreign_refused': w.foreign,
            'foreign_publishers': self.gate.foreign_summary(),
        }
        cv.diagnostic_status('dk_observer', level, message, values, out=self.status_msg)
        self.status_pub.publish(self.status_msg)
        self.last_status_ns = stamp
        self.last_level = level
        self.last_reason = reason
        w.reset()


CERTIFICATE = {
    TRACK_CERTIFIED: 'certified',
    TRACK_REFUSED: 'uncertified',
    TRACK_NO_START: 'no_start',
    TRACK_OFF: 'off',
}
"""The ``certificate`` value of observer/status for each verdict."""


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
        self.uncertified = 0
        self.recertified = 0
        self.margin_min = math.inf

    def add(self, solver) -> None:
        """Fold in the solver's last converged output."""
        out = solver.output
        self.solves += 1
        self.iterations_max = max(self.iterations_max, int(out[12]))
        self.residual_max = max(self.residual_max, float(out[13]))
        if out[15] == out[15]:  # not NaN
            self.radius_min = min(self.radius_min, float(out[15]))
        margin = solver.tracking[2]
        if margin == margin:
            self.margin_min = min(self.margin_min, float(margin))


def main(args=None) -> int:
    return run_node(DirectKinematicsObserver, args)


if __name__ == '__main__':
    raise SystemExit(main())
