"""MultiDOFJointTrajectory -> waypoints: wrong numbers of twists per point, and velocities or
accelerations on some points only, are refused with the point and field named (issue 11 row 12:
they used to be accepted silently, the extra twists or the partial ones ignored)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from hexapod_control.ros.conversions import waypoints_from_msg
from hexapod_kinematics.ros import conversions as cv

HOME = np.array([0.0, 0.0, 0.533])


def _msg(n=4, velocities=None, accelerations=None):
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = cv.BASE_FRAME
    msg.joint_names = [cv.PLATFORM_JOINT]
    for i in range(n):
        pt = MultiDOFJointTrajectoryPoint()
        pt.transforms = [cv.transform_to_msg(HOME + np.array([0.001 * i, 0, 0]), np.eye(3))]
        pt.velocities = [Twist() for _ in range((velocities or {}).get(i, 0))]
        pt.accelerations = [Twist() for _ in range((accelerations or {}).get(i, 0))]
        pt.time_from_start = cv.ns_to_duration((i + 1) * 100_000_000)
        msg.points.append(pt)
    return msg


def test_velocities_and_accelerations_on_every_point_or_none_are_taken():
    assert all(w.twist is None for w in waypoints_from_msg(_msg()))
    every = waypoints_from_msg(_msg(velocities=dict.fromkeys(range(4), 1)))
    assert all(w.twist is not None and not np.any(w.twist) for w in every)


@pytest.mark.parametrize(
    ('kwargs', 'reason'),
    [
        (
            {'velocities': {2: 2}},
            'point 2: velocities: 2 twists, but the trajectory has one joint',
        ),
        ({'accelerations': {0: 3}}, 'point 0: accelerations: 3 twists'),
        ({'velocities': {3: 1}}, 'velocities given on 1 of 4 points (3): give them on every'),
        ({'accelerations': {0: 1, 1: 1}}, 'accelerations given on 2 of 4 points (0, 1)'),
    ],
    ids=['two-velocities', 'three-accelerations', 'velocities-on-one', 'accelerations-on-two'],
)
def test_wrong_twist_counts_are_refused_naming_the_point(kwargs, reason):
    with pytest.raises(ValueError) as exc:
        waypoints_from_msg(_msg(**kwargs))
    assert str(exc.value).startswith(reason), str(exc.value)
