"""Per-message kernels of the kinematics nodes: CDR bytes in, CDR bytes out, one compiled call.

Each is the whole hot path of a node's callback: read the message (``cdr_kernels``: the loop's
layout, finite values, unit quaternion), compute (the direct kinematics of ``dk_compiled``, the
leg motion of ``ik_compiled``), and write the answer into the node's preallocated encoder
template, so that the node's Python only publishes ``bytes(template)``. A message of another
layout returns ``LAYOUT`` and the node takes the generic path (``conversions``), which also
explains every rejection.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hexapod_kinematics.dk_compiled import (
    CERT_VALID,
    CONVERGED,
    OUT_P,
    OUT_R,
    P_ACCEPT,
    P_CERTIFY,
    P_TRACK,
    TRACK_REFUSED,
    dk_solve,
    dk_track,
    dk_twist,
)
from hexapod_kinematics.ik_compiled import leg_motion
from hexapod_kinematics.ros import cdr_kernels as ck

LAYOUT = -10
"""Not the loop's layout: the node's generic path decides (and says why it is refused)."""
NON_FINITE = -11
OUT_OF_ORDER = -12
NOT_UNIT = -13
OUTSIDE = -14
AHEAD = -15
UNCERTIFIED = -16
"""Solved, but the tracking test refused the estimate: nothing written (it is withheld)."""
NO_START = -17
"""No certified pose yet: nothing solved; the node runs ``DirectKinematics.start``."""
UNCERTIFIED_KEPT = -18
"""Solved, refused by the tracking test, and written anyway (``accept_uncertified``)."""


@njit(cache=True, error_model='numpy')
def observe(
    data, const, spans, stamp_at, at_rho, at_rate, last, max_gap, dk, twist,
    pose, pose_stamp_at, pose_at, twist_out, twist_stamp_at, twist_at,
):  # fmt: skip  # pragma: no cover - compiled
    """The observer's tick: a JointState (leg lengths and rates) → the direct kinematics (warm
    started in ``dk``, the ``DirectKinematics`` buffer) → the tracking-safety test
    (``dk_compiled.dk_track``, when configured) → the pose and twist messages.

    ``last`` (2,) int64: the stamps of the last solved measurement (the ``stamps.StampStream``
    cell) and of the last certified one, updated here; the test's dt is the time since the last
    certified one. ``max_gap``: ns a stamp may be ahead of ``last[0]``.
    Returns (code, stamp): ``dk_compiled.CONVERGED`` (both messages written), another
    ``dk_compiled.REASONS`` index (the solve failed), a negative ``dk_compiled`` input code, or
    ``LAYOUT``, ``NON_FINITE``, ``OUT_OF_ORDER`` (older than ``last[0]``), ``AHEAD`` (more than
    ``max_gap`` after it), ``NO_START`` (no certified pose yet): nothing solved; ``UNCERTIFIED``
    (refused, nothing written) or ``UNCERTIFIED_KEPT`` (refused, written anyway).
    """
    if not ck.matches(data, const, spans):
        return LAYOUT, 0
    rho = ck.f64(data, at_rho, 6)
    rates = ck.f64(data, at_rate, 6)
    if not (ck.finite(rho) and ck.finite(rates)):
        return NON_FINITE, 0
    stamp = ck.read_stamp(data, stamp_at)
    if stamp < last[0]:
        return OUT_OF_ORDER, stamp
    if last[0] >= 0 and stamp > last[0] + max_gap:
        return AHEAD, stamp
    tracked = dk[P_TRACK] != 0.0 and dk[P_CERTIFY] != 0.0
    if tracked and dk[CERT_VALID] == 0.0:
        return NO_START, stamp
    code = dk_solve(dk, rho)
    if code != CONVERGED:
        return code, stamp
    last[0] = stamp
    result = CONVERGED
    if tracked:
        if dk_track(dk, (stamp - last[1]) * 1e-9) == TRACK_REFUSED:
            if dk[P_ACCEPT] == 0.0:
                return UNCERTIFIED, stamp
            result = UNCERTIFIED_KEPT
        last[1] = stamp
    dk_twist(dk, rates, twist)
    ck.write_stamp(pose, pose_stamp_at, stamp)
    ck.put_pose(pose, pose_at, dk[OUT_P : OUT_P + 3], dk[OUT_R : OUT_R + 9].reshape(3, 3))
    ck.write_stamp(twist_out, twist_stamp_at, stamp)
    ck.put(twist_out, twist_at, twist)
    return result, stamp


@njit(cache=True)
def leg_references(
    data, const, spans, stamp_at, at_transform, at_twist, at_accel, A, B, rho_min, rho_max,
    p, R, twist, accel, motion, out, out_stamp_at, out_fields,
):  # fmt: skip  # pragma: no cover - compiled
    """The IK node's tick: a platform reference → leg lengths, rates, accelerations (Merlet eq.
    3.10, 5.13 and the digest's corrected ρ̈) → the legs' JointTrajectory.

    Returns (code, stamp, leg): 0 (written), ``OUTSIDE`` (``leg`` would leave its stroke; the
    lengths are in ``motion[0]``), ``LAYOUT``, ``NON_FINITE`` or ``NOT_UNIT``.
    """
    status, stamp = ck.read_reference(
        data, const, spans, stamp_at, at_transform, at_twist, at_accel, p, R, twist, accel
    )
    if status == ck.BAD_LAYOUT:
        return LAYOUT, 0, -1
    if status == ck.NON_FINITE:
        return NON_FINITE, 0, -1
    if status == ck.NOT_UNIT:
        return NOT_UNIT, 0, -1
    leg_motion(A, B, p, R, twist, accel, motion)
    for i in range(6):
        if motion[0, i] < rho_min[i] or motion[0, i] > rho_max[i]:
            return OUTSIDE, stamp, i
    ck.write_stamp(out, out_stamp_at, stamp)
    for j in range(3):
        ck.put(out, out_fields[j], motion[j])
    return 0, stamp, -1


def as_bytes_view(data: bytes) -> np.ndarray:
    """The uint8 view of a message the kernels read."""
    return np.frombuffer(data, np.uint8)
