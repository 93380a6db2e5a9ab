"""``lira-hw probe`` identifies the emulated ROSbot firmware and RPLiDAR over ptys."""

from __future__ import annotations

import os
import subprocess
import sys

from test_bad_input import ROOT, _as_a_user

from drivers.emulators.microros_firmware import MicroRosFirmware
from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.rplidar_device import RPLidarEmulator
from drivers.probe import identify
from lira_hw.cli import main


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
        finding = identify(lidar.port, 2.0, lidar_first=True)  # a loaded machine answers late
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


def test_probe_says_what_is_wrong_with_a_path_in_one_line(tmp_path):
    """A file, a character device that is no terminal, and a terminal this user may not open."""
    text = tmp_path / "ttyUSB7"
    text.write_text("notes\n")
    assert identify(str(text), 0.05, lidar_first=True).summary == "not a serial device: a regular file"
    devnull = identify(os.devnull, 0.05, lidar_first=True)
    assert devnull.summary == "not a serial device: a character device that is not a terminal"
    main_fd, other_fd = os.openpty()
    try:
        tty = os.ttyname(other_fd)
        os.chmod(tty, 0)
        run = subprocess.run(
            [sys.executable, "-m", "lira_hw.cli", "probe", tty, "--no-cameras", "--no-gamepads"],
            cwd=ROOT, capture_output=True, text=True, preexec_fn=_as_a_user, timeout=120,
        )  # fmt: skip
    finally:
        os.close(other_fd)
        os.close(main_fd)
    lines = run.stdout.strip().splitlines()
    assert run.returncode == 1
    assert len(lines) == 1 and tty in lines[0] and "not readable and writable by this user" in lines[0]
    assert not any(f.hint for f in (identify(str(text), 0.05, True), devnull))
