"""The micro-ROS firmware emulator behaves like rosbot_ros2_firmware's main loop and eProsima's client."""

from __future__ import annotations

import itertools
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable

import pytest
import serial

from drivers.emulators.microros_firmware import JOINTS, WHEEL_RADIUS, MicroRosFirmware
from drivers.rosbot.detect import detect_firmware
from drivers.rosbot.messages import CDR
from drivers.rosbot.xrce import Agent
from drivers.rosbot.xrce_framing import FrameParser, encode_frame

SUBMESSAGE_CREATE, SUBMESSAGE_TIMESTAMP = 1, 14


def serve(
    port: serial.Serial,
    agent: Agent,
    seconds: float,
    drop: Callable[[bytes], bool] = lambda m: False,
    until: Callable[[], bool] = lambda: False,
) -> list[bytes]:
    """Be the agent on ``port`` for ``seconds`` (or ``until`` holds); every message the firmware sent."""
    parser, seen = FrameParser(), []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not until():
        for _, _, msg in parser.feed(port.read(max(1, port.in_waiting))):
            seen.append(msg)
            if not drop(msg):
                agent.handle(msg)
        agent.poll()
        for out in agent.take():
            port.write(encode_frame(out))
    return seen


def has(msg: bytes, sub_id: int) -> bool:
    return len(msg) > 4 and msg[4] == sub_id


def test_boot_pings_every_200_ms_then_a_reset_after_30():
    with (
        MicroRosFirmware(boot_ping_period=0.02) as fw,
        serial.Serial(fw.port, 576000, timeout=0.01) as port,
    ):
        parser, frames, t0 = FrameParser(), [], time.monotonic()
        while fw.reboots == 0 and time.monotonic() - t0 < 10:
            frames += [(time.monotonic(), p) for _, _, p in parser.feed(port.read(4096))]
        assert fw.reboots == 1 and "30 boot pings" in fw.failures[-1]
    pings = [p for _, p in frames if p == bytes.fromhex("80000000 02010800 000afffd 02000000")]
    assert 29 <= len(pings) <= 31 and len(pings) == len(frames)  # nothing but pings while no agent answers


def test_entities_are_created_one_at_a_time_and_an_unanswered_one_resets_the_board():
    with MicroRosFirmware(fail_delay=0.0) as fw, serial.Serial(fw.port, 576000, timeout=0.01) as port:
        creates = []

        def drop(msg: bytes) -> bool:
            if has(msg, SUBMESSAGE_CREATE):
                creates.append(msg)
                return len(creates) >= 5  # the fifth CREATE gets no STATUS
            return False

        serve(port, Agent(), 3.0, drop, until=lambda: fw.reboots > 0)
        assert fw.reboots == 1 and fw.failures[-1] == "no STATUS in time"
    assert len(creates) == 5  # it waited for each STATUS: nothing after the unanswered one


def test_a_missed_time_sync_resets_the_board():
    with MicroRosFirmware(fail_delay=0.0) as fw, serial.Serial(fw.port, 576000, timeout=0.01) as port:
        agent = Agent()
        serve(port, agent, 5.0, lambda m: has(m, SUBMESSAGE_TIMESTAMP), until=lambda: fw.reboots > 0)
        assert fw.failures == ["no TIMESTAMP_REPLY in time"] and agent.node_name == "rosbot_ros2_firmware"


def test_a_silent_agent_makes_it_reset_after_its_in_session_pings():
    with (
        MicroRosFirmware(ping_period=0.3, fail_delay=0.0) as fw,
        serial.Serial(fw.port, 576000, timeout=0.01) as port,
    ):
        serve(port, Agent(), 5.0, until=lambda: fw.connected)
        assert fw.connected and fw.sessions == 1
        t0 = time.monotonic()
        serve(port, Agent(), 5.0, lambda m: True, until=lambda: fw.reboots > 0)  # nobody answers now
        assert fw.failures == ["in-session ping failed"] and time.monotonic() - t0 < 2.5


def test_joint_states_integrate_the_commanded_wheel_speeds_and_the_watchdog_stops_them():
    with MicroRosFirmware() as fw, serial.Serial(fw.port, 576000, timeout=0.01) as port:
        samples: list[tuple[float, bytes]] = []
        agent = Agent(
            lambda topic, typ, cdr: (
                samples.append((time.monotonic(), cdr)) if topic == "_motors_response" else None
            )
        )
        serve(port, agent, 5.0, until=lambda: fw.connected)
        speeds = [2.0, -1.0, 2.0, -1.0]
        agent.publish("_motors_cmd", CDR.serialize("std_msgs/Float32MultiArray", {"data": speeds}))
        t_cmd = time.monotonic()
        serve(port, agent, 1.6)
        assert fw.targets == (0.0,) * 4  # the 1 s watchdog stopped them
        rr, rl, fr, fl = fw.positions
        assert rr == fr == pytest.approx(2.0, abs=0.1) and rl == fl == pytest.approx(-1.0, abs=0.05)
        assert fw.wheel_frames[-1][1] == tuple(speeds)
    after = [CDR.deserialize("sensor_msgs/JointState", c) for t, c in samples if t > t_cmd + 0.1]
    stamps = [m["header"]["stamp"]["sec"] + m["header"]["stamp"]["nanosec"] * 1e-9 for m in after]
    assert len(stamps) > 5 and min(b - a for a, b in itertools.pairwise(stamps)) >= 0.049  # 20 Hz at most
    last = after[-1]
    assert last["name"] == list(JOINTS) and last["header"]["frame_id"] == "wheels_state"
    assert last["position"] == pytest.approx(fw.positions, abs=1e-9) and last["velocity"] == [0.0] * 4
    assert last["header"]["stamp"]["sec"] > 1_700_000_000  # stamped in agent time after the sync
    assert len(samples[-1][1]) == 232


def test_joint_state_bytes_match_the_documented_layout():
    """The emulator's hand-written CDR against the offsets of the firmware's 232-byte JointState."""
    fw = MicroRosFirmware()
    fw.positions = [1.0, 2.0, 3.0, 4.0]
    fw.writers["_motors_response"] = b"\x00\x05"
    sent = []
    fw.write = lambda data: sent.append(data) or len(data)  # type: ignore[method-assign]
    fw._send_joint_states(time.monotonic())
    [(_, _, msg)] = FrameParser().feed(sent[0])
    sample = msg[12:]
    assert msg[:4] == bytes.fromhex("81010000") and msg[4:6] == bytes.fromhex("0701") and len(sample) == 232
    assert struct.unpack_from("<I", sample, 8)[0] == 13 and sample[12:25] == b"wheels_state\0"
    assert struct.unpack_from("<I", sample, 28)[0] == 4 and sample[36:51] == b"rr_wheel_joint\0"
    assert struct.unpack_from("<I", sample, 112)[0] == 4 and struct.unpack_from("<4d", sample, 120) == (
        1,
        2,
        3,
        4,
    )
    assert struct.unpack_from("<I", sample, 152)[0] == 4 and struct.unpack_from("<I", sample, 192)[0] == 4
    assert WHEEL_RADIUS == 0.0425


def test_python_m_drivers_emulators_offers_the_micro_ros_firmware(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "drivers.emulators", "--firmware", "micro-ros", "--dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "ROSbot micro-ros firmware on" in proc.stdout.readline()
        assert detect_firmware(str(tmp_path / "ttyROSBOT")) == "micro-ros"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
