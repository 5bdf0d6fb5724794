"""Run a whole node graph (``bringup``) to its end from a tool: ``make demo``, the calibration
demo. The graph gets a session of its own; Ctrl-C is forwarded to it as SIGINT, so it finalises
its log, and whatever is left is killed, never orphaned."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from hexapod_kinematics.ros.domain import domain_env, private_domain

STOP_WAIT_S = 15.0  # how long a forwarded Ctrl-C waits for the graph to finalise its log


def bringup_command() -> list[str]:
    """The ``bringup`` console script beside this interpreter, else its module."""
    exe = Path(sys.executable).parent / 'bringup'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'hexapod_control.bringup']


def run_bringup(title: str, args: Sequence[str], env: dict[str, str]) -> int:
    """Run ``bringup ARGS`` to its end (the plant's ``timing.duration``); its exit code."""
    argv = [*bringup_command(), *args]
    print(f'\n=== {title}\n    bringup {" ".join(args)}', flush=True)
    started = time.monotonic()
    proc = subprocess.Popen(argv, env=env, start_new_session=True)
    try:
        code = proc.wait()
    except KeyboardInterrupt:  # forward to the graph, which finalises its log
        os.killpg(proc.pid, signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=STOP_WAIT_S)
        raise
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    print(f'=== {title}: exit {code} after {time.monotonic() - started:.1f} s wall', flush=True)
    return code


@contextlib.contextmanager
def graph_environment() -> Iterator[dict[str, str]]:
    """The environment for a tool's graphs: the caller's ``ROS_DOMAIN_ID`` if it set one, else a
    private domain held for the ``with`` block."""
    if 'ROS_DOMAIN_ID' in os.environ:
        yield domain_env(int(os.environ['ROS_DOMAIN_ID']))
        return
    with private_domain() as domain:
        yield domain_env(domain)
