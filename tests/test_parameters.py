"""Every parameter of every node carries what ``ros2 param describe`` shows a user: a description
(with its unit), a range for every bounded number, the allowed values of an enumerated string, and
``read_only`` unless a change at run time is supported. Enumerated strings are validated: a typo is
a configuration error naming the parameter, never a silent fallback.

The nodes are built in this process (real rclpy nodes on a private domain, nothing spun).
"""

from __future__ import annotations

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from hexapod_control.graph import GRAPH
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.ros.params import ConfigError

RUNTIME_CHANGEABLE = {('controller', 'controller.mode')}
"""The parameters a running node takes a new value of (everything else is read-only)."""
FREE_STRINGS = {
    'robot.preset',  # a preset name or a path
    'trajectory.program',  # a path or a name in config/
    'recording.path',
    'recording.directory',
    'plant.trace_path',
    'plant.summary_path',
    'plant.true.preset',  # the machine as built: a preset name or a path
    'foxglove.address',  # a host name or an IP address
}
"""String parameters that are names or paths, not a choice among fixed values."""
NUMERIC = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE)


def _build(spec, context, overrides=(), log=None):
    """The node of ``spec`` with these parameter overrides (the plant records to ``log``; the
    live view serves on a free port, so that parallel runs never collide on 8765)."""
    if spec.name == 'plant':
        recording = [Parameter('recording.path', value=str(log))] if log else []
        enabled = Parameter('recording.enabled', value=log is not None)
        overrides = [enabled, *recording, *overrides]
    if spec.name == 'foxglove':
        overrides = [Parameter('foxglove.port', value=0), *overrides]
    return spec.node_class()(context=context, parameter_overrides=list(overrides))


@pytest.fixture
def nodes(rclpy_context, tmp_path):
    built = [_build(spec, rclpy_context, log=tmp_path / 'plant.mcap') for spec in GRAPH]
    try:
        yield built
    finally:
        for node in built:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()


def _declared(node):
    names = [n for n in node._parameters if n != 'use_sim_time']  # rclpy's own
    return list(zip(names, node.describe_parameters(names), strict=True))


def test_every_parameter_is_described_ranged_and_read_only_unless_live(nodes):
    assert {n.get_name() for n in nodes} == {s.name for s in GRAPH}
    problems, total = [], 0
    for node in nodes:
        for name, d in _declared(node):
            total += 1
            where = f'{node.get_name()}: {name}'
            if len(d.description) < 8:
                problems.append(f'{where}: no description')
            value_type = node._parameters[name].type_.value  # also for unset (NOT_SET) ones
            if value_type in NUMERIC and not (d.floating_point_range or d.integer_range):
                problems.append(f'{where}: a number without a range')
            if (
                value_type == ParameterType.PARAMETER_STRING
                and name not in FREE_STRINGS
                and not d.additional_constraints.startswith('one of: ')
            ):
                problems.append(f'{where}: an enumerated string without its choices')
            live = (node.get_name(), name) in RUNTIME_CHANGEABLE
            if d.read_only == live:
                problems.append(f'{where}: read_only={d.read_only}')
    assert total > 80, total
    assert not problems, '\n'.join(problems)


CHOICES = [
    ('dk_observer', 'observer.method'),
    ('dk_observer', 'observer.backend'),
    ('controller', 'timing.mode'),
    ('controller', 'controller.model'),
    ('controller', 'controller.mode'),
    ('controller', 'controller.wait_for_reference'),
    ('plant', 'timing.mode'),
    ('plant', 'plant.integrator'),
    ('plant', 'recording.compression'),
]


@pytest.mark.parametrize(('node_name', 'param'), CHOICES)
def test_an_enumerated_string_refuses_a_typo(rclpy_context, tmp_path, node_name, param):
    spec = next(s for s in GRAPH if s.name == node_name)
    with pytest.raises(ConfigError, match=rf'{param}.*one of'):
        _build(spec, rclpy_context, [Parameter(param, value='lock_step')], tmp_path / 'x.mcap')


def test_a_number_outside_its_range_names_the_parameter(rclpy_context):
    spec = next(s for s in GRAPH if s.name == 'controller')
    with pytest.raises(ConfigError, match=r'controller\.bandwidth'):
        _build(spec, rclpy_context, [Parameter('controller.bandwidth', value=1e6)])
    with pytest.raises(ConfigError, match=r'controller\.bandwidth'):
        _build(spec, rclpy_context, [Parameter('controller.bandwidth', value=float('nan'))])


_B = load_preset('inria_left_hand').geometry.platform_points
RAISED = (_B + np.array([0.0, 0.0, 0.1])).ravel().tolist()
"""Platform joints 10 cm higher: every leg beyond its stroke at the home pose."""


@pytest.mark.parametrize(
    ('param', 'value', 'match'),
    [
        ('plant.true.base_points', [0.0] * 17, r'plant\.true\.base_points: needs 6 points'),
        ('plant.true.sensor_gains', [1.0, 1.0, -1.0, 1.0, 1.0, 1.0], r'plant\.true\.sensor_gains'),
        ('plant.true.platform_points', RAISED, r'plant\.true\.\*: the machine as built: .*leg 1'),
        ('plant.true.preset', 'no_such_robot', r'plant\.true\.preset: config file'),
        ('plant.tracker.rate', 300.0, r'plant\.tracker\.rate = 300 Hz must divide'),
        ('plant.tracker.noise_position', -1e-6, r'plant\.tracker\.noise_position'),
    ],
)
def test_the_machine_as_built_and_the_tracker_refuse_bad_values(
    rclpy_context, tmp_path, param, value, match
):
    spec = next(s for s in GRAPH if s.name == 'plant')
    with pytest.raises(ConfigError, match=match):
        _build(spec, rclpy_context, [Parameter(param, value=value)], tmp_path / 'x.mcap')
