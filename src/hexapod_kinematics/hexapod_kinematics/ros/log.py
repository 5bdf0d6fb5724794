"""Logging on the loop's path: throttled without inspecting the caller's frame."""

from __future__ import annotations

import time

from rclpy.node import Node


class ThrottledLog:
    """Log a message at most once per ``period`` s (wall clock), per level.

    rclpy's ``throttle_duration_sec`` still inspects the caller's stack frame on every call
    (~70 µs here), which is too much on a 1 kHz path; this checks the time first. Suppressed
    messages are counted and the count goes into the next one.
    """

    def __init__(self, node: Node, period: float = 1.0):
        self.logger = node.get_logger()
        self.period = float(period)
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, level: str, message: str) -> None:
        now = time.monotonic()
        if now - self.last.get(level, -1e9) < self.period:
            self.suppressed[level] = self.suppressed.get(level, 0) + 1
            return
        self.last[level] = now
        n = self.suppressed.pop(level, 0)
        text = f'{message} (+{n} similar suppressed)' if n else message
        # One call site per severity: rclpy refuses two severities from the same line.
        if level == 'error':
            self.logger.error(text)
        elif level == 'warning':
            self.logger.warning(text)
        else:
            self.logger.info(text)
