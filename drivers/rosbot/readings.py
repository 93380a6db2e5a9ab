"""What both ROSbot drivers keep from their reader thread: the latest readings, behind one lock.

The rosserial and the micro-ROS base fill the same fields from their own messages; this mixin
serves them through ``Base`` (battery, ranges, IMU), adds the wheel joint states and button
presses, runs the reader thread, waits for the firmware, and assembles the framing counters every
driver reports.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from drivers.serial_link import SerialLink
from lira_hw.errors import DeviceLost
from lira_hw.interfaces import DeviceState, Imu, Range
from lira_hw.timing import wait_until

RANGE_NAMES = ("fl", "fr", "rl", "rr")
log = logging.getLogger(__name__)


class LatestReadings:
    """The latest battery, ranges, IMU, joint states and button presses of a ROSbot firmware."""

    connected: bool
    link: SerialLink
    _closed: bool
    _lost: str
    _serve: Callable[[], None]  # read the port and serve the firmware until stopped
    _recover: Callable[[], None]  # after a bug in _serve: count it, forget the session
    _lose: Callable[[str], None]

    def _init_readings(self) -> None:
        self._reader_stop = threading.Event()
        self._reader: threading.Thread | None = None
        self._state_lock = threading.Lock()
        self._voltage: float | None = None
        self._range: dict[str, Range] = {}
        self._imu_value: Imu | None = None
        self._joints: tuple[float, dict[str, float]] | None = None
        self.button_presses: deque[tuple[float, int]] = deque(maxlen=20)

    def _start_reader(self, name: str) -> None:
        """Open the port and start the reader thread (``_run``)."""
        self.link.open("ROSbot base", "is the CORE2 connected?")
        self._reader = threading.Thread(target=self._run, name=name, daemon=True)
        self._reader.start()

    def _run(self) -> None:
        """The reader thread: a lost port ends it (the owner reopens); a bug is logged and recovered from."""
        while not self._reader_stop.is_set():
            try:
                self._serve()
            except DeviceLost as exc:
                self._lose(str(exc))
                return
            except Exception:  # a bug must not end the reader
                log.exception("%s reader failed; serving the next session", type(self).__name__)
                self._recover()
                self._reader_stop.wait(0.1)

    def _stop_reader(self) -> None:
        self._reader_stop.set()
        if self._reader is not None:
            self._reader.join(timeout=2.0)

    def _link_state(self) -> DeviceState:
        return DeviceState.UP if self.connected else DeviceState.CONNECTING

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
