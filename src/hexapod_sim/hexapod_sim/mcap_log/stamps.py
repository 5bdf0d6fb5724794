"""Publish times without decoding: which message types start with their stamp, and reading it
from the CDR (through :mod:`hexapod_kinematics.ros.cdr`, the one place that knows the layout)."""

from __future__ import annotations

from hexapod_kinematics.ros import cdr

_STAMP_FIELD_TYPES = ('std_msgs/Header', 'std_msgs/msg/Header', 'Header')
_TIME_FIELD_TYPES = ('builtin_interfaces/Time', 'builtin_interfaces/msg/Time')


def starts_with_stamp(definition: str) -> bool:
    """True if the first field of a ros2msg definition is a ``std_msgs/Header`` (whose first
    field is the stamp) or a ``builtin_interfaces/Time``: then the serialised message starts with
    the stamp and :func:`cdr_stamp_ns` reads it without decoding."""
    for line in definition.split('\n'):
        if line.startswith('=' * 10):
            return False
        words = line.split('#', 1)[0].split()
        if len(words) < 2 or '=' in line.split('#', 1)[0]:  # blank, comment, constant
            continue
        return words[0] in _STAMP_FIELD_TYPES or words[0] in _TIME_FIELD_TYPES
    return False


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
