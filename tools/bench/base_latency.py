"""How long a cmd_vel on the bus takes to become the base's wheel frame on the wire, per firmware.

The driver node runs the real base driver against an emulated firmware over a pty; this process
publishes ``cmd_vel`` (each a new speed) and times the moment the emulator reads the matching frame:
``/_motors_cmd`` wheel speeds for micro-ROS, ``cmd_vel`` for rosserial. Both clocks are this
process's monotonic clock, so the figure is bus + driver node + driver + pty, end to end.
"""

from __future__ import annotations

import time

import numpy as np

from drivers.rosbot.detect import MICROROS
from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.interfaces import Twist


def _frames(fw, firmware: str) -> list[tuple[float, float]]:
    """(time read, linear speed it carries) of every motion frame the emulator got."""
    if firmware == MICROROS:
        from drivers.rosbot.kinematics import WHEEL_RADIUS

        return [(t, w[0] * WHEEL_RADIUS) for t, w in fw.wheel_frames]
    return [(t, v) for t, v, _ in fw.twists]


def measure(config: Config, firmware: str, commands: int, period: float = 0.05) -> tuple[np.ndarray, int]:
    """Latencies [s] of ``commands`` cmd_vel messages sent every ``period`` s, and how many never arrived."""
    from drivers.emulators.microros_firmware import MicroRosFirmware
    from drivers.emulators.rosbot_firmware import RosbotFirmware
    from lira_hw.nodes.driver import DriverNode

    emulator = MicroRosFirmware if firmware == MICROROS else RosbotFirmware
    latencies, missed = [], 0
    with emulator() as fw:
        config = config.with_overrides({"base.port": fw.port, "base.firmware": firmware})
        with bus.open_session(config) as session, DriverNode(config, "hw", session, kinds=("base",)):
            pub = session.publisher("cmd_vel")
            deadline = time.monotonic() + 20.0
            while not _frames(fw, firmware) and time.monotonic() < deadline:  # the driver is serving
                pub.put(msgs.twist_to_msg(Twist(0.01, 0.0)))
                time.sleep(0.05)
            for i in range(commands):
                speed = round(0.05 + 0.001 * (i % 100), 4)
                sent = time.monotonic()
                pub.put(msgs.twist_to_msg(Twist(speed, 0.0)))
                seen = None
                while seen is None and time.monotonic() - sent < 5.0:
                    recent = _frames(fw, firmware)[-5:]
                    seen = next((t for t, v in recent if t >= sent and abs(v - speed) < 1e-6), None)
                    time.sleep(0.0005)
                if seen is None:
                    missed += 1
                else:
                    latencies.append(seen - sent)
                time.sleep(max(0.0, sent + period - time.monotonic()))
    return np.array(latencies), missed
