"""The ROSbot base over micro-ROS: the host side of the ROS 2 firmware (husarion/rosbot_ros2_firmware).

A reader thread is the XRCE agent the firmware's client looks for (``drivers.rosbot.xrce``): it
answers pings and time syncs, accepts the entities as they come, and decodes what the firmware
publishes. ``drive`` turns cmd_vel into four wheel speeds (``kinematics``) on ``/_motors_cmd``, sent
at once and repeated every ``command_period`` so the firmware's 1 s motor watchdog never fires while
the command stands; ``/_motors_response`` joint states become odometry (the IMU's yaw rate turns it,
since skid-steer wheels slip in turns). The query light is ``/led/left`` and ``/led/right``.
A firmware reset is a new session the agent serves again; garbage and bad frames are skipped and
counted. The base is CONNECTING until the firmware's session is up (and again after a reset) and DOWN
once the port is gone: then every call raises ``DeviceLost`` and the driver node's supervisor opens
it anew.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from typing import Any

from drivers.rosbot.detect import BAUDS, MICROROS, base_options
from drivers.rosbot.kinematics import WHEELS, SkidSteer, WheelOdometry
from drivers.rosbot.messages import CDR
from drivers.rosbot.readings import LatestReadings
from drivers.rosbot.xrce import Agent
from drivers.rosbot.xrce_framing import FrameParser, encode_frame
from drivers.serial_link import SerialLink
from lira_hw.config import Config
from lira_hw.interfaces import Base, Imu, Odometry, Range, Twist

log = logging.getLogger(__name__)

MOTORS_CMD = "_motors_cmd"
BUTTONS = {"button/left": 1, "button/right": 2}
AGENT_ADDRESS = 0  # framing address of the agent
GYRO_MAX_GAP = 1.0  # [s] IMU samples further apart (or older) than this do not turn the odometry


def header_stamp(m: dict[str, Any]) -> float:
    """A ROS 2 header's stamp [s] (0 before the firmware synchronised its clock)."""
    t = m["header"]["stamp"]
    return t["sec"] + t["nanosec"] * 1e-9


def ros_type(dds_type: str) -> str:
    """``sensor_msgs::msg::dds_::JointState_`` -> ``sensor_msgs/JointState``."""
    parts = dds_type.split("::")
    return f"{parts[0]}/{parts[-1].rstrip('_')}" if len(parts) >= 2 else dds_type


class MicroRosBase(LatestReadings, Base):
    """A Husarion ROSbot 2 / 2R / 2 PRO (CORE2 with the micro-ROS firmware) on a serial port."""

    def __init__(
        self,
        port: str = "/dev/ttyROSBOT",
        baudrate: int = BAUDS[MICROROS],
        *,
        kinematics: SkidSteer | None = None,
        gyro_yaw: bool = True,
        command_period: float = 0.1,
        **base_kwargs: Any,
    ) -> None:
        self.link = SerialLink(port, baudrate, timeout=0.01)
        self.parser = FrameParser()
        self.kinematics = kinematics or SkidSteer()
        self.gyro_yaw = gyro_yaw
        self.command_period = command_period
        self._agent_lock = threading.RLock()
        self.agent = Agent(self._on_sample)
        self.counts: dict[str, int] = dict.fromkeys(
            ("sent_commands", "dropped_commands", "bad_samples", "misaddressed", "sessions"), 0
        )
        self.topic_counts: dict[str, int] = {}
        self._odom = WheelOdometry(self.kinematics)
        self._odometry_value = Odometry(stamp=0.0)
        self._wheels = (0.0, 0.0, 0.0, 0.0)
        self._last_sent = -math.inf
        self._gyro_yaw = 0.0  # [rad] the IMU's yaw rate integrated over the firmware's stamps
        self._gyro_mark = 0.0  # its value at the last joint state
        self._gyro_stamp: float | None = None
        self._gyro_at = -math.inf
        self._leds: bool | None = None
        self._session_seen = 0
        self._client_address = 0  # the firmware's framing address (0; the stock serial transport uses 1)
        self._init_readings()
        super().__init__(**base_kwargs)

    @classmethod
    def from_config(cls, config: Config, **kwargs: Any) -> MicroRosBase:
        """The base at ``base.port`` (``base.baudrate``, 576000 when 0) with the configured limits."""
        b = config["base"]
        options = base_options(config, MICROROS) | {"kinematics": SkidSteer(b["wheel_radius"], b["track"])}
        return cls(**{**options, **kwargs})

    # --- what the reader keeps -------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """True once the firmware set up its session (entities, then time sync) and takes wheel speeds."""
        agent = self.agent
        return agent.session is not None and agent.synced and agent.subscribed(MOTORS_CMD)

    @property
    def node_name(self) -> str | None:
        """The firmware's ROS node, once its session is up."""
        return self.agent.node_name

    @property
    def stats(self) -> dict[str, int]:
        """Counters: frames, garbage bytes, bad frames, sessions, pings, commands ..."""
        return self._link_stats(self.parser, self.agent.counts, self.counts)

    # --- Base ------------------------------------------------------------------------------------

    def _open(self) -> None:
        self._start_reader("rosbot-microros")

    def _close(self) -> None:
        self._stop_reader()
        self.link.close()

    def _drive(self, cmd: Twist) -> None:
        self._wheels = self.kinematics.wheel_speeds(cmd.linear, cmd.angular)
        self._send_wheels()

    def _odometry(self) -> Odometry:
        with self._state_lock:
            return self._odometry_value

    def _indicate(self, querying: bool) -> None:
        if querying == self._leds:
            return
        sample = CDR.serialize("std_msgs/Bool", {"data": querying})
        with self._agent_lock:
            sent = [self.agent.publish(f"led/{side}", sample) for side in ("left", "right")]
            self._flush()
        if all(sent):
            self._leds = querying

    # --- the agent ------------------------------------------------------------------------------

    def _send_wheels(self) -> None:
        """``/_motors_cmd`` with the current wheel speeds [rad/s, RR RL FR FL], now (``DeviceLost``: gone)."""
        with self._agent_lock:
            sample = CDR.serialize("std_msgs/Float32MultiArray", {"data": list(self._wheels)})
            ok = self.agent.publish(MOTORS_CMD, sample)  # False while no session takes them
            self._last_sent = time.monotonic()
            self._flush()
        self.counts["sent_commands" if ok else "dropped_commands"] += 1

    def _flush(self) -> None:
        """Frame and write what the agent has to say (``DeviceLost`` when the port is gone)."""
        for msg in self.agent.take():
            self.link.write(encode_frame(msg, AGENT_ADDRESS, self._client_address))

    def _recover(self) -> None:
        self.counts["bad_samples"] += 1

    def _serve(self) -> None:
        while not self._reader_stop.is_set():
            data = self.link.read(4096)
            if data:
                with self._agent_lock:
                    for src, dst, payload in self.parser.feed(data):
                        if dst != AGENT_ADDRESS:
                            self.counts["misaddressed"] += 1  # not for the agent (a corrupted address)
                            continue
                        self._client_address = src
                        self.agent.handle(payload)
                    self._flush()
                self._check_session()
            with self._agent_lock:
                self.agent.poll()
                self._flush()
            if self.connected and time.monotonic() - self._last_sent >= self.command_period:
                self._send_wheels()  # keep the firmware's 1 s watchdog fed with what stands

    def _check_session(self) -> None:
        sessions = self.agent.counts["sessions"]
        if sessions != self._session_seen:
            self._session_seen = sessions
            self.counts["sessions"] += 1
            with self._state_lock:
                self._odom.forget()  # a reset firmware counts its encoders from zero again
            self._leds = None
            log.info("micro-ROS firmware session %d", sessions)

    def _on_sample(self, topic: str, dds_type: str, cdr: bytes) -> None:
        try:
            m = CDR.deserialize(ros_type(dds_type), cdr)
        except (KeyError, ValueError, struct.error):
            self.counts["bad_samples"] += 1
            return
        self.topic_counts[topic] = self.topic_counts.get(topic, 0) + 1
        stamp = self.clock()
        with self._state_lock:
            if topic == "_motors_response":
                self._on_joints(stamp, m)
            elif topic == "battery":
                self._voltage = float(m["voltage"])
            elif topic.startswith("range/"):
                name = topic[6:]
                self._range[name] = Range(
                    stamp, f"range_{name}", m["range"], m["min_range"], m["max_range"], m["field_of_view"]
                )
            elif topic == "_imu/data_raw":
                o, w, a = m["orientation"], m["angular_velocity"], m["linear_acceleration"]
                self._imu_value = Imu(
                    stamp, (o["x"], o["y"], o["z"], o["w"]), (w["x"], w["y"], w["z"]),
                    (a["x"], a["y"], a["z"]), m["header"]["frame_id"] or "imu",
                )  # fmt: skip
                self._integrate_gyro(header_stamp(m), w["z"])
            elif topic in BUTTONS and m["data"]:
                self.button_presses.append((stamp, BUTTONS[topic]))

    def _integrate_gyro(self, stamp: float, rate: float) -> None:
        """Add the yaw turned since the previous IMU sample (firmware time; unsynchronised stamps are 0)."""
        last, self._gyro_stamp = self._gyro_stamp, stamp
        if last is not None and 0 < stamp - last < GYRO_MAX_GAP and math.isfinite(rate):
            self._gyro_yaw += rate * (stamp - last)
            self._gyro_at = time.monotonic()

    def _on_joints(self, stamp: float, m: dict[str, Any]) -> None:
        by_name = dict(zip(m["name"], m["position"], strict=False))
        self._joints = (stamp, by_name)
        positions = [by_name.get(f"{w}_wheel_joint", math.nan) for w in WHEELS]
        yaw_step = self._gyro_yaw - self._gyro_mark
        self._gyro_mark = self._gyro_yaw
        fresh = self.gyro_yaw and time.monotonic() - self._gyro_at < GYRO_MAX_GAP
        odom = self._odom
        odom.update(header_stamp(m) or stamp, positions, yaw_step if fresh else None)
        self._odometry_value = Odometry(stamp, odom.x, odom.y, odom.yaw, odom.linear, odom.angular)
