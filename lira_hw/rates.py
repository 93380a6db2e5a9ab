"""Message counts and rates per topic over a sliding window, for live status tables."""

from __future__ import annotations

import threading
import time
from collections import Counter, deque


class TopicRates:
    """Counts events per topic and reports the rate over the last ``window`` seconds; thread-safe."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self.counts: Counter[str] = Counter()
        self._times: dict[str, deque[float]] = {}
        self._lock = threading.Lock()
        self._start = time.monotonic()

    def tick(self, topic: str) -> None:
        """Count one event of ``topic`` now."""
        now = time.monotonic()
        with self._lock:
            self.counts[topic] += 1
            times = self._times.setdefault(topic, deque())
            times.append(now)
            self._trim(times, now)

    def _trim(self, times: deque[float], now: float) -> None:
        while times and times[0] < now - self.window:
            times.popleft()

    def rate(self, topic: str) -> float:
        """Events per second of ``topic`` over the window (or since the start, if that is shorter)."""
        now = time.monotonic()
        with self._lock:
            times = self._times.get(topic)
            if not times:
                return 0.0
            self._trim(times, now)
            span = min(self.window, now - self._start)
            return len(times) / span if span > 0 else 0.0

    def age(self, topic: str) -> float | None:
        """Seconds since the last event of ``topic`` within the window; None when there was none."""
        with self._lock:
            times = self._times.get(topic)
            return time.monotonic() - times[-1] if times else None

    def topics(self) -> list[str]:
        """Every topic seen so far, sorted."""
        with self._lock:
            return sorted(self.counts)

    def summary(self) -> str:
        """``"scan 10.0 Hz (52), odom 20.0 Hz (104)"``: one line for a log."""
        return ", ".join(f"{t} {self.rate(t):.1f} Hz ({self.counts[t]})" for t in self.topics()) or "nothing"
