"""Two hosts (issue 11, "Two hosts"): the plant on one, the controller stack on the other.

Two network namespaces joined by a veth pair stand for the two machines; addresses and routes
exist only inside them. The plant also runs in a mount namespace of its own with a private tmpfs
on ``/dev/shm``: real hosts share no memory, and Fast DDS's shared-memory transport must not
carry the loop past a cut link (the stack's host keeps this machine's ``/dev/shm``, which the
test's operator shares: Fast DDS 2.14 did not connect nodes of one network namespace that see
different ``/dev/shm``). The two halves are the split layout's (``bringup --layout split
--nodes plant`` and ``--without plant``) and find each other over DDS with nothing configured but
``ROS_DOMAIN_ID`` (SPDP multicast over the veth: each namespace has a multicast route on it).

- Lockstep: the demo program gives the same decoded effort stream (``scripts/effort_digest.py``)
  over the two hosts as the one-host split layout.
- Realtime 250 Hz: the link is cut for 0.3 s (``ip link set … down``, then up). The plant brakes
  on the missing commands, the controller holds on its stale estimate, nothing exits, no end
  stop, every true pose inside the strokes; after ``plant/reset`` and ``controller/reset`` the
  platform tracks a new target.

The test user (this process) joins the stack's network namespace for its DDS participant, as an
operator on the controller's machine would be. The namespaces are deleted when the test ends,
passes or fails, and at interpreter exit. Creating them needs root (CI runs as root); when that
is impossible the test fails saying so, it never skips.
"""

from __future__ import annotations

import atexit
import contextlib
import importlib.util
import itertools
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from graph_user import GraphUser

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros.domain import domain_env
from hexapod_kinematics.ros.qos import COMMAND_QOS
from hexapod_sim.mcap_log import LogReader
from hexapod_sim.ros.recorder import deserialize

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.prefix) / 'bin'
PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
HOME = G.home_position
RATE = 250
SUBNET = '10.231.7'
"""The two hosts' /24: it exists only inside the test's namespaces (parallel runs may share it)."""
DDS_CONFIG = (
    'ROS_AUTOMATIC_DISCOVERY_RANGE',
    'ROS_STATIC_PEERS',
    'ROS_LOCALHOST_ONLY',
    'FASTRTPS_DEFAULT_PROFILES_FILE',
    'FASTDDS_DEFAULT_PROFILES_FILE',
    'RMW_FASTRTPS_USE_QOS_FROM_XML',
    'ROS_DISCOVERY_SERVER',
)
"""Discovery settings a host might carry: none of them is given to the two hosts' processes."""
_serial = itertools.count()
_alive: dict[str, TwoHosts] = {}


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=20)
    if check and done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip() or done.returncode}')
    return done


class TwoHosts:
    """Two network namespaces, ``plant`` and ``stack``, joined by a veth pair (``HOSTS``)."""

    HOSTS = ('plant', 'stack')

    def __init__(self):
        tag = f'{os.getpid() % 1_000_000}{next(_serial)}'  # unique per run; <= 15-char names
        self.ns = {h: f'hx{h[0]}{tag}' for h in self.HOSTS}
        self.dev = dict(self.ns)  # each veth end named after its namespace
        self.address = {'plant': f'{SUBNET}.1', 'stack': f'{SUBNET}.2'}

    def create(self) -> None:
        _alive[self.ns['plant']] = self
        try:
            for h in self.HOSTS:
                _ip('netns', 'add', self.ns[h])
            _ip(
                'link', 'add', self.dev['plant'], 'type', 'veth', 'peer', 'name', self.dev['stack']
            )
            for h in self.HOSTS:
                ns, dev = self.ns[h], self.dev[h]
                _ip('link', 'set', dev, 'netns', ns)
                _ip('-n', ns, 'addr', 'add', f'{self.address[h]}/24', 'dev', dev)
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip('-n', ns, 'link', 'set', dev, 'up')
                self.route(h)
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
            self.delete()
            pytest.fail(
                f'cannot build the two hosts (network namespaces joined by a veth pair): {exc}. '
                'This test needs root and iproute2 (CI runs as root); it does not skip.',
                pytrace=False,
            )

    def route(self, host: str) -> None:
        """The multicast route (SPDP discovery, 239.255.0.1) over the veth. Setting a link
        down flushes its routes and up does not restore them (on a real host its network
        configuration does): so after every ``up``."""
        _ip('-n', self.ns[host], 'route', 'replace', '224.0.0.0/4', 'dev', self.dev[host])

    def delete(self) -> None:
        """Kill what still runs inside (only this test's processes can be there), then delete
        both namespaces (which deletes the veth pair)."""
        for ns in self.ns.values():
            pids = _ip('netns', 'pids', ns, check=False).stdout.split()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            _ip('netns', 'delete', ns, check=False)
        if _ip('link', 'show', 'dev', self.dev['plant'], check=False).returncode == 0:
            _ip('link', 'delete', self.dev['plant'], check=False)  # created, never moved
        _alive.pop(self.ns['plant'], None)

    def exists(self) -> list[str]:
        listed = _ip('netns', 'list', check=False).stdout.split()
        return [ns for ns in self.ns.values() if ns in listed]

    def command(self, host: str, argv: list[str]) -> list[str]:
        """``argv`` run on ``host``: in its network namespace; the plant's also in a mount
        namespace of its own with a private ``/dev/shm`` (the stack's host keeps this machine's
        ``/dev/shm``, which the test's operator shares, as a user on that host would). ``exec``
        all the way, so the pid is the program's."""
        exe = argv[0] if os.sep in argv[0] else str(BIN / argv[0])
        prefix = ['ip', 'netns', 'exec', self.ns[host]]
        if host == 'stack':
            return [*prefix, exe, *argv[1:]]
        shell = 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$@"'
        return [
            *prefix, 'unshare', '--mount', '--propagation', 'private',
            'sh', '-c', shell, 'sh', exe, *argv[1:],
        ]  # fmt: skip

    def set_link(self, state: str) -> None:
        _ip('-n', self.ns['stack'], 'link', 'set', self.dev['stack'], state)
        if state == 'up':
            self.route('stack')

    @contextlib.contextmanager
    def inside(self, host: str):
        """This thread in ``host``'s network namespace for the block (a DDS participant made
        there keeps its sockets and threads there)."""
        here = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        there = os.open(f'/run/netns/{self.ns[host]}', os.O_RDONLY)
        try:
            os.setns(there, os.CLONE_NEWNET)
            yield
        finally:
            os.setns(here, os.CLONE_NEWNET)
            os.close(here)
            os.close(there)


@atexit.register
def _delete_leftovers() -> None:
    for hosts in list(_alive.values()):
        hosts.delete()


@pytest.fixture
def two_hosts():
    hosts = TwoHosts()
    hosts.create()
    try:
        yield hosts
    finally:
        hosts.delete()
        assert not hosts.exists(), f'namespaces left behind: {hosts.exists()}'


@pytest.fixture
def hosts_env(ros_domain):
    """The environment of both hosts' processes: ROS_DOMAIN_ID, and no discovery setting."""
    env = domain_env(ros_domain)
    for name in DDS_CONFIG:
        env.pop(name, None)
    return env


def _effort_digest(log: Path) -> tuple[int, str]:
    spec = importlib.util.spec_from_file_location(
        'effort_digest', ROOT / 'scripts/effort_digest.py'
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.effort_digest(str(log))


def _messages(log, topic):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        with LogReader(log) as r:
            return [deserialize(m) for m in r.messages(topics=[topic])]


def _wait(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


# --- lockstep: the same effort stream ----------------------------------------------------------


def test_lockstep_over_two_hosts_gives_the_one_host_effort_stream(
    two_hosts, hosts_env, graph, node_processes, tmp_path
):
    """The demo program, 2 s of sim time in lockstep: on one host (split layout) and split over
    the two hosts, the decoded effort streams have the same digest."""
    duration = 2.0
    one = graph.start(program='demo_program.yaml', duration=duration, layout='split', name='one')
    assert graph.wait(timeout=180) == 0, node_processes.output('one')[-3000:]
    log = tmp_path / 'two.mcap'
    mode = '*:timing.mode=lockstep'
    plant = node_processes.start(
        'plant',
        two_hosts.command(
            'plant',
            ['bringup', '--layout', 'split', '--nodes', 'plant', '--set', mode,
             '--set', f'plant:timing.duration={duration}', '--set', f'plant:recording.path={log}'],
        ),
        env=hosts_env,
    )  # fmt: skip
    stack = node_processes.start(
        'stack',
        two_hosts.command(
            'stack',
            ['bringup', '--layout', 'split', '--without', 'plant', '--set', mode,
             '--set', 'trajectory:trajectory.program=demo_program.yaml'],
        ),
        env=hosts_env,
    )  # fmt: skip
    rc = _wait(plant, 180)
    assert rc == 0, node_processes.output('plant')[-3000:] + node_processes.output('stack')[-3000:]
    assert stack.poll() is None, node_processes.output('stack')[-3000:]  # it ran to the end
    stack.send_signal(signal.SIGINT)
    assert _wait(stack, 30) == 0, node_processes.output('stack')[-3000:]
    ref_count, ref_digest = _effort_digest(one)
    count, digest = _effort_digest(log)
    print(f'effort digest: one host {ref_digest} ({ref_count}), two hosts {digest} ({count})')
    assert count >= duration * 1000 - 5, count
    assert (count, digest) == (ref_count, ref_digest)


# --- realtime: the link cut for 0.3 s ----------------------------------------------------------


class Operator(GraphUser):
    """A user on the stack's host: target poses, resets, and what the graph reports."""

    def __init__(self, context):
        super().__init__(context, 'two_hosts_operator')
        self.watch_truth()
        self.statuses: list[DiagnosticStatus] = []
        n = self.node
        self.status_sub = n.create_subscription(
            DiagnosticStatus, 'trajectory/status', self.statuses.append, COMMAND_QOS
        )
        self.pose_pub = n.create_publisher(PoseStamped, 'platform/target_pose', COMMAND_QOS)

    def move(self, position, timeout: float = 60.0) -> bool:
        kinds = self.kinds()
        done = kinds.count('done')
        self.pose_pub.publish(cv.pose_stamped(np.asarray(position), np.eye(3), 0))
        return self.spin(lambda: self.kinds().count('done') > done, timeout)

    def at(self, position, tolerance=0.3e-3, timeout=30.0) -> bool:
        return self.spin(
            lambda: self.truth is not None and np.linalg.norm(self.truth - position) < tolerance,
            timeout,
        )

    def reach(self, position, attempts: int = 3) -> int:
        """Track, send ``position``, wait until the platform is there; again after a hold of
        the loaded host's own (an estimate the observer could not certify when the loop missed
        many ticks, seen at load average 11+), as a user would. Returns the attempts it took
        (0: it never got there)."""
        for attempt in range(1, attempts + 1):
            if self.tracking() and self.move(position) and self.at(position):
                return attempt
        return 0

    def kinds(self) -> list[str]:
        return [cv.status_values(s).get('kind') for s in self.statuses]


@contextlib.contextmanager
def _operator(hosts: TwoHosts, domain: int):
    """An Operator whose DDS participant lives on the stack's host (its own rclpy context,
    default discovery: the conftest's LOCALHOST setting is taken out while it starts)."""
    with hosts.inside('stack'):
        saved = {k: os.environ.pop(k) for k in DDS_CONFIG if k in os.environ}
        context = rclpy.Context()
        try:
            rclpy.init(context=context, domain_id=domain)
            operator = Operator(context)
        finally:
            os.environ.update(saved)
        try:
            yield operator
        finally:
            operator.close()
            context.try_shutdown()


FRESH_PROCESS = 'HEXAPOD_TWO_HOSTS_FRESH_PROCESS'
"""Set in the interpreter the link-cut test runs in (below)."""


def test_a_link_cut_of_0_3_s_brakes_holds_and_recovers_after_reset(request, tmp_path):
    """The scenario below, in an interpreter of its own. The operator's DDS participant lives
    in the stack's network namespace; in a process that had participants in the machine's
    namespace before (the suite's earlier tests), it discovered nobody there in 180 s (two
    clean-clone CI runs: 0 subscribers, no /clock; the plant's loop closed with the stack),
    while as a process's first participant it did every time (3 of 3 runs of this file alone):
    a real second host's operator is a process of its own too."""
    if os.environ.get(FRESH_PROCESS) == '1':
        _link_cut(
            *(request.getfixturevalue(f) for f in ('two_hosts', 'hosts_env', 'ros_domain')),
            request.getfixturevalue('node_processes'),
            tmp_path,
        )
        return
    argv = [sys.executable, '-m', 'pytest', '-q', '-x', '-p', 'no:cacheprovider', '-s']
    argv.append(f'{Path(__file__).resolve()}::{request.node.name}')
    env = dict(os.environ, **{FRESH_PROCESS: '1'})
    env.pop('ROS_DOMAIN_ID', None)  # the inner run takes a fresh one of its own
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900, check=False)
    print(done.stdout[-3000:])
    assert done.returncode == 0, done.stdout[-8000:] + done.stderr[-3000:]


def _link_cut(two_hosts, hosts_env, ros_domain, node_processes, tmp_path):
    """Realtime 250 Hz over the two hosts, at rest at a target 4 mm up: the stack's end of the
    link goes down for 0.3 s. The plant brakes within ``plant.command_timeout`` of the last
    command it got, the controller holds (``hold: … stale``), no process exits; once the link
    is up the loop runs again, and after ``plant/reset`` and ``hexapod reset``'s procedure
    (``hexapod_control.recovery``: with ``observer/reset`` when the measurements came back later
    than ``observer.recertify_gap``, which Fast DDS took 1.008 s to do in 1 of 10 runs here) the
    platform tracks a new target. The plant's log: one gap in the commands at the cut, the brake
    in it, no end stop, every true pose inside the strokes."""
    T1 = HOME + np.array([0.0, 0.002, 0.004])
    T2 = HOME + np.array([0.003, -0.002, 0.002])
    log, summary = tmp_path / 'cut.mcap', tmp_path / 'summary.json'
    rate = f'*:timing.rate={RATE}'
    plant = node_processes.start(
        'plant',
        two_hosts.command(
            'plant',
            ['bringup', '--layout', 'split', '--nodes', 'plant',
             '--set', '*:timing.mode=realtime', '--set', rate,
             '--set', 'plant:timing.duration=300', '--set', f'plant:recording.path={log}',
             '--set', f'plant:plant.summary_path={summary}'],
        ),
        env=hosts_env,
    )  # fmt: skip
    # The watchdog's timeouts at 10x the defaults, as in test_faults: on this loaded 2-core VM
    # a 250 Hz loop misses ticks, and a hold of its own would blur what the cut does. The
    # silence that holds (controller.measurement_timeout, 0.2 s by default) at a third of the
    # cut, so that a late timer on a busy host still holds within it.
    stack = node_processes.start(
        'stack',
        two_hosts.command(
            'stack',
            ['bringup', '--layout', 'split', '--without', 'plant',
             '--set', '*:timing.mode=realtime', '--set', rate,
             '--set', 'controller:controller.estimate_timeout=0.1',
             '--set', 'controller:controller.reference_timeout=0.3',
             '--set', 'controller:controller.measurement_timeout=0.1'],
        ),
        env=hosts_env,
    )  # fmt: skip
    t0 = time.monotonic()
    timings = {}
    with _operator(two_hosts, ros_domain) as op:
        assert op.spin(
            lambda: op.sim > 300_000_000 and op.pose_pub.get_subscription_count() > 0, 180
        ), (
            f'the loop did not start over the two hosts (sim {op.sim * 1e-9:.3f} s, '
            f'{op.pose_pub.get_subscription_count()} target_pose subscribers)\n--- plant:\n'
            + node_processes.output('plant')[-2500:]
            + '\n--- stack:\n'
            + node_processes.output('stack')[-2500:]
        )
        timings['start'] = time.monotonic() - t0
        assert op.reach(T1), (op.kinds(), [s.message for s in op.controller[-3:]])
        assert op.tracking(), 'not tracking before the cut'
        n_before = len(op.controller)
        sim_cut = op.sim
        t_down = time.monotonic()
        two_hosts.set_link('down')
        time.sleep(0.3)
        two_hosts.set_link('up')
        t_up = time.monotonic()
        timings['cut'] = t_up - t_down
        assert op.spin(lambda: op.sim > sim_cut + 400_000_000, 60), 'no /clock after the cut'
        timings['clock_back'] = time.monotonic() - t_up

        def stale_holds():
            return [
                s
                for s in op.controller[n_before:]
                if cv.status_values(s).get('mode') == 'hold' and 'stale' in s.message
            ]

        assert op.spin(lambda: bool(stale_holds()), 30), [
            s.message for s in op.controller[n_before:]
        ]
        hold = stale_holds()[0]
        assert hold.level == DiagnosticStatus.ERROR, hold
        node_processes.assert_alive()
        t_reset = time.monotonic()
        plant_reset = op.reset('plant')
        assert plant_reset is not None, 'plant/reset did not answer'
        if not op.tracking():
            pytest.fail(
                'the controller does not track after the resets; its last statuses:\n'
                + '\n'.join(s.message for s in op.controller[-4:])
                + '\nthe resets answered:\n'
                + '\n'.join(map(repr, op.answers[-10:]))
                + '\n--- stack:\n'
                + node_processes.output('stack')[-3000:],
                pytrace=False,
            )
        timings['reset_to_tracking'] = time.monotonic() - t_reset
        attempts = op.reach(T2)
        assert attempts, (op.kinds(), [s.message for s in op.controller[-3:]])
        node_processes.assert_alive()
    print(f'two hosts: {json.dumps({k: round(v, 3) for k, v in timings.items()})}')
    print(f'controller after the cut: {hold.message}; plant/reset: {plant_reset}')
    print(f'the resets answered: {op.answers}')
    print(f'the new target reached at attempt {attempts}')
    plant.send_signal(signal.SIGINT)
    assert _wait(plant, 60) == 0, node_processes.output('plant')[-3000:]
    stack.send_signal(signal.SIGINT)
    assert _wait(stack, 60) == 0, node_processes.output('stack')[-3000:]
    loop = json.loads(summary.read_text())
    print(f'plant loop: {json.dumps(loop)}')
    assert loop['fault'] == '' and loop['brake_engagements'] >= 1, loop
    # the commands the plant got: a gap at the cut, with the brake in it
    commands = np.array(
        sorted(
            cv.stamp_to_ns(c.header.stamp) for c in _messages(log, '/hexapod/legs/effort_command')
        )
    )
    near = commands[(commands > sim_cut - 1_000_000_000) & (commands < sim_cut + 3_000_000_000)]
    gaps = np.diff(near)
    k = int(np.argmax(gaps))
    last, resumed = near[k], near[k + 1]
    print(f'commands: a {gaps[k] * 1e-9:.3f} s gap at the cut (sim {last * 1e-9:.3f} s)')
    assert gaps[k] >= 0.2e9, gaps[k] * 1e-9
    brakes = [
        cv.stamp_to_ns(d.header.stamp)
        for d in _messages(log, '/diagnostics')
        for s in d.status
        if s.name == 'plant' and cv.status_values(s).get('brake') == 'True'
    ]
    first = min((b for b in brakes if b > last), default=None)
    assert first is not None and first < resumed, (last, resumed, brakes[-5:])
    assert first - last <= 0.05e9 + 2 * 1e9 / RATE, (first - last) * 1e-9
    for t in _messages(log, '/hexapod/platform/pose_truth'):
        p, R = cv.pose_from_msg(t.pose)
        rho = leg_lengths(G, p, R)
        assert np.all(rho >= G.leg_length_min) and np.all(rho <= G.leg_length_max), rho
    np.testing.assert_allclose(p, T2, atol=0.3e-3)
