"""The ROSbot base as the ``hw`` backend opens it: the driver of the firmware on the CORE2 board.

``base.firmware`` chooses (``auto`` tells them apart from the first bytes on the line): the ROS 2
firmware (rosbot_ros2_firmware, as ROSbot 2R / 2 PRO ship) is served by ``MicroRosBase``, the ROS 1
firmware (rosbot-stm32-firmware) by ``RosserialBase``; both are a ``Base``.
"""

from __future__ import annotations

import logging
from typing import Any

import serial

from drivers.rosbot.detect import AUTO, MICROROS, detect_firmware
from drivers.rosbot.microros import MicroRosBase
from drivers.rosbot.rosserial_base import RosserialBase
from lira_hw.config import Config
from lira_hw.errors import DeviceError
from lira_hw.interfaces import Base

log = logging.getLogger(__name__)


def open_base(config: Config, **kwargs: Any) -> Base:
    """The base at ``base.port`` for ``base.firmware`` (``auto``: whichever answers), as configured."""
    b = config["base"]
    firmware = b["firmware"]
    if firmware == AUTO:
        try:
            firmware = detect_firmware(b["port"])
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"ROSbot base: cannot open {b['port']}: {exc}") from None
        if firmware is None:
            raise DeviceError(
                f"ROSbot base: no firmware answered on {b['port']} (rosserial or micro-ROS); "
                "is the CORE2 on? set base.firmware to skip the detection"
            )
        log.info("ROSbot firmware on %s: %s", b["port"], firmware)
    driver = MicroRosBase if firmware == MICROROS else RosserialBase
    return driver.from_config(config, **kwargs)
