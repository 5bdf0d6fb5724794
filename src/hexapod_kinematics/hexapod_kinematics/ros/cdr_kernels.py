"""The loop's fixed-layout messages read and written by compiled code (numba), no Python per field.

``cdr.py`` knows the layouts: each encoder is a byte template with the offsets of its stamp and
float fields (``_Template``). Here the same templates are read and written in one compiled call
per message: a message is accepted when it has the template's length and constant bytes (names,
frame, counts: ``_Template.spans``), its floats are finite, and its quaternion (if any) is unit
within ``rotations.QUATERNION_UNIT_TOLERANCE`` (the one check, ``primitives.quaternion_status``).
A message that does not match the template (from another writer, whose padding is arbitrary, or
with its names in another order) is the generic reader's in ``conversions``, which also says
precisely what is wrong.

Arrays: ``data`` is ``np.frombuffer(message_bytes, np.uint8)``; ``buf`` an encoder's template as a
writable uint8 view (``_Template.view``). Float fields may sit at offsets that are not 8-aligned
in memory (CDR aligns relative to the 4-byte header): numba reads and writes them through byte
views, which x86-64 allows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.primitives import (
    ERR_POSE_NONFINITE,
    matrix_from_quaternion,
    quaternion_from_matrix,
    quaternion_status,
)
from hexapod_kinematics.primitives import OK as P_OK
from hexapod_kinematics.rotations import QUATERNION_UNIT_TOLERANCE

OK = 0
BAD_LAYOUT = 1  # length or constant bytes differ from the template: use the generic reader
NON_FINITE = 2
NOT_UNIT = 3


@njit(cache=True)
def matches(data, const, spans) -> bool:  # pragma: no cover - compiled
    """``data`` has the template's length and its bytes in every constant span."""
    if data.shape[0] != const.shape[0]:
        return False
    for j in range(spans.shape[0]):
        for i in range(spans[j, 0], spans[j, 1]):
            if data[i] != const[i]:
                return False
    return True


@njit(cache=True)
def read_stamp(data, at) -> int:  # pragma: no cover - compiled
    """builtin_interfaces/Time at byte ``at`` as ns."""
    sec = data[at : at + 4].view(np.int32)[0]
    nanosec = data[at + 4 : at + 8].view(np.uint32)[0]
    return np.int64(sec) * 1_000_000_000 + np.int64(nanosec)


@njit(cache=True)
def write_stamp(buf, at, ns) -> None:  # pragma: no cover - compiled
    sec = ns // 1_000_000_000
    buf[at : at + 4].view(np.int32)[0] = sec
    buf[at + 4 : at + 8].view(np.uint32)[0] = ns - sec * 1_000_000_000


@njit(cache=True)
def f64(data, at, n):  # pragma: no cover - compiled
    """The ``n`` float64 at byte ``at`` (a view)."""
    return data[at : at + 8 * n].view(np.float64)


@njit(cache=True)
def finite(values) -> bool:  # pragma: no cover - compiled
    s = 0.0
    for i in range(values.shape[0]):
        s += values[i]
    return math.isfinite(s)


@njit(cache=True)
def _verdict(status) -> int:  # pragma: no cover - compiled
    """This module's code for a ``primitives`` status (OK, non-finite, not unit)."""
    if status == P_OK:
        return OK
    return NON_FINITE if status == ERR_POSE_NONFINITE else NOT_UNIT


@njit(cache=True)
def put(buf, at, values) -> None:  # pragma: no cover - compiled
    """``values`` as float64 at byte ``at`` of ``buf``."""
    dst = buf[at : at + 8 * values.shape[0]].view(np.float64)
    for i in range(values.shape[0]):
        dst[i] = values[i]


@njit(cache=True)
def put_pose(buf, at, p, R) -> None:  # pragma: no cover - compiled
    """Position (3,) then the quaternion (x, y, z, w), w >= 0, of R at byte ``at``."""
    dst = buf[at : at + 56].view(np.float64)
    for i in range(3):
        dst[i] = p[i]
    quaternion_from_matrix(R, dst, 3)


@njit(cache=True)
def _put_time(buf, at, sec, nanosec) -> None:  # pragma: no cover - compiled
    """builtin_interfaces/Time (int32 sec, uint32 nanosec, little-endian) at byte ``at``."""
    buf[at : at + 4].view(np.int32)[0] = sec
    buf[at + 4 : at + 8].view(np.uint32)[0] = nanosec


@njit(cache=True)
def put_stamped(
    buf, stamp_at, sec, nanosec, at0, v0, at1, v1, at2, v2
) -> None:  # pragma: no cover
    """One message's variable fields in one call: the stamp, then up to three float fields
    (``put`` each; an empty array writes nothing). The caller checked that sec/nanosec fit."""
    _put_time(buf, stamp_at, sec, nanosec)
    put(buf, at0, v0)
    put(buf, at1, v1)
    put(buf, at2, v2)


# --- whole messages -------------------------------------------------------------------------


@njit(cache=True)
def read_pose(data, const, spans, stamp_at, at, p, R):  # pragma: no cover - compiled
    """PoseStamped of the template's frame: (status, stamp ns); fills p (3,) and R (3, 3)."""
    if not matches(data, const, spans):
        return BAD_LAYOUT, 0
    v = f64(data, at, 7)
    if not finite(v[:3]):
        return NON_FINITE, 0
    st = _verdict(quaternion_status(v[3:], QUATERNION_UNIT_TOLERANCE))
    if st != OK:
        return st, 0
    for i in range(3):
        p[i] = v[i]
    matrix_from_quaternion(v[3:], R)
    return OK, read_stamp(data, stamp_at)


@njit(cache=True)
def read_vector(data, const, spans, stamp_at, at, out):  # pragma: no cover - compiled
    """A stamped float vector (TwistStamped: 6): (status, stamp ns); fills ``out``."""
    if not matches(data, const, spans):
        return BAD_LAYOUT, 0
    v = f64(data, at, out.shape[0])
    if not finite(v):
        return NON_FINITE, 0
    for i in range(out.shape[0]):
        out[i] = v[i]
    return OK, read_stamp(data, stamp_at)


@njit(cache=True)
def read_reference(
    data, const, spans, stamp_at, at_transform, at_twist, at_accel, p, R, twist, accel
):  # pragma: no cover - compiled
    """One-point platform reference: (status, stamp ns); fills p, R, twist (6,), accel (6,)."""
    if not matches(data, const, spans):
        return BAD_LAYOUT, 0
    t = f64(data, at_transform, 7)
    w = f64(data, at_twist, 6)
    a = f64(data, at_accel, 6)
    if not (finite(t[:3]) and finite(w) and finite(a)):
        return NON_FINITE, 0
    st = _verdict(quaternion_status(t[3:], QUATERNION_UNIT_TOLERANCE))
    if st != OK:
        return st, 0
    for i in range(3):
        p[i] = t[i]
    matrix_from_quaternion(t[3:], R)
    for i in range(6):
        twist[i] = w[i]
        accel[i] = a[i]
    return OK, read_stamp(data, stamp_at)


@njit(cache=True)
def read_legs(data, const, spans, stamp_at, offsets, out):  # pragma: no cover - compiled
    """A JointState (or legs JointTrajectory) of the template's names: (status, stamp ns); the
    fields at ``offsets`` (k,) into the rows of ``out`` (k, 6)."""
    if not matches(data, const, spans):
        return BAD_LAYOUT, 0
    for j in range(offsets.shape[0]):
        v = f64(data, offsets[j], 6)
        if not finite(v):
            return NON_FINITE, 0
        for i in range(6):
            out[j, i] = v[i]
    return OK, read_stamp(data, stamp_at)
