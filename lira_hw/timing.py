"""Waiting, done once: a ``Deadline`` for wait loops and a ``Backoff`` for retries.

The wall clock is never used to wait: both run on ``time.monotonic()``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class Deadline:
    """A moment ``seconds`` from now: how much is ``left()``, and whether it ``expired``."""

    def __init__(self, seconds: float) -> None:
        self.at = time.monotonic() + seconds

    def left(self) -> float:
        """Seconds until the deadline (0 once it passed)."""
        return max(0.0, self.at - time.monotonic())

    @property
    def expired(self) -> bool:
        """True once the deadline passed."""
        return time.monotonic() >= self.at


def wait_until(
    predicate: Callable[[], object],
    timeout: float,
    *,
    poll: float = 0.01,
    stop: threading.Event | None = None,
) -> bool:
    """Poll ``predicate()`` every ``poll`` s until it holds; False after ``timeout`` s or once ``stop``
    is set."""
    deadline = Deadline(timeout)
    while not predicate():
        if deadline.expired or (stop is not None and stop.is_set()):
            return False
        if stop is not None:
            stop.wait(min(poll, deadline.left()))
        else:
            time.sleep(min(poll, deadline.left()))
    return True


class Backoff:
    """Exponential backoff: each ``next()`` wait doubles from ``first`` up to ``longest``; ``reset()`` it
    once the thing works again."""

    def __init__(self, first: float, longest: float) -> None:
        if not 0 < first <= longest:
            raise ValueError(f"backoff needs 0 < first <= longest, got {first}, {longest}")
        self.first, self.longest = first, longest
        self._wait = first

    @property
    def wait(self) -> float:
        """The wait ``next()`` returns next."""
        return self._wait

    def next(self) -> float:
        """The wait before this attempt; the one after it is twice as long (at most ``longest``)."""
        wait, self._wait = self._wait, min(self._wait * 2, self.longest)
        return wait

    def reset(self) -> None:
        """Start again from ``first``."""
        self._wait = self.first
