"""The ``hexapod`` command-line client against a running graph: a safe move is accepted and
finishes, an unsafe one is rejected with its layer named (exit 1), ``validate`` answers without
moving, ``status`` prints the guard's layers, and bad arguments exit 2 before touching DDS."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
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


def test_reset_recovers_a_machine_side_stall_longer_than_the_recertify_gap(
    node_processes, ros_env, tmp_path
):
    """The machine side stalls 1.5 s (SIGSTOP of the plant's process: a frozen driver host) in
    the split layout, realtime 200 Hz. The controller holds on the silence; the measurements
    come back 1.5 s on in their stamps, more than ``observer.recertify_gap`` (1 s): no
    certificate holds the motion bound over that gap, so the observer withholds its estimates
    (what the two-hosts link cut met when DDS took 1 s to deliver again). ``hexapod reset`` names
    the refusal, re-certifies the observer (``observer/reset``) and resumes; the platform is
    commanded again, and no process died."""
    realtime = ['--set', '*:timing.mode=realtime', '--set', '*:timing.rate=200']
    plant = node_processes.start(
        'plant',
        ['bringup', '--layout', 'split', '--nodes', 'plant', *realtime,
         '--set', 'plant:timing.duration=300',
         '--set', f'plant:recording.path={tmp_path / "stall.mcap"}'],
    )  # fmt: skip
    node_processes.start(
        'stack', ['bringup', '--layout', 'split', '--without', 'plant', *realtime]
    )
    first = None
    for _ in range(3):  # the graph comes up (each try waits up to 30 s for its subscribers)
        first = _cli(ros_env, 'pose', '0.003', '0.002', '0.538')
        if first.returncode == 0:
            break
    assert first.returncode == 0, first.stdout + first.stderr
    os.killpg(plant.pid, signal.SIGSTOP)
    try:
        time.sleep(1.5)
    finally:
        os.killpg(plant.pid, signal.SIGCONT)
    time.sleep(1.0)  # the measurements are back; their estimates are withheld
    status = _cli(ros_env, 'status')
    assert 'hold' in status.stdout, status.stdout + status.stderr
    reset = _cli(ros_env, 'reset')
    assert 'observer/reset: ok' in reset.stdout, reset.stdout + reset.stderr
    assert reset.returncode == 0, reset.stdout + reset.stderr
    again = _cli(ros_env, 'pose', '-0.002', '0.001', '0.534')
    if again.returncode == 1 and 'held by controller' in again.stdout:
        # A hold of its own after the recovery: a loop publish blocked ~0.33 s while Fast DDS
        # opened this client's shared-memory port under the writer's send lock (README,
        # "Faults": seen in 1 of 6 runs here, not the reset's doing). A user resets again; the
        # recovery itself is asserted above.
        print(f'a new hold after the recovery: {again.stdout.strip()}')
        retry = _cli(ros_env, 'reset')
        assert retry.returncode == 0, retry.stdout + retry.stderr
        again = _cli(ros_env, 'pose', '-0.002', '0.001', '0.534')
    assert again.returncode == 0 and 'done' in again.stdout, (
        again.stdout + again.stderr + reset.stdout + node_processes.output('stack')[-4000:]
    )
    node_processes.assert_alive()
