"""The ``mock`` backend: devices that record what they were told and can be driven by a test.

In the spirit of gpiozero's ``MockPin``: ``MockBase.commands`` keeps every timestamped command,
``MockLidar.feed()`` and ``MockCamera.feed()`` queue readings, ``MockGamepad.press("deadman")`` and
``move(linear, angular)`` set what a person would do, and ``unplug()`` pulls any device's cable (it is
DOWN and every call raises ``DeviceLost``, as a real one whose port vanished). With nothing fed, the
lidar and camera make a plausible synthetic reading at their rate so that ``lira-hw up --backend mock``
shows live data, at the cost of the real devices' path.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np

from lira_hw.config import Config
from lira_hw.errors import DeviceTimeout
from lira_hw.geometry import unicycle, wrap_angle
from lira_hw.interfaces import (
    Base,
    Camera,
    Clock,
    Frame,
    Gamepad,
    GamepadState,
    Lidar,
    Odometry,
    Scan,
    Twist,
    wall_clock,
)


class _Pluggable:
    """``unplug()`` for a mock device: the link is gone until the device is opened anew."""

    def unplug(self) -> None:
        """Pull the cable."""
        self._lose("unplugged")  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Command:
    """One command the mock base received, with the time it arrived."""

    time: float
    twist: Twist


class MockBase(_Pluggable, Base):
    """A base that integrates its commands into odometry and keeps every command it got."""

    def __init__(self, *, battery_voltage: float = 12.1, **kwargs: object) -> None:
        self.commands: list[Command] = []
        self.indications: list[bool] = []
        self.battery_voltage = battery_voltage
        self._pose = Odometry(stamp=0.0)
        self._pose_time: float | None = None
        self.opened = False
        super().__init__(**kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_config(cls, config: Config, **kwargs: object) -> MockBase:
        """A mock base with the limits and timeout the config gives the real one."""
        base = config["base"]
        limits = {k: base[k] for k in ("max_linear", "max_angular", "cmd_timeout")}
        return cls(**{**limits, **kwargs})

    def _open(self) -> None:
        self.opened = True

    def _close(self) -> None:
        self.opened = False

    def _drive(self, cmd: Twist) -> None:
        self._integrate()
        self.commands.append(Command(self.clock(), cmd))

    def _integrate(self) -> None:
        now = self.clock()
        if self._pose_time is not None:
            dt = now - self._pose_time
            p, cmd = self._pose, self.commands[-1].twist if self.commands else Twist()
            x, y, yaw = unicycle(p.x, p.y, p.yaw, cmd.linear, cmd.angular, dt)
            self._pose = Odometry(now, x, y, wrap_angle(yaw), cmd.linear, cmd.angular)
        self._pose_time = now

    def _odometry(self) -> Odometry:
        with self._lock:
            self._integrate()
            return replace(self._pose, stamp=self.clock())

    def _battery(self) -> float | None:
        return self.battery_voltage

    def _indicate(self, querying: bool) -> None:
        self.indications.append(querying)

    @property
    def last(self) -> Twist:
        """The last command the base received (zero if none)."""
        return self.commands[-1].twist if self.commands else Twist()


class _FedDevice:
    """A queue of readings fed by a test, or a synthetic reading every ``period`` s when empty."""

    def __init__(self, period: float, synthetic: bool) -> None:
        self._queue: queue.Queue = queue.Queue()
        self._period = period
        self._synthetic = synthetic
        self._next = time.monotonic()
        self.reads = 0

    def take(self, timeout: float | None, make: Callable[[], object]) -> object:
        try:
            item = self._queue.get(timeout=0 if self._synthetic else timeout)
        except queue.Empty:
            if not self._synthetic:
                raise DeviceTimeout(f"no reading fed within {timeout} s") from None
            self._next += self._period
            delay = self._next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                self._next = time.monotonic()
            item = make()
        self.reads += 1
        return item


class MockLidar(_Pluggable, Lidar):
    """A lidar that returns fed scans, or a slowly changing synthetic room at ``rate`` Hz."""

    def __init__(
        self, *, beams: int = 360, rate: float = 10.0, synthetic: bool = True, clock: Clock = wall_clock
    ) -> None:
        self.beams = beams
        self._feed = _FedDevice(1.0 / rate, synthetic)
        super().__init__(clock=clock)

    def feed(self, scan: Scan) -> None:
        """Queue a scan for the next ``read()``."""
        self._feed._queue.put(scan)

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _read(self, timeout: float | None) -> Scan:
        return self._feed.take(timeout, self._synthetic_scan)  # type: ignore[return-value]

    def _synthetic_scan(self) -> Scan:
        t = self.clock()
        angles = np.linspace(-math.pi, math.pi, self.beams, endpoint=False)
        ranges = (2.0 + 0.5 * np.cos(angles * 2 + 0.3 * t)).astype(np.float32)
        return Scan(t, -math.pi, 2 * math.pi / self.beams, ranges, np.full(self.beams, 47.0, np.float32))


def synthetic_frames(width: int, height: int, count: int, seed: int = 0) -> Iterator[np.ndarray]:
    """``count`` rgb8 frames of a textured scene panning sideways, as detailed as a camera's view, one
    at a time.

    The texture keeps a JPEG of it about as large as a USB camera's (some 55 kB at 640x480, quality
    85), so decoding and sending it costs what a real frame does.
    """
    rng = np.random.default_rng(seed)
    texture = rng.normal(0.0, 40.0, (height, width)).astype(np.float32)
    texture = (texture + np.roll(texture, 1, 0) + np.roll(texture, 1, 1)) / 3  # a little grain
    shade = np.linspace(0.6, 1.0, height, dtype=np.float32)[:, None]
    for k in range(count):
        shift = k * width // count
        x = (np.arange(width) + shift) % width
        lum = (60 + 140 * np.abs(np.sin(np.pi * x / width)))[None, :] * shade + np.roll(texture, -shift, 1)
        rgb = np.stack([lum * 0.9, lum, lum * 1.1 + 10], axis=-1)
        yield np.clip(rgb, 0, 255).astype(np.uint8)


class MockCamera(_Pluggable, Camera):
    """A camera that returns fed frames, or a USB camera's MJPEG of a panning scene at ``rate`` Hz.

    The synthetic frames are encoded once at open (``cycle`` of them, then repeated) and carry their
    JPEG with its grey decode, as the real camera's do: nothing is made or encoded per frame, so the
    mock costs what the real path costs. Needs OpenCV for them (the ``hw`` extra).
    """

    def __init__(
        self,
        *,
        width: int = 640,
        height: int = 480,
        rate: float = 30.0,
        synthetic: bool = True,
        cycle: int = 24,
        clock: Clock = wall_clock,
    ) -> None:
        self.size = (height, width)
        self.cycle = cycle
        self._feed = _FedDevice(1.0 / rate, synthetic)
        self._frames: list[Frame] = []
        super().__init__(clock=clock)

    @classmethod
    def from_config(cls, config: Config, **kwargs: object) -> MockCamera:
        """A mock camera of the configured size and rate."""
        cam = config["camera"]
        return cls(**{"width": cam["width"], "height": cam["height"], "rate": cam["rate"], **kwargs})

    def feed(self, frame: Frame) -> None:
        """Queue a frame for the next ``read()``."""
        self._feed._queue.put(frame)

    def _open(self) -> None:
        if self._feed._synthetic:
            from lira_hw import jpeg

            h, w = self.size
            self._frames = [jpeg.gray_frame(0.0, jpeg.encode(f)) for f in synthetic_frames(w, h, self.cycle)]

    def _close(self) -> None:
        pass

    def _read(self, timeout: float | None) -> Frame:
        return self._feed.take(timeout, self._synthetic_frame)  # type: ignore[return-value]

    def _synthetic_frame(self) -> Frame:
        return replace(self._frames[self._feed.reads % len(self._frames)], stamp=self.clock())


class MockGamepad(_Pluggable, Gamepad):
    """A gamepad a test can drive: ``press("deadman")``, ``move(0.5, 0.0)``, ``disconnect()``."""

    _NAMES = ("deadman", "long_term")

    def __init__(self, *, clock: Clock = wall_clock) -> None:
        self._state = GamepadState(stamp=0.0)
        self._state_lock = threading.Lock()
        super().__init__(clock=clock)

    def _set(self, **changes: object) -> None:
        with self._state_lock:
            self._state = replace(self._state, **changes)  # type: ignore[arg-type]

    def press(self, name: str) -> None:
        """Hold a named button ("deadman" = blue, "long_term" = green)."""
        self._check_name(name)
        self._set(**{name: True})

    def release(self, name: str) -> None:
        """Let go of a named button."""
        self._check_name(name)
        self._set(**{name: False})

    def move(self, linear: float, angular: float) -> None:
        """Deflect the stick: forward/left positive, each in [-1, 1]."""
        self._set(linear=float(np.clip(linear, -1, 1)), angular=float(np.clip(angular, -1, 1)))

    def disconnect(self) -> None:
        """Unplug the pad: it reads as nothing held until ``connect()``."""
        self._set(connected=False)

    def connect(self) -> None:
        """Plug the pad back in."""
        self._set(connected=True)

    def _check_name(self, name: str) -> None:
        if name not in self._NAMES:
            raise ValueError(f"unknown button {name!r}; known: {', '.join(self._NAMES)}")

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _read(self) -> GamepadState:
        with self._state_lock:
            state = self._state
        if not state.connected:
            return GamepadState(stamp=self.clock(), connected=False)
        return replace(state, stamp=self.clock())
