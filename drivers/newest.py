"""The newest reading a driver's thread produced, handed to ``read()`` once each (no queue lag)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Newest(Generic[T]):
    """A one-slot mailbox: ``put()`` replaces, ``take()`` waits for a reading it has not returned yet."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: T | None = None
        self._seq = self._taken = 0

    def put(self, value: T) -> None:
        """The thread's new reading (the previous one, if not taken, is dropped)."""
        with self._cond:
            self._value = value
            self._seq += 1
            self._cond.notify_all()

    def take(self, timeout: float | None, ended: Callable[[], bool]) -> T | None:
        """The next reading; None after ``timeout`` s or as soon as ``ended()`` (closed, lost)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > self._taken or ended(), timeout) or ended():
                return None
            self._taken = self._seq
            return self._value

    def wake(self) -> None:
        """Let a waiting ``take()`` see that the device ended."""
        with self._cond:
            self._cond.notify_all()
