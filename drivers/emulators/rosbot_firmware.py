"""A ROSbot CORE2 running the ROS 1 firmware (rosbot-stm32-firmware 0.16.2), as a rosserial client.

It answers a topics request with a time request and the TopicInfo of its endpoints (the firmware's
ids and types), publishes pose, velocity, battery, ranges, imu (and joint_states once ``EJSM 1``) at
its rates, asks for time every ``sync_period`` and drops the link (stops publishing) when no time
reply came for ``sync_limit`` s (11 s on the real board), and zeroes the speed when no ``cmd_vel``
came for ``speed_watchdog`` s. It records every frame the host sent, and every id the real firmware
would have dispatched without a bounds check.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass
from pathlib import Path

from drivers.emulators.pty_device import PtyDevice
from drivers.emulators.sources import BaseSource, SyntheticRoom
from drivers.rosbot.messages import MD5, deserialize, serialize
from drivers.rosbot.rosserial import (
    ID_LOG,
    ID_PUBLISHER,
    ID_SERVICE_SERVER_PUBLISHER,
    ID_SERVICE_SERVER_SUBSCRIBER,
    ID_SUBSCRIBER,
    ID_TIME,
    ID_TX_STOP,
    FrameParser,
    encode_frame,
)
from lira_hw.geometry import quaternion_of_yaw, unicycle, wrap_angle

WHEEL_RADIUS = 0.0425
ROBOT_WIDTH = 0.215
JOINTS = (
    "front_left_wheel_hinge",
    "front_right_wheel_hinge",
    "rear_left_wheel_hinge",
    "rear_right_wheel_hinge",
)


@dataclass(frozen=True)
class Endpoint:
    """One rosserial endpoint of the firmware: its id, announcement id, name and type."""

    topic_id: int
    endpoint: int
    name: str
    msgtype: str


# Registration order of main.cpp: config service, cmd_vel, cmd_ser, then the publishers.
ENDPOINTS = (
    Endpoint(125, ID_SERVICE_SERVER_PUBLISHER, "config", "rosbot_ekf/ConfigurationResponse"),
    Endpoint(126, ID_PUBLISHER, "battery", "sensor_msgs/BatteryState"),
    Endpoint(127, ID_PUBLISHER, "pose", "geometry_msgs/PoseStamped"),
    Endpoint(128, ID_PUBLISHER, "velocity", "geometry_msgs/Twist"),
    Endpoint(129, ID_PUBLISHER, "range/fr", "sensor_msgs/Range"),
    Endpoint(130, ID_PUBLISHER, "range/fl", "sensor_msgs/Range"),
    Endpoint(131, ID_PUBLISHER, "range/rr", "sensor_msgs/Range"),
    Endpoint(132, ID_PUBLISHER, "range/rl", "sensor_msgs/Range"),
    Endpoint(133, ID_PUBLISHER, "joint_states", "sensor_msgs/JointState"),
    Endpoint(134, ID_PUBLISHER, "imu", "sensor_msgs/Imu"),
    Endpoint(135, ID_PUBLISHER, "buttons", "std_msgs/UInt8"),
    Endpoint(100, ID_SERVICE_SERVER_SUBSCRIBER, "config", "rosbot_ekf/ConfigurationRequest"),
    Endpoint(101, ID_SUBSCRIBER, "cmd_vel", "geometry_msgs/Twist"),
    Endpoint(102, ID_SUBSCRIBER, "cmd_ser", "std_msgs/UInt32"),
)

# Publish rates of the real firmware [Hz] (main loop ~100 Hz: pose/velocity every 5, battery every 40).
RATES = {"pose": 20.0, "velocity": 20.0, "battery": 2.5, "range": 10.0, "imu": 10.0, "joint_states": 20.0}


class RosbotFirmware(PtyDevice):
    """The firmware's rosserial side over a pty, fed by a ``BaseSource`` (default: a synthetic room)."""

    def __init__(
        self,
        source: BaseSource | None = None,
        *,
        sync_limit: float = 11.0,
        sync_period: float = 2.5,
        speed_watchdog: float = 1.0,
        rates: dict[str, float] | None = None,
        version: str = "0.16.2",
        link: str | Path | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link=link)
        self.source: BaseSource = source or SyntheticRoom()
        self.sync_limit = sync_limit
        self.sync_period = sync_period
        self.speed_watchdog = speed_watchdog
        self.rates = {**RATES, **(rates or {})}
        self.version = version
        self.rng = random.Random(seed)
        self.frames_in: list[bytes] = []  # every valid frame the host sent, byte for byte
        self.twists: list[tuple[float, float, float]] = []  # (time, linear.x, angular.z)
        self.config_calls: list[tuple[str, str]] = []
        self.bad_ids: list[int] = []  # ids the real firmware would have indexed out of bounds
        self.sync_drops = 0  # times the 11 s time-sync limit dropped the link
        self.negotiations = 0
        self.leds: dict[int, int] = {}
        self._subscribers = {e.topic_id: e for e in ENDPOINTS if e.endpoint in (ID_SUBSCRIBER, 3)}
        self.on_plug()

    # --- state ---------------------------------------------------------------------------------

    def on_plug(self) -> None:
        """Power-on state: unconfigured, motors stopped, odometry at zero."""
        self.parser = FrameParser()
        self.configured = False
        self.target = (0.0, 0.0)
        self.odom = [0.0, 0.0, 0.0]
        self.wheels = [0.0] * 4
        self.joint_states_enabled = False
        self.watchdog_enabled = True
        self._last_cmd = -math.inf
        self._last_sync_rx = self._last_sync_tx = self._last_tick = time.monotonic()
        self._due: dict[str, float] = {}

    def press_button(self, button: int) -> None:
        """A press of the board's button 1 or 2."""
        with self.lock:
            self._publish("buttons", {"data": button})

    def inject(self, data: bytes) -> None:
        """Write raw bytes (garbage, truncated frames) into the stream to the host."""
        self.write(data)

    def drop_link(self) -> None:
        """Lose configuration as a missed time sync would (the host must renegotiate)."""
        with self.lock:
            self.configured = False

    # --- host -> firmware ------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now: float) -> None:
        for topic_id, payload in self.parser.feed(data):
            self.frames_in.append(encode_frame(topic_id, payload))
            if topic_id == ID_PUBLISHER and not payload:
                self._negotiate(now)
            elif topic_id == ID_TIME:
                self._last_sync_rx = now
            elif topic_id == ID_TX_STOP:
                self.configured = False
            elif topic_id >= 100:
                endpoint = self._subscribers.get(topic_id)
                if endpoint is None:
                    self.bad_ids.append(topic_id)
                    continue
                try:
                    self._on_message(endpoint, deserialize(endpoint.msgtype, payload), now)
                except (ValueError, KeyError):
                    continue

    def _negotiate(self, now: float) -> None:
        self.write(encode_frame(ID_TIME, serialize("std_msgs/Time")))
        for e in ENDPOINTS:
            info = {
                "topic_id": e.topic_id,
                "topic_name": e.name,
                "message_type": e.msgtype,
                "md5sum": MD5[e.msgtype],
                "buffer_size": 512,
            }
            self.write(encode_frame(e.endpoint, serialize("rosserial_msgs/TopicInfo", info)))
        self.configured = True
        self.negotiations += 1
        self._last_sync_rx = self._last_sync_tx = now
        self.write(
            encode_frame(
                ID_LOG,
                serialize("rosserial_msgs/Log", {"level": 1, "msg": f"ROSbot firmware {self.version}"}),
            )
        )

    def _on_message(self, endpoint: Endpoint, m: dict, now: float) -> None:
        if endpoint.name == "cmd_vel":
            self.target = (m["linear"]["x"], m["angular"]["z"])
            self._last_cmd = now
            self.twists.append((now, *self.target))
        elif endpoint.name == "config":
            self.config_calls.append((m["command"], m["data"]))
            self._publish("config", {"data": "", "result": self._configure(m["command"], m["data"])})

    def _configure(self, command: str, data: str) -> int:
        args = data.split()
        flag = bool(args and args[0] == "1")
        if command == "SLED" and len(args) == 2 and args[0].isdigit() and args[1].isdigit():
            self.leds[int(args[0])] = int(args[1])
        elif command == "RODOM":
            self.odom = [0.0, 0.0, 0.0]
        elif command == "EJSM":
            self.joint_states_enabled = flag
        elif command == "EWCH":
            self.watchdog_enabled = flag
        elif command == "EDSE":
            return 1
        elif command not in (
            "EIMU",
            "RIMU",
            "ETFM",
            "SANI",
            "SMAD",
            "CALI",
            "EMOT",
            "CSER",
            "GSER",
            "GPID",
            "CPID",
            "SKIN",
            "GKIN",
        ):
            return 2
        return 0

    # --- firmware -> host ---------------------------------------------------------------------------

    def _publish(self, name: str, value: dict) -> None:
        if not self.configured:
            return  # NodeHandle::publish returns 0 while unconfigured
        e = next(e for e in ENDPOINTS if e.name == name and e.endpoint in (ID_PUBLISHER, 2))
        self.write(encode_frame(e.topic_id, serialize(e.msgtype, value)))

    def _header(self, frame_id: str) -> dict:
        t = time.time()
        return {"stamp": {"secs": int(t), "nsecs": int(t % 1 * 1e9)}, "frame_id": frame_id}

    def tick(self, now: float) -> None:
        dt, self._last_tick = now - self._last_tick, now
        if self.watchdog_enabled and now - self._last_cmd > self.speed_watchdog:
            self.target = (0.0, 0.0)
        self.source.step(dt, *self.target)
        v, w = self.source.velocity()
        x, y, yaw = unicycle(*self.odom, v, w, dt)
        self.odom = [x, y, wrap_angle(yaw)]
        for i, side in enumerate((-1, 1, -1, 1)):
            self.wheels[i] += (v + side * w * ROBOT_WIDTH / 2) / WHEEL_RADIUS * dt
        if not self.configured:
            return
        if now - self._last_sync_rx > self.sync_limit:
            self.configured = False  # NodeHandle: no time reply for SYNC_SECONDS * 2200 ms
            self.sync_drops += 1
            return
        if now - self._last_sync_tx > self.sync_period:
            self._last_sync_tx = now
            self.write(encode_frame(ID_TIME, serialize("std_msgs/Time")))
        for topic in ("pose", "velocity", "battery", "range", "imu", "joint_states"):
            if now >= self._due.get(topic, 0.0):
                self._due[topic] = now + 1.0 / self.rates[topic]
                self._send(topic, v, w)

    def _send(self, topic: str, v: float, w: float) -> None:
        x, y, yaw = self.odom
        if topic == "pose":
            q = dict(zip("xyzw", quaternion_of_yaw(yaw), strict=True))
            self._publish(
                "pose",
                {"header": self._header("odom"), "pose": {"position": {"x": x, "y": y}, "orientation": q}},
            )
        elif topic == "velocity":
            self._publish("velocity", {"linear": {"x": v}, "angular": {"z": w}})
        elif topic == "battery":
            self._publish(
                "battery",
                {
                    "header": self._header(""),
                    "voltage": self.source.battery(),
                    "power_supply_technology": 2,
                    "present": True,
                },
            )
        elif topic == "range":
            for name, value in self.source.sensor_ranges().items():
                self._publish(
                    f"range/{name}",
                    {
                        "header": self._header(f"range_{name}"),
                        "radiation_type": 1,
                        "field_of_view": 0.26,
                        "min_range": 0.03,
                        "max_range": 0.90,
                        "range": value,
                    },
                )
        elif topic == "imu":
            q = dict(zip("xyzw", quaternion_of_yaw(yaw), strict=True))
            self._publish(
                "imu",
                {
                    "header": self._header("imu_link"),
                    "orientation": q,
                    "angular_velocity": {"z": w},
                    "linear_acceleration": {"z": 9.81},
                    "orientation_covariance": [0.05, 0, 0, 0, 0.05, 0, 0, 0, 0.05],
                },
            )
        elif topic == "joint_states" and self.joint_states_enabled:
            self._publish(
                "joint_states",
                {"header": self._header(""), "name": list(JOINTS), "position": list(self.wheels)},
            )
