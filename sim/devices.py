"""The ``sim`` backend's base, LiDAR and camera: the ``lira_hw.interfaces`` devices on one ``SimWorld``.

They run on the world's clock. The base has no watchdog thread: the world calls its ``watchdog()``
before every substep, so a base left without commands stops at the right sim time. A device built
by ``from_config`` without a ``world`` makes its own world from ``[sim]`` and closes it with itself.
"""

from __future__ import annotations

from typing import Any

from lira_hw.config import Config
from lira_hw.interfaces import Base, Camera, Frame, Lidar, Odometry, Scan, Twist
from sim.physics import SimWorld


class _OnWorld:
    """Keeps the world a device lives in, and whether the device owns (and so closes) it."""

    world: SimWorld
    _owns_world: bool = False

    def _adopt(self, world: SimWorld | None, config: Config | None) -> SimWorld:
        if world is None:
            if config is None:
                raise ValueError(f"{type(self).__name__} needs a world or a config to make one")
            world = SimWorld.from_config(config)
            self._owns_world = True
        self.world = world
        return world

    def _release_world(self) -> None:
        if self._owns_world:
            self.world.close()


class SimBase(_OnWorld, Base):
    """The simulated differential base: ``drive()`` sets the wheels' twist, odometry comes from the world."""

    def __init__(self, world: SimWorld, *, config: Config | None = None, **limits: Any) -> None:
        self._adopt(world, config)
        limits.setdefault("max_linear", self.world.robot.max_linear)
        limits.setdefault("max_angular", self.world.robot.max_angular)
        super().__init__(clock=self.world.clock, watchdog_thread=False, **limits)
        self.world.on_substep(self.watchdog)
        self.querying = False

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None, **kwargs: Any) -> SimBase:
        """A base with the limits and command timeout of ``[base]``, on ``world`` (or a new one)."""
        base = config["base"]
        limits = {k: base[k] for k in ("max_linear", "max_angular", "cmd_timeout")}
        return cls(world, config=config, **{**limits, **kwargs})  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def _drive(self, cmd: Twist) -> None:
        self.world.command = cmd

    def _odometry(self) -> Odometry:
        return self.world.odometry()

    def _indicate(self, querying: bool) -> None:
        self.querying = querying
        self.world.indicate(querying)


class SimLidar(_OnWorld, Lidar):
    """The simulated 2D LiDAR: ``read()`` is the scan of the world's current state."""

    def __init__(self, world: SimWorld, *, config: Config | None = None) -> None:
        self._adopt(world, config)
        super().__init__(clock=self.world.clock)

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> SimLidar:
        """The LiDAR on ``world`` (or on a new world of ``[sim]``)."""
        return cls(world, config=config)  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def _read(self, timeout: float | None) -> Scan:
        return self.world.scan()


class SimCamera(_OnWorld, Camera):
    """The simulated floor camera: ``read()`` is the mono8 image of the world's current state."""

    def __init__(self, world: SimWorld, *, config: Config | None = None) -> None:
        self._adopt(world, config)
        super().__init__(clock=self.world.clock)

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> SimCamera:
        """The camera on ``world`` (or on a new world of ``[sim]``)."""
        return cls(world, config=config)  # type: ignore[arg-type]

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        self._release_world()

    def _read(self, timeout: float | None) -> Frame:
        return self.world.image()
