"""The driver node's health for systemd: READY=1 once every device was tried, WATCHDOG=1 while none hangs.

A device thread makes progress when its readings, opens or failures move on; one that shows none
for ``hang_after`` seconds (a driver stuck in a read, an open that never returns), or whose thread
ended, is hung, and the watchdog pings stop, so systemd restarts the node after ``WatchdogSec``.
``hang_after`` is half the watchdog interval, and never shorter than two reopen backoffs, so a
device that is merely unplugged (failing, waiting, retrying) still counts as alive.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Self

from lira_hw.nodes.driver import BACKOFF_MAX, DriverNode
from lira_hw.sdnotify import Notifier

LOG = logging.getLogger(__name__)


class Liveness:
    """Watches ``node``'s device threads and speaks sd_notify for it; ``with Liveness(node): ...``."""

    def __init__(self, node: DriverNode, notifier: Notifier | None = None) -> None:
        self.node = node
        self.notifier = notifier or Notifier()
        interval = self.notifier.watchdog_interval
        self.ping_period = interval / 2 if interval else 1.0
        self.hang_after = max(interval / 2 if interval else 0.0, 2 * BACKOFF_MAX)
        self.pings = 0
        self.ready = False
        now = time.monotonic()
        self._seen = {kind: (self._signature(kind), now) for kind in node.kinds}
        self._status = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def hung(self, now: float | None = None) -> list[str]:
        """The device kinds whose thread ended or made no progress for ``hang_after`` s."""
        now = time.monotonic() if now is None else now
        threads = self.node.threads
        out = []
        for kind in self.node.kinds:
            signature = self._signature(kind)
            if signature != self._seen[kind][0]:
                self._seen[kind] = (signature, now)
            if not threads[kind].is_alive() or now - self._seen[kind][1] > self.hang_after:
                out.append(kind)
        return out

    def _signature(self, kind: str) -> tuple[object, ...]:
        s = self.node.status[kind]
        return (s.state, s.readings, s.opens, s.failures)

    def step(self) -> None:
        """One look: READY once no device is still opening, STATUS on change, WATCHDOG unless one hangs."""
        states = {kind: status.state for kind, status in self.node.status.items()}
        hung = self.hung()
        text = ", ".join(f"{kind} {state}" for kind, state in states.items())
        if hung:
            text += f"; hung: {', '.join(hung)}"
        if not self.ready and "opening" not in states.values():
            self.ready = self.notifier.ready(text) or not self.notifier.enabled
        elif text != self._status:
            self.notifier.status(text)
        if text != self._status and hung:
            LOG.error("device thread hung (%s): no watchdog pings to systemd", ", ".join(hung))
        self._status = text
        if not hung and self.notifier.watchdog_interval and self.notifier.ping():
            self.pings += 1

    def _run(self) -> None:
        while not self._stop.wait(self.ping_period if self.ready else min(self.ping_period, 0.2)):
            self.step()

    def start(self) -> Self:
        """Watch from a thread of its own (only when run by systemd's notify protocol)."""
        if self.notifier.enabled:
            self._thread = threading.Thread(target=self._run, name="sd-notify", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop watching and say STOPPING=1."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self.notifier.stopping()
        self.notifier.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
