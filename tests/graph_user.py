"""A user of a running graph in the system tests: a node of its own on an events executor,
spun until what it waits for holds; the graph's clock and the true pose as they arrive."""

from __future__ import annotations

import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock

from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor


class GraphUser:
    """``sim``: the newest /clock (ns; ``sim_start`` before the first); ``truth``: the newest
    true position (``platform/pose_truth``) once ``watch_truth`` was called, else None."""

    def __init__(self, context, name: str, namespace: str = 'hexapod', sim_start: int = 0):
        self.node = rclpy.create_node(name, namespace=namespace, context=context)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.sim = sim_start
        self.truth = None
        self.node.create_subscription(Clock, '/clock', self._clock, 10)

    def watch_truth(self) -> None:
        self.node.create_subscription(PoseStamped, 'platform/pose_truth', self._truth, 10)

    def _clock(self, msg) -> None:
        self.sim = cv.stamp_to_ns(msg.clock)

    def _truth(self, msg) -> None:
        self.truth = cv.pose_from_msg(msg.pose)[0]

    def spin(self, predicate, timeout: float) -> bool:
        """Spin until ``predicate()`` holds or ``timeout`` s pass; its last value."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return bool(predicate())

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
