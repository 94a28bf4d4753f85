"""Throttled logging at the loop's rate: one message of a kind per interval.

rclpy's own ``throttle_duration_sec`` costs too much a call for a loop at 1 kHz
(docs/nodes.md, "Topics: history and bytes"); the nodes use it only where a message is rare,
and :class:`LogThrottle` in the loop.
"""

import math
import time

LOG_THROTTLE = 1.0  # [s] between repeated warnings of one kind


class LogThrottle:
    """Whether a message of kind ``key`` may be logged now: once per ``throttle`` [s].

    Call it as ``throttle(key)`` or ``throttle(key, interval)``; it keeps the steady time of
    each kind's last message.
    """

    def __init__(self):
        self._logged = {}  # log key -> steady time of its last message [s]

    def __call__(self, key, throttle=LOG_THROTTLE):
        """Return True, and note the time, if ``key`` was last logged ``throttle`` [s] ago."""
        now = time.monotonic()
        if now - self._logged.get(key, -math.inf) < throttle:
            return False
        self._logged[key] = now
        return True
