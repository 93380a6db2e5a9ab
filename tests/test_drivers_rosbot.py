"""The ROSbot rosserial driver against the documented frames and the firmware emulator over a pty."""

from __future__ import annotations

import os
import time
import tty

import pytest
import serial
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.sources import SyntheticRoom
from drivers.rosbot import RosserialBase
from drivers.rosbot.messages import deserialize, serialize
from drivers.rosbot.rosserial import REQUEST_TOPICS, TX_STOP, FrameParser, encode_frame
from lira_hw.errors import DeviceError, DeviceLost
from lira_hw.interfaces import DeviceState

FAST = {"pose": 50.0, "velocity": 50.0, "battery": 20.0, "range": 20.0, "imu": 20.0, "joint_states": 20.0}
CMD_VEL_FRAME = bytes.fromhex(
    "FF FE 30 00 CF 65 00 9A 99 99 99 99 99 C9 3F" + "00" * 32 + "00 00 00 00 00 00 E0 3F DC"
)


@pytest.fixture
def firmware():
    with RosbotFirmware(rates=FAST) as fw:
        yield fw


@pytest.fixture
def base(firmware):
    with RosserialBase(firmware.port, 525000, sync_timeout=1.0, negotiate_retry=0.3) as b:
        assert b.wait_connected(3.0)
        yield b


# --- codec ----------------------------------------------------------------------------------------


def test_frames_match_the_documented_bytes():
    twist = serialize("geometry_msgs/Twist", {"linear": {"x": 0.2}, "angular": {"z": 0.5}})
    assert encode_frame(101, twist) == CMD_VEL_FRAME
    assert bytes.fromhex("FF FE 00 00 FF 00 00 FF") == REQUEST_TOPICS
    assert bytes.fromhex("FF FE 00 00 FF 0B 00 F4") == TX_STOP
    time_reply = serialize("std_msgs/Time", {"data": {"secs": 1700000000, "nsecs": 500000000}})
    assert encode_frame(10, time_reply) == bytes.fromhex("FF FE 08 00 F7 0A 00 00 F1 53 65 00 65 CD 1D FD")
    request = serialize("rosbot_ekf/ConfigurationRequest", {"command": "EJSM", "data": "1"})
    assert encode_frame(100, request) == bytes.fromhex(
        "FF FE 0D 00 F2 64 00 04 00 00 00 45 4A 53 4D 01 00 00 00 31 36"
    )


def test_topic_info_round_trip_matches_the_documented_frame():
    info = {"topic_id": 128, "topic_name": "velocity", "message_type": "geometry_msgs/Twist",
            "md5sum": "9f195f881246fdfa2798d1d3eebca84a", "buffer_size": 512}  # fmt: skip
    frame = encode_frame(0, serialize("rosserial_msgs/TopicInfo", info))
    assert frame[:7] == bytes.fromhex("FF FE 4D 00 B2 00 00") and frame[7:9] == bytes.fromhex("80 00")
    assert frame[-1] == 0xCF
    [(topic, payload)] = FrameParser().feed(frame)
    assert topic == 0 and deserialize("rosserial_msgs/TopicInfo", payload) == info


frames = st.lists(
    st.tuples(st.integers(0, 200), st.binary(max_size=60)).map(lambda t: encode_frame(*t)),
    min_size=1,
    max_size=8,
)


@given(
    frames, st.lists(st.binary(max_size=30).map(lambda b: b.replace(b"\xff", b"")), min_size=8, max_size=8)
)
def test_parser_recovers_every_frame_between_garbage(payloads, garbage):
    stream = b"".join(g + f for g, f in zip(garbage, payloads, strict=False))
    parser = FrameParser()
    got = []
    for i in range(0, len(stream), 7):  # arbitrary chunking
        got += parser.feed(stream[i : i + 7])
    assert [encode_frame(*f) for f in got] == payloads
    assert parser.garbage_bytes == sum(len(g) for g in garbage[: len(payloads)])


@given(st.binary(max_size=400), st.integers(1, 55))
def test_parser_survives_anything_and_resyncs_after_a_truncated_frame(junk, cut):
    parser = FrameParser()
    parser.feed(junk)
    parser.feed(CMD_VEL_FRAME[:cut])  # a frame cut short
    out = parser.feed(CMD_VEL_FRAME * 3)
    assert out[-2:] == [(101, CMD_VEL_FRAME[7:-1])] * 2


# --- against the emulated firmware ---------------------------------------------------------------


def test_handshake_maps_ids_by_name_and_type(firmware, base):
    topics = base.topics
    assert topics["cmd_vel"].topic_id == 101 and topics["cmd_vel"].msgtype == "geometry_msgs/Twist"
    assert topics["pose"].topic_id == 127 and topics["range/rl"].topic_id == 132
    assert firmware.frames_in[0] == REQUEST_TOPICS
    assert wait_for(lambda: base.stats["time_replies"] >= 1)
    # the firmware sends its log line after the time request the host may already have answered
    assert wait_for(lambda: "ROSbot firmware 0.16.2" in base.firmware_log)


def test_drive_reaches_the_firmware_as_the_documented_frame(firmware, base):
    assert base.drive(0.2, 0.5) == base.last_command
    assert wait_for(lambda: CMD_VEL_FRAME in firmware.frames_in)
    assert firmware.twists[-1][1:] == (0.2, 0.5)
    assert firmware.bad_ids == []


def test_pose_comes_back_as_odometry(firmware, base):
    base.reset_odometry()
    for _ in range(10):
        base.drive(0.2, 0.0)
        time.sleep(0.05)
    base.stop()
    assert wait_for(lambda: abs(base.odometry().linear) < 1e-9 and base.odometry().x > 0.05)
    time.sleep(0.1)
    odom, (x, y, yaw) = base.odometry(), firmware.odom
    assert odom.x == pytest.approx(x, abs=1e-6) and odom.y == pytest.approx(y, abs=1e-6)
    assert odom.yaw == pytest.approx(yaw, abs=1e-6)
    base.drive(0.0, 1.0)
    assert wait_for(lambda: base.odometry().angular == pytest.approx(1.0))


def test_battery_ranges_imu_and_buttons(firmware, base):
    room = firmware.source
    assert isinstance(room, SyntheticRoom)
    assert wait_for(lambda: base.battery() is not None and len(base.ranges()) == 4 and base.imu() is not None)
    assert base.battery() == pytest.approx(room.battery(), abs=1e-3)
    truth = room.sensor_ranges()
    for r in base.ranges():
        assert r.range == pytest.approx(truth[r.frame_id[-2:]], abs=1e-5)
    assert base.imu().linear_acceleration[2] == pytest.approx(9.81)
    firmware.press_button(2)
    assert wait_for(lambda: [b for _, b in base.button_presses] == [2])


def test_config_service_leds_and_joint_states(firmware, base):
    base.indicate(True)
    assert wait_for(lambda: firmware.leds.get(2) == 1)
    base.indicate(False)
    assert wait_for(lambda: firmware.leds.get(2) == 0)
    for _ in range(20):  # unwaited requests whose replies come after the next request is written
        base.configure("SLED", "2 0", timeout=0)
    assert base.configure("NOPE") == ("", 2)
    assert base.joint_states() is None
    assert base.configure("EJSM", "1") == ("", 0)
    assert wait_for(lambda: base.joint_states() is not None)
    assert set(base.joint_states()[1]) == {
        "front_left_wheel_hinge", "front_right_wheel_hinge", "rear_left_wheel_hinge", "rear_right_wheel_hinge"
    }  # fmt: skip


def test_link_stays_up_past_the_firmware_time_sync_limit():
    with (
        RosbotFirmware(rates=FAST, sync_limit=1.0, sync_period=0.1) as fw,
        RosserialBase(fw.port, sync_timeout=0.8, negotiate_retry=0.3) as base,
    ):
        assert base.wait_connected(3.0)
        time.sleep(3.0)  # three times the firmware's limit (a limit a loaded machine's replies keep)
        before = base.topic_counts["pose"]
        assert wait_for(lambda: base.topic_counts["pose"] > before + 5)
        assert fw.sync_drops == 0 and fw.negotiations == 1 and base.stats["sync_losses"] == 0
        assert base.stats["time_replies"] >= 10


def test_the_emulated_firmware_drops_a_host_that_never_answers_time():
    with RosbotFirmware(rates=FAST, sync_limit=0.3, sync_period=0.1) as fw:
        port = serial.Serial(fw.port, 525000, timeout=0.05)
        port.write(REQUEST_TOPICS)
        assert wait_for(lambda: fw.configured) and wait_for(lambda: fw.sync_drops == 1)
        port.reset_input_buffer()
        time.sleep(0.2)
        assert not FrameParser().feed(port.read(4096))  # silent once unconfigured
        port.close()


def test_renegotiates_when_sync_is_lost(firmware, base):
    firmware.drop_link()
    assert wait_for(lambda: firmware.negotiations == 2, timeout=4.0)
    assert base.stats["sync_losses"] == 1
    count = base.topic_counts["pose"]
    assert wait_for(lambda: base.topic_counts["pose"] > count)


def test_a_frame_on_an_unannounced_id_asks_again_and_the_link_stays_up(firmware, base):
    """A publisher the host does not know (the tail of an earlier answer read after its flush, a topic
    added later) makes it ask for the endpoints again without forgetting those it has: a driver node
    would otherwise show the base down and up again (CI saw that flap at a replug)."""
    before = firmware.negotiations
    with firmware.lock:  # the firmware cannot answer until the host has shown what it did
        firmware.inject(encode_frame(140, b"\x00"))
        assert wait_for(lambda: base.stats["unknown_ids"] == 1)
        time.sleep(0.05)
        assert base.connected and "pose" in base.topics
    assert wait_for(lambda: firmware.negotiations == before + 1)
    count = base.topic_counts["pose"]
    assert wait_for(lambda: base.topic_counts["pose"] > count)


def test_never_sends_on_an_id_that_was_not_announced():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with RosserialBase(os.ttyname(slave), negotiate_retry=0.1) as base:
            assert not base.wait_connected(0.3)
            base.drive(0.1, 0.0)
            assert base.stats["dropped_commands"] == 1
        time.sleep(0.05)
        os.set_blocking(master, False)
        sent = os.read(master, 65536)
        frames = FrameParser().feed(sent)
        assert frames and {f for f, _ in frames} <= {0, 11}  # topic requests and the final TX stop
    finally:
        os.close(master)
        os.close(slave)


truncated = st.integers(1, 55).map(lambda n: CMD_VEL_FRAME[:n])


@settings(max_examples=8, deadline=None)
@given(st.lists(st.one_of(st.binary(min_size=1, max_size=200), truncated), min_size=1, max_size=5))
def test_garbage_and_truncated_frames_never_break_the_link(chunks):
    with RosbotFirmware(rates=FAST) as fw, RosserialBase(fw.port, negotiate_retry=0.3) as base:
        assert base.wait_connected(3.0)
        for chunk in chunks:
            fw.inject(chunk)
            base.drive(0.1, 0.0)
        count = base.topic_counts.get("pose", 0)
        assert wait_for(lambda: base.topic_counts.get("pose", 0) > count + 3)
        assert fw.bad_ids == []


def test_an_unplug_is_reported_at_once_and_a_new_base_on_the_replugged_port_works(tmp_path):
    link = tmp_path / "ttyROSBOT"
    with RosbotFirmware(rates=FAST, link=link) as fw:
        with RosserialBase(str(link), negotiate_retry=0.3) as base:
            assert base.wait_connected(3.0) and base.state is DeviceState.UP
            fw.unplug()
            assert wait_for(lambda: base.state is DeviceState.DOWN)  # at once: the pty read fails
            with pytest.raises(DeviceLost, match="read failed"):
                base.odometry()
            with pytest.raises(DeviceLost):
                base.drive(0.1, 0.0)  # nothing is silently dropped: the caller learns the base is gone
        assert base.state is DeviceState.CLOSED  # closing a lost base is fine
        with pytest.raises(DeviceError, match="is the CORE2 connected"):
            RosserialBase(str(link))  # still unplugged
        fw.replug()
        with RosserialBase(str(link), negotiate_retry=0.3) as again:
            assert again.wait_connected(3.0)
            stamp = again.odometry().stamp
            assert wait_for(lambda: again.odometry().stamp > stamp)


def test_close_sends_zero_then_tx_stop(firmware):
    with RosserialBase(firmware.port) as base:
        assert base.wait_connected(3.0)
        base.drive(0.2, 0.0)
    assert wait_for(lambda: firmware.frames_in[-1] == TX_STOP)
    assert firmware.twists[-1][1:] == (0.0, 0.0)
