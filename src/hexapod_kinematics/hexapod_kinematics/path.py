"""The shape of a planned platform motion, as the trajectory generator hands it to the guard.

The trajectory generator (hexapod_control) plans; the guard (this package) verifies the whole path
before any motion. This module is the contract between them, so neither imports the other.

A path is sampled by time from its start. Its segments say where the exact straight-line check of
Merlet §7.7.1 applies (position linear in time's parameter, orientation constant) and where a
certified sampled check is needed (everything else). ``speed_bound`` bounds the platform speed over
the whole path; the certified check turns it into a Lipschitz bound on every margin.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import numpy as np

STRAIGHT = 'straight'
"""Segment kind: C moves on the line p_start → p_end, orientation constant ``rotation``."""
GENERAL = 'general'
"""Segment kind: any motion within ``speed_bound``."""


@dataclasses.dataclass(frozen=True)
class PathSegment:
    """One piece of a path, times in seconds from the path start.

    For ``kind == STRAIGHT``, ``p_start``, ``p_end`` (3,) m and ``rotation`` (3, 3) describe it
    exactly; for ``GENERAL`` they may be None.
    """

    t_start: float
    t_end: float
    kind: str
    p_start: np.ndarray | None = None
    p_end: np.ndarray | None = None
    rotation: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class PathSample:
    """The reference at one instant: pose, twist [V_C, Ω] (6,), acceleration (6,), base frame."""

    position: np.ndarray
    rotation: np.ndarray
    twist: np.ndarray
    acceleration: np.ndarray


class Path(Protocol):
    """A planned motion: what the guard verifies and what the generator follows."""

    @property
    def duration(self) -> float:
        """Seconds from the path start to its end (the platform is at rest at the end)."""

    @property
    def segments(self) -> Sequence[PathSegment]:
        """Consecutive segments covering [0, duration]."""

    @property
    def speed_bound(self) -> tuple[float, float]:
        """(sup ‖V_C‖ m/s, sup ‖Ω‖ rad/s) over the path: a proven bound, not an estimate."""

    def sample(self, t: float) -> PathSample:
        """The reference at ``t`` seconds from the start (clamped to [0, duration])."""
