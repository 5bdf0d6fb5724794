"""The math of each package imports no ROS: a walk over every core module's imports."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('hexapod_kinematics', 'hexapod_sim', 'hexapod_control')
# Modules allowed to talk ROS: node shells, message conversion, the bringup/launcher.
ROS_SHELL_PARTS = {'nodes', 'conversions', 'bringup', 'launch', 'demo'}


def _is_ros(module: str) -> bool:
    top = module.split('.')[0]
    return (
        top in ('rclpy', 'launch', 'launch_ros') or top.endswith('_msgs') or top.endswith('_srvs')
    )


def _core_modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / 'src' / pkg / pkg).rglob('*.py')):
            rel = path.relative_to(ROOT / 'src' / pkg / pkg)
            parts = set(rel.with_suffix('').parts)
            if parts & ROS_SHELL_PARTS:
                continue
            yield pytest.param(path, id=f'{pkg}/{rel}')


@pytest.mark.parametrize('path', list(_core_modules()))
def test_core_module_imports_no_ros(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if _is_ros(a.name)]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _is_ros(node.module or ''):
            found.append(node.module)
    assert not found, f'{path} is a core module but imports ROS: {found}'


def test_every_package_has_the_ament_python_layout():
    for pkg in PACKAGES:
        root = ROOT / 'src' / pkg
        for rel in (
            'package.xml',
            'setup.py',
            'setup.cfg',
            f'resource/{pkg}',
            f'{pkg}/__init__.py',
        ):
            assert (root / rel).is_file(), f'{pkg}: missing {rel}'
        cfg = (root / 'setup.cfg').read_text()
        assert f'$base/lib/{pkg}' in cfg, f'{pkg}: setup.cfg must install scripts to lib/{pkg}'
