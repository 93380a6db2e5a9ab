"""A serial port that survives being unplugged: reads and writes never raise, it reopens with backoff.

Shared by the ROSbot and RPLiDAR drivers. ``port`` is a device path or any pyserial URL:
``spy:///dev/ttyROSBOT`` dumps the traffic to stderr, ``socket://host:port`` and ``rfc2217://host:port``
reach a remote port, ``loop://`` echoes. Modem-control lines (DTR) may be missing (a pty, some
USB adapters answer ENOTTY): that is reported once as "no modem control" and otherwise ignored.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import threading
import time

import serial

log = logging.getLogger(__name__)


class SerialLink:
    """A pyserial port opened lazily and reopened with exponential backoff after any I/O error."""

    def __init__(
        self,
        port: str,
        baudrate: int,
        *,
        timeout: float = 0.02,
        dtr: bool | None = None,
        backoff: tuple[float, float] = (0.1, 2.0),
    ) -> None:
        self.port = port
        self.baudrate = int(baudrate)
        self.timeout = timeout
        self.initial_dtr = dtr
        self.backoff_min, self.backoff_max = backoff
        self.opens = 0
        self.failures = 0
        self.modem_control = True
        self.last_error = ""
        self._serial: serial.Serial | None = None
        self._backoff = self.backoff_min
        self._next_try = 0.0
        self._write_lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._serial is not None

    def open(self) -> bool:
        """Open the port unless a backoff is running; True when it is open now."""
        if self._serial is not None:
            return True
        now = time.monotonic()
        if now < self._next_try:
            return False
        try:
            ser = serial.serial_for_url(
                self.port, self.baudrate, timeout=self.timeout, write_timeout=1.0, do_not_open=True
            )
            if self.initial_dtr is not None:
                ser.dtr = self.initial_dtr  # applied during open; pyserial ignores ENOTTY there
            ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._failed(f"cannot open {self.port}: {exc}")
            return False
        self._serial = ser
        self._backoff = self.backoff_min
        self.opens += 1
        log.info("opened %s at %d baud", self.port, self.baudrate)
        return True

    def close(self) -> None:
        """Close the port (it reopens on the next ``open()``)."""
        ser, self._serial = self._serial, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def read(self, size: int = 4096) -> bytes:
        """What is waiting (at least one byte, or nothing after the timeout); b"" when closed or lost."""
        ser = self._serial
        if ser is None:
            return b""
        try:
            return ser.read(max(1, min(size, ser.in_waiting)))
        except (serial.SerialException, OSError, TypeError) as exc:
            self._lost(f"read failed on {self.port}: {exc}")
            return b""

    def write(self, data: bytes) -> bool:
        """Write ``data`` in one call; False when the port is closed or the write failed."""
        ser = self._serial
        if ser is None:
            return False
        try:
            with self._write_lock:
                ser.write(data)
            return True
        except (serial.SerialException, OSError) as exc:
            self._lost(f"write failed on {self.port}: {exc}")
            return False

    def flush_input(self) -> None:
        """Drop what is waiting in the input buffer."""
        ser = self._serial
        if ser is not None:
            try:
                ser.reset_input_buffer()
            except (serial.SerialException, OSError) as exc:
                self._lost(f"flush failed on {self.port}: {exc}")

    def set_dtr(self, value: bool) -> bool:
        """Set DTR; False when the port has no modem control (ENOTTY/EINVAL) or is closed."""
        ser = self._serial
        if ser is None or not self.modem_control:
            return False
        try:
            ser.dtr = value
            return True
        except OSError as exc:
            if exc.errno in (errno.ENOTTY, errno.EINVAL):
                self.modem_control = False
                log.info("%s has no modem control (DTR): %s", self.port, exc.strerror)
                return False
            self._lost(f"setting DTR failed on {self.port}: {exc}")
            return False

    def _lost(self, reason: str) -> None:
        log.warning("%s; reopening", reason)
        self.close()
        self._failed(reason)

    def _failed(self, reason: str) -> None:
        self.failures += 1
        self.last_error = reason
        self._next_try = time.monotonic() + self._backoff
        self._backoff = min(self._backoff * 2, self.backoff_max)
