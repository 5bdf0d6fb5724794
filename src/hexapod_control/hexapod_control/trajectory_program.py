"""Demo programs: a list of steps (pose moves, waits, a fast tilted circle) compiled into
commands with absolute start times in sim seconds, for ``make demo`` and the determinism tests.

Schema (YAML or an equivalent dict; SI units, angles in radians unless the key ends in ``_deg``)::

    start_time: 0.5            # s, sim time of the first step (default 0); align it with the tick
    steps:
      - pose:                  # a jerk-limited move (TrajectoryGenerator.command_pose)
          position: [0.0, 0.0, 0.543]              # m, base frame
          orientation_zxz_deg: [30.0, 8.0, -30.0]  # the book's (psi, theta, phi), degrees
          # or  orientation_zxz: [psi, theta, phi] (rad)  or  quaternion: [x, y, z, w]
          # (none of them: identity)
      - wait: 0.3              # s, hold still
      - circle:                # approach move to its start, then waypoints at waypoint_dt
          center: [0.0, 0.0, 0.536]   # m
          radius: 0.015               # m
          tilt: 0.2                   # rad (or tilt_deg): plane tilted from horizontal about
          tilt_azimuth: 0.0           #   the horizontal axis (cos az, sin az, 0) (rad or _deg)
          period: 1.5                 # s per turn at full speed
          turns: 2                    # full-speed turns + the two ramps (angle 2π·turns)
          ramp: 0.75                  # s to reach full speed, and to stop (default period/2)
          wobble: 0.07                # rad (or _deg): platform tilt about the tangent axis
          torsion: 0.05               # rad (or _deg): amplitude of the twist about the normal
          waypoint_dt: 0.01           # s between waypoints (default 0.01)
          # base orientation: orientation_zxz_deg / orientation_zxz / quaternion (default I)

The circle: ψ(t) rises from rest with a smootherstep speed ramp (ψ̇ = ω σ(t/ramp), σ(x) =
10x³ − 15x⁴ + 6x⁵, so ψ̈ and ψ⃛ start and end at 0), runs at ω = 2π/period, and ramps down to
rest after 2π·turns rad. With u, v, n the rotated x, y, z axes of the tilted plane:
p = c + r (cos ψ u + sin ψ v), and R = exp(w(ψ)^) R_c with w = wobble·e_t(ψ) + torsion·sin ψ·n,
e_t = −sin ψ u + cos ψ v, so x, y, z (tilt), the two tilts (wobble) and the rotation about the
normal (torsion) all move. The waypoints carry the exact analytic twist and acceleration
(Ω = J_l(w) ẇ, α = J_l ẅ + J̇_l ẇ), so the quintic interpolation follows the analytic circle to
within (waypoint_dt)⁶ terms.

Each step runs when the previous one has ended (motion durations come from planning the whole
program once, from the initial pose, with the same limits and tick): ``compile_program`` returns
a ``ProgramSchedule`` of ``ScheduledCommand`` with absolute times, and ``ProgramRunner`` issues
them at the first tick at or after their time.

``EXAMPLE_PROGRAM`` below exercises all 6 DOF within the inria_left_hand limits (legs 0.50–0.57 m,
home z = 0.533 m, the preset's ``motion`` limits); the tests check that.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import yaml

from hexapod_control.trajectory_generator import (
    CommandResult,
    TrajectoryGenerator,
    TrajectoryLimits,
    Waypoint,
    rotation_from,
)
from hexapod_control.trajectory_paths import omega_alpha
from hexapod_kinematics.path import Path
from hexapod_kinematics.rotations import euler_zxz_to_matrix, exp_so3

EXAMPLE_PROGRAM = """\
start_time: 0.5
steps:
  - pose: {position: [0.0, 0.0, 0.543], orientation_zxz_deg: [30.0, 8.0, -30.0]}
  - wait: 0.3
  - pose: {position: [0.01, -0.01, 0.528], orientation_zxz_deg: [0.0, 0.0, 10.0]}
  - wait: 0.3
  - circle:
      center: [0.0, 0.0, 0.536]
      radius: 0.015
      tilt_deg: 12.0
      tilt_azimuth_deg: 30.0
      period: 1.5
      turns: 2
      ramp: 0.75
      wobble_deg: 4.0
      torsion_deg: 3.0
      waypoint_dt: 0.01
  - wait: 0.3
  - pose: {position: [0.0, 0.0, 0.533]}
"""
"""The example demo program (YAML text): a pose step, another, the fast tilted circle, home."""

_TIME_TOLERANCE = 1e-9  # s: a command is due at the first tick >= its time minus this


class ProgramError(ValueError):
    """A malformed or infeasible program; the message names the step and the field."""


# --- steps -------------------------------------------------------------------------------------


def _number(value: Any, field: str, minimum: float | None = None, strict: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ProgramError(f'{field}: not a number: {value!r}') from None
    if not math.isfinite(x):
        raise ProgramError(f'{field}: must be finite, got {x}')
    if minimum is not None and (x < minimum or (strict and x == minimum)):
        raise ProgramError(f'{field}: must be {">" if strict else ">="} {minimum}, got {x}')
    return x


def _vector3(value: Any, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ProgramError(f'{field}: not a list of numbers: {value!r}') from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ProgramError(f'{field}: needs 3 finite numbers, got {value!r}')
    return arr


def _angle(spec: Mapping, key: str, field: str, default: float = 0.0) -> float:
    if key in spec and f'{key}_deg' in spec:
        raise ProgramError(f'{field}: give {key} (rad) or {key}_deg, not both')
    if f'{key}_deg' in spec:
        return math.radians(_number(spec[f'{key}_deg'], f'{field}.{key}_deg'))
    if key in spec:
        return _number(spec[key], f'{field}.{key}')
    return default


def _orientation(spec: Mapping, field: str) -> np.ndarray:
    keys = [k for k in ('orientation_zxz_deg', 'orientation_zxz', 'quaternion') if k in spec]
    if len(keys) > 1:
        raise ProgramError(f'{field}: give one orientation, got {keys}')
    if not keys:
        return np.eye(3)
    key = keys[0]
    if key == 'quaternion':
        try:
            return rotation_from(spec[key], f'{field}.quaternion')
        except ValueError as exc:
            raise ProgramError(str(exc)) from None
    angles = _vector3(spec[key], f'{field}.{key}')
    if key.endswith('_deg'):
        angles = np.radians(angles)
    return euler_zxz_to_matrix(*angles)


def _check_keys(spec: Any, allowed: set[str], field: str) -> Mapping:
    if not isinstance(spec, Mapping):
        raise ProgramError(f'{field}: must be a mapping')
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ProgramError(f'{field}: unknown key(s) {unknown}; allowed: {sorted(allowed)}')
    return spec


_ORIENTATION_KEYS = {'orientation_zxz_deg', 'orientation_zxz', 'quaternion'}


@dataclasses.dataclass(frozen=True, eq=False)
class PoseStep:
    """Move to ``position`` (3,) m, ``rotation`` (3, 3) at rest."""

    position: np.ndarray
    rotation: np.ndarray


@dataclasses.dataclass(frozen=True)
class WaitStep:
    """Hold still for ``duration`` s."""

    duration: float


def _smootherstep(x: float) -> tuple[float, float, float]:
    """(∫₀ˣ σ, σ(x), σ'(x)) of σ(x) = 10x³ − 15x⁴ + 6x⁵."""
    x2 = x * x
    x3 = x2 * x
    return (
        x2 * x2 * (2.5 - 3.0 * x + x2),
        x3 * (10.0 - 15.0 * x + 6.0 * x2),
        30.0 * x2 * (1.0 - 2.0 * x + x2),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class CircleStep:
    """The fast tilted circle (see the module docstring). Lengths m, angles rad, times s."""

    center: np.ndarray
    radius: float
    tilt: float
    tilt_azimuth: float
    period: float
    turns: float
    ramp: float
    wobble: float
    torsion: float
    rotation: np.ndarray
    waypoint_dt: float

    def __post_init__(self) -> None:
        axis = np.array([math.cos(self.tilt_azimuth), math.sin(self.tilt_azimuth), 0.0])
        plane = exp_so3(axis * self.tilt)
        object.__setattr__(self, '_u', plane[:, 0].copy())
        object.__setattr__(self, '_v', plane[:, 1].copy())
        object.__setattr__(self, '_n', plane[:, 2].copy())
        omega = 2.0 * math.pi / self.period
        cruise = 2.0 * math.pi * self.turns / omega - self.ramp
        if cruise < 0.0:
            raise ProgramError(
                f'circle: turns = {self.turns} is too few for ramp = {self.ramp} s at period '
                f'{self.period} s (the two ramps alone cover {self.ramp / self.period:.3g} turns)'
            )
        object.__setattr__(self, '_omega', omega)
        object.__setattr__(self, '_cruise', cruise)

    @property
    def duration(self) -> float:
        """s from the start point at rest to the end at rest."""
        return 2.0 * self.ramp + self._cruise

    def phase(self, t: float) -> tuple[float, float, float]:
        """(ψ rad, ψ̇ rad/s, ψ̈ rad/s²) at ``t`` s from the circle's start, clamped."""
        w, Tr, T = self._omega, self.ramp, self.duration
        t = min(max(t, 0.0), T)
        if t < Tr:
            integral, sigma, dsigma = _smootherstep(t / Tr)
            return w * Tr * integral, w * sigma, w * dsigma / Tr
        if t <= Tr + self._cruise:
            return 0.5 * w * Tr + w * (t - Tr), w, 0.0
        integral, sigma, dsigma = _smootherstep((T - t) / Tr)
        return 2.0 * math.pi * self.turns - w * Tr * integral, w * sigma, -w * dsigma / Tr

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact (p (3,) m, R (3, 3), twist (6,), acceleration (6,)) at ``t`` s, base frame."""
        psi, psid, psidd = self.phase(t)
        c, s = math.cos(psi), math.sin(psi)
        e_r = c * self._u + s * self._v
        e_t = -s * self._u + c * self._v
        r = self.radius
        p = self.center + r * e_r
        v = r * psid * e_t
        a = r * psidd * e_t - r * psid * psid * e_r
        w = self.wobble * e_t + self.torsion * s * self._n
        dw = -self.wobble * e_r + self.torsion * c * self._n
        ddw = -self.wobble * e_t - self.torsion * s * self._n
        wd = dw * psid
        wdd = ddw * psid * psid + dw * psidd
        omega, alpha = omega_alpha(w.tolist(), wd.tolist(), wdd.tolist())
        R = exp_so3(w) @ self.rotation
        return p, R, np.array([*v, *omega]), np.array([*a, *alpha])

    def waypoints(self) -> list[Waypoint]:
        """Waypoints every ≈ ``waypoint_dt`` s (exactly ``duration``/M), the last one at rest."""
        T = self.duration
        m = max(1, math.ceil(T / self.waypoint_dt - 1e-9))
        out = []
        for k in range(1, m + 1):
            t = T * k / m
            p, R, twist, acc = self.state(t)
            if k == m:
                out.append(Waypoint(t, p, R))
            else:
                out.append(Waypoint(t, p, R, twist, acc))
        return out


Step = PoseStep | WaitStep | CircleStep


@dataclasses.dataclass(frozen=True)
class DemoProgram:
    """Parsed program: ``start_time`` s and the steps in order."""

    start_time: float
    steps: tuple[Step, ...]


def _parse_circle(spec: Any, field: str) -> CircleStep:
    allowed = {
        'center',
        'radius',
        'period',
        'turns',
        'ramp',
        'waypoint_dt',
        *(
            f'{k}{suffix}'
            for k in ('tilt', 'tilt_azimuth', 'wobble', 'torsion')
            for suffix in ('', '_deg')
        ),
        *_ORIENTATION_KEYS,
    }
    spec = _check_keys(spec, allowed, field)
    for key in ('center', 'radius', 'period', 'turns'):
        if key not in spec:
            raise ProgramError(f'{field}.{key}: missing')
    period = _number(spec['period'], f'{field}.period', 0.0, strict=True)
    return CircleStep(
        center=_vector3(spec['center'], f'{field}.center'),
        radius=_number(spec['radius'], f'{field}.radius', 0.0, strict=True),
        tilt=_angle(spec, 'tilt', field),
        tilt_azimuth=_angle(spec, 'tilt_azimuth', field),
        period=period,
        turns=_number(spec['turns'], f'{field}.turns', 0.0, strict=True),
        ramp=_number(spec.get('ramp', 0.5 * period), f'{field}.ramp', 0.0, strict=True),
        wobble=_angle(spec, 'wobble', field),
        torsion=_angle(spec, 'torsion', field),
        rotation=_orientation(spec, field),
        waypoint_dt=_number(spec.get('waypoint_dt', 0.01), f'{field}.waypoint_dt', 0.0, True),
    )


def parse_program(data: Mapping | str) -> DemoProgram:
    """Validate a program (a mapping, or YAML text) against the schema; ``ProgramError`` names
    the step and field of the first problem."""
    if isinstance(data, str):
        try:
            data = yaml.safe_load(data)
        except yaml.YAMLError as exc:
            raise ProgramError(f'program: not valid YAML ({exc})') from None
    data = _check_keys(data, {'start_time', 'steps'}, 'program')
    start = _number(data.get('start_time', 0.0), 'program.start_time', 0.0)
    raw_steps = data.get('steps')
    if not isinstance(raw_steps, Sequence) or isinstance(raw_steps, str) or not raw_steps:
        raise ProgramError('program.steps: needs a non-empty list of steps')
    steps: list[Step] = []
    for i, raw in enumerate(raw_steps):
        field = f'steps[{i}]'
        if not isinstance(raw, Mapping) or len(raw) != 1:
            raise ProgramError(
                f'{field}: each step is one of pose: {{...}}, wait: s, circle: {{}}'
            )
        ((kind, spec),) = raw.items()
        if kind == 'pose':
            spec = _check_keys(spec, {'position', *_ORIENTATION_KEYS}, f'{field}.pose')
            if 'position' not in spec:
                raise ProgramError(f'{field}.pose.position: missing')
            steps.append(
                PoseStep(
                    _vector3(spec['position'], f'{field}.pose.position'),
                    _orientation(spec, f'{field}.pose'),
                )
            )
        elif kind == 'wait':
            steps.append(WaitStep(_number(spec, f'{field}.wait', 0.0)))
        elif kind == 'circle':
            steps.append(_parse_circle(spec, f'{field}.circle'))
        else:
            raise ProgramError(f'{field}: unknown step {kind!r} (pose, wait or circle)')
    return DemoProgram(start, tuple(steps))


def load_program(path: str | FilePath) -> DemoProgram:
    """Read and validate a program YAML file."""
    with open(path, encoding='utf-8') as f:
        text = f.read()
    try:
        return parse_program(text)
    except ProgramError as exc:
        raise ProgramError(f'{path}: {exc}') from None


# --- schedule ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class ScheduledCommand:
    """One command at absolute sim time ``time`` s: kind 'pose' (``position``, ``rotation``) or
    'waypoints' (``waypoints``, times relative to ``time``); ``duration`` s as planned."""

    time: float
    kind: str
    label: str
    duration: float
    position: np.ndarray | None = None
    rotation: np.ndarray | None = None
    waypoints: tuple[Waypoint, ...] = ()
    path: Path | None = None
    """The path planned (and validated) when the program was compiled, reused if it still starts
    at the generator's state (so issuing does not plan and validate again mid-run)."""
    verdict: Any = None
    """The validator's verdict on ``path`` (reported when the command is issued)."""

    def issue(self, generator: TrajectoryGenerator, t: float) -> CommandResult:
        """Send this command to ``generator`` at time ``t`` s."""
        if self.path is not None:
            result = generator.command_planned(t, self.kind, self.path, self.verdict)
            if result.accepted:
                return result
        if self.kind == 'pose':
            return generator.command_pose(t, self.position, self.rotation)
        return generator.command_waypoints(t, self.waypoints)


@dataclasses.dataclass(frozen=True)
class ProgramSchedule:
    """The compiled program: commands in time order and the time (s) the last motion ends."""

    commands: tuple[ScheduledCommand, ...]
    end_time: float


def compile_program(
    program: DemoProgram,
    limits: TrajectoryLimits,
    dt: float | None,
    initial_position,
    initial_rotation,
    validator=None,
) -> ProgramSchedule:
    """Plan the whole program once from the initial pose (at rest) and return its schedule.

    Raises ``ProgramError`` naming the step if any command is rejected (infeasible timing, bad
    pose, or the ``validator``'s verdict).
    """
    generator = TrajectoryGenerator(limits, dt, initial_position, initial_rotation, validator)
    t = program.start_time
    commands: list[ScheduledCommand] = []

    def issue(command: ScheduledCommand, index: int) -> float:
        result = command.issue(generator, command.time)
        if not result.accepted:
            raise ProgramError(f'steps[{index}] ({command.label}): rejected: {result.reason}')
        final = dataclasses.replace(
            command, duration=result.duration, path=result.path, verdict=result.verdict
        )
        commands.append(final)
        return result.duration

    for i, step in enumerate(program.steps):
        if isinstance(step, WaitStep):
            t += step.duration
        elif isinstance(step, PoseStep):
            cmd = ScheduledCommand(t, 'pose', f'pose {i}', 0.0, step.position, step.rotation)
            t += issue(cmd, i)
        else:
            p0, R0, _, _ = step.state(0.0)
            approach = ScheduledCommand(t, 'pose', f'circle {i}: approach', 0.0, p0, R0)
            t += issue(approach, i)
            circle = ScheduledCommand(
                t, 'waypoints', f'circle {i}', 0.0, waypoints=tuple(step.waypoints())
            )
            t += issue(circle, i)
    return ProgramSchedule(tuple(commands), t)


class ProgramRunner:
    """Issues a schedule's commands at the first tick at or after their time (deterministic)."""

    def __init__(self, schedule: ProgramSchedule) -> None:
        self.schedule = schedule
        self._next = 0

    @property
    def finished(self) -> bool:
        """True once every command has been issued."""
        return self._next >= len(self.schedule.commands)

    def skip_before(self, t: float) -> int:
        """Drop the commands due before ``t`` s (a node joining a running loop: they are past,
        and the platform is not where the program left it); returns how many."""
        commands = self.schedule.commands
        first = self._next
        while self._next < len(commands) and commands[self._next].time < t - _TIME_TOLERANCE:
            self._next += 1
        return self._next - first

    def issue_due(
        self, generator: TrajectoryGenerator, t: float
    ) -> list[tuple[ScheduledCommand, CommandResult]]:
        """Issue every command due at ``t`` s (call before ``generator.update(t)``)."""
        issued = []
        commands = self.schedule.commands
        while self._next < len(commands) and commands[self._next].time <= t + _TIME_TOLERANCE:
            command = commands[self._next]
            self._next += 1
            issued.append((command, command.issue(generator, _issue_time(command, generator, t))))
        return issued


ON_TIME = 0.005
"""s: a command found due this much after its time or less is issued at its time."""


def _issue_time(command: ScheduledCommand, generator: TrajectoryGenerator, t: float) -> float:
    """When a command found due at tick ``t`` starts: at its own time, where the program was
    compiled and validated (the path planned then starts at the reference's state there, so it
    is followed as it is: no planning or validation in the loop, which takes tens of ms for a
    waypoint path), unless the generator has moved past that time or it is more than ``ON_TIME``
    ago (then the reference has gone on, and the command is planned from the state at ``t``)."""
    if generator.time <= command.time and t - command.time <= ON_TIME:
        return min(command.time, t)  # (a time due within _TIME_TOLERANCE after t: at t)
    return max(t, generator.time)
