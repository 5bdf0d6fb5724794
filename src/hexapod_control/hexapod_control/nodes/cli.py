"""``hexapod``: command a running graph from a shell (what ``ros2 topic pub`` would do, plus the
answers), for users without the ros2 CLI and for scripts.

    hexapod pose X Y Z [--zxz-deg PSI THETA PHI | --quat QX QY QZ QW] [--no-wait]
    hexapod waypoints FILE.yaml [--no-wait]       # [{position, orientation_zxz_deg, time}, ...]
    hexapod validate X Y Z [--zxz-deg ...]         # would the guard accept a move there? (VMO?)
    hexapod halt                                   # decelerate within limits to a stop
    hexapod reset                                  # plant, guard, controller (observer if named)
    hexapod status                                 # guard/state, controller and observer status

Positions in metres in the base frame ``hexapod_base``, angles in degrees (Euler z-x-z, the
book's convention), times in seconds from the start of the command. ``pose`` and ``waypoints``
wait for the trajectory node's verdict and, once accepted, for ``done``; the exit code is 0 when
the command was accepted (and finished), 1 when it was rejected (the reason is printed: the limit
layer, where on the path, by how much), 2 on bad arguments, 3 when the graph did not answer
within ``--timeout`` seconds. ROS arguments (``--ros-args -r __ns:=/other``) are passed through;
the namespace defaults to ``/hexapod``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_control.recovery import recover
from hexapod_control.ros import conversions as ccv
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.executor import make_executor, spin_until
from hexapod_kinematics.ros.qos import COMMAND_QOS, LATCHED_QOS
from hexapod_kinematics.rotations import (
    euler_zxz_to_matrix,
    quaternion_problem,
    quaternion_to_matrix,
)

EXIT_OK, EXIT_REJECTED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3


def _rotation(opts) -> np.ndarray:
    if opts.quat is not None:
        problem = quaternion_problem(*opts.quat)
        if problem is not None:
            raise ValueError(f'--quat (x y z w): {problem}')
        return quaternion_to_matrix(opts.quat)
    psi, theta, phi = (math.radians(a) for a in (opts.zxz_deg or (0.0, 0.0, 0.0)))
    return euler_zxz_to_matrix(psi, theta, phi)


def _waypoints(path: str) -> MultiDOFJointTrajectory:
    with open(path, encoding='utf-8') as f:
        points = yaml.safe_load(f)
    return ccv.trajectory_to_msg(points, path)


class Client(Node):
    """Publishers, subscriptions and service clients of one command."""

    def __init__(self):
        super().__init__('hexapod_cli', namespace='hexapod')
        self.statuses: list[DiagnosticStatus] = []
        self.validations: list[DiagnosticStatus] = []
        self.guard_state: DiagnosticArray | None = None
        self.other: dict[str, DiagnosticStatus] = {}
        # Answers are volatile: a command goes out only once its answer's subscription is
        # matched too, or the answer could be published before this reader is known.
        self.status_sub = self.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QOS
        )
        self.validation_sub = self.create_subscription(
            DiagnosticStatus, 'guard/validation', self.validations.append, COMMAND_QOS
        )
        self.create_subscription(
            DiagnosticArray, 'guard/state', lambda m: setattr(self, 'guard_state', m), LATCHED_QOS
        )
        for topic in ('controller/status', 'observer/status'):
            self.create_subscription(
                DiagnosticStatus, topic, lambda m, t=topic: self.other.__setitem__(t, m), 10
            )
        self.pose_pub = self.create_publisher(PoseStamped, 'platform/target_pose', COMMAND_QOS)
        self.traj_pub = self.create_publisher(
            MultiDOFJointTrajectory, 'platform/trajectory', COMMAND_QOS
        )
        self.validate_pub = self.create_publisher(PoseStamped, 'guard/validate', COMMAND_QOS)


MATCH_SETTLE_S = 0.5
"""s: after this client sees the trajectory node's status writer, time for that writer to see
this client's reader. Discovery is not symmetric: each side learns of the other's endpoints
when the other's announcement arrives, and a status published before its writer knows this
reader never reaches it (volatile). Measured here (split layout, realtime 200 Hz): 5 of 28
``pose`` commands sent at once got no answer."""


def _spin_until(executor, predicate, timeout: float) -> bool:
    return spin_until(executor, predicate, timeout, period=0.02)


def _print_status(status: DiagnosticStatus) -> None:
    print(status.message, flush=True)


def _command(client: Client, executor, publisher, msg, wait: bool, timeout: float) -> int:
    def matched():
        return publisher.get_subscription_count() > 0 and client.status_sub.get_publisher_count()

    if not _spin_until(executor, matched, timeout):
        print(f'no subscriber on {publisher.topic_name}: is the graph running?', file=sys.stderr)
        return EXIT_TIMEOUT
    _spin_until(executor, lambda: False, MATCH_SETTLE_S)
    seen = len(client.statuses)
    publisher.publish(msg)

    def verdict():
        for s in client.statuses[seen:]:
            kind = cv.status_values(s).get('kind')
            if kind in ('accepted', 'rejected', 'superseded'):
                return s
        return None

    if not _spin_until(executor, lambda: verdict() is not None, timeout):
        print('no answer on trajectory/status', file=sys.stderr)
        return EXIT_TIMEOUT
    answer = verdict()
    _print_status(answer)
    if cv.status_values(answer)['kind'] in ('rejected', 'superseded'):
        return EXIT_REJECTED
    if not wait:
        return EXIT_OK
    cid = cv.status_values(answer).get('command_id')

    def finished():
        return any(
            cv.status_values(s).get('kind') == 'done'
            and cv.status_values(s).get('command_id') == cid
            for s in client.statuses[seen:]
        )

    end = float(cv.status_values(answer).get('motion_end_time', 0.0) or 0.0)
    if not _spin_until(executor, finished, timeout + max(end, 0.0)):
        print('accepted, but no "done" yet (preempted, or the graph stopped?)', file=sys.stderr)
        return EXIT_TIMEOUT
    print('done', flush=True)
    return EXIT_OK


def _call(client: Client, executor, name: str, timeout: float) -> tuple[bool, str] | None:
    cli = client.create_client(Trigger, name)
    if not cli.wait_for_service(timeout_sec=timeout):
        return None
    future = cli.call_async(Trigger.Request())
    if not _spin_until(executor, future.done, timeout) or future.result() is None:
        return None
    return future.result().success, future.result().message


def _reset(client: Client, executor, timeout: float) -> int:
    """``hexapod_control.recovery.recover`` over this client's service calls, each answer
    printed."""
    answers = recover(
        lambda name: _call(client, executor, name, timeout),
        lambda seconds: _spin_until(executor, lambda: False, seconds),
    )
    code = EXIT_OK
    for name, result in answers.items():
        if result is None:
            print(f'{name}: no answer', file=sys.stderr)
            code = EXIT_TIMEOUT
            continue
        print(f'{name}: {"ok" if result[0] else "refused"}: {result[1]}')
        if not result[0] and code == EXIT_OK:
            code = EXIT_REJECTED
    return code


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='hexapod', description=__doc__.split('\n\n')[0])
    p.add_argument('--timeout', type=float, default=10.0, help='s to wait for each answer')
    sub = p.add_subparsers(dest='action', required=True)
    for name in ('pose', 'validate'):
        s = sub.add_parser(name)
        s.add_argument('xyz', nargs=3, type=float, metavar=('X', 'Y', 'Z'))
        group = s.add_mutually_exclusive_group()
        group.add_argument('--zxz-deg', nargs=3, type=float, metavar=('PSI', 'THETA', 'PHI'))
        group.add_argument('--quat', nargs=4, type=float, metavar=('QX', 'QY', 'QZ', 'QW'))
        if name == 'pose':
            s.add_argument('--no-wait', action='store_true', help='return once accepted')
    s = sub.add_parser('waypoints')
    s.add_argument('file')
    s.add_argument('--no-wait', action='store_true')
    for name in ('halt', 'reset', 'status'):
        sub.add_parser(name)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    ros_args = (
        ['--ros-args', *args[args.index('--ros-args') + 1 :]] if '--ros-args' in args else []
    )
    own = args[1 : args.index('--ros-args')] if '--ros-args' in args else args[1:]
    opts = _parser().parse_args(own)
    try:
        if opts.action in ('pose', 'validate'):
            msg = cv.pose_stamped(ccv.finite_position(opts.xyz), _rotation(opts), 0)
        elif opts.action == 'waypoints':
            msg = _waypoints(opts.file)
    except (ValueError, OSError, yaml.YAMLError) as exc:
        print(f'hexapod: {exc}', file=sys.stderr)
        return EXIT_USAGE
    rclpy.init(args=['hexapod', *ros_args])
    client = Client()
    executor = make_executor('events')
    executor.add_node(client)
    try:
        return _run(
            opts, client, executor, msg if opts.action not in ('halt', 'reset', 'status') else None
        )
    except KeyboardInterrupt:
        return 130
    finally:
        executor.shutdown()
        client.destroy_node()
        rclpy.try_shutdown()


def _run(opts, client: Client, executor, msg) -> int:
    timeout = opts.timeout
    if opts.action == 'pose':
        return _command(client, executor, client.pose_pub, msg, not opts.no_wait, timeout)
    if opts.action == 'waypoints':
        return _command(client, executor, client.traj_pub, msg, not opts.no_wait, timeout)
    if opts.action == 'validate':
        if not _spin_until(
            executor,
            lambda: (
                client.validate_pub.get_subscription_count()
                and client.validation_sub.get_publisher_count()
            ),
            timeout,
        ):
            print('no guard node answers guard/validate', file=sys.stderr)
            return EXIT_TIMEOUT
        _spin_until(executor, lambda: False, MATCH_SETTLE_S)
        client.validate_pub.publish(msg)
        if not _spin_until(executor, lambda: client.validations, timeout):
            print('no answer on guard/validation', file=sys.stderr)
            return EXIT_TIMEOUT
        answer = client.validations[0]
        _print_status(answer)
        return EXIT_OK if cv.status_values(answer).get('accepted') == 'True' else EXIT_REJECTED
    if opts.action == 'halt':
        result = _call(client, executor, 'trajectory/halt', timeout)
        if result is None:
            print('trajectory/halt did not answer', file=sys.stderr)
            return EXIT_TIMEOUT
        print(result[1])
        return EXIT_OK if result[0] else EXIT_REJECTED
    if opts.action == 'reset':
        return _reset(client, executor, timeout)
    # status
    _spin_until(
        executor, lambda: client.guard_state is not None and len(client.other) == 2, timeout
    )
    if client.guard_state is None and not client.other:
        print('no status received: is the graph running?', file=sys.stderr)
        return EXIT_TIMEOUT
    if client.guard_state is not None:
        for status in client.guard_state.status:
            print(f'{status.name}: {status.message}')
            for kv in status.values:
                print(f'    {kv.key}: {kv.value}')
    for topic, status in sorted(client.other.items()):
        print(f'{topic}: {status.message}')
        for kv in status.values:
            print(f'    {kv.key}: {kv.value}')
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
