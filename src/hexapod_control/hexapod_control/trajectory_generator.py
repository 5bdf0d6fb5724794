"""The platform reference: jerk-limited moves, waypoint following and halts, validated before use.

No ROS, no clock: every call takes the time ``t`` (seconds, sim time) as an argument, and the
same sequence of calls gives bit-identical references. The node shell (``nodes/trajectory.py``)
converts messages, passes ``/clock`` time and publishes ``update(t)`` once per plant tick.

Commands (each returns a ``CommandResult``; a rejected command never changes the motion):

``command_pose(t, position, orientation)``
    A time-optimal, jerk-limited move (Ruckig, per-axis v/a/j limits) from the reference state at
    ``t`` (possibly moving: preemption is continuous in pose, twist and acceleration) to the
    target at rest. Orientation is planned on the rotation from start to target: the three
    rotational DOFs are φ, R(s) = exp(φ(s)^) R_start, φ_end = log(R_target R_startᵀ) (the base-
    frame form of the rotation vector of R_startᵀ R_target), so a 170° rotation is exact. Ruckig
    uses phase synchronisation: from rest, the six DOFs move on one straight line in (p, φ), so
    the rotation keeps a fixed axis and a pure translation is a STRAIGHT segment for the guard.
    Durations are whole multiples of ``dt`` (Ruckig's discrete duration), so a move ends on a tick
    (if Ruckig fails with discrete durations, the plan is retried with continuous ones).

``command_waypoints(t, waypoints)``
    ``Waypoint(time_from_start, position, orientation, twist=None, acceleration=None)``, times
    relative to ``t``. The path is a quintic Hermite spline (``trajectory_paths.WaypointPath``):
    position and relative rotation vector per interval, with position, velocity and
    acceleration matched at every waypoint, so the reference passes each waypoint exactly at its
    time with continuous twist and acceleration. The first interval starts from the current
    reference state (moving or not). Velocities and accelerations not given are estimated by
    the three-point finite differences of the non-uniform grid (exact for quadratics; for the
    rotation, on the relative rotation vectors log(R_{k+1} R_kᵀ)). The last waypoint is at rest
    (the ``Path`` contract). Why not chained Ruckig segments: free Ruckig has no intermediate
    waypoints (they go to a cloud API), and a chained time-synchronised segment is bang-bang in
    jerk (measured: a 10 ms interval of the demo circle gets jerk ±40 m/s³, the limit, where the
    circle's own jerk is 1 m/s³). The quintic is smooth, exact at the waypoints, cheap to
    sample, and its limits are checked exactly.
    Timing policy: **reject, do not stretch.** Each interval's velocity (quartic), acceleration
    (cubic) and jerk (quadratic) are bounded per axis exactly (Bernstein bound, then the real
    critical points where the bound is inconclusive); a violation rejects the command with the
    axis, the value, the time and the time-scale factor that would make it feasible. The user
    asked for those times; a silently slower motion would break their synchronisation.
    A first waypoint at time 0 is accepted only at the current pose (within 1e-6 m, 1e-6 rad),
    and then dropped: ROS clients often repeat the start point.

``halt(t)``
    Decelerate from the current state to rest within the acceleration and jerk limits (Ruckig's
    velocity interface, target twist and acceleration 0). A halt is not passed to the
    validator: rejecting it would only leave the current, worse, motion running.

Every command is checked before planning (``CommandError`` reasons): finite numbers, unit
quaternions within 1e-6 (``rotations.check_quaternion``) or orthonormal matrices, the right sizes,
``t`` not before the last time seen (commands and updates form one non-decreasing time line),
waypoint times strictly increasing, in [0, ``max_duration``], at most ``max_waypoints``. Then the
whole planned ``Path`` goes to ``validator(path)`` (the guard: an object with ``.accepted`` and
``.reason``, or ``.describe()`` as the guard's ``ValidationResult`` has; None accepts
everything); its verdict is returned in ``CommandResult.verdict``.

Limits: the translational per-axis limits hold exactly for V_C, a_C and jerk. The rotational
per-axis limits hold for the rotation-vector derivatives φ̇, φ̈, φ⃛; they equal Ω, α, α̇ whenever
the rotation keeps a fixed axis (any move from rest), otherwise ‖Ω‖ ≤ ‖φ̇‖ always and each Ω_i
is within (θ/2)‖φ̇‖ of φ̇_i (θ the rotation angle of the segment; see ``trajectory_paths``).

Status events (``pop_events()``): 'accepted', 'rejected: <reason>', 'done' (the motion reached
its end, emitted by the first ``update`` at or after it), each a ``TrajectoryEvent`` with time,
command id and kind. The node turns them into ``trajectory/status``.

Lockstep note: if the node runs the reference a tick ahead, it must stamp commands with a time
≥ the last ``update`` time (``generator.time``), otherwise the command is rejected as "time going
backwards".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import ruckig

from hexapod_control.trajectory_paths import (
    HoldPath,
    RuckigPath,
    WaypointPath,
    bernstein_abs_bound,
    derivative_coefficients,
    left_jacobian_inverse,
    omega_alpha,
    polynomial_abs_max,
    quintic_coefficients,
    relative_rotation_vector,
)
from hexapod_kinematics.path import Path, PathSample
from hexapod_kinematics.rotations import (
    check_quaternion,
    matrix_to_quaternion,
    quaternion_to_matrix,
)

AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
_UNITS = {
    1: ('m/s', 'rad/s'),
    2: ('m/s^2', 'rad/s^2'),
    3: ('m/s^3', 'rad/s^3'),
}
DONE_TOLERANCE = 1e-9
"""s: a motion counts as finished this close to its end (absorbs rounding of tick times)."""
LIMIT_TOLERANCE = 1e-9
"""Relative excess over a limit tolerated in the waypoint checks (rounding)."""
START_POSE_TOLERANCE = 1e-6
"""m and rad: a waypoint at time 0 must be this close to the current reference."""
REST_TOLERANCE = 1e-9
"""The last waypoint's given twist/acceleration must be zero within this (SI units)."""
ROTATION_MATRIX_TOLERANCE = 1e-6
"""max |RᵀR − I| and |det R − 1| accepted for an orientation given as a matrix."""
_EYE3 = np.eye(3)


class TrajectoryInputError(ValueError):
    """Bad configuration or a bad ``update`` time; the message names the field."""


class CommandError(ValueError):
    """A command failed a check; ``str(exc)`` is the reason reported in 'rejected: …'."""


# --- limits ------------------------------------------------------------------------------------


def _vector6(value: Any, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryInputError(f'{field}: not a list of numbers: {value!r}') from None
    if arr.shape != (6,):
        raise TrajectoryInputError(
            f'{field}: needs 6 values (x, y, z, rx, ry, rz), got shape {arr.shape}'
        )
    for i in range(6):
        if not math.isfinite(arr[i]) or arr[i] <= 0.0:
            raise TrajectoryInputError(
                f'{field}[{i}] ({AXES[i]}): must be finite and > 0, got {arr[i]}'
            )
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class TrajectoryLimits:
    """Per-axis limits (x, y, z, rx, ry, rz), each (6,) float, finite and > 0.

    velocity: m/s (x, y, z) and rad/s (rotation axes); acceleration: m/s², rad/s²; jerk: m/s³,
    rad/s³. The rotational ones bound the derivatives of the relative rotation vector φ (module
    docstring).
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, 'velocity', _vector6(self.velocity, 'motion.velocity_max'))
        object.__setattr__(
            self, 'acceleration', _vector6(self.acceleration, 'motion.acceleration_max')
        )
        object.__setattr__(self, 'jerk', _vector6(self.jerk, 'motion.jerk_max'))

    @staticmethod
    def from_mapping(motion: Mapping | None, field: str = 'motion') -> TrajectoryLimits:
        """From a preset's ``motion`` section: ``velocity_max``, ``acceleration_max``,
        ``jerk_max``, each 6 numbers."""
        if not isinstance(motion, Mapping):
            raise TrajectoryInputError(f'{field}: missing section (velocity_max, ...)')
        values = {}
        for key in ('velocity_max', 'acceleration_max', 'jerk_max'):
            if key not in motion:
                raise TrajectoryInputError(f'{field}.{key}: missing')
            values[key] = _vector6(motion[key], f'{field}.{key}')
        return TrajectoryLimits(
            values['velocity_max'], values['acceleration_max'], values['jerk_max']
        )

    @staticmethod
    def from_preset(preset) -> TrajectoryLimits:
        """From a ``hexapod_kinematics.geometry.RobotPreset`` (its ``motion`` section)."""
        return TrajectoryLimits.from_mapping(preset.raw.get('motion'))


# --- commands and results ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Waypoint:
    """One waypoint: pose (and optionally twist, acceleration) at ``time_from_start`` seconds.

    position (3,) m, base frame; orientation (4,) quaternion (x, y, z, w) or (3, 3) rotation
    matrix (platform to base); twist (6,) [V_C m/s, Ω rad/s] and acceleration (6,) [a_C, α],
    base frame, or None to estimate them.
    """

    time_from_start: float
    position: Any
    orientation: Any
    twist: Any = None
    acceleration: Any = None


@dataclasses.dataclass(frozen=True)
class CommandResult:
    """Outcome of a command: ``accepted``, the ``reason`` (empty when accepted), the planned
    ``path`` (None if planning failed), its ``duration`` (s), the command id and the validator's
    verdict object (None without a validator or before it ran)."""

    accepted: bool
    reason: str
    path: Path | None
    duration: float
    command_id: int = -1
    verdict: Any = None


@dataclasses.dataclass(frozen=True)
class TrajectoryEvent:
    """A status event: ``kind`` is 'accepted', 'rejected', 'done' or 'interrupted'
    (``restart_at``); ``command`` is 'pose', 'waypoints' or 'halt'; ``time`` the sim time (s);
    ``reason`` why (rejections, interruptions) or a note."""

    time: float
    command_id: int
    command: str
    kind: str
    reason: str = ''
    verdict: Any = None
    """The validator's verdict on the command's path (None without one)."""

    @property
    def status(self) -> str:
        """'accepted', 'rejected: <reason>' or 'done'."""
        return f'rejected: {self.reason}' if self.kind == 'rejected' else self.kind

    def __str__(self) -> str:
        return self.status


# --- input checks ------------------------------------------------------------------------------


def _finite_vector(value: Any, n: int, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f'{field}: not a list of numbers') from None
    if arr.shape != (n,):
        raise CommandError(f'{field}: needs {n} numbers, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise CommandError(f'{field}: contains NaN or Inf: {arr.tolist()}')
    return arr


def rotation_from(orientation: Any, field: str = 'orientation') -> np.ndarray:
    """(3, 3) rotation from a unit quaternion (x, y, z, w) or a rotation matrix, checked.

    A quaternion must be unit within 1e-6 (``check_quaternion``; it is then normalised so the
    matrix is orthonormal to rounding); a matrix must be orthonormal with det +1 within 1e-6 (it
    is then re-orthonormalised the same way). Raises ``CommandError`` naming ``field``.
    """
    try:
        arr = np.asarray(orientation, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f'{field}: not numbers') from None
    if arr.shape == (4,):
        try:
            q = check_quaternion(arr)
        except ValueError as exc:
            raise CommandError(f'{field}: {exc}') from None
        return quaternion_to_matrix(q / np.linalg.norm(q))
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)):
            raise CommandError(f'{field}: rotation matrix contains NaN or Inf')
        err = float(np.max(np.abs(arr.T @ arr - np.eye(3))))
        det = float(np.linalg.det(arr))
        if err > ROTATION_MATRIX_TOLERANCE or abs(det - 1.0) > ROTATION_MATRIX_TOLERANCE:
            raise CommandError(
                f'{field}: not a rotation matrix (max |RᵀR − I| = {err:.3g}, det = {det:.9g})'
            )
        return quaternion_to_matrix(matrix_to_quaternion(arr))
    raise CommandError(
        f'{field}: give a quaternion (x, y, z, w) or a 3x3 matrix, got shape {arr.shape}'
    )


def _as_waypoint(item: Any, index: int) -> Waypoint:
    if isinstance(item, Waypoint):
        return item
    if isinstance(item, Mapping):
        try:
            return Waypoint(**item)
        except TypeError as exc:
            raise CommandError(f'waypoint {index}: {exc}') from None
    if isinstance(item, (tuple, list)) and 3 <= len(item) <= 5:
        return Waypoint(*item)
    raise CommandError(
        f'waypoint {index}: expected Waypoint or (time, position, orientation[, twist[, accel]])'
    )


# --- the generator -----------------------------------------------------------------------------


def _verdict_reason(verdict: Any) -> str:
    """The validator's explanation: ``.reason``, else ``.describe()`` (the guard's
    ``ValidationResult``), else ``str(verdict)``."""
    reason = getattr(verdict, 'reason', None)
    if reason:
        return str(reason)
    describe = getattr(verdict, 'describe', None)
    if callable(describe):
        return str(describe())
    return str(verdict)


Validator = Callable[[Path], Any]


class TrajectoryGenerator:
    """The reference state and its planner (see the module docstring).

    Parameters
    ----------
    limits : TrajectoryLimits
    dt : float or None
        Plant tick (s). Move and halt durations are rounded up to whole multiples of it (Ruckig
        discrete duration); None for continuous durations.
    initial_position : (3,) float, m, base frame. The reference starts at rest there.
    initial_rotation : (3, 3) rotation matrix or (4,) quaternion (x, y, z, w).
    validator : callable(path) -> object with ``.accepted`` (bool) and ``.reason`` (str), or None.
    max_duration : float, s. Longest accepted motion and largest waypoint time_from_start.
    max_waypoints : int. Most waypoints in one command.
    start_time : float, s. The time line starts here (commands/updates before it are rejected).
    reach : float or None, m. A position farther than this from the base origin is rejected
        before planning (``HexapodGeometry.reach``: no leg reaches it); None: no such check.
    """

    def __init__(
        self,
        limits: TrajectoryLimits,
        dt: float | None,
        initial_position,
        initial_rotation,
        validator: Validator | None = None,
        *,
        max_duration: float = 600.0,
        max_waypoints: int = 10_000,
        start_time: float = 0.0,
        reach: float | None = None,
    ) -> None:
        if not isinstance(limits, TrajectoryLimits):
            raise TrajectoryInputError('limits: must be a TrajectoryLimits')
        if dt is not None and (not math.isfinite(dt) or dt <= 0.0):
            raise TrajectoryInputError(f'dt: must be finite and > 0 (or None), got {dt}')
        if not math.isfinite(max_duration) or max_duration <= 0.0:
            raise TrajectoryInputError(f'max_duration: must be finite and > 0, got {max_duration}')
        if int(max_waypoints) < 1:
            raise TrajectoryInputError(f'max_waypoints: must be >= 1, got {max_waypoints}')
        if not math.isfinite(start_time) or start_time < 0.0:
            raise TrajectoryInputError(f'start_time: must be finite and >= 0, got {start_time}')
        if reach is not None and not (math.isfinite(reach) and reach > 0.0):
            raise TrajectoryInputError(f'reach: must be finite and > 0 (or None), got {reach}')
        try:
            p0 = _finite_vector(initial_position, 3, 'initial_position')
            R0 = rotation_from(initial_rotation, 'initial_rotation')
        except CommandError as exc:
            raise TrajectoryInputError(str(exc)) from None
        self.limits = limits
        self.dt = None if dt is None else float(dt)
        self.validator = validator
        self.max_duration = float(max_duration)
        self.max_waypoints = int(max_waypoints)
        self.reach = None if reach is None else float(reach)
        # Ruckig: one planner and one input block, reused for every plan.
        self._otg = ruckig.Ruckig(6, self.dt) if self.dt is not None else ruckig.Ruckig(6)
        self._inp = ruckig.InputParameter(6)
        self._inp.max_velocity = limits.velocity.tolist()
        self._inp.max_acceleration = limits.acceleration.tolist()
        self._inp.max_jerk = limits.jerk.tolist()
        self._inp.synchronization = ruckig.Synchronization.Phase
        self._discretizations = (
            [ruckig.DurationDiscretization.Discrete, ruckig.DurationDiscretization.Continuous]
            if self.dt is not None
            else [ruckig.DurationDiscretization.Continuous]
        )
        self._path: Path = HoldPath(p0, R0)
        self._t0 = float(start_time)
        self._time = float(start_time)
        self._done = True
        self._command_id = 0
        self._active_id = 0
        self._active_kind = 'hold'
        self._events: list[TrajectoryEvent] = []

    # --- state ---------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """The latest time seen (s): commands and updates must not go before it."""
        return self._time

    @property
    def active_path(self) -> Path:
        """The path being followed (a HoldPath at rest before the first command)."""
        return self._path

    @property
    def path_start_time(self) -> float:
        """Sim time (s) at which the active path started."""
        return self._t0

    @property
    def motion_end_time(self) -> float:
        """Sim time (s) at which the active path ends (at rest)."""
        return self._t0 + self._path.duration

    @property
    def active_command_id(self) -> int:
        return self._active_id

    def is_moving(self, t: float | None = None) -> bool:
        """True while the active path has not reached its end at ``t`` (default: ``time``)."""
        t = self._time if t is None else t
        return t - self._t0 < self._path.duration - DONE_TOLERANCE

    def state(self, t: float) -> PathSample:
        """The reference at ``t`` on the active path, without emitting events."""
        tau = t - self._t0
        duration = self._path.duration
        return self._path.sample(duration if tau >= duration - DONE_TOLERANCE else tau)

    def pop_events(self) -> list[TrajectoryEvent]:
        """The status events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def update(self, t: float) -> PathSample:
        """The reference (pose, twist, acceleration) at ``t`` s; call once per plant tick.

        Emits 'done' at the first call at or after the end of the active motion. Raises
        ``TrajectoryInputError`` if ``t`` is not finite or earlier than the last time seen.
        """
        t = float(t)
        if not math.isfinite(t) or t < self._time:
            raise TrajectoryInputError(
                f'update time {t!r} s is before the last time seen {self._time!r} s'
            )
        self._time = t
        sample = self.state(t)
        if not self._done and not self.is_moving(t):
            self._done = True
            self._events.append(TrajectoryEvent(t, self._active_id, self._active_kind, 'done'))
        return sample

    # --- commands ------------------------------------------------------------------------------

    def command_pose(
        self, t: float, position, orientation, *, dry_run: bool = False
    ) -> CommandResult:
        """Move to (position (3,) m, orientation quaternion/matrix) at rest, starting at ``t``.

        ``dry_run=True`` plans and validates without executing and without events (the
        "would this move be accepted?" query).
        """
        return self._run(
            'pose', t, dry_run, lambda start: self._plan_pose(start, position, orientation)
        )

    def command_waypoints(
        self, t: float, waypoints: Sequence, *, dry_run: bool = False
    ) -> CommandResult:
        """Follow ``waypoints`` (``Waypoint`` or (time_from_start, position, orientation[, twist[,
        acceleration]]) tuples), times relative to ``t``; see the module docstring."""
        return self._run(
            'waypoints', t, dry_run, lambda start: self._plan_waypoints(start, waypoints)
        )

    def command_planned(
        self, t: float, kind: str, path: Path, verdict: Any = None
    ) -> CommandResult:
        """Follow ``path``, planned and validated earlier by a command of ``kind``, from ``t``
        (``verdict``: the validator's verdict then, reported with the acceptance).

        Accepted only if the reference state at ``t`` is the path's start (pose, twist and
        acceleration within 1e-12): then planning and validation are not repeated (they take
        milliseconds, a long stall at 1 kHz). Otherwise ``CommandResult.accepted`` is False and
        the caller issues the command normally.
        """
        start = self._base_state(float(t))
        first = path.sample(0.0)
        same = (
            np.allclose(first.position, start.position, rtol=0.0, atol=1e-12)
            and np.allclose(first.rotation, start.rotation, rtol=0.0, atol=1e-12)
            and np.allclose(first.twist, start.twist, rtol=0.0, atol=1e-12)
            and np.allclose(first.acceleration, start.acceleration, rtol=0.0, atol=1e-12)
        )
        if not same:
            return CommandResult(
                False, 'the planned path does not start at the current state', path, path.duration
            )
        return self._run(kind, t, False, lambda _start: path, validate=False, verdict=verdict)

    def halt(self, t: float) -> CommandResult:
        """Decelerate to rest within the acceleration and jerk limits, from the state at ``t``."""
        return self._run('halt', t, False, self._plan_halt, validate=False)

    @staticmethod
    def check_pose(position, orientation) -> str:
        """Why a pose target is malformed (NaN/Inf, sizes, a non-unit quaternion or a non-
        orthonormal matrix), '' if it is not: the input checks of ``command_pose``, without
        planning."""
        try:
            _finite_vector(position, 3, 'position')
            rotation_from(orientation)
        except CommandError as exc:
            return str(exc)
        return ''

    def restart_at(self, t: float, position, orientation, reason: str = '') -> int:
        """Restart the reference at rest at (position (3,) m, orientation quaternion/matrix) from
        ``t``: where the platform is after a hold, so that resuming does not step. The active
        motion ends there (event 'interrupted' if it was still moving). Returns the active
        command id it ended (0 if none). Raises ``CommandError`` for a bad pose or time."""
        t = float(t)
        if not math.isfinite(t) or t < self._time:
            raise CommandError(f'restart at {t!r} s is before the last time seen {self._time!r} s')
        p = _finite_vector(position, 3, 'position')
        R = rotation_from(orientation)
        ended = 0
        if not self._done and self.is_moving(t):
            ended = self._active_id
            self._events.append(
                TrajectoryEvent(t, self._active_id, self._active_kind, 'interrupted', reason)
            )
        self._path = HoldPath(p, R)
        self._t0 = t
        self._time = t
        self._done = True
        self._active_kind = 'hold'
        return ended

    def start_state(self, t: float) -> PathSample:
        """The state a command issued at ``t`` s plans from (the reference at ``t``)."""
        return self._base_state(float(t))

    def plan(self, kind: str, start: PathSample, command, validate: bool = True) -> CommandResult:
        """Plan (and validate) a command from the state ``start``, changing nothing: what a
        planner process does for a node (``command_planned`` then installs the path where the
        reference is in that state). ``kind``: 'pose' with command (position, orientation),
        or 'waypoints' with the waypoint list. Never raises; ``command_id`` is -1."""
        try:
            if kind == 'pose':
                position, orientation = command

                def planner(_start):
                    return self._plan_pose(start, position, orientation)
            elif kind == 'waypoints':

                def planner(_start):
                    return self._plan_waypoints(start, command)
            else:
                raise CommandError(f'kind must be pose or waypoints, got {kind!r}')
        except (CommandError, TypeError, ValueError) as exc:
            return CommandResult(False, str(exc), None, 0.0)
        return self._checked(planner, start, validate)

    def record_rejection(self, t: float, kind: str, reason: str) -> CommandResult:
        """A command rejected before the generator saw it (e.g. by a planner process): it gets
        a command id and a 'rejected' event like any other."""
        self._command_id += 1
        return self._reject(float(t), self._command_id, kind, reason, None, None, False)

    def _checked(self, plan, start: PathSample, validate: bool, verdict=None):
        """(path, verdict) of ``plan(start)`` after the duration and validator checks, as a
        CommandResult (accepted or with the reason; command id -1). ``verdict``: one given
        with an already validated path (``command_planned``)."""
        path = None
        try:
            path = plan(start)
            if path.duration > self.max_duration:
                raise CommandError(
                    f'duration: the motion takes {path.duration:.3f} s > max_duration '
                    f'{self.max_duration:.3f} s'
                )
            if validate and self.validator is not None:
                try:
                    verdict = self.validator(path)
                    accepted = bool(verdict.accepted)
                    why = '' if accepted else _verdict_reason(verdict)
                except Exception as exc:  # a crashing validator must not crash the reference
                    raise CommandError(f'validator failed: {type(exc).__name__}: {exc}') from None
                if not accepted:
                    raise CommandError(f'validator: {why or "rejected"}')
        except CommandError as exc:
            return CommandResult(
                False, str(exc), path, path.duration if path else 0.0, -1, verdict
            )
        except Exception as exc:  # a planner bug must reject the command, never crash the node
            reason = f'internal error: {type(exc).__name__}: {exc}'
            return CommandResult(False, reason, path, path.duration if path else 0.0, -1, verdict)
        return CommandResult(True, '', path, path.duration, -1, verdict)

    def _run(self, kind: str, t: Any, dry_run: bool, plan, validate: bool = True, verdict=None):
        if not dry_run:
            self._command_id += 1
        cid = self._command_id if not dry_run else -1
        try:
            try:
                t = float(t)
            except (TypeError, ValueError):
                raise CommandError(f'time: not a number: {t!r}') from None
            if not math.isfinite(t) or t < 0.0:
                raise CommandError(f'time: must be finite and >= 0, got {t!r} s')
            if t < self._time:
                raise CommandError(
                    f'time going backwards: command at {t!r} s is before the last time seen '
                    f'{self._time!r} s'
                )
            start = self._base_state(t)
        except CommandError as exc:
            return self._reject(t, cid, kind, str(exc), None, None, dry_run)
        checked = self._checked(plan, start, validate, verdict)
        path, verdict = checked.path, checked.verdict
        if not checked.accepted:
            return self._reject(t, cid, kind, checked.reason, path, verdict, dry_run)
        result = CommandResult(True, '', path, path.duration, cid, verdict)
        if dry_run:
            return result
        note = ''
        if not self._done:
            if self.is_moving(t):
                note = f'preempts command {self._active_id} ({self._active_kind})'
            else:  # it ended exactly now, before any update saw it
                self._events.append(TrajectoryEvent(t, self._active_id, self._active_kind, 'done'))
        self._path = path
        self._t0 = t
        self._time = t
        self._done = False
        self._active_id = cid
        self._active_kind = kind
        self._events.append(TrajectoryEvent(t, cid, kind, 'accepted', note, verdict))
        return result

    def _reject(self, t, cid, kind, reason, path, verdict, dry_run) -> CommandResult:
        if not dry_run:
            t_event = t if isinstance(t, float) and self._time <= t < math.inf else self._time
            self._events.append(TrajectoryEvent(t_event, cid, kind, 'rejected', reason, verdict))
        duration = path.duration if path is not None else 0.0
        return CommandResult(False, reason, path, duration, cid, verdict)

    def _base_state(self, t: float) -> PathSample:
        """The state a new plan starts from. Its rotation is re-orthonormalised (a ≈1e-13 rad
        change) once rounding has made it measurably non-orthonormal, so rounding cannot
        accumulate over many replans."""
        s = self.state(t)
        R = s.rotation
        if float(np.max(np.abs(R.T @ R - _EYE3))) > 1e-13:
            R = quaternion_to_matrix(matrix_to_quaternion(R))
            return PathSample(s.position, R, s.twist, s.acceleration)
        return s

    # --- planners ------------------------------------------------------------------------------

    def _ruckig(self, start: PathSample, target_q: Sequence[float] | None):
        inp = self._inp
        q0 = [*start.position.tolist(), 0.0, 0.0, 0.0]
        v0 = start.twist.tolist()
        a0 = start.acceleration.tolist()
        inp.current_position = q0
        inp.current_velocity = v0
        inp.current_acceleration = a0
        inp.target_velocity = [0.0] * 6
        inp.target_acceleration = [0.0] * 6
        if target_q is None:
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.target_position = q0
        else:
            inp.control_interface = ruckig.ControlInterface.Position
            inp.target_position = list(target_q)
        error = 'no result'
        for discretization in self._discretizations:
            inp.duration_discretization = discretization
            trajectory = ruckig.Trajectory(6)
            try:
                result = self._otg.calculate(inp, trajectory)
            except ruckig.RuckigError as exc:
                # Ruckig appends a dump of the whole input after ' input:'; keep the diagnosis.
                error = str(exc).strip().replace('\n', ' ').split(' input:')[0]
                continue
            if result in (ruckig.Result.Working, ruckig.Result.Finished):
                return trajectory, q0, v0, a0
            error = f'Ruckig returned {result}'
        raise CommandError(f'planner: {error}')

    def _position(self, value, field: str) -> np.ndarray:
        p = _finite_vector(value, 3, field)
        if self.reach is not None:
            largest = float(np.max(np.abs(p)))  # |p| of 1e300 would overflow (and warn)
            distance = largest if largest > self.reach else float(np.linalg.norm(p))
            if not distance <= self.reach:
                raise CommandError(
                    f'{field}: {p.tolist()} m is {distance:.4g} m from the base origin, beyond '
                    f'the reach of the legs ({self.reach:.3f} m)'
                )
        return p

    def _rates(self, value, limits: np.ndarray, field: str, order: int) -> np.ndarray | None:
        """A waypoint's given twist (order 1) or acceleration (order 2): the reference passes
        the waypoint with exactly these (the rotational part as φ̇, φ̈ of the next interval,
        which starts at φ = 0), so a component beyond its limit can never be followed."""
        if value is None:
            return None
        arr = _finite_vector(value, 6, field)
        for i in range(6):
            if abs(arr[i]) > limits[i] * (1.0 + LIMIT_TOLERANCE):
                unit = _UNITS[order][0 if i < 3 else 1]
                name = 'velocity_max' if order == 1 else 'acceleration_max'
                scale = abs(arr[i]) / limits[i]
                raise CommandError(
                    f'{field} {AXES[i]} is {arr[i]:.4g} {unit}, beyond {name} {AXES[i]} '
                    f'{limits[i]:.4g} {unit}: the reference passes the waypoint with it (the '
                    f'times would need about x{scale ** (1.0 / order):.4g})'
                )
        return arr

    def _plan_pose(self, start: PathSample, position, orientation) -> RuckigPath:
        p = self._position(position, 'position')
        R = rotation_from(orientation)
        phi = relative_rotation_vector(start.rotation, R)
        R_end = start.rotation if not phi.any() else R
        trajectory, q0, v0, a0 = self._ruckig(start, [*p.tolist(), *phi.tolist()])
        return RuckigPath(trajectory, start.position, start.rotation, p, R_end, 'pose', q0, v0, a0)

    def _plan_halt(self, start: PathSample) -> RuckigPath:
        trajectory, q0, v0, a0 = self._ruckig(start, None)
        return RuckigPath(
            trajectory, start.position, start.rotation, None, None, 'halt', q0, v0, a0
        )

    def _parse_waypoints(self, start: PathSample, waypoints: Sequence):
        if isinstance(waypoints, (str, bytes)) or not isinstance(waypoints, Sequence):
            raise CommandError('waypoints: expected a sequence of waypoints')
        if len(waypoints) == 0:
            raise CommandError('waypoints: empty list')
        if len(waypoints) > self.max_waypoints:
            raise CommandError(
                f'waypoints: {len(waypoints)} waypoints > max_waypoints {self.max_waypoints}'
            )
        parsed = []
        previous = None
        for i, item in enumerate(waypoints):
            w = _as_waypoint(item, i)
            try:
                tau = float(w.time_from_start)
            except (TypeError, ValueError):
                raise CommandError(f'waypoint {i}: time_from_start is not a number') from None
            if not math.isfinite(tau) or tau < 0.0:
                raise CommandError(
                    f'waypoint {i}: time_from_start must be finite and >= 0, got {tau!r} s'
                )
            if tau > self.max_duration:
                raise CommandError(
                    f'waypoint {i}: time_from_start {tau:.6g} s > max_duration '
                    f'{self.max_duration:.6g} s'
                )
            if previous is not None and tau <= previous:
                raise CommandError(
                    f'waypoint {i}: time_from_start {tau!r} s is not after waypoint {i - 1} '
                    f'({previous!r} s): times must increase strictly'
                )
            previous = tau
            p = self._position(w.position, f'waypoint {i}: position')
            R = rotation_from(w.orientation, f'waypoint {i}: orientation')
            twist = self._rates(w.twist, self.limits.velocity, f'waypoint {i}: twist', 1)
            acc = self._rates(
                w.acceleration, self.limits.acceleration, f'waypoint {i}: acceleration', 2
            )
            parsed.append((i, tau, p, R, twist, acc))
        last = parsed[-1]
        for name, value in (('twist', last[4]), ('acceleration', last[5])):
            if value is not None and float(np.max(np.abs(value))) > REST_TOLERANCE:
                raise CommandError(
                    f'waypoint {last[0]}: the last waypoint must be at rest, got {name} '
                    f'{value.tolist()}'
                )
        if parsed[0][1] == 0.0:
            i, _, p, R, _, _ = parsed[0]
            dp = float(np.linalg.norm(p - start.position))
            dr = float(np.linalg.norm(relative_rotation_vector(start.rotation, R)))
            if dp > START_POSE_TOLERANCE or dr > START_POSE_TOLERANCE:
                raise CommandError(
                    f'waypoint {i}: at time_from_start 0 it must be the current reference pose, '
                    f'but it is {dp:.3g} m and {dr:.3g} rad away (a jump)'
                )
            parsed = parsed[1:]
            if not parsed:
                raise CommandError('waypoints: no waypoint after time_from_start 0')
        return parsed

    def _plan_waypoints(self, start: PathSample, waypoints: Sequence) -> WaypointPath:
        parsed = self._parse_waypoints(start, waypoints)
        # Absurd (finite) inputs can overflow: that is caught on the coefficients, not warned.
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            return self._interpolate(start, parsed)

    def _interpolate(self, start: PathSample, parsed: list) -> WaypointPath:
        n = len(parsed)  # intervals; knot 0 is the current state
        user_index = [-1] + [w[0] for w in parsed]
        taus = np.array([0.0] + [w[1] for w in parsed])
        P = np.vstack([start.position] + [w[2] for w in parsed])
        rotations = [start.rotation]
        phis = np.zeros((n, 3))
        for k in range(n):
            phi = relative_rotation_vector(rotations[k], parsed[k][3])
            phis[k] = phi
            rotations.append(rotations[k] if not phi.any() else parsed[k][3])
        h = np.diff(taus)
        # Knot velocities and accelerations (base frame), given or estimated.
        V = np.zeros((n + 1, 6))
        A = np.zeros((n + 1, 6))
        V[0], A[0] = start.twist, start.acceleration
        slopes = np.hstack([np.diff(P, axis=0), phis]) / h[:, None]  # (n, 6) per interval
        for k in range(1, n):
            h0, h1 = h[k - 1], h[k]
            twist, acc = parsed[k - 1][4], parsed[k - 1][5]
            V[k] = (
                twist if twist is not None else (h0 * slopes[k] + h1 * slopes[k - 1]) / (h0 + h1)
            )
            A[k] = acc if acc is not None else 2.0 * (slopes[k] - slopes[k - 1]) / (h0 + h1)
        # Rotational boundary conditions in φ of each interval: φ̇ = J_l⁻¹ Ω and
        # φ̈ = J_l⁻¹ (α − (J̇_l φ̇)) at the far end; φ̇ = Ω, φ̈ = α at the near end (φ = 0).
        q0 = np.zeros((n, 6))
        q1 = np.zeros((n, 6))
        v1 = np.zeros((n, 6))
        a1 = np.zeros((n, 6))
        q0[:, :3] = P[:-1]
        q1[:, :3] = P[1:]
        q1[:, 3:] = phis
        v1[:, :3] = V[1:, :3]
        a1[:, :3] = A[1:, :3]
        for k in range(n):
            omega, alpha = V[k + 1, 3:], A[k + 1, 3:]
            if not (omega.any() or alpha.any()):
                continue
            J_inv = left_jacobian_inverse(phis[k])
            phid = J_inv @ omega
            _, extra = omega_alpha(phis[k].tolist(), phid.tolist(), (0.0, 0.0, 0.0))
            v1[k, 3:] = phid
            a1[k, 3:] = J_inv @ (alpha - np.array(extra))
        coefficients = quintic_coefficients(h, q0, V[:-1], A[:-1], q1, v1, a1)
        if not np.all(np.isfinite(coefficients)):
            raise CommandError(
                'waypoints: the interpolation overflows (absurd positions or times)'
            )
        self._check_waypoint_limits(coefficients, h, taus, user_index)
        return WaypointPath(taus, coefficients, P, np.array(rotations))

    def _check_waypoint_limits(self, coefficients, h, taus, user_index) -> None:
        limits = {1: self.limits.velocity, 2: self.limits.acceleration, 3: self.limits.jerk}
        names = {1: 'velocity', 2: 'acceleration', 3: 'jerk'}
        violations = []
        scale = 1.0
        for order in (1, 2, 3):
            C = derivative_coefficients(coefficients, h, order)
            lim = limits[order] * (1.0 + LIMIT_TOLERANCE)
            bound = bernstein_abs_bound(C)
            for k, i in np.argwhere(~(bound <= lim)):  # NaN-safe
                value, s = polynomial_abs_max(C[k, i])
                if value > lim[i]:
                    violations.append((taus[k] + s * h[k], order, int(k), int(i), value))
                    scale = max(scale, (value / limits[order][i]) ** (1.0 / order))
        if not violations:
            return
        t, order, k, i, value = min(violations)
        unit = _UNITS[order][0 if i < 3 else 1]
        target = user_index[k + 1]
        raise CommandError(
            f'waypoint timing infeasible: {names[order]} {AXES[i]} reaches {value:.4g} {unit} > '
            f'limit {limits[order][i]:.4g} {unit} at t = {t:.4f} s (on the way to waypoint '
            f'{target}); {len(violations)} violation(s); the times would need about '
            f'x{math.ceil(scale * 1e4) / 1e4 if math.isfinite(scale) else scale:g}'
        )
