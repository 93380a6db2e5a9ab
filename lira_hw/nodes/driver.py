"""The driver node (``lira-hw up``): the devices of one backend onto the bus and ``cmd_vel`` to the base.

One thread per enabled device reads it and publishes at its rate (lidar -> ``scan``; camera ->
``image/compressed`` and the small ``image`` policy view; gamepad -> ``joy``; base -> ``odom``,
``battery``, ``range/*``, ``imu``, ``tf``; the sensor mounts once on ``tf_static``). ``cmd_vel`` and
``leds`` go to the base, whose own watchdog stops it when commands stop; ``cmd_vel`` is taken from one
source at a time (``CommandSources``), so two controllers never fight. The supervisor here is the only
place that reopens a device: one that fails or says it is lost (``DeviceLost``) is closed, counted,
logged and reopened with exponential backoff while the others go on. A device holds its presence token
only while it is UP (a base still negotiating with its firmware is CONNECTING), and nothing is
published for a device that is not. On exit the base gets a zero twist and every device and the
session are closed. Its command line is ``lira_hw.commands.up``.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from lira_hw import bus, frames, msgs
from lira_hw.backends import device_class, open_device
from lira_hw.config import Config
from lira_hw.errors import DeviceClosed, DeviceError, DeviceLost, DriverNotAvailable
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import DEVICE_KINDS, Base, Camera, Device, DeviceState, Frame, Gamepad, Lidar, Twist
from lira_hw.nodes.command_source import CommandSources
from lira_hw.rates import TopicRates
from lira_hw.timing import Backoff, Deadline

LOG = logging.getLogger(__name__)

BACKOFF_MIN = 0.5  # first wait before reopening a failed device [s]
BACKOFF_MAX = 5.0  # longest wait between reopen attempts [s]
SHUTDOWN_BUDGET = 0.6  # how long close() waits for device threads before closing under them [s]
RANGE_TOPICS = ("range/fl", "range/fr", "range/rl", "range/rr")

# What each device kind publishes.
TOPICS_OF: dict[str, tuple[str, ...]] = {
    "lidar": ("scan",),
    "camera": ("image/compressed", "image"),
    "gamepad": ("joy",),
    "base": ("odom", "tf", "battery", "imu", *RANGE_TOPICS),
}


@dataclasses.dataclass
class DeviceStatus:
    """What a device thread is doing, for the status table and the tests."""

    state: DeviceState = DeviceState.OPENING
    opens: int = 0
    readings: int = 0
    failures: int = 0
    last_error: str = ""


class DriverNode:
    """The devices of ``backend`` on ``session``. Use it with ``with``; ``close()`` leaves the base stopped.

    ``kinds`` limits the node to some device kinds (default: every kind whose ``<kind>.enabled`` is set).
    """

    def __init__(
        self, config: Config, backend: str, session: bus.Session, *, kinds: tuple[str, ...] | None = None
    ) -> None:
        self.config = config
        self.backend = backend
        self.session = session
        self.kinds = tuple(k for k in DEVICE_KINDS if config[k]["enabled"]) if kinds is None else kinds
        for kind in self.kinds:
            device_class(backend, kind)  # a missing driver or extra fails now, with its name
        if "camera" in self.kinds:
            _require_opencv()
        self.published = TopicRates()
        self.status = {kind: DeviceStatus() for kind in self.kinds}
        self.devices: dict[str, Device] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()  # a command for the base came, or the node stops
        self._lock = threading.Lock()
        self._pending_cmd: tuple[Twist, float] | None = None
        self._pending_leds: bool | None = None
        self._presence: dict[str, bus.Presence] = {}
        self._publishers = {
            topic: session.publisher(topic) for kind in self.kinds for topic in TOPICS_OF[kind]
        }
        self._static = session.publisher("tf_static")  # latched: late subscribers get it too
        self._static.put(frames.static_transforms(config, time.time()))
        self.commands = CommandSources(config["base"]["cmd_timeout"], session.source_name)
        if "base" in self.kinds:  # a real (or stand-in) base obeys no process on simulated time
            wall = backend != "sim"
            session.subscribe("cmd_vel", self._on_cmd_vel, wall_clock_only=wall, with_source=True, also=True)
            session.subscribe("leds", self._on_leds, wall_clock_only=wall)
        self._threads = [
            threading.Thread(target=self._supervise, args=(kind,), name=f"driver-{kind}", daemon=True)
            for kind in self.kinds
        ]
        for thread in self._threads:
            thread.start()

    # -- bus callbacks (zenoh threads: store and wake, nothing more)

    def _on_cmd_vel(self, msg: Any, source: str) -> None:
        now = time.monotonic()
        if not self.commands.accept(source, now):
            return
        with self._lock:
            self._pending_cmd = (msgs.msg_to_twist(msg), now)
        self._wake.set()

    def _on_leds(self, msg: Any) -> None:
        with self._lock:
            self._pending_leds = bool(msg.data)
        self._wake.set()

    # -- device threads

    def _supervise(self, kind: str) -> None:
        """Open, serve and reopen one device until the node stops."""
        status = self.status[kind]
        backoff = Backoff(BACKOFF_MIN, BACKOFF_MAX)
        while not self._stop.is_set():
            readings = status.readings
            try:
                device = open_device(self.backend, kind, self.config)
            except Exception as exc:  # DeviceError/OSError expected; anything else is a driver bug
                if not isinstance(exc, DeviceError | OSError):
                    LOG.exception("opening the %s raised", kind)
                self._failed(kind, "open", exc, backoff.wait)
            else:
                status.opens += 1
                with self._lock:
                    self.devices[kind] = device
                self._show(kind, device.state)
                try:
                    self._serve(kind, device)
                except Exception as exc:  # DeviceError/OSError expected; anything else is a driver bug
                    if isinstance(exc, DeviceClosed):
                        exc = DeviceError("closed under the node")
                    elif not isinstance(exc, DeviceError | OSError):
                        LOG.exception("serving the %s raised", kind)
                    if status.readings > readings:  # it worked for a while: start the backoff over
                        backoff.reset()
                    if not self._stop.is_set():
                        self._failed(kind, "read", exc, backoff.wait)
                finally:
                    self._show(kind, DeviceState.DOWN)
                    self._close_device(kind, device)
            if self._stop.wait(backoff.next()):
                break
        status.state = DeviceState.CLOSED

    def _show(self, kind: str, state: DeviceState) -> None:
        """Record a device's state; it holds its presence token exactly while it is UP."""
        self.status[kind].state = state
        token = self._presence.get(kind)
        if state is DeviceState.UP and token is None:
            self._presence[kind] = self.session.presence(kind)
        elif state is not DeviceState.UP and token is not None:
            del self._presence[kind]
            token.withdraw()

    def _failed(self, kind: str, what: str, exc: BaseException, retry_in: float) -> None:
        status = self.status[kind]
        status.state = DeviceState.DOWN
        status.failures += 1
        status.last_error = f"{type(exc).__name__}: {exc}"
        LOG.warning(
            "%s %s failed (%d so far): %s; reopening in %.1f s",
            kind,
            what,
            status.failures,
            status.last_error,
            retry_in,
        )

    def _close_device(self, kind: str, device: Device) -> None:
        with self._lock:
            if self.devices.get(kind) is device:
                del self.devices[kind]
        try:
            device.close()
        except Exception as exc:
            LOG.warning("closing the %s failed: %s", kind, exc)

    def _serve(self, kind: str, device: Device) -> None:
        """Read the device and publish until the node stops; a device error propagates."""
        serve: Callable[[Any], Iterator[None]] = {
            "lidar": self._serve_lidar,
            "camera": self._serve_camera,
            "gamepad": self._serve_gamepad,
            "base": self._serve_base,
        }[kind]
        for _ in serve(device):
            state = device.state
            if state is DeviceState.DOWN:
                raise DeviceLost(device.lost)
            self._show(kind, state)
            self.status[kind].readings += state is DeviceState.UP

    def _put(self, topic: str, msg: Any) -> None:
        self._publishers[topic].put(msg)
        self.published.tick(topic)

    def _read_timeout(self, rate: float) -> float:
        return max(1.0, 3.0 / rate)

    def _serve_lidar(self, lidar: Lidar) -> Iterator[None]:
        while not self._stop.is_set():
            scan = lidar.read(timeout=self._read_timeout(10.0))
            self._put("scan", msgs.scan_to_msg(scan))
            yield

    def _serve_camera(self, camera: Camera) -> Iterator[None]:
        from lira_hw import jpeg  # OpenCV: checked at start by _require_opencv

        cam = self.config["camera"]
        size = self.config["observation"]["image_size"]
        while not self._stop.is_set():
            frame = camera.read(timeout=self._read_timeout(cam["rate"]))
            self._put("image/compressed", msgs.frame_to_compressed(frame, cam["jpeg_quality"]))
            view = Frame(frame.stamp, jpeg.policy_view(frame.image, size), frame.frame_id)
            self._put("image", msgs.frame_to_image(view))
            yield

    def _serve_gamepad(self, pad: Gamepad) -> Iterator[None]:
        gp = self.config["gamepad"]
        profile = dataclasses.replace(get_profile(gp["profile"]), deadzone=gp["deadzone"])
        for _ in self._ticks(1.0 / gp["rate"]):
            state = pad.read()
            axes, buttons = state.axes, state.buttons
            if state.connected and not (axes or buttons):
                axes, buttons = profile.encode(state)  # a pad that only knows names (mock, teacher)
            self._put("joy", msgs.joy_to_msg(state.stamp, axes, buttons))
            yield

    def _serve_base(self, base: Base) -> Iterator[None]:
        with self._lock:  # a command that came while the base was down is stale now
            self._pending_cmd = None
        period = 1.0 / self.config["base"]["rate"]
        due = time.monotonic()
        while not self._stop.is_set():
            self._apply_commands(base)
            now = time.monotonic()
            if now >= due:
                if base.state is DeviceState.UP:  # nothing while it still negotiates: no stale values
                    self._publish_base(base)
                due = max(due + period, now)
                yield
            self._wake.wait(max(0.0, due - time.monotonic()))  # a command or stop() wakes it early
            self._wake.clear()
        base.stop()
        LOG.info("base stopped: last command %s", base.last_command)
        if base.state is DeviceState.UP:
            self._publish_base(base)  # the final state: a zero twist where the base reports its command

    def _apply_commands(self, base: Base) -> None:
        with self._lock:
            cmd, leds = self._pending_cmd, self._pending_leds
            self._pending_cmd = self._pending_leds = None
        if cmd is not None and time.monotonic() - cmd[1] < base.cmd_timeout:
            base.drive(cmd[0].linear, cmd[0].angular)
        if leds is not None:
            base.indicate(leds)

    def _publish_base(self, base: Base) -> None:
        odom = base.odometry()
        self._put("odom", msgs.odometry_to_msg(odom))
        self._put("tf", msgs.odometry_to_tf(odom))
        volts = base.battery()
        if volts is not None:
            self._put("battery", msgs.battery_to_msg(odom.stamp, volts))
        imu = base.imu()
        if imu is not None:
            self._put("imu", msgs.imu_to_msg(imu))
        for reading in base.ranges():  # frame "range_fl" or "fl" -> topic range/fl
            topic = "range/" + reading.frame_id.rsplit("_", 1)[-1]
            if topic in RANGE_TOPICS:
                self._put(topic, msgs.range_to_msg(reading))

    def _ticks(self, period: float) -> Iterator[None]:
        """Yield every ``period`` s until the node stops."""
        due = time.monotonic()
        while not self._stop.is_set():
            yield
            due = max(due + period, time.monotonic())
            self._stop.wait(due - time.monotonic())

    # -- lifecycle

    @property
    def threads(self) -> dict[str, threading.Thread]:
        """Each device kind's thread: alive until the node stops."""
        return dict(zip(self.kinds, self._threads, strict=True))

    def stop(self) -> None:
        """Ask every device thread to finish (non-blocking)."""
        self._stop.set()
        self._wake.set()

    def close(self) -> None:
        """Stop the base, close every device, within about ``SHUTDOWN_BUDGET`` s."""
        self.stop()
        deadline = Deadline(SHUTDOWN_BUDGET)
        for thread in self._threads:
            thread.join(deadline.left())
        with self._lock:
            leftover = list(self.devices.items())
        for kind, device in leftover:  # a thread stuck in a read: close the device under it
            LOG.warning("%s thread did not finish in time; closing the device under it", kind)
            self._close_device(kind, device)

    def __enter__(self) -> DriverNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _require_opencv() -> None:
    try:
        importlib.import_module("cv2")
    except ImportError:
        raise DriverNotAvailable(
            "the camera's JPEG stream needs OpenCV; install it with: pip install 'lira-hw[hw]'"
        ) from None
