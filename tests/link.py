"""A TCP link between two bus endpoints on loopback that a test can cut and restore, like a Wi-Fi drop.

``Link(target_port)`` listens on ``port`` and forwards every connection to ``target_port``. ``cut()``
resets every open connection (RST, as when the peer vanishes) and stops listening, so that reconnects
are refused; ``restore()`` listens again on the same port.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading


class Link:
    """A cuttable TCP forwarder from ``127.0.0.1:port`` to ``127.0.0.1:target_port``."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self._lock = threading.Lock()
        self._sockets: list[socket.socket] = []
        self._up = True
        self._listener = self._listen(0)
        self.port = self._listener.getsockname()[1]
        self.connections = 0

    def _listen(self, port: int) -> socket.socket:
        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", port))
        listener.listen()
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()
        return listener

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                near, _ = listener.accept()
            except OSError:
                return  # cut: the listener was closed
            try:
                far = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:
                near.close()
                continue
            with self._lock:
                if not self._up:  # accepted just as the link was cut
                    _reset(near, far)
                    continue
                self._sockets += [near, far]
                self.connections += 1
            for a, b in ((near, far), (far, near)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := src.recv(65536):
                dst.sendall(data)
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        """Reset every connection and refuse new ones."""
        with self._lock:
            self._up = False
            sockets, self._sockets = self._sockets, []
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)  # wakes accept() and stops listening
        self._listener.close()
        _reset(*sockets)

    def restore(self) -> None:
        """Accept connections again on the same port."""
        with self._lock:
            self._up = True
        self._listener = self._listen(self.port)

    def close(self) -> None:
        """Cut for good."""
        self.cut()


def _reset(*sockets: socket.socket) -> None:
    """Close with RST, as when the other side's machine vanished from the network."""
    for s in sockets:
        with contextlib.suppress(OSError):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            s.close()
