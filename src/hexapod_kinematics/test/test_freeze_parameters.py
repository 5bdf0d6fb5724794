"""``ros.params.freeze_parameters``: a parameter read at start cannot be changed at run time (the
answer says why and what to do); the live ones can. In-process rclpy, no other node."""

from __future__ import annotations

import rclpy
from rclpy.parameter import Parameter

from hexapod_kinematics.ros.domain import private_domain
from hexapod_kinematics.ros.params import freeze_parameters


def test_only_the_live_parameters_change_at_run_time():
    context = rclpy.Context()
    with private_domain() as domain:
        rclpy.init(context=context, domain_id=domain)
        _check(context)


def _check(context):
    try:
        node = rclpy.create_node('frozen', context=context, start_parameter_services=False)
        node.declare_parameter('timing.rate', 1000.0)
        node.declare_parameter('controller.mode', 'computed_torque')
        freeze_parameters(node, ('controller.mode',))
        (r,) = node.set_parameters([Parameter('timing.rate', value=500.0)])
        assert not r.successful and r.reason.startswith('timing.rate: read when the node starts')
        assert 'at run time only controller.mode' in r.reason
        assert node.get_parameter('timing.rate').value == 1000.0
        (r,) = node.set_parameters([Parameter('use_sim_time', value=True)])
        assert not r.successful and not node.get_parameter('use_sim_time').value
        assert not node.get_clock().ros_time_is_active
        (r,) = node.set_parameters([Parameter('controller.mode', value='hold')])
        assert r.successful and node.get_parameter('controller.mode').value == 'hold'
        node.destroy_node()
    finally:
        context.try_shutdown()
