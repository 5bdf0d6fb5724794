"""The report's metrics on synthetic logs with known errors (real rclpy messages, CDR from
``serialize_message``, written by the LogWriter), its fallbacks for missing data, the table, the
figure and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from numpy.testing import assert_allclose
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.rotations import exp_so3, matrix_to_quaternion
from hexapod_sim import report
from hexapod_sim.mcap_log import LogWriter

NS = 1_000_000_000
T0 = 50 * NS
N = 400  # references at 1 kHz
N_TRUTH = 390  # the last 10 references have no truth sample at their stamp
TYPES = {
    'platform/reference_safe': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    'platform/reference': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    'platform/pose_truth': 'geometry_msgs/msg/PoseStamped',
    'legs/effort_command': 'sensor_msgs/msg/JointState',
    'legs/joint_states': 'sensor_msgs/msg/JointState',
    'observer/status': 'diagnostic_msgs/msg/DiagnosticStatus',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
# Injected errors: |e_p| alternates 10 and 30 µm (RMS sqrt(5e-10) m), the rotation error
# alternates 1e-4 and 2e-4 rad (RMS sqrt(2.5e-8) rad), each about a random axis.
POS_RMS, POS_MAX = math.sqrt(5e-10), 30e-6
ROT_RMS, ROT_MAX = math.sqrt(2.5e-8), 2e-4
F_CMD_MAX, F_APPLIED_MAX = 812.5, 640.25
PLANT = {
    'latency_p50_us': 123.5,
    'latency_p99_us': 456.25,
    'deadline_misses': 7,
    'ticks': 400,
    'misses_outside_stalls': 2,
}


def _unit(rng, n=3):
    v = rng.standard_normal(n)
    return v / np.linalg.norm(v)


def synthetic_messages(
    namespace: str = 'hexapod', reference: str = 'platform/reference_safe', seed=0
):
    """(topic, message, log_time_ns) with the errors above; log times deliberately out of step
    with the stamps (references logged 3-5 ms late, in shuffled order), so matching by log time
    would give wrong errors."""
    rng = np.random.default_rng(seed)
    ns = namespace.strip('/')

    def topic(rel):
        return rel if rel.startswith('/') else (f'/{ns}/{rel}' if ns else f'/{rel}')

    out = []
    for k in range(N):
        stamp = T0 + k * 1_000_000
        p_ref = np.array([0.05 * math.cos(k / 50), 0.05 * math.sin(k / 50), 0.6])
        R_ref = exp_so3(0.2 * _unit(rng))
        msg = cv.reference_to_msg(stamp, p_ref, R_ref, np.zeros(6), np.zeros(6))
        out.append((topic(reference), msg, stamp + int(rng.integers(3_000_000, 5_000_000))))
        if k < N_TRUTH:
            a = 10e-6 if k % 2 == 0 else 30e-6
            b = 1e-4 if k % 2 == 0 else 2e-4
            p = p_ref + a * _unit(rng)
            R = R_ref @ exp_so3(b * _unit(rng))
            out.append(
                (topic('platform/pose_truth'), cv.pose_stamped(p, R, stamp), stamp + 100_000)
            )
    for k in range(N, N + 5):  # truth with no reference at its stamp
        out.append(
            (
                topic('platform/pose_truth'),
                cv.pose_stamped(np.zeros(3), np.eye(3), T0 + k * 1_000_000),
                T0 + k * 1_000_000,
            )
        )
    for k in range(N):
        stamp = T0 + k * 1_000_000
        cmd = 500 * (2 * rng.random(6) - 1)
        applied = 400 * (2 * rng.random(6) - 1)
        if k == 123:
            cmd[4] = -F_CMD_MAX
        if k == 321:
            applied[1] = F_APPLIED_MAX
        e = JointState(name=[f'leg_{i}' for i in range(6, 0, -1)])  # any order, by name
        e.header.stamp.sec, e.header.stamp.nanosec = divmod(stamp, NS)
        e.effort = cmd[::-1].tolist()
        out.append((topic('legs/effort_command'), e, stamp + 400_000))
        js = cv.joint_state(stamp, 0.6 + np.zeros(6), np.zeros(6), applied)
        out.append((topic('legs/joint_states'), js, stamp + 50_000))
        status = cv.diagnostic_status(
            'dk_observer',
            'OK',
            'converged',
            {
                'iterations': (2, 3, 3, 4)[k % 4],
                'residual': 3.5e-10 if k == 77 else 1e-12,
                'converged': True,
            },
        )
        out.append((topic('observer/status'), status, stamp + 300_000))
    for k, values in (
        (100, {**PLANT, 'latency_p50_us': 99.0, 'deadline_misses': 1}),
        (399, PLANT),
    ):
        arr = DiagnosticArray(
            status=[
                cv.diagnostic_status('plant', 'OK', 'running', values),
                cv.diagnostic_status('other', 'OK', 'fine', {'x': 1.0}),
            ]
        )
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(T0 + k * 1_000_000, NS)
        out.append(('/diagnostics', arr, T0 + k * 1_000_000 + 1))
    order = rng.permutation(len(out))  # write order independent of stamps
    return [out[i] for i in order]


def write(path, messages):
    with LogWriter(path) as w:
        for topic, msg, t in messages:
            if w.channel_id(topic) is None:
                type_name = {
                    PoseStamped: 'geometry_msgs/msg/PoseStamped',
                    MultiDOFJointTrajectory: 'trajectory_msgs/msg/MultiDOFJointTrajectory',
                    JointState: 'sensor_msgs/msg/JointState',
                    DiagnosticArray: 'diagnostic_msgs/msg/DiagnosticArray',
                }.get(type(msg), 'diagnostic_msgs/msg/DiagnosticStatus')
                w.add_channel(topic, type_name)
            w.write(topic, t, serialize_message(msg))
    return path


@pytest.fixture(scope='module')
def log(tmp_path_factory):
    return write(tmp_path_factory.mktemp('report') / 'run.mcap', synthetic_messages())


def test_metrics_of_a_log_with_known_errors(log):
    m = report.compute_metrics(log)
    assert m['reference_topic'] == '/hexapod/platform/reference_safe'
    assert m['tracking_samples'] == N_TRUTH and m['tracking_unmatched'] == N - N_TRUTH
    assert_allclose(m['position_error_rms_m'], POS_RMS, rtol=1e-6)
    assert_allclose(m['position_error_max_m'], POS_MAX, rtol=1e-6)
    assert_allclose(m['orientation_error_rms_rad'], ROT_RMS, rtol=1e-6)
    assert_allclose(m['orientation_error_max_rad'], ROT_MAX, rtol=1e-6)
    assert m['leg_force_command_max_n'] == F_CMD_MAX
    assert m['leg_force_applied_max_n'] == F_APPLIED_MAX
    assert m['dk_iterations_mean'] == 3.0 and m['dk_iterations_max'] == 4.0
    assert m['dk_residual_max'] == 3.5e-10
    for key, value in PLANT.items():  # the last plant status, not the earlier one
        assert m[key] == value, key
    assert m['deadline_miss_rate'] == 7 / 400
    assert not m['truncated']


def test_series_are_in_leg_order_and_matched_by_stamp(log):
    s = report.read_series(log)
    i = int(np.argmax(np.abs(s.command.f).max(axis=1)))
    assert s.command.f[i, 4] == -F_CMD_MAX  # leg_5, although the message lists leg_6 first
    err = report.tracking_error(s.reference, s.truth)
    assert np.all(np.diff(np.sort(err.t_ns)) > 0)
    k = (err.t_ns - T0) // 1_000_000
    assert_allclose(err.position, np.where(k % 2 == 0, 10e-6, 30e-6), rtol=1e-6)
    assert_allclose(err.orientation, np.where(k % 2 == 0, 1e-4, 2e-4), rtol=1e-6)


def test_quaternion_angle_is_accurate_for_tiny_and_large_angles():
    rng = np.random.default_rng(5)
    axes = np.array([_unit(rng) for _ in range(6)])
    angles = np.array([1e-9, 1e-6, 1e-3, 1.0, 3.0, math.pi - 1e-6])
    Ra = [exp_so3(0.3 * _unit(rng)) for _ in range(6)]
    qa = np.array([matrix_to_quaternion(R) for R in Ra])
    qb = np.array(
        [
            matrix_to_quaternion(R @ exp_so3(a * ax))
            for R, a, ax in zip(Ra, angles, axes, strict=True)
        ]
    )
    assert_allclose(report.quaternion_angle(qa, qb), angles, rtol=1e-6)
    assert_allclose(report.quaternion_angle(qa, -qb), angles, rtol=1e-6)  # q and -q: same rotation


def test_reference_falls_back_and_namespaces_are_honoured(tmp_path):
    path = write(
        tmp_path / 'rig2.mcap', synthetic_messages('rig2', reference='platform/reference')
    )
    m = report.compute_metrics(path, namespace='rig2')
    assert m['reference_topic'] == '/rig2/platform/reference'
    assert_allclose(m['position_error_rms_m'], POS_RMS, rtol=1e-6)
    wrong = report.compute_metrics(path)  # default namespace: nothing of this run
    assert wrong['tracking_samples'] == 0 and wrong['position_error_rms_m'] is None
    assert wrong['latency_p99_us'] == PLANT['latency_p99_us']  # /diagnostics is global


def test_absent_data_is_none_and_na(tmp_path):
    only_truth = [(t, msg, lt) for t, msg, lt in synthetic_messages() if t.endswith('pose_truth')]
    path = write(tmp_path / 'truth.mcap', only_truth)
    m = report.compute_metrics(path)
    for key in (
        'position_error_rms_m',
        'leg_force_command_max_n',
        'dk_iterations_mean',
        'latency_p50_us',
        'deadline_miss_rate',
    ):
        assert m[key] is None, key
    table = report.format_table(m)
    assert 'position error RMS' in table and table.count('n/a') == len(report.TABLE_ROWS) - 1
    png = report.plot(report.read_series(path), tmp_path / 'truth.png')
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_cli_prints_the_table_and_writes_png_and_json(log, tmp_path, capsys):
    png, js = tmp_path / 'fig.png', tmp_path / 'out' / 'metrics.json'
    assert report.main([str(log), '--png', str(png), '--json', str(js)]) == 0
    out = capsys.readouterr().out
    assert 'position error RMS' in out and f'{POS_RMS:.3e}' in out
    assert 'deadline miss rate' in out and '1.7500%' in out
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 800
    saved = json.loads(js.read_text())
    assert saved == json.loads(json.dumps(report.compute_metrics(log)))
    assert report.main([str(log), '--no-png']) == 0
    assert not log.with_suffix('.png').exists()


def test_cli_bad_file_exits_2(tmp_path, capsys):
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'nope')
    assert report.main([str(bad)]) == 2
    assert f'report: error: {bad}: not an MCAP file' in capsys.readouterr().err


def test_truncated_log_is_reported_as_such(log, tmp_path, capsys):
    cut = tmp_path / 'cut.mcap'
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) - 200])  # only the summary lost: every message is there
    assert report.main([str(cut), '--no-png']) == 0
    captured = capsys.readouterr()
    assert 'TRUNCATED' in captured.out and 'summary missing' in captured.err
    series = report.read_series(cut)
    assert any('summary missing' in w for w in series.warnings)
    m = report.metrics_from_series(series)
    assert m['truncated'] and m['tracking_samples'] == N_TRUTH
