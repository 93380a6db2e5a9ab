"""systemd's notify protocol without libsystemd: one datagram per message to ``$NOTIFY_SOCKET``.

A ``Type=notify`` unit learns from READY=1 that the service is up, and with ``WatchdogSec=`` restarts
it when WATCHDOG=1 stops coming. Outside systemd (no ``$NOTIFY_SOCKET``) every call does nothing.
The socket may be a path or an abstract name written with a leading ``@``.
"""

from __future__ import annotations

import contextlib
import os
import socket


class Notifier:
    """Sends sd_notify messages to the socket systemd gave this process, if any."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET", "")
        self.address = "\0" + address[1:] if address.startswith("@") else address
        self.watchdog_interval = _watchdog_interval(env)
        self._socket: socket.socket | None = None
        if self.address:
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @property
    def enabled(self) -> bool:
        """True when running under systemd's notify protocol."""
        return self._socket is not None

    def send(self, *fields: str) -> bool:
        """Send ``KEY=VALUE`` lines as one message; False when not under systemd or the send failed."""
        if self._socket is None:
            return False
        try:
            self._socket.sendto("\n".join(fields).encode(), self.address)
        except OSError:
            return False
        return True

    def ready(self, status: str = "") -> bool:
        """READY=1 (with a STATUS= line when given): start-up is done."""
        return self.send("READY=1", *((f"STATUS={status}",) if status else ()))

    def ping(self) -> bool:
        """WATCHDOG=1: the service is still healthy."""
        return self.send("WATCHDOG=1")

    def status(self, text: str) -> bool:
        """STATUS=: one line ``systemctl status`` shows."""
        return self.send(f"STATUS={text}")

    def stopping(self) -> bool:
        """STOPPING=1: shutting down on purpose."""
        return self.send("STOPPING=1")

    def close(self) -> None:
        """Release the socket."""
        if self._socket is not None:
            with contextlib.suppress(OSError):
                self._socket.close()
            self._socket = None


def _watchdog_interval(env: dict[str, str] | os._Environ[str]) -> float | None:
    """``WatchdogSec`` in seconds when systemd expects pings from this very process, else None."""
    usec, pid = env.get("WATCHDOG_USEC", ""), env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) == 0 or (pid and pid != str(os.getpid())):
        return None
    return int(usec) / 1e6
