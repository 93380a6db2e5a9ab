"""What both ROSbot drivers keep from their reader thread: the latest readings, behind one lock.

The rosserial and the micro-ROS base fill the same fields from their own messages; this mixin
serves them through ``Base`` (battery, ranges, IMU), adds the wheel joint states and button
presses, waits for the firmware, and assembles the framing counters every driver reports.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

from lira_hw.interfaces import Imu, Range
from lira_hw.timing import wait_until

RANGE_NAMES = ("fl", "fr", "rl", "rr")


class LatestReadings:
    """The latest battery, ranges, IMU, joint states and button presses of a ROSbot firmware."""

    connected: bool
    _closed: bool
    _lost: str

    def _init_readings(self) -> None:
        self._state_lock = threading.Lock()
        self._voltage: float | None = None
        self._range: dict[str, Range] = {}
        self._imu_value: Imu | None = None
        self._joints: tuple[float, dict[str, float]] | None = None
        self.button_presses: deque[tuple[float, int]] = deque(maxlen=20)

    def joint_states(self) -> tuple[float, dict[str, float]] | None:
        """(stamp, wheel angle [rad] by joint name) from the latest joint states the firmware sent."""
        with self._state_lock:
            return self._joints

    def wait_connected(self, timeout: float) -> bool:
        """Wait until the firmware is served on the current link; False after ``timeout`` s or once lost."""
        return wait_until(lambda: self.connected or self._closed or self._lost, timeout) and self.connected

    @staticmethod
    def _link_stats(parser: Any, *counts: dict[str, int]) -> dict[str, int]:
        """Frames, garbage bytes and bad frames of ``parser``, and the ``counts``."""
        merged = {"frames": parser.frames, "garbage_bytes": parser.garbage_bytes}
        merged["bad_frames"] = parser.bad_frames
        for c in counts:
            merged.update(c)
        return merged

    def _battery(self) -> float | None:
        with self._state_lock:
            return self._voltage

    def _ranges(self) -> list[Range]:
        with self._state_lock:
            return [self._range[n] for n in RANGE_NAMES if n in self._range]

    def _imu(self) -> Imu | None:
        with self._state_lock:
            return self._imu_value
