"""The ``sim`` backend's devices: the ``lira_hw.interfaces`` devices on one ``SimWorld`` per robot.

Devices opened through the registry (``from_config`` without a ``world``) share one reference-counted
world per robot and config, as python-can's virtual bus shares a channel: the first one makes it, the
last one closes it, so a driver node on ``sim`` drives one robot, not four. A node that steps the world
itself (``SimNode``) takes the world with ``acquire_world(config, stepper=False)``; otherwise a stepper
thread advances it: one control period per base command in lockstep (each ``cmd_vel`` is a tick, as a
controller answering the clock would make it), else on the wall clock. The devices run on the world's
clock; the base has no watchdog thread: the world calls its ``watchdog()`` before every substep.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from lira_hw.config import Config
from lira_hw.errors import DeviceLost
from lira_hw.interfaces import Base, Camera, Frame, GamepadState, Lidar, Odometry, Scan, Twist
from sim.gamepad import TeacherGamepad
from sim.physics import SimWorld


@dataclass
class _Shared:
    """One world and who holds it."""

    world: SimWorld
    refs: int = 0
    commanded: threading.Event = field(default_factory=threading.Event)
    stop: threading.Event = field(default_factory=threading.Event)
    stepper: threading.Thread | None = None


_WORLDS: dict[tuple[str, str], _Shared] = {}
_WORLDS_LOCK = threading.Lock()


def _key(config: Config) -> tuple[str, str]:
    return config["robot"]["name"], config.to_toml()


def acquire_world(config: Config, *, stepper: bool = True) -> SimWorld:
    """The world of ``config``'s robot, made on first use; ``release_world`` it when done.

    With ``stepper=False`` the caller steps the world itself, and the stepper thread (if the world
    had one) stops.
    """
    with _WORLDS_LOCK:
        shared = _WORLDS.get(_key(config))
        if shared is None or shared.world.closed:
            shared = _WORLDS[_key(config)] = _Shared(SimWorld.from_config(config))
        shared.refs += 1
        if not stepper:
            _stop_stepper(shared)
        elif shared.stepper is None and not shared.stop.is_set():
            lockstep, period = bool(config["sim"]["lockstep"]), shared.world.period
            shared.stepper = threading.Thread(
                target=_step_loop, args=(shared, lockstep, period), name="sim-stepper", daemon=True
            )
            shared.stepper.start()
        return shared.world


def release_world(world: SimWorld) -> None:
    """Give back a world from ``acquire_world``; the last holder closes it."""
    with _WORLDS_LOCK:
        key = next((k for k, s in _WORLDS.items() if s.world is world), None)
        if key is None:
            return
        shared = _WORLDS[key]
        shared.refs -= 1
        if shared.refs > 0:
            return
        del _WORLDS[key]
    _stop_stepper(shared)
    world.close()


def _stop_stepper(shared: _Shared) -> None:
    shared.stop.set()
    shared.commanded.set()
    if shared.stepper is not None and shared.stepper is not threading.current_thread():
        shared.stepper.join(timeout=2.0)


def _step_loop(shared: _Shared, lockstep: bool, period: float) -> None:
    due = time.monotonic()
    while not shared.stop.is_set():
        if lockstep:
            shared.commanded.wait()
            shared.commanded.clear()
        else:
            due = max(due + period, time.monotonic() - period)
            shared.stop.wait(due - time.monotonic())
        if shared.stop.is_set() or shared.world.closed:
            return
        shared.world.step()


def _commanded(world: SimWorld) -> None:
    """A base command came: in lockstep the stepper steps one period for it."""
    with _WORLDS_LOCK:
        shared = next((s for s in _WORLDS.values() if s.world is world), None)
    if shared is not None:
        shared.commanded.set()


class _OnWorld:
    """Keeps the world a device lives in, and whether the device holds (and so releases) it."""

    world: SimWorld
    _holds_world: bool = False
    _period: float = 0.0
    _last_read = -1.0

    def _adopt(self, world: SimWorld | None, config: Config | None) -> SimWorld:
        if world is None:
            if config is None:
                raise ValueError(f"{type(self).__name__} needs a world or a config to make one")
            world = acquire_world(config)
            self._holds_world = True
            self._period = world.period  # a registry device waits for the next state, as a sensor would
        self.world = world
        return world

    def _release_world(self) -> None:
        if self._holds_world:
            release_world(self.world)

    def _live_world(self) -> SimWorld:
        """The world; once it is closed under the device, the device is DOWN (``DeviceLost``)."""
        if self.world.closed:
            self._lose("its sim world was closed")  # type: ignore[attr-defined]
            raise DeviceLost(f"{type(self).__name__}: its sim world was closed")
        return self.world

    def _await_state(self, timeout: float | None) -> SimWorld:
        """The world once it moved on from the last read (a new reading, as a real sensor delivers at
        its rate); at most ``timeout`` or one period later it reads the same state again."""
        world = self._live_world()
        wait = min(self._period, self._period if timeout is None else timeout)
        deadline = time.monotonic() + wait
        while world.clock() <= self._last_read and time.monotonic() < deadline and not world.closed:
            time.sleep(0.005)
        self._last_read = world.clock()
        return self._live_world()


class SimBase(_OnWorld, Base):
    """The simulated differential base: ``drive()`` sets the wheels' twist, odometry comes from the world."""

    def __init__(self, world: SimWorld, *, config: Config | None = None, **limits: Any) -> None:
        self._adopt(world, config)
        limits.setdefault("max_linear", self.world.robot.max_linear)
        limits.setdefault("max_angular", self.world.robot.max_angular)
        try:
            super().__init__(clock=self.world.clock, watchdog_thread=False, **limits)
        except Exception:  # bad limits: give the world back
            self._release_world()
            raise
        self.world.on_substep(self.watchdog)
        self.querying = False

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None, **kwargs: Any) -> SimBase:
        """A base with the limits and command timeout of ``[base]``, on ``world`` (or the robot's)."""
        base = config["base"]
        limits = {k: base[k] for k in ("max_linear", "max_angular", "cmd_timeout")}
        return cls(world, config=config, **{**limits, **kwargs})  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def drive(self, linear: float, angular: float) -> Twist:
        """As ``Base.drive``; on the robot's shared world in lockstep, each command is one tick."""
        cmd = super().drive(linear, angular)
        if self._holds_world:
            _commanded(self.world)
        return cmd

    def _drive(self, cmd: Twist) -> None:
        self._live_world().command = cmd

    def _odometry(self) -> Odometry:
        return self._live_world().odometry()

    def _indicate(self, querying: bool) -> None:
        self.querying = querying
        self._live_world().indicate(querying)


class SimLidar(_OnWorld, Lidar):
    """The simulated 2D LiDAR: ``read()`` is the scan of the world's state."""

    def __init__(self, world: SimWorld, *, config: Config | None = None) -> None:
        self._adopt(world, config)
        super().__init__(clock=self.world.clock)

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> SimLidar:
        """The LiDAR on ``world`` (or on the robot's world of ``[sim]``)."""
        return cls(world, config=config)  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def _read(self, timeout: float | None) -> Scan:
        return self._await_state(timeout).scan()


class SimCamera(_OnWorld, Camera):
    """The simulated floor camera: ``read()`` is the mono8 image of the world's state."""

    def __init__(self, world: SimWorld, *, config: Config | None = None) -> None:
        self._adopt(world, config)
        super().__init__(clock=self.world.clock)

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> SimCamera:
        """The camera on ``world`` (or on the robot's world of ``[sim]``)."""
        return cls(world, config=config)  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def _read(self, timeout: float | None) -> Frame:
        return self._await_state(timeout).image()


class SimTeacherGamepad(TeacherGamepad):
    """The scripted user as the sim backend's gamepad, watching the robot's shared world."""

    _shared_world: SimWorld | None = None

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> TeacherGamepad:
        """The teacher of ``[teacher]`` watching ``world`` (or the robot's world of ``[sim]``)."""
        if world is not None:
            return super().from_config(config, world=world)
        shared = acquire_world(config)
        try:
            pad = super().from_config(config, world=shared)
        except Exception:
            release_world(shared)
            raise
        pad._shared_world = shared  # type: ignore[attr-defined]
        return pad

    def _read(self) -> GamepadState:
        if self.world is not None and self.world.closed:
            self._lose("its sim world was closed")
            self._check_open()
        return super()._read()

    def _close(self) -> None:
        super()._close()
        if self._shared_world is not None:
            release_world(self._shared_world)
