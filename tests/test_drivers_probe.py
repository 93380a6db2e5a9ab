"""``lira-hw probe`` identifies the emulated ROSbot firmware and RPLiDAR over ptys."""

from __future__ import annotations

from drivers.probe import identify
from lira_hw.cli import main
from sim.emulators.microros_firmware import MicroRosFirmware
from sim.emulators.rosbot_firmware import RosbotFirmware
from sim.emulators.rplidar_device import RPLidarEmulator


def test_probe_names_each_device(capsys):
    with RosbotFirmware() as fw, RPLidarEmulator(model="a2") as lidar:
        rc = main(["probe", "--timeout", "0.3", "--no-cameras", "--no-gamepads", fw.port, lidar.port])
        assert lidar.pwm == 0  # the probe leaves the motor stopped
    out = capsys.readouterr().out
    assert rc == 0
    assert "ROSbot ROS 1 firmware" in out and "cmd_vel [101]" in out and "0.16.2" in out
    assert "RPLiDAR A2M8, firmware 1.27, health Good" in out


def test_probe_reports_a_port_with_nothing_behind_it(tmp_path):
    assert identify(str(tmp_path / "ttyNONE"), 0.1, lidar_first=False).kind == "missing"
    with RPLidarEmulator(model="a1") as lidar:
        lidar.protection_stop(0x0010)
        finding = identify(lidar.port, 0.3, lidar_first=True)
    assert finding.kind == "rplidar" and "health Error" in finding.summary and finding.hint


def test_probe_tells_a_micro_ros_board_from_a_rosserial_one_without_moving_either(capsys):
    with MicroRosFirmware() as ros2, RosbotFirmware() as ros1:
        rc = main(["probe", "--timeout", "0.3", "--no-cameras", "--no-gamepads", ros2.port, ros1.port])
        assert ros2.wheel_frames == [] and ros2.distance == 0.0 and ros2.leds == {}
        assert ros1.twists == [] and ros1.config_calls == []
    out = capsys.readouterr().out
    assert rc == 0
    assert "ROSbot ROS 2 firmware (micro-ROS) at 576000 baud, node rosbot_ros2_firmware" in out
    assert "subscribes: _motors_cmd, cmd_ser, led/left, led/right" in out
    assert "ROSbot ROS 1 firmware (rosserial)" in out
