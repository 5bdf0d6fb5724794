"""visualization_msgs/MarkerArray of the machine for Foxglove/RViz (the plant's
``visualization/markers``), as CDR bytes: the layout is :mod:`hexapod_kinematics.ros.cdr`'s."""

from __future__ import annotations

import numpy as np

from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros.conversions import BASE_FRAME

# (ns, type, colour r g b a); the line widths follow from the leg radius
_BASE = ('base', cdr.MARKER_LINE_STRIP, (0.5, 0.5, 0.5, 1.0))
_PLATFORM = ('platform', cdr.MARKER_LINE_STRIP, (0.1, 0.4, 0.9, 1.0))
_CYLINDERS = ('cylinders', cdr.MARKER_LINE_LIST, (0.8, 0.5, 0.1, 1.0))
_RODS = ('rods', cdr.MARKER_LINE_LIST, (0.8, 0.8, 0.8, 1.0))
_OUTLINE = 0.004  # m, width of the base and platform outlines
_CLOSED = [*range(6), 0]  # the outlines' vertex order, back to the first


class MarkerBuilder:
    """visualization_msgs/MarkerArray of the machine: base and platform outlines, six legs
    (cylinder part and rod part), in ``hexapod_base`` so Foxglove/RViz show it moving.

    The base outline is fixed; each :meth:`encode` refills the four stamps and the 31 moving
    points (platform outline 7, cylinder and rod end points 12 each) in a template that
    :class:`~hexapod_kinematics.ros.cdr.MarkerArrayEncoder` lays out once.
    """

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
        markers = [
            (_BASE, _OUTLINE, self.A[_CLOSED]),
            (_PLATFORM, _OUTLINE, 7),
            (_CYLINDERS, 2.0 * self.radius, 12),
            (_RODS, self.radius, 12),
        ]
        self.encoder = cdr.MarkerArrayEncoder(
            BASE_FRAME,
            [
                cdr.MarkerSpec(ns, i, kind, (width, 0.0, 0.0), rgba, points)
                for i, ((ns, kind, rgba), width, points) in enumerate(markers)
            ],
        )
        self._moving_points = np.empty((31, 3))

    def _moving(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(31, 3) m: the platform outline, then cylinder and rod end points (pairs per leg)."""
        Bw = p + self.B @ R.T
        legs = Bw - self.A
        n = legs / np.linalg.norm(legs, axis=1)[:, None]
        split = self.A + self.cylinder_length * n
        out = self._moving_points
        out[:7] = Bw[_CLOSED]
        out[7:19:2], out[8:19:2] = self.A, split
        out[19::2], out[20::2] = split, Bw
        return out

    def encode(self, t_ns: int, p: np.ndarray, R: np.ndarray) -> bytes:
        """CDR bytes of the markers at pose (p (3,) m, R (3, 3)), every header stamped
        ``t_ns``."""
        return self.encoder.encode(t_ns, self._moving(p, R))
