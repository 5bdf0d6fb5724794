"""The floor of a lockstep loop through rclpy on this machine: a bare relay chain.

A plant node and ``--relays`` relay nodes (default 9, so 10 messages a tick, as many as the
hexapod graph sends) in one process on one EventsExecutor: the plant publishes tick k's
JointState bytes, each relay republishes what it receives on the next topic (raw CDR, no
decoding), and the plant publishes tick k+1 as soon as the last relay's message for tick k is in.
Nothing is computed: what a tick costs here is rclpy and Fast DDS alone, with the graph's QoS.

    .venv/bin/python bench/relay_chain.py [--ticks 5000] [--relays 9] [--json]

Prints ticks per second and µs per tick (the graph's lockstep row is compared with it).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def run(ticks: int = 5000, relays: int = 9, warmup: int = 500) -> dict:
    """One chain run in this process (call it in a fresh process: it owns rclpy's context)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from hexapod_kinematics.geometry import LEG_NAMES
    from hexapod_kinematics.ros import cdr
    from hexapod_kinematics.ros.executor import make_executor, tune_garbage_collector
    from hexapod_kinematics.ros.qos import LOOP_PUB_QOS, LOOP_SUB_QOS

    rclpy.init(args=['relay_chain'])
    encoder = cdr.JointStateEncoder(LEG_NAMES)
    zeros = [0.0] * 6
    executor = make_executor('events')
    nodes = []
    topics = [f'chain/m{i}' for i in range(relays + 1)]
    for i in range(relays):
        node = rclpy.create_node(f'relay_{i}', namespace='bench')
        pub = node.create_publisher(JointState, topics[i + 1], LOOP_PUB_QOS)
        node.create_subscription(JointState, topics[i], pub.publish, LOOP_SUB_QOS, raw=True)
        nodes.append(node)
    plant = rclpy.create_node('plant', namespace='bench')
    out = plant.create_publisher(JointState, topics[0], LOOP_PUB_QOS)
    state = {'k': 0, 'done': 0}

    def closed(data: bytes) -> None:
        state['done'] = cdr.read_joint_state(data)[0] + 1

    plant.create_subscription(JointState, topics[-1], closed, LOOP_SUB_QOS, raw=True)
    nodes.append(plant)
    for node in nodes:
        executor.add_node(node)
    deadline = time.monotonic() + 20.0  # discovery: tick 0 until the chain answers
    while state['done'] == 0 and time.monotonic() < deadline:
        out.publish(encoder.encode(0, zeros, zeros, zeros))
        for _ in range(20):
            executor.spin_once(timeout_sec=0.005)
    if state['done'] == 0:
        raise RuntimeError('the relay chain never closed')
    tune_garbage_collector()
    t0 = 0
    k = 1
    while k < ticks + warmup:
        if k == warmup:
            t0 = time.perf_counter_ns()
        out.publish(encoder.encode(k, zeros, zeros, zeros))
        while state['done'] <= k:
            executor.spin_once(timeout_sec=0.5)
        k += 1
    wall = (time.perf_counter_ns() - t0) * 1e-9
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    return {
        'relays': relays,
        'messages_per_tick': relays + 1,
        'ticks': ticks,
        'ticks_per_s': ticks / wall,
        'us_per_tick': wall / ticks * 1e6,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--ticks', type=int, default=5000)
    p.add_argument('--relays', type=int, default=9)
    p.add_argument('--json', action='store_true', help='print the result as one JSON line')
    opts = p.parse_args(argv)
    if 'ROS_DOMAIN_ID' not in os.environ:
        from hexapod_kinematics.ros.domain import domain_env, private_domain

        with private_domain() as domain:
            os.environ.update(domain_env(domain))
            result = run(opts.ticks, opts.relays)
    else:
        result = run(opts.ticks, opts.relays)
    if opts.json:
        print(json.dumps(result))
    else:
        print(
            f'relay chain ({result["messages_per_tick"]} messages a tick, one process): '
            f'{result["ticks_per_s"]:.0f} ticks/s, {result["us_per_tick"]:.1f} µs a tick'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
