"""The CDR fast path reads and writes exactly what rclpy serialises (every loop message type)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import (
    PoseStamped,
    PoseWithCovarianceStamped,
    Transform,
    Twist,
    TwistStamped,
)
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from hexapod_kinematics.ros import cdr

RNG = np.random.default_rng(7)
NAMES = [f'leg_{i}' for i in range(1, 7)]


def _stamp(msg_stamp, ns):
    msg_stamp.sec, msg_stamp.nanosec = divmod(ns, 1_000_000_000)


@pytest.mark.parametrize('frame', ['', 'hexapod_base', 'a', 'abcdefg'])
@pytest.mark.parametrize('names', [NAMES, ['x'], [], ['leg_3', 'leg_1', 'long_joint_name_7']])
@pytest.mark.parametrize('sizes', [(6, 6, 6), (6, 0, 0), (0, 0, 6), (3, 5, 1)])
def test_joint_state_reader_matches_rclpy(frame, names, sizes):
    m = JointState()
    _stamp(m.header.stamp, int(RNG.integers(0, 2**40)))
    m.header.frame_id = frame
    m.name = names
    m.position, m.velocity, m.effort = (RNG.standard_normal(k).tolist() for k in sizes)
    stamp, f, n, pos, vel, eff = cdr.read_joint_state(serialize_message(m))
    assert stamp == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    assert f.decode() == frame and [x.decode() for x in n] == names
    for got, want in ((pos, m.position), (vel, m.velocity), (eff, m.effort)):
        np.testing.assert_array_equal(got, np.asarray(want))


@pytest.mark.parametrize(
    'present', [(True, True, True), (False, False, True), (True, True, False)]
)
def test_joint_state_encoder_is_read_back_by_rclpy(present):
    enc = cdr.JointStateEncoder(NAMES, 'f', *present)
    values = [RNG.standard_normal(6) for _ in range(3)]
    for ns in (0, 1, 1_999_999_999, 123_456_789_012):
        m = deserialize_message(enc.encode(ns, *values), JointState)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == ns
        assert list(m.name) == NAMES and m.header.frame_id == 'f'
        for on, got, want in zip(present, (m.position, m.velocity, m.effort), values, strict=True):
            np.testing.assert_array_equal(np.asarray(got), want if on else np.empty(0))


@pytest.mark.parametrize('frame', ['', 'hexapod_base', 'xyz'])
def test_pose_and_twist(frame):
    v7, v6 = RNG.standard_normal(7), RNG.standard_normal(6)
    p = PoseStamped()
    p.header.frame_id = frame
    _stamp(p.header.stamp, 5_000_000_123)
    p.pose.position.x, p.pose.position.y, p.pose.position.z = v7[:3]
    o = p.pose.orientation
    o.x, o.y, o.z, o.w = v7[3:]
    stamp, f, vals = cdr.read_pose_stamped(serialize_message(p))
    assert stamp == 5_000_000_123 and f.decode() == frame
    np.testing.assert_array_equal(vals, v7)
    back = deserialize_message(cdr.pose_stamped_encoder(frame).encode(42, v7), PoseStamped)
    assert back.header.stamp.nanosec == 42 and back.header.frame_id == frame
    assert [back.pose.position.x, back.pose.orientation.w] == [v7[0], v7[6]]
    t = TwistStamped()
    t.header.frame_id = frame
    t.twist.linear.x, t.twist.linear.y, t.twist.linear.z = v6[:3]
    t.twist.angular.x, t.twist.angular.y, t.twist.angular.z = v6[3:]
    np.testing.assert_array_equal(cdr.read_twist_stamped(serialize_message(t))[2], v6)
    back = deserialize_message(cdr.twist_stamped_encoder(frame).encode(7, v6), TwistStamped)
    assert [back.twist.linear.x, back.twist.angular.z] == [v6[0], v6[5]]


def test_pose_with_covariance_encoder_is_read_back_by_rclpy():
    values = RNG.standard_normal(43)
    enc = cdr.pose_with_covariance_encoder('hexapod_base')
    back = deserialize_message(enc.encode(3_000_000_007, values), PoseWithCovarianceStamped)
    assert back.header.frame_id == 'hexapod_base'
    assert back.header.stamp.sec == 3 and back.header.stamp.nanosec == 7
    pose = back.pose.pose
    got = [pose.position.x, pose.position.y, pose.position.z]
    got += [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    np.testing.assert_array_equal(got, values[:7])
    np.testing.assert_array_equal(np.asarray(back.pose.covariance), values[7:])
    m = PoseWithCovarianceStamped()
    m.header.frame_id = 'hexapod_base'
    _stamp(m.header.stamp, 3_000_000_007)
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = values[:3]
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = values[3:7]
    m.pose.covariance = values[7:].tolist()
    r = cdr.Reader(serialize_message(m))  # the same layout (padding bytes may differ)
    assert r.header() == (3_000_000_007, b'hexapod_base')
    np.testing.assert_array_equal(r.f64s(43), values)


def test_clock():
    c = Clock()
    _stamp(c.clock, 3_000_000_007)
    assert cdr.read_clock(serialize_message(c)) == 3_000_000_007
    back = deserialize_message(cdr.ClockEncoder().encode(9_000_000_001), Clock)
    assert (back.clock.sec, back.clock.nanosec) == (9, 1)


def _twist(v):
    t = Twist()
    t.linear.x, t.linear.y, t.linear.z = v[:3]
    t.angular.x, t.angular.y, t.angular.z = v[3:]
    return t


@pytest.mark.parametrize('counts', [(1, 1, 1), (2, 0, 1), (0, 0, 0), (3, 2, 2)])
@pytest.mark.parametrize('points', [1, 0, 3])
def test_multidof_trajectory(counts, points):
    m = MultiDOFJointTrajectory()
    m.header.frame_id = 'hexapod_base'
    m.joint_names = ['platform']
    truth = []
    for k in range(points):
        pt = MultiDOFJointTrajectoryPoint()
        tr = RNG.standard_normal((counts[0], 7))
        ve = RNG.standard_normal((counts[1], 6))
        ac = RNG.standard_normal((counts[2], 6))
        for row in tr:
            t = Transform()
            t.translation.x, t.translation.y, t.translation.z = row[:3]
            t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = row[3:]
            pt.transforms.append(t)
        pt.velocities = [_twist(v) for v in ve]
        pt.accelerations = [_twist(v) for v in ac]
        pt.time_from_start = Duration(sec=k, nanosec=17)
        m.points.append(pt)
        truth.append((tr, ve, ac, k * 10**9 + 17))
    _, frame, names, got = cdr.read_multidof_trajectory(serialize_message(m))
    assert frame == b'hexapod_base' and names == [b'platform'] and len(got) == points
    for (tr, ve, ac, tfs), (gtr, gve, gac, gtfs) in zip(truth, got, strict=True):
        np.testing.assert_array_equal(gtr.reshape(tr.shape), tr)
        np.testing.assert_array_equal(gve.reshape(ve.shape), ve)
        np.testing.assert_array_equal(gac.reshape(ac.shape), ac)
        assert gtfs == tfs


def test_reference_encoder_is_read_back_by_rclpy():
    enc = cdr.ReferenceEncoder('hexapod_base', 'platform')
    p, q, w, a = (
        RNG.standard_normal(3),
        RNG.standard_normal(4),
        RNG.standard_normal(6),
        RNG.standard_normal(6),
    )
    m = deserialize_message(enc.encode(1_234_000_000, p, q, w, a), MultiDOFJointTrajectory)
    assert m.header.frame_id == 'hexapod_base' and list(m.joint_names) == ['platform']
    pt = m.points[0]
    tr = pt.transforms[0]
    np.testing.assert_array_equal([tr.translation.x, tr.translation.y, tr.translation.z], p)
    np.testing.assert_array_equal([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w], q)
    np.testing.assert_array_equal(
        [pt.velocities[0].linear.x, pt.velocities[0].angular.z], w[[0, 5]]
    )
    np.testing.assert_array_equal(
        [pt.accelerations[0].linear.y, pt.accelerations[0].angular.x], a[[1, 3]]
    )
    assert m.header.stamp.sec == 1 and m.header.stamp.nanosec == 234_000_000


def test_joint_trajectory_round_trip():
    enc = cdr.LegsReferenceEncoder(NAMES)
    vals = [RNG.standard_normal(6) for _ in range(3)]
    data = enc.encode(77, *vals)
    m = deserialize_message(data, JointTrajectory)
    assert list(m.joint_names) == NAMES and len(m.points) == 1 and len(m.points[0].effort) == 0
    np.testing.assert_array_equal(np.asarray(m.points[0].accelerations), vals[2])
    stamp, _, _, points = cdr.read_joint_trajectory(serialize_message(m))
    assert stamp == 77 and len(points) == 1
    for got, want in zip(points[0][:3], vals, strict=True):
        np.testing.assert_array_equal(got, want)
    m2 = JointTrajectory()
    m2.points = [JointTrajectoryPoint(positions=[1.0], effort=[2.0, 3.0])]
    _, _, _, pts = cdr.read_joint_trajectory(serialize_message(m2))
    np.testing.assert_array_equal(pts[0][3], [2.0, 3.0])


@pytest.mark.parametrize('bad', [b'', b'\x01\x00\x00\x00', b'\x00\x01\x00\x00\x01'])
def test_malformed_bytes_raise(bad):
    with pytest.raises(cdr.CdrError):
        cdr.read_joint_state(bad)


def test_truncated_message_raises():
    m = JointState(name=NAMES, position=[0.5] * 6)
    data = serialize_message(m)
    for cut in range(4, len(data) - 8, 7):
        with pytest.raises(cdr.CdrError):
            cdr.read_joint_state(data[:cut])


def test_fast_readers_agree_with_the_generic_ones_on_rclpy_and_own_bytes():
    js_reader = cdr.JointStateReader(NAMES)
    own = cdr.JointStateEncoder(NAMES).encode(5, *(RNG.standard_normal(6) for _ in range(3)))
    m = JointState(
        name=NAMES,
        position=RNG.standard_normal(6).tolist(),
        velocity=RNG.standard_normal(6).tolist(),
        effort=RNG.standard_normal(6).tolist(),
    )
    _stamp(m.header.stamp, 123_000_000_456)
    other = JointState(name=list(reversed(NAMES)), position=[1.0] * 6)
    for data in (own, serialize_message(m), serialize_message(other)):
        stamp, names, *arrays = js_reader(data)
        g_stamp, _, g_names, *g_arrays = cdr.read_joint_state(data)
        assert stamp == g_stamp and names == g_names
        for a, b in zip(arrays, g_arrays, strict=True):
            np.testing.assert_array_equal(a, b)
    assert js_reader.layouts[0][0].matches(own)  # our own bytes take the fast path
    pose_reader = cdr.StampedVectorReader('hexapod_base', 7)
    for frame in ('hexapod_base', 'world'):
        p = PoseStamped()
        p.header.frame_id = frame
        p.pose.position.x = 0.25
        p.pose.orientation.w = 1.0
        stamp, f, v = pose_reader(serialize_message(p))
        assert f == frame.encode() and v[0] == 0.25 and v[6] == 1.0
    ref_reader = cdr.ReferenceReader('hexapod_base', 'platform')
    data = cdr.ReferenceEncoder('hexapod_base', 'platform').encode(
        9, np.arange(3.0), np.array([0, 0, 0, 1.0]), np.arange(6.0), -np.arange(6.0)
    )
    assert ref_reader.template.matches(data)
    fast = ref_reader(data)
    slow = cdr.read_multidof_trajectory(data)
    assert fast[0] == slow[0] and fast[1] == slow[1] and fast[2] == slow[2]
    for a, b in zip(fast[3][0][:3], slow[3][0][:3], strict=True):
        np.testing.assert_array_equal(a, b)


def test_read_stamp_reads_the_leading_stamp_in_either_byte_order():
    p = PoseStamped()
    _stamp(p.header.stamp, 1_234_567 * 10**9 + 890_123_456)
    data = serialize_message(p)
    assert cdr.read_stamp(data) == 1_234_567 * 10**9 + 890_123_456
    c = Clock()
    _stamp(c.clock, 3_000_000_007)
    assert cdr.read_stamp(serialize_message(c)) == 3_000_000_007
    big = b'\x00\x00\x00\x00' + (-2).to_bytes(4, 'big', signed=True) + (7).to_bytes(4, 'big')
    assert cdr.read_stamp(big) == -2 * 10**9 + 7  # CDR_BE, as other writers may send
    for bad in (b'', b'\x00\x01\x00\x00\x01\x02'):
        with pytest.raises(cdr.CdrError, match='no stamp'):
            cdr.read_stamp(bad)


def _rclpy_marker_array(frame, specs, stamp_ns, moving):
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    msg = MarkerArray()
    rows = iter(moving)
    for s in specs:
        m = Marker(ns=s.ns, id=s.id, type=s.type, action=Marker.ADD)
        m.header.frame_id = frame
        _stamp(m.header.stamp, stamp_ns)
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = s.scale
        m.color.r, m.color.g, m.color.b, m.color.a = s.color
        pts = [next(rows) for _ in range(s.points)] if isinstance(s.points, int) else s.points
        m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in pts]
        msg.markers.append(m)
    return msg


@pytest.mark.parametrize('frame', ['', 'a', 'hexapod_base', 'abc'])
@pytest.mark.parametrize(
    'layout',
    [
        [('base', 2), (7,), (12,)],
        [('x', 0)],
        [],
        [(3,), ('long_namespace_1', 1), (0,), (5,)],
    ],
    ids=['machine', 'fixed-empty', 'no-markers', 'mixed'],
)
def test_marker_array_encoder_writes_rclpys_bytes(frame, layout):
    """Every byte but the alignment padding (uninitialised in rclpy's output, zero here) is
    rclpy's: nested sequences, int32, float32 colours, bools, the texture and mesh fields."""
    from visualization_msgs.msg import Marker, MarkerArray

    specs = []
    for i, entry in enumerate(layout):
        fixed = isinstance(entry[0], str)
        ns = entry[0] if fixed else f'm{i}' * (i + 1)
        points = RNG.standard_normal((entry[1], 3)) if fixed else entry[0]
        kind = (cdr.MARKER_LINE_STRIP, cdr.MARKER_LINE_LIST)[i % 2]
        assert (cdr.MARKER_LINE_STRIP, cdr.MARKER_LINE_LIST) == (
            Marker.LINE_STRIP,
            Marker.LINE_LIST,
        )
        rgba = tuple(float(x) for x in RNG.random(4))
        specs.append(cdr.MarkerSpec(ns, i, kind, tuple(RNG.standard_normal(3)), rgba, points))
    enc = cdr.MarkerArrayEncoder(frame, specs)
    spans = sorted(enc.constant + enc.variable)
    for stamp in (0, 1, 1_999_999_999, 123_456_789_012):
        moving = RNG.standard_normal((enc.count, 3))
        ours = enc.encode(stamp, moving)
        want = serialize_message(_rclpy_marker_array(frame, specs, stamp, moving))
        assert len(ours) == len(want)
        for a, b in spans:
            assert ours[a:b] == want[a:b], (a, b)
        covered = np.zeros(len(ours), bool)
        for a, b in spans:
            covered[a:b] = True
        assert not np.frombuffer(ours, np.uint8)[~covered].any()
        assert deserialize_message(ours, MarkerArray) == deserialize_message(want, MarkerArray)
    with pytest.raises(ValueError, match='points expected'):
        enc.encode(0, np.zeros((enc.count + 1, 3)))
