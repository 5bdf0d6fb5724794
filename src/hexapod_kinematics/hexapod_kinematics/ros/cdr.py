"""The loop's messages as CDR bytes: read and written directly, without rclpy message objects.

Why: on this machine rclpy spends 18-52 µs deserialising a JointState or a one-point
MultiDOFJointTrajectory and ~14 µs converting a message on publish, against 1-5 µs to read or
fill the same bytes here; at 1 kHz with six nodes that is most of the loop budget. The nodes on
the loop path therefore take ``raw=True`` subscriptions and ``publish(bytes)``, and the recorder
writes those same bytes. Everything else (statuses, commands from users) uses normal messages.

Format: OMG XCDR1 little endian as rmw_fastrtps writes it: a 4-byte encapsulation header
``00 01 00 00``, then the fields in declaration order, each primitive aligned to its size counted
from the end of the header; strings are uint32 length (with the NUL) + bytes + NUL; sequences are
uint32 count + elements. Layouts are those of the Jazzy .msg files (std_msgs/Header, sensor_msgs/
JointState, geometry_msgs/{PoseStamped, TwistStamped}, trajectory_msgs/{MultiDOFJointTrajectory,
JointTrajectory}, rosgraph_msgs/Clock, visualization_msgs/MarkerArray); the tests check every
reader and writer against rclpy's own serialisation. This module is the one place that knows
where a field sits: other code (the plant's markers, the recorder's publish times) asks it.

Readers validate sizes and raise ``CdrError``; the callers check names, NaN and semantics.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from hexapod_kinematics.ros.cdr_kernels import put, put_stamped

ENCAPSULATION = b'\x00\x01\x00\x00'
_I32 = struct.Struct('<i')
_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_TIME_BE = struct.Struct('>iI')
_F64 = struct.Struct('<d')


class CdrError(ValueError):
    """Bytes that are not a well-formed CDR message of the expected type."""


def read_stamp(data: bytes) -> int:
    """The leading ``builtin_interfaces/Time`` of a message, in ns: the stamp of a message whose
    first field is a ``std_msgs/Header`` (or a Time, as ``rosgraph_msgs/Clock``). It is the first
    field after the encapsulation header, so aligned at offset 4 in every CDR flavour; the byte
    order is the encapsulation's (low bit of its 2nd byte: 1 little, 0 big endian), so bytes from
    big-endian writers read too. Nothing else is checked (the recorder calls this per message)."""
    try:
        sec, nanosec = (_TIME if data[1] & 1 else _TIME_BE).unpack_from(data, 4)
    except (IndexError, struct.error):
        raise CdrError(f'no stamp in a {len(data)}-byte message (needs 12 bytes)') from None
    return sec * 1_000_000_000 + nanosec


class Reader:
    """Sequential reader over one serialised message (alignment counted after the header)."""

    __slots__ = ('data', 'n', 'pos')

    def __init__(self, data: bytes):
        if len(data) < 4 or data[0] != 0 or data[1] != 1:
            raise CdrError('not little-endian CDR (bad encapsulation header)')
        self.data = data
        self.n = len(data)
        self.pos = 4

    def _need(self, size: int) -> None:
        if self.pos + size > self.n:
            raise CdrError(f'truncated message: needs {self.pos + size} bytes, has {self.n}')

    def align(self, size: int) -> None:
        self.pos += (-(self.pos - 4)) % size

    def u32(self) -> int:
        self.align(4)
        self._need(4)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return v

    def time_ns(self) -> int:
        """builtin_interfaces/Time or Duration as nanoseconds."""
        self.align(4)
        self._need(8)
        sec, nanosec = _TIME.unpack_from(self.data, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec

    def string(self) -> bytes:
        n = self.u32()
        if n == 0:  # some writers send an empty string as length 0
            return b''
        self._need(n)
        end = self.pos + n - 1
        if self.data[end] != 0:
            raise CdrError('string without terminating NUL')
        s = self.data[self.pos : end]
        self.pos += n
        return s

    def strings(self) -> list[bytes]:
        return [self.string() for _ in range(self.u32())]

    def f64s(self, count: int) -> np.ndarray:
        if count == 0:
            return np.empty(0)
        self.align(8)
        self._need(8 * count)
        out = np.frombuffer(self.data, '<f8', count, self.pos).copy()
        self.pos += 8 * count
        return out

    def f64_seq(self) -> np.ndarray:
        return self.f64s(self.u32())

    def header(self) -> tuple[int, bytes]:
        """std_msgs/Header: (stamp ns, frame_id)."""
        return self.time_ns(), self.string()


class Writer:
    """Builds a message; records byte offsets so an encoder can refill fields in place."""

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)
        self.constant: list[tuple[int, int]] = [(0, 4)]
        """Byte spans that are the same in every message of this layout (header, counts, strings;
        not the alignment padding, which other writers leave uninitialised)."""
        self.variable: list[tuple[int, int]] = []
        """Byte spans of the fields an encoder refills (stamps, floats)."""

    def align(self, size: int) -> None:
        self.buf += b'\x00' * ((-(len(self.buf) - 4)) % size)

    def _constant(self, start: int) -> None:
        end = len(self.buf)
        if self.constant and self.constant[-1][1] == start:
            self.constant[-1] = (self.constant[-1][0], end)
        else:
            self.constant.append((start, end))

    def u32(self, v: int) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += _U32.pack(v)
        self._constant(at)
        return at

    def i32(self, v: int) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += _I32.pack(v)
        self._constant(at)
        return at

    def u8(self, v: int) -> int:
        """uint8, byte, char or bool (one byte, no alignment)."""
        at = len(self.buf)
        self.buf.append(int(v))
        self._constant(at)
        return at

    def f32s(self, values) -> int:
        """float32 fields of fixed value (e.g. a std_msgs/ColorRGBA), aligned to 4."""
        self.align(4)
        at = len(self.buf)
        self.buf += np.asarray(values, dtype='<f4').tobytes()
        self._constant(at)
        return at

    def time(self, ns: int = 0, variable: bool = True) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += _TIME.pack(*divmod(int(ns), 1_000_000_000))
        if variable:
            self.variable.append((at, at + 8))
        else:
            self._constant(at)
        return at

    def string(self, s: bytes | str) -> None:
        b = s.encode() if isinstance(s, str) else s
        at = self.u32(len(b) + 1)
        self.buf += b + b'\x00'
        self._constant(at)

    def strings(self, items) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def f64s(self, count: int, values=None, variable: bool = True) -> int:
        """``count`` float64 (aligned): ``values`` or zeros, refilled by the encoder unless
        ``variable`` is False; returns their offset."""
        if count == 0:
            return len(self.buf)
        self.align(8)
        at = len(self.buf)
        if values is None:
            self.buf += b'\x00' * (8 * count)
        else:
            data = np.asarray(values, dtype='<f8').tobytes()
            if len(data) != 8 * count:
                raise ValueError(f'{count} float64 expected, got {len(data) // 8}')
            self.buf += data
        if variable:
            self.variable.append((at, at + 8 * count))
        else:
            self._constant(at)
        return at

    def f64_seq(self, count: int) -> int:
        self.u32(count)
        return self.f64s(count)

    def header(self, frame_id: str, variable: bool = True) -> int:
        """std_msgs/Header: stamp (refilled unless ``variable`` is False), frame_id; returns the
        stamp's offset."""
        at = self.time(variable=variable)
        self.string(frame_id)
        return at

    def marker(
        self,
        frame_id: str,
        ns: str,
        marker_id: int,
        marker_type: int,
        scale,
        color,
        points,
    ) -> tuple[int, int]:
        """One visualization_msgs/Marker (Jazzy): action ADD, identity pose, ``scale`` (3,),
        ``color`` (4,) r g b a, lifetime 0 (forever), not frame-locked, no per-point colours, no
        texture, UV coordinates, text or mesh. ``points``: (n, 3) m, fixed; or an int, that many
        points the encoder refills. Returns the offsets of the header stamp and of the points."""
        stamp = self.header(frame_id)
        self.string(ns)
        self.i32(marker_id)
        self.i32(marker_type)
        self.i32(MARKER_ADD)  # action
        self.f64s(7, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), variable=False)  # pose
        self.f64s(3, scale, variable=False)
        self.f32s(color)
        self.time(0, variable=False)  # lifetime: builtin_interfaces/Duration, 0 = forever
        self.u8(0)  # frame_locked
        if isinstance(points, int):
            self.u32(points)
            at = self.f64s(3 * points)
        else:
            points = np.asarray(points, dtype=float).reshape(-1, 3)
            self.u32(len(points))
            at = self.f64s(points.size, points, variable=False)
        self.u32(0)  # colors: std_msgs/ColorRGBA[]
        self.string('')  # texture_resource
        self.header('', variable=False)  # texture: sensor_msgs/CompressedImage header,
        self.string('')  # format,
        self.u32(0)  # data (uint8[])
        self.u32(0)  # uv_coordinates: UVCoordinate[]
        self.string('')  # text
        self.string('')  # mesh_resource
        self.string('')  # mesh_file: visualization_msgs/MeshFile filename,
        self.u32(0)  # data (uint8[])
        self.u8(0)  # mesh_use_embedded_materials
        return stamp, at


class _Template:
    """A fixed-layout message: a byte template plus field offsets, refilled per message.

    It also reads messages of exactly its layout in about a microsecond: same length and the same
    bytes outside the refilled fields (encapsulation, frame_id, names, counts, and the zero
    padding this module writes). Messages from other writers, whose padding bytes are arbitrary,
    fall back to the generic ``Reader``.
    """

    __slots__ = ('buf', 'checks', 'const', 'float_end', 'float_start', 'spans', 'stamp', 'view')

    def __init__(self, writer: Writer, stamp_offset: int):
        self.buf = writer.buf
        self.stamp = stamp_offset
        self.view = np.frombuffer(self.buf, np.uint8)
        checks, pos = [], 0
        for a, b in sorted(writer.variable):
            if a > pos:
                checks.append((pos, a, bytes(self.buf[pos:a])))
            pos = b
        if pos < len(self.buf):
            checks.append((pos, len(self.buf), bytes(self.buf[pos:])))
        self.checks = tuple(checks)
        self.const = np.frombuffer(bytes(self.buf), np.uint8)
        """The template's bytes (compiled readers compare the constant spans against them)."""
        self.spans = np.array([(a, b) for a, b, _ in checks], dtype=np.int64).reshape(-1, 2)
        """(n, 2) byte spans that are the same in every message of this layout."""
        floats = [r for r in writer.variable if r[0] != stamp_offset]
        self.float_start = min((a for a, _ in floats), default=len(self.buf))
        self.float_end = max((b for _, b in floats), default=len(self.buf))

    def matches(self, data: bytes) -> bool:
        """True if ``data`` has this template's layout and constant content."""
        if len(data) != len(self.buf):
            return False
        for a, b, c in self.checks:  # noqa: SIM110 - a plain loop beats all() here
            if data[a:b] != c:
                return False
        return True

    def floats(self, data: bytes) -> np.ndarray:
        """Every float64 field (and the counts between them) as one array; index it with
        ``(offset - float_start) // 8``."""
        return np.frombuffer(
            data, '<f8', (self.float_end - self.float_start) // 8, self.float_start
        )

    def index(self, offset: int) -> int:
        return (offset - self.float_start) // 8

    def read_stamp(self, data: bytes) -> int:
        sec, nanosec = _TIME.unpack_from(data, self.stamp)
        return sec * 1_000_000_000 + nanosec

    @staticmethod
    def read_f64(data: bytes, offset: int, count: int) -> np.ndarray:
        return np.frombuffer(data, '<f8', count, offset)

    def _put(self, offset: int, values) -> None:
        if type(values) is not np.ndarray or values.dtype != np.float64:
            values = np.asarray(values, dtype=np.float64)
        put(self.view, offset, values)

    def _stamp(self, ns: int) -> None:
        _TIME.pack_into(self.buf, self.stamp, *divmod(int(ns), 1_000_000_000))

    def _fill(self, ns: int, at0=0, v0=None, at1=0, v1=None, at2=0, v2=None) -> None:
        """The stamp and up to three float fields in one compiled call (``put_stamped``): the
        same bytes as ``_stamp`` and ``_put`` each (a stamp ``_TIME`` cannot hold raises as
        there)."""
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        if not -0x80000000 <= sec <= 0x7FFFFFFF:
            _TIME.pack_into(self.buf, self.stamp, sec, nanosec)  # raises struct.error
        put_stamped(
            self.view, self.stamp, sec, nanosec,
            at0, _f64(v0), at1, _f64(v1), at2, _f64(v2),
        )  # fmt: skip


_NONE = np.empty(0)


def _f64(values) -> np.ndarray:
    """``values`` as float64 for ``put`` (no copy when they are; None: nothing to write)."""
    if values is None:
        return _NONE
    if type(values) is not np.ndarray or values.dtype != np.float64:
        return np.asarray(values, dtype=np.float64)
    return values


# --- rosgraph_msgs/Clock -------------------------------------------------------------------------


def read_clock(data: bytes) -> int:
    """rosgraph_msgs/Clock → ns."""
    return Reader(data).time_ns()


class ClockEncoder(_Template):
    def __init__(self):
        w = Writer()
        super().__init__(w, w.time())

    def encode(self, ns: int) -> bytes:
        self._stamp(ns)
        return bytes(self.buf)


# --- sensor_msgs/JointState ----------------------------------------------------------------------


def read_joint_state(data: bytes):
    """sensor_msgs/JointState → (stamp ns, frame_id, names [bytes], position, velocity, effort)."""
    r = Reader(data)
    stamp, frame = r.header()
    names = r.strings()
    return stamp, frame, names, r.f64_seq(), r.f64_seq(), r.f64_seq()


class JointStateEncoder(_Template):
    """JointState with fixed names; ``position``, ``velocity``, ``effort`` present or empty."""

    def __init__(self, names, frame_id: str = '', position=True, velocity=True, effort=True):
        w = Writer()
        stamp = w.header(frame_id)
        w.strings(list(names))
        n = len(names)
        self.offsets = tuple(w.f64_seq(n if on else 0) for on in (position, velocity, effort))
        self.present = (position, velocity, effort)
        super().__init__(w, stamp)

    def encode(self, stamp_ns: int, position=None, velocity=None, effort=None) -> bytes:
        (a, b, c), (pa, pb, pc) = self.offsets, self.present
        if (pa and position is None) or (pb and velocity is None) or (pc and effort is None):
            self._stamp(stamp_ns)  # a present field without values: fails as ``_put`` does
            for offset, on, values in zip(
                self.offsets, self.present, (position, velocity, effort), strict=True
            ):
                if on:
                    self._put(offset, values)
        self._fill(
            stamp_ns, a, position if pa else None, b, velocity if pb else None,
            c, effort if pc else None,
        )  # fmt: skip
        return bytes(self.buf)


# --- geometry_msgs/PoseStamped, TwistStamped -----------------------------------------------------


def read_pose_stamped(data: bytes):
    """PoseStamped → (stamp ns, frame_id, (7,) [x, y, z, qx, qy, qz, qw])."""
    r = Reader(data)
    stamp, frame = r.header()
    return stamp, frame, r.f64s(7)


def read_twist_stamped(data: bytes):
    """TwistStamped → (stamp ns, frame_id, (6,) [vx, vy, vz, wx, wy, wz])."""
    r = Reader(data)
    stamp, frame = r.header()
    return stamp, frame, r.f64s(6)


class Vector7Encoder(_Template):
    """PoseStamped (7 floats: position, quaternion) or TwistStamped (6 floats) in ``frame_id``."""

    def __init__(self, frame_id: str, count: int):
        w = Writer()
        stamp = w.header(frame_id)
        self.offset = w.f64s(count)
        super().__init__(w, stamp)

    def encode(self, stamp_ns: int, values) -> bytes:
        self._stamp(stamp_ns)
        self._put(self.offset, values)
        return bytes(self.buf)


def pose_stamped_encoder(frame_id: str) -> Vector7Encoder:
    return Vector7Encoder(frame_id, 7)


def twist_stamped_encoder(frame_id: str) -> Vector7Encoder:
    return Vector7Encoder(frame_id, 6)


def pose_with_covariance_encoder(frame_id: str) -> Vector7Encoder:
    """geometry_msgs/PoseWithCovarianceStamped: 43 floats, the pose (position, quaternion) then
    the 6x6 covariance row-major (x, y, z, rotation about x, y, z), contiguous after the
    header."""
    return Vector7Encoder(frame_id, 43)


# --- trajectory_msgs/MultiDOFJointTrajectory (the platform reference) ----------------------------


def read_multidof_trajectory(data: bytes):
    """MultiDOFJointTrajectory → (stamp ns, frame_id, joint_names, points), each point
    (transforms (n, 7), velocities (m, 6), accelerations (k, 6), time_from_start ns)."""
    r = Reader(data)
    stamp, frame = r.header()
    names = r.strings()
    points = []
    for _ in range(r.u32()):
        transforms = r.f64s(7 * r.u32()).reshape(-1, 7)
        velocities = r.f64s(6 * r.u32()).reshape(-1, 6)
        accelerations = r.f64s(6 * r.u32()).reshape(-1, 6)
        points.append((transforms, velocities, accelerations, r.time_ns()))
    return stamp, frame, names, points


class ReferenceEncoder(_Template):
    """One-point MultiDOFJointTrajectory: one transform, twist, acceleration; time_from_start 0."""

    def __init__(self, frame_id: str, joint_name: str):
        w = Writer()
        stamp = w.header(frame_id)
        w.strings([joint_name])
        w.u32(1)
        w.u32(1)
        self.transform = w.f64s(7)
        w.u32(1)
        self.velocity = w.f64s(6)
        w.u32(1)
        self.acceleration = w.f64s(6)
        w.time(0, variable=False)
        super().__init__(w, stamp)

    def encode(self, stamp_ns: int, position, quaternion, twist, acceleration) -> bytes:
        self._stamp(stamp_ns)
        self._put(self.transform, position)
        self._put(self.transform + 24, quaternion)
        self._put(self.velocity, twist)
        self._put(self.acceleration, acceleration)
        return bytes(self.buf)


# --- trajectory_msgs/JointTrajectory (the legs reference) ----------------------------------------


def read_joint_trajectory(data: bytes):
    """JointTrajectory → (stamp ns, frame_id, joint_names, points), each point (positions,
    velocities, accelerations, effort, time_from_start ns)."""
    r = Reader(data)
    stamp, frame = r.header()
    names = r.strings()
    points = []
    for _ in range(r.u32()):
        points.append((r.f64_seq(), r.f64_seq(), r.f64_seq(), r.f64_seq(), r.time_ns()))
    return stamp, frame, names, points


class LegsReferenceEncoder(_Template):
    """One-point JointTrajectory: lengths, rates, accelerations (no effort), time_from_start 0."""

    def __init__(self, names, frame_id: str = ''):
        w = Writer()
        stamp = w.header(frame_id)
        w.strings(list(names))
        w.u32(1)
        n = len(names)
        self.offsets = (w.f64_seq(n), w.f64_seq(n), w.f64_seq(n))
        w.f64_seq(0)
        w.time(0, variable=False)
        super().__init__(w, stamp)

    def encode(self, stamp_ns: int, lengths, rates, accelerations) -> bytes:
        self._stamp(stamp_ns)
        for offset, values in zip(self.offsets, (lengths, rates, accelerations), strict=True):
            self._put(offset, values)
        return bytes(self.buf)


# --- visualization_msgs/MarkerArray (the plant's view of the machine) ----------------------------

# visualization_msgs/Marker constants (Marker.msg)
MARKER_LINE_STRIP = 4
MARKER_LINE_LIST = 5
MARKER_ADD = 0


class MarkerSpec(NamedTuple):
    """One marker of a :class:`MarkerArrayEncoder` (see :meth:`Writer.marker`)."""

    ns: str
    id: int
    type: int
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]
    points: np.ndarray | int
    """(n, 3) m, fixed; or the number of points each encode refills."""


class MarkerArrayEncoder:
    """A MarkerArray of fixed markers in one frame whose stamps (all the same) and moving points
    are refilled per message; everything else is written once.

    Attributes
    ----------
    count : int
        Moving points per message, over all markers in order.
    constant, variable : tuple of (start, end)
        The byte spans of the layout (:class:`Writer`); the rest is alignment padding (zeros).
    """

    __slots__ = ('blocks', 'buf', 'constant', 'count', 'stamps', 'variable', 'view')

    def __init__(self, frame_id: str, markers):
        w = Writer()
        w.u32(len(markers))
        stamps, blocks, count = [], [], 0
        for m in markers:
            stamp, at = w.marker(frame_id, m.ns, m.id, m.type, m.scale, m.color, m.points)
            stamps.append(stamp)
            if isinstance(m.points, int) and m.points:
                blocks.append((at, at + 24 * m.points, 24 * count, 24 * (count + m.points)))
                count += m.points
        self.buf = w.buf
        self.view = np.frombuffer(self.buf, np.uint8)
        self.stamps = tuple(stamps)
        self.blocks = tuple(blocks)
        self.count = count
        self.constant, self.variable = tuple(w.constant), tuple(w.variable)

    def encode(self, stamp_ns: int, points: np.ndarray) -> bytes:
        """The message with every header stamped ``stamp_ns`` and ``points`` ((count, 3) m, the
        moving points of the markers in order)."""
        buf, pack = self.buf, _TIME.pack_into
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        for at in self.stamps:
            pack(buf, at, sec, nanosec)
        src = np.ascontiguousarray(points, dtype='<f8').reshape(-1).view(np.uint8)
        if len(src) != 24 * self.count:
            raise ValueError(f'{self.count} points expected, got {len(src) // 24}')
        view = self.view
        for a, b, c, d in self.blocks:
            view[a:b] = src[c:d]
        return bytes(buf)


# --- fast readers: a template match, else the generic reader -----------------------------------


class JointStateReader:
    """Reads the JointStates of one name list quickly (``read_joint_state`` for anything else)."""

    def __init__(self, names):
        self.names = [n.encode() for n in names]
        self.empty = np.empty(0)
        n = len(names)
        self.layouts = []
        for present in ((True, True, True), (False, False, True)):
            t = JointStateEncoder(names, '', *present)
            slices = tuple(
                slice(t.index(off), t.index(off) + n) if on else None
                for off, on in zip(t.offsets, present, strict=True)
            )
            self.layouts.append((t, slices))

    def __call__(self, data: bytes):
        """(stamp ns, names [bytes], position, velocity, effort); the fast path returns views."""
        for t, slices in self.layouts:
            if t.matches(data):
                block = t.floats(data)
                arrays = [block[s] if s is not None else self.empty for s in slices]
                return (t.read_stamp(data), self.names, *arrays)
        stamp, _, names, pos, vel, eff = read_joint_state(data)
        return stamp, names, pos, vel, eff


class StampedVectorReader:
    """Reads PoseStamped (7 floats) or TwistStamped (6) in one frame quickly."""

    def __init__(self, frame_id: str, count: int):
        self.template = Vector7Encoder(frame_id, count)
        self.frame = frame_id.encode()
        self.count = count
        self.fallback = read_pose_stamped if count == 7 else read_twist_stamped

    def __call__(self, data: bytes):
        """(stamp ns, frame_id bytes, values (count,))."""
        t = self.template
        if t.matches(data):
            return t.read_stamp(data), self.frame, t.floats(data)
        return self.fallback(data)


class ReferenceReader:
    """Reads one-point references of one frame and joint name quickly."""

    def __init__(self, frame_id: str, joint_name: str):
        t = self.template = ReferenceEncoder(frame_id, joint_name)
        self.frame = frame_id.encode()
        self.names = [joint_name.encode()]
        self.slices = (
            slice(t.index(t.transform), t.index(t.transform) + 7),
            slice(t.index(t.velocity), t.index(t.velocity) + 6),
            slice(t.index(t.acceleration), t.index(t.acceleration) + 6),
        )

    def __call__(self, data: bytes):
        """Like ``read_multidof_trajectory``."""
        t = self.template
        if t.matches(data):
            block = t.floats(data)
            a, b, c = self.slices
            point = (block[a].reshape(1, 7), block[b].reshape(1, 6), block[c].reshape(1, 6), 0)
            return t.read_stamp(data), self.frame, self.names, [point]
        return read_multidof_trajectory(data)
