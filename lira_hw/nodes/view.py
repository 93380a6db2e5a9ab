"""``lira-hw view``: the bus live in Foxglove, served over the Foxglove WebSocket protocol (foxglove-sdk).

The port takes both names of the protocol, ``foxglove.websocket.v1`` (Foxglove Studio 1.x, Lichtblick)
and ``foxglove.sdk.v1`` (the Foxglove app), with the same v1 messages (``view_front``). Every bus topic
goes out as it travels, ``cdr`` with the ``ros2msg`` schema the recorder writes, and a few channels are
derived for the panels:

- ``/tf`` (the bus's own channel, beside the sensors' mounts on ``/tf_static``): odom -> base_link from
  the odometry, and in sim map -> odom from the ground truth, so the 3D panel places scan, path, robot
  and course, also for logs recorded before the bus carried tf;
- ``/path`` (odom) and ``/ground_truth/path`` (map): the trajectory so far, as ``nav_msgs/Path``;
- ``/robot``: the robot's body, a box in ``base_link``;
- ``/lira/decision``: the decision as JSON keyed by policy name, for the plot, state and indicator
  panels: who drives, each policy's action and normalised variance against theta, query, label. Its
  schema names every policy seen (a client's parser wants each property spelled out), so the channel
  is advertised anew when a decision brings a new name (the clients subscribe to it again; the
  decision that brought the name comes before they have).

Latched channels reach every client when it subscribes, as foxglove_bridge does for transient-local
topics: the last ``/tf_static`` of each publisher, the last ``/course``, and the drawn ``/path``,
``/ground_truth/path`` and ``/robot``. A client already subscribed gets them again then
(the Python SDK does not tell which sink a client is): the same transforms and markers, harmless.

All channels are advertised from the start. The zenoh callbacks only append to a bounded buffer that
forgets its oldest entries; one worker thread decodes (malformed messages are dropped and counted),
logs, and answers the subscriptions. The server keeps a short backlog per client and drops a slow
client's oldest messages, so a viewer never holds the bus back. Log times are the messages' stamps (sim
time in a simulation), and the server tells the clients that time.
"""

from __future__ import annotations

import argparse
import collections
import ipaddress
import logging
import math
import threading
import time
from collections import Counter
from typing import Any, Self

import zenoh

from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.errors import DriverNotAvailable, LiraError, ProtocolError
from lira_hw.geometry import wrap_angle
from lira_hw.logs import ros_topic

LOG = logging.getLogger(__name__)

ROBOT_SIZE = (0.20, 0.235, 0.15)  # [m] the ROSbot's body: length, width, height
ROBOT_RGBA = (0.85, 0.2, 0.15, 0.8)
Payload = bytes | dict[str, Any]  # CDR, or JSON for /lira/decision
PATH_SPACING = 0.05  # [m] between two poses of a drawn trajectory
PATH_POSES = 4000  # poses kept per trajectory (the oldest go first)
ODOM_HEIGHT = 0.02  # [m] the odometry's path is drawn over the ground truth's, which is over the line
TRUTH_HEIGHT = 0.01
PATH_PERIOD = 0.25  # [s] of wall time between two updates of the drawn trajectories
TIME_STEP = 50_000_000  # [ns] of message time between two time broadcasts
BUFFER = 256  # messages waiting for the worker; beyond that the oldest are forgotten
BACKLOG = 64  # messages the server buffers per client; beyond that a slow client loses the oldest

KEPT = {name for name, spec in bus.TOPICS.items() if spec.latched} | {"course"}  # bus topics kept
DRAWN = ("/path", "/ground_truth/path", "/robot")  # derived channels drawn anew for a new subscriber
PER_POLICY = {
    "variance": "number",
    "confident": "boolean",
    "policy_linear": "number",
    "policy_angular": "number",
}


def decision_schema(policies: list[str]) -> dict[str, Any]:
    """The JSON schema of ``decision_json`` with each of ``policies`` spelled out in the per-policy maps."""

    def by_name(kind: str) -> dict[str, Any]:
        return {"type": "object", "properties": {n: {"type": kind} for n in policies}}

    return {
        "type": "object",
        "title": "lira.Decision",
        "description": "One LIRA tick: who drives, every policy's action and normalised variance, theta.",
        "properties": {
            "stamp": {"type": "number", "description": "tick time [s]"},
            "strategy": {"type": "string"},
            "source": {"type": "string", "description": "who drives: human, novice, expert:<name>, average"},
            "linear": {"type": "number"},
            "angular": {"type": "number"},
            "queried": {"type": "boolean", "description": "unsure: slowed down and asking the human"},
            "labelled": {"type": "boolean"},
            "label_source": {"type": "string"},
            "label_linear": {"type": "number"},
            "label_angular": {"type": "number"},
            "theta": {"type": "number", "description": "a policy is confident when its variance is below"},
            **{field: by_name(kind) for field, kind in PER_POLICY.items()},
            "long_term_expert": {"type": "string"},
            "novice_size": {"type": "integer"},
            "reason": {"type": "string"},
        },
    }


def import_foxglove() -> Any:
    """``foxglove`` (foxglove-sdk), or ``DriverNotAvailable`` naming the extra that brings it."""
    try:
        import foxglove
        import foxglove.websocket
        import websockets  # noqa: F401  (the port's server: view_front)
    except ImportError as exc:
        raise DriverNotAvailable(
            f"lira-hw view needs {exc.name}; install it with: pip install 'lira-hw[view]'"
        ) from None
    return foxglove


def check_host(host: str, insecure: bool) -> None:
    """Refuse to serve off loopback unless ``insecure``: anyone who reaches the port sees the bus."""
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback and not insecure:
        raise LiraError(
            f"lira-hw view serves anyone who reaches {host}; keep it on 127.0.0.1 and tunnel "
            "(ssh -L 8765:127.0.0.1:8765 robot), or pass --insecure on a network you trust"
        )


def decision_json(msg: Any) -> dict[str, Any]:
    """The JSON of a ``lira_msgs/Decision`` for Foxglove's panels: per-policy values keyed by name."""
    names = [str(n) for n in msg.policy_names]

    def by_name(values: Any) -> dict[str, float]:
        return {n: _finite(v) for n, v in zip(names, values, strict=False)}

    variance = by_name(msg.policy_variance)
    return {
        "stamp": msgs.seconds(msg.stamp),
        "strategy": msg.strategy,
        "source": msg.source,
        "linear": _finite(msg.linear),
        "angular": _finite(msg.angular),
        "queried": bool(msg.queried),
        "labelled": bool(msg.labelled),
        "label_source": msg.label_source,
        "label_linear": _finite(msg.label_linear),
        "label_angular": _finite(msg.label_angular),
        "theta": _finite(msg.theta),
        "variance": variance,
        "confident": {n: v is not None and v < msg.theta for n, v in variance.items()},
        "policy_linear": by_name(msg.policy_linear),
        "policy_angular": by_name(msg.policy_angular),
        "long_term_expert": msg.long_term_expert,
        "novice_size": int(msg.novice_size),
        "reason": msg.reason,
    }


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


# ---------------------------------------------------------------------------------------------
# Geometry messages


def _map_to_odom(truth: Any, odom: Any) -> tuple[float, float, float]:
    """map -> odom such that map -> odom -> base_link is the true pose: (x, y, yaw)."""
    o = msgs.msg_to_odometry(odom)
    yaw = wrap_angle(truth.yaw - o.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    return truth.x - (c * o.x - s * o.y), truth.y - (s * o.x + c * o.y), yaw


class Trail:
    """A trajectory so far as ``nav_msgs/Path``: poses at least ``PATH_SPACING`` apart, the newest kept.

    Drawn ``height`` above the floor, so that a path on the painted line, or on another path, shows.
    """

    def __init__(self, frame: str, height: float = 0.0) -> None:
        self.frame = frame
        self.height = height
        self._poses: collections.deque[Any] = collections.deque(maxlen=PATH_POSES)
        self._last: tuple[float, float] | None = None
        self.stamp = 0.0

    def add(self, stamp: float, x: float, y: float, yaw: float) -> None:
        """Add the pose at ``stamp`` if it moved far enough from the last one kept."""
        self.stamp = stamp
        if self._last is not None and math.hypot(x - self._last[0], y - self._last[1]) < PATH_SPACING:
            return
        self._last = (x, y)
        stamped = msgs.T["geometry_msgs/msg/PoseStamped"]
        self._poses.append(
            stamped(header=msgs.header(stamp, self.frame), pose=msgs.pose_msg(x, y, yaw, self.height))
        )

    def msg(self) -> Any:
        """The path so far."""
        return msgs.T["nav_msgs/msg/Path"](
            header=msgs.header(self.stamp, self.frame), poses=list(self._poses)
        )


def robot_marker(stamp: float) -> Any:
    """The robot's body, a box sitting on the floor under base_link."""
    height = ROBOT_SIZE[2]
    cube = msgs.T["visualization_msgs/msg/Marker"].CUBE
    pose = msgs.pose_msg(0.0, 0.0, 0.0, height / 2)
    box = msgs.marker_msg(
        "base_link", "robot", 0, cube, pose, ROBOT_SIZE, ROBOT_RGBA, frame_locked=True, stamp=stamp
    )
    return msgs.T["visualization_msgs/msg/MarkerArray"](markers=[box])


# ---------------------------------------------------------------------------------------------
# The view


class View:
    """Serves one robot's bus to Foxglove: ``with View(session, port=8765) as view: ...``.

    Counts: ``received`` per bus topic, ``forwarded`` per channel (to at least one client), what the
    worker forgot because it was behind (``dropped``) and what did not decode (``malformed``).
    """

    def __init__(
        self,
        session: bus.Session,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        insecure: bool = False,
        buffer: int = BUFFER,
        backlog: int = BACKLOG,
    ) -> None:
        check_host(host, insecure)
        self._fg = import_foxglove()
        self.session = session
        self.host = host
        self.requested_port = port
        self.backlog = backlog
        self.received: Counter[str] = Counter()
        self.forwarded: Counter[str] = Counter()
        self.malformed: Counter[str] = Counter()
        self.dropped = 0
        self._buffer: collections.deque[tuple[str, bytes]] = collections.deque(maxlen=buffer)
        self._asked: collections.deque[str] = collections.deque()  # topics a client just subscribed to
        self._ready = threading.Condition()
        self._stop = threading.Event()
        self._context = self._fg.Context()
        self._channels = {
            name: self._ros_channel(ros_topic(name), spec.msgtype) for name, spec in bus.TOPICS.items()
        }
        self._tf = self._channels["tf"]
        self._path = self._ros_channel("/path", "nav_msgs/msg/Path")
        self._truth_path = self._ros_channel("/ground_truth/path", "nav_msgs/msg/Path")
        self._robot = self._ros_channel("/robot", "visualization_msgs/msg/MarkerArray")
        self._policies: list[str] = []  # every policy name a decision brought, in order
        self._decision = self._decision_channel()
        # per kept topic, its channel and its last message (per publisher for /tf_static), with log time
        self._kept: dict[str, tuple[Any, dict[tuple[str, ...], tuple[bytes, int]]]] = {}
        self._trails = {"odom": Trail("odom", ODOM_HEIGHT), "ground_truth": Trail("map", TRUTH_HEIGHT)}
        self._odoms: collections.deque[tuple[float, Any]] = collections.deque(maxlen=16)
        self._truths: collections.deque[tuple[float, Any]] = collections.deque(maxlen=16)
        self._now = 0  # [ns] the latest message time
        self._told = -TIME_STEP  # [ns] the latest time broadcast
        self._drawn = 0.0  # monotonic time of the last trajectory update
        self._moved = False  # a trajectory changed since
        self._subscribers: list[Any] = []
        self._thread: threading.Thread | None = None
        self._front: Any = None
        self.server: Any = None

    def _ros_channel(self, topic: str, msgtype: str) -> Any:
        schema = self._fg.Schema(name=msgtype, encoding="ros2msg", data=msgs.msgdef(msgtype).encode())
        return self._fg.Channel(topic, schema=schema, message_encoding="cdr", context=self._context)

    def _decision_channel(self) -> Any:
        schema = decision_schema(self._policies)
        return self._fg.Channel("/lira/decision", schema=schema, context=self._context)

    # -- lifecycle

    def start(self) -> Self:
        """Start the server (all channels advertised) and its port, the worker, then listen to the bus."""
        from lira_hw.nodes.view_front import Front

        self.server = self._fg.start_server(
            name=f"lira-hw {self.session.robot}",
            host="127.0.0.1",
            port=0,
            capabilities=[self._fg.websocket.Capability.Time],
            server_listener=self._listener(),
            context=self._context,
            message_backlog_size=self.backlog,
        )
        self._front = Front(self.host, self.requested_port, int(self.server.port))
        try:
            self._port = self._front.start()
        except OSError as exc:
            self.server.stop()
            self.server = self._front = None
            raise LiraError(f"cannot serve Foxglove on {self.host}:{self.requested_port}: {exc}") from None
        self._thread = threading.Thread(target=self._work, name="view-worker", daemon=True)
        self._thread.start()
        for name in bus.TOPICS:  # latched ones with what their publishers kept, as for every node
            self._subscribers.append(self.session.subscribe_raw(name, self._callback(name), direct=True))
        return self

    def _listener(self) -> Any:
        """The SDK's listener: a client's subscription goes to the worker, which answers latched ones."""
        asked, ready = self._asked, self._ready

        class Listener(self._fg.websocket.ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                asked.append(channel.topic)
                with ready:
                    ready.notify()

        return Listener()

    @property
    def port(self) -> int:
        """The port the view listens on (the one asked for, or the one chosen for port 0)."""
        return self._port if self._front is not None else self.requested_port

    def close(self) -> None:
        """Stop listening, stop the worker, the port and the server; idempotent."""
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        self._stop.set()
        with self._ready:
            self._ready.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._front is not None:
            self._front.close()
            self._front = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the zenoh side: tiny

    def _callback(self, name: str) -> Any:
        buffer, ready = self._buffer, self._ready

        def on_sample(sample: zenoh.Sample) -> None:
            if len(buffer) == buffer.maxlen:
                self.dropped += 1  # the worker is behind: forget the oldest, never wait
            buffer.append((name, sample.payload.to_bytes()))
            with ready:
                ready.notify()

        return on_sample

    # -- the worker

    def _work(self) -> None:
        while not self._stop.is_set():
            while self._asked:
                self._answer(self._asked.popleft())
            try:
                name, data = self._buffer.popleft()
            except IndexError:
                with self._ready:
                    if not self._asked:
                        self._ready.wait(PATH_PERIOD / 2)
                if self._trails_due():  # the bus went quiet: draw where the robot ended
                    self._draw(self._now)
                continue
            try:
                self._handle(name, data)
            except Exception:
                LOG.exception("the view failed on a %s message", name)

    def _answer(self, topic: str) -> None:
        """A client subscribed to ``topic``: send what is kept of it, or draw it anew, to the subscribers."""
        if topic in DRAWN:
            self._moved, self._drawn = True, 0.0  # drawn at the worker's next turn
            return
        channel, last = self._kept.get(topic, (None, {}))
        for payload, log_time in last.values():
            channel.log(payload, log_time=log_time)
            self.forwarded[topic] += 1

    def _handle(self, name: str, data: bytes) -> None:
        try:
            msg = msgs.decode(data, bus.TOPICS[name].msgtype)
        except ProtocolError:
            self.malformed[name] += 1
            return
        self.received[name] += 1
        stamp = msgs.stamp_of(msg)
        if stamp is not None:  # unstamped messages (commands, course) go out at the latest time
            self._now = max(self._now, round(stamp * 1e9))
        log_time = round(stamp * 1e9) if stamp is not None else self._now
        self._log(name, self._channels[name], data, log_time)
        if name in KEPT:
            self._keep(self._channels[name], _publisher_key(msg), data, log_time)
        if name == "odom":
            self._on_odom(msg, log_time)
        elif name == "ground_truth":
            self._on_truth(msg, log_time)
        elif name == "decision":
            self._on_decision(msg, log_time)
        if self._trails_due():
            self._draw(log_time)
        if self._now - self._told >= TIME_STEP:
            self._told = self._now
            self.server.broadcast_time(self._now)

    def _keep(self, channel: Any, key: tuple[str, ...], payload: bytes, log_time: int) -> None:
        """Keep ``payload`` as the last of ``channel`` from ``key``'s publisher, for new subscribers."""
        self._kept.setdefault(channel.topic(), (channel, {}))[1][key] = (payload, log_time)

    def _log(self, name: str, channel: Any, payload: Payload, log_time: int) -> None:
        if channel.has_sinks():
            channel.log(payload, log_time=log_time)
            self.forwarded[name] += 1

    def _log_msg(self, channel: Any, msg: Any, log_time: int) -> None:
        if channel.has_sinks():
            channel.log(msgs.encode(msg), log_time=log_time)
            self.forwarded[channel.topic()] += 1

    def _on_decision(self, msg: Any, log_time: int) -> None:
        new = [str(n) for n in msg.policy_names if str(n) not in self._policies]
        if new:  # the schema spells out every policy: advertise the channel anew with the new names
            self._policies.extend(new)
            self._decision.close()
            self._decision = self._decision_channel()
        self._log("/lira/decision", self._decision, decision_json(msg), log_time)

    def _on_odom(self, msg: Any, log_time: int) -> None:
        o = msgs.msg_to_odometry(msg)
        self._odoms.append((o.stamp, msg))
        self._moved = True
        self._trails["odom"].add(o.stamp, o.x, o.y, o.yaw)
        tf = msgs.odometry_to_tf(o)
        self._log_msg(self._tf, tf, log_time)
        truth = next((m for t, m in reversed(self._truths) if abs(t - o.stamp) < 1e-6), None)
        if truth is not None:
            self._map_odom(truth, msg, o.stamp, log_time)

    def _on_truth(self, msg: Any, log_time: int) -> None:
        stamp = msgs.seconds(msg.stamp)
        self._truths.append((stamp, msg))
        self._moved = True
        self._trails["ground_truth"].add(stamp, msg.x, msg.y, msg.yaw)
        odom = next((m for t, m in reversed(self._odoms) if abs(t - stamp) < 1e-6), None)
        if odom is not None:
            self._map_odom(msg, odom, stamp, log_time)

    def _map_odom(self, truth: Any, odom: Any, stamp: float, log_time: int) -> None:
        """map -> odom from a ground truth and the odometry of the same tick (whichever came second)."""
        x, y, yaw = _map_to_odom(truth, odom)
        tf = msgs.tf_msg([msgs.transform_msg(stamp, "map", "odom", (x, y, 0.0), yaw)])
        self._log_msg(self._tf, tf, log_time)

    def _trails_due(self) -> bool:
        now = time.monotonic()
        if not self._moved or now - self._drawn < PATH_PERIOD:
            return False
        self._drawn, self._moved = now, False
        return True

    def _draw(self, log_time: int) -> None:
        """The trajectories and the robot's body, a few times a second (not every message)."""
        if self._path.has_sinks():
            self._log_msg(self._path, self._trails["odom"].msg(), log_time)
        if self._truth_path.has_sinks():
            self._log_msg(self._truth_path, self._trails["ground_truth"].msg(), log_time)
        self._log_msg(self._robot, robot_marker(log_time * 1e-9), log_time)


def _publisher_key(msg: Any) -> tuple[str, ...]:
    """Whose a kept message is: the child frames of a ``/tf_static`` message (each publisher sends its
    own mounts), one key for any other topic (its last message stands)."""
    transforms = getattr(msg, "transforms", None)
    return tuple(sorted(t.child_frame_id for t in transforms)) if transforms is not None else ()


# ---------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``view [--host H] [--port P] [--insecure]``."""
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default: loopback only)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port (default: 8765)")
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="allow a non-loopback --host: anyone who reaches it sees the bus",
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Serve until Ctrl-C or SIGTERM, showing what went out."""
    from rich.console import Console
    from rich.live import Live

    console = Console(stderr=True)
    check_host(args.host, args.insecure)
    with (
        bus.open_session(config) as session,
        View(session, host=args.host, port=args.port, insecure=args.insecure) as view,
    ):
        session.presence("view")
        console.print(f"Foxglove: open a Foxglove WebSocket connection to ws://{args.host}:{view.port}")
        with Live(_status(view), console=console, refresh_per_second=2) as live:
            try:
                while True:
                    time.sleep(0.5)
                    live.update(_status(view))
            except KeyboardInterrupt:
                pass
    return 0


def _status(view: View) -> str:
    return (
        f"serving {view.session.prefix} on port {view.port}: {sum(view.forwarded.values())} messages out, "
        f"{view.dropped} dropped, {sum(view.malformed.values())} malformed"
    )
