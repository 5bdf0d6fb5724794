"""Message <-> numpy conversion for the kinematics nodes (and the other packages' shared types).

Every ``*_from_msg`` validates what it reads (sizes, names, NaN/Inf, unit quaternions) and raises
``MessageError`` with a reason a status message can carry. Nothing here does math beyond that.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseStamped, Transform, Twist
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import (
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from hexapod_kinematics.geometry import LEG_NAMES, N_LEGS
from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros import cdr_kernels as ck
from hexapod_kinematics.rotations import (
    matrix_to_quaternion,
    quaternion_problem,
    quaternion_to_matrix,
)

BASE_FRAME = 'hexapod_base'
PLATFORM_FRAME = 'hexapod_platform'
PLATFORM_JOINT = 'platform'
"""The one "joint" name of the platform in MultiDOFJointTrajectory messages."""


class MessageError(ValueError):
    """A message cannot be used; the text says why (it goes into a status message)."""


# --- time -------------------------------------------------------------------------------------


def stamp_to_ns(stamp: Time) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, out: Time | None = None) -> Time:
    """builtin_interfaces/Time of ``ns`` nanoseconds (filled into ``out`` when given)."""
    out = out if out is not None else Time()
    out.sec, out.nanosec = divmod(int(ns), 1_000_000_000)
    return out


def duration_to_ns(d: Duration) -> int:
    """Nanoseconds of a builtin_interfaces/Duration (may be negative)."""
    return int(d.sec) * 1_000_000_000 + int(d.nanosec)


def ns_to_duration(ns: int) -> Duration:
    """builtin_interfaces/Duration of ``ns`` nanoseconds."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Duration(sec=sec, nanosec=nanosec)


# --- poses and twists ------------------------------------------------------------------------


def _finite3(x: float, y: float, z: float, what: str) -> np.ndarray:
    v = np.array([x, y, z], dtype=float)
    if not np.all(np.isfinite(v)):
        raise MessageError(f'{what} has a non-finite component: {v.tolist()}')
    return v


def _rotation(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The rotation matrix of the quaternion (x, y, z, w); ``rotations.quaternion_problem``
    decides (non-finite or not unit: MessageError with its reason)."""
    problem = quaternion_problem(x, y, z, w)
    if problem is not None:
        raise MessageError(problem)
    return quaternion_to_matrix((x, y, z, w))


def pose_from_msg(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(p (3,) m, R (3, 3)) of a geometry_msgs/Pose; rejects NaN/Inf and non-unit quaternions."""
    p = _finite3(pose.position.x, pose.position.y, pose.position.z, 'position')
    q = pose.orientation
    return p, _rotation(q.x, q.y, q.z, q.w)


def transform_from_msg(t: Transform) -> tuple[np.ndarray, np.ndarray]:
    """(p, R) of a geometry_msgs/Transform, validated like ``pose_from_msg``."""
    p = _finite3(t.translation.x, t.translation.y, t.translation.z, 'translation')
    q = t.rotation
    return p, _rotation(q.x, q.y, q.z, q.w)


def pose_to_msg(p: np.ndarray, R: np.ndarray, out: Pose | None = None) -> Pose:
    """geometry_msgs/Pose of (p, R), written into ``out`` when given."""
    out = out if out is not None else Pose()
    q = matrix_to_quaternion(R)
    out.position.x, out.position.y, out.position.z = float(p[0]), float(p[1]), float(p[2])
    o = out.orientation
    o.x, o.y, o.z, o.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return out


def transform_to_msg(p: np.ndarray, R: np.ndarray, out: Transform | None = None) -> Transform:
    """geometry_msgs/Transform of (p, R)."""
    out = out if out is not None else Transform()
    q = matrix_to_quaternion(R)
    out.translation.x, out.translation.y, out.translation.z = float(p[0]), float(p[1]), float(p[2])
    r = out.rotation
    r.x, r.y, r.z, r.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return out


def pose_stamped(p, R, stamp_ns: int, frame_id: str = BASE_FRAME, out=None) -> PoseStamped:
    """geometry_msgs/PoseStamped in ``frame_id`` at ``stamp_ns``."""
    out = out if out is not None else PoseStamped()
    ns_to_stamp(stamp_ns, out.header.stamp)
    out.header.frame_id = frame_id
    pose_to_msg(p, R, out.pose)
    return out


def twist_from_msg(t: Twist) -> np.ndarray:
    """(6,) [v m/s, ω rad/s] of a geometry_msgs/Twist; rejects NaN/Inf."""
    v = _finite3(t.linear.x, t.linear.y, t.linear.z, 'linear')
    w = _finite3(t.angular.x, t.angular.y, t.angular.z, 'angular')
    return np.concatenate([v, w])


def twist_to_msg(twist: np.ndarray, out: Twist | None = None) -> Twist:
    """geometry_msgs/Twist of a (6,) [linear, angular] vector."""
    out = out if out is not None else Twist()
    out.linear.x, out.linear.y, out.linear.z = (float(x) for x in twist[:3])
    out.angular.x, out.angular.y, out.angular.z = (float(x) for x in twist[3:6])
    return out


# --- the platform reference (one-point MultiDOFJointTrajectory) -------------------------------


def reference_to_msg(
    stamp_ns: int,
    p: np.ndarray,
    R: np.ndarray,
    twist: np.ndarray,
    accel: np.ndarray,
    out: MultiDOFJointTrajectory | None = None,
) -> MultiDOFJointTrajectory:
    """One-point MultiDOFJointTrajectory: pose, twist (6,) and acceleration (6,) at ``stamp_ns``.

    time_from_start is 0: the point is the reference *at* the header stamp.
    """
    if out is None:
        out = MultiDOFJointTrajectory()
        out.header.frame_id = BASE_FRAME
        out.joint_names = [PLATFORM_JOINT]
        out.points = [_new_point()]
    ns_to_stamp(stamp_ns, out.header.stamp)
    pt = out.points[0]
    transform_to_msg(p, R, pt.transforms[0])
    twist_to_msg(twist, pt.velocities[0])
    twist_to_msg(accel, pt.accelerations[0])
    return out


def _new_point() -> MultiDOFJointTrajectoryPoint:
    pt = MultiDOFJointTrajectoryPoint()
    pt.transforms = [Transform()]
    pt.velocities = [Twist()]
    pt.accelerations = [Twist()]
    return pt


def reference_from_msg(msg: MultiDOFJointTrajectory):
    """(stamp_ns, p, R, twist (6,), accel (6,)) of a one-point platform reference.

    Missing velocities/accelerations read as zero. Raises ``MessageError`` on malformed input.
    """
    if len(msg.points) != 1:
        raise MessageError(f'reference must have exactly one point, got {len(msg.points)}')
    if list(msg.joint_names) not in ([PLATFORM_JOINT], []):
        raise MessageError(
            f'reference joint_names must be [{PLATFORM_JOINT!r}], got {list(msg.joint_names)}'
        )
    if msg.header.frame_id not in (BASE_FRAME, ''):
        raise MessageError(
            f'reference frame_id must be {BASE_FRAME!r}, got {msg.header.frame_id!r}'
        )
    pt = msg.points[0]
    if len(pt.transforms) != 1:
        raise MessageError(f'reference point needs one transform, got {len(pt.transforms)}')
    p, R = transform_from_msg(pt.transforms[0])
    twist = twist_from_msg(pt.velocities[0]) if pt.velocities else np.zeros(6)
    accel = twist_from_msg(pt.accelerations[0]) if pt.accelerations else np.zeros(6)
    return stamp_to_ns(msg.header.stamp), p, R, twist, accel


# --- legs --------------------------------------------------------------------------------------


def leg_order(names: Iterable[str]) -> list[int] | None:
    """Indices that reorder ``names`` to leg_1..leg_6, None if they are not exactly those six."""
    names = list(names)
    if len(names) != N_LEGS or set(names) != set(LEG_NAMES):
        return None
    return [names.index(n) for n in LEG_NAMES]


def leg_field(values, order: list[int], field: str, required: bool) -> np.ndarray | None:
    if len(values) == 0 and not required:
        return None
    if len(values) != N_LEGS:
        raise MessageError(f'{field} has {len(values)} values, expected {N_LEGS}')
    arr = np.asarray(values, dtype=float)[order]
    if not np.all(np.isfinite(arr)):
        raise MessageError(f'{field} has a non-finite value: {arr.tolist()}')
    return arr


def legs_from_joint_state(
    msg: JointState, require_velocity: bool = False, require_effort: bool = False
):
    """(stamp_ns, positions (6,), velocities (6,)|None, efforts (6,)|None), leg_1..leg_6 order.

    Accepts the six leg names in any order; anything else (missing, extra, duplicated names,
    wrong array sizes, NaN/Inf) raises ``MessageError``.
    """
    order = leg_order(msg.name)
    if order is None:
        raise MessageError(f'joint names must be exactly {list(LEG_NAMES)}, got {list(msg.name)}')
    pos = leg_field(msg.position, order, 'position', required=True)
    vel = leg_field(msg.velocity, order, 'velocity', required=require_velocity)
    eff = leg_field(msg.effort, order, 'effort', required=require_effort)
    return stamp_to_ns(msg.header.stamp), pos, vel, eff


def joint_state(
    stamp_ns: int, position=None, velocity=None, effort=None, out: JointState | None = None
) -> JointState:
    """sensor_msgs/JointState of the six legs (names leg_1..leg_6)."""
    if out is None:
        out = JointState()
        out.name = list(LEG_NAMES)
    ns_to_stamp(stamp_ns, out.header.stamp)
    out.position = [] if position is None else [float(x) for x in position]
    out.velocity = [] if velocity is None else [float(x) for x in velocity]
    out.effort = [] if effort is None else [float(x) for x in effort]
    return out


# --- diagnostics ---------------------------------------------------------------------------------

LEVELS = {
    'OK': DiagnosticStatus.OK,
    'WARN': DiagnosticStatus.WARN,
    'ERROR': DiagnosticStatus.ERROR,
    'STALE': DiagnosticStatus.STALE,
}


def _format(value) -> str:
    if isinstance(value, float):
        return f'{value:.9g}'
    if isinstance(value, (list, tuple, np.ndarray)):
        return (
            '['
            + ', '.join(
                _format(float(v)) if isinstance(v, (float, np.floating)) else str(v) for v in value
            )
            + ']'
        )
    return str(value)


def diagnostic_status(
    name: str,
    level: str,
    message: str,
    values: Mapping[str, object] | None = None,
    hardware_id: str = 'hexapod',
    out: DiagnosticStatus | None = None,
) -> DiagnosticStatus:
    """diagnostic_msgs/DiagnosticStatus with ``values`` as key/value strings (floats: 9 digits)."""
    out = out if out is not None else DiagnosticStatus()
    out.level = LEVELS[level]
    out.name = name
    out.message = message
    out.hardware_id = hardware_id
    out.values = [KeyValue(key=str(k), value=_format(v)) for k, v in (values or {}).items()]
    return out


def diagnostic_array(stamp_ns: int, statuses) -> DiagnosticArray:
    """diagnostic_msgs/DiagnosticArray of ``statuses`` at ``stamp_ns``."""
    out = DiagnosticArray()
    ns_to_stamp(stamp_ns, out.header.stamp)
    out.status = list(statuses)
    return out


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """The key/value pairs of a DiagnosticStatus as a dict."""
    return {kv.key: kv.value for kv in status.values}


# --- the loop's fast path: CDR bytes from raw subscriptions (see cdr.py for why) -----------------

_LEG_NAMES_B = [n.encode() for n in LEG_NAMES]
_BASE_FRAME_B = BASE_FRAME.encode()
_PLATFORM_JOINT_B = PLATFORM_JOINT.encode()


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    if not math.isfinite(float(values.sum())):
        raise MessageError(f'{what} has a non-finite component: {values.tolist()}')
    return values


_JOINT_STATES = cdr.JointStateReader(LEG_NAMES)
_POSES = cdr.StampedVectorReader(BASE_FRAME, 7)
_TWISTS = cdr.StampedVectorReader(BASE_FRAME, 6)
_REFERENCES = cdr.ReferenceReader(BASE_FRAME, PLATFORM_JOINT)
_IDENTITY = list(range(N_LEGS))


def _legs(values: np.ndarray, order, field: str, required: bool) -> np.ndarray | None:
    """``leg_field`` without the copy and fancy indexing when the names are in order."""
    if order is not _IDENTITY:
        return leg_field(values, order, field, required)
    if len(values) == 0 and not required:
        return None
    if len(values) != N_LEGS:
        raise MessageError(f'{field} has {len(values)} values, expected {N_LEGS}')
    if not math.isfinite(float(values.sum())):  # NaN or Inf anywhere makes the sum non-finite
        raise MessageError(f'{field} has a non-finite value: {values.tolist()}')
    return values


JS3 = cdr.JointStateEncoder(LEG_NAMES)  # the plant's measurements: positions, rates, forces
_JS3_FIELDS = np.array(JS3.offsets, dtype=np.int64)
_EFFORTS = cdr.JointStateEncoder(LEG_NAMES, position=False, velocity=False)  # the commands
_EFFORT_FIELD = np.array(_EFFORTS.offsets[2:], dtype=np.int64)
_POSE = cdr.pose_stamped_encoder(BASE_FRAME)
_TWIST = cdr.twist_stamped_encoder(BASE_FRAME)
_REFERENCE = cdr.ReferenceEncoder(BASE_FRAME, PLATFORM_JOINT)


def legs_from_joint_state_cdr(
    data: bytes, require_velocity=False, require_effort=False, require_position=True
):
    """``legs_from_joint_state`` for the CDR bytes of a sensor_msgs/JointState.

    The loop's own layouts (the plant's measurements, the controller's commands) are read by one
    compiled call; anything else by the generic reader, which also explains every rejection."""
    u8 = np.frombuffer(data, np.uint8)
    t = JS3
    out = np.empty((3, N_LEGS))
    status, stamp = ck.read_legs(u8, t.const, t.spans, t.stamp, _JS3_FIELDS, out)
    if status == ck.OK:
        return stamp, out[0], out[1], out[2]
    if status == ck.BAD_LAYOUT and not (require_position or require_velocity):
        t = _EFFORTS
        status, stamp = ck.read_legs(u8, t.const, t.spans, t.stamp, _EFFORT_FIELD, out)
        if status == ck.OK:
            return stamp, None, None, out[0]
    return _legs_generic(data, require_velocity, require_effort, require_position)


def pose_from_cdr(data: bytes):
    """(stamp_ns, frame_id, p (3,), R (3, 3)) of PoseStamped bytes, validated."""
    t = _POSE
    p, R = np.empty(3), np.empty((3, 3))
    u8 = np.frombuffer(data, np.uint8)
    status, stamp = ck.read_pose(u8, t.const, t.spans, t.stamp, t.offset, p, R)
    if status == ck.OK:
        return stamp, BASE_FRAME, p, R
    return _pose_generic(data)


def twist_from_cdr(data: bytes):
    """(stamp_ns, frame_id, twist (6,)) of TwistStamped bytes; rejects NaN/Inf."""
    t = _TWIST
    twist = np.empty(6)
    u8 = np.frombuffer(data, np.uint8)
    status, stamp = ck.read_vector(u8, t.const, t.spans, t.stamp, t.offset, twist)
    if status == ck.OK:
        return stamp, BASE_FRAME, twist
    return _twist_generic(data)


REFERENCE_STAMP_MAX_NS = (2**31 - 2) * 1_000_000_000
"""The latest stamp a reference may carry: the graph's time starts at 0, and a node passes the
stamp on (plus a tick) in a builtin_interfaces/Time, whose seconds are an int32."""


def reference_from_cdr(data: bytes):
    """``reference_from_msg`` for the CDR bytes of a one-point MultiDOFJointTrajectory. A stamp
    before 0 or after ``REFERENCE_STAMP_MAX_NS`` (e.g. nanosec >= 1e9) is a ``MessageError``: no
    graph time is there, and passing it on would overflow the next message's stamp (a rogue
    publisher crashed the guard so, found by the fuzzer)."""
    t = _REFERENCE
    p, R, twist, accel = np.empty(3), np.empty((3, 3)), np.empty(6), np.empty(6)
    u8 = np.frombuffer(data, np.uint8)
    status, stamp = ck.read_reference(
        u8, t.const, t.spans, t.stamp, t.transform, t.velocity, t.acceleration, p, R, twist, accel
    )
    out = (stamp, p, R, twist, accel) if status == ck.OK else _reference_generic(data)
    if not 0 <= out[0] <= REFERENCE_STAMP_MAX_NS:
        raise MessageError(f'reference stamp {out[0]} ns is outside the graph time (0 .. 2^31 s)')
    return out


def _legs_generic(
    data: bytes, require_velocity=False, require_effort=False, require_position=True
):
    try:
        stamp, names, pos, vel, eff = _JOINT_STATES(data)
    except cdr.CdrError as exc:
        raise MessageError(str(exc)) from None
    if names == _LEG_NAMES_B:
        order = _IDENTITY
    else:
        order = leg_order(n.decode(errors='replace') for n in names)
        if order is None:
            shown = [n.decode(errors='replace') for n in names]
            raise MessageError(f'joint names must be exactly {list(LEG_NAMES)}, got {shown}')
    return (
        stamp,
        _legs(pos, order, 'position', require_position),
        _legs(vel, order, 'velocity', require_velocity),
        _legs(eff, order, 'effort', require_effort),
    )


def _pose_generic(data: bytes):
    try:
        stamp, frame, v = _POSES(data)
    except cdr.CdrError as exc:
        raise MessageError(str(exc)) from None
    p = _finite(v[:3], 'position')
    return stamp, frame.decode(errors='replace'), p, _rotation(*v[3:].tolist())


def _twist_generic(data: bytes):
    try:
        stamp, frame, v = _TWISTS(data)
    except cdr.CdrError as exc:
        raise MessageError(str(exc)) from None
    return stamp, frame.decode(errors='replace'), _finite(v, 'twist')


def _reference_generic(data: bytes):
    try:
        stamp, frame, names, points = _REFERENCES(data)
    except cdr.CdrError as exc:
        raise MessageError(str(exc)) from None
    if len(points) != 1:
        raise MessageError(f'reference must have exactly one point, got {len(points)}')
    if names not in ([_PLATFORM_JOINT_B], []):
        raise MessageError(f'reference joint_names must be [{PLATFORM_JOINT!r}], got {names}')
    if frame not in (_BASE_FRAME_B, b''):
        raise MessageError(f'reference frame_id must be {BASE_FRAME!r}, got {frame!r}')
    transforms, velocities, accelerations, _ = points[0]
    if transforms.shape[0] != 1:
        raise MessageError(f'reference point needs one transform, got {transforms.shape[0]}')
    t = transforms[0]
    p = _finite(t[:3], 'translation')
    R = _rotation(*t[3:].tolist())
    twist = _finite(velocities[0], 'velocity') if len(velocities) else np.zeros(6)
    accel = _finite(accelerations[0], 'acceleration') if len(accelerations) else np.zeros(6)
    return stamp, p, R, twist, accel


class PoseWriter:
    """PoseStamped / TwistStamped / reference / JointState bytes for the loop's publishers."""

    def __init__(self, frame_id: str = BASE_FRAME):
        self.pose = cdr.pose_stamped_encoder(frame_id)
        self.twist = cdr.twist_stamped_encoder(frame_id)
        self.reference = cdr.ReferenceEncoder(frame_id, PLATFORM_JOINT)

    def pose_bytes(self, stamp_ns: int, p, R) -> bytes:
        t = self.pose
        t._stamp(stamp_ns)
        ck.put_pose(t.view, t.offset, _f64(p), _f64(R))
        return bytes(t.buf)

    def twist_bytes(self, stamp_ns: int, twist) -> bytes:
        return self.twist.encode(stamp_ns, twist)

    def reference_bytes(self, stamp_ns: int, p, R, twist, accel) -> bytes:
        t = self.reference
        t._stamp(stamp_ns)
        ck.put_pose(t.view, t.transform, _f64(p), _f64(R))
        t._put(t.velocity, twist)
        t._put(t.acceleration, accel)
        return bytes(t.buf)


def _f64(a) -> np.ndarray:
    """``a`` as a float64 array (no copy when it is one)."""
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, np.float64)
