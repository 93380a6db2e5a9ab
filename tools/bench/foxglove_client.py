"""A Foxglove WebSocket client written from the protocol's public spec (``foxglove.websocket.v1``),
not from the SDK: what the tests and ``lira-hw bench view`` connect to ``lira-hw view`` with.

The spec's subprotocol is ``foxglove.websocket.v1``, the name Foxglove Studio 1.x and Lichtblick offer;
foxglove-sdk's servers take its successor name ``foxglove.sdk.v1`` (the same messages). The client
offers both by default, as the Foxglove app does, or the ones asked for (to stand in for one app), and
keeps the one the server chose in ``subprotocol``. Like the apps, it subscribes again to a topic whose
channel the server advertises anew.

Text frames are JSON objects with an ``op``; binary frames start with a one-byte opcode: 0x01 message
data (uint32 subscription id, uint64 log time in ns, payload), 0x02 time (uint64 ns), little-endian.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from typing import Any

from lira_hw.errors import DriverNotAvailable

try:
    from websockets.sync.client import ClientConnection, connect
except ImportError as exc:
    raise DriverNotAvailable(
        f"the Foxglove client needs {exc.name}; install it with: pip install 'lira-hw[dev]'"
    ) from None

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
TIME = 0x02


@dataclass(frozen=True)
class Frame:
    """One message data frame: the subscription it answers, its log time [ns] and payload."""

    subscription: int
    log_time: int
    payload: bytes


class FoxgloveClient:
    """Connects, keeps the server info, the advertised channels, and the frames of its subscriptions."""

    def __init__(self, url: str, timeout: float = 30.0, subprotocols: tuple[str, ...] = SUBPROTOCOLS) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws: ClientConnection = connect(
                    url, subprotocols=list(subprotocols), open_timeout=5, legacy=True
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # by topic
        self.frames: list[Frame] = []
        self.times: list[int] = []
        self.statuses: list[dict[str, Any]] = []
        self._topics: dict[int, str] = {}  # subscription id -> topic
        self._wanted: set[str] = set()  # topics subscribed to
        self._next_id = 1

    def receive(self, timeout: float) -> bool:
        """Handle one frame; False when none came within ``timeout``."""
        try:
            data = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        if isinstance(data, str):
            msg = json.loads(data)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
                again = {c["topic"] for c in msg["channels"]} & self._wanted
                if again:  # advertised anew (a new schema): subscribe to the new channel
                    self.subscribe(*sorted(again))
            elif msg["op"] == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            elif msg["op"] == "status":
                self.statuses.append(msg)
        elif data[0] == MESSAGE_DATA:
            subscription, log_time = struct.unpack_from("<IQ", data, 1)
            self.frames.append(Frame(subscription, log_time, bytes(data[13:])))
        elif data[0] == TIME:
            self.times.append(struct.unpack_from("<Q", data, 1)[0])
        return True

    def until(self, predicate, timeout: float = 30.0) -> bool:
        """Receive until ``predicate()`` holds; False after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.receive(min(left, 0.5))
        return True

    def subscribe(self, *topics: str) -> None:
        """Subscribe to advertised ``topics`` (one subscription id each)."""
        subs = []
        for topic in topics:
            sid, self._next_id = self._next_id, self._next_id + 1
            self._topics[sid] = topic
            self._wanted.add(topic)
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def received(self, topic: str) -> list[Frame]:
        """The frames received so far on ``topic``."""
        return [f for f in self.frames if self._topics.get(f.subscription) == topic]

    def close(self) -> None:
        """Close the connection."""
        self.ws.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
