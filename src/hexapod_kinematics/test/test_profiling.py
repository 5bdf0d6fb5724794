"""The in-graph profiler: every callback of a real rclpy node counted, slow calls kept with the
sim time they ran at, methods named by ``PROFILED_METHODS`` included."""

import json
import os
import time

import rclpy
from rclpy.node import Node
from std_msgs.msg import String

from hexapod_kinematics.ros.profiling import CallbackProfile


class _Driver(Node):
    PROFILED_METHODS = ('step',)

    def __init__(self, context):
        super().__init__('driver', context=context)
        self.sim_time_ns = 0
        self.sub = self.create_subscription(String, 'text', self.on_text, 10)
        self.create_timer(10.0, self.on_timer)

    def on_text(self, msg):
        if msg.data == 'slow':
            end = time.perf_counter() + 0.004
            while time.perf_counter() < end:  # busy: wall and CPU alike
                pass

    def on_timer(self):
        pass

    def step(self, k):
        return k + 1


def test_callbacks_and_methods_are_counted_and_slow_calls_kept(tmp_path):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = _Driver(context)
        profile = CallbackProfile(slow_ns=2_000_000)
        profile.attach(node)
        for i in range(5):
            node.sim_time_ns = i * 1_000_000
            node.sub.callback(String(data='slow' if i == 3 else 'fast'))
        assert node.step(1) == 2  # the wrapped method still returns its result
        path = profile.write(tmp_path / 'p.json', ticks=5)
        data = json.loads(path.read_text())
        cbs = data['callbacks']
        assert cbs['driver /text']['count'] == 5
        assert cbs['driver step()']['count'] == 1
        assert cbs['driver timer']['count'] == 0
        assert cbs['driver /text']['max_cpu_ns'] >= 3_000_000
        (slow,) = data['slow_calls']
        assert slow['callback'] == 'driver /text' and slow['sim_ns'] == 3_000_000
        assert slow['wall_ns'] >= 4_000_000 and slow['cpu_ns'] >= 3_000_000
        assert data['ticks'] == 5 and data['loop_thread_cpu_ns'] > 0
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
