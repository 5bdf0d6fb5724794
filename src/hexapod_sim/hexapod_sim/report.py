"""``report``: a metrics table and a figure of tracking error and leg forces for any hexapod log.

    report run.mcap [--png out.png | --no-png] [--json out.json] [--namespace hexapod]
                    [--markers scene.png [--markers-at T,T,...]]

Reads the log with :class:`hexapod_sim.mcap_log.LogReader` and decodes with mcap_ros2's
DecoderFactory from the log's own schemas (no ROS import). Topics are relative to the namespace
(default ``hexapod``: ``/hexapod/platform/pose_truth``, ...); ``/diagnostics`` is global.

Metrics (:func:`compute_metrics` returns them as a dict; absent data gives None, "n/a" in the
table):

- Tracking error: the reference pose of ``platform/reference_safe`` (or ``platform/reference``
  when the log has no reference_safe; a one-point MultiDOFJointTrajectory whose
  ``points[0].transforms[0]`` is the reference at ``header.stamp``) against the plant's
  ``platform/pose_truth`` (PoseStamped) with the same header stamp (matched by stamp, not by log
  time). Position error |p_truth - p_ref| (m); orientation error the angle of
  R_ref^T R_truth (rad), from the quaternion q_ref^* q_truth as 2 atan2(|v|, |w|) (accurate for
  small angles, unlike 2 acos w). RMS and max over the matched samples.
- Leg forces: max |effort| of ``legs/effort_command`` (commanded) and of ``legs/joint_states``
  (applied by the plant), N.
- Direct kinematics: mean/max ``iterations`` and max ``residual`` from ``observer/status``
  (DiagnosticStatus values); the certificate (Merlet §4.6.1.3): the solves it covered
  (Σ ``window_solves``), how many it refused (Σ ``window_uncertified``, plus a start that could
  not be certified) and its smallest margin (min ``window_certificate_margin_min``, m).
- Loop timing: the last plant status on ``/diagnostics`` that carries ``latency_p50_us``:
  ``latency_p50_us``, ``latency_p99_us``, ``deadline_misses``, ``ticks``,
  ``misses_outside_stalls``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_kinematics.progress import Progress
from hexapod_sim.mcap_log import LogError, LogReader, LogTruncatedWarning, decoded_messages

LEG_NAMES = tuple(f'leg_{i}' for i in range(1, 7))
PLANT_STATUS_KEYS = (
    'latency_p50_us',
    'latency_p99_us',
    'deadline_misses',
    'ticks',
    'misses_outside_stalls',
)


def topic_name(namespace: str, relative: str) -> str:
    """``('hexapod', 'platform/pose_truth')`` -> ``'/hexapod/platform/pose_truth'``."""
    ns = namespace.strip('/')
    return f'/{ns}/{relative}' if ns else f'/{relative}'


def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass
class PoseSeries:
    """Poses by header stamp: ``t_ns`` (N,) int, ``p`` (N, 3) m, ``q`` (N, 4) (x, y, z, w)."""

    t_ns: np.ndarray
    p: np.ndarray
    q: np.ndarray

    @staticmethod
    def empty() -> PoseSeries:
        return PoseSeries(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))


@dataclass
class ForceSeries:
    """Leg forces by header stamp: ``t_ns`` (N,) int, ``f`` (N, 6) N in leg_1..leg_6 order."""

    t_ns: np.ndarray
    f: np.ndarray

    @staticmethod
    def empty() -> ForceSeries:
        return ForceSeries(np.zeros(0, np.int64), np.zeros((0, 6)))


@dataclass
class RunSeries:
    """What the report reads from a log (all times integer ns)."""

    path: str
    namespace: str
    duration_s: float
    message_count: int
    truncated: bool
    reference_topic: str | None
    reference: PoseSeries
    truth: PoseSeries
    command: ForceSeries
    applied: ForceSeries
    dk_iterations: np.ndarray  # (M,) float
    dk_residual: np.ndarray  # (M,) float
    dk_solves: int | None  # Σ window_solves (None: no observer/status with it)
    dk_uncertified: int | None  # estimates the certificate refused
    dk_margin_min: float | None  # m, the certificate's smallest margin
    plant_status: dict[str, str] | None
    warnings: list[str] = field(default_factory=list)


def _poses(messages, trajectory: bool) -> PoseSeries:
    t, p, q = [], [], []
    for _, msg in messages:
        if trajectory:
            if not msg.points or not msg.points[0].transforms:
                continue
            tf = msg.points[0].transforms[0]
            pos, rot = tf.translation, tf.rotation
        else:
            pos, rot = msg.pose.position, msg.pose.orientation
        t.append(_stamp(msg.header))
        p.append((pos.x, pos.y, pos.z))
        q.append((rot.x, rot.y, rot.z, rot.w))
    if not t:
        return PoseSeries.empty()
    order = np.argsort(np.asarray(t, np.int64), kind='stable')  # by stamp, not log time
    return PoseSeries(
        np.asarray(t, np.int64)[order], np.asarray(p, float)[order], np.asarray(q, float)[order]
    )


def _forces(messages) -> ForceSeries:
    t, f = [], []
    for _, msg in messages:
        effort = list(msg.effort)
        if not effort:
            continue
        names = list(msg.name)
        if len(names) == len(effort) and set(LEG_NAMES) <= set(names):
            effort = [effort[names.index(n)] for n in LEG_NAMES]
        if len(effort) != 6:
            continue
        t.append(_stamp(msg.header))
        f.append(effort)
    if not t:
        return ForceSeries.empty()
    order = np.argsort(np.asarray(t, np.int64), kind='stable')
    return ForceSeries(np.asarray(t, np.int64)[order], np.asarray(f, float)[order])


def _number(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def read_series(path: str | Path, namespace: str = 'hexapod', progress: bool = False) -> RunSeries:
    """Decode the topics the report needs from the log at ``path`` (``progress``: show it on
    stderr, ``hexapod_kinematics.progress``)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', LogTruncatedWarning)
        warnings.simplefilter('always', UserWarning)
        reader = LogReader(path)
    with reader:
        topics = reader.topics
        ref_topic = None
        for rel in ('platform/reference_safe', 'platform/reference'):
            name = topic_name(namespace, rel)
            if name in topics and topics[name].message_count:
                ref_topic = name
                break
        truth_topic = topic_name(namespace, 'platform/pose_truth')
        cmd_topic = topic_name(namespace, 'legs/effort_command')
        js_topic = topic_name(namespace, 'legs/joint_states')
        obs_topic = topic_name(namespace, 'observer/status')
        read = [t for t in (ref_topic, truth_topic, cmd_topic, js_topic, obs_topic) if t]
        read.append('/diagnostics')
        total = sum(topics[t].message_count for t in read if t in topics)
        meter = Progress('report', total, 'messages decoded', enabled=progress)

        def decoded(topic: str):
            return meter.track(decoded_messages(reader, topic), detail=topic)

        reference = _poses(decoded(ref_topic), True) if ref_topic else PoseSeries.empty()
        truth = (
            _poses(decoded(truth_topic), False) if truth_topic in topics else PoseSeries.empty()
        )
        command = _forces(decoded(cmd_topic)) if cmd_topic in topics else ForceSeries.empty()
        applied = _forces(decoded(js_topic)) if js_topic in topics else ForceSeries.empty()
        iterations, residual = [], []
        solves = uncertified = None
        margin = math.inf
        if obs_topic in topics:
            for _, st in decoded(obs_topic):
                values = {kv.key: kv.value for kv in st.values}
                if 'iterations' in values:
                    iterations.append(_number(values['iterations']))
                if 'residual' in values:
                    residual.append(_number(values['residual']))
                if 'window_uncertified' in values:
                    solves = (solves or 0) + int(_number(values.get('window_solves', '0')))
                    refused = int(_number(values['window_uncertified']))
                    if values.get('certificate') == 'no_start':
                        refused += 1
                    uncertified = (uncertified or 0) + refused
                    m = _number(values.get('window_certificate_margin_min', 'nan'))
                    if math.isfinite(m):
                        margin = min(margin, m)
        plant_status = None
        if '/diagnostics' in topics:
            for _, arr in decoded('/diagnostics'):
                for st in arr.status:
                    values = {kv.key: kv.value for kv in st.values}
                    if 'latency_p50_us' in values:
                        plant_status = values
        meter.close()
        return RunSeries(
            path=str(path),
            namespace=namespace,
            duration_s=reader.duration_ns / 1e9,
            message_count=reader.message_count,
            truncated=reader.truncated,
            reference_topic=ref_topic,
            reference=reference,
            truth=truth,
            command=command,
            applied=applied,
            dk_iterations=np.asarray(iterations, float),
            dk_residual=np.asarray(residual, float),
            dk_solves=solves,
            dk_uncertified=uncertified,
            dk_margin_min=margin if math.isfinite(margin) else None,
            plant_status=plant_status,
            warnings=[str(w.message) for w in caught],
        )


def quaternion_angle(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation from a to b, i.e. of R_a^T R_b, for (N, 4) (x, y, z, w)
    quaternions (normalised here): 2 atan2(|v|, |w|) of q_a^* q_b, in [0, pi]."""
    a = q_a / np.linalg.norm(q_a, axis=1, keepdims=True)
    b = q_b / np.linalg.norm(q_b, axis=1, keepdims=True)
    av, aw = -a[:, :3], a[:, 3]  # conjugate of a
    bv, bw = b[:, :3], b[:, 3]
    w = aw * bw - np.sum(av * bv, axis=1)
    v = aw[:, None] * bv + bw[:, None] * av + np.cross(av, bv)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


@dataclass
class TrackingError:
    """Errors at the matched stamps: ``t_ns`` (K,), ``position`` (K,) m, ``orientation`` (K,)
    rad; ``unmatched`` reference samples without a truth sample at the same stamp."""

    t_ns: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    unmatched: int


def tracking_error(reference: PoseSeries, truth: PoseSeries) -> TrackingError:
    """Match reference and truth samples by identical header stamp; errors at the matches."""
    if len(reference.t_ns) == 0 or len(truth.t_ns) == 0:
        z = np.zeros(0)
        return TrackingError(np.zeros(0, np.int64), z, z, len(reference.t_ns))
    order = np.argsort(truth.t_ns, kind='stable')
    tt = truth.t_ns[order]
    idx = np.clip(np.searchsorted(tt, reference.t_ns), 0, len(tt) - 1)
    match = tt[idx] == reference.t_ns
    ti = order[idx[match]]
    dp = truth.p[ti] - reference.p[match]
    return TrackingError(
        t_ns=reference.t_ns[match],
        position=np.linalg.norm(dp, axis=1),
        orientation=quaternion_angle(reference.q[match], truth.q[ti]),
        unmatched=int(np.count_nonzero(~match)),
    )


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if len(x) else None


def _max(x: np.ndarray) -> float | None:
    return float(np.max(x)) if len(x) else None


def _status_number(status: dict[str, str] | None, key: str) -> float | int | None:
    if not status or key not in status:
        return None
    v = _number(status[key])
    if math.isnan(v):
        return None
    return (
        int(v)
        if v.is_integer() and key in ('deadline_misses', 'ticks', 'misses_outside_stalls')
        else v
    )


def metrics_from_series(series: RunSeries) -> dict[str, Any]:
    """The metrics dict of a decoded run (keys and units in the module docstring)."""
    err = tracking_error(series.reference, series.truth)
    it = series.dk_iterations[np.isfinite(series.dk_iterations)]
    res = series.dk_residual[np.isfinite(series.dk_residual)]
    st = series.plant_status
    ticks = _status_number(st, 'ticks')
    misses = _status_number(st, 'deadline_misses')
    return {
        'file': series.path,
        'namespace': series.namespace,
        'duration_s': series.duration_s,
        'message_count': series.message_count,
        'truncated': series.truncated,
        'reference_topic': series.reference_topic,
        'tracking_samples': len(err.t_ns),
        'tracking_unmatched': err.unmatched,
        'position_error_rms_m': _rms(err.position),
        'position_error_max_m': _max(err.position),
        'orientation_error_rms_rad': _rms(err.orientation),
        'orientation_error_max_rad': _max(err.orientation),
        'leg_force_command_max_n': _max(np.abs(series.command.f).ravel()),
        'leg_force_applied_max_n': _max(np.abs(series.applied.f).ravel()),
        'dk_iterations_mean': float(np.mean(it)) if len(it) else None,
        'dk_iterations_max': _max(it),
        'dk_residual_max': _max(res),
        'dk_solves': series.dk_solves,
        'dk_uncertified': series.dk_uncertified,
        'dk_certificate_margin_min_m': series.dk_margin_min,
        'latency_p50_us': _status_number(st, 'latency_p50_us'),
        'latency_p99_us': _status_number(st, 'latency_p99_us'),
        'deadline_misses': misses,
        'ticks': ticks,
        'deadline_miss_rate': (misses / ticks) if misses is not None and ticks else None,
        'misses_outside_stalls': _status_number(st, 'misses_outside_stalls'),
    }


def compute_metrics(path: str | Path, namespace: str = 'hexapod') -> dict[str, Any]:
    """Read the log at ``path`` and return its metrics dict (see the module docstring).

    Raises LogError for an unusable file; a truncated one is reported with ``truncated`` True.
    """
    return metrics_from_series(read_series(path, namespace))


# label, key, unit, format
TABLE_ROWS = (
    ('position error RMS', 'position_error_rms_m', 'm', '.3e'),
    ('position error max', 'position_error_max_m', 'm', '.3e'),
    ('orientation error RMS', 'orientation_error_rms_rad', 'rad', '.3e'),
    ('orientation error max', 'orientation_error_max_rad', 'rad', '.3e'),
    ('tracking samples (matched by stamp)', 'tracking_samples', '', 'd'),
    ('max |leg force| commanded', 'leg_force_command_max_n', 'N', '.2f'),
    ('max |leg force| applied', 'leg_force_applied_max_n', 'N', '.2f'),
    ('DK iterations mean', 'dk_iterations_mean', '', '.2f'),
    ('DK iterations max', 'dk_iterations_max', '', '.0f'),
    ('DK residual max', 'dk_residual_max', '', '.3e'),
    ('DK estimates refused by the certificate', 'dk_uncertified', '', 'd'),
    ('DK certificate margin min', 'dk_certificate_margin_min_m', 'm', '.3e'),
    ('loop latency p50', 'latency_p50_us', 'us', '.1f'),
    ('loop latency p99', 'latency_p99_us', 'us', '.1f'),
    ('deadline misses', 'deadline_misses', '', 'd'),
    ('ticks', 'ticks', '', 'd'),
    ('deadline miss rate', 'deadline_miss_rate', '', '.4%'),
    ('misses outside VM stalls', 'misses_outside_stalls', '', 'd'),
)


def _describe_log(metrics: dict[str, Any]) -> str:
    return (
        f'{metrics["file"]}  ({metrics["duration_s"]:.3f} s, {metrics["message_count"]} messages'
        + (', TRUNCATED' if metrics['truncated'] else '')
        + f'; reference: {metrics["reference_topic"] or "none"})'
    )


def _cell(value, fmt: str) -> str:
    if value is None:
        return 'n/a'
    return f'{int(value)}' if fmt == 'd' else format(value, fmt)


def format_columns(columns: dict[str, dict[str, Any]]) -> str:
    """Several runs' metrics side by side, one column per ``{name: metrics}`` ("n/a" if absent)."""
    names = list(columns)
    lines = [f'{name}: {_describe_log(m)}' for name, m in columns.items()]
    width = max(len(r[0]) for r in TABLE_ROWS)
    col = max(14, *(len(n) for n in names))
    lines.append(f'{"metric":<{width}}  ' + '  '.join(f'{n:>{col}}' for n in names) + '  unit')
    lines.append(f'{"-" * width}  ' + '  '.join('-' * col for _ in names) + '  ----')
    for label, key, unit, fmt in TABLE_ROWS:
        cells = '  '.join(f'{_cell(columns[n].get(key), fmt):>{col}}' for n in names)
        lines.append(f'{label:<{width}}  {cells}  {unit}'.rstrip())
    return '\n'.join(lines)


def format_table(metrics: dict[str, Any]) -> str:
    """One run's metrics as an aligned text table ("n/a" for absent values)."""
    return format_columns({'value': metrics}).replace('value: ', 'log: ', 1)


def _scale(max_value: float | None, units: Sequence[tuple[float, str]]) -> tuple[float, str]:
    for factor, name in units:
        if max_value is None or max_value * factor < 1000:
            return factor, name
    return units[-1]


def _summary(metrics: dict[str, Any], key: str, factor: float, unit: str) -> str:
    """': RMS x unit, max y unit' for a subplot title ('' without data)."""
    si = 'm' if key.startswith('position') else 'rad'
    rms, mx = metrics.get(f'{key}_rms_{si}'), metrics.get(f'{key}_max_{si}')
    if rms is None or mx is None:
        return ''
    return f':  RMS {rms * factor:.3g} {unit}, max {mx * factor:.3g} {unit}'


def plot(series: RunSeries, path: str | Path, metrics: dict[str, Any] | None = None) -> Path:
    """Write a PNG: position error, orientation error, leg forces (commanded solid, applied
    dotted) against header-stamp time. Uses matplotlib's Agg backend."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    metrics = metrics or metrics_from_series(series)
    err = tracking_error(series.reference, series.truth)
    starts = [
        s.t_ns[0]
        for s in (series.truth, series.reference, series.command, series.applied)
        if len(s.t_ns)
    ]
    t0 = min(starts) if starts else 0
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    ax = axes[0]
    f, unit = _scale(metrics['position_error_max_m'], ((1e6, 'µm'), (1e3, 'mm'), (1.0, 'm')))
    if len(err.t_ns):
        ax.plot((err.t_ns - t0) / 1e9, err.position * f, lw=0.8)
    ax.set_ylabel(f'position error [{unit}]')
    ax.set_title(Path(series.path).name + _summary(metrics, 'position_error', f, unit))
    ax.grid(True, alpha=0.3)
    ax = axes[1]
    f, unit = _scale(
        metrics['orientation_error_max_rad'], ((1e6, 'µrad'), (1e3, 'mrad'), (1.0, 'rad'))
    )
    if len(err.t_ns):
        ax.plot((err.t_ns - t0) / 1e9, err.orientation * f, lw=0.8, color='tab:orange')
    ax.set_ylabel(f'orientation error [{unit}]')
    ax.set_title(_summary(metrics, 'orientation_error', f, unit).strip(': '), fontsize='medium')
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for i in range(6):
        c = colors[i % len(colors)]
        if len(series.command.t_ns):
            ax.plot(
                (series.command.t_ns - t0) / 1e9,
                series.command.f[:, i],
                lw=0.8,
                color=c,
                label=LEG_NAMES[i],
            )
        if len(series.applied.t_ns):
            ax.plot(
                (series.applied.t_ns - t0) / 1e9, series.applied.f[:, i], lw=0.8, ls=':', color=c
            )
    ax.set_ylabel('leg force [N] (cmd —, applied ···)')
    ax.set_xlabel('time [s] (header stamps from the first sample)')
    ax.grid(True, alpha=0.3)
    if len(series.command.t_ns):
        ax.legend(ncol=6, fontsize='small', loc='upper right')
    for a, present in zip(
        axes,
        (len(err.t_ns), len(err.t_ns), len(series.command.t_ns) + len(series.applied.t_ns)),
        strict=True,
    ):
        if not present:
            a.text(0.5, 0.5, 'no data in the log', transform=a.transAxes, ha='center', va='center')
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``report``: exit 0, or 2 when the log cannot be read."""
    p = argparse.ArgumentParser(prog='report', description='Metrics table and figure of a log.')
    p.add_argument('file', help='the .mcap log')
    p.add_argument('--png', help='figure path (default: the log path with .png)')
    p.add_argument('--no-png', action='store_true', help='do not write a figure')
    p.add_argument('--json', help='also write the metrics as JSON here')
    p.add_argument('--namespace', default='hexapod', help="topic namespace ('' for none)")
    p.add_argument(
        '--markers', help='also draw visualization/markers (the 3D scene) into this PNG'
    )
    p.add_argument(
        '--markers-at', default=None, help='comma-separated times, s from the log start'
    )
    opts = p.parse_args(sys.argv[1:] if args is None else list(args))
    try:
        series = read_series(opts.file, opts.namespace, progress=True)
    except LogError as exc:
        print(f'report: error: {exc}', file=sys.stderr)
        return 2
    for w in series.warnings:
        print(f'report: warning: {w}', file=sys.stderr)
    metrics = metrics_from_series(series)
    print(format_table(metrics))
    if not opts.no_png:
        out = plot(series, opts.png or Path(opts.file).with_suffix('.png'), metrics)
        print(f'figure: {out}')
    if opts.markers:
        from hexapod_sim import scene

        try:
            times = [float(t) for t in opts.markers_at.split(',')] if opts.markers_at else None
            print(f'scene: {scene.render(opts.file, opts.markers, times, opts.namespace)}')
        except (ValueError, LogError) as exc:
            print(f'report: error: --markers: {exc}', file=sys.stderr)
            return 2
    if opts.json:
        Path(opts.json).parent.mkdir(parents=True, exist_ok=True)
        Path(opts.json).write_text(json.dumps(metrics, indent=2) + '\n')
        print(f'metrics: {opts.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
