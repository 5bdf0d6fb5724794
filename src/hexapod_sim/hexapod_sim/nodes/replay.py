"""``replay``: republish an MCAP log with its original timing.

    replay run.mcap [--rate R] [--topics T ...] [--exclude T ...] [--loop] [--start S] [--end E]
                    [--wait W] [--info] [--ros-args ...]

Each recorded topic gets a publisher of the type its schema names (imported with importlib) and
the QoS its original publishers offered (channel metadata ``offered_qos_profiles``, see
``recording.replay_qos``). Messages go out as the recorded CDR bytes
(``publisher.publish(bytes)``, nothing decoded), spaced by their log-time differences divided by
``--rate``. ``--start``/``--end`` are seconds from the first message of the log.

``/clock`` is a topic like any other: if the log recorded it, replay republishes it, so nodes
running with ``use_sim_time`` follow the log's time. ``--exclude /clock`` leaves it out (e.g. when
a live plant provides the clock). The start-up line says which it does.

Before the first message, replay waits up to ``--wait`` s for every publisher to be matched by a
subscriber (and lists the ones that were not). At the end it waits (bounded) for reliable
subscribers to acknowledge, then exits 0; with ``--loop`` it starts again until interrupted.
Progress goes to stderr (a bar on a terminal, a line every few seconds otherwise,
``hexapod_kinematics.progress``) when the replay takes more than 5 s of wall time
(``--progress auto``; ``on``, ``off``).

Exit codes: 0 done (or interrupted), 2 unusable log or arguments (the message names the file and
the problem), 3 the log was truncated (its writer was killed): everything readable was replayed.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from hexapod_kinematics import msgdefs
from hexapod_kinematics.progress import Progress
from hexapod_sim.mcap_log import LogError, LogReader, LogTruncatedWarning
from hexapod_sim.ros.recorder import message_class, replay_qos

EXIT_BAD_LOG = 2
EXIT_TRUNCATED = 3
PROGRESS_MIN_WALL_S = 5.0


def _topic(name: str) -> str:
    return name if name.startswith('/') else '/' + name


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Parse the non-ROS part of the command line (``argv`` without the program name)."""
    p = argparse.ArgumentParser(
        prog='replay', description='Republish an MCAP log with its original timing.'
    )
    p.add_argument('file', help='the .mcap log')
    p.add_argument('--rate', type=float, default=1.0, help='time factor (2 = twice as fast)')
    p.add_argument('--topics', nargs='+', default=None, help='only these topics')
    p.add_argument('--exclude', nargs='+', default=[], help='not these topics (e.g. /clock)')
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument('--start', type=float, default=None, help='s from the first message')
    p.add_argument('--end', type=float, default=None, help='s from the first message')
    p.add_argument('--wait', type=float, default=2.0, help='max s to wait for subscribers')
    p.add_argument('--info', action='store_true', help='print what the log holds and exit')
    p.add_argument('--progress', choices=('auto', 'on', 'off'), default='auto')
    opts = p.parse_args(list(argv))
    if not opts.rate > 0:
        p.error(f'--rate must be > 0, got {opts.rate}')
    if opts.wait < 0:
        p.error('--wait must be >= 0')
    if opts.start is not None and opts.end is not None and opts.end < opts.start:
        p.error(f'--end {opts.end} is before --start {opts.start}')
    return opts


def describe(reader: LogReader) -> str:
    """A ``ros2 bag info``-like summary of a log."""
    lines = [
        f'file:      {reader.path}',
        f'profile:   {reader.profile} ({reader.library})',
        f'messages:  {reader.message_count}',
        f'duration:  {reader.duration_ns / 1e9:.3f} s',
        f'truncated: {reader.truncated}',
        'topics:',
    ]
    for t in reader.topics.values():
        lines.append(f'  {t.topic}  {t.type_name}  {t.message_count}')
    return '\n'.join(lines)


class ReplayNode(Node):
    """Publishes the selected topics of an open log; ``run(executor)`` drives the replay."""

    def __init__(self, reader: LogReader, opts: argparse.Namespace):
        super().__init__('replay')
        self.reader = reader
        self.opts = opts
        wanted = [_topic(t) for t in opts.topics] if opts.topics else list(reader.topics)
        missing = [t for t in wanted if t not in reader.topics]
        if missing:
            raise LogError(f'{reader.path}: no topics {missing} in the log')
        exclude = {_topic(t) for t in opts.exclude}
        self.publishers_by_topic = {}
        for topic in wanted:
            info = reader.topics[topic]
            if topic in exclude or info.message_count == 0:
                continue
            try:
                cls = message_class(info.type_name)
            except msgdefs.MessageDefinitionError as exc:
                self.get_logger().warning(f'not replaying {topic}: {exc}')
                continue
            self.publishers_by_topic[topic] = self.create_publisher(
                cls, topic, replay_qos(info.offered_qos_profiles)
            )
        if not self.publishers_by_topic:
            raise LogError(f'{reader.path}: nothing to replay with the chosen topics')
        t0 = reader.start_time_ns
        self.start_ns = t0 + round(opts.start * 1e9) if opts.start is not None else None
        self.end_ns = t0 + round(opts.end * 1e9) if opts.end is not None else None
        clock = '/clock' in self.publishers_by_topic
        self.get_logger().info(
            f'replaying {len(self.publishers_by_topic)} topics of {reader.path} at rate '
            f'{opts.rate:g}; /clock '
            + (
                'republished from the log (--exclude /clock to leave it out)'
                if clock
                else 'not republished'
            )
        )
        self.published = 0

    def wait_for_subscribers(self, executor) -> list[str]:
        """Spin until every publisher has a subscriber or ``--wait`` s pass; return the topics
        still unmatched."""
        deadline = time.monotonic() + self.opts.wait
        while True:
            lonely = [
                t for t, p in self.publishers_by_topic.items() if p.get_subscription_count() == 0
            ]
            if not lonely or time.monotonic() >= deadline:
                return lonely
            executor.spin_once(timeout_sec=0.05)

    def play_once(self, executor) -> int:
        """Publish the selection once with the original timing; return the messages sent."""
        rate = self.opts.rate
        topics = list(self.publishers_by_topic)
        pubs = self.publishers_by_topic
        first_ns = self.start_ns if self.start_ns is not None else self.reader.start_time_ns
        last_ns = self.end_ns if self.end_ns is not None else self.reader.end_time_ns
        span_s = max(0.0, (last_ns - first_ns) / 1e9)
        progress = Progress(
            'replay',
            span_s,
            's of log',
            enabled=self.opts.progress == 'on'
            or (self.opts.progress == 'auto' and span_s / rate > PROGRESS_MIN_WALL_S),
        )
        wall0 = time.monotonic()
        next_spin = wall0 + 0.1
        sent = 0
        for m in self.reader.messages(topics, start_ns=self.start_ns, end_ns=self.end_ns):
            target = wall0 + (m.log_time_ns - first_ns) / 1e9 / rate
            now = time.monotonic()
            if target > now:
                time.sleep(target - now)
                now = target
            pubs[m.topic].publish(m.data)
            sent += 1
            if now >= next_spin:  # keep graph/parameter services alive on long logs
                executor.spin_once(timeout_sec=0.0)
                next_spin = now + 0.1
                if not rclpy.ok(context=self.context):
                    break
            progress.update(round((m.log_time_ns - first_ns) / 1e9, 2), f'{sent} messages')
        progress.close(f'{sent} messages')
        self.published += sent
        return sent

    def wait_acknowledged(self, timeout_s: float = 2.0) -> None:
        deadline = time.monotonic() + timeout_s
        for p in self.publishers_by_topic.values():
            left = max(0.0, deadline - time.monotonic())
            p.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def run(self, executor) -> None:
        lonely = self.wait_for_subscribers(executor)
        if lonely:
            self.get_logger().warning(f'no subscriber after {self.opts.wait:g} s on {lonely}')
        while rclpy.ok(context=self.context):
            sent = self.play_once(executor)
            self.wait_acknowledged()
            self.get_logger().info(f'replayed {sent} messages')
            if not self.opts.loop or sent == 0:
                break


def _open(path: str) -> LogReader:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', LogTruncatedWarning)
        warnings.simplefilter('always', UserWarning)
        reader = LogReader(path)
    for w in caught:
        print(f'replay: warning: {w.message}', file=sys.stderr, flush=True)
    return reader


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``replay``; returns the exit code (see the module docstring)."""
    argv = list(sys.argv if args is None else args)
    opts = parse_args(remove_ros_args(argv)[1:])
    try:
        reader = _open(opts.file)
    except LogError as exc:
        print(f'replay: error: {exc}', file=sys.stderr, flush=True)
        return EXIT_BAD_LOG
    if opts.info:
        print(describe(reader))
        return EXIT_TRUNCATED if reader.truncated else 0
    rclpy.init(args=argv)
    node = executor = None
    code = EXIT_TRUNCATED if reader.truncated else 0
    try:
        from hexapod_kinematics.ros.executor import make_executor

        node = ReplayNode(reader, opts)
        executor = make_executor('events')
        executor.add_node(node)
        node.run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except LogError as exc:
        print(f'replay: error: {exc}', file=sys.stderr, flush=True)
        code = EXIT_BAD_LOG
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        reader.close()
    if code == EXIT_TRUNCATED:
        print(
            f'replay: warning: {reader.path} was truncated; replayed the '
            f'{reader.message_count} readable messages',
            file=sys.stderr,
            flush=True,
        )
    return code


if __name__ == '__main__':
    sys.exit(main())
