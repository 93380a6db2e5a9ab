"""Which ROSbot firmware is on a serial port, told apart by the first bytes on the line.

The ROS 1 firmware (rosserial, ``FF FE`` frames) is silent until asked for its topics; the ROS 2
firmware (micro-ROS, ``7E 00 00`` frames) talks first, pinging for an agent every 200 ms while it
has none and publishing while it has one. So: ask as rosserial at its baud, then listen at
micro-ROS's; the first valid frames of either kind decide. Nothing here moves the robot.
"""

from __future__ import annotations

import time
from typing import Any

import serial

from drivers.rosbot import rosserial, xrce_framing
from lira_hw.config import Config, choices

AUTO = "auto"  # base.firmware's "ask the board"
# The firmware kinds a ROSbot's CORE2 may run: the other choices of base.firmware, declared there.
FIRMWARES = tuple(name for name in choices("base.firmware") if name != AUTO)
ROSSERIAL, MICROROS = FIRMWARES
BAUDS = {ROSSERIAL: 525000, MICROROS: 576000}  # each firmware's own baud rate


def base_options(config: Config, firmware: str) -> dict[str, Any]:
    """What either ROSbot driver takes from ``[base]``: the port, the baud rate (``firmware``'s own when
    ``base.baudrate`` is 0) and the limits."""
    b = config["base"]
    options = {k: b[k] for k in ("port", "max_linear", "max_angular", "cmd_timeout")}
    return options | {"baudrate": b["baudrate"] or BAUDS[firmware]}


class Classifier:
    """Bytes in, a firmware name out once valid frames of one kind arrived."""

    def __init__(self) -> None:
        self.rosserial = rosserial.FrameParser()
        self.xrce = xrce_framing.FrameParser()

    def feed(self, data: bytes) -> str | None:
        """The firmware these bytes (with the earlier ones) come from, or None while undecided."""
        self.rosserial.feed(data)
        self.xrce.feed(data)
        if self.xrce.frames:
            return MICROROS
        if self.rosserial.frames:
            return ROSSERIAL
        return None


def detect_firmware(port: str, timeout: float = 0.5, bauds: dict[str, int] | None = None) -> str | None:
    """``"rosserial"``, ``"micro-ros"``, or None when neither answered within ``timeout`` s per try."""
    bauds = {**BAUDS, **(bauds or {})}
    classifier = Classifier()
    for firmware in (ROSSERIAL, MICROROS):
        with serial.serial_for_url(port, bauds[firmware], timeout=0.02) as ser:  # a path or a pyserial URL
            ser.reset_input_buffer()
            if firmware == ROSSERIAL:
                ser.write(rosserial.REQUEST_TOPICS)
            found = None
            deadline = time.monotonic() + timeout
            while found is None and time.monotonic() < deadline:
                found = classifier.feed(ser.read(max(1, ser.in_waiting)))
            if firmware == ROSSERIAL:
                ser.write(rosserial.TX_STOP)  # it stops publishing; the driver asks again
            if found is not None:
                return found
    return None
