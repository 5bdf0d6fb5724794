"""``trajectory`` node: user commands → the platform reference, one point per plant tick.

Driven by ``/clock``: at plant tick k (time t_k) it publishes the references of every tick up to
t_{k+1} not yet published, so the reference pipeline runs a tick ahead of the measurements and the
controller has the reference of tick k in hand when it answers tick k. In realtime, a clock that
arrives late (the host was busy) skips the ticks gone by: only t_k and t_{k+1} go out.

Commands: ``platform/target_pose`` (PoseStamped: a jerk-limited move), ``platform/trajectory``
(MultiDOFJointTrajectory: waypoints with time_from_start), ``trajectory/halt`` (std_srvs/Trigger:
decelerate to rest), and an optional demo program (``trajectory.program``) issued at absolute sim
times. Every command is validated (input, then the whole planned path through the guard, before
any motion); ``trajectory/status`` says accepted / rejected with the reason / done. A command
takes effect at the first tick not yet published; its header stamp, when non-zero, must not be
older than the previous command's (time going backwards is rejected).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_control.command_queue import CommandQueue
from hexapod_control.ros import conversions as ccv
from hexapod_control.ros.planner import CommandPlanner, PlannerConfig
from hexapod_control.trajectory_generator import (
    TrajectoryGenerator,
    TrajectoryInputError,
    TrajectoryLimits,
)
from hexapod_control.trajectory_program import ProgramRunner, compile_program, load_program
from hexapod_kinematics.geometry import find_config_file
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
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
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.tick_answers import TickAnswers


class TrajectoryNode(Node):
    """Thin shell over ``TrajectoryGenerator``."""

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        preset = declare_robot(self)
        self.period_ns = declare_tick_period_ns(self)
        self.realtime = declare_timing_mode(self) == 'realtime'
        self.loop_qos = loop_subscription_qos('realtime' if self.realtime else 'lockstep')
        motion = preset.raw.get('motion') or {}
        defaults = TrajectoryLimits.from_mapping(motion) if motion else None
        try:
            limits = TrajectoryLimits(
                declare(
                    self,
                    'trajectory.velocity_max',
                    _list(defaults, 'velocity'),
                    'per-axis speed limits x, y, z (m/s), rx, ry, rz (rad/s)',
                ),
                declare(
                    self,
                    'trajectory.acceleration_max',
                    _list(defaults, 'acceleration'),
                    'per-axis acceleration limits (m/s², rad/s²)',
                ),
                declare(
                    self,
                    'trajectory.jerk_max',
                    _list(defaults, 'jerk'),
                    'per-axis jerk limits (m/s³, rad/s³)',
                ),
            )
        except TrajectoryInputError as exc:
            raise ConfigError(f'trajectory limits: {exc}') from None
        self.validator = None
        if declare(
            self,
            'trajectory.validate',
            True,
            'verify every command over its whole path with the guard before moving',
        ):
            from hexapod_kinematics.guard import GuardConfig, validate_path

            config = GuardConfig.from_preset(preset)
            self.validator = lambda path: validate_path(config, path)
        g = preset.geometry
        self.generator = TrajectoryGenerator(
            limits,
            self.period_ns * 1e-9,
            g.home_position,
            g.home_rotation,
            self.validator,
            max_duration=declare(
                self, 'trajectory.max_duration', 600.0, 'longest accepted motion, s', 0.001, 1e6
            ),
            reach=g.reach,
            max_waypoints=declare(
                self,
                'trajectory.max_waypoints',
                20000,
                'most waypoints in one command',
                1,
                1000000,
            ),
        )
        self.planner = CommandPlanner(
            PlannerConfig(
                limits,
                self.period_ns * 1e-9,
                self.generator.max_duration,
                self.generator.max_waypoints,
                g.reach,
                preset if self.validator is not None else None,
            )
        )
        self.commands = CommandQueue(self.generator, self.planner, self.period_ns * 1e-9)
        self.runner = None
        program = declare(
            self,
            'trajectory.program',
            '',
            'demo program YAML (path or name in config/), issued at absolute sim times',
        )
        if program:
            try:
                schedule = compile_program(
                    load_program(find_config_file(program)),
                    limits,
                    self.period_ns * 1e-9,
                    g.home_position,
                    g.home_rotation,
                    self.validator,
                )
            except ValueError as exc:
                raise ConfigError(f'trajectory.program {program!r}: {exc}') from None
            self.runner = ProgramRunner(schedule)
            self.get_logger().info(
                f'program {program}: {len(schedule.commands)} commands, ends at '
                f'{schedule.end_time:.3f} s'
            )
        self.next_tick = None  # index of the next tick whose reference is not yet published
        self.last_command_stamp = 0
        self.writer = cv.PoseWriter()
        self.answers = TickAnswers(depth=3)  # the last ticks' references, by tick index
        self.last_clock_tick = -1
        self.status = DiagnosticStatus()
        self.log = ThrottledLog(self)
        self.pub = LoopPublisher(self, MultiDOFJointTrajectory, 'platform/reference', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, 'trajectory/status', COMMAND_QOS)
        self.create_subscription(Clock, '/clock', self.on_clock, self.loop_qos, raw=True)
        # Until the first clock: a node started on a running loop (respawned) begins at the
        # measured pose, not at home (``_join``).
        self.estimate = None
        self.estimate_sub = self.create_subscription(
            PoseStamped, 'platform/pose_estimate', self.on_estimate, self.loop_qos, raw=True
        )
        # Commands as bytes: whatever arrives gets a status (malformed bytes included), and a
        # trajectory's size is known before anything reads its points.
        self.create_subscription(
            PoseStamped, 'platform/target_pose', self.on_target_pose, COMMAND_QOS, raw=True
        )
        self.create_subscription(
            MultiDOFJointTrajectory,
            'platform/trajectory',
            self.on_trajectory,
            COMMAND_QOS,
            raw=True,
        )
        self.create_service(Trigger, 'trajectory/halt', self.on_halt)

    # --- the tick -----------------------------------------------------------------------------

    def on_estimate(self, data: bytes) -> None:
        try:
            stamp, _, p, R = cv.pose_from_cdr(data)
        except cv.MessageError:
            return
        self.estimate = (stamp, p, R)

    def _join(self, now_tick: int) -> bool:
        """The first clock. At tick 0 (the graph's start) the reference starts at home; later
        (this node was restarted on a running loop) it starts at rest at the measured pose, the
        program's past steps skipped, once an estimate has arrived. False: not yet."""
        if now_tick > 0:
            if self.estimate is None:
                self.log('warning', f'joined a running loop at tick {now_tick}: waiting for '
                         'platform/pose_estimate before publishing a reference')  # fmt: skip
                return False
            _, p, R = self.estimate
            t = now_tick * self.period_ns * 1e-9
            self.generator.restart_at(t, p, R)
            skipped = self.runner.skip_before(t) if self.runner is not None else 0
            self.get_logger().warning(
                f'joined a running loop at {t:.3f} s: the reference starts at rest at the '
                f'measured pose {np.round(p, 6).tolist()} m'
                + (f'; {skipped} past program steps skipped' if skipped else '')
            )
        self.destroy_subscription(self.estimate_sub)
        self.estimate_sub = None
        self.next_tick = now_tick
        return True

    def on_clock(self, data: bytes) -> None:
        now_tick = cdr.read_clock(data) // self.period_ns
        if self.next_tick is None:
            if not self._join(now_tick):
                return
        elif now_tick <= self.last_clock_tick:  # a repeated tick (the plant's start handshake)
            for k in (now_tick, now_tick + 1):
                again = self.answers.recall(k)
                if again is not None:
                    self.pub.publish(again)
        self.last_clock_tick = max(self.last_clock_tick, now_tick)
        if self.realtime:  # behind the clock: the references of ticks gone by are no use now
            self.next_tick = max(self.next_tick, now_tick)
        while self.next_tick <= now_tick + 1:
            self._publish_tick(self.next_tick)
            self.next_tick += 1
        self._report_events()

    def _publish_tick(self, k: int) -> None:
        t_ns = k * self.period_ns
        t = t_ns * 1e-9
        if self.commands.waiting:
            self.commands.update(t)  # what the planner process has planned, applied in order
        if self.runner is not None and not self.runner.finished:
            for command, result in self.runner.issue_due(self.generator, t):
                if not result.accepted:
                    self.get_logger().error(
                        f'program step {command.label} rejected: {result.reason}'
                    )
        s = self.generator.update(t)
        data = self.writer.reference_bytes(t_ns, s.position, s.rotation, s.twist, s.acceleration)
        self.pub.publish(data)
        self.answers.remember(k, data)

    def _command_time(self, stamp_ns: int) -> float | None:
        """Commands start at the first tick not yet published (or later, if stamped later)."""
        t_free = (self.next_tick if self.next_tick is not None else 0) * self.period_ns
        if stamp_ns and stamp_ns < self.last_command_stamp:
            return None
        if stamp_ns:
            self.last_command_stamp = stamp_ns
        start = max(t_free, stamp_ns)
        return max(start * 1e-9, self.generator.time)

    # --- commands -----------------------------------------------------------------------------

    def _accepted_time(self, frame_id: str, stamp_ns: int, joint_names=None) -> float | None:
        """The start time of a command with this header (and joint names), or None after
        publishing why it is rejected (wrong frame or joints, time going backwards)."""
        reason = None
        if frame_id != cv.BASE_FRAME:
            reason = f'frame_id must be {cv.BASE_FRAME!r}, got {frame_id!r}'
        elif joint_names is not None and list(joint_names) != [cv.PLATFORM_JOINT]:
            reason = f'joint_names must be [{cv.PLATFORM_JOINT!r}], got {list(joint_names)}'
        t = None if reason else self._command_time(stamp_ns)
        if t is None:
            reason = reason or 'time going backwards: stamp older than the previous command'
            self._reject(reason)
        return t

    def _reject(self, reason: str, kind: str = 'command') -> None:
        """Refused before planning: at once, or after the commands before it that still wait."""
        if self.commands.waiting:
            t = (self.next_tick or 0) * self.period_ns * 1e-9
            self.commands.reject(kind, max(t, self.generator.time), reason)
            self._report_events()
        else:
            self._status('ERROR', 'rejected', reason)

    def on_target_pose(self, data: bytes) -> None:
        try:
            stamp, frame, v = cdr.read_pose_stamped(data)
        except cdr.CdrError as exc:
            self._reject(f'malformed message: {exc}', 'pose')
            return
        t = self._accepted_time(frame.decode(errors='replace'), stamp)
        if t is not None:
            self._command('pose', t, (v[:3].copy(), v[3:].copy()), 1)

    def on_trajectory(self, data: bytes) -> None:
        try:
            stamp, frame, names, points = ccv.trajectory_header_from_cdr(data)
        except cv.MessageError as exc:
            self._reject(str(exc), 'waypoints')
            return
        t = self._accepted_time(frame, stamp, names)
        if t is None:
            return
        limit = self.generator.max_waypoints
        if points > limit or points == 0:  # decided on the header: O(1) whatever the size
            why = f'{points} waypoints > max_waypoints {limit}' if points else 'empty list'
            self.commands.reject('waypoints', t, f'waypoints: {why}')
            self._report_events()
            return
        self._command('waypoints', t, bytes(data), points)

    def _command(self, kind: str, t: float, payload, size: int) -> None:
        """Planned and validated by the planner process; applied in order (``CommandQueue``)."""
        nbytes = len(payload) if isinstance(payload, bytes) else 0
        self.commands.add(kind, t, payload, size, nbytes)
        self._report_events()

    def on_halt(self, _request, response):
        self.commands.cancel('superseded by trajectory/halt before it was planned')
        t = self._command_time(0)
        result = self.generator.halt(t)
        self._report_events()
        response.success = result.accepted
        response.message = (
            f'halting, at rest in {result.duration:.3f} s' if result.accepted else result.reason
        )
        return response

    # --- status -------------------------------------------------------------------------------

    def _report_events(self) -> None:
        for event in self.generator.pop_events():
            level = 'ERROR' if event.kind == 'rejected' else 'OK'
            self._status(level, event.kind, event.reason or event.kind, event)

    def _status(self, level: str, kind: str, message: str, event=None) -> None:
        values = {'kind': kind}
        if event is not None:
            values.update(time=event.time, command_id=event.command_id, command=event.command)
        values['motion_end_time'] = self.generator.motion_end_time
        values['moving'] = self.generator.is_moving()
        cv.diagnostic_status(
            'trajectory',
            level,
            f'{kind}: {message}' if kind != message else kind,
            values,
            out=self.status,
        )
        self.status_pub.publish(self.status)
        if level == 'ERROR':
            self.get_logger().warning(f'command {kind}: {message}')

    def close(self) -> None:
        """End the planner process (run_graph calls this before destroying the node)."""
        self.planner.close()


def _list(limits, name: str) -> list[float]:
    return [1.0] * 6 if limits is None else [float(x) for x in getattr(limits, name)]


def main(args=None) -> int:
    return run_node(TrajectoryNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
