"""The ROSbot firmware emulator behaves like rosserial's NodeHandle and the firmware's main loop."""

from __future__ import annotations

import time

import serial

from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.rosbot.messages import deserialize, serialize
from drivers.rosbot.rosserial import REQUEST_TOPICS, FrameParser, encode_frame


def read_frames(port: serial.Serial, seconds: float, parser: FrameParser) -> list[tuple[int, bytes]]:
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        out += parser.feed(port.read(4096))
    return out


def test_negotiation_starts_with_a_time_request_then_topic_infos():
    with RosbotFirmware() as fw, serial.Serial(fw.port, 525000, timeout=0.02) as port:
        assert read_frames(port, 0.1, FrameParser()) == []  # silent until asked
        port.write(REQUEST_TOPICS)
        frames = read_frames(port, 0.2, FrameParser())
        assert frames[0] == (10, bytes(8))
        infos = [(t, deserialize("rosserial_msgs/TopicInfo", p)) for t, p in frames[1:15]]
        by_name = {(i["topic_name"], t): i["topic_id"] for t, i in infos}
        assert by_name[("cmd_vel", 1)] == 101 and by_name[("config", 3)] == 100
        assert by_name[("config", 2)] == 125 and by_name[("imu", 0)] == 134


def test_speed_watchdog_and_unannounced_ids():
    with RosbotFirmware(speed_watchdog=0.2) as fw, serial.Serial(fw.port, 525000, timeout=0.02) as port:
        port.write(REQUEST_TOPICS)
        time.sleep(0.05)
        twist = serialize("geometry_msgs/Twist", {"linear": {"x": 0.3}})
        port.write(encode_frame(101, twist))
        time.sleep(0.1)
        assert fw.target == (0.3, 0.0)
        time.sleep(0.25)
        assert fw.target == (0.0, 0.0)  # the 1 s watchdog (0.2 s here) zeroed the speed
        port.write(encode_frame(140, twist))
        time.sleep(0.05)
        assert fw.bad_ids == [140]  # the real firmware would index its subscriber table out of bounds
