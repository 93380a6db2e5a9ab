"""The micro-ROS base driver against the emulated ROS 2 firmware over a pty."""

from __future__ import annotations

import time

import pytest
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.emulators.microros_firmware import MicroRosFirmware
from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.sources import SyntheticRoom
from drivers.rosbot import MicroRosBase, RosserialBase, open_base
from drivers.rosbot.detect import detect_firmware
from drivers.rosbot.kinematics import WHEEL_RADIUS
from drivers.rosbot.xrce_framing import encode_frame
from lira_hw import bus, msgs
from lira_hw.config import defaults
from lira_hw.errors import DeviceError, DeviceLost
from lira_hw.interfaces import DeviceState, Twist
from lira_hw.nodes.driver import DriverNode


@pytest.fixture
def firmware():
    with MicroRosFirmware() as fw:
        yield fw


@pytest.fixture
def base(firmware):
    with MicroRosBase(firmware.port, cmd_timeout=1.0) as b:
        assert b.wait_connected(10.0)
        yield b


def drive_until(base: MicroRosBase, fw: MicroRosFirmware, linear: float, angular: float, done) -> None:
    """Drive at (linear, angular) until ``done()``, stop, and let a few joint states at rest come in."""
    while not done():
        base.drive(linear, angular)
        time.sleep(0.05)
    base.stop()
    assert wait_for(lambda: fw.targets == (0.0,) * 4)
    time.sleep(0.3)


def last_frame(firmware: MicroRosFirmware) -> tuple[float, ...]:
    return firmware.wheel_frames[-1][1] if firmware.wheel_frames else ()


def test_the_session_comes_up_with_every_entity(firmware, base):
    assert base.node_name == "rosbot_ros2_firmware" and firmware.connected
    endpoints = {(d, t): (typ, rel) for d, t, typ, rel in base.agent.endpoints()}
    assert endpoints[("in", "rt/_motors_cmd")] == ("std_msgs::msg::dds_::Float32MultiArray_", False)
    assert endpoints[("out", "rt/battery")] == ("sensor_msgs::msg::dds_::BatteryState_", True)
    assert len(endpoints) == 14 and len(base.agent.entities) == 1 + 13 * 3 + 3 + 6
    assert base.stats["time_syncs"] >= 1 and base.stats["bad_frames"] == 0  # a reset may come first


def test_cmd_vel_becomes_four_wheel_speeds(firmware, base):
    base.drive(0.1, 0.0)
    assert wait_for(lambda: last_frame(firmware) != () and last_frame(firmware)[0] > 0)
    assert last_frame(firmware) == pytest.approx((0.1 / WHEEL_RADIUS,) * 4, rel=1e-6)  # float32 on the wire
    base.drive(0.0, 0.5)
    assert wait_for(lambda: last_frame(firmware)[1] < 0)
    rr, rl, fr, fl = last_frame(firmware)
    assert rr == fr > 0 and rl == fl == -rr  # right wheels forward, left back


def test_a_standing_command_is_repeated_past_the_firmware_watchdog(firmware):
    with MicroRosBase(firmware.port, cmd_timeout=5.0) as base:
        assert base.wait_connected(10.0)
        base.drive(0.1, 0.0)  # once; the firmware zeroes its motors 1 s after the last command it got
        time.sleep(1.5)
        assert firmware.targets[0] > 0 and len(firmware.wheel_frames) > 5


def test_odometry_within_one_percent_of_the_emulated_distance_over_two_metres():
    room = SyntheticRoom(pose=(-1.5, -0.5, 0.2))
    with MicroRosFirmware(room) as fw, MicroRosBase(fw.port, max_linear=0.5, cmd_timeout=1.0) as base:
        assert base.wait_connected(10.0)
        start = fw.distance
        drive_until(base, fw, 0.4, 0.1, lambda: fw.distance - start >= 2.0)
        odom, truth = base.odometry(), fw.distance - start
        moved = base._odom.distance
    assert truth > 2.0 and abs(moved - truth) / truth < 0.01
    assert abs(odom.yaw - 0.1 / 0.4 * truth) < 0.05  # the gyro turned it: 0.1 rad/s at 0.4 m/s


@pytest.mark.parametrize("gyro", [True, False])
def test_the_gyro_turns_the_odometry_where_the_wheels_slip(gyro):
    """On a floor where the body turns 20 % less than the wheel geometry says, only the gyro gets it right."""
    with (
        MicroRosFirmware(body_track=0.186 * 1.45 * 1.25) as fw,
        MicroRosBase(fw.port, gyro_yaw=gyro, cmd_timeout=1.0) as base,
    ):
        assert base.wait_connected(10.0)
        yaw0 = fw.yaw
        drive_until(base, fw, 0.0, 1.0, lambda: fw.yaw - yaw0 >= 1.5)
        turned, odom = fw.yaw - yaw0, base.odometry().yaw
    if gyro:  # within a third of the wheels' error (a starved emulator falls back to wheel steps)
        assert abs(odom - turned) < 0.25 * turned / 3
    else:
        assert odom > turned * 1.15  # the wheels alone overestimate the turn


def test_battery_ranges_imu_and_buttons(firmware, base):
    assert wait_for(lambda: base.battery() is not None and len(base.ranges()) == 4 and base.imu() is not None)
    assert base.battery() == pytest.approx(firmware.source.battery(), abs=1e-3)
    truth = firmware.source.sensor_ranges()
    for r in base.ranges():
        name = r.frame_id[-2:]
        if truth[name] <= 0.9:
            assert r.range == pytest.approx(truth[name], abs=1e-5)
        else:
            assert r.range != r.range  # NaN outside the infrared range, as the firmware sends it
        assert (r.min_range, r.max_range) == pytest.approx((0.01, 0.9))
    assert base.imu().linear_acceleration[2] == pytest.approx(9.81)
    firmware.press_button("right")
    assert wait_for(lambda: [b for _, b in base.button_presses] == [2])


def test_the_query_light_is_both_leds(firmware, base):
    base.indicate(True)
    assert wait_for(lambda: firmware.leds == {"left": True, "right": True})
    base.indicate(False)
    assert wait_for(lambda: firmware.leds == {"left": False, "right": False})


def test_the_last_wheel_frame_on_exit_is_all_zeros(firmware):
    with MicroRosBase(firmware.port) as base:
        assert base.wait_connected(10.0)
        base.drive(0.2, 0.3)
        assert wait_for(lambda: last_frame(firmware) not in ((), (0.0,) * 4))
    assert wait_for(lambda: last_frame(firmware) == (0.0,) * 4)
    time.sleep(0.3)
    assert last_frame(firmware) == (0.0,) * 4


def test_a_firmware_reset_mid_run_is_served_again_within_three_seconds(firmware, base):
    base.drive(0.1, 0.0)
    assert wait_for(lambda: last_frame(firmware) != ())
    sessions = base.stats["sessions"]
    firmware.reboot()
    t0 = time.monotonic()
    assert wait_for(lambda: base.stats["sessions"] > sessions and base.connected, timeout=10.0)
    served = time.monotonic() - t0
    count = base.topic_counts["_motors_response"]
    assert wait_for(lambda: base.topic_counts["_motors_response"] > count + 3)
    base.drive(0.1, 0.0)
    assert wait_for(lambda: firmware.targets[0] > 0)
    assert served < 3.0, f"served again after {served:.2f} s"


def test_a_driver_restart_makes_the_firmware_reset_and_come_back(firmware):
    with MicroRosBase(firmware.port) as base:
        assert base.wait_connected(10.0)
    reboots = firmware.reboots
    with MicroRosBase(firmware.port) as base:  # a new agent: no session, so the in-session ping fails
        assert base.wait_connected(15.0)
    assert "in-session ping failed" in firmware.failures[reboots:]


truncated = st.integers(1, 40).map(lambda n: encode_frame(bytes(range(40)))[:n])


def corrupt(payload: bytes, at: int) -> bytes:
    """A frame of ``payload`` with one byte after the flag flipped (a CRC error, or a bad header)."""
    frame = bytearray(encode_frame(payload))
    frame[1 + at % (len(frame) - 1)] ^= 0x55
    return bytes(frame)


corrupted = st.builds(corrupt, st.binary(min_size=4, max_size=60), st.integers(0, 200))


@settings(max_examples=6, deadline=None)
@given(st.lists(st.one_of(st.binary(min_size=1, max_size=200), truncated, corrupted), min_size=1, max_size=6))
def test_garbage_truncated_and_corrupted_frames_never_break_the_session(chunks):
    with MicroRosFirmware() as fw, MicroRosBase(fw.port) as base:
        assert base.wait_connected(10.0)
        counted = ("bad_frames", "garbage_bytes", "misaddressed", "bad_messages")
        reboots, bad = fw.reboots, sum(base.stats[k] for k in counted)
        for chunk in chunks:
            fw.inject(chunk)
            base.drive(0.1, 0.0)
        count = base.topic_counts.get("_motors_response", 0)
        assert wait_for(lambda: base.topic_counts.get("_motors_response", 0) > count + 3)
        assert fw.reboots == reboots and base.connected, fw.failures  # the session went on
        assert sum(base.stats[k] for k in counted) > bad  # and the junk was counted


def test_an_unplug_is_reported_at_once_and_a_new_base_on_the_replugged_port_is_served(tmp_path):
    link = tmp_path / "ttyROSBOT"
    with MicroRosFirmware(link=link) as fw:
        with MicroRosBase(str(link)) as base:
            assert base.wait_connected(10.0) and base.state is DeviceState.UP
            fw.unplug()
            # the pty fails at once: the reader's read, or a write the session sent first (either names it)
            assert wait_for(lambda: base.state is DeviceState.DOWN)
            with pytest.raises(DeviceLost, match=r"(read|write) failed"):
                base.drive(0.1, 0.0)  # the caller learns the base is gone; nothing is silently dropped
        assert base.state is DeviceState.CLOSED  # closing a lost base is fine
        with pytest.raises(DeviceError, match="is the CORE2 connected"):
            MicroRosBase(str(link))  # still unplugged
        fw.replug()  # a freshly powered board: boot pings, a new session
        with MicroRosBase(str(link)) as again:
            assert again.wait_connected(10.0) and again.state is DeviceState.UP
            stamp = again.odometry().stamp
            assert wait_for(lambda: again.odometry().stamp > stamp)


def test_config_picks_the_firmware_and_its_baud_rate(firmware):
    config = defaults().with_overrides({"base.port": firmware.port})
    assert detect_firmware(firmware.port) == "micro-ros"
    with open_base(config) as base:
        assert isinstance(base, MicroRosBase) and base.link.baudrate == 576000
        assert base.wait_connected(10.0)
    with RosbotFirmware() as ros1:
        assert detect_firmware(ros1.port) == "rosserial"
        with open_base(config.with_overrides({"base.port": ros1.port})) as base:
            assert type(base) is RosserialBase and base.link.baudrate == 525000 and base.wait_connected(3.0)
    forced = config.with_overrides({"base.firmware": "micro-ros", "base.baudrate": 921600})
    with open_base(forced) as base:
        assert isinstance(base, MicroRosBase) and base.link.baudrate == 921600


def test_the_driver_node_puts_battery_odometry_and_ranges_on_the_bus_and_drives(bus_config):
    with MicroRosFirmware() as fw:
        config = bus_config.with_overrides({"base.port": fw.port})  # base.firmware = auto
        with bus.open_session(config) as session, DriverNode(config, "hw", session, kinds=("base",)):
            battery = session.latest("battery").wait(15.0)
            assert battery is not None and battery.voltage == pytest.approx(fw.source.battery(), abs=1e-3)
            assert session.latest("range/fl").wait(5.0) is not None
            cmd = session.publisher("cmd_vel")
            deadline = time.monotonic() + 10.0
            while fw.targets[0] <= 0 and time.monotonic() < deadline:
                cmd.put(msgs.twist_to_msg(Twist(0.15, 0.0)))
                time.sleep(0.05)
            assert fw.targets == pytest.approx((0.15 / WHEEL_RADIUS,) * 4, rel=1e-6)
            odom = session.latest("odom")
            assert wait_for(lambda: (m := odom.wait(1.0)) is not None and msgs.msg_to_odometry(m).x > 0.01)
        assert wait_for(lambda: last_frame(fw) == (0.0,) * 4)  # the node stopped the base on exit


def test_fed_by_the_pybullet_world():
    from sim.physics import SimWorld
    from sim.world import WorldSpec
    from sim.world_source import WorldSource

    with SimWorld(WorldSpec("open", 0, ((0.0, 0.0), (20.0, 0.0)), (), painted=False)) as world:
        source = WorldSource(world)
        with MicroRosFirmware(source) as fw, MicroRosBase(fw.port, cmd_timeout=1.0) as base:
            assert base.wait_connected(10.0)
            x0 = world.pose[0]
            drive_until(base, fw, 0.2, 0.0, lambda: world.pose[0] - x0 >= 0.3)
            moved, odom = world.pose[0] - x0, base.odometry()
    assert odom.x == pytest.approx(moved, rel=0.02)
