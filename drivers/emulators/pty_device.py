"""A device at the far end of a pty: the driver opens ``port`` like a real serial port.

``unplug()`` closes the pty as a pulled USB cable would (the driver's reads fail), ``replug()`` makes
a new one; with ``link`` the device keeps a stable symlink to it, as a udev rule would.
Subclasses implement ``on_bytes(data, now)`` (what the driver sent) and ``tick(now)`` (time passing).
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from pathlib import Path
from typing import Self

from lira_hw.timing import Deadline


class PtyDevice:
    """A pty pair served by one thread; ``write`` never blocks (bytes that do not fit are dropped)."""

    def __init__(self, *, link: str | Path | None = None, tick: float = 0.002) -> None:
        self.link = Path(link) if link is not None else None
        self.tick_period = tick
        self.lock = threading.RLock()
        self.dropped_bytes = 0
        self.written_bytes = 0
        self.plugs = 0
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> str:
        """What the driver opens: the stable link if there is one, else the pty's slave name."""
        return str(self.link) if self.link is not None else self._slave_name

    @property
    def plugged(self) -> bool:
        """True while the pty exists."""
        return self._master is not None

    def start(self) -> Self:
        """Plug in and start serving."""
        self.replug()
        self._thread = threading.Thread(target=self._loop, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and remove the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.unplug()

    def unplug(self) -> None:
        """Remove the pty (and the link) as an unplugged cable would."""
        with self.lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None
            if self.link is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.link.unlink()
            self.on_unplug()

    def replug(self) -> None:
        """Make a new pty (the device is back, freshly powered)."""
        with self.lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)  # raw from the start: no echo or newline mangling before the driver opens
            os.set_blocking(master, False)
            self._master, self._slave, self._slave_name = master, slave, os.ttyname(slave)
            if self.link is not None:
                tmp = self.link.with_name(self.link.name + ".tmp")
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                tmp.symlink_to(self._slave_name)
                os.replace(tmp, self.link)
            self.plugs += 1
            self.on_plug()

    def write(self, data: bytes) -> int:
        """Send bytes to the driver; what the pty cannot take now is lost (a UART overrun)."""
        with self.lock:
            if self._master is None or not data:
                return 0
            try:
                n = os.write(self._master, data)
            except (BlockingIOError, OSError):
                n = 0
            self.written_bytes += n
            self.dropped_bytes += len(data) - n
            return n

    def write_all(self, data: bytes, timeout: float = 5.0) -> bool:
        """Send every byte, waiting for the driver to read (for bulk streams); False on timeout."""
        view = memoryview(data)
        deadline = Deadline(timeout)
        while view:
            with self.lock:
                if self._master is None:
                    return False
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    n = 0
                except OSError:
                    return False
            self.written_bytes += n
            view = view[n:]
            if view:
                if deadline.expired or self._stop.is_set():
                    return False
                time.sleep(0.0005)
        return True

    def _loop(self) -> None:
        while not self._stop.is_set():
            master = self._master
            if master is None:
                time.sleep(self.tick_period)
                continue
            try:
                ready, _, _ = select.select([master], [], [], self.tick_period)
                data = os.read(master, 65536) if ready else b""
            except (OSError, ValueError):
                data = b""
                time.sleep(self.tick_period)
            now = time.monotonic()
            with self.lock:
                if data:
                    self.on_bytes(data, now)
                self.tick(now)

    def on_bytes(self, data: bytes, now: float) -> None:
        """Bytes the driver wrote."""

    def tick(self, now: float) -> None:
        """Called every ``tick`` seconds while serving."""

    def on_plug(self) -> None:
        """The pty was (re)created: reset to power-on state."""

    def on_unplug(self) -> None:
        """The pty went away."""

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
