"""Fast DDS shared memory a killed process leaves (``hexapod_kinematics.ros.shm``): a SIGKILLed
participant's segment and ports are found and removed, a living one's are never touched; bringup
does it before it starts a graph. Real rclpy participants, real /dev/shm."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hexapod_kinematics.ros.shm import SHM_DIR, remove_dead_segments

pytestmark = pytest.mark.system
BIN = Path(sys.prefix) / 'bin'
PARTICIPANT = """
import time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('shm_probe')
node.create_publisher(String, 'shm_probe', 10)
node.create_subscription(String, 'shm_probe', lambda m: None, 10)
print('up', flush=True)
time.sleep(120)
"""


def _fastdds_files() -> set[str]:
    return {f for f in os.listdir(SHM_DIR) if 'fastrtps_' in f}


def _participant(env) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, '-c', PARTICIPANT], env=env, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == 'up'
    time.sleep(0.5)
    return proc


@pytest.mark.skipif(not SHM_DIR.is_dir(), reason='no /dev/shm on this host')
def test_a_killed_participants_shared_memory_is_removed_a_living_ones_kept(ros_env):
    remove_dead_segments(min_age_s=0.0)
    before = _fastdds_files()
    living = _participant(ros_env)
    victim = None
    try:
        with_living = _fastdds_files()
        assert any(f.endswith('_el') for f in with_living - before), with_living - before
        victim = _participant(ros_env)
        theirs = _fastdds_files() - with_living
        assert any(f.startswith('fastrtps_port') for f in theirs), theirs
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        assert theirs <= _fastdds_files(), 'Fast DDS removed them itself: nothing to test'
        assert not (theirs & set(remove_dead_segments(min_age_s=60.0))), 'too young to judge'
        removed = remove_dead_segments(min_age_s=0.0)
        assert removed, 'nothing removed'
        left = _fastdds_files()
        assert not (theirs & left), theirs & left
        assert with_living - before <= left, 'a living participant lost its files'
        assert remove_dead_segments(min_age_s=0.0) == []  # idempotent
        assert living.poll() is None
    finally:
        for p in (living, victim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)


@pytest.mark.skipif(not SHM_DIR.is_dir(), reason='no /dev/shm on this host')
def test_bringup_removes_them_before_it_starts_a_graph(ros_env):
    remove_dead_segments(min_age_s=0.0)
    before = _fastdds_files()
    victim = _participant(ros_env)
    theirs = _fastdds_files() - before
    victim.send_signal(signal.SIGKILL)
    victim.wait(timeout=10)
    old = time.time() - 60.0
    for f in theirs:  # as if killed a minute ago (bringup leaves younger files alone)
        os.utime(SHM_DIR / f, (old, old))
    out = subprocess.run(
        [str(BIN / 'bringup'), '--layout', 'composed', '--nodes', 'nonexistent'],
        env=ros_env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2, out.stdout + out.stderr  # the bad node list: nothing started
    assert 'removed the Fast DDS shared memory of' in out.stdout, out.stdout + out.stderr
    assert theirs and not (theirs & _fastdds_files()), theirs & _fastdds_files()
