"""The Zenoh bus: sessions, topic keys and QoS, publishers, latest-value subscriptions, presence.

Keys are ``lira/<robot>/<topic>``; payloads are CDR-encoded ROS 2 messages (see ``lira_hw.msgs``).
By default a session is a peer that listens on loopback only with multicast scouting off: the first
``lira-hw`` process on a machine binds the rendezvous port ``bus.port``, later ones connect to it and
gossip finds the rest, so local processes meet with no setup and nothing outside the machine can
reach them. Always use a session as a context manager: an unclosed zenoh session hangs at exit.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Self

import zenoh

from lira_hw import msgs
from lira_hw.config import Config
from lira_hw.errors import ConfigError, LiraError, ProtocolError

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class Topic:
    """A topic's message type and how it travels: priority, congestion policy, express."""

    msgtype: str
    priority: zenoh.Priority = field(default_factory=lambda: zenoh.Priority.DATA)
    block: bool = False  # BLOCK instead of DROP when the link is congested: for what must not be lost
    express: bool = False


_COMMAND = {"priority": zenoh.Priority.REAL_TIME, "block": True, "express": True}
_RECORD = {"priority": zenoh.Priority.DATA, "block": True}

TOPICS: dict[str, Topic] = {
    "scan": Topic("sensor_msgs/msg/LaserScan"),
    "image": Topic("sensor_msgs/msg/Image"),
    "image/compressed": Topic("sensor_msgs/msg/CompressedImage", priority=zenoh.Priority.DATA_LOW),
    "joy": Topic("sensor_msgs/msg/Joy", priority=zenoh.Priority.INTERACTIVE_HIGH, express=True),
    "odom": Topic("nav_msgs/msg/Odometry"),
    "battery": Topic("sensor_msgs/msg/BatteryState", priority=zenoh.Priority.DATA_LOW),
    "range/fl": Topic("sensor_msgs/msg/Range"),
    "range/fr": Topic("sensor_msgs/msg/Range"),
    "range/rl": Topic("sensor_msgs/msg/Range"),
    "range/rr": Topic("sensor_msgs/msg/Range"),
    "imu": Topic("sensor_msgs/msg/Imu"),
    "cmd_vel": Topic("geometry_msgs/msg/Twist", **_COMMAND),
    "leds": Topic("std_msgs/msg/Bool", **_COMMAND),
    "clock": Topic("rosgraph_msgs/msg/Clock", **_RECORD),
    "decision": Topic("lira_msgs/msg/Decision", **_RECORD),
    "ground_truth": Topic("lira_msgs/msg/GroundTruth", **_RECORD),
}


def topic(name: str) -> Topic:
    """The topic called ``name``; ``LiraError`` listing the known ones otherwise."""
    try:
        return TOPICS[name]
    except KeyError:
        raise LiraError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}") from None


def zenoh_config(config: Config, *, listen_rendezvous: bool) -> zenoh.Config:
    """The zenoh config of a session from ``[bus]``: loopback rendezvous plus configured endpoints."""
    bus = config["bus"]
    rendezvous = f"tcp/127.0.0.1:{bus['port']}"
    listen = [rendezvous if listen_rendezvous else "tcp/127.0.0.1:0", *bus["listen"]]
    connect = [*([] if listen_rendezvous else [rendezvous]), *bus["connect"]]
    zc = zenoh.Config()
    try:
        zc.insert_json5("mode", json.dumps(bus["mode"]))
        zc.insert_json5("listen/endpoints", json.dumps(listen))
        zc.insert_json5("connect/endpoints", json.dumps(connect))
        zc.insert_json5("scouting/multicast/enabled", json.dumps(bool(bus["multicast_scouting"])))
        zc.insert_json5("scouting/gossip/enabled", "true")
        zc.insert_json5("transport/shared_memory/enabled", json.dumps(bool(bus["shared_memory"])))
    except zenoh.ZError as exc:
        raise ConfigError("bus", f"zenoh refused the config: {exc}") from None
    return zc


class Latest:
    """The latest decoded message of a topic and when it arrived; cheap to read from a control loop."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: tuple[Any, float] | None = None
        self.count = 0

    def _set(self, msg: Any) -> None:
        with self._cond:
            self._value = (msg, time.monotonic())
            self.count += 1
            self._cond.notify_all()

    def get(self) -> tuple[Any, float] | None:
        """``(message, monotonic receive time)`` of the latest message, or None before the first."""
        return self._value

    def wait(self, timeout: float, newer_than: float | None = None) -> Any | None:
        """The latest message once one has come (stamped after ``newer_than`` if given), or None."""

        def ready() -> bool:
            if self._value is None:
                return False
            if newer_than is None:
                return True
            stamp = msgs.stamp_of(self._value[0])
            return stamp is not None and stamp > newer_than - 1e-9

        with self._cond:
            if not self._cond.wait_for(ready, timeout):
                return None
            return self._value[0]  # type: ignore[index]

    def age(self) -> float:
        """Seconds since the latest message arrived (inf before the first)."""
        value = self._value
        return float("inf") if value is None else time.monotonic() - value[1]


class Publisher:
    """Publishes messages of one topic with the topic's QoS; counts what it sent."""

    def __init__(self, session: zenoh.Session, key: str, spec: Topic) -> None:
        self.key = key
        self.spec = spec
        self.sent = 0
        self._pub = session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_CDR.with_schema(spec.msgtype),
            congestion_control=zenoh.CongestionControl.BLOCK if spec.block else zenoh.CongestionControl.DROP,
            priority=spec.priority,
            express=spec.express,
        )

    def put(self, msg: Any) -> None:
        """Encode and send ``msg``; ``ValueError`` when it is not of the topic's type."""
        if msg.__msgtype__ != self.spec.msgtype:
            raise ValueError(f"{self.key} carries {self.spec.msgtype}, not {msg.__msgtype__}")
        self._pub.put(msgs.encode(msg))
        self.sent += 1

    def put_raw(self, payload: bytes) -> None:
        """Send already-encoded CDR bytes (replay)."""
        self._pub.put(payload)
        self.sent += 1

    @property
    def matched(self) -> bool:
        """True when at least one subscriber is listening."""
        return bool(self._pub.matching_status.matching)


class Presence:
    """A device's liveliness token; ``withdraw()`` (idempotent) says the device went away."""

    def __init__(self, session: Session, token: Any) -> None:
        self._session = session
        self._token: Any | None = token

    def withdraw(self) -> None:
        """Undeclare the token: the device is no longer alive."""
        token, self._token = self._token, None
        if token is not None:
            with contextlib.suppress(ValueError):
                self._session._tokens.remove(self)
            token.undeclare()


class Session:
    """A zenoh session bound to one robot's keys. Use it with ``with``."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.robot = config["robot"]["name"]
        self.prefix = f"lira/{self.robot}"
        self.received: Counter[str] = Counter()
        self.malformed: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._tokens: list[Any] = []
        self._subscribers: list[Any] = []
        try:
            self._z = zenoh.open(zenoh_config(config, listen_rendezvous=True))
        except zenoh.ZError:
            # Another process holds the rendezvous port: join it.
            self._z = zenoh.open(zenoh_config(config, listen_rendezvous=False))

    # -- keys

    def key(self, name: str) -> str:
        """``lira/<robot>/<name>``."""
        return f"{self.prefix}/{name}"

    def topic_of(self, key: str) -> str:
        """The topic name of a key of this robot."""
        return str(key)[len(self.prefix) + 1 :]

    # -- publish and subscribe

    def publisher(self, name: str) -> Publisher:
        """A publisher for topic ``name`` with its QoS."""
        return Publisher(self._z, self.key(name), topic(name))

    def subscribe(self, name: str, callback: Callable[[Any], None]) -> None:
        """Call ``callback(msg)`` for each well-formed message of ``name``; malformed ones are counted.

        The callback runs on a zenoh thread: keep it tiny (store, set an event) or it slows the session.
        """
        spec = topic(name)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = msgs.decode(sample.payload.to_bytes(), spec.msgtype)
            except ProtocolError as exc:
                with self._lock:
                    self.malformed[name] += 1
                LOG.warning("dropped a malformed %s message: %s", name, exc)
                return
            with self._lock:
                self.received[name] += 1
            try:
                callback(msg)
            except Exception:
                LOG.exception("subscriber of %s failed", name)

        self._subscribers.append(self._z.declare_subscriber(self.key(name), on_sample))

    def latest(self, name: str) -> Latest:
        """A latest-value channel for ``name``: the control loop reads it without waiting."""
        latest = Latest()
        self.subscribe(name, latest._set)
        return latest

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """Raw samples of any key expression under this robot (recorder, topic lister)."""
        self._subscribers.append(self._z.declare_subscriber(self.key(key_expr), callback))

    # -- presence

    def presence(self, device: str) -> Presence:
        """Declare that ``device`` is alive until ``withdraw()`` on the result or the session closes."""
        token = Presence(self, self._z.liveliness().declare_token(self.key(f"alive/{device}")))
        self._tokens.append(token)
        return token

    def alive(self, timeout: float = 0.5) -> set[str]:
        """Devices of this robot that are alive now."""
        replies = self._z.liveliness().get(self.key("alive/**"), timeout=timeout)
        prefix = self.key("alive/")
        return {str(r.ok.key_expr)[len(prefix) :] for r in replies if r.ok is not None}

    @property
    def zenoh(self) -> zenoh.Session:
        """The underlying zenoh session, for what this wrapper does not cover."""
        return self._z

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent."""
        for token in list(self._tokens):
            token.withdraw()
        self._subscribers.clear()
        self._z.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(config: Config) -> Session:
    """Open a session as ``[bus]`` says; use it with ``with``."""
    return Session(config)
