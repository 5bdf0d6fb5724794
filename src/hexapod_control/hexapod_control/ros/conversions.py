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
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.rotations import euler_zxz_to_matrix


def finite_position(values: Sequence[float]) -> np.ndarray:
    """(3,) m of 3 finite numbers; anything else is a ValueError naming the values."""
    p = np.asarray(values, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f'position must be 3 finite numbers (m), got {list(values)}')
    return p


def waypoint_from_msg(pt: MultiDOFJointTrajectoryPoint) -> Waypoint:
    """The ``Waypoint`` of one MultiDOFJointTrajectoryPoint (one transform; optional velocity
    and acceleration; time_from_start). The generator validates the values."""
    if len(pt.transforms) != 1:
        raise ValueError(f'each point needs exactly one transform, got {len(pt.transforms)}')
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
