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


def publish_time_ns(data: bytes, fallback: int) -> int:
    """The leading stamp of a stamped type's CDR payload as an MCAP publish time, or
    ``fallback`` (the log time) when it cannot be one: a payload too short to hold a stamp, or a
    negative stamp (MCAP times are unsigned). A log records what was sent, however malformed: a
    rogue publisher must never stop the recorder (issue 11, found by the fuzzer)."""
    try:
        t = cdr.read_stamp(data)
    except cdr.CdrError:
        return fallback
    return t if t >= 0 else fallback
