"""Serial ports by pyserial URL: ``loop://`` echoes and ``spy://`` dumps a driver's real traffic."""

from __future__ import annotations

import os

import pytest

from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.rosbot import RosserialBase
from drivers.rosbot.rosserial import REQUEST_TOPICS
from drivers.serial_link import SerialLink
from lira_hw.errors import DeviceError, DeviceLost


def test_a_loop_url_echoes_what_is_written() -> None:
    link = SerialLink("loop://", 115200, timeout=0.05)
    link.open("a test port", "")
    try:
        link.write(b"\xff\xfe hello")
        assert link.read(64) == b"\xff\xfe hello"
    finally:
        link.close()


def test_a_vanished_port_raises_device_lost_and_stays_closed() -> None:
    master, slave = os.openpty()
    link = SerialLink(os.ttyname(slave), 115200, timeout=0.05)
    link.open("a test port", "")
    os.close(master)  # the far end goes away, as a pulled cable
    os.close(slave)
    with pytest.raises(DeviceLost, match="read failed"):
        while True:
            link.read(64)
    assert not link.is_open
    with pytest.raises(DeviceLost, match="read failed"):
        link.write(b"x")  # it never reopens by itself


def test_a_port_that_is_not_there_is_a_device_error_naming_it() -> None:
    with pytest.raises(DeviceError, match=r"^ROSbot base: cannot open /dev/nonexistent-lira: .*is the CORE2"):
        SerialLink("/dev/nonexistent-lira", 115200).open("ROSbot base", "is the CORE2 connected?")


def test_a_spy_url_dumps_the_rosserial_handshake(tmp_path) -> None:
    dump = tmp_path / "traffic.txt"
    with RosbotFirmware() as fw, RosserialBase(f"spy://{fw.port}?file={dump}") as base:
        assert base.wait_connected(3.0)
        base.drive(0.1, 0.0)
    lines = dump.read_text().splitlines()
    tx = [line for line in lines if " TX " in line]
    rx = [line for line in lines if " RX " in line and "<empty>" not in line]
    assert tx and rx
    request = " ".join(f"{b:02X}" for b in REQUEST_TOPICS)
    assert request in tx[0]  # the first bytes the host sends: the topics request
