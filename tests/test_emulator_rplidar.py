"""The RPLiDAR emulator answers the documented requests with the documented bytes."""

from __future__ import annotations

import time

import numpy as np
import serial

from drivers.emulators.rplidar_device import RPLidarEmulator, banner
from drivers.emulators.sources import SyntheticRoom
from drivers.rplidar.protocol import StandardDecoder, conf_request, express_request, pwm_request


def read_for(port: serial.Serial, seconds: float) -> bytes:
    out = bytearray()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        out += port.read(4096)
    return bytes(out)


def stop(port: serial.Serial) -> None:
    """STOP, then drop what the scan had sent, as a host does before its next request."""
    port.write(b"\xa5\x25")
    time.sleep(0.05)
    port.reset_input_buffer()


def test_descriptors_info_health_and_conf():
    with RPLidarEmulator(model="a3") as emu, serial.Serial(emu.port, 256000, timeout=0.05) as port:
        port.write(b"\xa5\x50")
        info = read_for(port, 0.15)
        assert info[:7] == bytes.fromhex("A5 5A 14 00 00 00 04") and info[7:11] == bytes((0x31, 26, 1, 6))
        port.write(b"\xa5\x52")
        assert read_for(port, 0.15) == bytes.fromhex("A5 5A 03 00 00 00 06 00 00 00")
        emu.protection_stop(0x1234)
        port.write(b"\xa5\x52")
        assert read_for(port, 0.15)[7:] == bytes((2, 0x34, 0x12))
        port.write(b"\xa5\x20")
        assert read_for(port, 0.15) == b""  # no scan in protection stop
        port.write(b"\xa5\x40")
        assert read_for(port, 0.15) == banner("a3")
        port.write(conf_request(0x70))
        assert read_for(port, 0.15) == bytes.fromhex("A5 5A 06 00 00 00 20 70 00 00 00 03 00")


def test_scan_descriptors_and_motor():
    with (
        RPLidarEmulator(model="a2", scan_hz=20) as emu,
        serial.Serial(emu.port, 115200, timeout=0.05) as port,
    ):
        port.write(b"\xa5\x20")
        data = read_for(port, 0.2)
        assert data == bytes.fromhex("A5 5A 05 00 00 40 81")  # motor off (PWM 0): no samples
        port.write(pwm_request(660))
        data = read_for(port, 0.3)
        samples = StandardDecoder().feed(data)
        assert len(samples) > 360 and emu.motor_spinning
        stop(port)
        assert read_for(port, 0.1) == b""
        port.write(express_request(0))
        assert read_for(port, 0.1)[:7] == bytes.fromhex("A5 5A 54 00 00 40 82")
        stop(port)  # else capsules of the running scan may come before the next answer (CI saw that)
        port.write(express_request(2))  # the mode whose answer type is the dense capsule
        assert read_for(port, 0.1)[:7] == bytes.fromhex("A5 5A 54 00 00 40 85")


def test_samples_follow_the_source_at_the_rate():
    room = SyntheticRoom()
    with RPLidarEmulator(room, model="a1", scan_hz=10) as emu, serial.Serial(emu.port, timeout=0.05) as port:
        port.write(b"\xa5\x20")
        data = read_for(port, 0.5)
    s = StandardDecoder().feed(data[7:])
    assert 0.5 * 1800 < len(s) < 1.5 * 1800  # 360 samples x 10 Hz for 0.5 s
    expected = room.ranges(-np.radians(s.angle)) * 1000
    assert np.allclose(s.distance, np.where(np.isfinite(expected), expected, 0), atol=0.125)
