"""The ROS-install path: ``colcon build`` of ros2_ws works, and every executable sits where
``ros2 run`` looks for it (``<prefix>/lib/<pkg>/<exe>``, the prefix found through
ament_index_python) and starts.

``ros2`` itself is not installable here (no ros2cli on PyPI), so this checks what it relies on.
colcon runs from its own venv (.venv-colcon: it downgrades setuptools) on the runtime interpreter.
"""

from __future__ import annotations

import ast
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYVER = f'python{sys.version_info[0]}.{sys.version_info[1]}'
COLCON_SITE = ROOT / '.venv-colcon' / 'lib' / PYVER / 'site-packages'
PACKAGES = ('hexapod_kinematics', 'hexapod_sim', 'hexapod_control')
NODES = [
    ('dk_observer', 'hexapod_kinematics'),
    ('ik', 'hexapod_kinematics'),
    ('guard', 'hexapod_kinematics'),
    ('plant', 'hexapod_sim'),
    ('trajectory', 'hexapod_control'),
    ('controller', 'hexapod_control'),
    ('foxglove', 'hexapod_control'),
]
CLIS = [
    ('assembly_modes', 'hexapod_kinematics'),
    ('replay', 'hexapod_sim'),
    ('report', 'hexapod_sim'),
    ('recover', 'hexapod_sim'),
    ('bringup', 'hexapod_control'),
    ('hexapod', 'hexapod_control'),
]

pytestmark = pytest.mark.system


def _console_scripts(pkg: str) -> set[str]:
    tree = ast.parse((ROOT / 'src' / pkg / 'setup.py').read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = re.match(r'^\s*([a-z_]+)\s*=\s*[a-z_.]+:main$', node.value)
            if m:
                names.add(m.group(1))
    return names


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    if not COLCON_SITE.is_dir():
        pytest.fail(f'colcon venv missing at {COLCON_SITE}: run `make setup-colcon`')
    base = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ, PYTHONPATH=str(COLCON_SITE))
    colcon = 'import sys; from colcon_core.command import main; sys.exit(main())'
    cmd = [
        sys.executable, '-c', colcon, '--log-base', str(base / 'log'), 'build',
        '--base-paths', str(ROOT / 'ros2_ws' / 'src'),
        '--build-base', str(base / 'build'), '--install-base', str(base / 'install'),
    ]  # fmt: skip
    proc = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f'colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}'
    )
    assert re.search(r'3 packages? finished', proc.stdout), proc.stdout
    return base / 'install'


def _sourced(install: Path, command: str) -> list[str]:
    """A bash command line that sources the workspace as a user does, then runs ``command``."""
    return ['bash', '-c', f'. {install}/setup.sh && {command}']


def test_colcon_installs_packages_config_and_launch_file(colcon_install):
    for pkg in PACKAGES:
        share = colcon_install / pkg / 'share'
        assert (share / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
        assert (share / pkg / 'package.xml').is_file()
    config = colcon_install / 'hexapod_kinematics' / 'share' / 'hexapod_kinematics' / 'config'
    assert (config / 'hexapod.yaml').is_file()
    assert (config / 'robots' / 'inria_left_hand.yaml').is_file()
    launch = colcon_install / 'hexapod_control' / 'share' / 'hexapod_control' / 'launch'
    assert (launch / 'hexapod.launch.py').is_file()


@pytest.mark.parametrize('pkg', PACKAGES)
def test_executables_are_where_ros2_run_looks(colcon_install, ros_env, pkg):
    """ament_index_python.get_package_prefix(pkg) / lib / pkg / exe, for every console script."""
    probe = (
        'import json, os; from ament_index_python.packages import get_package_prefix; '
        f'd = os.path.join(get_package_prefix("{pkg}"), "lib", "{pkg}"); '
        'print(json.dumps([f for f in os.listdir(d) if os.access(os.path.join(d, f), os.X_OK)]))'
    )
    out = subprocess.run(
        _sourced(colcon_install, f"{sys.executable} -c '{probe}'"),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    found = set(json.loads(out.stdout.strip().splitlines()[-1]))
    expected = _console_scripts(pkg)
    assert expected, f'no console scripts declared in {pkg}/setup.py'
    assert expected <= found, f'missing from lib/{pkg}: {sorted(expected - found)}'


@pytest.mark.parametrize(('exe', 'pkg'), NODES)
def test_installed_node_starts_and_stops_on_sigint(
    colcon_install, ros_env, rclpy_context, exe, pkg
):
    """The installed node joins the graph (seen by a probe over DDS) and exits 0 on SIGINT."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    params = colcon_install / 'hexapod_kinematics/share/hexapod_kinematics/config/hexapod.yaml'
    exe_path = colcon_install / pkg / 'lib' / pkg / exe
    cmd = f'exec {exe_path} --ros-args -r __ns:=/hexapod --params-file {params}'
    if exe == 'plant':
        cmd += ' -p recording.enabled:=false'
    if exe == 'foxglove':  # a free port: never 8765, which another run may hold
        cmd += ' -p foxglove.port:=0'
    proc = subprocess.Popen(
        _sourced(colcon_install, cmd),
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    probe = rclpy.create_node('probe', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    try:
        deadline = time.monotonic() + 60
        seen = False
        while time.monotonic() < deadline and proc.poll() is None and not seen:
            ex.spin_once(timeout_sec=0.1)
            seen = ('/hexapod', exe) in [
                (ns, n) for n, ns in probe.get_node_names_and_namespaces()
            ]
        if not seen:
            proc.kill()
            pytest.fail(f'{exe} never joined the graph:\n{proc.stdout.read().decode()[-3000:]}')
        os.killpg(proc.pid, signal.SIGINT)
        # A node is in the graph as soon as it is created; its constructor may still be
        # compiling kernels (a fresh install has no numba cache: the guard's closed-chain kernel
        # takes tens of seconds on a loaded host), and a compile cannot be interrupted. The stop
        # request is seen once it returns.
        rc = proc.wait(timeout=180)
        assert rc == 0, f'{exe} exited {rc} on SIGINT:\n{proc.stdout.read().decode()[-3000:]}'
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        ex.shutdown()
        probe.destroy_node()


@pytest.mark.parametrize(('exe', 'pkg'), CLIS)
def test_installed_clis_answer_help(colcon_install, ros_env, exe, pkg):
    out = subprocess.run(
        _sourced(colcon_install, f'{colcon_install}/{pkg}/lib/{pkg}/{exe} --help'),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert 'usage' in out.stdout.lower()


def test_launch_file_builds_on_the_shared_node_list():
    """The launch file cannot run here (no launch on PyPI); it must build from GRAPH only."""
    src = (ROOT / 'src' / 'hexapod_control' / 'launch' / 'hexapod.launch.py').read_text()
    tree = ast.parse(src)
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert 'GRAPH' in imported
    assert 'def generate_launch_description' in src
    assert not re.search(r"executable='(dk_observer|plant|ik|guard|controller|trajectory)'", src)
