"""The "hw" backend opens all four drivers from the config, against the emulators over ptys."""

from __future__ import annotations

import cv2
import numpy as np
import pygame

from drivers.emulators.joystick import FakeJoystick
from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.rplidar_device import RPLidarEmulator
from lira_hw.backends import open_device
from lira_hw.config import defaults


def test_hw_backend_from_config(tmp_path):
    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for _ in range(3):
        writer.write(np.full((48, 64, 3), 128, np.uint8))
    writer.release()
    with RosbotFirmware() as fw, RPLidarEmulator(model="a2", scan_hz=25) as emu:
        config = defaults().with_overrides(
            {
                "base.port": fw.port,
                "lidar.port": emu.port,
                "lidar.timeout": 0.3,
                "camera.source": str(video),
                "camera.width": 64,
                "camera.height": 48,
                "base.cmd_timeout": 0.3,
            }
        )
        with (
            open_device("hw", "base", config) as base,
            open_device("hw", "lidar", config) as lidar,
            open_device("hw", "camera", config) as camera,
            open_device("hw", "gamepad", config, joystick_factory=FakeJoystick) as pad,
        ):
            assert base.wait_connected(3.0) and base.cmd_timeout == 0.3
            assert len(lidar.read(3.0).ranges) == config["lidar"]["beams"]
            frame = camera.read(2.0)  # an MJPEG source: its JPEG, and the grey decode for the view
            assert frame.image.shape == (48, 64) and frame.jpeg is not None
            pygame.event.post(pygame.event.Event(pygame.JOYDEVICEADDED, device_index=0))
            assert pad.read().connected and pad.profile.name == "f710-d"
