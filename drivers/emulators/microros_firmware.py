"""A ROSbot 2 / 2R / 2 PRO CORE2 running husarion/rosbot_ros2_firmware: a micro-ROS (XRCE-DDS) client.

It behaves on the wire as the firmware's main loop and eProsima's client library do, written from
the firmware's side (only the byte framing is shared with the agent, and that is checked against
the documented frames in the tests): boot pings (out-of-session GET_INFO every 200 ms, a reset after
30 unanswered), CREATE_CLIENT, then every entity one at a time with a 100 ms STATUS deadline, a
READ_DATA after each subscription, a time sync with a 1 s deadline; then, connected, joint states
at 20 Hz, IMU, ranges, battery (reliable) and buttons (reliable, on change), an in-session ping
every 2 s (5 x 200 ms). Any missed deadline resets the MCU (a new session with a new client key).
``/_motors_cmd`` takes four wheel speeds [rad/s] in the order [RR, RL, FR, FL], zeroed by a 1 s
watchdog; the encoders integrate them, and the body moves through a ``BaseSource`` (a synthetic
room by default, or the PyBullet world via ``sim.world_source.WorldSource``).
"""

from __future__ import annotations

import math
import random
import struct
import time
from dataclasses import dataclass
from pathlib import Path

from drivers.emulators.pty_device import PtyDevice
from drivers.emulators.sources import BaseSource, SyntheticRoom
from drivers.rosbot.xrce_framing import FrameParser, encode_frame

# The emulated body: the firmware's wheel radius (include/wheels.hpp, 0.085 m diameter) and the
# effective skid-steer track Husarion's controller config uses (0.186 m x 1.45).
WHEEL_RADIUS = 0.085 / 2
BODY_TRACK = 0.186 * 1.45
JOINTS = ("rr_wheel_joint", "rl_wheel_joint", "fr_wheel_joint", "fl_wheel_joint")
NODE = "rosbot_ros2_firmware"

# Publish rates of the firmware [Hz]: joint states every 5th 10-ms tick, IMU up to each tick, ranges
# on a 200 ms timer, battery every 40 ticks.
RATES = {"joint_states": 20.0, "imu": 100.0, "range": 5.0, "battery": 2.5}

# Submessage ids and streams (DDS-XRCE / eProsima).
_CREATE_CLIENT, _CREATE, _GET_INFO, _STATUS_AGENT, _STATUS, _INFO = 0, 1, 2, 4, 5, 6
_WRITE_DATA, _READ_DATA, _DATA, _ACKNACK, _HEARTBEAT, _FRAGMENT = 7, 8, 9, 10, 11, 13
_TIMESTAMP, _TIMESTAMP_REPLY = 14, 15
_BE, _REL = 0x01, 0x80
_KIND = {"participant": 1, "topic": 2, "publisher": 3, "subscriber": 4, "datawriter": 5, "datareader": 6,
         "replier": 8}  # fmt: skip


@dataclass(frozen=True)
class Endpoint:
    """One rclc publisher, subscription or service of the firmware, in creation order."""

    kind: str  # "pub", "sub" or "srv"
    name: str  # ROS name without the leading slash
    type_name: str  # DDS type name (services: without the _Request_ / _Response_ suffix)
    reliable: bool = False


_PARAM = "rcl_interfaces::srv::dds_::"
ENDPOINTS = (
    Endpoint("sub", "_motors_cmd", "std_msgs::msg::dds_::Float32MultiArray_"),
    Endpoint("pub", "_motors_response", "sensor_msgs::msg::dds_::JointState_"),
    Endpoint("sub", "cmd_ser", "std_msgs::msg::dds_::UInt32MultiArray_"),
    Endpoint("pub", "_imu/data_raw", "sensor_msgs::msg::dds_::Imu_"),
    Endpoint("pub", "battery", "sensor_msgs::msg::dds_::BatteryState_", reliable=True),
    *(Endpoint("pub", f"range/{s}", "sensor_msgs::msg::dds_::Range_") for s in ("fr", "fl", "rr", "rl")),
    Endpoint("pub", "button/left", "std_msgs::msg::dds_::Bool_", reliable=True),
    Endpoint("pub", "button/right", "std_msgs::msg::dds_::Bool_", reliable=True),
    Endpoint("sub", "led/left", "std_msgs::msg::dds_::Bool_"),
    Endpoint("sub", "led/right", "std_msgs::msg::dds_::Bool_"),
    *(
        Endpoint("srv", f"{NODE}/{s}", f"{_PARAM}{t}", reliable=True)
        for s, t in (
            ("get_parameters", "GetParameters"),
            ("get_parameter_types", "GetParameterTypes"),
            ("set_parameters", "SetParameters"),
            ("list_parameters", "ListParameters"),
            ("describe_parameters", "DescribeParameters"),
        )
    ),
    Endpoint("pub", "parameter_events", "rcl_interfaces::msg::dds_::ParameterEvent_", reliable=True),
    Endpoint("srv", "get_cpu_id", "std_srvs::srv::dds_::Trigger", reliable=True),
)


def _oid(index: int, kind: str) -> bytes:
    """An ObjectId: 12-bit index and 4-bit kind, big-endian."""
    return bytes((index >> 4, ((index & 0xF) << 4) | _KIND[kind]))


def _string(s: str | None) -> bytes:
    """A CDR string at a 4-aligned offset (None: a NULL C string, length 0)."""
    if s is None:
        return struct.pack("<I", 0)
    raw = s.encode() + b"\0"
    return struct.pack("<I", len(raw)) + raw


def _pad(buf: bytearray, size: int) -> None:
    buf += bytes(-len(buf) % size)


def _sub(sub_id: int, payload: bytes, flags: int = 0x01) -> bytes:
    return struct.pack("<BBH", sub_id, flags, len(payload)) + payload


class MicroRosFirmware(PtyDevice):
    """rosbot_ros2_firmware's micro-ROS side over a pty, fed by a ``BaseSource``."""

    def __init__(
        self,
        source: BaseSource | None = None,
        *,
        rates: dict[str, float] | None = None,
        entity_timeout: float = 0.1,
        sync_timeout: float = 1.0,
        ping_period: float = 2.0,
        ping_timeout: float = 0.2,
        ping_attempts: int = 5,
        boot_ping_period: float = 0.2,
        boot_pings: int = 30,
        fail_delay: float = 2.0,
        motor_watchdog: float = 1.0,
        body_track: float = BODY_TRACK,
        link: str | Path | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link=link)
        self.source: BaseSource = source or SyntheticRoom()
        self.rates = {**RATES, **(rates or {})}
        self.entity_timeout, self.sync_timeout = entity_timeout, sync_timeout
        self.ping_period, self.ping_timeout, self.ping_attempts = ping_period, ping_timeout, ping_attempts
        self.boot_ping_period, self.boot_pings = boot_ping_period, boot_pings
        self.fail_delay = fail_delay
        self.motor_watchdog = motor_watchdog
        self.body_track = body_track  # [m] how the body turns for a wheel speed difference (the floor's grip)
        self.rng = random.Random(seed)
        self.reboots = 0
        self.sessions = 0  # times the whole creation and time sync succeeded
        self.failures: list[str] = []  # why each reset happened
        self.wheel_frames: list[tuple[float, tuple[float, ...]]] = []  # every accepted _motors_cmd
        self.ignored_commands = 0  # _motors_cmd samples without exactly four floats
        self.leds: dict[str, bool] = {}
        self.servo_commands: list[tuple[int, ...]] = []
        self.distance = 0.0  # [m] the body travelled (what the driver's odometry should find)
        self.create_rtts: list[float] = []  # [s] CREATE to its STATUS, every entity of every session
        self.yaw = 0.0  # [rad] what the IMU's orientation integrates
        self._last_tick = time.monotonic()
        self._boot(time.monotonic())

    # --- power-on --------------------------------------------------------------------------------

    def _boot(self, now: float, delay: float = 0.0) -> None:
        """NVIC_SystemReset: every stream, entity and motor back to power-on."""
        self.parser = FrameParser()
        self.state = "reset"
        self._state_since = now
        self._wake = now + delay
        self._boot_t0 = now + delay  # uxr_nanos() counts from here
        self.key = bytes(self.rng.randrange(1, 256) for _ in range(4))
        self.targets = (0.0, 0.0, 0.0, 0.0)
        self.positions = [0.0] * 4
        self._last_cmd = -math.inf
        self._pings_sent = 0
        self._awaiting: tuple[str, object] | None = None
        self._deadline = math.inf
        self._accept_until = math.inf  # a ping's answer counts until then
        self._sent_at = now  # when the CREATE now awaiting its STATUS went out
        self._plan: list[tuple[str, bytes]] = []  # (kind, CREATE payload) or ("read", READ_DATA payload)
        self._ids: dict[str, int] = {}
        self.writers: dict[str, bytes] = {}  # topic -> datawriter ObjectId
        self.readers: dict[bytes, str] = {}  # datareader ObjectId -> topic
        self._request = 10
        self._out_seq = {_BE: 0, _REL: 0}
        self._unacked: dict[int, bytes] = {}
        self._last_heartbeat = now
        self._in_last = {_BE: 0xFFFF, _REL: 0xFFFF}
        self._in_stash: dict[int, list[tuple[int, int, bytes]]] = {}
        self._fragments = bytearray()
        self._epoch_offset: float | None = None
        self._due: dict[str, float] = {}
        self._next_ping = math.inf
        self._ping_try = 0
        self._buttons = {"left": False, "right": False}

    def on_plug(self) -> None:
        """A fresh pty is a freshly powered board."""
        if hasattr(self, "parser"):
            self._boot(time.monotonic())

    def reboot(self) -> None:
        """Reset the MCU now (as its watchdog or a power glitch would)."""
        with self.lock:
            self.reboots += 1
            self.failures.append("reboot requested")
            self._boot(time.monotonic())

    def inject(self, data: bytes) -> None:
        """Write raw bytes (garbage, truncated or corrupted frames) into the stream to the host."""
        self.write(data)

    def press_button(self, side: str, pressed: bool = True) -> None:
        """Press (or release) the board's left or right button."""
        with self.lock:
            if self.state == "connected" and self._buttons.get(side) != pressed:
                self._buttons[side] = pressed
                self._publish(f"button/{side}", bytes((int(pressed),)))

    @property
    def connected(self) -> bool:
        """True while a session is up (entities created and time synchronised)."""
        return self.state == "connected"

    @property
    def node_name(self) -> str:
        """The ROS node the firmware creates."""
        return NODE

    def _fail(self, reason: str, now: float, delay: float | None = None) -> None:
        """Give up as main.cpp does: (sleep, deinit,) NVIC_SystemReset."""
        self.reboots += 1
        self.failures.append(reason)
        self._boot(now, delay=self.fail_delay if delay is None else delay)

    def _nanos(self, now: float) -> int:
        return int((now - self._boot_t0) * 1e3) * 1_000_000  # the firmware counts milliseconds

    # --- sending ---------------------------------------------------------------------------------

    def _send(self, stream: int, subs: bytes, session: int = 0x81) -> None:
        seq = 0
        if stream:
            seq = self._out_seq[stream]
            self._out_seq[stream] = (seq + 1) & 0xFFFF
        msg = struct.pack("<BBH", session, stream, seq) + subs
        if stream == _REL:
            self._unacked[seq] = msg
        self.write(encode_frame(msg))

    def _next_request(self) -> bytes:
        rid = self._request
        self._request = 10 if rid == 0xFFFF else rid + 1
        return struct.pack(">H", rid)

    def _ping(self, session: int, now: float, timeout: float) -> None:
        """GET_INFO (request 00 0A to the agent, INFO_ACTIVITY); the answer counts within ``timeout``."""
        info = _sub(_GET_INFO, b"\x00\x0a\xff\xfd" + struct.pack("<I", 2))
        self.write(encode_frame(struct.pack("<BBH", session, 0, 0) + info))
        self._awaiting, self._accept_until = ("info", session == 0x81), now + timeout

    def _publish(self, topic: str, cdr: bytes) -> None:
        writer = self.writers.get(topic)
        if writer is None:
            return
        endpoint = next(e for e in ENDPOINTS if e.name == topic)
        sub = _sub(_WRITE_DATA, self._next_request() + writer + cdr)
        if endpoint.reliable:
            if len(self._unacked) >= 4:
                return  # the history is full: rmw_publish fails
            self._send(_REL, sub)
        else:
            self._send(_BE, sub)

    # --- the plan of entities ---------------------------------------------------------------------

    def _make_plan(self) -> None:
        plan: list[tuple[str, bytes]] = []

        def create(kind: str, blob: bytes, tail: bytes) -> bytes:
            index = self._ids.get(kind, 0)
            self._ids[kind] = index + 1
            oid = _oid(index, kind)
            body = bytearray(self._next_request() + oid + bytes((_KIND[kind], 0x03, 0, 0)))
            body += struct.pack("<I", len(blob)) + blob
            if kind == "participant":
                _pad(body, 2)
            body += tail
            plan.append((kind, bytes(body)))
            return oid

        participant = create("participant", b"\x00\x01\x00\x00" + _string(NODE), struct.pack("<h", 255))
        for e in ENDPOINTS:
            flags = 0x03 if e.reliable else 0x02
            qos = struct.pack("<BxHBxH", 1, flags, 1, 10 if e.reliable else 5) + bytes(4)
            if e.kind == "srv":
                blob = bytearray()
                for text in (f"/{e.name}", f"{e.type_name}_Request_", f"{e.type_name}_Response_"):
                    _pad(blob, 4)
                    blob += _string(text)
                for text in (f"rq/{e.name}Request", f"rr/{e.name}Reply"):
                    blob += b"\x01"  # has the topic name
                    _pad(blob, 4)
                    blob += _string(text)
                create("replier", bytes(blob), participant)
                continue
            topic = bytearray(_string(f"rt/{e.name}"))
            topic += b"\x00\x01"
            _pad(topic, 4)
            topic += _string(e.type_name)
            topic_id = create("topic", bytes(topic), participant)
            if e.kind == "pub":
                pub = create("publisher", b"\x00\x00", participant)
                self.writers[e.name] = create("datawriter", topic_id + qos, pub)
            else:
                sub = create("subscriber", b"\x00\x00", participant)
                reader = create("datareader", topic_id + qos + b"\x00", sub)
                self.readers[reader] = e.name
                stream = _REL if e.reliable else _BE
                read = self._next_request() + reader + bytes((stream, 0, 0, 1)) + b"\xff\xff" + bytes(6)
                plan.append(("read", read))
        self._plan = plan

    # --- agent -> firmware ------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now: float) -> None:
        for _src, _dst, payload in self.parser.feed(data):
            if len(payload) < 4:
                continue
            _session, stream, seq = struct.unpack_from("<BBH", payload)
            try:
                subs = self._split(payload, 4)
            except (ValueError, struct.error):
                continue
            if stream == 0:
                for sub in subs:
                    self._on_submessage(0, sub, now)
            elif stream & 0x80:
                self._on_reliable(seq, subs, now)
            elif ((seq - self._in_last[_BE]) & 0xFFFF) in range(1, 0x8000):
                self._in_last[_BE] = seq
                for sub in subs:
                    self._on_submessage(_BE, sub, now)

    @staticmethod
    def _split(data: bytes, pos: int) -> list[tuple[int, int, bytes]]:
        out = []
        while len(data) - pos >= 4:
            sid, flags, n = struct.unpack_from("<BBH", data, pos)
            if pos + 4 + n > len(data):
                raise ValueError("short submessage")
            out.append((sid, flags, data[pos + 4 : pos + 4 + n]))
            pos = (pos + 4 + n + 3) & ~3
        return out

    def _on_reliable(self, seq: int, subs: list[tuple[int, int, bytes]], now: float) -> None:
        ahead = (seq - self._in_last[_REL]) & 0xFFFF
        if 1 <= ahead <= 4:  # the client's window of 4
            self._in_stash[seq] = subs
            nxt = (self._in_last[_REL] + 1) & 0xFFFF
            while nxt in self._in_stash:
                for sid, flags, payload in self._in_stash.pop(nxt):
                    if sid == _FRAGMENT:
                        self._fragments += payload
                        if flags & 0x02:
                            whole, self._fragments = bytes(self._fragments), bytearray()
                            for inner in self._split(whole, 0):
                                self._on_submessage(_REL, inner, now)
                    else:
                        self._on_submessage(_REL, (sid, flags, payload), now)
                self._in_last[_REL] = nxt
                nxt = (nxt + 1) & 0xFFFF
        self._acknack()

    def _acknack(self) -> None:
        first = (self._in_last[_REL] + 1) & 0xFFFF
        bits = 0
        if self._in_stash:
            ahead = max((s - first) & 0xFFFF for s in self._in_stash)
            bits = sum(1 << i for i in range(ahead) if (first + i) & 0xFFFF not in self._in_stash)
        payload = struct.pack("<HBBB", first, bits >> 8, bits & 0xFF, _REL)
        self.write(encode_frame(struct.pack("<BBH", 0x81, 0, 0) + _sub(_ACKNACK, payload)))

    def _on_submessage(self, stream: int, sub: tuple[int, int, bytes], now: float) -> None:
        sid, _flags, p = sub
        waiting = self._awaiting
        if sid == _INFO and len(p) >= 24 and waiting is not None and waiting[0] == "info":
            if now > self._accept_until:
                return
            availability = struct.unpack_from("<h", p, 20)[0]
            in_session = waiting[1]
            if availability > 0 and (not in_session or p[5] != 0):
                self._awaiting = None
                self._on_pong(now)
        elif sid == _STATUS_AGENT and waiting is not None and waiting[0] == "client" and p[:1] == b"\x00":
            self._awaiting = None
            self._transition("entities", now)
        elif sid == _STATUS and waiting is not None and waiting[0] == "status" and p[:2] == waiting[1]:
            if p[4] in (0x00, 0x01):
                self.create_rtts.append(now - self._sent_at)
                self._awaiting = None
                self._next_entity(now)
            else:
                self._fail(f"entity creation refused ({p[4]:#04x})", now)
        elif sid == _TIMESTAMP_REPLY and waiting is not None and waiting[0] == "sync" and len(p) >= 24:
            self._awaiting = None
            t1 = struct.unpack_from("<iI", p, 8)
            t2 = struct.unpack_from("<iI", p, 0)
            t0 = struct.unpack_from("<iI", p, 16)
            t3 = self._nanos(now)
            ns = [s * 1_000_000_000 + n for s, n in (t0, t1, t2)]
            self._epoch_offset = ((ns[0] + t3) - (ns[1] + ns[2])) / 2
            self._connected(now)
        elif sid == _ACKNACK and len(p) >= 5:
            first, hi, lo = struct.unpack_from("<HBB", p)
            for seq in [s for s in self._unacked if ((first - s) & 0xFFFF) in range(1, 0x8000)]:
                del self._unacked[seq]
            bits = hi << 8 | lo
            for i in range(16):
                msg = self._unacked.get((first + i) & 0xFFFF)
                if bits & (1 << i) and msg is not None:
                    self.write(encode_frame(msg))
        elif sid == _HEARTBEAT:
            self._acknack()
        elif sid == _DATA and len(p) >= 4:
            topic = self.readers.get(bytes(p[2:4]))
            if topic is not None:
                self._on_sample(topic, bytes(p[4:]), now)

    def _on_sample(self, topic: str, cdr: bytes, now: float) -> None:
        try:
            if topic == "_motors_cmd":
                values = self._float32_array(cdr, "<f")
                if len(values) != 4:
                    self.ignored_commands += 1
                    return
                if any(math.isnan(v) for v in values):
                    values = [0.0] * 4
                self._move(now)  # the old speeds ran until this command came
                self.targets = tuple(values)
                self._last_cmd = now
                self.wheel_frames.append((now, self.targets))
            elif topic.startswith("led/"):
                self.leds[topic[4:]] = bool(cdr[0])
            elif topic == "cmd_ser":
                self.servo_commands.append(tuple(int(v) for v in self._float32_array(cdr, "<I")))
        except (struct.error, IndexError, ValueError):
            return

    @staticmethod
    def _float32_array(cdr: bytes, fmt: str) -> list[float]:
        """The data of a Float32MultiArray (or UInt32MultiArray with ``<I``), skipping the layout."""
        pos = 0
        (dims,) = struct.unpack_from("<I", cdr, pos)
        pos += 4
        for _ in range(dims):
            (n,) = struct.unpack_from("<I", cdr, pos)
            pos = (pos + 4 + n + 3) & ~3
            pos += 8  # size, stride
        pos += 4  # data_offset
        (count,) = struct.unpack_from("<I", cdr, pos)
        pos += 4
        if pos + 4 * count > len(cdr):
            raise ValueError("array runs past the end")
        return list(struct.unpack_from(f"<{count}{fmt[1]}", cdr, pos))

    # --- the main loop ------------------------------------------------------------------------------

    def _transition(self, state: str, now: float) -> None:
        self.state, self._state_since = state, now
        if state == "ping":
            self._pings_sent = 0
            self._deadline = now
        elif state == "client":
            self._client_tries = 0
            self._deadline = now
        elif state == "entities":
            self._make_plan()
            self._next_entity(now)

    def _on_pong(self, now: float) -> None:
        if self.state == "ping":
            self._transition("client", now)
        elif self.state == "connected":
            self._ping_try = 0
            self._next_ping = now + self.ping_period

    def _next_entity(self, now: float) -> None:
        while self._plan:
            kind, body = self._plan.pop(0)
            if kind == "read":  # READ_DATA: no STATUS awaited
                self._send(_REL, _sub(_READ_DATA, body))
                continue
            self._send(_REL, _sub(_CREATE, body, 0x07))
            self._sent_at = now
            self._awaiting, self._deadline = ("status", body[:2]), now + self.entity_timeout
            return
        self.state = "sync"
        t = self._nanos(now)
        stamp = _sub(_TIMESTAMP, struct.pack("<iI", t // 10**9, t % 10**9))
        self.write(encode_frame(b"\x81\x00\x00\x00" + stamp))
        self._awaiting, self._deadline = ("sync", None), now + self.sync_timeout

    def _connected(self, now: float) -> None:
        self.state = "connected"
        self.sessions += 1
        self._next_ping = now + self.ping_period
        self._ping_try = 0
        self._due = {}

    def tick(self, now: float) -> None:
        self._move(now)
        state = self.state
        if state == "reset":
            if now >= self._wake:
                self._transition("ping", now)
        elif state == "ping":  # rmw_uros_ping_agent(100, 1), then 100 ms sleep; a reset after 30
            if now >= self._deadline:
                if self._pings_sent >= self.boot_pings:
                    self._fail(f"no agent answered {self.boot_pings} boot pings", now, delay=0.0)
                    return
                self._pings_sent += 1
                self._ping(0x80, now, self.boot_ping_period / 2)
                self._deadline = now + self.boot_ping_period
        elif state == "client":
            if now >= self._deadline:
                if self._client_tries >= 10:
                    self._fail("CREATE_CLIENT not answered", now)
                    return
                self._client_tries += 1
                mtu = 508
                payload = b"XRCE\x01\x00\x01\x0f" + self.key + b"\x81\x00" + struct.pack("<H", mtu)
                self.write(encode_frame(b"\x80\x00\x00\x00" + _sub(_CREATE_CLIENT, payload)))
                self._awaiting, self._deadline = ("client", None), now + 1.0
        elif state in ("entities", "sync"):
            if now >= self._deadline:
                self._fail(f"no {'STATUS' if state == 'entities' else 'TIMESTAMP_REPLY'} in time", now)
                return
            self._heartbeat(now)
        elif state == "connected":
            self._run(now)

    def _heartbeat(self, now: float) -> None:
        if self._unacked and now - self._last_heartbeat >= 0.1:
            self._last_heartbeat = now
            seqs = list(self._unacked)
            hb = struct.pack("<HHB", seqs[0], seqs[-1], _REL)
            self.write(encode_frame(b"\x81\x00\x00\x00" + _sub(_HEARTBEAT, hb)))

    def _run(self, now: float) -> None:
        if self._awaiting is not None and now > self._accept_until:  # rmw_uros_ping_agent(200, 5)
            self._ping_try += 1
            if self._ping_try >= self.ping_attempts:
                self._fail("in-session ping failed", now)
                return
            self._awaiting = None
            self._next_ping = now
        if self._awaiting is None and now >= self._next_ping:
            self._ping(0x81, now, self.ping_timeout)
            self._next_ping = math.inf
        self._heartbeat(now)
        for topic, rate in self.rates.items():
            if now >= self._due.get(topic, 0.0):
                self._due[topic] = now + 1.0 / rate
                getattr(self, f"_send_{topic}")(now)

    def _move(self, now: float) -> None:
        """Run the motors from the last tick to ``now``, stopping them where the 1 s watchdog expires."""
        start, self._last_tick = self._last_tick, now
        expiry = self._last_cmd + self.motor_watchdog
        if any(self.targets) and expiry < now:
            self._spin(max(0.0, expiry - start))
            self.targets = (0.0, 0.0, 0.0, 0.0)  # check_speed_watchdog: no command for 1 s
            start = max(start, expiry)
        self._spin(now - start)

    def _spin(self, dt: float) -> None:
        if dt <= 0:
            return
        for i, w in enumerate(self.targets):
            self.positions[i] += w * dt
        rr, rl, fr, fl = self.targets
        right, left = (rr + fr) / 2 * WHEEL_RADIUS, (rl + fl) / 2 * WHEEL_RADIUS
        self.source.step(dt, (right + left) / 2, (right - left) / self.body_track)
        self.distance += abs(self.source.velocity()[0]) * dt
        self.yaw += self.source.velocity()[1] * dt

    # --- samples (CDR written out by hand, as the typesupport lays them out) ------------------------

    def _header(self, now: float, frame_id: str) -> bytearray:
        stamp = 0 if self._epoch_offset is None else self._nanos(now) - self._epoch_offset
        sec, nsec = divmod(int(stamp), 1_000_000_000)
        return bytearray(struct.pack("<iI", sec, nsec) + _string(frame_id))

    def _send_joint_states(self, now: float) -> None:
        b = self._header(now, "wheels_state")
        _pad(b, 4)
        b += struct.pack("<I", 4)
        for name in JOINTS:
            _pad(b, 4)
            b += _string(name)
        for values in (self.positions, self.targets, (0.0,) * 4):
            _pad(b, 4)
            b += struct.pack("<I", 4)
            _pad(b, 8)
            b += struct.pack("<4d", *values)
        self._publish("_motors_response", bytes(b))

    def _send_imu(self, now: float) -> None:
        b = self._header(now, "imu")
        _pad(b, 8)
        b += struct.pack("<4d", 0.0, 0.0, math.sin(self.yaw / 2), math.cos(self.yaw / 2)) + bytes(72)
        b += struct.pack("<3d", 0.0, 0.0, self.source.velocity()[1]) + bytes(72)
        b += struct.pack("<3d", 0.0, 0.0, 9.81) + bytes(72)
        self._publish("_imu/data_raw", bytes(b))

    def _send_range(self, now: float) -> None:
        for name, value in self.source.sensor_ranges().items():
            b = self._header(now, f"{name}_range")
            r = value if 0.01 <= value <= 0.90 else math.nan
            b += b"\x01"
            _pad(b, 4)
            b += struct.pack("<4f", 0.26, 0.01, 0.90, r)
            self._publish(f"range/{name}", bytes(b))

    def _send_battery(self, now: float) -> None:
        b = self._header(now, "battery")
        _pad(b, 4)
        b += struct.pack("<7f", self.source.battery(), 0, 0, 0, 0, 0, 0) + bytes((0, 0, 2, 0))
        b += struct.pack("<II", 0, 0) + _string(None) + _string(None)
        self._publish("battery", bytes(b))
