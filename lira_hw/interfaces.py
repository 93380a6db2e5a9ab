"""Device interfaces: one abstract class per device kind, and the values they exchange.

In the style of python-can's ``BusABC``: the public methods here own validation, stamping, limits,
the watchdog and the close logic; a backend implements only the private ``_open``/``_close``/``_read``
(or ``_drive``) methods that touch its device. Units and frames follow REP 103/105.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar, Self

import numpy as np

from lira_hw.errors import DeviceClosed, DeviceError, DeviceLost

LOG = logging.getLogger(__name__)
Clock = Callable[[], float]


def wall_clock() -> float:
    """Seconds since the epoch: the stamp of a message from real hardware."""
    return time.time()


# ---------------------------------------------------------------------------------------------
# Values


@dataclass(frozen=True)
class Twist:
    """A velocity command for a differential base: linear x [m/s], angular z [rad/s]."""

    linear: float = 0.0
    angular: float = 0.0

    def is_zero(self) -> bool:
        """True when the command asks the base to stand still."""
        return self.linear == 0.0 and self.angular == 0.0


@dataclass(frozen=True)
class Scan:
    """One LiDAR revolution: ranges [m] at evenly spaced angles [rad]; a miss is ``inf``."""

    stamp: float
    angle_min: float
    angle_increment: float
    ranges: np.ndarray
    intensities: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    range_min: float = 0.15
    range_max: float = 12.0
    scan_time: float = 0.1
    frame_id: str = "laser"

    @property
    def angles(self) -> np.ndarray:
        """The angle of every beam [rad], counter-clockwise from straight ahead."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


@dataclass(frozen=True)
class Frame:
    """One camera image: HxW (mono8) or HxWx3 (rgb8) uint8.

    ``jpeg`` is the camera's own JPEG of the image when it delivers MJPEG: published as it came, so
    ``image`` may then be just the grayscale decode the policy view needs.
    """

    stamp: float
    image: np.ndarray
    frame_id: str = "camera"
    jpeg: bytes | None = None

    @property
    def encoding(self) -> str:
        """The ROS ``sensor_msgs/Image`` encoding of this image."""
        return "mono8" if self.image.ndim == 2 else "rgb8"


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry in the ``odom`` frame: pose (x, y [m], yaw [rad]) and body velocity."""

    stamp: float
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    linear: float = 0.0
    angular: float = 0.0
    frame_id: str = "odom"
    child_frame_id: str = "base_link"


@dataclass(frozen=True)
class Range:
    """One distance sensor reading (the ROSbot's four infrared sensors)."""

    stamp: float
    frame_id: str
    range: float
    min_range: float = 0.01
    max_range: float = 0.9
    field_of_view: float = 0.26


@dataclass(frozen=True)
class Imu:
    """Orientation as a quaternion (x, y, z, w), angular velocity [rad/s], acceleration [m/s^2]."""

    stamp: float
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    linear_acceleration: tuple[float, float, float] = (0.0, 0.0, 9.81)
    frame_id: str = "imu"


@dataclass(frozen=True)
class GamepadState:
    """What a person is doing with the gamepad, by name; raw axes and buttons as the driver saw them.

    ``linear`` and ``angular`` are stick deflections in [-1, 1] (forward and left are positive).
    ``deadman`` is the blue button (corrections), ``long_term`` the green one (keep the expert that
    matches me). A disconnected pad reads as nothing held.
    """

    stamp: float
    linear: float = 0.0
    angular: float = 0.0
    deadman: bool = False
    long_term: bool = False
    connected: bool = True
    axes: tuple[float, ...] = ()
    buttons: tuple[int, ...] = ()

    @property
    def active(self) -> bool:
        """True when the person is in control: the deadman is held and the stick is moved."""
        return self.connected and self.deadman and (self.linear != 0.0 or self.angular != 0.0)


# ---------------------------------------------------------------------------------------------
# Devices


class DeviceState(StrEnum):
    """Where a device is: what ``Device.state`` says and the driver node's status table shows."""

    OPENING = "opening"  # being opened (the supervisor's state before a device exists)
    CONNECTING = "connecting"  # open, but the device has not answered yet (a firmware handshake)
    UP = "up"  # open and delivering
    DOWN = "down"  # the link went away: every call raises ``DeviceLost``; close it and open it again
    CLOSED = "closed"


class Device(ABC):
    """Lifecycle shared by every device: open on construction, idempotent ``close()``, ``with``.

    Backends must implement ``_open`` and ``_close``; they may override ``_make_safe`` (before close)
    and ``_link_state`` (CONNECTING until the device answers), and call ``_lose(reason)`` when the
    link goes away. A lost device never reopens itself: whoever owns it closes it and opens a new one
    (the driver node's supervisor, with backoff), so there is one reconnect path.
    """

    kind: ClassVar[str] = "device"
    _closed: bool = True  # flipped only once the backend opened, so a failed open needs no close
    _lost: str = ""  # why the link went away

    def __init__(self, *, clock: Clock = wall_clock) -> None:
        self.clock = clock
        self._lock = threading.RLock()
        self._open()
        self._closed = False

    @property
    def closed(self) -> bool:
        """True once ``close()`` was called."""
        return self._closed

    @property
    def lost(self) -> str:
        """Why the link went away ("" while it is there)."""
        return self._lost

    @property
    def state(self) -> DeviceState:
        """CONNECTING, UP, DOWN (the link is lost) or CLOSED."""
        if self._closed:
            return DeviceState.CLOSED
        if self._lost:
            return DeviceState.DOWN
        return self._link_state()

    def close(self) -> None:
        """Leave the device safe (where it can still be reached) and release it; again does nothing."""
        with self._lock:
            if self._closed:
                return
            try:
                if not self._lost:
                    self._make_safe()
            except DeviceError as exc:  # lost while closing: nothing more to reach
                LOG.warning("%s: %s while making it safe", type(self).__name__, exc)
            finally:
                self._closed = True
                self._close()

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceClosed(f"{type(self).__name__} is closed")
        if self._lost:
            raise DeviceLost(self._lost)

    def _ended(self) -> bool:
        """True once the device is closed or lost: a reader waiting for it should stop waiting."""
        return self._closed or bool(self._lost)

    def _lose(self, reason: str) -> None:
        """The link went away: from now on every call raises ``DeviceLost(reason)``."""
        if not self._lost and not self._closed:
            LOG.warning("%s lost: %s", type(self).__name__, reason)
            self._lost = reason
            self._on_lost()

    def _on_lost(self) -> None:
        """Wake whoever waits for a reading, so it sees the loss at once."""

    def _link_state(self) -> DeviceState:
        """UP, or CONNECTING while an open device has not answered yet."""
        return DeviceState.UP

    def _make_safe(self) -> None:
        """Put the hardware in a safe state before closing (zero twist, motor off)."""

    @abstractmethod
    def _open(self) -> None:
        """Open the device; raise ``DeviceError`` (or a subclass) when it is not there."""

    @abstractmethod
    def _close(self) -> None:
        """Release the device."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Lidar(Device):
    """A 2D laser scanner. Backends implement ``_read(timeout) -> Scan``."""

    kind = "lidar"

    def read(self, timeout: float | None = None) -> Scan:
        """The next full revolution; raises ``DeviceTimeout`` when none came in ``timeout`` s."""
        self._check_open()
        return self._read(timeout)

    @abstractmethod
    def _read(self, timeout: float | None) -> Scan: ...


class Camera(Device):
    """A camera. Backends implement ``_read(timeout) -> Frame``."""

    kind = "camera"

    def read(self, timeout: float | None = None) -> Frame:
        """The next frame; raises ``DeviceTimeout`` when none came in ``timeout`` s."""
        self._check_open()
        return self._read(timeout)

    @abstractmethod
    def _read(self, timeout: float | None) -> Frame: ...


class Base(Device):
    """A differential-drive base with its own command watchdog.

    ``drive()`` clips to the limits and remembers when it was called; when no command came for
    ``cmd_timeout`` seconds the base stops by itself (a thread on the wall clock, or ``watchdog()``
    called by whoever owns a simulated clock). Backends implement ``_drive``, ``_odometry`` and
    may override ``_battery``, ``_ranges``, ``_imu`` and ``_indicate``.
    """

    kind = "base"

    def __init__(
        self,
        *,
        max_linear: float = 0.20,
        max_angular: float = math.radians(210.0),
        cmd_timeout: float = 0.5,
        clock: Clock = wall_clock,
        watchdog_thread: bool = True,
    ) -> None:
        for name, value in (
            ("max_linear", max_linear),
            ("max_angular", max_angular),
            ("cmd_timeout", cmd_timeout),
        ):
            if not value > 0:  # NaN too: a base without a limit or a watchdog is refused
                raise ValueError(f"{type(self).__name__}: {name} must be > 0, got {value!r}")
        self.max_linear = float(max_linear)
        self.max_angular = float(max_angular)
        self.cmd_timeout = float(cmd_timeout)
        self.last_command = Twist()
        self._last_command_time = -math.inf
        self._moving = False
        self._stop_event = threading.Event()
        super().__init__(clock=clock)
        self._watchdog: threading.Thread | None = None
        if watchdog_thread:
            self._watchdog = threading.Thread(
                target=self._watchdog_loop, name=f"{type(self).__name__}-watchdog", daemon=True
            )
            self._watchdog.start()

    def drive(self, linear: float, angular: float) -> Twist:
        """Command a velocity, clipped to the limits; returns what was actually sent."""
        self._check_open()
        cmd = Twist(
            float(np.clip(linear, -self.max_linear, self.max_linear)) if math.isfinite(linear) else 0.0,
            float(np.clip(angular, -self.max_angular, self.max_angular)) if math.isfinite(angular) else 0.0,
        )
        with self._lock:
            self._drive(cmd)
            self.last_command = cmd
            self._last_command_time = self.clock()
            self._moving = not cmd.is_zero()
        return cmd

    def stop(self) -> None:
        """Command zero velocity now (a lost base cannot be reached: its firmware watchdog stops it)."""
        with self._lock:
            if not self._closed and not self._lost:
                self._drive(Twist())
                self.last_command = Twist()
                self._moving = False

    def watchdog(self) -> bool:
        """Stop the base if the last command is older than ``cmd_timeout``; True when it stopped it."""
        with self._lock:
            if self._moving and self.clock() - self._last_command_time > self.cmd_timeout:
                self.stop()
                return True
        return False

    def odometry(self) -> Odometry:
        """The latest wheel odometry."""
        self._check_open()
        return self._odometry()

    def battery(self) -> float | None:
        """Battery voltage [V], or None where the base does not report it."""
        self._check_open()
        return self._battery()

    def ranges(self) -> list[Range]:
        """The latest readings of the base's distance sensors (none on most bases)."""
        self._check_open()
        return self._ranges()

    def imu(self) -> Imu | None:
        """The latest IMU reading, or None where the base has none."""
        self._check_open()
        return self._imu()

    def indicate(self, querying: bool) -> None:
        """Show on the robot (LEDs where it has them) that it is asking the human."""
        self._check_open()
        self._indicate(querying)

    def close(self) -> None:
        """Stop the base (where it can still be reached), end its watchdog and release it."""
        self._stop_event.set()
        super().close()

    def _make_safe(self) -> None:
        self.stop()

    def _watchdog_loop(self) -> None:
        period = min(0.05, self.cmd_timeout / 5)
        while not self._stop_event.wait(period):
            try:
                self.watchdog()
            except Exception:
                continue

    @abstractmethod
    def _drive(self, cmd: Twist) -> None: ...

    @abstractmethod
    def _odometry(self) -> Odometry: ...

    def _battery(self) -> float | None:
        return None

    def _ranges(self) -> list[Range]:
        return []

    def _imu(self) -> Imu | None:
        return None

    def _indicate(self, querying: bool) -> None:
        return None


class Gamepad(Device):
    """A gamepad. Backends implement ``_read() -> GamepadState`` (the latest state, never blocking)."""

    kind = "gamepad"

    def read(self) -> GamepadState:
        """The current state; a disconnected pad reads as nothing held."""
        self._check_open()
        return self._read()

    @abstractmethod
    def _read(self) -> GamepadState: ...


DEVICE_KINDS: tuple[str, ...] = ("base", "lidar", "camera", "gamepad")
