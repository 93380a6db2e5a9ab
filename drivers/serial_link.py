"""A serial port that says when it is gone: any I/O error closes it and raises ``DeviceLost``.

Shared by the ROSbot and RPLiDAR drivers. ``port`` is a device path or any pyserial URL:
``spy:///dev/ttyROSBOT`` dumps the traffic to stderr, ``socket://host:port`` and ``rfc2217://host:port``
reach a remote port, ``loop://`` echoes. It never reopens itself: the driver reports the loss and
the driver node's supervisor opens the device again. Modem-control lines (DTR) may be missing (a pty,
some USB adapters answer ENOTTY): that is reported once as "no modem control" and otherwise ignored.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import termios
import threading

import serial

from lira_hw.errors import DeviceError, DeviceLost

log = logging.getLogger(__name__)

# What pyserial lets through when the far end vanishes: termios.error is no OSError (a pty's tcflush).
IO_ERRORS = (serial.SerialException, OSError, termios.error)


class SerialLink:
    """A pyserial port (by path or URL) opened once; the first I/O error closes it for good."""

    def __init__(self, port: str, baudrate: int, *, timeout: float = 0.02, dtr: bool | None = None) -> None:
        self.port = port
        self.baudrate = int(baudrate)
        self.timeout = timeout
        self.initial_dtr = dtr
        self.modem_control = True
        self.lost = ""  # why the port went away, once it did
        self._serial: serial.Serial | None = None
        self._write_lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._serial is not None

    def open(self, device: str, hint: str) -> None:
        """Open the port; a ``DeviceError`` naming the device, the port and what to check when that fails."""
        try:
            ser = serial.serial_for_url(
                self.port, self.baudrate, timeout=self.timeout, write_timeout=1.0, do_not_open=True
            )
            if self.initial_dtr is not None:
                ser.dtr = self.initial_dtr  # applied during open; pyserial ignores ENOTTY there
            ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(
                f"{device}: cannot open {self.port}: {exc} ({hint} try `lira-hw probe`)"
            ) from None
        self._serial = ser
        log.info("opened %s at %d baud", self.port, self.baudrate)

    def close(self) -> None:
        """Close the port; again does nothing."""
        ser, self._serial = self._serial, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def read(self, size: int = 4096) -> bytes:
        """What is waiting (at least one byte, or nothing after the timeout)."""
        ser = self._port()
        try:
            return ser.read(max(1, min(size, ser.in_waiting)))
        except (*IO_ERRORS, TypeError) as exc:
            raise self._gone(f"read failed on {self.port}: {exc}") from None

    def write(self, data: bytes) -> None:
        """Write ``data`` in one call."""
        ser = self._port()
        try:
            with self._write_lock:
                ser.write(data)
        except IO_ERRORS as exc:
            raise self._gone(f"write failed on {self.port}: {exc}") from None

    def flush_input(self) -> None:
        """Drop what is waiting in the input buffer."""
        ser = self._port()
        try:
            ser.reset_input_buffer()
        except IO_ERRORS as exc:
            raise self._gone(f"flush failed on {self.port}: {exc}") from None

    def set_dtr(self, value: bool) -> bool:
        """Set DTR; False when the port has no modem control (ENOTTY/EINVAL)."""
        ser = self._port()
        if not self.modem_control:
            return False
        try:
            ser.dtr = value
            return True
        except OSError as exc:
            if exc.errno in (errno.ENOTTY, errno.EINVAL):
                self.modem_control = False
                log.info("%s has no modem control (DTR): %s", self.port, exc.strerror)
                return False
            raise self._gone(f"setting DTR failed on {self.port}: {exc}") from None

    def _port(self) -> serial.Serial:
        ser = self._serial
        if ser is None:
            raise DeviceLost(self.lost or f"{self.port} is not open")
        return ser

    def _gone(self, reason: str) -> DeviceLost:
        self.lost = reason
        self.close()
        return DeviceLost(reason)
