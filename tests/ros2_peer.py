"""A ROS 2 node's side of the bus, written from rmw_zenoh's wire protocol and not from lira-hw's code.

It opens its session as an rmw_zenoh node does (peer, connect to the router on the port, listen on
loopback, gossip on, multicast off), reads the graph from the ``@ros2_lv`` liveliness tokens, and
sends and receives samples on rmw_zenoh data keys with the 33-byte attachment. Type hashes are the
published values (rmw_zenoh's design document; ``ros2 topic info -v`` output), CDR is rosbags'.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import xxhash
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

ROS = get_typestore(Stores.ROS2_JAZZY)

# Published RIHS01 hashes (Jazzy): String from rmw_zenoh's docs/design.md, LaserScan and Twist as
# ``ros2 topic info -v`` prints them.
HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}
RELIABLE_10 = "::,10:,:,:,,"
SENSOR_DATA = "2::,5:,:,:,,"
LATCHED_1 = ":1:,1:,:,:,,"


def rihs01(msgtype: str) -> str:
    """The hash of a type the table does not hold, from the ROS type store."""
    return HASHES.get(msgtype) or ROS.hash_rihs01(msgtype)


def dds_name(msgtype: str) -> str:
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@dataclass
class Endpoint:
    """One parsed endpoint token."""

    kind: str  # MP or MS
    node: str
    topic: str
    msgtype: str
    type_hash: str
    qos: str


@dataclass
class Graph:
    nodes: set[str] = field(default_factory=set)
    endpoints: list[Endpoint] = field(default_factory=list)

    def topics(self) -> dict[str, set[str]]:
        """Like ``ros2 topic list -t``: topic -> its types."""
        out: dict[str, set[str]] = {}
        for e in self.endpoints:
            out.setdefault(e.topic, set()).add(e.msgtype)
        return out


def _demangle_type(dds: str) -> str:
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


def parse_token(token: str) -> tuple[str, Endpoint | None]:
    """(node fqn, endpoint or None) of a ``@ros2_lv`` token."""
    parts = token.split("/")
    assert parts[0] == "@ros2_lv" and all(parts), token
    ns = parts[7].replace("%", "/")
    node = (ns.rstrip("/") + "/" + parts[8]) if ns != "/" else "/" + parts[8]
    if parts[5] == "NN":
        assert len(parts) == 9, token
        return node, None
    assert len(parts) == 13, token
    return node, Endpoint(
        parts[5], node, parts[9].replace("%", "/"), _demangle_type(parts[10]), parts[11], parts[12]
    )


class RosPeer:
    """A ROS 2 node ``name`` in ``domain``, connecting to the router on ``port``. Use it with ``with``."""

    def __init__(self, port: int, name: str = "teleop", domain: int = 0) -> None:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "true")
        c.insert_json5("timestamping/enabled", "true")
        self.z = zenoh.open(c)
        self.domain = domain
        self.name = name
        self.zid = str(self.z.info.zid())
        self._eid = 0
        self._keep: list[Any] = [self._token(f"0/0/NN/%/%/{name}")]

    def _token(self, tail: str) -> Any:
        return self.z.liveliness().declare_token(self._token_key(tail))

    def _token_key(self, tail: str) -> str:
        return f"@ros2_lv/{self.domain}/{self.zid}/{tail}"

    def _endpoint(self, kind: str, topic: str, msgtype: str, qos: str) -> bytes:
        """Declare the token; the entity's GID as rmw_zenoh makes it (XXH3-128 of the token, low half 1st)."""
        self._eid += 1
        mangled = topic.replace("/", "%")
        tail = f"0/{self._eid}/{kind}/%/%/{self.name}/{mangled}/{dds_name(msgtype)}/{rihs01(msgtype)}/{qos}"
        self._keep.append(self._token(tail))
        return xxhash.xxh3_128(self._token_key(tail).encode()).intdigest().to_bytes(16, "little")

    def key(self, topic: str, msgtype: str) -> str:
        return f"{self.domain}/{topic.strip('/')}/{dds_name(msgtype)}/{rihs01(msgtype)}"

    def graph(self) -> Graph:
        """Everything the graph's tokens say now (what ``ros2 node list`` / ``topic list`` read)."""
        g = Graph()
        for reply in self.z.liveliness().get(f"@ros2_lv/{self.domain}/**", timeout=1.0):
            if reply.ok is None or str(reply.ok.key_expr).split("/")[2] == self.zid:
                continue
            node, endpoint = parse_token(str(reply.ok.key_expr))
            g.nodes.add(node)
            if endpoint is not None:
                g.endpoints.append(endpoint)
        return g

    def subscribe(self, topic: str, msgtype: str, qos: str = RELIABLE_10, *, latched: bool = False) -> Inbox:
        """Collect (message, attachment) of a topic, as ``rclcpp::Subscription`` would get them."""
        inbox = Inbox(msgtype)
        key = self.key(topic, msgtype)
        if latched:
            sub = zenoh.ext.declare_advanced_subscriber(
                self.z,
                key,
                inbox.on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
                recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
                subscriber_detection=True,
            )
        else:
            sub = self.z.declare_subscriber(key, inbox.on_sample)
        self._keep.append(sub)
        self._endpoint("MS", topic, msgtype, qos)
        return inbox

    def publisher(self, topic: str, msgtype: str, qos: str = RELIABLE_10) -> RosPublisher:
        gid = self._endpoint("MP", topic, msgtype, qos)
        return RosPublisher(self.z.declare_publisher(self.key(topic, msgtype)), gid)

    def close(self) -> None:
        for item in self._keep:
            item.undeclare()
        self.z.close()

    def __enter__(self) -> RosPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RosPublisher:
    """Puts CDR with rmw_zenoh's attachment: int64 sequence from 1, int64 time [ns], 0x10, 16-byte GID."""

    def __init__(self, pub: Any, gid: bytes) -> None:
        self.pub = pub
        self.gid = gid
        self.sequence = 0

    def attachment(self) -> bytes:
        self.sequence += 1
        return struct.pack("<qqB", self.sequence, time.time_ns(), 16) + self.gid

    def put(self, msg: Any) -> None:
        self.pub.put(bytes(ROS.serialize_cdr(msg, msg.__msgtype__)), attachment=self.attachment())


class Inbox:
    """Samples of one topic, decoded, with their raw attachments."""

    def __init__(self, msgtype: str) -> None:
        self.msgtype = msgtype
        self.items: list[tuple[Any, bytes | None]] = []
        self._lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        msg = ROS.deserialize_cdr(sample.payload.to_bytes(), self.msgtype)
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self._lock:
            self.items.append((msg, att))

    def latest(self) -> Any | None:
        with self._lock:
            return self.items[-1][0] if self.items else None

    def __len__(self) -> int:
        with self._lock:
            return len(self.items)
