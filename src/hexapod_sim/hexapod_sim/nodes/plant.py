"""``plant`` node: the simulated 6-UPS and the clock of the whole graph.

Every tick k (t_k = k / timing.rate) it publishes ``/clock``, ``legs/joint_states`` (measured leg
lengths m, rates m/s, applied forces N; names leg_1..leg_6; stamp t_k) and
``platform/pose_truth`` (and, with ``plant.tracker.rate`` > 0, ``platform/pose_measured``: the
simulated pose tracker, ``hexapod_sim.ros.tracker``); it subscribes ``legs/effort_command``
(the controller's forces, stamped with the measurement they answer) and integrates
[t_k, t_k+1] with the command answering tick k as soon as it arrives. ``/diagnostics``
carries the rate, loop latency (p50/p99/max), deadline misses (in total and outside VM stalls);
``visualization/markers`` shows the machine.

The machine as built (``plant.true.*``: anchors, leg-sensor offsets and gains; default the
nominal ``geometry.*``) is what the plant simulates and measures; every other node keeps the
geometry it believes.

Timing (``timing.mode``, ``realtime`` or ``lockstep``, with a start handshake and a realtime
warm-up) is ``hexapod_sim.scheduler.TickScheduler``; this node is its ``TickIO``: it measures,
publishes, integrates and records when the scheduler says so, and runs the loop (``run``).

Safety: commands that stop for ``command_timeout`` (sim time; the newest command answers a
measurement that old) engage the brake (the legs are locked), checked at every tick integrated,
published or not (a plant that overslept integrates the lost ticks with the held command). A leg
leaving its stroke trips its limit switch (``plant.end_stops``) and a step that cannot be
integrated (a singularity) stops the simulation: both engage the brake as a latched fault,
reported on ``/diagnostics`` (ERROR, ``fault``), that only ``plant/reset`` (std_srvs/Trigger)
clears; time goes on meanwhile. A command with wrong names/sizes, NaN, or a stamp that is no
tick is rejected with a diagnostic and the previous command is held.

The brake is released only into a live loop (``_release_refusal``): by a command (after a
timeout) or by ``plant/reset`` (after a fault) only when the newest command answers a
measurement taken with the brake on (computed for the platform at rest where it is, not for the
motion before the brake) and at most ``plant.release_lag`` (at least a tick) behind the newest
measurement. Otherwise the brake stays on: a late command is held but does not release it, and
``plant/reset`` is refused with the reason and what to do. A starved loop (a host too busy for
the rate) thus brakes and stays braked until it answers in time again; it never gets a released
brake and a force computed for another state, held open-loop until the next timeout.

Who may command it (``hexapod_kinematics.ros.sources.SourceGate``): the plant answers only the
controller it closed the loop with (the publisher of its commands, by DDS publisher GID; a
restart of that node takes its place). Any other publisher on ``legs/effort_command`` is
refused, counted and named on ``/diagnostics`` (WARN), and never releases the brake. Another
``/clock`` publisher (a second plant: another graph on this domain) is named there too, ERROR if
it is in this namespace.

Recording (``recording.enabled``): every topic of the namespace plus ``/clock`` and
``/diagnostics`` into ``runs/<stamp>.mcap`` (``hexapod_sim.ros.recorder``); the plant's own
streams are handed to the recorder without a DDS round trip. Finalised on SIGINT/SIGTERM and at
the end of ``timing.duration``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from hexapod_kinematics import realtime
from hexapod_kinematics.dynamics.closed_chain import SingularConfigurationError
from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.realtime import RealtimeReport
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import STOP, run_node
from hexapod_kinematics.ros.log import ThrottledLog
from hexapod_kinematics.ros.params import (
    declare_robot,
    declare_tick_period_ns,
    declare_timing_mode,
)
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, loop_subscription_qos
from hexapod_kinematics.ros.sources import SourceGate, fqn, publishers_by_gid
from hexapod_kinematics.ros.tap import LoopPublisher, loop_publishers
from hexapod_kinematics.ros.timing_check import TimingCheck
from hexapod_sim.plant import PlantSimulator
from hexapod_sim.ros.markers import MarkerBuilder
from hexapod_sim.ros.plant_params import (
    declare_outputs,
    declare_plant,
    declare_realtime,
    declare_recording,
    declare_timing,
    declare_tracker,
    declare_true_machine,
)
from hexapod_sim.ros.tracker import TrackerOutput
from hexapod_sim.scheduler import DONE, NO_WAIT, TickScheduler

pc = time.perf_counter_ns
thread_cpu = time.thread_time_ns
RECORD_DEPTH = 2000
"""Keep-last depth of the recorder's subscriptions: messages wait there until the loop drains
them (every tick; forced after ``TimingConfig.record_max_lag`` ticks), so 2 s of a 1 kHz
topic."""
RECORD_CHUNK_SIZE = 256 * 1024
FOREIGN_RECENT_NS = 2_000_000_000
"""Wall ns: a publisher refused this recently is named in the /diagnostics message."""
RECORD_DRAIN_NS = 5_000_000
"""Wall ns between drains of the recorder's DDS subscriptions (an empty take costs ~1 µs a
topic, and most of them are statuses at a few Hz)."""


class PlantNode(Node):
    """Thin shell over ``PlantSimulator`` and ``TickScheduler``; runs the loop (``run``)."""

    PROFILED_METHODS = (
        'measure', 'send_clock', 'send_measurement', 'send_extras', 'step', 'record', 'periodic'
    )  # fmt: skip
    """The scheduler's work outside callbacks, timed under ``$HEXAPOD_PROFILE``."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        preset = declare_robot(self)
        self.preset = preset
        self.mode = declare_timing_mode(self)
        self.loop_qos = loop_subscription_qos(self.mode)
        self.period_ns = declare_tick_period_ns(self)
        recording = declare_recording(self)
        self.timing = declare_timing(self, self.mode, self.period_ns, recording is not None)
        self.outputs = declare_outputs(self)
        self.realtime_settings = declare_realtime(self)
        self.realtime = RealtimeReport()
        config, p0, R0 = declare_plant(self, preset, self.period_ns)
        machine = declare_true_machine(self, preset)  # the machine as built (plant.true.*)
        tracker = declare_tracker(self, self.period_ns)
        self.sim = PlantSimulator(machine, config)
        self.sim.reset(p0, R0)
        self.scheduler = TickScheduler(self.timing, self)
        self.timing_check = TimingCheck(
            self, 1e9 / self.period_ns, self.mode, exclude=(f'{self.get_name()}_recorder',)
        )
        self.stats = self.scheduler.stats

        self._window_first = 0
        self._totals = dict.fromkeys(
            ('ticks', 'answered', 'misses', 'misses_in_stalls', 'skipped', 'paced'), 0
        )
        self.command = self.sim.applied_forces.copy()  # the held command
        self.command_tick = -1
        self.last_command_stamp = 0
        self.brake_tick = 0  # the first tick measured with the brake on (the current brake)
        self.rejected = 0
        self.brake_engagements = 0
        self.fault = ''  # a latched fault (limit switch, singularity): brake held until reset
        self.log = ThrottledLog(self)
        self.last_rejection = ''
        self.next_diag_ns = 0
        self.next_markers_ns = 0
        self._measured = None  # (lengths, rates, forces) of the tick being published
        self._next_drain = 0  # wall ns of the recorder's next drain
        self._closed = False
        self.recording_error = ''

        self.clock_bytes = cdr.ClockEncoder()
        self.js_bytes = cdr.JointStateEncoder(LEG_NAMES)
        self.writer = cv.PoseWriter()
        self.clock_pub = LoopPublisher(self, Clock, '/clock', LOOP_PUB_QOS)
        self.js_pub = LoopPublisher(self, JointState, 'legs/joint_states', LOOP_PUB_QOS)
        self.truth_pub = LoopPublisher(self, PoseStamped, 'platform/pose_truth', LOOP_PUB_QOS)
        self.markers_pub = LoopPublisher(self, MarkerArray, 'visualization/markers', COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.tracker = TrackerOutput(self, tracker, self.period_ns) if tracker.enabled else None
        self.markers = MarkerBuilder(
            machine.geometry.base_points,
            machine.geometry.platform_points,
            float(preset.limits.get('leg_radius', 0.01)),
            float(np.min(preset.geometry.leg_length_min)) * 0.5,
        )
        sub = self.create_subscription(
            JointState, 'legs/effort_command', self.on_command, self.loop_qos, raw=True
        )
        self.gate = SourceGate(
            self, sub, JointState, expected=fqn(self.get_namespace(), 'controller')
        )
        self.foreign_reported = 0  # foreign publishers already reported at once
        self.other_clocks = ''  # other /clock publishers (another graph on this domain)
        self.second_plant = False  # one of them is a plant of this name in this namespace
        self.create_service(Trigger, 'plant/reset', self.on_reset)

        self.recorder = None
        self.recorder_node = None
        if recording is not None:
            self.recorder = self._make_recorder(*recording)

    def _make_recorder(self, path: str, directory: str, compression: str):
        """The log: the loop publishers of this process are tapped (written as they publish:
        every node's, in the composed layout), the other topics are taken from a polled
        recorder on a node of its own that no executor spins; the loop drains it when it has
        time (``record``). The file itself is written by a writer process (``LogSink``)."""
        from hexapod_sim.mcap_log import default_log_path
        from hexapod_sim.mcap_log.sink import LogSink
        from hexapod_sim.ros.recorder import TopicRecorder

        target = Path(path) if path else default_log_path(directory)
        scheduler = self.scheduler
        writer = LogSink(target, compression=compression, chunk_size=RECORD_CHUNK_SIZE)
        self.log_path = target
        self.get_logger().info(f'recording to {target}')
        self.recorder_node = rclpy.create_node(
            f'{self.get_name()}_recorder',
            namespace=self.get_namespace(),
            context=self.context,
            start_parameter_services=False,
        )
        recorder = TopicRecorder(
            self.recorder_node,
            writer,
            namespace=self.get_namespace().strip('/') or None,
            clock=lambda: scheduler.sim_time_ns,  # one property, not two, per message
            own=(self.diag_pub,),
            depth=RECORD_DEPTH,
            polled=True,
        )
        recorder.tap(loop_publishers(self.context))
        return recorder

    @property
    def sim_time_ns(self) -> int:
        return self.scheduler.sim_time_ns

    @property
    def k_pub(self) -> int:
        return self.scheduler.k_pub

    # --- the scheduler's TickIO ---------------------------------------------------------------

    def measure(self, k: int) -> None:
        self._check_silence(k, k)  # measurement k is then taken braked
        self._measured = self.sim.measure()

    def _check_silence(self, k: int, braked_from: int) -> None:
        """Brake if the newest command answers a measurement more than ``command_timeout``
        before tick k; ``braked_from``: the first tick whose measurement is then braked."""
        silent = k * self.period_ns - self.last_command_stamp
        if (
            silent > self.outputs.command_timeout_ns
            and self.command_tick >= 0
            and not self.sim.brake_engaged
        ):
            self.log('error', f'no command for {silent * 1e-9:.3f} s: brake engaged')
            self.sim.set_brake(True)
            self.brake_tick = braked_from
            self.brake_engagements += 1
            t_ns = k * self.period_ns  # said at once (a dead controller is worth knowing now)
            self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    def _release_refusal(self, k: int) -> str:
        """Why the command answering tick k may not release the brake ('' if it may): it must
        answer a measurement taken braked, at most ``release_lag`` (and at least a tick) behind
        the newest one (module docstring)."""
        if k < 0:
            return f'no command from {self.gate.expected} yet'
        if k < self.brake_tick:
            return (
                f'the newest command answers tick {k}, measured before the brake engaged (tick '
                f'{self.brake_tick}): it was computed for the platform in motion'
            )
        lag = (self.k_pub - k) * self.period_ns
        allowed = max(self.outputs.release_lag_ns, self.period_ns)
        if lag > allowed:
            return (
                f'the newest command answers a measurement {lag * 1e-9:.3f} s old (more than '
                f'plant.release_lag {allowed * 1e-9:g} s): the loop is not keeping up'
            )
        return ''

    def send_clock(self, t_ns: int) -> None:
        self.clock_pub.publish(self.clock_bytes.encode(t_ns))

    def send_measurement(self, k: int) -> int:
        lengths, rates, forces = self._measured
        js = self.js_bytes.encode(k * self.period_ns, lengths, rates, forces)
        t_pub = pc()
        self.js_pub.publish(js)
        return t_pub

    def send_extras(self, k: int) -> None:
        t_ns = k * self.period_ns
        self.truth_pub.publish(self.writer.pose_bytes(t_ns, self.sim.position, self.sim.rotation))
        if self.tracker is not None:
            data = self.tracker.sample(k, t_ns, self.sim.position, self.sim.rotation)
            if data is not None:
                self.tracker.publisher.publish(data)
        if self.outputs.markers_period_ns and t_ns >= self.next_markers_ns:
            self.next_markers_ns = t_ns + self.outputs.markers_period_ns
            self.markers_pub.publish(
                self.markers.encode(t_ns, self.sim.position, self.sim.rotation)
            )

    def step(self, k: int) -> None:
        """Integrate [t_k, t_k+1] with the held command; the state of tick k+1 is then ready.

        A limit switch or a step that cannot be integrated (a singularity) is a latched fault:
        the brake holds, time goes on, ``/diagnostics`` says why, ``plant/reset`` clears it. A
        tick the plant did not publish (it overslept) is checked for silence here."""
        self._check_silence(k, k + 1)
        was_braked = self.sim.brake_engaged  # a braked step trips no limit switch
        try:
            self.sim.step(self.command)
        except SingularConfigurationError as exc:
            self.sim.hold_step()
            self._fault(f'simulation stopped at a singular configuration: {exc}', k + 1)
        else:
            if (
                not self.fault
                and not was_braked
                and self.sim.brake_engaged
                and self.sim.end_stop_legs.any()
            ):
                legs = [LEG_NAMES[i] for i in np.nonzero(self.sim.end_stop_legs)[0]]
                rho, _ = self.sim.leg_lengths_and_rates()
                where = ', '.join(f'{n} {rho[LEG_NAMES.index(n)]:.6f} m' for n in legs)
                self._fault(f'end stop: {where}: limit switch, brake engaged', k + 1)

    def record(self) -> None:
        """Send what the taps queued to the log writer when due, and every ``RECORD_DRAIN_NS``
        drain the recorder's DDS subscriptions (the topics of other processes, the statuses;
        they wait in their ``RECORD_DEPTH`` queues) and rescan the graph twice a second."""
        rec = self.recorder
        if rec is not None:
            try:
                now = pc()
                if now >= self._next_drain:
                    self._next_drain = now + RECORD_DRAIN_NS
                    rec.drain()
                    rec.maintain(now)
                rec.writer.flush_if_due()
            except Exception as exc:  # the log is lost, the machine is not: keep the loop
                self._recording_failed(exc)

    def _recording_failed(self, exc: Exception) -> None:
        """Recording broke (its writer process died, the disk filled): say so, stop recording,
        keep controlling. A logger must never stop the machine it records."""
        rec, self.recorder = self.recorder, None
        self.recording_error = f'{type(exc).__name__}: {exc}'
        self.get_logger().error(f'recording stopped, the loop goes on: {self.recording_error}')
        try:
            rec.close()
        except Exception as close_exc:
            self.get_logger().error(f'finishing the log: {close_exc!r}')

    def periodic(self) -> None:
        t_ns = self.sim_time_ns
        if t_ns >= self.next_diag_ns:
            self.next_diag_ns = t_ns + self.outputs.diagnostics_period_ns
            self._check_clocks()
            self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    def _check_clocks(self) -> None:
        """Another /clock publisher means another graph on this domain: its plant's clock
        reaches every node here (they take only this plant's). Named in /diagnostics."""
        if self.count_publishers('/clock') <= 1:
            self.other_clocks = ''
            self.second_plant = False
            return
        me = fqn(self.get_namespace(), self.get_name())
        names = sorted(n for n in publishers_by_gid(self, '/clock').values())
        others = list(names)
        if me in others:
            others.remove(me)  # this plant's own publisher (once)
        self.second_plant = me in others
        text = ', '.join(others)
        if text and text != self.other_clocks:
            self.get_logger().error(
                f'other /clock publishers on this domain: {text} (another graph: give it another '
                'namespace, or better another ROS_DOMAIN_ID)'
            )
        self.other_clocks = text

    def recorder_ready(self, waited_ns: int) -> bool:
        """The loop starts once every loop node is known to tick at the plant's rate and mode
        (``TimingCheck``, after the first answer to tick 0: the loop's nodes are all up then;
        a mismatch is a ConfigError, exit 2) and, with recording on, once the recorder has
        subscribed to every topic that has a publisher and each subscription is matched, so the
        log starts complete."""
        if not self.scheduler.handshake_answer_ns or not self.timing_check.update():
            return False
        if self.recorder is None:
            return True
        new, unmatched = self.recorder.discover(), self.recorder.unmatched()
        self.recorder.drain()
        if (new or unmatched) and waited_ns > self.timing.record_wait_ns:
            # A publisher seen in the graph but gone (e.g. a node of a previous run still in
            # discovery): do not wait for it forever.
            self.log('warning', f'starting with recorder topics unmatched: {unmatched}')
            return True
        return not new and not unmatched

    def started(self, waited: bool) -> None:
        if not waited:
            self.get_logger().warning('no command for tick 0: starting without the loop closed')
        self.get_logger().info(f'loop closed: running {self.mode} at {1e9 / self.period_ns:g} Hz')

    def warmed_up(self, k: int) -> None:
        """Realtime: the first ``timing.warmup`` run in lockstep and are left out of the
        statistics. The first ticks through the graph load compiled kernels for the argument
        types they meet (numba specialisations, ~5-20 ms each) and allocate; on a wall-clock grid
        those one-off costs would miss ticks and trip the controller's watchdog, as a real
        machine's software would if its drives were enabled before the loop had run."""
        self._window_first = max(self._window_first, k)
        for key in self._totals:
            self._totals[key] = 0
        self.get_logger().info(f'warm-up done ({k} ticks in lockstep): realtime from tick {k}')

    # --- publishing -------------------------------------------------------------------------

    def _send(self, publisher, msg) -> None:
        """Publish a message and hand the same bytes to the recorder (the loop publishers'
        bytes reach it through their taps)."""
        data = serialize_message(msg)
        publisher.publish(data)
        if self.recorder is not None:
            try:
                self.recorder.record_own(publisher, data=data)
            except Exception as exc:
                self._recording_failed(exc)

    def _fault(self, reason: str, braked_from: int) -> None:
        self.fault = reason
        self.brake_tick = braked_from
        self.brake_engagements += 1
        self.get_logger().error(f'{reason}; latched until plant/reset')
        t_ns = self.sim_time_ns
        self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    def on_reset(self, _request, response):
        """Clear a latched fault and release the brake, into a live loop only: refused, with
        the reason and what to do, while the newest command may not release it
        (``_release_refusal``)."""
        if not self.fault:
            response.success, response.message = True, 'no fault'
            if self.sim.brake_engaged:
                response.message += (
                    f' (brake engaged: no command in time; a command of {self.gate.expected} '
                    'answering a measurement taken braked releases it)'
                )
            return response
        why = self._release_refusal(self.command_tick)
        if why:
            response.success = False
            response.message = (
                f'refused: "{self.fault}" stays latched, brake engaged: {why}; get '
                f'{self.gate.expected} answering every tick again (controller/reset if it '
                'holds), then plant/reset'
            )
            self.log('warning', f'plant/reset {response.message}')
            return response
        cleared = self.fault
        self.fault = ''
        self.sim.set_brake(False)
        self.get_logger().info(f'plant/reset: cleared "{cleared}", brake released')
        response.success, response.message = True, f'cleared: {cleared}'
        return response

    # --- commands ---------------------------------------------------------------------------

    def on_command(self, data: bytes) -> None:
        t_rcv = pc()
        if not self.gate.admit(data):
            self._foreign_command()
            return
        try:
            stamp, _, _, effort = cv.legs_from_joint_state_cdr(
                data, require_position=False, require_effort=True
            )
        except cv.MessageError as exc:
            self._reject(f'bad command: {exc}')
            return
        k, rem = divmod(stamp, self.period_ns)
        if rem:
            self._reject(f'command stamp {stamp} ns is not on a tick')
            return
        if k > self.k_pub:
            self._reject(
                f'command for tick {k} from the future (last published {self.k_pub}): it answers '
                f'a measurement this plant has not sent{self._other_measurements()}'
            )
            return
        if k < 0:  # (a negative stamp indexed the tick statistics from the end: a crash)
            self._reject(f'command stamp {stamp} ns is before the first tick')
            return
        if k > self.command_tick:
            self.command[:] = effort
            self.command_tick = k
            self.last_command_stamp = stamp
            if self.sim.brake_engaged and not self.fault:
                why = self._release_refusal(k)
                if why:
                    self.log('warning', f'command for tick {k} held, brake kept engaged: {why}')
                else:
                    self.log('info', 'commands resumed: brake released')
                    self.sim.set_brake(False)
        self.scheduler.answer(k, t_rcv)

    def _reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_rejection = reason
        self.log('warning', f'{reason}; holding the previous command')

    def _other_measurements(self) -> str:
        """Who else publishes legs/joint_states (a command for a tick not yet published
        answers someone else's measurement)."""
        me = fqn(self.get_namespace(), self.get_name())
        others = sorted(n for n in publishers_by_gid(self, self.js_pub.topic).values() if n != me)
        return f' (legs/joint_states also published by {", ".join(others)})' if others else ''

    def _foreign_command(self) -> None:
        """A command from another publisher than the controller of this loop: refused (the
        held command, and the brake if commands stop, stay as they are) and reported: at once
        for a publisher not reported before, then in every /diagnostics."""
        gate = self.gate
        for event in gate.pop_events():
            self.get_logger().info(event)
        self.log('warning', f'command refused: {gate.reason}')
        if len(gate.foreign) > self.foreign_reported:
            self.foreign_reported = len(gate.foreign)
            self.get_logger().error(
                f'another publisher on legs/effort_command: {gate.reason}; its commands are '
                'refused'
            )
            t_ns = self.sim_time_ns
            self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    # --- the loop ---------------------------------------------------------------------------

    def run(self, executor) -> None:
        """Drive time until ``timing.duration`` or shutdown (called by run_node / bringup)."""
        sched = self.scheduler
        self.realtime = realtime.apply(self.realtime_settings)  # the DDS threads exist now
        for warning in self.realtime.warnings:
            self.get_logger().warning(warning)
        if self.realtime.priority and sched.config.busy_wait_ns:
            # A FIFO thread that polls never yields: the kernel's RT throttling then stops it
            # for 50 ms a second (measured here: a brake each second at 5 kHz). It sleeps in
            # the executor's wait instead, and a FIFO thread wakes up on time.
            sched.config = dataclasses.replace(sched.config, busy_wait_ns=0)
        ok = self.context.ok  # 1.8 µs a call (a lock): checked every 64 iterations
        stop = STOP  # SIGINT/SIGTERM: a request, seen at once (an attribute read)
        n = 0
        try:
            while not stop.signum and (n & 63 or ok()):
                n += 1
                wait = sched.update(pc(), thread_cpu() if sched.needs_cpu_time else 0)
                if wait != NO_WAIT:
                    executor.spin_once(timeout_sec=wait)
                if sched.phase == DONE:
                    break
        finally:
            self.close()

    def _status(self, t_ns: int, final: bool = False) -> DiagnosticStatus:
        # The whole run's statistics only at the end (O(ticks)); in between, the window since
        # the last status, added to running totals, so a status costs the same at t = 1 h.
        n = self.stats.decided
        s = self.stats.summary(self._window_first, n)
        self._window_first = n
        for key in self._totals:
            self._totals[key] += getattr(s, key)
        if final:
            total = self.stats.summary(self.scheduler.counted_from)
        else:
            total = dataclasses.replace(
                s,
                **self._totals,
                latency_p50_us=s.latency_p50_us,
                latency_p99_us=s.latency_p99_us,
                latency_max_us=s.latency_max_us,
            )
        level = 'OK'
        message = f'{self.mode}: {total.ticks} ticks, {total.misses} misses'
        if self.sim.brake_engaged:
            level, message = 'WARN', 'brake engaged: no commands'
        recent = self.gate.foreign_summary(within_ns=FOREIGN_RECENT_NS)
        if recent:
            level = 'WARN' if level == 'OK' else level
            message = f'{message}; commands refused from {recent}'
        if self.other_clocks:
            level = 'ERROR' if self.second_plant else ('WARN' if level == 'OK' else level)
            message = f'{message}; other /clock publishers: {self.other_clocks}'
        out_of_range = self.sim.leg_lengths_out_of_range()
        if np.any(out_of_range):
            level, message = 'ERROR', f'legs out of stroke: {np.nonzero(out_of_range)[0] + 1}'
        if self.fault:
            level, message = 'ERROR', self.fault
        return cv.diagnostic_status(
            'plant',
            level,
            message,
            {
                'mode': self.mode,
                'sim_time': t_ns * 1e-9,
                'ticks': total.ticks,
                'deadline_misses': total.misses,
                'misses_outside_stalls': total.misses_outside_stalls,
                'misses_in_stalls': total.misses_in_stalls,
                'skipped_ticks': total.skipped,
                'paced_ticks': total.paced,
                'vm_stalls': total.stalls,
                # the whole run in the final status, else the window since the last one
                'latency_p50_us': total.latency_p50_us,
                'latency_p99_us': total.latency_p99_us,
                'latency_max_us': total.latency_max_us,
                'final': final,
                'window_latency_p50_us': s.latency_p50_us,
                'window_latency_p99_us': s.latency_p99_us,
                'window_misses': s.misses,
                'rate_hz': 1e9 / self.period_ns,
                'brake': self.sim.brake_engaged,
                'fault': self.fault,
                'brake_engagements': self.brake_engagements,
                'closure_error': self.sim.closure_error(),
                'rejected_commands': self.rejected,
                'last_rejection': self.last_rejection,
                'recording_error': self.recording_error,
                'commanded_by': self.gate.resolve(),
                'foreign_commands': self.gate.refused,
                'second_plant': self.second_plant,
                'foreign_publishers': self.gate.foreign_summary(),
                'other_clocks': self.other_clocks,
                **self.realtime.as_values(),
            },
        )

    def close(self) -> None:
        """Final statistics, the last /diagnostics, and the recorder finalised (idempotent)."""
        if self._closed:
            return
        self._closed = True
        t_ns = self.sim_time_ns
        if self.stats.decided:
            final = cv.diagnostic_array(t_ns, [self._status(t_ns, final=True)])
            if rclpy.ok(context=self.context):
                self._send(self.diag_pub, final)
            elif self.recorder is not None:  # after SIGINT: not published, but in the log
                self.recorder.record_own(self.diag_pub, data=serialize_message(final))
            summary = self.stats.summary(self.scheduler.counted_from).as_dict()
            summary.update(
                mode=self.mode,
                rate_hz=1e9 / self.period_ns,
                sim_time_s=t_ns * 1e-9,
                rejected_commands=self.rejected,
                foreign_commands=self.gate.refused,
                brake_engagements=self.brake_engagements,
                fault=self.fault,
            )
            self.get_logger().info(
                'loop: '
                + json.dumps(
                    {k: (round(v, 3) if isinstance(v, float) else v) for k, v in summary.items()}
                )
            )
            if self.outputs.summary_path:
                text = json.dumps(summary, indent=1, default=float)
                Path(self.outputs.summary_path).write_text(text)
            if self.outputs.trace_path:
                n = self.stats.decided
                np.savez_compressed(
                    self.outputs.trace_path,
                    due=np.asarray(self.stats.due[:n]),
                    published=np.asarray(self.stats.published[:n]),
                    answered=np.asarray(self.stats.answered[:n]),
                    missed=np.asarray(self.stats.missed[:n]),
                    stalls=np.asarray(self.stats.stalls),
                )
        if self.recorder is not None:
            try:
                self.recorder.close()
                self.get_logger().info(f'log finalised: {self.log_path}')
            except Exception as exc:
                self.get_logger().error(f'finishing the log {self.log_path}: {exc!r}')
        self.gate.close()
        if self.recorder_node is not None:
            try:
                self.recorder_node.destroy_node()
            except Exception as exc:  # the context may be gone already (SIGINT)
                self.get_logger().warning(f'destroying the recorder node: {exc!r}')


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
