"""``lira-hw probe`` identifies the emulated ROSbot firmware and RPLiDAR over ptys."""

from __future__ import annotations

from drivers.probe import identify, microros_frames
from lira_hw.cli import main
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


def test_microros_frames_are_recognised():
    # the documented XRCE framing example (payload 81 01 05 00 07 01 04 00 7E 7D 00 01)
    frame = bytes.fromhex("7E 00 00 0C 00 81 01 05 00 07 01 04 00 7D 5E 7D 5D 00 01 F2 03")
    assert microros_frames(b"\x01\x02" + frame + frame) == 2
    assert microros_frames(frame[:-1] + b"\x00") == 0
