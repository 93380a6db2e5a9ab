"""The Zenoh bus: sessions, topic keys and QoS, publishers, latest-value subscriptions, presence.

Keys are ``lira/<robot>/<topic>``; payloads are CDR-encoded ROS 2 messages (see ``lira_hw.msgs``).
By default a session is a peer that listens on loopback only with multicast scouting off: the first
``lira-hw`` process on a machine binds the rendezvous port ``bus.port`` (and ``bus.listen``), later
ones connect to it and gossip finds the rest, so local processes meet with no setup and nothing
outside the machine can reach them; remote access is mutual TLS (``lira_hw.tls``). A connection that
is refused ends the process with the likely reason. Always use a session as a context manager: an
unclosed zenoh session hangs at exit.

With ``bus.ros2`` a ``ros2.Ros2Codec`` names, stamps and checks samples as rmw_zenoh does instead, and
the first process opens ``bus.port`` as the zenoh router ROS 2 nodes expect.

Every sample's attachment says which publisher sent it (rmw_zenoh's in ROS 2 mode); commands
(``cmd_vel``, ``leds``) add their sender's time base; a hardware driver subscribes with
``wall_clock_only`` and drops what a simulated process sent. A simulated session gets
a bus of its own (``isolate``). ``claim`` makes a second driver or teach node of one robot refuse.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Self

import zenoh
import zenoh.ext

from lira_hw import msgs, ros2, tls
from lira_hw.config import Config, defaults
from lira_hw.errors import BusError, ConfigError, LiraError, ProtocolError

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class Topic:
    """A topic's message type and how it travels: priority, congestion policy, express."""

    msgtype: str
    priority: zenoh.Priority = field(default_factory=lambda: zenoh.Priority.DATA)
    block: bool = False  # BLOCK instead of DROP when the link is congested: for what must not be lost
    express: bool = False
    command: bool = False  # carries its sender's time base; a hardware driver obeys only wall-clock ones
    latched: bool = False  # a late subscriber still gets the last message (ROS 2's transient local)
    accepts: tuple[str, ...] = ()  # ROS 2 mode: more types a subscriber may take (Nav2's TwistStamped)


_COMMAND = {"priority": zenoh.Priority.REAL_TIME, "block": True, "express": True, "command": True}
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
    "cmd_vel": Topic("geometry_msgs/msg/Twist", accepts=("geometry_msgs/msg/TwistStamped",), **_COMMAND),
    "leds": Topic("std_msgs/msg/Bool", **_COMMAND),
    "clock": Topic("rosgraph_msgs/msg/Clock", **_RECORD),
    "decision": Topic("lira_msgs/msg/Decision", **_RECORD),
    "ground_truth": Topic("lira_msgs/msg/GroundTruth", **_RECORD),
    "tf": Topic("tf2_msgs/msg/TFMessage"),
    "tf_static": Topic("tf2_msgs/msg/TFMessage", latched=True),
    "course": Topic("visualization_msgs/msg/MarkerArray", priority=zenoh.Priority.DATA_LOW),
}


def topic(name: str) -> Topic:
    """The topic called ``name``; ``LiraError`` listing the known ones otherwise."""
    try:
        return TOPICS[name]
    except KeyError:
        raise LiraError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}") from None


CLOCK_WALL = b"lira:clock=wall"  # ends the attachment of a command sent on the wall clock
CLOCK_SIM = b"lira:clock=sim"  # ... and of one sent by a process on simulated time
CONNECT_TIMEOUT_MS = 3000  # a connect endpoint that does not answer by then ends the process
CLAIM_SETTLE = 1.0  # [s] a starting node watches for another of its kind before it goes on


@dataclass(frozen=True)
class Place:
    """Where a session sits on the bus: its zenoh mode and the endpoints it listens on and dials."""

    mode: str
    listen: tuple[str, ...]
    connect: tuple[str, ...]


def places(config: Config, *, owner: bool = False) -> list[Place]:
    """The places a session tries in turn: the first one zenoh opens is taken.

    On the machine of the bus the first process holds the loopback rendezvous ``bus.port``, later ones
    join it and gossip meets the rest; the ``owner`` (the driver node) is a zenoh router that always
    listens on ``bus.listen``, joining the rendezvous when another holds it, so the
    robot's network endpoint lives and dies with the driver node, not with whoever started first.
    A process with ``bus.connect`` that does not own the bus (a laptop) is a zenoh client of those
    endpoints: the robot's router carries its traffic, to the robot and to the laptop's other
    processes, so any number of them run at once and rejoin by themselves when the robot comes back.
    """
    bus = config["bus"]
    rendezvous = f"tcp/127.0.0.1:{bus['port']}"
    connect, listen = tuple(bus["connect"]), tuple(bus["listen"]) if owner else ()
    if connect and not owner:
        return [Place("client", (), connect)]
    # ROS 2 mode: whoever holds the rendezvous is the router that rmw_zenoh nodes connect to.
    mode = "router" if owner else bus["mode"]
    held = "router" if bus["ros2"] else mode
    return [
        Place(held, (rendezvous, *listen), connect),
        Place(mode, ("tcp/127.0.0.1:0", *listen), (rendezvous, *connect)),
    ]


def zenoh_config(config: Config, place: Place) -> zenoh.Config:
    """The zenoh config of a session at ``place``, the rest from ``[bus]``.

    A connect endpoint that does not answer within ``CONNECT_TIMEOUT_MS`` at start ends the process
    rather than retrying in silence; one lost later is dialled again by zenoh until it answers.
    """
    bus = config["bus"]
    zc = zenoh.Config()
    try:
        zc.insert_json5("mode", json.dumps(place.mode))
        zc.insert_json5("listen/endpoints", json.dumps(list(place.listen)))
        zc.insert_json5("connect/endpoints", json.dumps(list(place.connect)))
        zc.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
        zc.insert_json5("connect/exit_on_failure", "true")
        zc.insert_json5("scouting/multicast/enabled", json.dumps(bool(bus["multicast_scouting"])))
        zc.insert_json5("scouting/gossip/enabled", "true")
        # Multihop gossip for routers only: a second driver node hears of the first through a
        # rendezvous another process holds. A peer's would re-announce every link change to a session
        # that is closing its links one by one, and zenoh 1.10 dials what it hears even then: each
        # peer it had just left kept a transport (a TCP link) to the closed session for good (issue 36).
        zc.insert_json5("scouting/gossip/multihop", json.dumps(place.mode == "router"))
        # A router (the driver node) links to the peers gossip names, as a peer does: a peer that
        # joined the rendezvous before it would not hear of it otherwise.
        zc.insert_json5(
            "scouting/gossip/autoconnect",
            json.dumps({"router": ["router", "peer"], "peer": ["router", "peer"]}),
        )
        zc.insert_json5("transport/shared_memory/enabled", json.dumps(bool(bus["shared_memory"])))
        tls.insert(zc, bus, list(place.listen))
    except zenoh.ZError as exc:
        raise ConfigError("bus", f"zenoh refused the config: {exc}") from None
    return zc


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def isolate(config: Config, *, join: bool = False) -> tuple[Config, str]:
    """A simulation's config, and the line that says where it runs: on simulated time always, and on a
    bus of its own (a free loopback port, a robot name of its own, no remote endpoints) unless ``join``.
    """
    config = config.with_overrides({"bus.simulated": True})
    if join:
        return config, (
            f"simulation joins the bus of robot {config['robot']['name']!r} (port {config['bus']['port']}); "
            "its commands are marked simulated, so no hardware driver obeys them"
        )
    private = {f"bus.{key}": value for key, value in defaults()["bus"].items()}
    robot = f"sim{os.getpid()}"
    config = config.with_overrides(
        {**private, "bus.port": free_port(), "bus.simulated": True, "robot.name": robot}
    )
    return config, (
        f"simulation on a bus of its own: robot {robot!r}, loopback port {config['bus']['port']} "
        f"(join it with --set bus.port={config['bus']['port']} --set robot.name={robot}; "
        "--join runs on the configured bus instead)"
    )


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
    """Publishes messages of one topic with the topic's QoS; counts what it sent.

    ``attachment()`` gives each sample's attachment (who sent it; rmw_zenoh's in ROS 2 mode). A command
    also says whether it was sent on simulated time: ``simulated`` by default, per ``put`` too.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        spec: Topic,
        attachment: Callable[[], bytes],
        *,
        simulated: bool = False,
    ) -> None:
        self.key = key
        self.spec = spec
        self.simulated = simulated
        self.sent = 0
        self._attachment = attachment
        congestion = zenoh.CongestionControl.BLOCK if spec.block else zenoh.CongestionControl.DROP
        options: dict[str, Any] = {
            "encoding": zenoh.Encoding.APPLICATION_CDR.with_schema(spec.msgtype),
            "congestion_control": congestion,
            "priority": spec.priority,
            "express": spec.express,
        }
        if spec.latched:  # keep the last sample for late subscribers, as rmw_zenoh does for transient local
            self._pub = zenoh.ext.declare_advanced_publisher(
                session,
                key,
                **options,
                cache=zenoh.ext.CacheConfig(max_samples=1),
                publisher_detection=True,
                sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=0.5),
            )
        else:
            self._pub = session.declare_publisher(key, **options)

    def put(self, msg: Any, *, simulated: bool | None = None) -> None:
        """Encode and send ``msg``; ``ValueError`` when it is not of the topic's type."""
        if msg.__msgtype__ != self.spec.msgtype:
            raise ValueError(f"{self.key} carries {self.spec.msgtype}, not {msg.__msgtype__}")
        self.put_raw(msgs.encode(msg), simulated=simulated)

    def put_raw(self, payload: bytes, *, simulated: bool | None = None) -> None:
        """Send already-encoded CDR bytes (replay)."""
        attachment = self._attachment()
        if self.spec.command:  # rmw_zenoh reads the first 33 bytes and ignores the rest
            sim = self.simulated if simulated is None else simulated
            attachment += CLOCK_SIM if sim else CLOCK_WALL
        self._pub.put(payload, attachment=attachment)
        self.sent += 1

    @property
    def matched(self) -> bool:
        """True when at least one subscriber is listening; always for a latched topic (kept for late ones)."""
        return self.spec.latched or bool(self._pub.matching_status.matching)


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


class LiraCodec:
    """lira-hw's own keys ``lira/<robot>/<topic>``; the attachment starts with the publisher's random id."""

    def __init__(self, robot: str) -> None:
        self.prefix = f"lira/{robot}"

    def key(self, name: str) -> str:
        """``lira/<robot>/<name>``."""
        return f"{self.prefix}/{name}"

    def key_expr(self, pattern: str) -> str:
        """What to subscribe to for a topic or a pattern under the robot."""
        return self.key(pattern)

    def topic_of(self, key: str) -> str | None:
        """The topic name of a key of this robot."""
        return str(key)[len(self.prefix) + 1 :]

    def reject(self, sample: zenoh.Sample, also: bool = False) -> str | None:
        """Nothing is checked beyond the payload."""
        return None

    def msgtype(self, key: str, name: str) -> str:
        """A topic carries its own type only."""
        return TOPICS[name].msgtype

    def source(self, sample: zenoh.Sample) -> str:
        """The sending publisher's id (hex), or "" for a sample without one."""
        raw = sample.attachment
        return "" if raw is None else raw.to_bytes()[:16].hex()

    def source_name(self, source: str) -> str:
        """A source as people read it."""
        return source or "?"

    def publisher(self, name: str) -> Callable[[], bytes]:
        """A random id sent with each sample, so a subscriber can tell publishers apart."""
        ident = os.urandom(16)
        return lambda: ident

    def subscriber(self, name: str, also: bool = False) -> None:
        """Nothing to declare."""

    def close(self) -> None:
        """Nothing to withdraw."""


class Session:
    """A zenoh session bound to one robot's keys. Use it with ``with``.

    ``BusError`` with the likely reason when a connect endpoint refuses it; ``ConfigError`` when
    ``[bus]`` would expose the robot (see ``lira_hw.tls``). ``node`` names the process on a ROS 2
    graph (``bus.ros2``): ``ros2 node list`` shows it.
    """

    def __init__(self, config: Config, node: str = "lira_hw", *, owner: bool = False) -> None:
        self.config = config
        self.robot = config["robot"]["name"]
        self.prefix = f"lira/{self.robot}"
        self.simulated = bool(config["bus"]["simulated"])
        self.received: Counter[str] = Counter()
        self.malformed: Counter[str] = Counter()  # per topic, every dropped sample
        self.dropped: Counter[tuple[str, str]] = Counter()  # (topic, why) of samples dropped before use
        self.refused: Counter[str] = Counter()  # commands dropped for their time base
        self._lock = threading.Lock()
        self._tokens: list[Any] = []
        self._subscribers: list[Any] = []
        tls.check(config["bus"], self.robot)
        self._z = self._open(owner)
        try:
            self.codec: LiraCodec | ros2.Ros2Codec = (
                ros2.Ros2Codec(
                    self._z,
                    config["bus"],
                    node,
                    {n: t.msgtype for n, t in TOPICS.items()},
                    {n: t.accepts for n, t in TOPICS.items() if t.accepts},
                )
                if config["bus"]["ros2"]
                else LiraCodec(self.robot)
            )
        except BaseException:
            self._z.close()
            raise

    def _open(self, owner: bool) -> zenoh.Session:
        rendezvous = f"127.0.0.1:{self.config['bus']['port']}"
        *first, last = places(self.config, owner=owner)
        for place in first:
            try:
                return zenoh.open(zenoh_config(self.config, place))
            except zenoh.ZError as exc:
                if not (rendezvous in str(exc) and "in use" in str(exc)):  # not the rendezvous held
                    raise self._refused(exc) from None
        try:  # another process holds the rendezvous port: join it
            return zenoh.open(zenoh_config(self.config, last))
        except zenoh.ZError as exc:
            raise self._refused(exc) from None

    def _refused(self, exc: zenoh.ZError) -> BusError:
        text = str(exc).split(" at /")[0]  # zenoh appends its source location
        bus = self.config["bus"]
        if "listener" in text:
            return BusError(f"cannot listen as bus.listen says: {text}")
        reasons = [f"{e}: {tls.why_refused(e, bus)}" for e in bus["connect"]]
        if not reasons:
            reasons = [f"the rendezvous on loopback port {bus['port']} did not let this process in ({text})"]
        return BusError("cannot join the bus: " + "; ".join(reasons))

    # -- keys

    def key(self, name: str) -> str:
        """``lira/<robot>/<name>``."""
        return f"{self.prefix}/{name}"

    def topic_of(self, key: str) -> str | None:
        """The topic name of a data key of this robot (None: not a topic of ours)."""
        return self.codec.topic_of(key)

    # -- publish and subscribe

    def publisher(self, name: str, spec: Topic | None = None) -> Publisher:
        """A publisher for topic ``name`` with its QoS (or ``spec``'s)."""
        spec = spec or topic(name)
        return Publisher(
            self._z, self.codec.key(name), spec, self.codec.publisher(name), simulated=self.simulated
        )

    def subscribe(
        self,
        name: str,
        callback: Callable[[Any], None],
        *,
        wall_clock_only: bool = False,
        with_source: bool = False,
        also: bool = False,
    ) -> None:
        """Call ``callback(msg)`` for each well-formed message of ``name``; malformed ones are counted.

        With ``wall_clock_only`` a command not marked as sent on the wall clock (by a simulated process,
        or by something that does not say) is dropped, counted in ``refused`` and logged once; in ROS 2
        mode a ROS 2 node's command (no mark) counts as wall clock. ``with_source``: ``callback(msg,
        source)`` with the sending publisher's id (see ``source_name``). ``also``: messages of the types
        the topic also accepts (``Topic.accepts``, ROS 2 mode) come too, as they are.
        The callback runs on a zenoh thread: keep it tiny (store, set an event) or it slows the session.
        """
        topic(name)
        codec = self.codec
        ros = isinstance(codec, ros2.Ros2Codec)

        def on_sample(sample: zenoh.Sample) -> None:
            if not self._accept(name, sample, also):
                return
            if wall_clock_only and not _on_wall_clock(sample, ros):
                with self._lock:
                    self.refused[name] += 1
                    first = self.refused[name] == 1
                if first:
                    LOG.warning(
                        "ignoring %s from a process on simulated time (or one that does not say): a "
                        "simulation shares this bus; only wall-clock commands drive this robot",
                        name,
                    )
                return
            try:
                msg = msgs.decode(sample.payload.to_bytes(), codec.msgtype(sample.key_expr, name))
            except ProtocolError as exc:
                with self._lock:
                    self.malformed[name] += 1
                    self.dropped[name, "bad CDR"] += 1
                LOG.warning("dropped a malformed %s message: %s", name, exc)
                return
            with self._lock:
                self.received[name] += 1
            try:
                if with_source:
                    callback(msg, codec.source(sample))
                else:
                    callback(msg)
            except Exception:
                LOG.exception("subscriber of %s failed", name)

        self._declare_subscriber(name, on_sample, also=also)

    def _accept(self, name: str, sample: zenoh.Sample, also: bool = False) -> bool:
        """False (counted, the first of each kind logged) when the codec refuses the sample."""
        why = self.codec.reject(sample, also)
        if why is None:
            return True
        with self._lock:
            self.malformed[name] += 1
            self.dropped[name, why] += 1
            first = self.dropped[name, why] == 1
        if first:
            LOG.warning("dropped a %s sample on %s: %s (counting the rest)", name, sample.key_expr, why)
        return False

    def _declare_subscriber(
        self, name: str, callback: Callable[[zenoh.Sample], None], direct: bool = False, also: bool = False
    ) -> Any:
        key_expr = self.codec.key_expr(name)
        handler = zenoh.handlers.Callback(callback, indirect=not direct)
        if name in TOPICS and TOPICS[name].latched:  # ask the publishers for what they kept
            sub = zenoh.ext.declare_advanced_subscriber(
                self._z,
                key_expr,
                handler,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
                recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
                subscriber_detection=True,
            )
        else:
            sub = self._z.declare_subscriber(key_expr, handler)
        if name in TOPICS:
            self.codec.subscriber(name, also)
        self._subscribers.append(sub)
        return sub

    def source_name(self, source: str) -> str:
        """Who a ``with_source`` source is: a ROS 2 node's name in ROS 2 mode, else the publisher id."""
        return self.codec.source_name(source)

    def latest(self, name: str) -> Latest:
        """A latest-value channel for ``name``: the control loop reads it without waiting."""
        latest = Latest()
        self.subscribe(name, latest._set)
        return latest

    def subscribe_raw(
        self, pattern: str, callback: Callable[[zenoh.Sample], None], *, direct: bool = False
    ) -> Any:
        """Raw samples of a topic, or of every topic (``**``), that the codec accepts (recorder, lister).

        ``direct``: ``callback`` runs on zenoh's receiving thread, not on a Python thread of its own fed
        by an unbounded queue; for a callback that only puts into a bounded queue of the caller's, so
        that queue is the one buffer. Returns the zenoh subscriber, to ``undeclare()`` before the
        session closes.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            name = self.codec.topic_of(sample.key_expr)
            if name is not None and self._accept(name, sample):
                callback(sample)

        return self._declare_subscriber(pattern, on_sample, direct)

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

    def claim(self, role: str) -> Presence:
        """Be the one ``role`` node (driver, teach) of this robot on this bus, or ``BusError`` naming the
        one that runs. Of two started at once, the later one refuses.

        A fresh session may not yet know the others' tokens, so it watches for ``CLAIM_SETTLE`` s.
        """
        me = f"{time.time_ns()}_{os.getpid()}@{_key_safe(socket.gethostname())}"
        token = Presence(self, self._z.liveliness().declare_token(self.key(f"node/{role}/{me}")))
        self._tokens.append(token)
        prefix, others, seen = self.key(f"node/{role}/"), set(), threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr)[len(prefix) :]
            if sample.kind == zenoh.SampleKind.PUT and name != me:
                others.add(name)
                seen.set()

        watch = self._z.liveliness().declare_subscriber(prefix + "*", on_token, history=True)
        try:
            for reply in self._z.liveliness().get(prefix + "*", timeout=CLAIM_SETTLE):
                if reply.ok is not None:
                    on_token(reply.ok)
            seen.wait(CLAIM_SETTLE)
        finally:
            watch.undeclare()
        first = min(others, key=lambda name: _claimant(name)[0], default=None)
        if first is not None and _claimant(first)[0] <= _claimant(me)[0]:
            token.withdraw()
            started, who = _claimant(first)
            since = time.strftime("%H:%M:%S", time.localtime(started / 1e9))
            raise BusError(
                f"a {role} node already runs for robot {self.robot!r} on this bus: {who}, "
                f"started {since}; stop it first (or use another robot.name / bus.port)"
            )
        return token

    def nodes(self, timeout: float = 0.5) -> dict[str, list[str]]:
        """The claimed nodes of this robot: ``{role: ["pid P on HOST", ...]}``."""
        replies = self._z.liveliness().get(self.key("node/**"), timeout=timeout)
        prefix = self.key("node/")
        found: dict[str, list[str]] = {}
        for r in replies:
            if r.ok is not None:
                role, _, name = str(r.ok.key_expr)[len(prefix) :].partition("/")
                found.setdefault(role, []).append(_claimant(name)[1])
        return found

    def peers(self) -> list[str]:
        """Who this session is linked to: a certificate's name on a TLS link, else the link's address."""
        return sorted({link.auth_identifier or str(link.dst) for link in self._z.info.links()})

    @property
    def zenoh(self) -> zenoh.Session:
        """The underlying zenoh session, for what this wrapper does not cover."""
        return self._z

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent."""
        for token in list(self._tokens):
            token.withdraw()
        self.codec.close()
        self._subscribers.clear()
        self._z.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(config: Config, node: str = "lira_hw", *, owner: bool = False) -> Session:
    """Open a session as ``[bus]`` says, as ROS 2 node ``node`` in ROS 2 mode; use it with ``with``.

    ``owner``: this process (the driver node) holds the robot's network endpoint ``bus.listen``.
    """
    return Session(config, node, owner=owner)


def _on_wall_clock(sample: zenoh.Sample, ros: bool) -> bool:
    """The command's time-base mark says wall clock; in ROS 2 mode also a ROS 2 node's, which has none."""
    attachment = sample.attachment
    if attachment is None:
        return False
    raw = attachment.to_bytes()
    return raw.endswith(CLOCK_WALL) or (ros and not raw.endswith(CLOCK_SIM))


def _claimant(name: str) -> tuple[int, str]:
    """``"<start ns>_<pid>@<host>"`` of a claim token -> ``(start ns, "pid P on HOST")``."""
    started, _, who = name.partition("_")
    pid, _, host = who.partition("@")
    return int(started) if started.isdigit() else 0, f"pid {pid} on {host}"


def _key_safe(text: str) -> str:
    """``text`` with what a key expression cannot hold replaced by ``-``."""
    return "".join(c if c.isalnum() or c in "-._" else "-" for c in text) or "host"
