"""visualization_msgs/MarkerArray of the machine for Foxglove/RViz (the plant's
``visualization/markers``)."""

from __future__ import annotations

import struct

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from hexapod_kinematics.ros.conversions import BASE_FRAME, ns_to_stamp


def _point(v) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


class MarkerBuilder:
    """visualization_msgs/MarkerArray of the machine: base and platform outlines, six legs
    (cylinder part and rod part), in ``hexapod_base`` so Foxglove/RViz show it moving."""

    def __init__(
        self,
        base_points: np.ndarray,
        platform_points: np.ndarray,
        leg_radius: float,
        cylinder_length: float,
    ):
        self.A = np.asarray(base_points, dtype=float)
        self.B = np.asarray(platform_points, dtype=float)
        self.radius = float(leg_radius)
        self.cylinder_length = float(cylinder_length)
        self.msg = MarkerArray()
        lifetime = Duration(sec=0, nanosec=0)
        specs = [
            ('base', Marker.LINE_STRIP, (0.5, 0.5, 0.5, 1.0), 0.004),
            ('platform', Marker.LINE_STRIP, (0.1, 0.4, 0.9, 1.0), 0.004),
            ('cylinders', Marker.LINE_LIST, (0.8, 0.5, 0.1, 1.0), 2.0 * self.radius),
            ('rods', Marker.LINE_LIST, (0.8, 0.8, 0.8, 1.0), self.radius),
        ]
        for i, (ns, kind, rgba, width) in enumerate(specs):
            m = Marker()
            m.header.frame_id = BASE_FRAME
            m.ns = ns
            m.id = i
            m.type = kind
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = width
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            m.lifetime = lifetime
            self.msg.markers.append(m)
        closed = [*range(6), 0]
        self.msg.markers[0].points = [_point(self.A[i]) for i in closed]

        # The moving points: platform outline (7), cylinders (12), rods (12).
        for m, count in zip(self.msg.markers[1:], (7, 12, 12), strict=True):
            m.points = [Point() for _ in range(count)]
        self._template, self._stamps, self._floats = self._locate()

    def _moving(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(31, 3) m: the platform outline, then cylinder and rod end points."""
        Bw = p + self.B @ R.T
        legs = Bw - self.A
        n = legs / np.linalg.norm(legs, axis=1)[:, None]
        split = self.A + self.cylinder_length * n
        cyl = np.empty((12, 3))
        rod = np.empty((12, 3))
        cyl[0::2], cyl[1::2] = self.A, split
        rod[0::2], rod[1::2] = split, Bw
        return np.vstack([Bw[[*range(6), 0]], cyl, rod])

    def _locate(self):
        """Serialise once with sentinel values and find where the stamps and moving points sit,
        so ``encode`` writes only those bytes (MarkerArray serialisation is ~80 µs here)."""
        from rclpy.serialization import serialize_message

        points = [pt for m in self.msg.markers[1:] for pt in m.points]
        sentinel = [1.2345e-200 * (i + 1) for i in range(3 * len(points))]  # distinct, odd values
        for k, pt in enumerate(points):
            pt.x, pt.y, pt.z = sentinel[3 * k : 3 * k + 3]
        for k, m in enumerate(self.msg.markers):
            m.header.stamp.sec, m.header.stamp.nanosec = 1_900_000_000 + k, 987_654_321
        data = serialize_message(self.msg)
        floats = np.array([data.find(np.float64(v).tobytes()) for v in sentinel])
        stamps = [
            data.find(struct.pack('<iI', 1_900_000_000 + k, 987_654_321))
            for k in range(len(self.msg.markers))
        ]
        if min(floats) < 0 or min(stamps) < 0 or np.any(np.diff(floats[0::3]) <= 0):
            raise RuntimeError('marker template: sentinel values not found')
        return bytearray(data), stamps, floats

    def encode(self, t_ns: int, p: np.ndarray, R: np.ndarray) -> bytes:
        """CDR bytes of the markers at pose (p, R)."""
        buf = self._template
        sec, nanosec = divmod(int(t_ns), 1_000_000_000)
        for at in self._stamps:
            struct.pack_into('<iI', buf, at, sec, nanosec)
        xyz = self._moving(p, R).ravel()
        view = np.frombuffer(buf, np.uint8)
        for k, at in enumerate(self._floats):
            view[at : at + 8] = xyz[k : k + 1].view(np.uint8)
        return bytes(buf)

    def update(self, t_ns: int, p: np.ndarray, R: np.ndarray) -> MarkerArray:
        """The markers at pose (p, R) as a message (tests, tools); the plant uses ``encode``."""
        for m in self.msg.markers:
            ns_to_stamp(t_ns, m.header.stamp)
        points = [pt for m in self.msg.markers[1:] for pt in m.points]
        for pt, v in zip(points, self._moving(p, R), strict=True):
            pt.x, pt.y, pt.z = float(v[0]), float(v[1]), float(v[2])
        return self.msg
