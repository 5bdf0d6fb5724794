"""The controller's loop policy, no ROS: when to answer which tick, and when to hold.

``ServoLoop`` takes the controller's inputs as they arrive (all stamped with plant ticks) and says
when a command is due and what it is; the node only converts messages and publishes what it
returns. Its parts:

- ``TickJoin`` joins the estimate (pose and twist of tick k, from the direct kinematics) with the
  references of ticks k and k+1 (the guard's, a tick ahead): the force is held over
  [t_k, t_k+1], so the feed-forward is the interval's mean acceleration. With
  ``wait_for_reference`` (lockstep) it waits for both references, so no result depends on which
  process ran first; otherwise (realtime) it takes the newest reference not after tick k. It only
  ever answers the newest complete estimate: a tick the loop fell behind on is not worth answering.
- ``Watchdog``: after the first command, an input is stale, a reason to hold, when it is older
  than its timeout (sim time) **and** the controller has seen ``min_measurements`` measurements
  since it last advanced. Age alone is not enough: when the host stalls, or an overloaded graph
  in one process spends 10 ms on something else, sim time runs on for every node at once, and
  the estimate is old only because nobody ran; a dead observer misses measurement after
  measurement. Age is judged at the measurement before the newest one: after a stall the
  newest measurement can reach the controller before the estimate computed from it.
- ``MeasurementSilence`` (realtime): no measurement at all for ``measurement_timeout`` while
  the controller runs (a cut link, a dead plant) holds too; ``Watchdog`` alone never judges then.
- A gap of more than ``brake_timeout_ns`` (the plant's ``plant.command_timeout``) between the
  tick answered last and a new measurement is a reason to hold at once: the host stalled or the
  loop was starved that long, so the plant has braked (it brakes when the newest command answers
  a measurement that old). The reference went on meanwhile without the platform; answering with
  the control law would step towards it (saturated forces on a 1 kg platform, which a further
  stall holds open-loop: found by the fuzzer on a loaded host, 33 mm into the lower stops in
  45 ms). Held, the answer is the leg hold at the braked lengths, which releases the brake
  without moving; ``controller/reset`` resumes from the measured pose.
- A following error beyond ``max_following_error`` (m, rad; ``computed_torque`` mode, whose
  errors are micrometres when it works) holds at once, as a drive's following-error limit
  does: a loop that does not keep up (answers held for several ticks on an overloaded host)
  oscillates with a growing amplitude up to the force limit long before it reaches the stops.
- An estimate the observer withholds because its certificate refused it (``estimate_refused``:
  another assembly mode cannot be excluded) is a reason to hold at once, on the tick it names:
  the hold answers that tick with the legs held at that tick's measured lengths, whichever of the
  two messages (the measurement, the observer's status) arrives first.
- ``ServoLoop``: the modes (``computed_torque``, ``pd``, ``hold``), the latched hold (legs held at
  their measured lengths, no direct kinematics needed) and its reset, around the control law
  (``computed_torque.ComputedTorqueController``).
- The answer interval: each answer's distance from the one before (ticks it could not answer),
  rising at once, falling back by ``INTERVAL_RELEASE`` an answer; the law's gains follow it
  (``ComputedTorqueController.schedule``: past the design interval its bandwidth falls as 1/Δ,
  so a loop that cannot keep its rate gets softer instead of unstable).
- Joining a running loop (a controller restarted, e.g. by ``bringup --respawn``, whose first
  answer is for a tick after 0): if the platform is farther from the reference than
  ``join_tolerance`` it holds instead (the platform was braked or held where it was while the
  controller was gone, and the reference may have moved on); tracking from there would be a step
  at the force limit. ``controller/reset`` resumes. At the graph's start (tick 0) nothing changes.

Resuming from a hold never steps: while the legs are held the reference goes on without the
platform, so ``reset`` does not switch back at once. It asks for the reference to restart at the
measured pose (``resume_pose``: the trajectory node re-bases on it) and the loop leaves the hold
only when the reference it receives is at rest there (``RESUME_POSITION_TOLERANCE``,
``RESUME_ANGLE_TOLERANCE``); the error is then ~0 and the law starts from rest. If that does not
happen within ``resume_timeout_ns`` the hold stays, with the reason.

Stamps: a measurement older than the newest one changes nothing (``hexapod_kinematics.stamps``
rules are applied by the node); an estimate is answered only once the measurement it estimates
has been seen (an estimate stamped ahead of every measurement is not the plant's tick).

Like ros2_controllers' ``update(time, period)``, time is the inputs' stamps (integer ns); there is
no clock here.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict

import numpy as np

from hexapod_control.computed_torque import MODES, ComputedTorqueController
from hexapod_kinematics.rotations import rotation_angle_between

ESTIMATE_WITHHELD = 'the observer withholds its estimate'
"""In ``reset``'s answer while the estimates stay withheld (``hexapod_control.recovery``)."""

BUFFER = 256
"""Inputs kept per kind while they wait to be joined."""
RESUME_POSITION_TOLERANCE = 1e-4
"""m: the reference must be this close to the measured pose to leave a hold."""
RESUME_ANGLE_TOLERANCE = 1e-3
"""rad: likewise for the orientation."""
RESUME_REST_TOLERANCE = 1e-6
"""m/s and rad/s: the reference must be at rest."""
INTERVAL_RELEASE = 0.05
"""Per answer: how fast the answer interval the gains are scheduled on (``schedule``) comes back
down after the loop answered late; it goes up at once."""
INTERVAL_CAP = 20
"""Ticks: an answer interval counts at most this long (a stall of seconds is not a rate)."""
RESUME_LEG_RATE = 1e-4
"""m/s: ``reset`` resumes only once every leg is at rest (a hold engaged during a move settles
first), so the pose the reference restarts at is still where the platform is when it resumes."""


@dataclasses.dataclass(frozen=True)
class Command:
    """A command to send: leg forces ``tau`` (6,) N answering the measurement stamped ``stamp``
    (the law's output buffer: encode it before the next update)."""

    stamp: int
    tau: np.ndarray
    hold: bool


class TickJoin:
    """Estimates (pose + twist) and references by plant tick, joined for one answer."""

    def __init__(self, period_ns: int, wait_for_reference: bool, buffer: int = BUFFER):
        self.period_ns = int(period_ns)
        self.wait_for_reference = bool(wait_for_reference)
        self.buffer = int(buffer)
        self.poses: OrderedDict[int, tuple] = OrderedDict()
        self.twists: OrderedDict[int, np.ndarray] = OrderedDict()
        self.references: OrderedDict[int, tuple] = OrderedDict()
        self.latest_reference_ns = -1
        self.latest_estimate_ns = -1
        """The newest tick with both parts of its estimate."""
        self.last_pose: tuple = (None, None)
        """(p, R) of the pose estimate received last (kept when its tick is answered)."""

    def _put(self, buf: OrderedDict, stamp: int, value) -> None:
        buf[stamp] = value
        if len(buf) > self.buffer:
            buf.popitem(last=False)

    def add_pose(self, stamp: int, p: np.ndarray, R: np.ndarray) -> None:
        self._put(self.poses, stamp, (p, R))
        self.last_pose = (p, R)

    def add_twist(self, stamp: int, twist: np.ndarray) -> None:
        self._put(self.twists, stamp, twist)
        if stamp in self.poses:
            self.latest_estimate_ns = max(self.latest_estimate_ns, stamp)

    def add_reference(self, stamp: int, reference: tuple) -> None:
        """``reference`` = (p_d, R_d, W_d, Ẇ_d) at ``stamp``."""
        self._put(self.references, stamp, reference)
        self.latest_reference_ns = max(self.latest_reference_ns, stamp)

    def ready(self, after_ns: int, upto_ns: int | None = None):
        """The newest complete estimate after ``after_ns`` (and not after ``upto_ns``) with its
        references: (stamp, (p, R), twist, (p_d, R_d, W_d, Ẇ_d)), the feed-forward already the
        interval's mean; None while something it needs is missing."""
        ready = [
            s
            for s in self.twists
            if s > after_ns and s in self.poses and (upto_ns is None or s <= upto_ns)
        ]
        if not ready:
            return None
        stamp = ready[-1]
        ref = self._reference_for(stamp)
        following = self.references.get(stamp + self.period_ns)
        if ref is None or (following is None and self.wait_for_reference):
            return None  # lockstep: wait for the references of this tick and the next
        p_d, R_d, twist_d, accel_d = ref
        if following is not None:
            # The force is held over [t_k, t_k+1]: feed forward the interval's mean acceleration.
            accel_d = 0.5 * (accel_d + following[3])
        return stamp, self.poses[stamp], self.twists[stamp], (p_d, R_d, twist_d, accel_d)

    def _reference_for(self, stamp: int):
        ref = self.references.get(stamp)
        if ref is not None or self.wait_for_reference:
            return ref
        older = [s for s in self.references if s <= stamp]
        return self.references[older[-1]] if older else None

    def newest_pose(self) -> tuple:
        """(p, R) of the newest pose estimate not yet answered, else of the one received last;
        (None, None) without one."""
        return self.poses[next(reversed(self.poses))] if self.poses else self.last_pose

    def newest_reference(self):
        """(p_d, R_d, W_d, Ẇ_d) of the newest reference, None without one."""
        return self.references[next(reversed(self.references))] if self.references else None

    def clear(self) -> None:
        """Forget every input (the measurement stream restarted)."""
        self.poses.clear()
        self.twists.clear()
        self.references.clear()
        self.latest_reference_ns = -1
        self.latest_estimate_ns = -1
        self.last_pose = (None, None)

    def answered(self, stamp: int) -> None:
        """Tick ``stamp`` is answered: drop the estimates up to it and the references before it
        (keeping at least one)."""
        for buf in (self.poses, self.twists):
            while buf and next(iter(buf)) <= stamp:
                buf.popitem(last=False)
        while len(self.references) > 1 and next(iter(self.references)) < stamp:
            self.references.popitem(last=False)


class Watchdog:
    """Stale inputs: the estimate or the reference older than its timeout at a measurement, with
    ``min_measurements`` measurements seen since it last advanced (module docstring)."""

    def __init__(
        self, estimate_timeout_ns: int, reference_timeout_ns: int, min_measurements: int = 5
    ):
        self.estimate_timeout_ns = int(estimate_timeout_ns)
        self.reference_timeout_ns = int(reference_timeout_ns)
        self.min_measurements = int(min_measurements)

    def stale(
        self,
        stamp: int,
        latest_estimate_ns: int,
        latest_reference_ns: int,
        since_estimate: int | None = None,
        since_reference: int | None = None,
    ) -> str | None:
        """Why the inputs are stale at the measurement stamped ``stamp``, or None if fresh.
        ``since_*``: measurements seen since that input last advanced (None: not counted)."""
        n = self.min_measurements
        if stamp - latest_estimate_ns > self.estimate_timeout_ns and (
            since_estimate is None or since_estimate >= n
        ):
            return f'estimate stale ({(stamp - latest_estimate_ns) * 1e-9:.3f} s)'
        if stamp - latest_reference_ns > self.reference_timeout_ns and (
            since_reference is None or since_reference >= n
        ):
            return f'reference stale ({(stamp - latest_reference_ns) * 1e-9:.3f} s)'
        return None


class MeasurementSilence:
    """Realtime: the measurements stopped while this process ran (a cut link to the plant's
    host, a dead plant). ``Watchdog`` cannot see it: it runs at measurements, and when none
    come the estimate is never judged (after the link is back, the measurement and its estimate
    resume together, so nothing looks old). Fed with a steady clock (integer ns): ``measured``
    at every measurement, ``update`` from a timer; ``update`` returns the hold reason once the
    newest measurement is ``timeout_ns`` old.

    Silence counts only while this process runs: an ``update`` more than ``late_ns`` after the
    previous one means the process did not (the host stalled it, and the measurements of that
    time may still be in its queue), so the silence restarts there, as ``Watchdog`` does not
    count age a stall made either. Before the first measurement, or with ``timeout_ns`` 0,
    nothing is judged.
    """

    def __init__(self, timeout_ns: int, late_ns: int):
        self.timeout_ns = int(timeout_ns)
        self.late_ns = int(late_ns)
        self.since_ns: int | None = None  # the newest measurement, or the end of a stall
        self.previous_update_ns: int | None = None

    def measured(self, now_ns: int) -> None:
        self.since_ns = now_ns

    def update(self, now_ns: int) -> str | None:
        """The reason to hold at ``now_ns``, or None."""
        previous, self.previous_update_ns = self.previous_update_ns, now_ns
        if self.timeout_ns <= 0 or self.since_ns is None:
            return None
        if previous is not None and now_ns - previous > self.late_ns:
            self.since_ns = max(self.since_ns, now_ns)  # this process did not run meanwhile
        silent = now_ns - self.since_ns
        if silent < self.timeout_ns:
            return None
        return (
            f'estimate stale: no measurement for {silent * 1e-9:.3f} s '
            '(the plant, or the link to its host, is gone)'
        )


class ServoLoop:
    """When to answer which tick, and when to hold, around the control law ``law``.

    Feed it with ``pose``, ``twist``, ``reference`` and ``measurement``; each of the last three
    returns the ``Command`` to send now, or None. ``mode`` is one of ``computed_torque.MODES``;
    ``hold_reason`` says why the watchdog holds ('' when it does not).
    """

    def __init__(
        self,
        law: ComputedTorqueController,
        period_ns: int,
        wait_for_reference: bool,
        estimate_timeout_ns: int,
        reference_timeout_ns: int,
        mode: str = 'computed_torque',
        min_measurements: int = 5,
        join_tolerance: tuple[float, float] = (1e-3, 1e-2),
        resume_timeout_ns: int = 1_000_000_000,
        brake_timeout_ns: int = 0,
        max_following_error: tuple[float, float] | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
        self.join_tolerance = (float(join_tolerance[0]), float(join_tolerance[1]))
        """(m, rad): the most the platform may be from the reference when joining a running
        loop without holding (module docstring)."""
        self.law = law
        self.join = TickJoin(period_ns, wait_for_reference)
        self.watchdog = Watchdog(estimate_timeout_ns, reference_timeout_ns, min_measurements)
        self.since_estimate = 0  # measurements seen since the estimate last advanced
        self.since_reference = 0
        self.mode = mode
        self.hold_reason = ''
        self.started = False  # the first command has been sent
        self.last_answered_ns = -1
        self.measured: tuple | None = None  # (stamp, lengths, rates), the newest
        self.newest_measurement_ns = -1
        self.resume_timeout_ns = int(resume_timeout_ns)
        self.brake_timeout_ns = int(brake_timeout_ns)
        self.max_following_error = max_following_error
        """(m, rad) beyond which ``computed_torque`` holds (module docstring); None: off."""
        """A gap between answers longer than this (the plant's command timeout) holds; 0: off."""
        self.resuming = ''  # the mode to resume once the reference is at the measured pose
        self.resume_pose: tuple | None = None  # (p, R) the reference is asked to restart at
        self._resume_deadline = 0
        self.resumes = 0  # resumes asked for (each one a new re-base of the reference)
        self.events: list[str] = []  # mode changes for the node to report
        self.refused: tuple[int, str] | None = None  # (stamp, why): an estimate withheld
        self.refused_ns = -1  # the newest tick whose estimate was withheld
        self.refusal = ''  # the observer's reason for it
        self.interval_ns = float(period_ns)  # the answer interval the gains follow

    # --- inputs ---------------------------------------------------------------------------

    def pose(self, stamp: int, p: np.ndarray, R: np.ndarray) -> None:
        self.join.add_pose(stamp, p, R)

    def twist(self, stamp: int, twist: np.ndarray) -> Command | None:
        before = self.join.latest_estimate_ns
        self.join.add_twist(stamp, twist)
        if self.join.latest_estimate_ns > before:
            self.since_estimate = 0
        return self._try_answer()

    def reference(self, stamp: int, reference: tuple) -> Command | None:
        if stamp > self.join.latest_reference_ns:
            self.since_reference = 0
        self.join.add_reference(stamp, reference)
        return self._try_answer()

    def estimate_refused(self, stamp: int, why: str) -> Command | None:
        """The observer withheld its estimate of tick ``stamp`` (not certified): hold, latched
        like the watchdog's hold. Returns the hold answering that tick once its measurement is in
        (else ``measurement`` answers it)."""
        self.refused_ns = max(self.refused_ns, stamp)
        self.refusal = why
        if self.mode == 'hold':
            return None
        self.refused = (stamp, why)
        m = self.measured
        if m is None or m[0] < stamp:
            return None  # the measurement of that tick decides the held lengths: wait for it
        return self._hold_refused(m)

    def _hold_refused(self, m: tuple) -> Command | None:
        self.enter_hold(f'estimate not certified (tick {self.refused[0]} ns): {self.refused[1]}')
        self.refused = None
        if m[0] <= self.last_answered_ns:
            return None
        self._schedule(m[0])
        return self._answered(m[0], self.law.hold(m[1], m[2]), hold=True)

    def measurement(self, stamp: int, lengths: np.ndarray, rates: np.ndarray) -> Command | None:
        """A measurement of the legs: the watchdog's clock, and the input of ``hold``."""
        if stamp < self.newest_measurement_ns:
            return None  # older than the newest: changes nothing
        previous = stamp if self.measured is None else min(self.measured[0], stamp)
        self.measured = (stamp, lengths, rates)
        self.since_estimate += 1
        self.since_reference += 1
        early = stamp > self.newest_measurement_ns and self.join.latest_estimate_ns > (
            self.newest_measurement_ns
        )
        self.newest_measurement_ns = stamp
        if self.refused is not None and stamp >= self.refused[0] and self.mode != 'hold':
            return self._hold_refused(self.measured)
        if stamp <= self.last_answered_ns or not (self.started or self.mode == 'hold'):
            return self._try_answer() if early else None
        if self.mode == 'hold' and self.resuming and self._resume_due(stamp):
            return self._try_answer()
        if self.mode != 'hold':
            reason = self._starved(stamp)
            if reason:
                self.enter_hold(reason)
        if self.mode != 'hold':
            j = self.join
            reason = self.watchdog.stale(
                previous,
                j.latest_estimate_ns,
                j.latest_reference_ns,
                self.since_estimate,
                self.since_reference,
            )
            if reason is not None:
                self.enter_hold(reason)
        if self.mode == 'hold':
            self._schedule(stamp)
            return self._answered(stamp, self.law.hold(lengths, rates), hold=True)
        return self._try_answer() if early else None

    def _starved(self, stamp: int) -> str:
        """Why the measurement ``stamp`` shows the plant braked for want of answers ('' if it
        does not): more than ``brake_timeout_ns`` after the tick answered last."""
        gap = stamp - self.last_answered_ns
        if not self.brake_timeout_ns or self.last_answered_ns < 0 or gap <= self.brake_timeout_ns:
            return ''
        return (
            f'no answer for {gap * 1e-9:.3f} s (the host stalled or the loop was starved): the '
            f'plant brakes after {self.brake_timeout_ns * 1e-9:g} s without commands and the '
            'reference went on without the platform'
        )

    def restart(self) -> None:
        """The measurement stream restarted (e.g. earlier stamps: a new plant run): forget the
        joined inputs and wait for the first answer again."""
        self.join.clear()
        self.last_answered_ns = -1
        self.newest_measurement_ns = -1
        self.started = False

    # --- modes ----------------------------------------------------------------------------

    def enter_hold(self, reason: str) -> None:
        """Hold the legs at the newest measured lengths (the watchdog's latched hold)."""
        self.mode = 'hold'
        self.hold_reason = reason
        self.resuming = ''
        self.law.engage_hold(self.measured[1], *self.join.newest_pose())
        self.events.append(f'hold: {reason}')

    def measurements_stopped(self, reason: str | None) -> None:
        """``MeasurementSilence``'s verdict: hold with ``reason`` (once the loop runs; a hold
        stays as it is)."""
        if (
            reason is not None
            and self.started
            and self.mode != 'hold'
            and self.measured is not None
        ):
            self.enter_hold(reason)

    def reset(self, configured_mode: str) -> tuple[bool, str]:
        """Leave a hold once the inputs are fresh, without a step: ask for the reference to
        restart at the measured pose (``resume_pose``) and resume when it has (module
        docstring). ``configured_mode`` is the mode to go back to (``computed_torque`` when the
        configured one is ``hold`` itself)."""
        if self.mode != 'hold':
            return True, f'not holding (mode {self.mode})'
        m, j = self.measured, self.join
        if m is None:
            return False, f'inputs still stale: no measurement yet (held: {self.hold_reason})'
        if j.latest_estimate_ns < self.refused_ns:
            return False, (
                f'no certified estimate since the one withheld at tick {self.refused_ns} ns: '
                f'{ESTIMATE_WITHHELD} ({self.refusal}): observer/reset certifies afresh'
            )
        stale = self.watchdog.stale(m[0], j.latest_estimate_ns, j.latest_reference_ns)
        if stale:  # what is stale now, which need not be what held the legs
            return False, f'inputs still stale: {stale} (held: {self.hold_reason})'
        rate = float(np.max(np.abs(m[2])))
        if rate > RESUME_LEG_RATE:
            return False, (
                f'the platform is still moving (leg rate {rate * 1e3:.3f} mm/s): reset again '
                'once it is at rest'
            )
        p, R = j.newest_pose()
        if p is None:
            return False, 'no pose estimate yet: cannot resume from the measured pose'
        self.resuming = 'computed_torque' if configured_mode == 'hold' else configured_mode
        self.resume_pose = (np.array(p, dtype=float), np.array(R, dtype=float))
        self._resume_deadline = m[0] + self.resume_timeout_ns
        self.resumes += 1
        if self._reference_at(self.resume_pose):  # already there: resume at once
            self._resume()
            return True, f'resumed {self.mode}'
        self.events.append('resuming: the reference is to restart at the measured pose')
        x, y, z = self.resume_pose[0]
        return True, (
            f'resuming {self.resuming} once the reference restarts at the measured pose '
            f'({x:.6f}, {y:.6f}, {z:.6f}) m'
        )

    def _reference_at(self, pose) -> bool:
        """Is the newest reference at rest at ``pose`` (p, R)?"""
        ref = self.join.newest_reference()
        if ref is None:
            return False
        p_d, R_d, twist_d, _ = ref
        if float(np.max(np.abs(twist_d))) > RESUME_REST_TOLERANCE:
            return False
        p, R = pose
        if float(np.linalg.norm(np.asarray(p_d) - p)) > RESUME_POSITION_TOLERANCE:
            return False
        cos = 0.5 * (float(np.vdot(np.asarray(R_d), R)) - 1.0)
        return math.acos(max(-1.0, min(1.0, cos))) <= RESUME_ANGLE_TOLERANCE

    def _resume_due(self, stamp: int) -> bool:
        """While resuming, at a measurement: leave the hold if the reference is at the measured
        pose now (the newest estimate), give up after the timeout."""
        p, R = self.join.newest_pose()
        if p is not None and self._reference_at((p, R)):
            self._resume()
            return True
        if stamp > self._resume_deadline:
            self.resuming = ''
            self.hold_reason = (
                f'resume failed: the reference did not restart at the measured pose within '
                f'{self.resume_timeout_ns * 1e-9:g} s (is the trajectory node running?)'
            )
            self.events.append(f'hold: {self.hold_reason}')
        return False

    def _resume(self) -> None:
        self.mode = self.resuming
        self.resuming = ''
        self.hold_reason = ''
        self.refused = None
        self.law.release_hold()
        self.law.reset_integral()
        self.events.append(f'resumed {self.mode} from the measured pose')

    def set_mode(self, mode: str) -> tuple[bool, str]:
        """A new control law at run time (the ``controller.mode`` parameter); (accepted, why).
        Leaving a hold this way is a ``reset``: the reference restarts at the measured pose
        first (found by the fuzzer: switching a held controller to computed_torque stepped
        towards a reference 6 mm / 134 mrad away), and it is refused while ``reset`` would be."""
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}')
        if self.mode == 'hold' and mode != 'hold':
            return self.reset(mode)
        if mode == 'hold':
            if self.measured is not None:
                self.law.engage_hold(self.measured[1])
        else:
            self.law.release_hold()
            self.hold_reason = ''
        self.resuming = ''
        self.mode = mode
        return True, mode

    # --- answers --------------------------------------------------------------------------

    def _try_answer(self) -> Command | None:
        if self.mode == 'hold':
            return None
        newest = self.newest_measurement_ns
        joined = self.join.ready(self.last_answered_ns, newest if newest >= 0 else None)
        if joined is None:
            return None
        stamp, (p, R), twist, (p_d, R_d, twist_d, accel_d) = joined
        self._schedule(stamp)
        if not self.started and stamp > 0 and self.measured is not None:
            reason = self._join_distance(p, R, p_d, R_d)
            if reason:
                self.started = True
                self.enter_hold(reason)
                m = self.measured
                return self._answered(stamp, self.law.hold(m[1], m[2]), hold=True)
        if self.mode == 'computed_torque':
            tau = self.law.computed_torque(p, R, twist, p_d, R_d, twist_d, accel_d)
            reason = self._following_error()
            if reason and self.measured is not None:
                self.started = True
                self.enter_hold(reason)
                m = self.measured
                return self._answered(stamp, self.law.hold(m[1], m[2]), hold=True)
        else:
            tau = self.law.pd(p, R, twist, p_d, R_d, twist_d)
        self.started = True
        return self._answered(stamp, tau, hold=False)

    def _schedule(self, stamp: int) -> None:
        """The answer interval, with the answer of ``stamp`` about to go out (module docstring);
        the law's gains follow it."""
        last = self.last_answered_ns
        if last < 0 or stamp <= last:
            return
        period = self.join.period_ns
        d = float(min(stamp - last, INTERVAL_CAP * period))
        e = self.interval_ns
        e = d if d >= e else e + INTERVAL_RELEASE * (d - e)
        self.interval_ns = float(period) if e < 1.001 * period else e
        self.law.schedule(self.interval_ns * 1e-9)

    def _following_error(self) -> str:
        """Why the error of the law's last answer holds ('' if it does not)."""
        limit = self.max_following_error
        if limit is None:
            return ''
        e = self.law.error
        dp, dr = math.hypot(e[0], e[1], e[2]), math.hypot(e[3], e[4], e[5])
        if dp <= limit[0] and dr <= limit[1]:
            return ''
        return (
            f'following error {dp * 1e3:.3f} mm / {dr * 1e3:.3f} mrad beyond '
            f'{limit[0] * 1e3:g} mm / {limit[1] * 1e3:g} mrad (the loop is not keeping up, or '
            'the platform was pushed)'
        )

    def _join_distance(self, p, R, p_d, R_d) -> str:
        """Why joining a running loop holds ('' if the platform is at the reference)."""
        dp = float(np.linalg.norm(np.asarray(p_d) - np.asarray(p)))
        dr = rotation_angle_between(R_d, R)
        if dp <= self.join_tolerance[0] and dr <= self.join_tolerance[1]:
            return ''
        return (
            f'joined a running loop {dp * 1e3:.3f} mm / {dr * 1e3:.3f} mrad from the reference '
            f'(tolerance {self.join_tolerance[0] * 1e3:g} mm / {self.join_tolerance[1] * 1e3:g} '
            'mrad): controller/reset resumes'
        )

    def _answered(self, stamp: int, tau: np.ndarray, hold: bool) -> Command:
        self.last_answered_ns = stamp
        self.join.answered(stamp)
        return Command(stamp, tau, hold)
