"""The ROSbot base with the ROS 1 firmware (rosbot-stm32-firmware), over rosserial.

A reader thread negotiates topics (request topics, read TopicInfo, map ids by topic name and type),
answers time requests, decodes pose, velocity, battery, ranges, imu, buttons and joint_states into
latest values, and renegotiates when the firmware stops asking for time. ``drive`` sends
``cmd_vel`` only on the id the firmware announced for it; the LEDs and odometry reset go through the
firmware's ``config`` service. Garbage is skipped and counted. The base is CONNECTING until the
firmware announced ``cmd_vel`` (and again while it renegotiates) and DOWN once the port is gone:
then every call raises ``DeviceLost`` and the driver node's supervisor opens it anew.
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from drivers.rosbot.detect import BAUDS, ROSSERIAL, base_options
from drivers.rosbot.messages import deserialize, layout_for, serialize
from drivers.rosbot.readings import LatestReadings
from drivers.rosbot.rosserial import (
    ID_LOG,
    ID_PUBLISHER,
    ID_SERVICE_SERVER_PUBLISHER,
    ID_SERVICE_SERVER_SUBSCRIBER,
    ID_SUBSCRIBER,
    ID_TIME,
    REQUEST_TOPICS,
    TX_STOP,
    FrameParser,
    encode_frame,
)
from drivers.serial_link import SerialLink
from lira_hw.config import Config
from lira_hw.errors import DeviceError
from lira_hw.geometry import yaw_of_quaternion
from lira_hw.interfaces import Base, Imu, Odometry, Range, Twist

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TopicInfo:
    """One endpoint the firmware announced during negotiation."""

    topic_id: int
    name: str
    msgtype: str
    md5: str
    buffer_size: int


class RosserialBase(LatestReadings, Base):
    """A Husarion ROSbot 2 (CORE2 with the ROS 1 rosserial firmware) on a serial port."""

    def __init__(
        self,
        port: str = "/dev/ttyROSBOT",
        baudrate: int = BAUDS[ROSSERIAL],
        *,
        sync_timeout: float = 5.0,
        negotiate_retry: float = 1.0,
        **base_kwargs: Any,
    ) -> None:
        self.link = SerialLink(port, baudrate, timeout=0.02)
        self.parser = FrameParser()
        self.sync_timeout = sync_timeout
        self.negotiate_retry = negotiate_retry
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "negotiations",
                "sync_losses",
                "time_replies",
                "bad_messages",
                "unknown_ids",
                "dropped_commands",
                "sent_commands",
            ),
            0,
        )
        self.topic_counts: dict[str, int] = {}
        self.firmware_log: deque[str] = deque(maxlen=20)
        self._in: dict[int, TopicInfo] = {}  # firmware publishers by id
        self._out: dict[str, TopicInfo] = {}  # firmware subscribers by name
        self._pose: Odometry | None = None
        self._velocity = (0.0, 0.0)
        self._config_cond = threading.Condition()  # guards the ``config`` service's requests and replies
        self._config_sent = 0  # requests written since the last negotiation
        self._config_answered = 0  # replies read since then: the firmware answers in order
        self._config_replies: dict[int, tuple[str, int] | None] = {}  # awaited requests' replies, by number
        self._leds: bool | None = None
        self._negotiated_at = -math.inf
        self._last_time_request = -math.inf
        self._last_unknown_renegotiation = -math.inf
        self._init_readings()
        super().__init__(**base_kwargs)

    @classmethod
    def from_config(cls, config: Config, **kwargs: Any) -> RosserialBase:
        """The base at ``base.port`` (``base.baudrate``, 525000 when 0) with the configured limits."""
        options = base_options(config, ROSSERIAL) | {"sync_timeout": config["base"]["sync_timeout"]}
        return cls(**{**options, **kwargs})

    # --- what the reader keeps -------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """True once the firmware announced its ``cmd_vel`` subscriber on the current link."""
        return "cmd_vel" in self._out

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every endpoint announced on the current link, by topic name (in and out)."""
        return {**{t.name: t for t in list(self._in.values())}, **dict(self._out)}

    @property
    def stats(self) -> dict[str, int]:
        """Counters: frames, garbage bytes, bad frames, negotiations, dropped commands ..."""
        return self._link_stats(self.parser, self.counts)

    def configure(self, command: str, data: str = "", timeout: float = 1.0) -> tuple[str, int] | None:
        """Call the firmware's ``config`` service (e.g. ``"SLED", "2 1"``); (data, result) or None.

        result is 0 SUCCESS, 1 FAILURE, 2 COMMAND_NOT_FOUND. With ``timeout=0`` it does not wait. The
        reply carries no request id: the n-th reply since the negotiation answers the n-th request, so
        the late reply to an earlier request (an unwaited ``SLED``) is never taken for this one's.
        """
        self._check_open()
        info = self._out.get("config")
        if info is None or not info.msgtype.endswith("ConfigurationRequest"):
            return None
        payload = serialize("rosbot_ekf/ConfigurationRequest", {"command": command, "data": data})
        with self._config_cond:
            self._config_sent += 1
            ticket = self._config_sent
            self.link.write(encode_frame(info.topic_id, payload))
            if timeout <= 0:
                return None
            self._config_replies[ticket] = None  # awaited
            try:
                self._config_cond.wait_for(lambda: self._config_answered >= ticket or self._lost, timeout)
                self._check_open()
                return self._config_replies.get(ticket)
            finally:
                self._config_replies.pop(ticket, None)

    def reset_odometry(self, timeout: float = 1.0) -> bool:
        """Zero the firmware's odometry (``RODOM``); True when it confirmed."""
        reply = self.configure("RODOM", "", timeout)
        return reply is not None and reply[1] == 0

    # --- Base -----------------------------------------------------------------------------

    def _open(self) -> None:
        self._start_reader("rosbot-reader")

    def _close(self) -> None:
        self._stop_reader()
        with contextlib.suppress(DeviceError):  # a lost port has nobody to tell
            self.link.write(TX_STOP)
        self.link.close()

    def _on_lost(self) -> None:
        self._forget_topics()
        with self._config_cond:
            self._config_cond.notify_all()

    def _forget_config_requests(self) -> None:
        """A new negotiation answers none of the requests written before it."""
        with self._config_cond:
            self._config_answered = self._config_sent
            self._config_cond.notify_all()

    def _drive(self, cmd: Twist) -> None:
        info = self._out.get("cmd_vel")
        if info is None or info.msgtype != "geometry_msgs/Twist":
            self.counts["dropped_commands"] += 1  # still negotiating
            return
        payload = serialize(
            "geometry_msgs/Twist", {"linear": {"x": cmd.linear}, "angular": {"z": cmd.angular}}
        )
        self.link.write(encode_frame(info.topic_id, payload))
        self.counts["sent_commands"] += 1

    def _odometry(self) -> Odometry:
        with self._state_lock:
            return self._pose or Odometry(stamp=0.0)

    def _indicate(self, querying: bool) -> None:
        if querying != self._leds and "config" in self._out:
            self.configure("SLED", f"2 {int(querying)}", timeout=0)  # LED 2 lit while asking
            self._leds = querying

    # --- reader thread ------------------------------------------------------------------------

    def _recover(self) -> None:
        self.counts["bad_messages"] += 1
        self._forget_topics()

    def _serve(self) -> None:
        self._negotiate(time.monotonic())
        while not self._reader_stop.is_set():
            data = self.link.read(4096)
            now = time.monotonic()
            for topic_id, payload in self.parser.feed(data) if data else ():
                try:
                    self._dispatch(topic_id, payload, now)
                except (struct.error, ValueError, KeyError, TypeError):
                    self.counts["bad_messages"] += 1
            self._check_sync(now)

    def _forget_topics(self) -> None:
        self._in.clear()
        self._out.clear()

    def _negotiate(self, now: float) -> None:
        """Start the link afresh: forget every endpoint and what is in flight, and ask for them."""
        self._forget_topics()
        self._forget_config_requests()
        self.link.flush_input()
        self._ask_topics(now)
        self._last_time_request = now

    def _ask_topics(self, now: float) -> None:
        """Ask the firmware for its endpoints, keeping those known: a publisher unknown to this link
        (the end of an earlier answer read after the flush, a topic added later) is then learnt
        without the link going down."""
        self.link.write(REQUEST_TOPICS)
        self._negotiated_at = now
        self.counts["negotiations"] += 1

    def _check_sync(self, now: float) -> None:
        if not self.connected:
            if now - self._negotiated_at > self.negotiate_retry:
                self._negotiate(now)
        elif now - self._last_time_request > self.sync_timeout:
            log.warning("lost sync with the ROSbot firmware (no time request for %.1f s)", self.sync_timeout)
            self.counts["sync_losses"] += 1
            self._negotiate(now)

    def _dispatch(self, topic_id: int, payload: bytes, now: float) -> None:
        if topic_id == ID_TIME:
            self._last_time_request = now
            t = self.clock()
            secs = int(t)
            reply = {"data": {"secs": secs & 0xFFFFFFFF, "nsecs": int((t - secs) * 1e9)}}
            self.link.write(encode_frame(ID_TIME, serialize("std_msgs/Time", reply)))
            self.counts["time_replies"] += 1
        elif topic_id in (
            ID_PUBLISHER,
            ID_SUBSCRIBER,
            ID_SERVICE_SERVER_PUBLISHER,
            ID_SERVICE_SERVER_SUBSCRIBER,
        ):
            if not payload:
                return
            m = deserialize("rosserial_msgs/TopicInfo", payload)
            info = TopicInfo(
                m["topic_id"], m["topic_name"].lstrip("/"), m["message_type"], m["md5sum"], m["buffer_size"]
            )
            if topic_id in (ID_PUBLISHER, ID_SERVICE_SERVER_PUBLISHER):
                self._in[info.topic_id] = info
            else:
                self._out[info.name] = info
        elif topic_id == ID_LOG:
            m = deserialize("rosserial_msgs/Log", payload)
            self.firmware_log.append(m["msg"])
            log.log(
                (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL)[
                    min(m["level"], 4)
                ],
                "firmware: %s",
                m["msg"],
            )
        elif topic_id >= 100:
            info = self._in.get(topic_id)
            if info is None:
                self.counts["unknown_ids"] += 1
                if now - self._last_unknown_renegotiation > self.negotiate_retry:
                    self._last_unknown_renegotiation = now
                    self._ask_topics(now)  # "Tried to publish before configured" (e.g. /tf added later)
                return
            self._on_message(info, deserialize(layout_for(info.msgtype, info.md5), payload))
            self.topic_counts[info.name] = self.topic_counts.get(info.name, 0) + 1

    def _on_message(self, info: TopicInfo, m: dict[str, Any]) -> None:
        stamp = self.clock()
        name, typ = info.name, info.msgtype
        with self._state_lock:
            if name == "pose" and typ == "geometry_msgs/PoseStamped":
                p, q = m["pose"]["position"], m["pose"]["orientation"]
                lin, ang = self._velocity
                yaw = yaw_of_quaternion(q["x"], q["y"], q["z"], q["w"])
                self._pose = Odometry(stamp, p["x"], p["y"], yaw, lin, ang)
            elif name == "velocity" and typ == "geometry_msgs/Twist":
                self._velocity = (m["linear"]["x"], m["angular"]["z"])
                if self._pose is not None:
                    p = self._pose
                    self._pose = Odometry(p.stamp, p.x, p.y, p.yaw, *self._velocity)
            elif name == "battery" and typ == "sensor_msgs/BatteryState":
                self._voltage = float(m["voltage"])
            elif name.startswith("range/") and typ == "sensor_msgs/Range":
                value = m["range"]
                self._range[name[6:]] = Range(
                    stamp,
                    m["header"]["frame_id"] or f"range_{name[6:]}",
                    math.nan if value < 0 else value,  # the firmware sends -1 on a sensor error
                    m["min_range"],
                    m["max_range"],
                    m["field_of_view"],
                )
            elif name == "imu" and typ == "sensor_msgs/Imu":
                o, w, a = m["orientation"], m["angular_velocity"], m["linear_acceleration"]
                self._imu_value = Imu(
                    stamp,
                    (o["x"], o["y"], o["z"], o["w"]),
                    (w["x"], w["y"], w["z"]),
                    (a["x"], a["y"], a["z"]),
                    m["header"]["frame_id"] or "imu",
                )
            elif name == "buttons" and typ == "std_msgs/UInt8":
                self.button_presses.append((stamp, m["data"]))
            elif name == "joint_states" and typ == "sensor_msgs/JointState":
                self._joints = (stamp, dict(zip(m["name"], m["position"], strict=False)))
            elif name == "config" and typ.endswith("ConfigurationResponse"):
                with self._config_cond:
                    self._config_answered += 1
                    if self._config_answered in self._config_replies:
                        self._config_replies[self._config_answered] = (m["data"], m["result"])
                    self._config_cond.notify_all()
