"""Fixtures shared by every test directory: a private ROS domain per test, node processes that are
always reaped, and an in-process rclpy context on the same domain.

Each test that talks DDS gets a ROS_DOMAIN_ID nobody else on this machine holds (a lock file per
domain, so parallel sessions and CI runs on one host do not cross-talk) and LOCALHOST discovery.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hexapod_kinematics.ros.domain import domain_env, private_domain
from hexapod_kinematics.ros.executor import spin_until
from hexapod_kinematics.ros.shm import remove_dead_segments

BIN = Path(sys.prefix) / 'bin'


@pytest.fixture
def ros_domain():
    """A ROS_DOMAIN_ID (int) held by this test alone."""
    with private_domain() as domain:
        yield domain


@pytest.fixture
def ros_env(ros_domain):
    """The full environment for child node processes on this test's domain."""
    return domain_env(ros_domain)


@pytest.fixture
def second_ros_env(ros_domain):
    """The environment of a second private domain (e.g. to replay a run into a fresh graph)."""
    with private_domain() as domain:
        assert domain != ros_domain
        yield domain_env(domain)


class NodeProcesses:
    """Child processes of one test; every one is stopped (SIGINT, then SIGKILL) at teardown."""

    def __init__(self, env: dict, log_dir: Path):
        self.env = env
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen, Path]] = []

    def start(self, name: str, argv: list[str], **kwargs) -> subprocess.Popen:
        """Start ``argv`` (argv[0] may be a console script name in the venv) as ``name``."""
        exe = argv[0]
        if os.sep not in exe and (BIN / exe).exists():
            argv = [str(BIN / exe), *argv[1:]]
        log = self.log_dir / f'{name}.log'
        out = open(log, 'wb')  # noqa: SIM115 - closed when the process is reaped
        proc = subprocess.Popen(
            argv,
            env=kwargs.pop('env', self.env),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            **kwargs,
        )
        out.close()
        self.procs.append((name, proc, log))
        return proc

    def output(self, name: str) -> str:
        for n, _, log in self.procs:
            if n == name:
                return log.read_text(errors='replace')
        raise KeyError(name)

    def stop(self, name: str, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        for n, proc, _ in self.procs:
            if n == name:
                return _stop(proc, sig, timeout)
        raise KeyError(name)

    def assert_alive(self) -> None:
        dead = [(n, p.returncode) for n, p, _ in self.procs if p.poll() is not None]
        if dead:
            details = '\n'.join(
                f'--- {n} (exit {rc}) ---\n{self.output(n)[-3000:]}' for n, rc in dead
            )
            raise AssertionError(f'node processes died: {dead}\n{details}')

    def stop_all(self) -> None:
        for _, proc, _ in reversed(self.procs):
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for _, proc, _ in self.procs:
            _stop(proc, None, max(0.1, deadline - time.monotonic()))


def _stop(proc: subprocess.Popen, sig, timeout: float) -> int:
    if proc.poll() is None and sig is not None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout=10)


@pytest.fixture
def node_processes(ros_env, tmp_path):
    """Start node executables as separate processes on this test's domain, reaped at teardown."""
    procs = NodeProcesses(ros_env, tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()
        remove_dead_segments()  # of the nodes this test killed: they would stall the next graphs


@pytest.fixture
def rclpy_context(ros_domain):
    """An initialised ``rclpy.Context`` on this test's domain, shut down at teardown."""
    import rclpy

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def spin():
    """``spin(executor, predicate, timeout)``: bounded spinning for probes."""
    return spin_until


def pytest_sessionstart(session):
    """Fast DDS shared memory that killed processes of earlier runs left (``ros.shm``)."""
    remove_dead_segments()
