"""The hw drivers behind the driver node, over a real zenoh session, against the emulators."""

from __future__ import annotations

import time

import numpy as np
from conftest import wait_for

from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.rplidar_device import RPLidarEmulator
from drivers.emulators.sources import SyntheticRoom
from lira_hw import bus, msgs
from lira_hw.interfaces import Twist
from lira_hw.nodes.driver import DriverNode


def test_driver_node_carries_hw_scans_odometry_and_cmd_vel(bus_config):
    room = SyntheticRoom()
    with RosbotFirmware(room) as fw, RPLidarEmulator(room, model="a2", scan_hz=20) as emu:
        config = bus_config.with_overrides(
            {"base.port": fw.port, "lidar.port": emu.port, "lidar.timeout": 0.3}
        )
        with bus.open_session(config) as session, DriverNode(config, "hw", session, kinds=("base", "lidar")):
            scan = msgs.msg_to_scan(session.latest("scan").wait(5.0))
            truth = room.ranges(scan.angles)  # the robot has not moved yet
            assert session.latest("odom").wait(5.0) is not None
            cmd = session.publisher("cmd_vel")
            deadline = time.monotonic() + 5.0
            while not any(t[1:] == (0.15, 0.0) for t in fw.twists) and time.monotonic() < deadline:
                cmd.put(msgs.twist_to_msg(Twist(0.15, 0.0)))
                time.sleep(0.05)
        assert any(t[1:] == (0.15, 0.0) for t in fw.twists)
        # The emulators read the driver's last bytes on their own threads: give them a moment.
        assert wait_for(lambda: (fw.twists[-1][1:] == (0.0, 0.0) and emu.pwm == 0) or emu.scanning is None)
    finite = np.isfinite(truth)
    assert np.allclose(scan.ranges[finite], truth[finite], atol=1e-3)
