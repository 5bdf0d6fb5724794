"""A user of a running graph in the system tests: a node of its own on an events executor,
spun until what it waits for holds; the graph's clock, the true pose and the controller's
statuses as they arrive; the resets as ``hexapod reset`` does them."""

from __future__ import annotations

import time

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from hexapod_control.recovery import recover
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor, spin_until
from hexapod_kinematics.ros.qos import COMMAND_QOS


class GraphUser:
    """``sim``: the newest /clock (ns; ``sim_start`` before the first); ``truth``: the newest
    true position (``platform/pose_truth``) once ``watch_truth`` was called, else None;
    ``controller``: every ``controller/status``; ``answers``: every reset's answer."""

    def __init__(self, context, name: str, namespace: str = 'hexapod', sim_start: int = 0):
        self.node = rclpy.create_node(name, namespace=namespace, context=context)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.sim = sim_start
        self.truth = None
        self.node.create_subscription(Clock, '/clock', self._clock, 10)
        self.controller: list[DiagnosticStatus] = []
        self.node.create_subscription(
            DiagnosticStatus, 'controller/status', self.controller.append, COMMAND_QOS
        )
        self.answers: list[tuple[str, tuple[bool, str] | None]] = []
        self._resets: dict[str, object] = {}

    def watch_truth(self) -> None:
        self.node.create_subscription(PoseStamped, 'platform/pose_truth', self._truth, 10)

    def _clock(self, msg) -> None:
        self.sim = cv.stamp_to_ns(msg.clock)

    def _truth(self, msg) -> None:
        self.truth = cv.pose_from_msg(msg.pose)[0]

    def spin(self, predicate, timeout: float) -> bool:
        """Spin until ``predicate()`` holds or ``timeout`` s pass; its last value."""
        return spin_until(self.ex, predicate, timeout)

    def mode(self) -> str | None:
        """The controller's mode in its newest status (None before the first)."""
        return cv.status_values(self.controller[-1]).get('mode') if self.controller else None

    def call(self, service: str) -> tuple[bool, str] | None:
        """One call of the ``Trigger`` service ``service``; its answer (None: none in 5 s)."""
        client = self._resets.get(service)
        if client is None:
            client = self._resets[service] = self.node.create_client(Trigger, service)
        answer = None
        if client.wait_for_service(timeout_sec=5.0):
            future = client.call_async(Trigger.Request())
            if self.spin(future.done, 5.0) and future.result() is not None:
                answer = (future.result().success, future.result().message)
        self.answers.append((service, answer))
        return answer

    def reset(self, name: str, timeout: float = 10.0) -> str | None:
        """``name/reset`` until it answers success; its message (None: never)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            answer = self.call(f'{name}/reset')
            if answer is not None and answer[0]:
                return answer[1]
            self.spin(lambda: False, 0.2)
        return None

    def tracking(self, timeout: float = 60.0) -> bool:
        """Recover as a user does while the controller holds (``hexapod reset``:
        ``hexapod_control.recovery``); True once it tracks (computed torque)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.spin(lambda: bool(self.controller), 5.0):
                if self.mode() == 'computed_torque':
                    return True
                recover(self.call, lambda seconds: self.spin(lambda: False, seconds))
            self.spin(lambda: False, 0.5)
        return False

    def recovery_story(self) -> str:
        """The controller's last statuses and the resets' last answers, for a failure."""
        return (
            'controller: '
            + ' | '.join(s.message for s in self.controller[-4:])
            + '\nresets: '
            + ' | '.join(map(repr, self.answers[-10:]))
        )

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
