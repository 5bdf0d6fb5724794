"""ros2 launch hexapod_control hexapod.launch.py [params_file:=...] [namespace:=hexapod]
[layout:=processes|composed|split] [executor:=events|single] [use_guard:=true] [with:=foxglove]

The ROS-install twin of the venv ``bringup``: the same node list (``hexapod_control.graph``), one
params file for every node. ``layout:=composed`` runs ``bringup --layout composed`` (the same node
classes in one process on one executor), ``layout:=split`` runs ``bringup --layout split`` (the
plant and the controller stack in two processes, a core each); ``processes`` gives one
launch_ros Node per entry. ``with:=foxglove`` (a comma list of the graph's extras) adds the live
view, a process of its own in every layout (``foxglove.address``/``foxglove.port`` from the
params file).
The ``launch`` packages are not installable on the development machine (no ros2 CLI on PyPI), so
this file is exercised under a real ROS 2 Jazzy install or the docker image only.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hexapod_control.bringup import WITHOUT_GUARD_REMAP
from hexapod_control.graph import DEFAULT_NAMESPACE, EXTRAS, GRAPH


def _default_params() -> str:
    return os.path.join(
        get_package_share_directory('hexapod_kinematics'), 'config', 'hexapod.yaml'
    )


def _nodes(context):
    params = LaunchConfiguration('params_file').perform(context)
    namespace = LaunchConfiguration('namespace').perform(context)
    layout = LaunchConfiguration('layout').perform(context)
    executor = LaunchConfiguration('executor').perform(context)
    use_guard = LaunchConfiguration('use_guard').perform(context).lower() in ('1', 'true', 'yes')
    extras = [e.strip() for e in LaunchConfiguration('with').perform(context).split(',')]
    extras = [e for e in extras if e]
    unknown = set(extras) - set(EXTRAS)
    if unknown:
        raise RuntimeError(f'with:={",".join(extras)}: unknown extras {sorted(unknown)}')
    if layout in ('composed', 'split'):
        args = [
            '--layout',
            layout,
            '--executor',
            executor,
            '--params-file',
            params,
            '--namespace',
            namespace,
        ]
        if not use_guard:
            args += ['--without', 'guard']
        if extras:  # bringup starts each extra as a process of its own
            args += ['--with', ','.join(extras)]
        return [
            Node(
                package='hexapod_control',
                executable='bringup',
                name='hexapod_container',
                arguments=args,
                output='screen',
                on_exit=Shutdown(),
            )
        ]
    actions = []
    for spec in GRAPH:
        if spec.name == 'guard' and not use_guard:
            continue
        if spec.extra and spec.name not in extras:
            continue
        remaps = []
        if not use_guard and spec.name in ('ik', 'controller'):
            src, dst = WITHOUT_GUARD_REMAP.split(':=')
            remaps.append((src, dst))
        actions.append(
            Node(
                package=spec.package,
                executable=spec.executable,
                name=spec.name,
                namespace=namespace,
                parameters=[params],
                remappings=remaps,
                arguments=['--executor', executor],
                output='screen',
                # The plant ends the run (timing.duration); a node that dies stops the graph
                # (an extra's end does not: the live view is not part of the loop).
                on_exit=None if spec.extra else Shutdown(),
            )
        )
    return actions


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument('params_file', default_value=_default_params()),
            DeclareLaunchArgument('namespace', default_value=DEFAULT_NAMESPACE),
            DeclareLaunchArgument('layout', default_value='processes'),
            DeclareLaunchArgument('executor', default_value='events'),
            DeclareLaunchArgument('use_guard', default_value='true'),
            DeclareLaunchArgument('with', default_value=''),
            OpaqueFunction(function=_nodes),
        ]
    )
