"""Publish times without decoding: which message types start with their stamp
(:func:`hexapod_kinematics.msgdefs.starts_with_stamp`, shared with the live view), and reading it
from the CDR (through :mod:`hexapod_kinematics.ros.cdr`, the one place that knows the layout)."""

from __future__ import annotations

from hexapod_kinematics.msgdefs import starts_with_stamp
from hexapod_kinematics.ros import cdr

__all__ = ['cdr_stamp_ns', 'starts_with_stamp']

cdr_stamp_ns = cdr.read_stamp
"""``cdr_stamp_ns(data) -> int``: the leading stamp of a CDR payload in ns (either byte order;
``cdr.CdrError`` if the payload is too short). Only meaningful when :func:`starts_with_stamp`
holds for the type."""
