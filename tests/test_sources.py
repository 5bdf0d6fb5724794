"""Who sent a loop message (issue 11, who may command the plant): the rcl binding's publisher GID
is the graph's, and a SourceGate admits one publisher of a topic, names the others, lets a
restarted node take its own place and nothing else take it. Over real DDS, in this process."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hexapod_kinematics.ros import cdr, sources
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import LOOP_PUB_QOS, LOOP_SUB_QOS
from hexapod_kinematics.ros.sources import RclTaker, SourceGate, publishers_by_gid

pytestmark = pytest.mark.system


class Receiver:
    """A node with a loop subscription and its gate; ``got`` lists (stamp, admitted)."""

    def __init__(
        self, context, msg_type=JointState, topic='legs/effort_command', name='plant', **gate_kw
    ):
        self.node = rclpy.create_node(name, namespace='hexapod', context=context)
        self.got: list[tuple[int, bool]] = []
        self.msg_type = msg_type
        sub = self.node.create_subscription(msg_type, topic, self._on, LOOP_SUB_QOS, raw=True)
        self.gate = SourceGate(self.node, sub, msg_type, **gate_kw)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)

    def _on(self, data: bytes) -> None:
        self.got.append((cdr.read_stamp(data), self.gate.admit(data)))

    def spin(self, seconds=0.1, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.005)

    def close(self):
        self.gate.close()
        self.ex.shutdown()
        self.node.destroy_node()


def _publisher(context, name, topic='legs/effort_command', msg_type=JointState, ns='hexapod'):
    node = rclpy.create_node(name, namespace=ns, context=context)
    return node, node.create_publisher(msg_type, topic, LOOP_PUB_QOS)


def _command(stamp):
    return cv.joint_state(stamp, effort=np.ones(6))


def _send(rx, pub, stamps):
    n = len(rx.got)
    for s in stamps:
        pub.publish(_command(s))
    rx.spin(5.0, until=lambda: len(rx.got) >= n + len(stamps))
    return dict(rx.got[n:])


def test_the_rcl_binding_gives_the_publisher_gid_the_graph_lists(rclpy_context):
    node = rclpy.create_node('probe', namespace='hexapod', context=rclpy_context)
    sub = node.create_subscription(JointState, 'x', lambda _m: None, LOOP_SUB_QOS, raw=True)
    taker = RclTaker(sub)
    a, pa = _publisher(rclpy_context, 'a', 'x')
    b, pb = _publisher(rclpy_context, 'b', 'x')
    try:
        time.sleep(0.2)
        pa.publish(_command(1))
        pb.publish(_command(2))
        time.sleep(0.2)
        got = [taker.take(), taker.take()]
        assert taker.take() is None
        names = publishers_by_gid(node, sub.topic_name)
        assert {names[gid] for _, gid in got} == {'/hexapod/a', '/hexapod/b'}
        assert [cv.legs_from_joint_state_cdr(d, False, True, False)[0] for d, _ in got] == [1, 2]
    finally:
        taker.close()
        for n in (node, a, b):
            n.destroy_node()


def test_a_gate_admits_its_publisher_refuses_and_names_another_and_returns_to_its_fast_path(
    rclpy_context,
):
    rx = Receiver(rclpy_context, expected='/hexapod/controller')
    ctl, pc = _publisher(rclpy_context, 'controller')
    try:
        rx.spin(0.2)
        assert all(_send(rx, pc, [1, 2, 3]).values())
        assert rx.gate._fast and rx.gate.adopted_name == '/hexapod/controller'
        rogue, pr = _publisher(rclpy_context, 'rogue')
        rx.spin(0.2)
        n = len(rx.got)
        for s in (10, 11, 12):
            pc.publish(_command(s))
            pr.publish(_command(s + 100))
        rx.spin(5.0, until=lambda: len(rx.got) >= n + 6)
        got = dict(rx.got[n:])
        assert [got[s] for s in (10, 11, 12)] == [True] * 3
        assert [got[s] for s in (110, 111, 112)] == [False] * 3
        assert rx.gate.foreign_summary() == '/hexapod/rogue (3)'
        assert 'from /hexapod/rogue' in rx.gate.reason
        rogue.destroy_node()
        rx.spin(0.3)
        assert all(_send(rx, pc, [20, 21]).values()) and rx.gate._fast  # alone again: fast
    finally:
        rx.close()
        ctl.destroy_node()


def test_a_restarted_node_takes_its_own_place_a_live_one_keeps_it(rclpy_context, monkeypatch):
    monkeypatch.setattr(sources, 'RESTART_SILENCE_NS', 300_000_000)
    rx = Receiver(rclpy_context)
    ctl, pc = _publisher(rclpy_context, 'controller')
    try:
        rx.spin(0.2)
        assert all(_send(rx, pc, [1, 2]).values())
        twin, pt = _publisher(rclpy_context, 'controller')  # same name, the first still alive
        rx.spin(0.2)
        got = _send(rx, pt, [3])
        assert got == {3: False}, 'a second node of the same name took over a live one'
        ctl.destroy_node()  # the first dies; the twin is its restart once it has been silent
        rx.spin(0.4)
        assert _send(rx, pt, [4]) == {4: True}
        assert any('restarted' in e for e in rx.gate.pop_events())
        other, po = _publisher(rclpy_context, 'impostor')
        rx.spin(0.2)
        twin.destroy_node()
        rx.spin(0.4)
        assert _send(rx, po, [5]) == {5: False}, 'another node took the place of a dead one'
        other.destroy_node()
    finally:
        rx.close()


def test_the_clock_is_taken_only_from_this_namespace(rclpy_context):
    """/clock is global: the plant of another graph on the domain publishes it too."""
    rx = Receiver(
        rclpy_context, Clock, '/clock', 'trajectory', expected='/hexapod/plant',
        namespace='/hexapod',
    )  # fmt: skip
    other, po = _publisher(rclpy_context, 'plant', '/clock', Clock, ns='other')
    ours, pc = _publisher(rclpy_context, 'plant', '/clock', Clock)
    try:
        rx.spin(0.3)
        n = len(rx.got)
        po.publish(Clock(clock=cv.ns_to_stamp(7)))
        rx.spin(5.0, until=lambda: len(rx.got) > n)
        assert rx.got[-1] == (7, False), 'the other namespace was taken'
        for _ in range(20):  # ours (the graph lists it within a lookup period)
            pc.publish(Clock(clock=cv.ns_to_stamp(9)))
            rx.spin(0.15, until=lambda: rx.got[-1] == (9, True))
            if rx.got[-1] == (9, True):
                break
        assert rx.got[-1] == (9, True)
        assert rx.gate.adopted_name == '/hexapod/plant'
    finally:
        rx.close()
        other.destroy_node()
        ours.destroy_node()


def test_an_unattributed_sample_is_the_live_ones_while_the_others_are_silent(rclpy_context):
    """A second publisher matched but silent (as a SIGKILLed node's, matched until its lease
    ends): a sample whose shadow twin never comes (here bytes no publisher sent, as when the
    twin is late on a loaded host) is admitted as the live admitted publisher's; once the other
    one sends (refused, named), an unattributed sample is refused, for good."""
    rx = Receiver(rclpy_context, expected='/hexapod/controller')
    ctl, pc = _publisher(rclpy_context, 'controller')
    silent, ps = _publisher(rclpy_context, 'rogue')
    try:
        rx.spin(0.3)
        assert all(_send(rx, pc, [1, 2]).values())
        assert not rx.gate._fast  # two matched: every sample is attributed
        assert rx.gate.admit(serialize_message(_command(3))), rx.gate.reason
        assert rx.gate.unattributed == 1
        assert _send(rx, ps, [100]) == {100: False}
        assert all(_send(rx, pc, [4]).values())  # the admitted one is alive
        assert not rx.gate.admit(serialize_message(_command(5)))
        assert rx.gate.reason == 'sample not attributable to a publisher'
        rx.spin(0.3)  # the other one silent again
        assert all(_send(rx, pc, [6]).values())
        assert not rx.gate.admit(serialize_message(_command(7)))
    finally:
        rx.close()
        ctl.destroy_node()
        silent.destroy_node()
