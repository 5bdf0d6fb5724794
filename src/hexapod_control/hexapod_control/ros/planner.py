"""The trajectory node's commands planned and validated off the loop's thread (issue 11, row 8).

``CommandPlanner`` (the node's side) sends each command, with the reference state it must start
from, to a worker process (``hexapod_kinematics.ros.offload``) whose handler is ``make_handler``
here: a ``TrajectoryGenerator`` with the node's limits, tick, reach, bounds and the guard's
validator, which plans and validates (``TrajectoryGenerator.plan``) and answers. The worker
deserialises ``platform/trajectory`` itself, so a 20,000-point message costs the node one copy
of its bytes. A waypoint path comes back as four arrays in files under ``/dev/shm`` that the
node maps (``MappedWaypointPath``, O(1) to build); a pose move comes back as its verdict, and
the node plans the same Ruckig problem again from the same state (~0.1 ms) to follow it.

Measured (bench and tests/test_faults.py): a 10,000-waypoint trajectory plans and validates in
seconds in the worker while the loop keeps its ticks; a 100,000-point one is refused by its
header alone (``trajectory.max_waypoints``).
"""

from __future__ import annotations

import atexit
import dataclasses
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from hexapod_control.trajectory_generator import CommandResult, TrajectoryGenerator
from hexapod_control.trajectory_generator import TrajectoryLimits as Limits
from hexapod_control.trajectory_paths import MappedWaypointPath
from hexapod_kinematics.path import PathSample
from hexapod_kinematics.ros.offload import Offload, OffloadError

ARRAYS = ('knots', 'coefficients', 'positions', 'rotations')


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """What the worker's generator needs (pickled to it once)."""

    limits: Limits
    dt: float
    max_duration: float
    max_waypoints: int
    reach: float | None
    preset: object | None
    """The robot preset for the guard's validator (None: commands are not validated)."""


@dataclasses.dataclass(frozen=True)
class PlannedVerdict:
    """What the node reports of the guard's verdict on a path planned in the worker."""

    accepted: bool
    reason: str = ''
    peak_leg_force: float | None = None


@dataclasses.dataclass
class Plan:
    """A command's answer: accepted or not with the reason, the path to follow (a mapped
    waypoint path; None for a pose, which the node re-plans), the duration (s) and the wall
    seconds the worker spent."""

    accepted: bool
    reason: str
    duration: float
    path: object | None = None
    seconds: float = 0.0
    verdict: PlannedVerdict | None = None


def make_handler(config: PlannerConfig):
    """The worker's handler: ``handler((kind, start, payload)) -> dict``; ``start`` is a
    PathSample's (position, rotation, twist, acceleration); ``payload`` (position,
    quaternion) for 'pose', the CDR bytes of a MultiDOFJointTrajectory for 'waypoints'."""
    import time

    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from hexapod_control.ros.conversions import waypoints_from_msg

    validator = None
    if config.preset is not None:
        from hexapod_kinematics.guard import GuardConfig, validate_path

        guard = GuardConfig.from_preset(config.preset)

        def validator(path):
            return validate_path(guard, path)

    home = np.array([0.0, 0.0, 0.5])
    gen = TrajectoryGenerator(
        config.limits,
        config.dt,
        home,
        np.eye(3),
        validator,
        max_duration=config.max_duration,
        max_waypoints=config.max_waypoints,
        reach=config.reach,
    )
    # the first plan and validation in a process load the compiled kernels (seconds): now
    near = home + np.array([1e-4, 0.0, 0.0])
    gen.plan('pose', gen.start_state(0.0), (near, [0.0, 0.0, 0.0, 1.0]))
    directory = Path(tempfile.mkdtemp(prefix='hexapod-plans-', dir=_shm()))
    atexit.register(shutil.rmtree, directory, ignore_errors=True)
    counter = [0]

    def handle(request) -> dict:
        t0 = time.perf_counter()
        kind, (p, R, twist, acc), payload = request
        start = PathSample(np.asarray(p), np.asarray(R), np.asarray(twist), np.asarray(acc))
        if kind == 'waypoints':
            try:
                msg = deserialize_message(payload, MultiDOFJointTrajectory)
            except Exception as exc:  # malformed bytes: the reason, never a dead worker
                return _answer(False, f'malformed message: {exc}', 0.0, t0)
            try:
                command = waypoints_from_msg(msg)
            except ValueError as exc:
                return _answer(False, f'bad waypoint: {exc}', 0.0, t0)
        else:
            command = payload
        result: CommandResult = gen.plan(kind, start, command)
        answer = _answer(result.accepted, result.reason, result.duration, t0)
        verdict = result.verdict
        if verdict is not None:
            peak = getattr(verdict, 'peak_leg_force', None)
            answer['verdict'] = (
                bool(getattr(verdict, 'accepted', result.accepted)),
                str(getattr(verdict, 'reason', '') or ''),
                None if peak is None else float(peak),
            )
        if result.accepted and kind == 'waypoints':
            counter[0] += 1
            files = {}
            for name in ARRAYS:
                f = directory / f'{os.getpid()}-{counter[0]}-{name}.npy'
                np.save(f, getattr(result.path, name))
                files[name] = str(f)
            answer['files'] = files
        return answer

    return handle


def _answer(accepted: bool, reason: str, duration: float, t0: float) -> dict:
    import time

    return {
        'accepted': accepted,
        'reason': reason,
        'duration': duration,
        'seconds': time.perf_counter() - t0,
    }


def _shm() -> str | None:
    return '/dev/shm' if os.path.isdir('/dev/shm') and os.access('/dev/shm', os.W_OK) else None


def _mapped(_key, answer: dict) -> Plan:
    """On the reader thread: the files of an accepted waypoint path mapped (and unlinked: the
    mapping keeps the data), the path built for sampling."""
    files = answer.get('files')
    path = None
    if files:
        arrays = {}
        for name in ARRAYS:
            arrays[name] = np.load(files[name], mmap_mode='r')
            Path(files[name]).unlink(missing_ok=True)
        path = MappedWaypointPath(
            arrays['knots'], arrays['coefficients'], arrays['positions'], arrays['rotations']
        )
    verdict = answer.get('verdict')
    return Plan(
        answer['accepted'],
        answer['reason'],
        answer['duration'],
        path,
        answer['seconds'],
        None if verdict is None else PlannedVerdict(*verdict),
    )


class CommandPlanner:
    """The node's side: ``submit(key, kind, start, payload)`` and ``poll() -> [(key, Plan)]``,
    neither blocking; the worker starts on the first command."""

    def __init__(self, config: PlannerConfig):
        self.offload = Offload(
            'hexapod_control.ros.planner:make_handler',
            config,
            name='trajectory-planner',
            on_result=_mapped,
        )

    @property
    def busy(self) -> bool:
        return self.offload.in_flight > 0

    def start(self) -> None:
        """Start the worker now (it warms up while the graph starts), not on the first command."""
        self.offload.start()

    def submit(self, key, kind: str, start: PathSample, payload) -> None:
        state = (start.position, start.rotation, start.twist, start.acceleration)
        self.offload.submit(key, (kind, state, payload))

    def poll(self) -> list[tuple[object, Plan]]:
        out = []
        for key, result in self.offload.poll():
            if isinstance(result, OffloadError):
                result = Plan(False, f'planner: {result.message}', 0.0)
            out.append((key, result))
        return out

    def close(self) -> None:
        self.offload.close()
