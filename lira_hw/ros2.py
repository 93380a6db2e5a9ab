"""ROS 2 mode: lira-hw's topics on the bus exactly as rmw_zenoh (ROS 2's Zenoh RMW) puts them.

With ``bus.ros2`` the session's codec is a ``Ros2Codec``: topic ``scan`` travels on the data key
``<domain>/<namespace>/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_<hash>``, every sample carries
the 33-byte attachment (sequence number, source time, publisher GID), and the session declares the
``@ros2_lv`` liveliness tokens of its node and of each publisher and subscription, with their QoS,
so ``ros2 node list`` and ``ros2 topic list -t`` show them. What comes in is checked: a sample
without the attachment, of another type or type hash is dropped with the reason.
Wire facts follow rmw_zenoh's released sources (Humble 0.1.2+, Jazzy 0.2.4+, Kilted, Rolling).
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import zenoh

from lira_hw import msgs
from lira_hw.errors import DriverNotAvailable

ADMIN = "@ros2_lv"
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
LEGACY_ATTACHMENT = b"\x0fsequence_number"  # the keyed form of Jazzy < 0.2.4 and Humble < 0.1.2
NO_HASH = "TypeHashNotSupported"  # what Humble writes instead of a RIHS01 hash


@dataclass(frozen=True)
class Qos:
    """The part of a ROS 2 QoS profile lira-hw announces; ``token()`` is rmw_zenoh's compact form.

    It is what the graph shows (``ros2 topic info -v``). On the wire every topic keeps lira-hw's own
    zenoh QoS (``bus.Topic``): zenoh has no QoS mismatch, so any ROS 2 subscriber takes the samples.
    """

    reliable: bool = True
    latched: bool = False  # TRANSIENT_LOCAL durability: late subscribers get the last ``depth`` samples
    depth: int = 10

    def token(self) -> str:
        """``<reliability>:<durability>:<history>,<depth>:...``, defaults (reliable, volatile) left empty."""
        reliability = "" if self.reliable else "2"
        durability = "1" if self.latched else ""
        return f"{reliability}:{durability}:,{self.depth}:,:,:,,"


SENSOR = Qos(reliable=False, depth=5)  # rclcpp's SensorDataQoS
DEFAULT = Qos()
QOS: dict[str, Qos] = {
    "scan": SENSOR,
    "image": SENSOR,
    "image/compressed": SENSOR,
    "imu": SENSOR,
    "range/fl": SENSOR,
    "range/fr": SENSOR,
    "range/rl": SENSOR,
    "range/rr": SENSOR,
    "clock": Qos(reliable=False, depth=1),  # rclcpp's ClockQoS
    "tf": Qos(depth=100),
    "tf_static": Qos(latched=True, depth=1),
}


def dds_type(msgtype: str) -> str:
    """``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs::msg::dds_::LaserScan_``."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def ros_type(dds: str) -> str:
    """The inverse of ``dds_type``; a name of another form comes back unchanged."""
    parts = dds.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return dds


def mangle(name: str) -> str:
    """rmw_zenoh's token mangling: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def attachment(sequence: int, gid: bytes, stamp_ns: int | None = None) -> bytes:
    """The 33 bytes rmw_zenoh puts on every sample: int64 LE sequence and source time, then the GID."""
    return struct.pack("<qqB", sequence, time.time_ns() if stamp_ns is None else stamp_ns, GID_SIZE) + gid


def attachment_problem(raw: bytes | None) -> str | None:
    """Why ``raw`` is not an rmw_zenoh attachment, or None (trailing bytes are ignored, as rmw_zenoh does)."""
    if raw is None:
        return "no attachment"
    if raw.startswith(LEGACY_ATTACHMENT):
        return "pre-2025 attachment (rmw_zenoh Jazzy < 0.2.4 or Humble < 0.1.2)"
    if len(raw) < ATTACHMENT_SIZE or raw[16] != GID_SIZE:
        return "bad attachment"
    return None


def _xxh3_128() -> Any:
    try:
        import xxhash
    except ImportError:
        raise DriverNotAvailable(
            "bus.ros2 needs xxhash for rmw_zenoh's GIDs; install it with: pip install 'lira-hw[ros2]'"
        ) from None
    return xxhash.xxh3_128


class Ros2Codec:
    """Keys, attachments and graph tokens of rmw_zenoh for one lira-hw session (one ROS 2 node)."""

    def __init__(
        self,
        z: zenoh.Session,
        bus: Mapping[str, Any],
        node: str,
        topics: Mapping[str, str],
        accepts: Mapping[str, tuple[str, ...]] | None = None,
    ) -> None:
        self._z = z
        self._xxh3 = _xxh3_128()
        self.domain = int(bus["ros2_domain"])
        self.namespace = bus["ros2_namespace"]
        self.node = node
        hashless = bus["ros2_distro"] == "humble"
        self._types = {
            name: (dds_type(msgtype), NO_HASH if hashless else msgs.type_hash(msgtype))
            for name, msgtype in topics.items()
        }
        self._also = {  # name -> {(dds type, hash): type} a subscriber may take besides the topic's own
            name: {(dds_type(t), NO_HASH if hashless else msgs.type_hash(t)): t for t in types}
            for name, types in (accepts or {}).items()
        }
        self._msgtypes = dict(topics)
        ns = "" if self.namespace == "/" else self.namespace[1:]
        self.prefix = f"{self.domain}/{ns}" if ns else str(self.domain)
        self._ids = itertools.count()
        self._nid = next(self._ids)
        self._lock = threading.Lock()
        self._graph: dict[bytes, str] = {}  # publisher GID -> node name, from the graph's tokens
        self._tokens = [self._declare(self._token_base(self._nid, "NN"))]
        self._graph_listener = z.liveliness().declare_subscriber(
            f"{ADMIN}/{self.domain}/**", self._on_graph, history=True
        )

    # -- keys

    def _topic_fqn(self, name: str) -> str:
        return f"{'' if self.namespace == '/' else self.namespace}/{name}"

    def key(self, name: str) -> str:
        """The data key of topic ``name``: ``<domain>/<ns>/<name>/<dds type>/<hash>``."""
        dds, hash_ = self._types[name]
        return f"{self.prefix}/{name}/{dds}/{hash_}"

    def key_expr(self, pattern: str) -> str:
        """What to subscribe to for a topic or ``**``: any type and hash, so mismatches can be counted."""
        return f"{self.prefix}/**" if pattern == "**" else f"{self.prefix}/{pattern}/*/*"

    def topic_of(self, key: str) -> str | None:
        """The lira-hw topic of a data key, or None when the key is not one of ours."""
        key = str(key)
        if not key.startswith(self.prefix + "/"):
            return None
        name = key[len(self.prefix) + 1 :].rsplit("/", 2)[0]
        return name if name in self._types else None

    # -- samples

    def reject(self, sample: zenoh.Sample, also: bool = False) -> str | None:
        """Why a sample must be dropped (another type or hash, no or a bad attachment), or None.

        ``also``: a type the topic also accepts (``accepts``) passes too.
        """
        raw = sample.attachment
        return self.check(str(sample.key_expr), None if raw is None else raw.to_bytes(), also)

    def check(self, key: str, attachment: bytes | None, also: bool = False) -> str | None:
        """``reject`` on a sample's key and attachment bytes."""
        parts = key[len(self.prefix) + 1 :].rsplit("/", 2)
        expected = self._types.get(parts[0]) if len(parts) == 3 else None
        if expected is None:
            return "not a lira-hw topic"
        if also and (parts[1], parts[2]) in self._also.get(parts[0], {}):
            return attachment_problem(attachment)
        if parts[1] != expected[0]:
            return f"type {ros_type(parts[1])}"
        if parts[2] != expected[1]:
            return f"type hash {parts[2]}"
        return attachment_problem(attachment)

    def msgtype(self, key: str, name: str) -> str:
        """The message type of a sample of topic ``name`` on data ``key`` that passed ``reject``."""
        dds, hash_ = str(key).rsplit("/", 2)[1:]
        return self._also.get(name, {}).get((dds, hash_), self._msgtypes[name])

    def source(self, sample: zenoh.Sample) -> str:
        """The publisher GID (hex) of a sample that passed ``reject``."""
        return sample.attachment.to_bytes()[17:ATTACHMENT_SIZE].hex()

    def source_name(self, source: str) -> str:
        """The ROS 2 node behind a publisher GID, from the graph (the GID when unknown)."""
        with self._lock:
            return self._graph.get(bytes.fromhex(source), source)

    # -- endpoints and tokens

    def publisher(self, name: str) -> Callable[[], bytes]:
        """Declare the publisher token of ``name``; returns the callable making each sample's attachment."""
        token = self._endpoint(name, "MP")
        gid = self._gid(token)
        sequence = itertools.count(1)
        return lambda: attachment(next(sequence), gid)

    def subscriber(self, name: str, also: bool = False) -> None:
        """Declare the subscription token of ``name`` (and of each type it also accepts, with ``also``)."""
        self._endpoint(name, "MS")
        for dds, hash_ in self._also.get(name, {}) if also else ():
            self._endpoint(name, "MS", (dds, hash_))

    def _token_base(self, eid: int, kind: str) -> str:
        zid = str(self._z.info.zid())
        return f"{ADMIN}/{self.domain}/{zid}/{self._nid}/{eid}/{kind}/%/{mangle(self.namespace)}/{self.node}"

    def _endpoint(self, name: str, kind: str, typed: tuple[str, str] | None = None) -> str:
        dds, hash_ = typed or self._types[name]
        token = f"{self._token_base(next(self._ids), kind)}/{mangle(self._topic_fqn(name))}/{dds}/{hash_}/"
        token += QOS.get(name, DEFAULT).token()
        self._tokens.append(self._declare(token))
        return token

    def _declare(self, token: str) -> Any:
        return self._z.liveliness().declare_token(token)

    def _gid(self, token: str) -> bytes:
        """rmw_zenoh's GID of an entity: XXH3-128 of its token, low then high 64 bits, little endian."""
        return self._xxh3(token.encode()).intdigest().to_bytes(GID_SIZE, "little")

    def _on_graph(self, sample: zenoh.Sample) -> None:
        token = str(sample.key_expr)
        parts = token.split("/")
        if len(parts) < 13 or parts[5] != "MP":
            return
        ns = parts[7].replace("%", "/")
        node = f"{'' if ns == '/' else ns}/{parts[8]}"
        gid = self._gid(token)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._graph[gid] = node
            else:
                self._graph.pop(gid, None)

    def close(self) -> None:
        """Withdraw every token of this node."""
        self._graph_listener.undeclare()
        for token in self._tokens:
            token.undeclare()
        self._tokens.clear()
