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
- ``ServoLoop``: the modes (``computed_torque``, ``pd``, ``hold``), the latched hold (legs held at
  their measured lengths, no direct kinematics needed) and its reset, around the control law
  (``computed_torque.ComputedTorqueController``).

Like ros2_controllers' ``update(time, period)``, time is the inputs' stamps (integer ns); there is
no clock here.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np

from hexapod_control.computed_torque import MODES, ComputedTorqueController

BUFFER = 256
"""Inputs kept per kind while they wait to be joined."""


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

    def _put(self, buf: OrderedDict, stamp: int, value) -> None:
        buf[stamp] = value
        if len(buf) > self.buffer:
            buf.popitem(last=False)

    def add_pose(self, stamp: int, p: np.ndarray, R: np.ndarray) -> None:
        self._put(self.poses, stamp, (p, R))

    def add_twist(self, stamp: int, twist: np.ndarray) -> None:
        self._put(self.twists, stamp, twist)
        if stamp in self.poses:
            self.latest_estimate_ns = max(self.latest_estimate_ns, stamp)

    def add_reference(self, stamp: int, reference: tuple) -> None:
        """``reference`` = (p_d, R_d, W_d, Ẇ_d) at ``stamp``."""
        self._put(self.references, stamp, reference)
        self.latest_reference_ns = max(self.latest_reference_ns, stamp)

    def ready(self, after_ns: int):
        """The newest complete estimate after ``after_ns`` with its references:
        (stamp, (p, R), twist, (p_d, R_d, W_d, Ẇ_d)), the feed-forward already the interval's
        mean; None while something it needs is missing."""
        ready = [s for s in self.twists if s > after_ns and s in self.poses]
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
        """(p, R) of the newest pose estimate, (None, None) without one."""
        return self.poses[next(reversed(self.poses))] if self.poses else (None, None)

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
    ):
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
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

    def measurement(self, stamp: int, lengths: np.ndarray, rates: np.ndarray) -> Command | None:
        """A measurement of the legs: the watchdog's clock, and the input of ``hold``."""
        previous = stamp if self.measured is None else min(self.measured[0], stamp)
        self.measured = (stamp, lengths, rates)
        self.since_estimate += 1
        self.since_reference += 1
        if stamp <= self.last_answered_ns or not (self.started or self.mode == 'hold'):
            return None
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
            return self._answered(stamp, self.law.hold(lengths, rates), hold=True)
        return None

    # --- modes ----------------------------------------------------------------------------

    def enter_hold(self, reason: str) -> None:
        """Hold the legs at the newest measured lengths (the watchdog's latched hold)."""
        self.mode = 'hold'
        self.hold_reason = reason
        self.law.engage_hold(self.measured[1], *self.join.newest_pose())

    def reset(self, configured_mode: str) -> tuple[bool, str]:
        """Leave a hold once the inputs are fresh; ``configured_mode`` is the mode to go back to
        (``computed_torque`` when the configured one is ``hold`` itself)."""
        if self.mode != 'hold':
            return True, f'not holding (mode {self.mode})'
        m, j = self.measured, self.join
        if m is None or self.watchdog.stale(m[0], j.latest_estimate_ns, j.latest_reference_ns):
            return False, f'inputs still stale: {self.hold_reason}'
        self.mode = 'computed_torque' if configured_mode == 'hold' else configured_mode
        self.hold_reason = ''
        self.law.release_hold()
        self.law.reset_integral()
        return True, f'resumed {self.mode}'

    def set_mode(self, mode: str) -> None:
        """A new control law at run time (the ``controller.mode`` parameter)."""
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}')
        if mode == 'hold':
            if self.measured is not None:
                self.law.engage_hold(self.measured[1])
        else:
            self.law.release_hold()
            self.hold_reason = ''
        self.mode = mode

    # --- answers --------------------------------------------------------------------------

    def _try_answer(self) -> Command | None:
        if self.mode == 'hold':
            return None
        joined = self.join.ready(self.last_answered_ns)
        if joined is None:
            return None
        stamp, (p, R), twist, (p_d, R_d, twist_d, accel_d) = joined
        if self.mode == 'computed_torque':
            tau = self.law.computed_torque(p, R, twist, p_d, R_d, twist_d, accel_d)
        else:
            tau = self.law.pd(p, R, twist, p_d, R_d, twist_d)
        self.started = True
        return self._answered(stamp, tau, hold=False)

    def _answered(self, stamp: int, tau: np.ndarray, hold: bool) -> Command:
        self.last_answered_ns = stamp
        self.join.answered(stamp)
        return Command(stamp, tau, hold)
