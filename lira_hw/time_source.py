"""Where a node's time comes from: the simulator's ``clock`` topic or the wall clock, as rclpy's TimeSource.

``sim`` ticks once per new clock message, at its time, and ages a message by its stamp against that
time; ``wall`` ticks every period of the wall clock and ages a message by when it arrived; ``auto`` is
``wall`` until the first clock message, then ``sim`` for good: silence on the clock topic is a paused
simulator, never a reason to guess that time is the wall's again.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from lira_hw import bus, msgs

MODES = ("auto", "sim", "wall")


class TimeSource:
    """The ticks and message ages of one node, on the clock of ``mode`` (``teach.clock``)."""

    def __init__(self, mode: str, clock: bus.Latest, period: float) -> None:
        if mode not in MODES:
            raise ValueError(f"time source must be one of {', '.join(MODES)}, got {mode!r}")
        self.mode = mode
        self.period = period
        self._clock = clock
        self._sim = mode == "sim"
        self._last = -math.inf  # the latest sim time ticked on
        self._next_wall = time.monotonic()

    @property
    def sim(self) -> bool:
        """True while time is the simulator's."""
        return self._sim

    def next_tick(self, stop: threading.Event) -> float | None:
        """Wait for the next tick and return its time (sim or epoch seconds); None when there was none
        within about one period, or ``stop`` was set."""
        if self._sim:
            return self._sim_tick(self.period)
        wait = self._next_wall - time.monotonic()
        if self.mode == "auto":
            stamp = self._sim_tick(max(0.0, wait))
            if stamp is not None:
                self._sim = True  # a simulator publishes its clock: its time from now on
                return stamp
        elif wait > 0 and stop.wait(wait):
            return None
        now = time.monotonic()
        if now < self._next_wall or stop.is_set():
            return None
        self._next_wall = max(self._next_wall + self.period, now)
        return time.time()

    def _sim_tick(self, timeout: float) -> float | None:
        msg = self._clock.wait(timeout=timeout, newer_than=self._last + 1e-6)
        if msg is None:
            return None
        self._last = msgs.seconds(msg.clock)
        return self._last

    def age(self, latest: bus.Latest, msg: Any, now: float) -> float:
        """How old ``msg`` (the latest of ``latest``) is at tick time ``now``."""
        if not self._sim:
            return latest.age()
        sent = msgs.stamp_of(msg)
        return math.inf if sent is None else now - sent
