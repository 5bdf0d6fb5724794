"""Recorder cost per message: the MCAP log's raw write path (CDR bytes in, nothing decoded), per
message size class, side by side with ``rclpy.serialization.serialize_message`` of the same
message measured in the same run (the baseline: what a node pays anyway to publish it).

    .venv/bin/python bench/bench_recorder.py [--quick]

Columns (µs per message, medians over repeats; "x ser" = ratio to serialize_message):

- ``bg write``: what the caller pays in the default background mode (LogWriter.write queues;
  a writer thread builds records, closes and compresses chunks); ``bg max`` the worst single
  call seen.
- ``inline zstd/lz4/none``: LogWriter(background=False).write, record building and chunk
  compression on the caller (amortised); ``inline max`` (ms) the worst single call: the write
  that closes a 1 MiB zstd chunk and waits for its compression.
- ``mcap``: mcap's own Writer.add_message with zstd chunks (the library floor under both).
- ``callback``: TopicRecorder's subscription callback in background mode (clock read + header
  stamp from the CDR + write): what the executor runs per recorded message after the DDS take.
- ``B/msg``: file bytes per message (message contents vary, so compression is not flattered).

A second table (:func:`loop_rows`) runs a 1 kHz loop that records a plant-like tick and reports
how late the ticks start: no recording, inline writer, background writer, and the deferred
writer the plant uses (queued, written in the loop's slack, 64 KiB chunks). A third
(:func:`receive_rows`) measures receiving a recorded message over DDS: executor callback against
the polled recorder's direct take.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 5
VARIANTS = 64  # distinct payloads per class, cycled


def _messages():
    """(type name, list of VARIANTS messages) per size class."""
    import numpy as np
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState
    from visualization_msgs.msg import Marker, MarkerArray

    rng = np.random.default_rng(0)
    out = {k: [] for k in ('clock', 'pose', 'js', 'markers', 'image')}
    for k in range(VARIANTS):
        c = Clock()
        c.clock.sec, c.clock.nanosec = 100, k * 1_000_000
        out['clock'].append(c)
        p = PoseStamped()
        p.header.frame_id = 'hexapod_base'
        p.header.stamp = c.clock
        p.pose.position.x, p.pose.position.y, p.pose.position.z = rng.standard_normal(3).tolist()
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        o = p.pose.orientation
        o.x, o.y, o.z, o.w = q.tolist()
        out['pose'].append(p)
        js = JointState(name=[f'leg_{i}' for i in range(1, 7)])
        js.header.stamp = c.clock
        js.position = (0.6 + 0.01 * rng.standard_normal(6)).tolist()
        js.velocity = rng.standard_normal(6).tolist()
        js.effort = (100 * rng.standard_normal(6)).tolist()
        out['js'].append(js)
        ma = MarkerArray()
        for i in range(7):
            m = Marker(ns='legs', id=i, type=Marker.CYLINDER, action=Marker.ADD)
            m.header.frame_id = 'hexapod_base'
            m.header.stamp = c.clock
            m.pose.position.x, m.pose.position.y, m.pose.position.z = rng.standard_normal(
                3
            ).tolist()
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = 0.02
            m.scale.z = float(rng.uniform(0.5, 0.7))
            m.color.r, m.color.a = 0.8, 1.0
            ma.markers.append(m)
        out['markers'].append(ma)
        im = Image(height=64, width=64, encoding='rgb8', step=192)
        im.header.stamp = c.clock
        im.data = rng.integers(0, 256, 64 * 64 * 3, dtype=np.uint8).tobytes()
        out['image'].append(im)
    names = {
        'clock': 'rosgraph_msgs/msg/Clock',
        'pose': 'geometry_msgs/msg/PoseStamped',
        'js': 'sensor_msgs/msg/JointState',
        'markers': 'visualization_msgs/msg/MarkerArray',
        'image': 'sensor_msgs/msg/Image',
    }
    return [(names[k], v) for k, v in out.items()]


def _median_us(fn, n: int) -> float:
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        fn(n)
        times.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(times)


def rows(quick: bool = False) -> list[dict]:
    """One dict per message type: payload size and µs per message of each path (medians)."""
    import rclpy
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter
    from rclpy.serialization import serialize_message

    from hexapod_sim.mcap_log import LogWriter
    from hexapod_sim.ros.recorder import TopicRecorder

    out = []
    rclpy.init()
    node = rclpy.create_node('bench_recorder')
    files = iter(range(10**9))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)

            def new_path() -> Path:
                return tmp / f'{next(files)}.mcap'

            for type_name, msgs in _messages():
                datas = [serialize_message(m) for m in msgs]
                size = statistics.median(len(d) for d in datas)
                n = 4000 if quick else 20000
                if size > 4000:
                    n //= 8
                payloads = [datas[i % VARIANTS] for i in range(n)]
                row = {'message': type_name.split('/')[-1], 'bytes': int(size), 'n': n}
                row['serialize_us'] = _median_us(
                    lambda k, msgs=msgs: [serialize_message(msgs[i % VARIANTS]) for i in range(k)],
                    n,
                )

                def log_write(
                    k,
                    comp,
                    background,
                    sizes=None,
                    worst=None,
                    payloads=payloads,
                    type_name=type_name,
                ):
                    w = LogWriter(new_path(), compression=comp, background=background)
                    cid = w.add_channel('/bench', type_name)
                    write, clock, m = w.write, time.perf_counter, len(payloads)
                    # 1 µs apart in log time: chunks close by size (1 MiB), as in a busy log
                    if worst is None:
                        for i in range(k):
                            write(cid, i * 1000, payloads[i % m], i * 1000)
                    else:
                        top = 0.0
                        for i in range(k):
                            t = clock()
                            write(cid, i * 1000, payloads[i % m], i * 1000)
                            top = max(top, clock() - t)
                        worst.append(top)
                    path = w.finish()
                    if sizes is not None:
                        sizes.append(path.stat().st_size / k)
                    path.unlink()

                # background: time the caller's write loop alone (finish is outside the timing)
                caller = []
                for _ in range(REPEATS):
                    w = LogWriter(new_path())
                    cid = w.add_channel('/bench', type_name)
                    t = time.perf_counter()
                    for i in range(n):
                        w.write(cid, i * 1000, payloads[i], i * 1000)
                    caller.append((time.perf_counter() - t) / n * 1e6)
                    w.flush()
                    w.finish().unlink()
                row['bg_write_us'] = statistics.median(caller)
                n_big = int(2.2 * 2**20 / (size + 31))  # two 1 MiB chunks close in the loop
                worst: list[float] = []
                log_write(n_big, 'zstd', True, worst=worst)
                row['bg_max_us'] = max(worst) * 1e6
                for comp in ('zstd', 'lz4', 'none'):
                    sizes: list[float] = []
                    row[f'inline_{comp}_us'] = _median_us(
                        lambda k, comp=comp, sizes=sizes: log_write(k, comp, False, sizes), n
                    )
                    row[f'file_{comp}_bytes_per_msg'] = statistics.median(sizes)
                worst = []
                log_write(n_big, 'zstd', False, worst=worst)
                row['inline_max_ms'] = max(worst) * 1e3

                def floor(k, payloads=payloads):  # log times as in log_write
                    with open(new_path(), 'wb') as f:
                        w = McapWriter(f, compression=CompressionType.ZSTD)
                        w.start(profile='ros2')
                        sid = w.register_schema('x', 'ros2msg', b'')
                        cid = w.register_channel('/bench', 'cdr', sid)
                        for i in range(k):
                            w.add_message(cid, i * 1000, payloads[i], i * 1000, i)
                        w.finish()

                row['mcap_add_message_us'] = _median_us(floor, n)

                stamped = type_name != 'visualization_msgs/msg/MarkerArray'
                loop = []
                for _ in range(REPEATS):
                    w = LogWriter(new_path())
                    rec = TopicRecorder(
                        node, w, namespace=None, extra_topics=(), discovery_period=3600
                    )
                    cid = w.add_channel('/bench', type_name)
                    on, write = (rec._on_stamped if stamped else rec._on_message), w.write
                    t = time.perf_counter()
                    for i in range(n):
                        on(write, cid, payloads[i])
                    loop.append((time.perf_counter() - t) / n * 1e6)
                    rec.close()
                    w.path.unlink()
                row['callback_us'] = statistics.median(loop)
                out.append(row)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return out


def loop_rows(seconds: float = 3.0) -> list[dict]:
    """A 1 kHz loop (sleep to each deadline, ~200 µs of work, then record a plant-like tick:
    11 messages, ~1.6 kB) without recording, with the inline writer and with the background
    writer: how late each tick starts (µs) and how many ticks start > 0.5 ms late."""
    import numpy as np
    from rclpy.serialization import serialize_message

    from hexapod_sim.mcap_log import LogWriter

    msgs = dict(_messages())
    tick = [
        ('rosgraph_msgs/msg/Clock', 1),
        ('geometry_msgs/msg/PoseStamped', 4),
        ('sensor_msgs/msg/JointState', 6),
    ]
    payloads = {t: [serialize_message(m) for m in msgs[t]] for t, _ in tick}
    markers = [serialize_message(m) for m in msgs['visualization_msgs/msg/MarkerArray']]
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ('no recording', 'inline zstd', 'background zstd', 'deferred zstd'):
            w = None
            if mode.startswith('deferred'):  # the plant's: queued, written in the slack
                w = LogWriter(
                    Path(tmp) / f'{mode}.mcap',
                    background=False,
                    deferred=True,
                    chunk_size=64 * 1024,
                )
            elif mode != 'no recording':
                w = LogWriter(Path(tmp) / f'{mode}.mcap', background=mode.startswith('back'))
            if w is not None:
                ids = [
                    (w.add_channel(f'/hexapod/{t.split("/")[-1]}_{j}', t), t)
                    for t, n in tick
                    for j in range(n)
                ]
                mid = w.add_channel('/hexapod/markers', 'visualization_msgs/msg/MarkerArray')
            n = int(seconds * 1000)
            late = np.zeros(n)
            t0 = time.perf_counter()
            for k in range(n):
                due = t0 + (k + 1) * 1e-3
                rest = due - time.perf_counter()
                if rest > 0:
                    time.sleep(rest)
                late[k] = time.perf_counter() - due
                busy = time.perf_counter() + 2e-4
                while time.perf_counter() < busy:
                    pass
                if w is not None:
                    stamp = k * 1_000_000
                    for cid, t in ids:
                        w.write(cid, stamp, payloads[t][k % VARIANTS], stamp)
                    if k % 33 == 0:
                        w.write(mid, stamp, markers[k % VARIANTS], stamp)
                    if mode.startswith('deferred'):
                        w.flush_if_due()  # the slack after the tick's work
            if w is not None:
                w.finish()
            late *= 1e6
            out.append(
                {
                    'mode': mode,
                    'late_p50_us': float(np.median(late)),
                    'late_p99_us': float(np.percentile(late, 99)),
                    'late_max_us': float(late.max()),
                    'late_over_500us': int(np.count_nonzero(late > 500)),
                    'ticks': n,
                }
            )
    return out


def receive_rows(n: int = 3000) -> list[dict]:
    """What receiving one recorded message costs the recording thread over DDS (one process,
    EventsExecutor, JointState of ~300 B, bursts of 10 like one tick's messages): the executor
    dispatching TopicRecorder's callback, against the polled recorder's ``drain`` (a direct take
    from the subscription, no executor), with the publisher's ``publish`` as the baseline."""
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from hexapod_kinematics.ros.executor import make_executor
    from hexapod_sim.mcap_log import LogWriter
    from hexapod_sim.ros.recorder import TopicRecorder

    msg = JointState(name=[f'leg_{i}' for i in range(1, 7)])
    msg.position, msg.velocity, msg.effort = [0.5] * 6, [0.01] * 6, [20.0] * 6
    data = serialize_message(msg)
    out = []
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=_bench_domain())
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for polled in (False, True):
                pub_node = rclpy.create_node('pub', namespace='hexapod', context=context)
                rec_node = rclpy.create_node('rec', context=context)
                pub = pub_node.create_publisher(JointState, 'legs/joint_states', 1000)
                writer = LogWriter(Path(tmp) / f'{polled}.mcap', background=False, deferred=True)
                rec = TopicRecorder(
                    rec_node, writer, 'hexapod', discovery_period=0.05, polled=polled
                )
                ex = make_executor('events', context=context)
                ex.add_node(pub_node)
                if not polled:
                    ex.add_node(rec_node)
                deadline = time.monotonic() + 10
                while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.01)
                    if polled:
                        rec.maintain(time.monotonic_ns())
                publish_ns = receive_ns = 0
                for _ in range(n // 10):
                    t = time.perf_counter_ns()
                    for _ in range(10):
                        pub.publish(data)
                    publish_ns += time.perf_counter_ns() - t
                    time.sleep(0.0005)  # let DDS deliver, outside the timing

                    def received(w=writer):  # the callback mode's timer also writes the queue
                        return w.message_count + w.pending

                    target = received() + 10
                    t = time.perf_counter_ns()
                    while received() < target:
                        if polled:
                            rec.drain()
                        else:
                            ex.spin_once(timeout_sec=0.001)
                    receive_ns += time.perf_counter_ns() - t
                rec.close()
                ex.shutdown()
                pub_node.destroy_node()
                rec_node.destroy_node()
                out.append(
                    {
                        'mode': 'polled drain (the plant)' if polled else 'executor callback',
                        'receive_us': receive_ns / n / 1e3,
                        'publish_us': publish_ns / n / 1e3,
                        'n': n,
                    }
                )
    finally:
        context.try_shutdown()
    return out


def _bench_domain() -> int:
    import os

    return int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)


def format_receive_rows(table: list[dict]) -> str:
    lines = [
        'receiving a recorded message over DDS (JointState, bursts of 10), µs per message',
        f'{"mode":<26} {"receive":>8} {"publish (baseline)":>19} {"x pub":>6} {"n":>6}',
    ]
    for r in table:
        lines.append(
            f'{r["mode"]:<26} {r["receive_us"]:>8.2f} {r["publish_us"]:>19.2f} '
            f'{r["receive_us"] / r["publish_us"]:>6.2f} {r["n"]:>6d}'
        )
    return '\n'.join(lines)


def format_loop_rows(table: list[dict]) -> str:
    lines = [
        '1 kHz loop recording a plant-like tick (11 msgs, ~1.6 kB): tick start lateness, µs',
        f'{"mode":<16} {"p50":>6} {"p99":>7} {"max":>7} {"> 0.5 ms":>9} {"ticks":>6}',
    ]
    for r in table:
        lines.append(
            f'{r["mode"]:<16} {r["late_p50_us"]:>6.0f} {r["late_p99_us"]:>7.0f} '
            f'{r["late_max_us"]:>7.0f} {r["late_over_500us"]:>9d} {r["ticks"]:>6d}'
        )
    return '\n'.join(lines)


def format_rows(table: list[dict]) -> str:
    head = (
        f'{"message":<12} {"bytes":>6} {"serialize":>9} | {"bg write":>8} {"x ser":>5} '
        f'{"bg max":>7} | {"inline zstd":>11} {"lz4":>6} {"none":>6} {"x ser":>5} '
        f'{"inline max":>10} | {"mcap":>6} {"callback":>8} | {"B/msg zstd":>10} {"lz4":>7} '
        f'{"none":>7}'
    )
    lines = [
        'recorder cost per message, µs (medians); x ser = ratio to serialize_message; '
        'bg/inline max = worst single write() call (µs / ms)',
        head,
        '-' * len(head),
    ]
    for r in table:
        s = r['serialize_us']
        lines.append(
            f'{r["message"]:<12} {r["bytes"]:>6} {s:>9.2f} | {r["bg_write_us"]:>8.2f} '
            f'{r["bg_write_us"] / s:>5.2f} {r["bg_max_us"]:>6.0f}u | '
            f'{r["inline_zstd_us"]:>11.2f} {r["inline_lz4_us"]:>6.2f} {r["inline_none_us"]:>6.2f} '
            f'{r["inline_zstd_us"] / s:>5.2f} {r["inline_max_ms"]:>9.2f}m | '
            f'{r["mcap_add_message_us"]:>6.2f} {r["callback_us"]:>8.2f} | '
            f'{r["file_zstd_bytes_per_msg"]:>10.1f} {r["file_lz4_bytes_per_msg"]:>7.1f} '
            f'{r["file_none_bytes_per_msg"]:>7.1f}'
        )
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='fewer messages (noisier)')
    opts = p.parse_args(sys.argv[1:] if argv is None else argv)
    from hexapod_kinematics.progress import Progress
    from hexapod_kinematics.ros.domain import private_domain

    progress = Progress('bench_recorder', 3, 'tables', detail='cost per message')
    print(format_rows(rows(quick=opts.quick)))
    print()
    progress.advance(detail='a 1 kHz loop recording')
    print(format_loop_rows(loop_rows(1.5 if opts.quick else 4.0)))
    print()
    progress.advance(detail='receiving over DDS')
    with private_domain() as domain:
        import os

        os.environ['ROS_DOMAIN_ID'] = str(domain)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        table = receive_rows(1000 if opts.quick else 5000)
    progress.advance()
    progress.close()
    print(format_receive_rows(table))
    return 0


if __name__ == '__main__':
    sys.exit(main())
