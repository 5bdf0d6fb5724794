"""Message <-> numpy conversion for trajectory commands (waypoints), the control package's own.

The shared types (poses, twists, stamps, diagnostics) are in
``hexapod_kinematics.ros.conversions``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from hexapod_control.trajectory_generator import Waypoint
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.rotations import euler_zxz_to_matrix


def finite_position(values: Sequence[float]) -> np.ndarray:
    """(3,) m of 3 finite numbers; anything else is a ValueError naming the values."""
    p = np.asarray(values, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f'position must be 3 finite numbers (m), got {list(values)}')
    return p


MIN_POINT_BYTES = 20
"""The smallest serialised MultiDOFJointTrajectoryPoint: three empty sequences and a Duration."""


def trajectory_header_from_cdr(data: bytes) -> tuple[int, str, list[str], int]:
    """(stamp ns, frame_id, joint_names, number of points) of MultiDOFJointTrajectory bytes,
    read from the first few dozen bytes whatever the message's size (the trajectory node decides
    on a command's size before anything reads its points). Raises ``cv.MessageError`` on bytes
    that cannot be such a message (including a point count the bytes cannot hold)."""
    try:
        r = cdr.Reader(data)
        stamp, frame = r.header()
        count = r.u32()
        if count > 16:
            raise cdr.CdrError(f'{count} joint names (the trajectory has one joint)')
        names = [r.string().decode(errors='replace') for _ in range(count)]
        points = r.u32()
    except cdr.CdrError as exc:
        raise cv.MessageError(f'malformed message: {exc}') from None
    if points * MIN_POINT_BYTES > len(data) - r.pos:
        raise cv.MessageError(
            f'malformed message: {points} points cannot fit in {len(data)} bytes'
        )
    return stamp, frame.decode(errors='replace'), names, points


def waypoints_from_msg(msg: MultiDOFJointTrajectory) -> list[Waypoint]:
    """The ``Waypoint`` of every point (``waypoint_from_msg``). Velocities, like accelerations,
    are given on every point or on none: a list that has them on some points only is a client
    bug (e.g. zeros on the last point meaning "at rest", which the others would then be
    estimated around), refused with the points named. ValueError names the point and field."""
    waypoints = []
    for i, pt in enumerate(msg.points):
        try:
            waypoints.append(waypoint_from_msg(pt))
        except ValueError as exc:
            raise ValueError(f'point {i}: {exc}') from None
    n = len(waypoints)
    for field in ('velocities', 'accelerations'):
        given = [i for i, pt in enumerate(msg.points) if getattr(pt, field)]
        if given and len(given) != n:
            shown = ', '.join(map(str, given[:5])) + (', ...' if len(given) > 5 else '')
            raise ValueError(
                f'{field} given on {len(given)} of {n} points ({shown}): give them on every '
                'point or on none (then they are estimated)'
            )
    return waypoints


def waypoint_from_msg(pt: MultiDOFJointTrajectoryPoint) -> Waypoint:
    """The ``Waypoint`` of one MultiDOFJointTrajectoryPoint (one transform; optional velocity
    and acceleration, one each: the one joint; time_from_start). The generator validates the
    values."""
    if len(pt.transforms) != 1:
        raise ValueError(f'each point needs exactly one transform, got {len(pt.transforms)}')
    for field in ('velocities', 'accelerations'):
        if len(getattr(pt, field)) > 1:
            raise ValueError(
                f'{field}: {len(getattr(pt, field))} twists, but the trajectory has one joint '
                f'({cv.PLATFORM_JOINT!r}): give one twist or none'
            )
    tr = pt.transforms[0]
    twist = cv.twist_from_msg(pt.velocities[0]) if pt.velocities else None
    accel = cv.twist_from_msg(pt.accelerations[0]) if pt.accelerations else None
    q = tr.rotation
    return Waypoint(
        cv.duration_to_ns(pt.time_from_start) * 1e-9,
        np.array([tr.translation.x, tr.translation.y, tr.translation.z]),
        np.array([q.x, q.y, q.z, q.w]),
        twist,
        accel,
    )


def trajectory_to_msg(points, source: str = 'waypoints') -> MultiDOFJointTrajectory:
    """MultiDOFJointTrajectory of a list of ``{position (m), orientation_zxz_deg, time (s)}``
    (the book's z-x-z Euler angles in degrees, time from the start of the command).

    ``source`` names the input in errors (e.g. the YAML file)."""
    if not isinstance(points, list) or not points:
        raise ValueError(f'{source}: expected a list of {{position, orientation_zxz_deg, time}}')
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = cv.BASE_FRAME
    msg.joint_names = [cv.PLATFORM_JOINT]
    for i, point in enumerate(points):
        if not isinstance(point, dict) or 'position' not in point or 'time' not in point:
            raise ValueError(f'{source}: point {i}: needs position (m) and time (s)')
        angles = point.get('orientation_zxz_deg', (0.0, 0.0, 0.0))
        R = euler_zxz_to_matrix(*(math.radians(float(a)) for a in angles))
        pt = MultiDOFJointTrajectoryPoint()
        pt.transforms = [cv.transform_to_msg(finite_position(point['position']), R)]
        t = float(point['time'])
        if not (math.isfinite(t) and t > 0):
            raise ValueError(f'{source}: point {i}: time must be > 0 s, got {t}')
        pt.time_from_start = cv.ns_to_duration(round(t * 1e9))
        msg.points.append(pt)
    return msg
