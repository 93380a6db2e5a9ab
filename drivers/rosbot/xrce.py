"""A DDS-XRCE agent for one micro-ROS client on one link: session, streams, entities, data (no I/O).

``Agent.handle(message)`` takes one unframed XRCE message from the client; what the agent answers
collects in ``take()`` (messages to frame and send), and the samples the client publishes go to
``on_sample(topic, type_name, cdr)``. ``publish(topic, cdr)`` pushes a sample to the client's
subscription on that topic, on the stream its READ_DATA asked for. ``poll(now)`` repeats HEARTBEATs
for unacknowledged reliable output. What it implements is what eProsima's client (the library the
ROSbot firmware is built on) needs: CREATE_CLIENT/STATUS_AGENT, binary CREATEs answered at once,
best-effort and reliable streams both ways (ACKNACK/HEARTBEAT, a window of 4, FRAGMENTs), READ_DATA
and DATA, WRITE_DATA, TIMESTAMP/TIMESTAMP_REPLY and GET_INFO/INFO. Little-endian everywhere.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

# Submessage ids.
CREATE_CLIENT, CREATE, GET_INFO, DELETE, STATUS_AGENT, STATUS, INFO = 0, 1, 2, 3, 4, 5, 6
WRITE_DATA, READ_DATA, DATA, ACKNACK, HEARTBEAT, RESET, FRAGMENT = 7, 8, 9, 10, 11, 12, 13
TIMESTAMP, TIMESTAMP_REPLY = 14, 15

STREAM_NONE, BEST_EFFORT, RELIABLE = 0x00, 0x01, 0x80
KINDS = {1: "participant", 2: "topic", 3: "publisher", 4: "subscriber", 5: "datawriter", 6: "datareader",
         7: "requester", 8: "replier"}  # fmt: skip
OBJECTID_AGENT, OBJECTID_CLIENT = 0xFFFD, 0xFFFE
COOKIE = b"XRCE"
AGENT_REPRESENTATION = COOKIE + bytes((1, 0, 0x01, 0x0F, 0))  # version 1.0, vendor eProsima, no properties
STATUS_OK = 0x00
LAST_FRAGMENT = 0x02
MTU = 508  # the client's default (512-byte transport buffer less the 4-byte length)
WINDOW = 4  # the client's reliable input history (RMW_UXRCE_STREAM_HISTORY)
HEARTBEAT_PERIOD = 0.2  # [s] between HEARTBEATs while reliable output is unacknowledged


def seq_add(a: int, n: int) -> int:
    """16-bit sequence arithmetic."""
    return (a + n) & 0xFFFF


def seq_less(a: int, b: int) -> bool:
    """RFC 1982 comparison of 16-bit sequence numbers."""
    return a != b and ((b - a) & 0xFFFF) < 0x8000


def header(session: int, stream: int, seq: int) -> bytes:
    """A message header without a client key (session ids >= 0x80)."""
    return struct.pack("<BBH", session, stream, seq)


def submessage(sub_id: int, payload: bytes, flags: int = 0x01) -> bytes:
    """A submessage (little-endian flag set), padded to 4 bytes for the next one."""
    body = struct.pack("<BBH", sub_id, flags, len(payload)) + payload
    return body + bytes(-len(body) % 4)


def message(session: int, stream: int, seq: int, *subs: bytes) -> bytes:
    """A message of already built submessages (the last one's padding removed)."""
    body = b"".join(subs)
    if subs:
        last_len = 4 + struct.unpack_from("<H", subs[-1], 2)[0]
        body = body[: len(body) - len(subs[-1]) + last_len]
    return header(session, stream, seq) + body


def split_submessages(data: bytes, offset: int = 0) -> list[tuple[int, int, bytes]]:
    """``(id, flags, payload)`` of each submessage from ``offset``, each 4-aligned to the buffer start."""
    out = []
    pos = offset
    while len(data) - pos >= 4:
        sub_id, flags, length = struct.unpack_from("<BBH", data, pos)
        if pos + 4 + length > len(data):
            raise ValueError(f"submessage {sub_id} claims {length} bytes, {len(data) - pos - 4} left")
        out.append((sub_id, flags, data[pos + 4 : pos + 4 + length]))
        pos += 4 + length
        pos += -pos % 4
    return out


class CdrReader:
    """Classic CDR (XCDR1, little-endian) over a buffer, aligned relative to its start."""

    def __init__(self, data: bytes, pos: int = 0) -> None:
        self.data, self.pos = data, pos

    def _take(self, fmt: str, size: int) -> int:
        self.pos += -self.pos % size
        value = struct.unpack_from(fmt, self.data, self.pos)[0]
        self.pos += size
        return value

    def u8(self) -> int:
        """An octet."""
        return self._take("<B", 1)

    def u16(self) -> int:
        """An unsigned short."""
        return self._take("<H", 2)

    def u32(self) -> int:
        """An unsigned long."""
        return self._take("<I", 4)

    def string(self) -> str:
        """A string: u32 length including the NUL (0 for a NULL string), the bytes, the NUL."""
        n = self.u32()
        if self.pos + n > len(self.data):
            raise ValueError("string runs past the end")
        raw = self.data[self.pos : self.pos + n]
        self.pos += n
        return raw.rstrip(b"\0").decode("utf-8", "replace")

    def object_id(self) -> int:
        """An ObjectId (2 octets, big-endian order)."""
        value = struct.unpack_from(">H", self.data, self.pos)[0]
        self.pos += 2
        return value


@dataclass
class Entity:
    """One object the client created: its kind, name and type, and what it hangs from."""

    object_id: int
    kind: str
    name: str = ""  # participant: node name; topic: topic name; replier: service name
    type_name: str = ""
    parent: int = 0
    topic: int = 0  # datawriter / datareader: the TOPIC object
    reliable: bool = False
    depth: int = 0


def parse_create(payload: bytes) -> Entity:
    """The entity a binary CREATE describes (``ValueError``/``struct.error`` when malformed)."""
    r = CdrReader(payload)
    r.pos = 2
    object_id = r.object_id()
    kind_id = r.u8()
    if r.u8() != 0x03:
        raise ValueError("only the binary representation is supported")
    blob_len = r.u32()
    blob = payload[r.pos : r.pos + blob_len]
    if len(blob) != blob_len:
        raise ValueError("CREATE blob runs past the end")
    after = CdrReader(payload, r.pos + blob_len)
    e = Entity(object_id, KINDS.get(kind_id, f"kind {kind_id}"))
    b = CdrReader(blob)
    if kind_id == 1:
        b.pos = 2  # has_domain_ref, has_qos_profile_ref
        e.name = b.string()
    elif kind_id == 2:
        e.name = b.string()
        b.pos += 2  # has_type_ref, has_type_name
        e.type_name = b.string()
        e.parent = after.object_id()
    elif kind_id in (5, 6):
        e.topic = b.object_id()
        if b.u8():  # has_qos
            flags = b.u16()
            e.reliable = bool(flags & 0x01)
            if b.u8():
                e.depth = b.u16()
        e.parent = after.object_id()
    elif kind_id in (7, 8):
        e.name = b.string()
        e.type_name = b.string()
        e.parent = after.object_id()
    else:
        e.parent = after.object_id() if len(payload) - after.pos >= 2 else 0
    return e


@dataclass
class _ReliableIn:
    """The client's reliable stream as received: in order, stash within the window, fragments."""

    next_seq: int = 0
    stash: dict[int, list[tuple[int, int, bytes]]] = field(default_factory=dict)
    fragments: bytearray = field(default_factory=bytearray)

    def missing_bitmap(self) -> int:
        """Bit i set: seq ``next_seq + i`` is missing while a later one arrived."""
        if not self.stash:
            return 0
        ahead = max((s - self.next_seq) & 0xFFFF for s in self.stash)
        return sum(1 << i for i in range(min(ahead, 16)) if seq_add(self.next_seq, i) not in self.stash)


@dataclass
class _ReliableOut:
    """The agent's reliable stream to the client: unacknowledged history and a queue past the window."""

    next_seq: int = 0
    unacked: dict[int, bytes] = field(default_factory=dict)
    queue: list[bytes] = field(default_factory=list)  # message bodies (after the header) waiting
    last_heartbeat: float = -math.inf


class Agent:
    """The agent side of one client's session, driven by ``handle`` and ``poll``."""

    def __init__(
        self,
        on_sample: Callable[[str, str, bytes], None] | None = None,
        *,
        clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.on_sample = on_sample or (lambda topic, type_name, cdr: None)
        self.clock = clock
        self.monotonic = monotonic
        self.counts: dict[str, int] = dict.fromkeys(
            ("sessions", "pings", "time_syncs", "samples_in", "samples_out", "bad_messages",
             "unknown_writers", "duplicates", "resends", "dropped_samples"),
            0,
        )  # fmt: skip
        self._out: list[bytes] = []
        self._reset_session()
        self.session: int | None = None
        self.client_key = b""

    def _reset_session(self) -> None:
        self.synced = False  # the client synchronised its clock (the firmware's last setup step)
        self.entities: dict[int, Entity] = {}
        self.readers: dict[int, tuple[int, int]] = {}  # datareader id -> (READ_DATA request id, stream)
        self.mtu = MTU
        self._be_in_last = 0xFFFF
        self._be_out_seq = 0
        self._rel_in = _ReliableIn()
        self._rel_out = _ReliableOut()

    # --- what the owner reads -----------------------------------------------------------------------

    @property
    def node_name(self) -> str | None:
        """The participant's name (the ROS node), once created."""
        return next((e.name for e in self.entities.values() if e.kind == "participant"), None)

    def topic_of(self, endpoint: Entity) -> Entity | None:
        """The TOPIC object a datawriter or datareader was created on."""
        return self.entities.get(endpoint.topic)

    def endpoints(self) -> list[tuple[str, str, str, bool]]:
        """``(direction, topic, type, reliable)`` of every datawriter ("out") and datareader ("in")."""
        out = []
        for e in self.entities.values():
            topic = self.topic_of(e) if e.kind in ("datawriter", "datareader") else None
            if topic is not None:
                out.append(
                    ("out" if e.kind == "datawriter" else "in", topic.name, topic.type_name, e.reliable)
                )
        return out

    def subscribed(self, topic: str) -> bool:
        """True once the client's subscription to ``topic`` asked for data (READ_DATA)."""
        return self._reader_for(topic) is not None

    def take(self) -> list[bytes]:
        """The messages to send, oldest first (the caller frames them)."""
        out, self._out = self._out, []
        return out

    # --- client -> agent ---------------------------------------------------------------------------

    def handle(self, data: bytes) -> None:
        """One XRCE message from the client; malformed ones are counted and dropped."""
        try:
            self._handle(data)
        except (ValueError, struct.error, IndexError, UnicodeDecodeError):
            self.counts["bad_messages"] += 1

    def _handle(self, data: bytes) -> None:
        if len(data) < 4:
            raise ValueError("shorter than a header")
        session, stream, seq = struct.unpack_from("<BBH", data)
        offset = 4 if session >= 0x80 else 8
        if len(data) < offset:
            raise ValueError("shorter than its header (a session below 0x80 carries a client key)")
        subs = split_submessages(data, offset)
        if not subs:
            raise ValueError("a header without a submessage")
        if stream == STREAM_NONE:
            for sub in subs:
                self._submessage(session, stream, *sub)
        elif stream & 0x80:
            self._reliable(session, stream, seq, subs)
        else:
            if not seq_less(self._be_in_last, seq):
                self.counts["duplicates"] += 1
                return
            self._be_in_last = seq
            for sub in subs:
                self._submessage(session, stream, *sub)

    def _reliable(self, session: int, stream: int, seq: int, subs: list[tuple[int, int, bytes]]) -> None:
        rin = self._rel_in
        if seq == rin.next_seq:
            self._deliver(session, stream, subs)
            rin.next_seq = seq_add(seq, 1)
            while rin.next_seq in rin.stash:
                self._deliver(session, stream, rin.stash.pop(rin.next_seq))
                rin.next_seq = seq_add(rin.next_seq, 1)
        elif seq_less(rin.next_seq, seq) and seq_less(seq, seq_add(rin.next_seq, 16)):
            rin.stash[seq] = subs
        else:
            self.counts["duplicates"] += 1
        self._acknack(stream)

    def _deliver(self, session: int, stream: int, subs: list[tuple[int, int, bytes]]) -> None:
        for sub_id, flags, payload in subs:
            if sub_id == FRAGMENT:
                frag = self._rel_in.fragments
                frag += payload
                if flags & LAST_FRAGMENT:
                    whole = bytes(frag)
                    frag.clear()
                    for inner in split_submessages(whole):
                        self._submessage(session, stream, *inner)
            else:
                self._submessage(session, stream, sub_id, flags, payload)

    def _acknack(self, stream: int) -> None:
        rin = self._rel_in
        bits = rin.missing_bitmap()
        payload = struct.pack("<HBBB", rin.next_seq, bits >> 8, bits & 0xFF, stream)
        self._send_control(submessage(ACKNACK, payload))

    def _submessage(self, session: int, stream: int, sub_id: int, flags: int, payload: bytes) -> None:
        if sub_id == CREATE_CLIENT:
            self._create_client(payload)
        elif sub_id == GET_INFO:
            self._info(session, payload)
        elif self.session is None:
            return  # in-session traffic from a client this agent has no session with: it will reboot
        elif sub_id == CREATE:
            self._create(stream, payload)
        elif sub_id == DELETE:
            self._delete(stream, payload)
        elif sub_id == WRITE_DATA:
            self._write_data(payload)
        elif sub_id == READ_DATA:
            reader = struct.unpack_from(">H", payload, 2)[0]
            self.readers[reader] = (struct.unpack_from(">H", payload)[0], payload[4])
        elif sub_id == TIMESTAMP:
            self._timestamp(payload)
        elif sub_id == HEARTBEAT:
            self._acknack(payload[4])
        elif sub_id == ACKNACK:
            self._on_acknack(payload)

    def _create_client(self, payload: bytes) -> None:
        if payload[:4] != COOKIE or payload[4] != 1:
            self._send_control(submessage(STATUS_AGENT, bytes((0x86, 0))), session=0x81)  # incompatible
            return
        self._reset_session()
        self.client_key = bytes(payload[8:12])
        self.session = payload[12]
        if len(payload) >= 16 and payload[13] == 0:
            self.mtu = struct.unpack_from("<H", payload, 14)[0] or MTU
        self.counts["sessions"] += 1
        self._send_control(submessage(STATUS_AGENT, bytes((STATUS_OK, 0)) + AGENT_REPRESENTATION))

    def _info(self, session: int, payload: bytes) -> None:
        self.counts["pings"] += 1
        has_session = 1 if self.session is not None else 0
        body = (
            payload[:2] + struct.pack(">H", OBJECTID_AGENT) + bytes((STATUS_OK, has_session))
            + bytes((1, 0x0D)) + AGENT_REPRESENTATION[:8] + bytes((0, 1, 0x0D, 0))
            + struct.pack("<hxxI", 1, 0)
        )  # fmt: skip
        self._out.append(header(session, STREAM_NONE, 0) + submessage(INFO, body)[: 4 + len(body)])

    def _create(self, stream: int, payload: bytes) -> None:
        request_id = payload[:2]
        try:
            entity = parse_create(payload)
            self.entities[entity.object_id] = entity
            status = STATUS_OK
        except (ValueError, struct.error, IndexError):
            self.counts["bad_messages"] += 1
            status = 0x85  # ERR_INVALID_DATA
        self._status(stream, request_id + payload[2:4], status)

    def _delete(self, stream: int, payload: bytes) -> None:
        object_id = struct.unpack_from(">H", payload, 2)[0]
        if object_id == OBJECTID_CLIENT:
            self._status(STREAM_NONE, payload[:4], STATUS_OK)
            self._reset_session()
            self.session = None
            return
        self.entities.pop(object_id, None)
        self.readers.pop(object_id, None)
        self._status(stream, payload[:4], STATUS_OK)

    def _status(self, stream: int, request: bytes, status: int) -> None:
        sub = submessage(STATUS, request + bytes((status, 0)))
        if stream & 0x80:
            self._send_reliable(sub)
        elif stream == STREAM_NONE:
            self._send_control(sub)
        else:
            self._send_best_effort(sub)

    def _write_data(self, payload: bytes) -> None:
        writer = self.entities.get(struct.unpack_from(">H", payload, 2)[0])
        topic = self.topic_of(writer) if writer is not None else None
        if topic is None:
            self.counts["unknown_writers"] += 1
            return
        self.counts["samples_in"] += 1
        name = topic.name.removeprefix("rt/")
        self.on_sample(name, topic.type_name, bytes(payload[4:]))

    def _timestamp(self, payload: bytes) -> None:
        self.counts["time_syncs"] += 1
        self.synced = True
        t = self.clock()
        sec = math.floor(t)
        now = struct.pack("<iI", sec, int((t - sec) * 1e9))
        self._send_control(submessage(TIMESTAMP_REPLY, now + now + bytes(payload[:8])))

    def _on_acknack(self, payload: bytes) -> None:
        first, hi, lo, _stream = struct.unpack_from("<HBBB", payload)
        out = self._rel_out
        for seq in [s for s in out.unacked if seq_less(s, first)]:
            del out.unacked[seq]
        bits = hi << 8 | lo
        for i in range(16):
            seq = seq_add(first, i)
            if bits & (1 << i) and seq in out.unacked:
                self._out.append(out.unacked[seq])
                self.counts["resends"] += 1
        self._flush_reliable()

    # --- agent -> client ---------------------------------------------------------------------------

    def publish(self, topic: str, cdr: bytes) -> bool:
        """Send a sample to the client's subscription on ``topic``; False when there is none (yet)."""
        found = self._reader_for(topic)
        if found is None or self.session is None:
            self.counts["dropped_samples"] += 1
            return False
        reader, (request_id, stream) = found
        sub = submessage(DATA, struct.pack(">HH", request_id, reader) + cdr)
        if stream & 0x80:
            self._send_reliable(sub)
        elif len(sub) + 4 > self.mtu:
            self.counts["dropped_samples"] += 1  # a best-effort message must fit the client's buffer
            return False
        else:
            self._send_best_effort(sub)
        self.counts["samples_out"] += 1
        return True

    def _reader_for(self, topic: str) -> tuple[int, tuple[int, int]] | None:
        for reader, request in self.readers.items():
            e = self.entities.get(reader)
            t = self.topic_of(e) if e is not None else None
            if t is not None and t.name in (topic, f"rt/{topic}"):
                return reader, request
        return None

    def poll(self, now: float | None = None) -> None:
        """HEARTBEAT the reliable output while some of it is unacknowledged."""
        now = self.monotonic() if now is None else now
        out = self._rel_out
        if out.unacked and now - out.last_heartbeat >= HEARTBEAT_PERIOD:
            out.last_heartbeat = now
            seqs = list(out.unacked)  # in the order they were sent
            self._send_control(submessage(HEARTBEAT, struct.pack("<HHB", seqs[0], seqs[-1], RELIABLE)))

    def _send_control(self, sub: bytes, session: int | None = None) -> None:
        self._out.append(message(session or self.session or 0x81, STREAM_NONE, 0, sub))

    def _send_best_effort(self, sub: bytes) -> None:
        self._out.append(message(self.session or 0x81, BEST_EFFORT, self._be_out_seq, sub))
        self._be_out_seq = seq_add(self._be_out_seq, 1)

    def _send_reliable(self, sub: bytes) -> None:
        body = message(0, 0, 0, sub)[4:]
        room = self.mtu - 4  # header
        if len(body) <= room:
            self._rel_out.queue.append(body)
        else:
            chunk = room - 4  # FRAGMENT subheader
            pieces = [body[i : i + chunk] for i in range(0, len(body), chunk)]
            for i, piece in enumerate(pieces):
                flags = 0x01 | (LAST_FRAGMENT if i == len(pieces) - 1 else 0)
                self._rel_out.queue.append(message(0, 0, 0, submessage(FRAGMENT, piece, flags))[4:])
        self._flush_reliable()

    def _flush_reliable(self) -> None:
        out = self._rel_out
        while out.queue and len(out.unacked) < WINDOW:
            msg = header(self.session or 0x81, RELIABLE, out.next_seq) + out.queue.pop(0)
            out.unacked[out.next_seq] = msg
            out.next_seq = seq_add(out.next_seq, 1)
            self._out.append(msg)
