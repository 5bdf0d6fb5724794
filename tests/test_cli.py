"""The ``hexapod`` command-line client against a running graph: a safe move is accepted and
finishes, an unsafe one is rejected with its layer named (exit 1), ``validate`` answers without
moving, ``status`` prints the guard's layers, and bad arguments exit 2 before touching DDS."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.system
CLI = str(Path(sys.prefix) / 'bin' / 'hexapod')


def _cli(env, *args, timeout=120):
    return subprocess.run(
        [CLI, '--timeout', '30', *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def test_cli_commands_a_running_graph(graph, ros_env):
    # realtime at a low rate: the graph stays up on the wall clock while the client runs
    graph.start(duration=120.0, mode='realtime', layout='composed', sets=('*:timing.rate=200',))
    ok = _cli(ros_env, 'pose', '0.004', '-0.003', '0.540', '--zxz-deg', '10', '5', '-10')
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert 'accepted' in ok.stdout and 'done' in ok.stdout
    far = _cli(ros_env, 'pose', '0', '0', '0.62')
    assert far.returncode == 1, far.stdout + far.stderr
    assert 'rejected' in far.stdout and ('leg_stroke' in far.stdout or 'workspace' in far.stdout)
    yes = _cli(ros_env, 'validate', '0', '0', '0.536')
    no = _cli(ros_env, 'validate', '0.05', '0', '0.536')
    assert (yes.returncode, no.returncode) == (0, 1), (yes.stdout, no.stdout)
    assert 'workspace' in no.stdout
    status = _cli(ros_env, 'status')
    assert status.returncode == 0, status.stderr
    assert 'guard' in status.stdout and 'mode: passing' in status.stdout
    halt = _cli(ros_env, 'halt')
    assert halt.returncode == 0, halt.stdout + halt.stderr
    reset = _cli(ros_env, 'reset')  # every latch answers (nothing latched: plant says so)
    assert 'no answer' not in reset.stderr, reset.stdout + reset.stderr
    assert 'plant/reset: ok: no fault' in reset.stdout, reset.stdout
    for name in ('guard/reset', 'controller/reset'):
        assert f'{name}: ' in reset.stdout, reset.stdout
    graph.processes.assert_alive()


@pytest.mark.parametrize(
    'args',
    [
        ('pose', '0', '0', 'nan'),
        ('pose', '0', '0', '0.5', '--quat', '0', '0', '0', '2'),
        ('waypoints', '/nonexistent.yaml'),
    ],
)
def test_bad_arguments_exit_2_without_a_graph(ros_env, args):
    out = _cli(ros_env, *args, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert 'hexapod:' in out.stderr
