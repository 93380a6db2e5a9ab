"""The driver node in-process on a real bus: commands to the base, watchdog stop, malformed input,
a failing device reopened while presence follows it, and the policy view."""

from __future__ import annotations

import json
import logging
import threading
import time

import cv2
import numpy as np
import pytest
from conftest import bus_args, wait_for

from drivers.emulators.rosbot_firmware import RosbotFirmware
from lira_hw import backends, bus, cli, msgs
from lira_hw.errors import DeviceError, DriverNotAvailable
from lira_hw.imaging import policy_view
from lira_hw.interfaces import Imu, Range, Twist
from lira_hw.mock import MockBase, MockLidar
from lira_hw.nodes.driver import DriverNode


@pytest.fixture
def node_and_peer(bus_config):
    """A mock-backend driver node with only its base, and a second session to talk to it."""
    with (
        bus.open_session(bus_config) as node_session,
        bus.open_session(bus_config) as peer,
        DriverNode(bus_config, "mock", node_session, kinds=("base",)) as node,
    ):
        assert wait_for(lambda: "base" in node.devices)
        yield node, peer


def command_publisher(peer: bus.Session) -> bus.Publisher:
    publisher = peer.publisher("cmd_vel")
    assert wait_for(lambda: publisher.matched)
    return publisher


def test_cmd_vel_drives_the_base_and_odom_reports_it(node_and_peer) -> None:
    node, peer = node_and_peer
    odom = peer.latest("odom")
    command_publisher(peer).put(msgs.twist_to_msg(Twist(0.1, 0.5)))
    base = node.devices["base"]
    assert wait_for(lambda: base.last == Twist(0.1, 0.5))
    assert wait_for(lambda: (m := odom.get()) is not None and m[0].twist.twist.linear.x == pytest.approx(0.1))
    battery = peer.latest("battery").wait(5.0)
    assert battery is not None and battery.voltage == pytest.approx(12.1)
    assert wait_for(lambda: peer.alive() == {"base"})


def test_base_stops_within_cmd_timeout_after_the_last_command(node_and_peer) -> None:
    node, peer = node_and_peer
    base = node.devices["base"]
    publisher = command_publisher(peer)
    for _ in range(6):  # 20 Hz for 0.3 s, then silence
        publisher.put(msgs.twist_to_msg(Twist(0.15, -0.3)))
        threading.Event().wait(0.05)
    assert wait_for(lambda: base.commands and base.commands[-1].twist.is_zero(), timeout=3.0)
    moving = [c for c in base.commands if not c.twist.is_zero()]
    assert len(moving) == 6
    stop_delay = base.commands[-1].time - moving[-1].time
    print(
        f"base stopped {stop_delay * 1000:.0f} ms after the last command (cmd_timeout {base.cmd_timeout} s)"
    )
    assert base.cmd_timeout <= stop_delay <= base.cmd_timeout + 0.1


def test_malformed_commands_are_dropped_and_counted_and_the_node_keeps_answering(node_and_peer) -> None:
    node, peer = node_and_peer
    base = node.devices["base"]
    junk = (b"", b"\xff" * 3, b"\x00\x01\x00\x00" + b"\x00" * 7, msgs.encode(msgs.clock_msg(1.0)))
    for name in ("cmd_vel", "leds"):
        publisher = peer.publisher(name)
        assert wait_for(lambda p=publisher: p.matched)
        for payload in junk:
            publisher.put_raw(payload)
    assert wait_for(lambda: node.session.malformed["cmd_vel"] == 4 and node.session.malformed["leds"] == 4)
    assert base.commands == [] and base.indications == []
    command_publisher(peer).put(msgs.twist_to_msg(Twist(0.05, 0.25)))
    leds = peer.publisher("leds")
    leds.put(msgs.bool_msg(True))
    assert wait_for(lambda: base.last == Twist(0.05, 0.25) and base.indications == [True])
    assert node.session.received["cmd_vel"] == 1 and node.session.received["leds"] == 1


class SensingBase(MockBase):
    """A mock base with the ROSbot's extra sensors: four infrared ranges and an IMU."""

    def _ranges(self) -> list[Range]:
        return [Range(self.clock(), f"range_{corner}", 0.3) for corner in ("fl", "fr", "rl", "rr")]

    def _imu(self) -> Imu:
        return Imu(self.clock(), angular_velocity=(0.0, 0.0, 0.25))


def test_base_sensors_are_published_when_the_base_has_them(bus_config, monkeypatch) -> None:
    monkeypatch.setitem(backends.BACKENDS, "sensing", {"base": f"{__name__}:SensingBase"})
    with (
        bus.open_session(bus_config) as node_session,
        bus.open_session(bus_config) as peer,
        DriverNode(bus_config, "sensing", node_session, kinds=("base",)),
    ):
        latest = {t: peer.latest(t) for t in ("imu", "range/fl", "range/fr", "range/rl", "range/rr")}
        got = {t: channel.wait(5.0) for t, channel in latest.items()}
    assert got["imu"].angular_velocity.z == pytest.approx(0.25)
    for corner in ("fl", "fr", "rl", "rr"):
        assert got[f"range/{corner}"].range == pytest.approx(0.3)
        assert got[f"range/{corner}"].header.frame_id == f"range_{corner}"


class FlakyLidar(MockLidar):
    """Unplugged after 3 scans, fails to open once, then works: the sequence a loose USB cable makes."""

    opened = 0

    def __init__(self, **kwargs: object) -> None:
        FlakyLidar.opened += 1
        if FlakyLidar.opened == 2:
            raise DeviceError("no such device /dev/ttyUSB0")
        super().__init__(beams=130, rate=50.0, **kwargs)  # type: ignore[arg-type]

    def _read(self, timeout: float | None):
        if FlakyLidar.opened == 1 and self._feed.reads >= 3:
            raise DeviceError("unplugged")
        return super()._read(timeout)


def test_failing_device_is_reopened_with_backoff_and_presence_follows_it(
    bus_config, monkeypatch, caplog
) -> None:
    FlakyLidar.opened = 0
    monkeypatch.setitem(backends.BACKENDS, "flaky", {"lidar": f"{__name__}:FlakyLidar"})
    events: list[str] = []
    with bus.open_session(bus_config) as node_session, bus.open_session(bus_config) as peer:
        peer.zenoh.liveliness().declare_subscriber(
            peer.key("alive/lidar"), lambda s: events.append(str(s.kind).rsplit(".", 1)[-1]), history=True
        )
        scans = peer.latest("scan")
        with (
            caplog.at_level(logging.WARNING),
            DriverNode(bus_config, "flaky", node_session, kinds=("lidar",)) as node,
        ):
            assert wait_for(lambda: node.status["lidar"].opens == 2 and scans.count >= 8, timeout=10.0)
            status = node.status["lidar"]
            assert status.failures == 2 and status.state == "up"
            assert wait_for(lambda: events == ["PUT", "DELETE", "PUT"])
        assert node.status["lidar"].state == "closed"
    assert "lidar read failed (1 so far): DeviceError: unplugged; reopening in 0.5 s" in caplog.text
    assert (
        "lidar open failed (2 so far): DeviceError: no such device /dev/ttyUSB0; reopening in 1.0 s"
        in caplog.text
    )


def test_missing_driver_fails_at_start_naming_it(bus_config, monkeypatch) -> None:
    monkeypatch.setitem(backends.BACKENDS, "broken", {"lidar": "no_such_module:Lidar"})
    with bus.open_session(bus_config) as session, pytest.raises(DriverNotAvailable, match="no_such_module"):
        DriverNode(bus_config, "broken", session, kinds=("lidar",))


def test_camera_publishes_jpeg_and_the_policy_view(bus_config) -> None:
    config = bus_config.with_overrides({"camera.width": 160, "camera.height": 120})
    with (
        bus.open_session(config) as node_session,
        bus.open_session(config) as peer,
        DriverNode(config, "mock", node_session, kinds=("camera", "gamepad")) as node,
    ):
        view, jpeg, joy = (peer.latest(t) for t in ("image", "image/compressed", "joy"))
        view_msg, jpeg_msg = view.wait(5.0), jpeg.wait(5.0)
        assert joy.wait(5.0) is not None
        node.devices["gamepad"].press("deadman")
        assert wait_for(lambda: joy.get()[0].buttons[0] == 1)
    small = msgs.image_to_frame(view_msg)
    assert small.image.shape == (32, 32) and view_msg.encoding == "mono8"
    full = msgs.compressed_to_frame(jpeg_msg)
    assert full.image.shape == (120, 160, 3)
    expected = policy_view(full.image, 32).astype(int)  # the view of the JPEG the camera sent, as it was
    assert np.abs(small.image.astype(int) - expected).max() <= 1


def test_policy_view_is_area_averaged_grayscale() -> None:
    rng = np.random.default_rng(0)
    for shape in ((480, 640, 3), (100, 70, 3), (33, 31)):
        image = rng.integers(0, 256, shape, dtype=np.uint8)
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        reference = cv2.resize(gray, (32, 32), interpolation=cv2.INTER_AREA).astype(int)
        view = policy_view(image, 32)
        assert view.shape == (32, 32) and view.dtype == np.uint8
        assert np.abs(view.astype(int) - reference).max() <= 1
    half = np.zeros((64, 64), np.uint8)
    half[:, 32:] = 200
    np.testing.assert_array_equal(policy_view(half, 2), [[0, 200], [0, 200]])


def test_a_pulled_base_cable_is_down_at_once_and_up_again_when_plugged(bus_config, tmp_path, capsys) -> None:
    """The CORE2 firmware emulator's pty closed and reopened under a driver node on the hw backend."""
    link = tmp_path / "ttyROSBOT"
    config = bus_config.with_overrides({"base.port": str(link)})
    events: list[tuple[str, float]] = []
    with (
        RosbotFirmware(link=link) as fw,
        bus.open_session(config) as node_session,
        bus.open_session(config) as peer,
    ):
        peer.zenoh.liveliness().declare_subscriber(
            peer.key("alive/base"),
            lambda s: events.append((str(s.kind).rsplit(".", 1)[-1], time.monotonic())),
            history=True,
        )
        odom = peer.latest("odom")
        with DriverNode(config, "hw", node_session, kinds=("base",)) as node:
            up = wait_for(lambda: [e for e, _ in events] == ["PUT"] and odom.count >= 5, timeout=10.0)
            assert up, f"liveliness {events}, {odom.count} odometry messages, base {node.status['base']}"
            pulled = time.monotonic()
            fw.unplug()
            assert wait_for(lambda: [e for e, _ in events] == ["PUT", "DELETE"], timeout=10.0)
            withdrawn = events[-1][1] - pulled
            status = node.status["base"]
            assert wait_for(lambda: status.state == "down" and status.failures >= 1)  # then opens fail
            count = odom.count
            assert cli.main(["topics", "--json", "--duration", "1", *bus_args(config)]) == 0
            report = json.loads(capsys.readouterr().out)
            assert "base" not in report["devices"] and "base" in report["down"]
            assert "odom" not in report["topics"] and "battery" not in report["topics"]
            assert odom.count == count  # nothing published for a base that is gone: no stale odometry
            fw.replug()
            back = wait_for(lambda: [e for e, _ in events] == ["PUT", "DELETE", "PUT"], timeout=10.0)
            assert back, f"liveliness {[e for e, _ in events]}, base {status}"
            assert wait_for(lambda: odom.count > count + 5)
            assert status.state == "up" and status.opens >= 2
    print(f"base presence withdrawn {withdrawn * 1000:.0f} ms after the cable was pulled")
