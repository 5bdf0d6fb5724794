"""The ``assembly_modes`` console script: poses of every real solution, the complex count, JSON
for other tools, one-line errors with exit code 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hexapod_kinematics.assembly_modes_cli import main
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import quaternion_to_matrix

CONFIG = Path(__file__).resolve().parents[3] / 'config'
TSSM_LENGTHS = ('0.21740868', '0.21745106', '0.23805404', '0.21821620', '0.21959675', '0.23930495')


def _json(capsys, *argv):
    code = main([*argv, '--json'])
    out = capsys.readouterr()
    return code, json.loads(out.out), out.err


def test_tssm_preset_prints_the_16_modes_as_poses(capsys):
    code = main(['--preset', 'merlet_tssm'])
    out = capsys.readouterr().out
    assert code == 0
    assert 'finite complex solutions: 16 (16 real)' in out
    assert '24 at infinity' in out and 'time:' in out
    rows = [line for line in out.splitlines() if line[:3].strip().isdigit()]
    assert len(rows) == 16
    # the nominal pose (0, 0, 0.2) is a row: position, then a unit quaternion, residual, sign
    values = [float(x) for x in rows[0].split()[1:9]]
    np.testing.assert_allclose(values[:3], [0.0, 0.0, 0.2], atol=1e-6)
    assert abs(np.linalg.norm(values[3:7]) - 1.0) < 1e-5


def test_json_contract_and_poses_reproduce_the_lengths(capsys):
    code, data, _ = _json(capsys, '--preset', 'merlet_tssm', '--lengths', *TSSM_LENGTHS)
    assert code == 0
    assert data['finite_solutions'] == 16 and data['real_solutions'] == 16 == len(data['modes'])
    assert data['paths'] == 40 and data['failed'] == 0 and data['certified']
    assert data['seconds'] > 0 and data['start_system_seconds'] > 0
    g = load_preset('merlet_tssm').geometry
    for m in data['modes']:
        R = quaternion_to_matrix(np.array(m['quaternion_xyzw']))
        rho = leg_lengths(g, np.array(m['position']), R)
        np.testing.assert_allclose(rho, [float(x) for x in TSSM_LENGTHS], atol=1e-9)
        assert m['residual'] <= 1e-10 and m['assembly_mode_sign'] in (-1, 1)


def test_params_file_ros_style_and_preset_file(capsys, tmp_path):
    code, data, _ = _json(capsys, '--params-file', str(CONFIG / 'hexapod.yaml'))
    assert code == 0 and data['robot'].startswith('inria_left_hand')
    assert data['finite_solutions'] == 28 and data['real_solutions'] == 16
    # a ROS params file overriding the preset's geometry (nested keys are dotted names too)
    tssm = load_preset('merlet_tssm').geometry
    base = tssm.base_points * 1.1 + [0.0, 0.0, 0.01]
    params = {
        '/**': {
            'ros__parameters': {
                'robot.preset': 'merlet_tssm',
                'geometry': {'base_points': base.ravel().tolist()},
            }
        }
    }
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(params))
    p, R = tssm.home_position, tssm.home_rotation
    rho = np.linalg.norm(p + tssm.platform_points @ R.T - base, axis=1)
    code, data, _ = _json(capsys, '--params-file', str(path), '--lengths', *map(str, rho))
    assert code == 0 and data['robot'] == 'merlet_tssm (params.yaml)'
    assert min(np.max(np.abs(np.array(m['position']) - p)) for m in data['modes']) < 1e-9
    code, data, _ = _json(capsys, '--params-file', str(CONFIG / 'robots' / 'merlet_tssm.yaml'))
    assert code == 0 and data['real_solutions'] == 16


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (['--preset', 'no_such_robot'], 'not found'),
        (['--preset', 'merlet_tssm', '--lengths', '0.2', '0.2'], 'expected 6 values, got 2'),
        (['--preset', 'merlet_tssm', '--lengths', *TSSM_LENGTHS[:5], 'nan'], 'leg_6 must be'),
        (['--preset', 'merlet_tssm', '--lengths', *TSSM_LENGTHS[:5], '-0.2'], 'leg_6 must be'),
        (['--preset', 'merlet_tssm', '--lengths', 'x', *TSSM_LENGTHS[1:]], 'not a number'),
        (['--params-file', '/nonexistent/params.yaml'], 'params-file'),
        (['--preset', 'merlet_tssm', '--max-runs', '0'], 'max-runs'),
        ([], 'one of the arguments'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors (usage line, then the message)
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and 'Traceback' not in err
    assert err.strip().splitlines()[-1].startswith('assembly_modes: error:')


def test_params_file_that_is_neither_preset_nor_params(capsys, tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('just: [1, 2]\n')
    assert main(['--params-file', str(path)]) == 2
    assert 'neither a preset' in capsys.readouterr().err


def test_console_script_is_installed_and_exits_2_on_bad_input():
    exe = Path(sys.prefix) / 'bin' / 'assembly_modes'
    out = subprocess.run(
        [str(exe), '--preset', 'merlet_tssm', '--lengths', '1', '2', '3'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.strip() == 'assembly_modes: error: --lengths: expected 6 values, got 3'
