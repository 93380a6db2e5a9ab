"""One contract for every device of every backend, as python-can runs one suite over every interface.

Each test runs for each backend (mock, sim, hw on the emulators over ptys) and each device kind it
concerns: open and close (idempotent, ``DeviceClosed`` afterwards), readings of the right type, the
base's clipping and NaN handling, its watchdog and its stop on close, and what a device whose link
is lost reports (DOWN and ``DeviceLost``; a gamepad reads as nothing held). The matrix of tests x
backends is printed at the end of the run.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import pygame
import pytest
from conftest import wait_for

from drivers.emulators.joystick import FakeJoystick
from drivers.emulators.microros_firmware import MicroRosFirmware
from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.rplidar_device import RPLidarEmulator
from lira_hw.backends import open_device
from lira_hw.config import Config
from lira_hw.errors import DeviceClosed, DeviceLost
from lira_hw.interfaces import Base, Camera, Device, DeviceState, Frame, Gamepad, GamepadState, Lidar, Scan

BACKENDS = ("mock", "sim", "hw")
KINDS = ("base", "lidar", "camera", "gamepad")
# the hw base once more, on the ROS 2 (micro-ROS) firmware that ROSbot 2R / 2 PRO ship: "ros2-base"
RIGS = [*((b, k) for b in BACKENDS for k in KINDS), ("ros2", "base")]


@dataclass
class Rig:
    """How to open one backend's device of one kind, pull its link, and see what reached it."""

    backend: str
    kind: str
    config: Config
    kwargs: dict[str, Any] = field(default_factory=dict)
    lose: Callable[[Device], None] = lambda device: None
    stopped: Callable[[Device], bool] = lambda device: True  # the device itself got the zero twist
    after_open: Callable[[Device], None] = lambda device: None

    def open(self, **overrides: Any) -> Device:
        device = open_device(self.backend, self.kind, self.config, **{**self.kwargs, **overrides})
        self.after_open(device)
        return device


def _video(path) -> str:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for i in range(30):
        writer.write(np.full((48, 64, 3), 4 * i, np.uint8))
    writer.release()
    return str(path)


def _end_of_stream(camera: Device) -> None:
    camera.loop = False  # type: ignore[attr-defined]


def _post(event_type: int, **fields: Any) -> None:
    pygame.event.post(pygame.event.Event(event_type, **fields))


@contextlib.contextmanager
def _rig(backend: str, kind: str, config: Config, tmp_path) -> Iterator[Rig]:
    if backend == "mock":
        if kind == "gamepad":
            yield Rig(backend, kind, config, lose=lambda pad: pad.disconnect())
        else:
            yield Rig(backend, kind, config, lose=lambda device: device.unplug(),
                      stopped=lambda base: base.last.is_zero())  # fmt: skip
    elif backend == "sim":
        sim = config.with_overrides({"sim.world": "forest", "sim.length": 10.0, "sim.lockstep": False})
        yield Rig(backend, kind, sim, lose=lambda device: device.world.close(),
                  stopped=lambda base: base.world.command.is_zero())  # fmt: skip
    elif backend == "ros2":
        with MicroRosFirmware(link=tmp_path / "ttyROSBOT") as fw:
            hw = config.with_overrides({"base.port": fw.port, "base.firmware": "micro-ros"})
            yield Rig(
                "hw", kind, hw,
                lose=lambda base: fw.unplug(),
                stopped=lambda base: wait_for(lambda: bool(fw.wheel_frames) and not any(fw.targets)),
                after_open=lambda base: base.wait_connected(10.0),
            )  # fmt: skip
    elif kind == "base":
        with RosbotFirmware(link=tmp_path / "ttyROSBOT") as fw:
            hw = config.with_overrides({"base.port": fw.port})
            yield Rig(
                backend, kind, hw,
                kwargs={"negotiate_retry": 0.3},
                lose=lambda base: fw.unplug(),
                stopped=lambda base: wait_for(lambda: bool(fw.twists) and fw.twists[-1][1:] == (0.0, 0.0)),
                after_open=lambda base: base.wait_connected(5.0),
            )  # fmt: skip
    elif kind == "lidar":
        with RPLidarEmulator(model="a2", scan_hz=25, link=tmp_path / "ttyRPLIDAR") as emu:
            hw = config.with_overrides({"lidar.port": emu.port, "lidar.timeout": 0.3})
            yield Rig(backend, kind, hw, lose=lambda lidar: emu.unplug())
    elif kind == "camera":
        hw = config.with_overrides({"camera.source": _video(tmp_path / "v.avi"), "camera.width": 64,
                                    "camera.height": 48})  # fmt: skip
        # A file that ends is the camera's lost link: it stops delivering, as an unplugged one does.
        yield Rig(
            backend, kind, hw, kwargs={"loop": True}, lose=lambda camera: setattr(camera, "loop", False)
        )
    else:
        yield Rig(
            backend, kind, config,
            kwargs={"joystick_factory": FakeJoystick},
            lose=lambda pad: _post(pygame.JOYDEVICEREMOVED, instance_id=FakeJoystick.instance_id),
            after_open=lambda pad: _post(pygame.JOYDEVICEADDED, device_index=0),
        )  # fmt: skip


@pytest.fixture(params=RIGS, ids=lambda p: f"{p[0]}-{p[1]}")
def rig(request, bus_config, tmp_path) -> Iterator[Rig]:
    """Every device kind of every backend."""
    backend, kind = request.param
    with _rig(backend, kind, bus_config, tmp_path) as r:
        yield r


@pytest.fixture(params=[r for r in RIGS if r[1] == "base"], ids=lambda p: f"{p[0]}-{p[1]}")
def base_rig(request, bus_config, tmp_path) -> Iterator[Rig]:
    """The base of every backend."""
    with _rig(*request.param, bus_config, tmp_path) as r:
        yield r


def _read(device: Device) -> Any:
    """One reading of whatever kind of device it is."""
    if isinstance(device, Base):
        return device.odometry()
    if isinstance(device, Lidar | Camera):
        return device.read(timeout=3.0)
    return device.read()  # type: ignore[attr-defined]


# -- lifecycle


def test_open_reads_then_close_is_idempotent(rig: Rig) -> None:
    device = rig.open()
    assert wait_for(lambda: device.state is DeviceState.UP)
    _read(device)
    device.close()
    device.close()
    assert device.closed and device.state is DeviceState.CLOSED
    with rig.open() as again:  # a context manager, and the device can be opened anew
        _read(again)
    assert again.closed


def test_every_call_after_close_raises_device_closed(rig: Rig) -> None:
    device = rig.open()
    device.close()
    with pytest.raises(DeviceClosed):
        _read(device)
    if isinstance(device, Base):
        for call in (lambda: device.drive(0.1, 0.0), device.battery, device.ranges, device.imu):
            with pytest.raises(DeviceClosed):
                call()
        device.stop()  # stop() on a closed base is allowed: it is what shutdown paths call


def test_readings_are_well_formed(rig: Rig) -> None:
    with rig.open() as device:
        assert wait_for(lambda: device.state is DeviceState.UP)
        first, second = _read(device), _read(device)
    if isinstance(device, Lidar):
        assert isinstance(first, Scan) and len(first.ranges) == len(first.angles) > 0
        assert np.all(np.isinf(first.ranges) | (first.ranges >= 0)) and second.stamp >= first.stamp
    elif isinstance(device, Camera):
        assert isinstance(first, Frame) and first.image.dtype == np.uint8 and first.image.ndim in (2, 3)
    elif isinstance(device, Gamepad):
        assert isinstance(first, GamepadState) and not first.deadman
    else:
        assert math.isfinite(first.x) and math.isfinite(first.yaw) and second.stamp >= first.stamp


# -- the base


def test_base_clips_to_its_limits_and_stops_on_nan(base_rig: Rig) -> None:
    with base_rig.open() as base:
        sent = base.drive(10.0, -100.0)
        assert (sent.linear, sent.angular) == (base.max_linear, -base.max_angular)
        assert base.drive(math.nan, math.inf).is_zero() and base.last_command.is_zero()
        assert base.drive(-0.05, 0.5) == base.last_command


def test_base_refuses_non_positive_limits(base_rig: Rig) -> None:
    for limits in ({"max_linear": 0.0}, {"max_angular": -1.0}, {"cmd_timeout": 0.0}):
        with pytest.raises(ValueError, match="must be > 0"):
            base_rig.open(**limits)


def test_base_watchdog_stops_it_when_commands_stop(base_rig: Rig) -> None:
    with base_rig.open(cmd_timeout=0.3) as base:
        base.drive(0.1, 0.2)
        assert not base.last_command.is_zero()
        assert wait_for(lambda: base.last_command.is_zero(), timeout=10.0)
        assert base_rig.stopped(base)


def test_base_is_stopped_on_close(base_rig: Rig) -> None:
    base = base_rig.open()
    base.drive(0.15, -0.3)
    base.close()
    assert base.last_command.is_zero() and base_rig.stopped(base)


# -- a lost link


def test_a_lost_device_says_so_and_still_closes(rig: Rig) -> None:
    device = rig.open()
    assert wait_for(lambda: device.state is DeviceState.UP)
    rig.lose(device)
    if isinstance(device, Gamepad):  # a pad that went away reads as nothing held, never a stuck input
        assert wait_for(lambda: _lost_or_released(device), timeout=10.0)
    else:
        assert wait_for(lambda: _raises_lost(device), timeout=10.0)
        assert device.state is DeviceState.DOWN and device.lost
        with pytest.raises(DeviceLost):
            _read(device)
        if isinstance(device, Base):
            with pytest.raises(DeviceLost):
                device.drive(0.1, 0.0)
    device.close()
    assert device.state is DeviceState.CLOSED
    with pytest.raises(DeviceClosed):
        _read(device)


def _raises_lost(device: Device) -> bool:
    try:
        _read(device)
    except DeviceLost:
        return True
    return False


def _lost_or_released(pad: Gamepad) -> bool:
    try:
        state = pad.read()
    except DeviceLost:
        return pad.state is DeviceState.DOWN
    return not state.connected and not state.deadman and state.linear == state.angular == 0.0
