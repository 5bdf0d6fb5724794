"""Static calibration poses from a log: leg readings (``legs/joint_states``) and tracker poses
(``platform/pose_measured``) matched by header stamp, averaged over each rest of the platform.

A tick is static when every measured leg rate is below ``rate_threshold`` (m/s; the rates of
``legs/joint_states``, or differences of its positions when it has none). A rest is a run of
consecutive static ticks (no gap in the stamps); its first ``settle`` seconds are dropped (the
last of the motion decaying) and the rest, if it holds at least ``min_samples`` tracker samples
at its ticks, is one pose: the mean of the leg readings over its ticks and the mean of the
tracker samples at its ticks (positions averaged; orientations by the chordal mean, the
rotation nearest to the mean matrix). A tracker sample says whether it measured orientation by
its covariance (``hexapod_sim.sensors.orientation_measured``): a pose has an orientation only if
all its samples do.

Nothing here imports ROS: the log is read with ``hexapod_sim.mcap_log`` and decoded from its own
schemas by mcap_ros2.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from hexapod_kinematics.geometry import LEG_NAMES, N_LEGS
from hexapod_kinematics.progress import Progress
from hexapod_sim.calibration.identification import CalibrationError, PoseSet
from hexapod_sim.mcap_log import LogError, LogReader, decoded_messages
from hexapod_sim.sensors import orientation_measured

JOINT_STATES = 'legs/joint_states'
POSE_MEASURED = 'platform/pose_measured'


def topic_name(namespace: str, relative: str) -> str:
    ns = namespace.strip('/')
    return f'/{ns}/{relative}' if ns else f'/{relative}'


@dataclasses.dataclass(frozen=True)
class StaticPose:
    """One rest: [t_start_ns, t_end_ns] of the averaged part, its tick count and tracker samples,
    and the spread (standard deviation) of the tracker positions over it (m)."""

    t_start_ns: int
    t_end_ns: int
    ticks: int
    samples: int
    position_spread: float


@dataclasses.dataclass(frozen=True)
class StaticPoses:
    """``poses`` (a ``PoseSet``) and one ``StaticPose`` per pose; ``rests`` rests found in all
    (also those with too few tracker samples); ``tracker_samples`` in the log."""

    poses: PoseSet
    windows: tuple[StaticPose, ...]
    rests: int
    tracker_samples: int
    duration_s: float


def chordal_mean(Rs: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation nearest (Frobenius) to the mean of the rotations (M, 3, 3)."""
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """(M, 3, 3) of (M, 4) (x, y, z, w) quaternions (normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _read(reader: LogReader, namespace: str, progress: bool = False):
    js_topic = topic_name(namespace, JOINT_STATES)
    tr_topic = topic_name(namespace, POSE_MEASURED)
    topics = reader.topics
    if js_topic not in topics or topics[js_topic].message_count == 0:
        raise CalibrationError(
            f'{reader.path}: no leg readings: topic {js_topic} is absent or empty'
        )
    if tr_topic not in topics or topics[tr_topic].message_count == 0:
        raise CalibrationError(
            f'{reader.path}: no tracker poses: topic {tr_topic} is absent or empty (record a run '
            'with the tracker on: plant.tracker.rate > 0, e.g. bringup --set '
            'plant:plant.tracker.rate=500)'
        )
    meter = Progress(
        'calibrate',
        topics[js_topic].message_count + topics[tr_topic].message_count,
        'messages decoded',
        enabled=progress,
    )
    stamps, positions, rates = [], [], []
    for _, msg in meter.track(decoded_messages(reader, js_topic), detail=js_topic):
        names = list(msg.name)
        if len(msg.position) != len(names) or not set(LEG_NAMES) <= set(names):
            continue
        order = [names.index(n) for n in LEG_NAMES]
        stamps.append(_stamp(msg.header))
        positions.append([msg.position[k] for k in order])
        vel = list(msg.velocity)
        rates.append([vel[k] for k in order] if len(vel) == len(names) else [math.nan] * N_LEGS)
    if not stamps:
        raise CalibrationError(f'{reader.path}: {js_topic} has no message with leg_1..leg_6')
    t_stamps, t_p, t_q, t_oriented = [], [], [], []
    for _, msg in meter.track(decoded_messages(reader, tr_topic), detail=tr_topic):
        pose = msg.pose.pose
        t_stamps.append(_stamp(msg.header))
        t_p.append((pose.position.x, pose.position.y, pose.position.z))
        o = pose.orientation
        t_q.append((o.x, o.y, o.z, o.w))
        t_oriented.append(orientation_measured(msg.pose.covariance))
    meter.close()
    t = np.asarray(stamps, np.int64)
    t, first = np.unique(t, return_index=True)  # a repeated tick (the start handshake): once
    legs = (np.asarray(positions, float)[first], np.asarray(rates, float)[first])
    tracker = (
        np.asarray(t_stamps, np.int64),
        np.asarray(t_p, float),
        np.asarray(t_q, float),
        np.asarray(t_oriented, bool),
    )
    return t, legs, tracker


def static_mask(t_ns: np.ndarray, readings: np.ndarray, rates: np.ndarray, threshold: float):
    """(K,) bool: every leg rate below ``threshold`` m/s (rates, or position differences where a
    rate is missing)."""
    r = np.array(rates, dtype=float)
    missing = ~np.isfinite(r)
    if np.any(missing):
        dt = np.diff(t_ns) * 1e-9
        diff = np.zeros_like(readings)
        diff[1:] = np.diff(readings, axis=0) / np.where(dt > 0, dt, np.inf)[:, None]
        r[missing] = diff[missing]
    return np.all(np.abs(r) < threshold, axis=1)


def _runs(mask: np.ndarray, t_ns: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of consecutive True with no gap in the stamps."""
    if t_ns.size < 2:
        return [(0, int(mask.size))] if mask.size and mask[0] else []
    period = int(np.median(np.diff(t_ns)))
    gap = np.ones(mask.size, bool)
    gap[1:] = np.diff(t_ns) > 1.5 * period
    out, start = [], None
    for k in range(mask.size):
        if start is not None and (not mask[k] or gap[k]):
            out.append((start, k))
            start = None
        if mask[k] and start is None:
            start = k
    if start is not None:
        out.append((start, mask.size))
    return out


def read_static_poses(
    path,
    namespace: str = 'hexapod',
    *,
    rate_threshold: float = 1e-5,
    settle: float = 0.1,
    min_samples: int = 5,
    progress: bool = False,
) -> StaticPoses:
    """The static poses of the log at ``path`` (module docstring). ``CalibrationError`` names
    what is missing (the log, its leg readings, its tracker poses). ``progress``: show the
    decoding's progress on stderr."""
    if not (rate_threshold > 0.0 and settle >= 0.0 and min_samples >= 1):
        raise CalibrationError('rate_threshold > 0, settle >= 0 and min_samples >= 1')
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            reader = LogReader(path)
    except (OSError, LogError) as exc:
        raise CalibrationError(f'cannot read the log {path}: {exc}') from None
    with reader:
        duration_s = reader.duration_ns * 1e-9
        t, (readings, rates), (tt, tp, tq, toriented) = _read(reader, namespace, progress)
    mask = static_mask(t, readings, rates, rate_threshold)
    settle_ns = round(settle * 1e9)
    windows, P, Rs, oriented, rho = [], [], [], [], []
    rests = 0
    for a, b in _runs(mask, t):
        rests += 1
        t0 = int(t[a]) + settle_ns
        keep = np.nonzero(t[a:b] >= t0)[0] + a
        if keep.size == 0:
            continue
        sel = np.isin(tt, t[keep])  # tracker samples matched to these ticks by stamp
        if np.count_nonzero(sel) < min_samples:
            continue
        P.append(np.mean(tp[sel], axis=0))
        R_samples = _quaternion_matrices(tq[sel])
        Rs.append(chordal_mean(R_samples))
        oriented.append(bool(np.all(toriented[sel])))
        rho.append(np.mean(readings[keep], axis=0))
        spread = float(np.sqrt(np.mean(np.sum((tp[sel] - P[-1]) ** 2, axis=1))))
        windows.append(
            StaticPose(int(t[keep[0]]), int(t[keep[-1]]), int(keep.size), int(sel.sum()), spread)
        )
    if not P:
        raise CalibrationError(
            f'{path}: no static pose: {rests} rests of the legs (rates < {rate_threshold:g} m/s), '
            f'none with {min_samples} tracker samples after a settle time of {settle:g} s (with '
            'noisy leg rates, raise the rate threshold; the program must rest at each pose)'
        )
    poses = PoseSet(np.array(P), np.array(Rs), np.array(oriented), np.array(rho))
    return StaticPoses(poses, tuple(windows), rests, int(tt.size), duration_s)
