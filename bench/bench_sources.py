"""What the fault handling of issue 11 (rows 1-7) costs a loop message, against the same loop
without it, in this process (EventsExecutor, Fast DDS intra-process delivery):

- a loop subscription's message, published and dispatched to a callback that reads its stamp
  (the baseline), then with the source gate's shadow subscription present (one more DDS delivery
  per sample), with the gate's fast path in the callback (one MATCHED-status take), and with a
  second publisher matched (every sample attributed: a take of the shadow with its GID);
- the stamp check of a measurement stream (``StampStream.advance``, the controller's per-tick
  call) against an empty method call.

    .venv/bin/python bench/bench_sources.py [--quick]

Rows are medians of interleaved repeats; read the ratios, not the microseconds (shared VM).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from hexapod_kinematics.geometry import LEG_NAMES
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros.domain import private_domain
from hexapod_kinematics.ros.executor import make_executor
from hexapod_kinematics.ros.qos import LOOP_PUB_QOS, LOOP_SUB_QOS
from hexapod_kinematics.ros.sources import SourceGate
from hexapod_kinematics.stamps import StampStream

pc = time.perf_counter_ns


class Loop:
    """A publisher and a loop subscription on one executor; ``run(n)`` -> ns per message."""

    def __init__(self, context, variant: str, i: int):
        self.node = rclpy.create_node(f'plant_{i}', namespace='hexapod', context=context)
        self.pub_node = rclpy.create_node(f'controller_{i}', namespace='hexapod', context=context)
        self.pub = self.pub_node.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)
        self.gate = None
        self.count = 0
        sub = self.node.create_subscription(
            JointState, 'legs/effort_command', self._on, LOOP_SUB_QOS, raw=True
        )
        self.other = None
        if variant != 'baseline':
            self.gate = SourceGate(self.node, sub, JointState, expected=f'/hexapod/controller_{i}')
        self.use_gate = variant in ('gate', 'attributed')
        if variant == 'attributed':  # a second (idle) publisher: every sample is attributed
            self.other = rclpy.create_node(f'rogue_{i}', namespace='hexapod', context=context)
            self.other.create_publisher(JointState, 'legs/effort_command', LOOP_PUB_QOS)
        self.ex = make_executor('events', context=context)
        self.ex.add_node(self.node)
        self.enc = cdr.JointStateEncoder(LEG_NAMES, position=False, velocity=False)
        self.zero = np.zeros(6)
        self.admitted = 0

    def _on(self, data: bytes) -> None:
        if self.use_gate and self.gate.admit(data):
            self.admitted += 1
        cdr.read_stamp(data)
        self.count += 1

    def run(self, n: int) -> float:
        for k in range(20):  # warm (and let the gate verify its publisher)
            self.pub.publish(self.enc.encode(k, effort=self.zero))
            self.ex.spin_once(timeout_sec=0.01)
        t0 = pc()
        for k in range(n):
            self.pub.publish(self.enc.encode(1000 + k, effort=self.zero))
            self.ex.spin_once(timeout_sec=0.01)
        return (pc() - t0) / n

    def close(self):
        if self.gate is not None:
            self.gate.close()
        self.ex.shutdown()
        for n in (self.node, self.pub_node, self.other):
            if n is not None:
                n.destroy_node()


def _stamp_check(n: int) -> tuple[float, float]:
    s = StampStream(10_000_000_000)

    class Empty:
        def commit(self, stamp):
            pass

    e = Empty()
    t0 = pc()
    for k in range(n):
        e.commit(k)
    base = (pc() - t0) / n
    t0 = pc()
    for k in range(n):
        s.advance(k * 1_000_000)
    return base, (pc() - t0) / n


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true')
    opts = p.parse_args(argv)
    n, repeats = (500, 3) if opts.quick else (2000, 7)
    variants = ('baseline', 'shadow', 'gate', 'attributed')
    with private_domain() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            samples = {v: [] for v in variants}
            i = 0
            for _ in range(repeats):
                for v in variants:  # interleaved: the VM's drift hits every variant alike
                    i += 1
                    loop = Loop(context, v, i)
                    try:
                        time.sleep(0.1)
                        samples[v].append(loop.run(n))
                        if v in ('gate', 'attributed'):  # the controller's, all of them
                            assert loop.admitted >= n, (v, loop.admitted)
                    finally:
                        loop.close()
        finally:
            context.try_shutdown()
    base = statistics.median(samples['baseline'])
    print(f'\nper loop message, {n} messages x {repeats} repeats (medians), this process:')
    print('| variant | µs / message | ratio | what it adds |')
    print('|---|---|---|---|')
    what = {
        'baseline': 'publish + dispatch + read the stamp',
        'shadow': "the gate's shadow subscription (one more delivery)",
        'gate': "+ the gate's fast path (MATCHED-status take) in the callback",
        'attributed': '+ a second publisher matched: every sample taken with its GID',
    }
    for v in variants:
        m = statistics.median(samples[v])
        print(f'| {v} | {m / 1e3:.2f} | {m / base:.2f} | {what[v]} |')
    b, s = _stamp_check(200_000)
    print('\nmeasurement stamp check (StampStream.advance), per message:')
    print(f'| empty call | {b:.0f} ns | 1.00 |\n| stamp check | {s:.0f} ns | {s / b:.2f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
