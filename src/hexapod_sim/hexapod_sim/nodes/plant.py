"""``plant`` node: the simulated 6-UPS and the clock of the whole graph.

Every tick k (t_k = k / timing.rate) it publishes ``/clock``, ``legs/joint_states`` (measured leg
lengths m, rates m/s, applied forces N; names leg_1..leg_6; stamp t_k) and
``platform/pose_truth``; it subscribes ``legs/effort_command`` (the controller's forces, stamped
with the measurement they answer) and integrates [t_k, t_k+1] with the command answering tick k
as soon as it arrives. ``/diagnostics`` carries the rate, loop latency (p50/p99/max), deadline
misses (in total and outside VM stalls); ``visualization/markers`` shows the machine.

Timing (``timing.mode``):
- ``realtime``: ticks on a wall-clock grid (sleep until ``timing.busy_wait`` before the tick, then
  busy-wait, polling the executor). A command missing when tick k+1 is due is a deadline miss; the
  plant then holds the last command (zero-order hold). Ticks the plant itself overslept are
  simulated (held command) but not published, and counted as misses. The first
  ``timing.warmup`` (sim) run in lockstep and are not counted: the graph's first-call costs
  (compiled-kernel loads, ~5-20 ms each) are paid before the deadlines start. ``/clock`` t_k
  goes out once tick k is answered (``timing.clock_after_answer``), so the reference chain it
  drives runs in the tick's slack rather than between the measurement and its command.
- ``lockstep``: tick k+1 is published right after the command answering tick k arrives; after
  ``timing.lockstep_timeout`` (wall) without it the tick is a miss and the last command is held.
  Deterministic: the same run twice gives the same decoded log.
Both start with a handshake: tick 0 is republished until it is answered (the graph is up).

Safety: commands that stop for ``command_timeout`` (sim time) engage the brake (the legs are
locked); a new valid command releases it. A leg leaving its stroke trips its limit switch
(``plant.end_stops``) and a step that cannot be integrated (a singularity) stops the simulation:
both engage the brake as a latched fault, reported on ``/diagnostics`` (ERROR, ``fault``), that
only ``plant/reset`` (std_srvs/Trigger) clears; time goes on meanwhile. A command with wrong
names/sizes, NaN, or a stamp that is no tick is rejected with a diagnostic and the previous
command is held.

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

from hexapod_kinematics.dynamics.closed_chain import SingularConfigurationError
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
)
from hexapod_kinematics.ros.qos import COMMAND_QOS, LOOP_PUB_QOS, LOOP_SUB_QOS
from hexapod_kinematics.rotations import euler_zxz_to_matrix
from hexapod_sim.loop_stats import LoopStats
from hexapod_sim.plant import INTEGRATORS, PlantConfig, PlantSimulator
from hexapod_sim.ros.markers import MarkerBuilder
from hexapod_sim.sensors import SensorConfig

pc = time.perf_counter_ns
thread_cpu = time.thread_time_ns
MODES = ('realtime', 'lockstep')
RECORD_DEPTH = 2000
"""Keep-last depth of the recorder's subscriptions: messages wait there until the loop drains
them (every tick; forced after ``RECORD_MAX_LAG`` ticks), so 2 s of a 1 kHz topic."""
RECORD_CHUNK_SIZE = 64 * 1024
RECORD_MIN_SLACK_NS = 150_000
"""Realtime: the recorder is drained only this long or longer before the next tick is due."""
RECORD_MAX_LAG = 20
"""Realtime: ticks without a drain (the answers keep coming late) before one is forced."""


class PlantNode(Node):
    """Thin shell over ``PlantSimulator``; owns the timing loop (``run``)."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        preset = declare_robot(self)
        self.preset = preset
        self.mode = declare(self, 'timing.mode', 'lockstep', f'one of {MODES}')
        if self.mode not in MODES:
            raise ConfigError(f'timing.mode must be one of {MODES}, got {self.mode!r}')
        self.period_ns = declare_tick_period_ns(self)
        self.duration_ns = round(
            1e9
            * declare(
                self,
                'timing.duration',
                0.0,
                'simulated time to run, s (0: until stopped)',
                0.0,
                1e7,
            )
        )
        self.lockstep_timeout_ns = round(
            1e9
            * declare(
                self,
                'timing.lockstep_timeout',
                0.5,
                'lockstep: wall time to wait for a command before holding, s',
                1e-4,
                60.0,
            )
        )
        self.busy_wait_ns = round(
            1e9
            * declare(
                self,
                'timing.busy_wait',
                1e-3,
                'realtime: busy-wait this long before each tick (sleep before), s',
                0.0,
                1.0,
            )
        )
        self.warmup_ticks = round(
            declare(
                self,
                'timing.warmup',
                0.1,
                'realtime: the first s (sim) run in lockstep, not counted, so every node pays its '
                'first-call costs (compiled-kernel loads) before the deadlines start',
                0.0,
                60.0,
            )
            * 1e9
            / self.period_ns
        )
        self.clock_after_answer = declare(
            self,
            'timing.clock_after_answer',
            True,
            'realtime: publish /clock t_k once tick k is answered (or at its deadline) instead of '
            'before the measurement',
        )
        self.start_timeout_ns = round(
            1e9
            * declare(
                self,
                'timing.start_timeout',
                120.0,
                'wall time to wait for the first command before starting anyway, s',
                0.0,
                1e5,
            )
        )
        self.command_timeout_ns = round(
            1e9
            * declare(
                self,
                'plant.command_timeout',
                0.05,
                'no command for this long (sim) engages the brake, s',
                1e-4,
                60.0,
            )
        )
        p0 = declare(
            self,
            'plant.initial_position',
            preset.geometry.home_position.tolist(),
            'initial position of the platform origin C, m, base frame',
        )
        zxz = declare(
            self,
            'plant.initial_orientation_zxz',
            [0.0, 0.0, 0.0],
            "initial orientation, the book's z-x-z Euler angles (psi, theta, phi), rad",
        )
        actuator = preset.actuator
        sensors = SensorConfig(
            length_resolution=declare(
                self,
                'sensors.length_resolution',
                0.0,
                'leg-length encoder quantum, m (0: ideal)',
                0.0,
                1.0,
            ),
            length_noise_std=declare(
                self,
                'sensors.length_noise_std',
                0.0,
                'leg-length noise standard deviation, m',
                0.0,
                1.0,
            ),
            rate_noise_std=declare(
                self,
                'sensors.rate_noise_std',
                0.0,
                'leg-rate noise standard deviation, m/s',
                0.0,
                10.0,
            ),
            force_noise_std=declare(
                self,
                'sensors.force_noise_std',
                0.0,
                'leg-force noise standard deviation, N',
                0.0,
                1e4,
            ),
            seed=declare(self, 'sensors.seed', 0, 'noise seed', 0, 2**31 - 1),
        )
        try:
            config = PlantConfig(
                dt=self.period_ns * 1e-9,
                integrator=declare(self, 'plant.integrator', 'rk4', f'one of {INTEGRATORS}'),
                force_max=declare(
                    self,
                    'actuator.force_max',
                    float(actuator.get('force_max', 1e6)),
                    'force saturation of every leg, N',
                    0.0,
                    1e9,
                ),
                viscous_friction=declare(
                    self,
                    'actuator.viscous_friction',
                    float(actuator.get('viscous_friction', 0.0)),
                    'viscous friction of every leg, N s/m',
                    0.0,
                    1e9,
                ),
                coulomb_friction=declare(
                    self,
                    'actuator.coulomb_friction',
                    float(actuator.get('coulomb_friction', 0.0)),
                    'Coulomb friction of every leg, N',
                    0.0,
                    1e9,
                ),
                sensors=sensors,
                end_stops=declare(
                    self,
                    'plant.end_stops',
                    True,
                    'limit switches at the stroke ends engage the brake (latched until '
                    'plant/reset)',
                ),
                payload=preset.payload.with_mass(
                    declare(
                        self,
                        'payload.mass',
                        float(preset.payload.mass),
                        'true payload mass carried by the platform, kg',
                        0.0,
                        1e5,
                    ),
                    declare(
                        self,
                        'payload.com',
                        [float(x) for x in preset.payload.com],
                        'true payload centre of mass, platform frame, m',
                    ),
                ),
            )
            self.sim = PlantSimulator(preset, config)
            self.sim.reset(np.asarray(p0, dtype=float), euler_zxz_to_matrix(*zxz))
        except ValueError as exc:
            raise ConfigError(f'plant: {exc}') from None
        self.diag_period_ns = round(
            1e9
            * declare(
                self,
                'plant.diagnostics_period',
                0.5,
                '/diagnostics period, s (sim)',
                0.01,
                60.0,
            )
        )
        self.markers_period_ns = round(
            1e9
            * declare(
                self,
                'plant.markers_period',
                0.05,
                'period of visualization/markers, s (sim; 0: off)',
                0.0,
                60.0,
            )
        )
        self.trace_path = declare(
            self, 'plant.trace_path', '', 'write per-tick wall times (npz) for timing analysis'
        )
        self.summary_path = declare(
            self,
            'plant.summary_path',
            '',
            'write the run loop statistics to this JSON file',
        )

        self.stats = LoopStats(self.period_ns)
        self._window_first = 0
        self._totals = dict.fromkeys(
            ('ticks', 'answered', 'misses', 'misses_in_stalls', 'skipped'), 0
        )
        self.command = self.sim.applied_forces.copy()
        self.command_tick = -1
        self.last_command_stamp = 0
        self.k_pub = -1
        self.k_ready = 0  # the state for this tick is integrated
        self.rejected = 0
        self.brake_engagements = 0
        self.fault = ''  # a latched fault (limit switch, singularity): brake held until reset
        self.log = ThrottledLog(self)
        self.last_rejection = ''
        self.next_diag_ns = 0
        self.next_markers_ns = 0
        self.finished = False
        self.lockstep_now = self.mode == 'lockstep'  # publish tick k+1 on the answer to tick k
        self.defer_clock = False  # realtime (after start-up and warm-up): see _flush_clock
        self.clock_pending = -1  # the /clock stamp waiting for its tick's answer
        self.counted_from = 0  # ticks before this one (the realtime warm-up) are not counted
        self.running = False  # False during the start handshake
        self.handshake_answer_ns = 0  # the latest answer to tick 0 during the handshake
        self.record_wait_ns = 5_000_000_000  # the most the start waits for the recorder's matches
        self._closed = False

        self.clock_bytes = cdr.ClockEncoder()
        self.js_bytes = cdr.JointStateEncoder(LEG_NAMES)
        self.writer = cv.PoseWriter()
        self.clock_pub = self.create_publisher(Clock, '/clock', LOOP_PUB_QOS)
        self.js_pub = self.create_publisher(JointState, 'legs/joint_states', LOOP_PUB_QOS)
        self.truth_pub = self.create_publisher(PoseStamped, 'platform/pose_truth', LOOP_PUB_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.markers_pub = self.create_publisher(MarkerArray, 'visualization/markers', COMMAND_QOS)
        self.markers = MarkerBuilder(
            preset.geometry.base_points,
            preset.geometry.platform_points,
            float(preset.limits.get('leg_radius', 0.01)),
            float(np.min(preset.geometry.leg_length_min)) * 0.5,
        )
        self.create_subscription(
            JointState, 'legs/effort_command', self.on_command, LOOP_SUB_QOS, raw=True
        )
        self.create_service(Trigger, 'plant/reset', self.on_reset)

        self.recorder = None
        self.recorder_node = None
        self.k_recorded = -1  # the last tick after which the recorder was drained
        if declare(self, 'recording.enabled', True, 'record the graph to an MCAP file'):
            self.recorder = self._make_recorder(
                declare(
                    self, 'recording.path', '', 'MCAP file (empty: <directory>/<UTC stamp>.mcap)'
                ),
                declare(self, 'recording.directory', 'runs', 'directory of the default log path'),
                declare(self, 'recording.compression', 'zstd', "'zstd', 'lz4' or 'none'"),
            )

    def _make_recorder(self, path: str, directory: str, compression: str):
        """A polled recorder on a node of its own that no executor spins: the loop drains it
        when it has time (``_record``), so recording adds no callback to the loop's path."""
        from hexapod_sim.mcap_log import LogWriter, default_log_path
        from hexapod_sim.ros.recorder import TopicRecorder

        target = Path(path) if path else default_log_path(directory)
        # Written by this thread in the loop's slack (no writer thread to contend for the GIL:
        # that cost the composed lockstep loop ~40 % here), in 64 KiB chunks (~0.5 ms to close).
        writer = LogWriter(
            target,
            compression=compression,
            background=False,
            deferred=True,
            chunk_size=RECORD_CHUNK_SIZE,
        )
        self.log_path = target
        self.get_logger().info(f'recording to {target}')
        self.recorder_node = rclpy.create_node(
            f'{self.get_name()}_recorder',
            namespace=self.get_namespace(),
            context=self.context,
            start_parameter_services=False,
        )
        return TopicRecorder(
            self.recorder_node,
            writer,
            namespace=self.get_namespace().strip('/') or None,
            clock=lambda: self.sim_time_ns,
            own=(self.clock_pub, self.js_pub, self.truth_pub, self.diag_pub, self.markers_pub),
            depth=RECORD_DEPTH,
            polled=True,
        )

    def _record(self) -> None:
        """Drain the recorder's subscriptions (and rescan the graph twice a second)."""
        rec = self.recorder
        if rec is not None:
            rec.drain()
            rec.writer.flush_if_due()
            rec.maintain(pc())
            self.k_recorded = self.k_pub

    @property
    def sim_time_ns(self) -> int:
        return max(self.k_pub, 0) * self.period_ns

    # --- publishing a tick ------------------------------------------------------------------

    def _send(self, publisher, msg) -> None:
        """Publish a message (or its CDR bytes) and hand the same bytes to the recorder."""
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        publisher.publish(data)
        if self.recorder is not None:
            self.recorder.record_own(publisher, data=data)

    def _publish_tick(self, k: int, due_ns: int) -> None:
        t_ns = k * self.period_ns
        self.k_pub = k
        silent = t_ns - self.last_command_stamp
        if (
            silent > self.command_timeout_ns
            and self.command_tick >= 0
            and not self.sim.brake_engaged
        ):
            self.log('error', f'no command for {silent * 1e-9:.3f} s: brake engaged')
            self.sim.set_brake(True)
            self.brake_engagements += 1
        lengths, rates, forces = self.sim.measure()
        self._flush_clock()
        if self.defer_clock:
            self.clock_pending = t_ns  # sent once tick k is answered (see _flush_clock)
        else:
            self._send(self.clock_pub, self.clock_bytes.encode(t_ns))
        js = self.js_bytes.encode(t_ns, lengths, rates, forces)
        t_pub = pc()
        self._send(self.js_pub, js)
        self.stats.tick(k, due_ns or t_pub, t_pub)
        self._send(
            self.truth_pub, self.writer.pose_bytes(t_ns, self.sim.position, self.sim.rotation)
        )
        if self.markers_period_ns and t_ns >= self.next_markers_ns:
            self.next_markers_ns = t_ns + self.markers_period_ns
            self._send(
                self.markers_pub, self.markers.encode(t_ns, self.sim.position, self.sim.rotation)
            )
        if self.duration_ns and t_ns >= self.duration_ns:
            self.finished = True

    def _flush_clock(self) -> None:
        """Realtime: ``/clock`` t_k goes out when tick k's command is in (or at its deadline),
        not before the measurement. Everything the clock drives (the trajectory's reference for
        tick k+1, then guard and ik) then runs in the tick's slack: in one process on one
        executor, which runs callbacks in arrival order, it would otherwise sit between the
        measurement and the command that answers it. The reference is published a tick ahead,
        so it is still in before it is needed."""
        if self.clock_pending >= 0:
            self._send(self.clock_pub, self.clock_bytes.encode(self.clock_pending))
            self.clock_pending = -1

    def _step(self, k: int, command: np.ndarray) -> None:
        """Integrate [t_k, t_k+1] with ``command``; the state of tick k+1 is then ready.

        A limit switch or a step that cannot be integrated (a singularity) is a latched fault:
        the brake holds, time goes on, ``/diagnostics`` says why, ``plant/reset`` clears it."""
        try:
            self.sim.step(command)
        except SingularConfigurationError as exc:
            self.sim.hold_step()
            self._fault(f'simulation stopped at a singular configuration: {exc}')
        else:
            if not self.fault and self.sim.brake_engaged and self.sim.end_stop_legs.any():
                legs = [LEG_NAMES[i] for i in np.nonzero(self.sim.end_stop_legs)[0]]
                rho, _ = self.sim.leg_lengths_and_rates()
                where = ', '.join(f'{n} {rho[LEG_NAMES.index(n)]:.6f} m' for n in legs)
                self._fault(f'end stop: {where}: limit switch, brake engaged')
        self.k_ready = k + 1

    def _fault(self, reason: str) -> None:
        self.fault = reason
        self.brake_engagements += 1
        self.get_logger().error(f'{reason}; latched until plant/reset')
        t_ns = self.sim_time_ns
        self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    def on_reset(self, _request, response):
        if not self.fault:
            response.success, response.message = True, 'no fault'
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
            self._reject(f'command for tick {k} from the future (last published {self.k_pub})')
            return
        if not self.running and k == 0:
            self.handshake_answer_ns = t_rcv
        first = self.stats.answer(k, t_rcv)
        if first and k == self.k_pub:
            self._flush_clock()
        if k > self.command_tick:
            self.command[:] = effort
            self.command_tick = k
            self.last_command_stamp = stamp
            if self.sim.brake_engaged and not self.fault:
                self.log('info', 'commands resumed: brake released')
                self.sim.set_brake(False)
        if first and k == self.k_pub and self.k_ready == k and self.running:
            self._step(k, effort)
            if self.lockstep_now and not self.finished:
                self.stats.close_tick(k, None)
                self._publish_tick(k + 1, 0)

    def _reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_rejection = reason
        self.log('warning', f'{reason}; holding the previous command')

    # --- the loop ---------------------------------------------------------------------------

    def run(self, executor) -> None:
        """Drive time until ``timing.duration`` or shutdown (called by run_node / bringup)."""
        try:
            if self._handshake(executor):
                if self.mode == 'lockstep':
                    self._run_lockstep(executor)
                else:
                    self._warm_up(executor)
                    self._run_realtime(executor)
                self._drain(executor)
        finally:
            self.close()

    def _drain(self, executor, wall_s: float = 0.5) -> None:
        """At the end of the run, let the last tick's answer arrive (so the log is complete)."""
        self._flush_clock()
        k = self.k_pub
        deadline = pc() + int(wall_s * 1e9)
        while rclpy.ok(context=self.context) and pc() < deadline:
            if k < len(self.stats.answered) and self.stats.answered[k]:
                break
            executor.spin_once(timeout_sec=0.01)
        executor.spin_once(timeout_sec=0.0)

    def _handshake(self, executor) -> bool:
        """Publish tick 0 until the loop answers it (every node is up), or the start timeout.

        With recording on, the answer only counts once the recorder has subscribed to every topic
        that has a publisher and each subscription is matched, so the log starts complete.
        """
        started = pc()
        deadline = started + self.start_timeout_ns
        next_send = 0
        ready_since = 0  # the first tick-0 publication made while the recorder was ready
        while rclpy.ok(context=self.context):
            now = pc()
            if now >= deadline:
                self.get_logger().warning(
                    'no command for tick 0: starting without the loop closed'
                )
                break
            ready = self.recorder is None
            if not ready:
                new, unmatched = self.recorder.discover(), self.recorder.unmatched()
                self.recorder.drain()
                ready = not new and not unmatched
                if not ready and now - started > self.record_wait_ns:
                    # A publisher seen in the graph but gone (e.g. a node of a previous run still
                    # in discovery): do not wait for it forever.
                    self.log('warning', f'starting with recorder topics unmatched: {unmatched}')
                    ready = True
            if not ready:
                ready_since = 0
            elif ready_since and self.handshake_answer_ns > ready_since:
                break
            if now >= next_send:
                self._publish_tick(0, 0)
                if ready and not ready_since:
                    ready_since = pc()
                next_send = now + 100_000_000
            executor.spin_once(timeout_sec=0.01)
        else:
            return False
        self.running = True
        self._step(0, self.command)
        self.get_logger().info(f'loop closed: running {self.mode} at {1e9 / self.period_ns:g} Hz')
        return True

    def _warm_up(self, executor) -> None:
        """Realtime: the first ``timing.warmup`` run in lockstep and are left out of the
        statistics. The first ticks through the graph load compiled kernels for the argument
        types they meet (numba specialisations, ~5-20 ms each) and allocate; on a wall-clock grid
        those one-off costs would miss ticks and trip the controller's watchdog, as a real
        machine's software would if its drives were enabled before the loop had run."""
        if self.warmup_ticks <= 0 or self.finished:
            return
        self.lockstep_now = True
        self._run_lockstep(executor, until=self.warmup_ticks)
        self.lockstep_now = False
        k = self.k_pub
        self.counted_from = k  # decided at tick k+1's deadline, on the wall clock
        self._window_first = max(self._window_first, k)
        for key in self._totals:
            self._totals[key] = 0
        self.get_logger().info(f'warm-up done ({k} ticks in lockstep): realtime from tick {k}')

    def _run_lockstep(self, executor, until: int | None = None) -> None:
        if not self.finished and self.k_pub == 0:
            self.stats.close_tick(0, None)
            self._publish_tick(1, 0)
        recording = self.recorder is not None
        ok = self.context.ok  # 1.8 µs a call (a lock): checked every 64 iterations;
        n = 0  # spin_once raises ExternalShutdownException on SIGINT/SIGTERM anyway
        end = until if until is not None else 1 << 62
        while not self.finished and self.k_pub < end and (n & 63 or ok()):
            n += 1
            executor.spin_once(timeout_sec=0.002)
            k = self.k_pub
            if recording and k != self.k_recorded:  # once a tick, while the graph computes
                self._record()
            if self.k_ready <= k and pc() - self.stats.published[k] > self.lockstep_timeout_ns:
                self.stats.close_tick(k, None)
                self._step(k, self.command)
                self._publish_tick(k + 1, 0)
            self._periodic()
        # The last published tick is not decided: the run ended before its answer was due.

    def _run_realtime(self, executor) -> None:
        P = self.period_ns
        self.defer_clock = self.clock_after_answer
        k = self.k_pub + 1  # tick 1 (or the one after the warm-up) is due one period from now
        origin = pc() - (k - 1) * P
        busy = self.busy_wait_ns
        recording = self.recorder is not None
        ok = self.context.ok
        n = 0
        wake = 0
        while not self.finished and (n & 63 or ok()):
            n += 1
            now = pc()
            self.stats.loop(now, thread_cpu(), wake)
            due = origin + k * P
            rem = due - now
            wake = 0
            if recording and self.k_recorded < k - 1 and rem > RECORD_MIN_SLACK_NS:
                answered = self.stats.answered[k - 1] if k - 1 < len(self.stats.answered) else 0
                if answered or k - 1 - self.k_recorded >= RECORD_MAX_LAG:
                    self._record()  # the slack after the answer (or forced: never lose any)
                    continue
            if rem > busy:
                wake = now + rem - busy
                executor.spin_once(timeout_sec=(rem - busy) * 1e-9)
                continue
            if rem > 0:
                executor.spin_once(timeout_sec=0.0)
                continue
            late = -rem // P
            for _ in range(late):  # overslept: simulate the lost ticks, do not publish them
                self._close_realtime(k - 1, due - late * P)
                self.stats.tick(k, due, 0)
                self._step(k, self.command)
                k += 1
            self._close_realtime(k - 1, origin + k * P)
            self._publish_tick(k, origin + k * P)
            k += 1
            self._periodic()

    def _close_realtime(self, k: int, deadline_ns: int | None) -> None:
        """Decide tick k at the deadline (tick k+1 due); integrate it if its command never came."""
        if k < 0 or k >= len(self.stats.missed):
            return
        self.stats.close_tick(k, deadline_ns)
        if self.k_ready <= k:
            self._step(k, self.command)

    def _periodic(self) -> None:
        t_ns = self.sim_time_ns
        if t_ns >= self.next_diag_ns:
            self.next_diag_ns = t_ns + self.diag_period_ns
            self._send(self.diag_pub, cv.diagnostic_array(t_ns, [self._status(t_ns)]))

    def _status(self, t_ns: int, final: bool = False) -> DiagnosticStatus:
        # The whole run's statistics only at the end (O(ticks)); in between, the window since
        # the last status, added to running totals, so a status costs the same at t = 1 h.
        n = self.stats.decided
        s = self.stats.summary(self._window_first, n)
        self._window_first = n
        for key in self._totals:
            self._totals[key] += getattr(s, key)
        if final:
            total = self.stats.summary(self.counted_from)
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
            summary = self.stats.summary(self.counted_from).as_dict()
            summary.update(
                mode=self.mode,
                rate_hz=1e9 / self.period_ns,
                sim_time_s=t_ns * 1e-9,
                rejected_commands=self.rejected,
                brake_engagements=self.brake_engagements,
                fault=self.fault,
            )
            self.get_logger().info(
                'loop: '
                + json.dumps(
                    {k: (round(v, 3) if isinstance(v, float) else v) for k, v in summary.items()}
                )
            )
            if self.summary_path:
                Path(self.summary_path).write_text(json.dumps(summary, indent=1, default=float))
            if self.trace_path:
                n = self.stats.decided
                np.savez_compressed(
                    self.trace_path,
                    due=np.asarray(self.stats.due[:n]),
                    published=np.asarray(self.stats.published[:n]),
                    answered=np.asarray(self.stats.answered[:n]),
                    missed=np.asarray(self.stats.missed[:n]),
                    stalls=np.asarray(self.stats.stalls),
                )
        if self.recorder is not None:
            self.recorder.close()
            self.get_logger().info(f'log finalised: {self.log_path}')
        if self.recorder_node is not None:
            try:
                self.recorder_node.destroy_node()
            except Exception as exc:  # the context may be gone already (SIGINT)
                self.get_logger().warning(f'destroying the recorder node: {exc!r}')


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
