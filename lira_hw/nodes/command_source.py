"""One command source at a time: the driver node's guard against two controllers fighting over the base.

The first source to send ``cmd_vel`` holds the base as long as it keeps sending (a gap shorter than
``hold``, the base's command timeout); commands from any other source meanwhile are refused, counted
and reported once per source. Once the holder goes quiet for ``hold`` (the base has stopped by then),
the next source takes over. A source is the sending publisher's id (a ROS 2 node's GID in ROS 2 mode).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter
from collections.abc import Callable

LOG = logging.getLogger(__name__)


class CommandSources:
    """Decides per command whether its source may drive now; ``refused`` counts the others' commands."""

    def __init__(self, hold: float, name_of: Callable[[str], str] = str) -> None:
        self.hold = hold
        self.holder: str | None = None
        self.refused: Counter[str] = Counter()
        self._name_of = name_of
        self._last = -math.inf
        self._lock = threading.Lock()

    def accept(self, source: str, now: float) -> bool:
        """True when ``source`` may drive at ``now`` (monotonic s); it then holds the base."""
        with self._lock:
            if source == self.holder or self.holder is None or now - self._last >= self.hold:
                if self.holder not in (None, source):
                    LOG.warning(
                        "cmd_vel: %s drives now (%s went quiet)", self.name(source), self.name(self.holder)
                    )
                self.holder, self._last = source, now
                return True
            self.refused[source] += 1
            first = self.refused[source] == 1
        if first:
            LOG.warning(
                "cmd_vel from %s refused: %s is driving (counting the rest; free %.1f s after %s stops)",
                self.name(source),
                self.name(self.holder),
                self.hold,
                self.name(self.holder),
            )
        return False

    def name(self, source: str | None) -> str:
        """A source as people read it (a ROS 2 node name where known)."""
        return "nobody" if source is None else self._name_of(source)

    def summary(self) -> str:
        """``driving: X; refused: Y (n)``, for the status line."""
        with self._lock:
            refused = ", ".join(f"{self.name(s)} ({n})" for s, n in self.refused.items())
            holder = self.holder
        return f"driving: {self.name(holder)}" + (f"; refused: {refused}" if refused else "")
