"""``trajectory`` node: user commands → the platform reference, one point per plant tick.

Driven by ``/clock``: at plant tick k (time t_k) it publishes the references of every tick up to
t_{k+1} not yet published, so the reference pipeline runs a tick ahead of the measurements and the
controller has the reference of tick k in hand when it answers tick k. In realtime, a clock that
arrives late (the host was busy) skips the ticks gone by: only t_k and t_{k+1} go out.

Commands: ``platform/target_pose`` (PoseStamped: a jerk-limited move), ``platform/trajectory``
(MultiDOFJointTrajectory: waypoints with time_from_start), ``trajectory/halt`` (std_srvs/Trigger:
decelerate to rest), and an optional demo program (``trajectory.program``) issued at absolute sim
times. Every command is validated (input, then the whole planned path through the guard, before
any motion); ``trajectory/status`` says accepted / rejected with the reason / superseded / done /
interrupted: every command that arrives gets one of accepted, rejected or superseded.

Stamps (``hexapod_kinematics.stamps.command_start``): 0 starts at the first tick not yet
published; a non-zero stamp is a start time on the graph clock, within
``trajectory.stamp_ahead`` ahead and ``trajectory.stamp_behind`` behind it and not older than the
previous command's; another clock (a client's wall clock is decades ahead) is rejected, saying so.

Bounded work per message (issue 11, row 8): commands arrive as bytes; a callback reads the
header (frame, joint names, stamp, a trajectory's point count: O(1) whatever its size, more than
``trajectory.max_waypoints`` is refused at once) and the pose's values, never the points. Every
plan and validation is done by the node's planner process (``ros.planner``, a process of its
own: milliseconds for a move, seconds for 10,000 waypoints, never on the loop's thread) and
applied in order at a tick by ``CommandQueue``, which answers each one (accepted / rejected with
the planner's reason, named by field: row 12).

Bursts: in lockstep every command goes to the planner in turn and gets its verdict. In realtime
they are queued on the clock and the newest goes to the planner once it is free, at most one
per ``trajectory.command_period`` of sim time: those it overtook in the queue are answered
``superseded`` (each new command preempts the previous one anyway), so the newest wins.

Holds: while the controller holds (``controller/status``), the motion is halted (in the
reference), the command it interrupted is reported (``interrupted``), and new commands are
rejected with "held by controller: <reason>". When the controller resumes (``controller/reset``)
it asks for the reference to restart at the measured pose: the reference restarts there at rest
(no step), the controller resumes on it, and then an interrupted ``target_pose`` is planned
again from there within the limits.

``/clock`` is taken only from this namespace's plant (``ros.sources.SourceGate``): a plant of
another graph on the same domain publishes it too.
"""

from __future__ import annotations

import json
import math
from collections import deque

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
    CommandError,
    TrajectoryGenerator,
    TrajectoryInputError,
    TrajectoryLimits,
    Waypoint,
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
from hexapod_kinematics.ros.qos import (
    COMMAND_QOS,
    COMMAND_QUEUE_QOS,
    LOOP_PUB_QOS,
    loop_subscription_qos,
)
from hexapod_kinematics.ros.sources import GatedInput, SourceGate, fqn
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_kinematics.stamps import command_start
from hexapod_kinematics.tick_answers import TickAnswers

QUEUE = 1000
"""Commands waiting for the clock (more are answered ``superseded`` at once)."""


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
            max_waypoints=declare(
                self,
                'trajectory.max_waypoints',
                20000,
                'most waypoints in one command',
                1,
                1000000,
            ),
            reach=g.reach,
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
        self.planner.start()  # it loads its kernels while the graph starts
        self.commands = CommandQueue(
            self.generator, self.planner, self.period_ns * 1e-9, max_commands=QUEUE
        )
        self.commands.on_answer = self._answered
        if self.validator is not None:
            self._warm_up(g.home_position, g.home_rotation)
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
        self.stamp_ahead_ns = int(1e9 * declare(
            self, 'trajectory.stamp_ahead', 10.0,
            'a command stamped further ahead of the graph clock is rejected (another clock), s',
            0.0, 1e6))  # fmt: skip
        self.stamp_behind_ns = int(1e9 * declare(
            self, 'trajectory.stamp_behind', 1.0,
            'a command stamped further behind the graph clock is rejected (stale), s',
            0.0, 1e6))  # fmt: skip
        self.command_period_ns = int(1e9 * declare(
            self, 'trajectory.command_period', 0.01,
            'realtime: least sim time between two plans (newer commands supersede queued ones), s',
            0.0, 10.0))  # fmt: skip
        self.next_tick = None  # index of the next tick whose reference is not yet published
        self.last_command_stamp = 0
        self.writer = cv.PoseWriter()
        self.answers = TickAnswers(depth=3)  # the last ticks' references, by tick index
        self.last_clock_tick = -1
        self.queue: deque = deque()  # (kind, target or CDR bytes, stamp_ns, size) for the clock
        self._command_stamp = None  # the header stamp of the command being planned
        self.next_plan_ns = 0
        self.targets: dict[int, tuple] = {}  # command id -> pose target (p, q), to resume it
        self.internal: set[int] = set()  # ids of the node's own halts (their events not shown)
        self.held_by = ''  # the controller's hold reason while it holds
        self.resume_id = 0  # the controller's resume request handled last
        self.interrupted: int = 0  # the command a hold interrupted
        self.resume_target = None  # its pose target, planned again once the controller resumes
        self.status = DiagnosticStatus()
        self.log = ThrottledLog(self)
        self.pub = LoopPublisher(self, MultiDOFJointTrajectory, 'platform/reference', LOOP_PUB_QOS)
        self.status_pub = self.create_publisher(
            DiagnosticStatus, 'trajectory/status', COMMAND_QUEUE_QOS
        )
        clock = self.create_subscription(Clock, '/clock', self.on_clock, self.loop_qos, raw=True)
        ns = self.get_namespace()
        self.clock_gate = SourceGate(
            self, clock, Clock, expected=fqn(ns, 'plant'), namespace=ns.rstrip('/')
        )
        self.foreign_clocks = 0
        # Until the first clock: a node started on a running loop (respawned) begins at the
        # measured pose, not at home (``_join``).
        self.estimate = None
        # From dk_observer only (a rogue estimate would place the reference of a respawned
        # node); dropped once the reference has started (``_join``).
        self.estimate_input = GatedInput(
            self, PoseStamped, 'platform/pose_estimate', self.on_estimate, self.loop_qos,
            expected=fqn(ns, 'dk_observer'), log=self.log,
            shadow_node=self.clock_gate.shadow_node, decode=False,
        )  # fmt: skip
        self.estimate_sub = self.estimate_input.subscription
        # Commands as bytes: whatever arrives gets a status (malformed bytes included), and a
        # trajectory's size is known before anything reads its points.
        self.create_subscription(
            PoseStamped, 'platform/target_pose', self.on_target_pose, COMMAND_QUEUE_QOS, raw=True
        )
        self.create_subscription(
            MultiDOFJointTrajectory,
            'platform/trajectory',
            self.on_trajectory,
            COMMAND_QUEUE_QOS,
            raw=True,
        )
        # From the controller only: its status halts the motion (hold) and re-bases the
        # reference at the pose it names (resuming); a rogue one did either at will.
        self.controller_status = GatedInput(
            self, DiagnosticStatus, 'controller/status', self.on_controller_status, COMMAND_QOS,
            expected=fqn(ns, 'controller'), log=self.log,
            shadow_node=self.clock_gate.shadow_node,
        )  # fmt: skip
        self.create_service(Trigger, 'trajectory/halt', self.on_halt)

    def _warm_up(self, p0, R0) -> None:
        """Plan and validate a move and a waypoint path once, as dry runs, before the loop runs:
        the first validation in a process loads the guard's compiled kernels (~1.3 s here), and
        in the loop that stall held the controller (stale reference) at the first command."""
        near = np.asarray(p0, float) + np.array([1e-4, 0.0, 0.0])
        self.generator.command_pose(0.0, near, R0, dry_run=True)
        self.generator.command_waypoints(
            0.0, [Waypoint(0.1, near, R0), Waypoint(0.2, np.asarray(p0, float), R0)], dry_run=True
        )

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
        self.estimate_input.close()
        self.estimate_sub = None
        self.next_tick = now_tick
        return True

    def on_clock(self, data: bytes) -> None:
        if not self.clock_gate.admit(data):
            self._foreign_clock()
            return
        try:
            now_tick = cdr.read_clock(data) // self.period_ns
        except cdr.CdrError as exc:
            self.get_logger().warning(f'malformed /clock ignored: {exc}')
            return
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
        if self.queue:
            self._plan_queued()
        self._report_events()

    def _foreign_clock(self) -> None:
        gate = self.clock_gate
        for event in gate.pop_events():
            self.get_logger().info(event)
        if len(gate.foreign) > self.foreign_clocks:
            self.foreign_clocks = len(gate.foreign)
            self.get_logger().error(
                f'/clock {gate.reason}: another graph on this domain? Its clock is ignored here '
                '(give it another namespace, or better another ROS_DOMAIN_ID)'
            )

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

    def _now_ns(self) -> int | None:
        """The first tick not yet published, ns (None before the first /clock)."""
        return None if self.next_tick is None else self.next_tick * self.period_ns

    def _command_time(self, stamp_ns: int) -> float:
        """A checked command starts at the first tick not yet published, or later if stamped
        later."""
        start = max(self._now_ns() or 0, stamp_ns)
        return max(start * 1e-9, self.generator.time)

    # --- commands -----------------------------------------------------------------------------

    def _check(self, frame_id: str, stamp: int, joint_names=None) -> str:
        """Why a command with this header (and joint names) is rejected ('' if it is not):
        wrong frame or joints, a stamp off the graph clock (``stamps.command_start``), a hold."""
        if frame_id != cv.BASE_FRAME:
            return f'frame_id must be {cv.BASE_FRAME!r}, got {frame_id!r}'
        if joint_names is not None and list(joint_names) != [cv.PLATFORM_JOINT]:
            return f'joint_names must be [{cv.PLATFORM_JOINT!r}], got {list(joint_names)}'
        if self.held_by:
            return self._held_message()
        _, why = command_start(
            stamp, self._now_ns(), self.last_command_stamp, self.stamp_ahead_ns,
            self.stamp_behind_ns,
        )  # fmt: skip
        if not why and stamp:
            self.last_command_stamp = stamp
        return why

    def _held_message(self) -> str:
        return f'held by controller: {self.held_by}; call controller/reset to resume'

    def on_target_pose(self, data: bytes) -> None:
        try:
            stamp, frame, v = cdr.read_pose_stamped(data)
        except cdr.CdrError as exc:
            self._refuse('pose', f'malformed message: {exc}', None)
            return
        why = self._check(frame.decode(errors='replace'), stamp)
        target = None
        if not why:
            target = (v[:3].copy(), v[3:].copy())
            why = self.generator.check_pose(*target)
        self._enqueue('pose', target, stamp, why, 1)

    def on_trajectory(self, data: bytes) -> None:
        try:
            stamp, frame, names, points = ccv.trajectory_header_from_cdr(data)
        except cv.MessageError as exc:
            self._refuse('waypoints', str(exc), None)
            return
        why = self._check(frame, stamp, names)
        limit = self.generator.max_waypoints
        if not why and (points > limit or points == 0):  # on the header: O(1) whatever the size
            why = 'waypoints: ' + (
                f'{points} waypoints > max_waypoints {limit}' if points else 'empty list'
            )
        self._enqueue('waypoints', bytes(data), stamp, why, points)

    def _enqueue(self, kind: str, command, stamp: int, why: str, size: int) -> None:
        """Reject at once (header, stamp, input checks: cheap), or queue for the planner
        (lockstep: at once, in order; realtime: on the clock, ``_plan_queued``)."""
        if why:
            self._refuse(kind, why, stamp)
            return
        if not self.realtime:  # lockstep has no deadline: every command in turn
            self._plan(kind, command, stamp, size)
            return
        if len(self.queue) >= QUEUE:
            old = self.queue.popleft()
            self._superseded(old[2], f'more than {QUEUE} commands waiting')
        self.queue.append((kind, command, stamp, size))

    def _refuse(self, kind: str, why: str, stamp: int | None) -> None:
        """Rejected on its header or values: at once, or in lockstep, while commands before it
        are with the planner, after them (every command answered in arrival order)."""
        if not self.realtime and self.commands.waiting:
            self.commands.reject(kind, self._command_time(0), why, tag=stamp)
            self._report_events()
        else:
            self._status('ERROR', 'rejected', why, stamp_ns=stamp)

    def _superseded(
        self, stamp: int, why: str = 'a newer command arrived before it started'
    ) -> None:
        self._status('WARN', 'superseded', f'not executed: {why}', stamp_ns=stamp)

    def _plan_queued(self) -> None:
        """Realtime: the newest queued command to the planner once it is free, at most one per
        ``command_period``; the ones it overtook are answered ``superseded`` (each would have
        been preempted at once anyway)."""
        now = self._now_ns() or 0
        if self.held_by:
            while self.queue:
                stamp = self.queue.popleft()[2]
                self._status('ERROR', 'rejected', self._held_message(), stamp_ns=stamp)
            return
        if now < self.next_plan_ns or self.commands.waiting:
            return
        newest = self.queue.pop()
        while self.queue:
            self._superseded(self.queue.popleft()[2])
        self._plan(*newest)
        self.next_plan_ns = now + self.command_period_ns

    def _plan(self, kind: str, command, stamp: int | None, size: int = 1) -> None:
        """To the planner process (``CommandQueue``): answered by ``_answered`` at a tick."""
        nbytes = len(command) if isinstance(command, bytes) else 0
        self.commands.add(kind, self._command_time(stamp or 0), command, size, nbytes, stamp)
        self._report_events()  # refused at once when too much waits ('busy')

    def _answered(self, cmd, result) -> None:
        """A command planned (or refused) and applied by ``CommandQueue``: its status, with its
        stamp; a pose target is remembered to resume it after a hold."""
        if result.accepted:
            self.targets = {result.command_id: cmd.payload} if cmd.kind == 'pose' else {}
        self._command_stamp = cmd.tag
        self._report_events()

    def _superseded_waiting(self, cmd, why: str) -> None:
        self._superseded(cmd.tag, why)

    def on_halt(self, _request, response):
        t = self._command_time(0)
        while self.queue:
            self._superseded(self.queue.popleft()[2], 'trajectory/halt')
        self.commands.cancel('trajectory/halt before it was planned', self._superseded_waiting)
        result = self.generator.halt(t)
        self.targets = {}
        self._report_events()
        response.success = result.accepted
        response.message = (
            f'halting, at rest in {result.duration:.3f} s' if result.accepted else result.reason
        )
        return response

    # --- holds ---------------------------------------------------------------------------------

    def on_controller_status(self, msg: DiagnosticStatus) -> None:
        """The controller's mode: a hold halts the motion and blocks commands; a resume request
        restarts the reference at the measured pose."""
        values = cv.status_values(msg)
        mode = values.get('mode', '')
        if mode != 'hold':
            if self.held_by:
                self.held_by = ''
                self._status('OK', 'resumed', f'controller resumed {mode}: commands accepted')
                target, self.resume_target = self.resume_target, None
                if target is not None:  # the interrupted move goes on, from where it stopped
                    self._plan('pose', target, None)
            return
        reason = values.get('hold_reason') or 'controller.mode is hold'
        if not self.held_by:
            self._enter_hold(reason)
        elif reason != self.held_by:
            self.held_by = reason
        rid = int(values.get('resume_id', '0') or 0)
        if values.get('resuming') == 'True' and rid != self.resume_id:
            self.resume_id = rid
            self._restart_at_measured(values)

    def _enter_hold(self, reason: str) -> None:
        self.held_by = reason
        self.commands.cancel(self._held_message())  # those the planner has not answered yet
        if self.runner is not None and not self.runner.finished:
            self.get_logger().error(f'program aborted: held by controller: {reason}')
            self.runner = None
        now = self._now_ns()
        t = self._command_time(0) if now is not None else self.generator.time
        active = self.generator.active_command_id
        moving = self.generator.is_moving(t)
        if moving:
            self.interrupted = active
            result = self.generator.halt(t)  # the reference comes to rest within the limits
            self.internal.add(result.command_id)
        self._report_events()
        note = f'; command {active} interrupted' if moving else ''
        self._status('ERROR', 'held', f'held by controller: {reason}{note}')

    def _restart_at_measured(self, values: dict) -> None:
        """The controller resumes once the reference is at the measured pose: restart it there
        at rest; the interrupted target is planned again from there once it has resumed."""
        try:
            p = json.loads(values['measured_position'])
            q = json.loads(values['measured_orientation'])
            t = self._command_time(0)
            self.generator.restart_at(t, p, q, 'restarted at the measured pose')
        except (KeyError, ValueError, TypeError, CommandError) as exc:
            self._status('ERROR', 'rejected', f'cannot restart at the measured pose: {exc}')
            return
        self._report_events()
        x, y, z = p
        self._status(
            'OK', 'restarted', f'reference restarted at the measured pose ({x:.6f}, {y:.6f}, '
            f'{z:.6f}) m, at rest',
        )  # fmt: skip
        # the interrupted move goes on once the controller has resumed (it resumes when it
        # sees this reference at rest where the platform is)
        self.resume_target = self.targets.get(self.interrupted)
        self.interrupted = 0

    # --- status -------------------------------------------------------------------------------

    def _report_events(self) -> None:
        for event in self.generator.pop_events():
            if event.command_id in self.internal:
                if event.kind == 'done':
                    self.internal.discard(event.command_id)
                continue
            level = 'ERROR' if event.kind == 'rejected' else 'OK'
            if event.kind == 'interrupted':
                level = 'WARN'
            self._status(level, event.kind, event.reason or event.kind, event)
        self._command_stamp = None

    def _status(
        self, level: str, kind: str, message: str, event=None, stamp_ns: int | None = None
    ) -> None:
        values = {'kind': kind}
        if event is not None:
            values.update(time=event.time, command_id=event.command_id, command=event.command)
            if event.kind in ('accepted', 'rejected') and stamp_ns is None:
                stamp_ns = self._command_stamp
            peak = getattr(event.verdict, 'peak_leg_force', None)  # the guard's validation
            if peak is not None and math.isfinite(peak):
                values['peak_leg_force'] = peak
        if stamp_ns is not None:
            values['stamp_ns'] = stamp_ns
        values['held_by'] = self.held_by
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
