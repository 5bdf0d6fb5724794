"""A second graph on the same domain and namespace, refused at start.

Two graphs in one namespace cross every wire: the plant answers two controllers, the observers
read two plants, the guard sees two reference streams and latches on time running backwards.
Each process of the graph therefore looks, before its nodes start working, for a *live* node of
its own name: a sample, within ``window_s`` of start, on that node's loop output (the plant's
``/clock``, the controller's ``legs/effort_command``, ...), published by a node of the same fully
qualified name. A graph that runs publishes them continuously (in lockstep as fast as it goes,
during its start handshake every 0.1 s), so it is seen; a node that died (a stale entry in the
graph cache until its DDS lease expires) publishes nothing, so a node restarted into its own
graph is not refused.

The look happens while the process builds its nodes (``start`` before, ``finish`` after; nothing
is published before ``finish``), so it costs no start-up time when building takes longer than
the window. ``HEXAPOD_GRAPH_CHECK`` sets the window in seconds (0 turns the check off).
"""

from __future__ import annotations

import contextlib
import os
import time

import rclpy
from rclpy.node import Node

from hexapod_kinematics.ros.params import ConfigError
from hexapod_kinematics.ros.qos import LOOP_SUB_QOS
from hexapod_kinematics.ros.sources import (
    IdentityUnavailableError,
    RclTaker,
    fqn,
    publishers_by_gid,
)

LIVE_OUTPUTS = {
    'plant': ('/clock', 'rosgraph_msgs.msg', 'Clock'),
    'controller': ('legs/effort_command', 'sensor_msgs.msg', 'JointState'),
    'dk_observer': ('platform/pose_estimate', 'geometry_msgs.msg', 'PoseStamped'),
    'ik': ('legs/reference', 'trajectory_msgs.msg', 'JointTrajectory'),
    'guard': ('platform/reference_safe', 'trajectory_msgs.msg', 'MultiDOFJointTrajectory'),
    'trajectory': ('platform/reference', 'trajectory_msgs.msg', 'MultiDOFJointTrajectory'),
}
"""Node name -> the loop output a live node of that name publishes (topic, module, type)."""
DEFAULT_WINDOW_S = 2.0


class GraphConflictError(ConfigError):
    """Another graph runs in this namespace on this domain."""


class SecondGraphCheck:
    """``start()`` before building the nodes of a process, ``finish(nodes)`` after."""

    def __init__(self, context=None, window_s: float | None = None):
        if window_s is None:
            window_s = float(os.environ.get('HEXAPOD_GRAPH_CHECK', DEFAULT_WINDOW_S))
        self.window_s = window_s
        self.node: Node | None = None
        self.readers: dict[str, tuple[str, RclTaker]] = {}  # topic -> (node name, taker)
        self.t0 = time.monotonic()
        if window_s <= 0:
            return
        import importlib

        self.node = rclpy.create_node(
            f'graph_check_{os.getpid()}', context=context, start_parameter_services=False
        )
        try:
            for name, (topic, module, cls) in LIVE_OUTPUTS.items():
                msg_type = getattr(importlib.import_module(module), cls)
                sub = self.node.create_subscription(
                    msg_type, topic, _never_called, LOOP_SUB_QOS, raw=True
                )
                self.readers[sub.topic_name] = (name, RclTaker(sub))
        except (OSError, AttributeError, IdentityUnavailableError) as exc:  # cannot look
            self.node.get_logger().warning(f'second-graph check off: {exc}')
            self.close()

    def finish(self, nodes) -> None:
        """Raise ``GraphConflictError`` if a live node of one of ``nodes``' names is seen."""
        if self.node is None:
            return
        try:
            ours = {fqn(n.get_namespace(), n.get_name()): n.get_name() for n in nodes}
            remaining = self.window_s - (time.monotonic() - self.t0)
            if remaining > 0:
                time.sleep(remaining)
            live: dict[str, str] = {}  # our node FQN -> the topic it is live on
            for topic, (kind, taker) in self.readers.items():
                gids = set()
                try:
                    while (got := taker.take()) is not None:
                        gids.add(got[1])
                except IdentityUnavailableError:
                    return
                if not gids:
                    continue
                names = publishers_by_gid(self.node, topic)
                for gid in gids:
                    name = names.get(gid)
                    if name is not None and ours.get(name) == kind:  # a live twin of one of ours
                        live[name] = topic
            if live:
                raise GraphConflictError(self._message(live))
        finally:
            self.close()

    def _message(self, live: dict[str, str]) -> str:
        ns = self.node.get_namespace()
        domain = os.environ.get('ROS_DOMAIN_ID', '0')
        seen = ', '.join(f'{name} (publishing {topic})' for name, topic in sorted(live.items()))
        return (
            f'another hexapod graph is running in namespace {ns} on ROS_DOMAIN_ID {domain}: '
            f'{seen}. This process would duplicate them and cross the two graphs; it stops '
            'here and the running graph is left alone. Start this graph in another namespace '
            '(bringup --namespace NAME, or --ros-args -r __ns:=/NAME) or, better, with another '
            'ROS_DOMAIN_ID (each graph publishes /clock, which every namespace of a domain shares)'
        )

    def close(self) -> None:
        for _, taker in self.readers.values():
            taker.close()
        self.readers.clear()
        if self.node is not None:
            with contextlib.suppress(Exception):  # the context may be gone (shutdown)
                self.node.destroy_node()
            self.node = None


def _never_called(_data) -> None:  # pragma: no cover - the check's node is never spun
    pass
