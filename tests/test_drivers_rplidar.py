"""The RPLiDAR decoders on bytes, and the driver against the emulated A1/A2/A3 over a pty."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.emulators.rplidar_device import RPLidarEmulator, ScanStream, banner
from drivers.emulators.sources import SyntheticRoom
from drivers.rplidar import RPLidar
from drivers.rplidar.protocol import (
    CONF_SCAN_MODE_COUNT,
    CapsuleDecoder,
    StandardDecoder,
    conf_request,
    express_request,
    find_descriptor,
    parse_health,
    parse_info,
    pwm_request,
)
from drivers.rplidar.scan import ScanAssembler
from lira_hw.errors import DeviceLost
from lira_hw.interfaces import DeviceState

ROOM = SyntheticRoom()
REVS = 6


def decode_scans(data: bytes, decoder, chunk: int = 997) -> list:
    """Every scan a decoder + assembler make of ``data`` fed in ``chunk``-byte pieces."""
    assembler = ScanAssembler(360)
    scans = []
    for i in range(0, len(data), chunk):
        scans += assembler.add(decoder.feed(data[i : i + chunk]))
    return scans


def assert_matches_room(scan, tol_mm: float) -> None:
    """Every beam equals what the room has at that angle, within ``tol_mm``."""
    truth = ROOM.ranges(scan.angles)
    assert np.all(np.isfinite(scan.ranges) == np.isfinite(truth))
    finite = np.isfinite(truth)
    assert np.max(np.abs(scan.ranges[finite] - truth[finite])) <= tol_mm / 1000


# --- protocol on bytes -----------------------------------------------------------------------------


def test_requests_match_the_documented_bytes():
    assert express_request(0) == bytes.fromhex("A5 82 05 00 00 00 00 00 22")
    assert pwm_request(660) == bytes.fromhex("A5 F0 02 94 02 C1")
    assert pwm_request(0) == bytes.fromhex("A5 F0 02 00 00 57")
    assert conf_request(CONF_SCAN_MODE_COUNT) == bytes.fromhex("A5 84 04 70 00 00 00 55")


def test_descriptor_info_and_health_parsing():
    buf = b"\x00\x12\xa5\x5a\x05\x00\x00\x40\x81rest"
    desc, end = find_descriptor(buf, 0x81)
    assert (desc.length, desc.multiple, end) == (5, True, 9)
    assert find_descriptor(buf, 0x82) is None
    info = parse_info(bytes([0x28, 0x1B, 0x01, 0x05]) + bytes(range(16)))
    assert (info.model_name, info.firmware_version, info.hardware) == ("A2M8", "1.27", 5)
    assert info.serial == bytes(range(16)).hex().upper()
    assert parse_health(b"\x02\x02\x80") == ("Error", 0x8002)  # little-endian error code


def test_standard_stream_decodes_to_the_room_within_resolution():
    data = ScanStream(ROOM).standard(0, 360 * REVS)
    scans = decode_scans(data, StandardDecoder())
    assert len(scans) == REVS - 1  # the last turn has no following start flag yet
    for scan in scans:
        assert_matches_room(scan, tol_mm=0.125)  # q2 distances


@pytest.mark.parametrize("dense", [False, True])
def test_express_stream_decodes_to_the_room_within_resolution(dense):
    per = 40 if dense else 32
    stream = ScanStream(ROOM)
    data = b"".join(stream.capsule(i, dense, i == 0) for i in range(360 * REVS // per))
    decoder = CapsuleDecoder(dense=dense)
    scans = decode_scans(data, decoder)
    assert len(scans) >= REVS - 2 and decoder.skipped_bytes == 0
    for scan in scans:
        assert_matches_room(scan, tol_mm=0.5)  # whole-mm distances


def test_capsule_angles_follow_the_sdk_compensation():
    stream = ScanStream(ROOM)
    data = b"".join(stream.capsule(i, False, i == 0) for i in range(12))
    samples = CapsuleDecoder().feed(data)
    expected = stream.angles(0, len(samples))  # each capsule is placed when the next one came
    err = np.abs((samples.angle - expected + 180) % 360 - 180)
    assert np.max(err) <= 1 / 16 + 1e-9  # q3 offsets


stream_bytes = ScanStream(ROOM).standard(0, 360 * REVS)
corruption = st.one_of(
    st.binary(min_size=1, max_size=300).map(lambda junk: ("garbage", junk)),
    st.integers(1, 4).map(lambda n: ("truncate", n)),
    st.just(("reset", banner("a2") + b"\xa5\x5a\x05\x00\x00\x40\x81")),
)


@settings(max_examples=60, deadline=None)
@given(st.integers(360 * 5, 360 * 2 * 5 - 1), corruption, st.integers(50, 4000))
def test_standard_decoder_resyncs_within_one_revolution(at, fault, chunk):
    kind, arg = fault
    if kind == "truncate":
        corrupted = stream_bytes[:at] + stream_bytes[at + arg :]
    else:
        corrupted = stream_bytes[:at] + arg + stream_bytes[at:]
    clean = decode_scans(stream_bytes, StandardDecoder())
    got = decode_scans(corrupted, StandardDecoder(), chunk)
    assert len(got) >= len(clean) - 1  # at most the damaged turn is lost
    # The fault is in turn 1 (or at the start of turn 2); the turns after it are exact.
    for a, b in zip(clean[-2:], got[-2:], strict=True):
        assert np.array_equal(a.ranges, b.ranges)


@settings(max_examples=40, deadline=None)
@given(st.binary(max_size=2000), st.booleans())
def test_decoders_never_raise_on_garbage(junk, dense):
    for decoder in (StandardDecoder(), CapsuleDecoder(dense=dense)):
        ScanAssembler(360).add(decoder.feed(junk))
        decoder.feed(junk[::-1])


@settings(max_examples=30, deadline=None)
@given(st.integers(84 * 3, 84 * 20), st.binary(min_size=1, max_size=200))
def test_capsule_decoder_resyncs_after_garbage(at, junk):
    stream = ScanStream(ROOM)
    data = b"".join(stream.capsule(i, False, i == 0) for i in range(360 * REVS // 32))
    clean = decode_scans(data, CapsuleDecoder())
    got = decode_scans(data[:at] + junk + data[at:], CapsuleDecoder())
    for a, b in zip(clean[-2:], got[-2:], strict=True):
        assert np.array_equal(a.ranges, b.ranges)


# --- driver against the emulator -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "mode", "tol_mm"), [("a1", "standard", 0.125), ("a2", "express", 0.5), ("a3", "dense", 0.5)]
)
def test_driver_scans_match_the_emulator(model, mode, tol_mm):
    with RPLidarEmulator(ROOM, model=model, scan_hz=25) as emu:
        with RPLidar(emu.port, mode=mode, timeout=0.3) as lidar:
            _check_scans(lidar, emu, model, tol_mm)
        # The emulator reads the driver's last bytes on its own thread: give it a moment.
        assert wait_for(lambda: emu.commands[-1] == (0x25, b"") or emu.pwm == 0 or model == "a1")


def _check_scans(lidar, emu, model, tol_mm):
    """Scans match the room; info, health and motor start are what the model does."""
    scans = [lidar.read(2.0) for _ in range(3)]
    for scan in scans:
        assert_matches_room(scan, tol_mm)
        assert scan.angle_min == -math.pi and len(scan.ranges) == 360
    assert lidar.info.model == {"a1": 0x18, "a2": 0x28, "a3": 0x31}[model]
    assert lidar.health == ("Good", 0)
    if model == "a1":
        assert not lidar.link.modem_control  # DTR on a pty: ENOTTY, carried on
        assert all(cmd != 0xF0 for cmd, _ in emu.commands)
    else:
        assert (0xF0, b"\x94\x02") in emu.commands  # PWM 660 started the motor


def test_close_stops_scan_and_motor():
    with RPLidarEmulator(ROOM, model="a2", scan_hz=25) as emu:
        with RPLidar(emu.port, timeout=0.3) as lidar:
            lidar.read(2.0)
        assert wait_for(lambda: emu.pwm == 0 and emu.scanning is None)


def test_protection_stop_is_reset():
    with RPLidarEmulator(ROOM, model="a2", scan_hz=25) as emu:
        emu.protection_stop(0x8002)
        with RPLidar(emu.port, timeout=0.3) as lidar:
            assert_matches_room(lidar.read(2.0), 0.125)
            assert lidar.stats["resets"] == 1 and (0x40, b"") in emu.commands


def test_garbage_and_dropouts_on_the_wire_never_stop_the_scans():
    with (
        RPLidarEmulator(ROOM, model="a2", scan_hz=25, garbage=0.3, dropout=0.3, seed=3) as emu,
        RPLidar(emu.port, timeout=0.3) as lidar,
    ):
        scans = [lidar.read(2.0) for _ in range(8)]
        assert lidar.skipped_bytes > 0 and emu.dropped_bytes == 0
        assert lidar._reader.is_alive()
        good = np.isfinite(scans[-1].ranges).mean()
        assert good > 0.5


@pytest.mark.parametrize("mode", ["standard", "express"])
def test_a_reset_mid_stream_is_recovered(mode):
    with (
        RPLidarEmulator(ROOM, model="a2", scan_hz=25) as emu,
        RPLidar(emu.port, mode=mode, timeout=0.2) as lidar,
    ):
        lidar.read(2.0)
        emu.reset_now()
        assert wait_for(lambda: lidar.stats["restarts"] >= 1)
        assert_matches_room(lidar.read(3.0), 0.5)


live_fault = st.one_of(
    st.binary(min_size=1, max_size=500).map(lambda junk: ("inject", junk)),
    st.integers(1, 4).map(lambda n: ("inject", bytes.fromhex("BE 01 00 10 27")[:n])),  # a truncated sample
    st.just(("reset", b"")),
)


def test_faults_on_the_wire_never_raise_and_scans_recover():
    with RPLidarEmulator(ROOM, model="a2", scan_hz=25) as emu, RPLidar(emu.port, timeout=0.2) as lidar:

        @settings(max_examples=6, deadline=None)
        @given(st.lists(live_fault, min_size=1, max_size=3))
        def run(faults):
            for kind, junk in faults:
                emu.reset_now() if kind == "reset" else emu.inject(junk)
            lidar.read(3.0)  # the turn the fault hit (or the first after a restart)
            lidar.read(3.0)
            assert_matches_room(lidar.read(3.0), 0.125)
            assert lidar._reader.is_alive()

        run()


def test_an_unplug_is_reported_at_once_and_a_new_lidar_on_the_replugged_port_scans(tmp_path):
    link = tmp_path / "ttyRPLIDAR"
    with RPLidarEmulator(ROOM, model="a2", scan_hz=25, link=link) as emu:
        with RPLidar(str(link), timeout=0.3) as lidar:
            lidar.read(2.0)
            emu.unplug()
            with pytest.raises(DeviceLost):  # not a timeout: the port is gone
                while True:
                    lidar.read(1.0)
            assert lidar.state is DeviceState.DOWN
        emu.replug()
        with RPLidar(str(link), timeout=0.3) as again:
            assert_matches_room(again.read(3.0), 0.125)
