"""What a node process costs under its devices' load: CPU time over wall time, and resident memory.

The rig puts the real devices' stand-ins where the real drivers look for them: the ROSbot firmware
and the RPLiDAR (10 Hz) emulators on ptys, and a generated 640x480 MJPEG video that OpenCV reads as
the camera's raw JPEG packets (the camera's narrowest seam). The gamepad is pygame's with no pad
plugged in. A node runs as its own ``lira-hw`` process on a private bus, optionally from another
checkout (``source``: the same measurement of an older version, on the same machine in the same
run); its CPU is its process's user + system time over the wall time of the window, after a warm-up.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from lira_hw import bus
from lira_hw.config import Config
from lira_hw.rates import TopicRates

ROOT = Path(__file__).resolve().parents[1]

# What each device publishes, to check its load is really there.
DEVICE_TOPICS = {"camera": "image/compressed", "lidar": "scan", "base": "odom", "gamepad": "joy"}


@dataclass
class Load:
    """One node's measured window: % of one core, resident MB, and the rate of the topics it served."""

    cpu_percent: float
    rss_mb: float
    rates: dict[str, float] = field(default_factory=dict)


class Rig:
    """Emulated base and lidar on ptys, an MJPEG video for the camera, a private bus: ``with Rig(...)``."""

    def __init__(self, config: Config, *, frames: int = 60) -> None:
        self._stack = contextlib.ExitStack()
        self._frames = frames
        self.port = bus.free_port()
        self.robot = f"bench{uuid.uuid4().hex[:8]}"
        self.config = config.with_overrides({"bus.port": self.port, "robot.name": self.robot})

    def __enter__(self) -> Rig:
        from drivers.emulators.camera_video import write_mjpeg
        from drivers.emulators.rosbot_firmware import RosbotFirmware
        from drivers.emulators.rplidar_device import RPLidarEmulator
        from drivers.emulators.sources import SyntheticRoom

        room = SyntheticRoom()
        tmp = Path(self._stack.enter_context(tempfile.TemporaryDirectory(prefix="lira-bench-")))
        self.video = write_mjpeg(tmp / "camera.avi", frames=self._frames)
        self.base = self._stack.enter_context(RosbotFirmware(room))
        self.lidar = self._stack.enter_context(RPLidarEmulator(room, scan_hz=10.0))
        self.session = self._stack.enter_context(bus.open_session(self.config))
        self.tmp = tmp
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def settings(self, kinds: tuple[str, ...]) -> list[str]:
        """``--set`` arguments for ``lira-hw``: this bus, the emulators' ports, only ``kinds`` enabled."""
        values = {
            "bus.port": self.port,
            "robot.name": self.robot,
            "base.port": self.base.port,
            "lidar.port": self.lidar.port,
            "camera.source": self.video,
            **{f"{kind}.enabled": str(kind in kinds).lower() for kind in DEVICE_TOPICS},
        }
        return [arg for key, value in values.items() for arg in ("--set", f"{key}={value}")]

    def measure(
        self,
        args: list[str],
        topics: tuple[str, ...],
        seconds: float,
        *,
        source: Path | None = None,
        warmup: float = 3.0,
    ) -> Load:
        """Run ``lira-hw ARGS`` (from checkout ``source``, default this one) and measure it once
        every topic of ``topics`` flows; SIGTERM ends it."""
        rates = TopicRates()  # only its counts: the rate is taken over the measured window
        for topic in topics:
            self.session.subscribe_raw(topic, lambda _s, topic=topic: rates.tick(topic))
        root = source or ROOT
        env = {**os.environ, "PYTHONPATH": str(root), "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
        log = self.tmp / f"node-{uuid.uuid4().hex[:6]}.log"
        with log.open("w") as err:
            process = subprocess.Popen(
                [sys.executable, "-m", "lira_hw.cli", *args], cwd=root, env=env, stdout=err, stderr=err
            )
        try:
            deadline = time.monotonic() + 180.0  # a loaded machine imports slowly
            while not all(rates.counts[t] for t in topics):
                if process.poll() is not None or time.monotonic() > deadline:
                    missing = [t for t in topics if not rates.counts[t]]
                    raise RuntimeError(f"lira-hw {args[0]} never served {missing}: {log.read_text()[-2000:]}")
                time.sleep(0.1)
            time.sleep(warmup)
            proc = psutil.Process(process.pid)
            cpu0, wall0, n0 = _cpu(proc), time.monotonic(), dict(rates.counts)
            time.sleep(seconds)
            cpu1, wall1, n1 = _cpu(proc), time.monotonic(), dict(rates.counts)
            rss = proc.memory_info().rss / 1e6
            seen = {t: (n1.get(t, 0) - n0.get(t, 0)) / (wall1 - wall0) for t in topics}
        finally:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        return Load(100.0 * (cpu1 - cpu0) / (wall1 - wall0), rss, seen)

    @contextlib.contextmanager
    def running(self, args: list[str], topic: str) -> Iterator[None]:
        """Keep ``lira-hw ARGS`` running (the load another node is measured under) until the block ends."""
        latest = self.session.latest(topic)
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
        process = subprocess.Popen(
            [sys.executable, "-m", "lira_hw.cli", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            if latest.wait(180.0) is None:
                raise RuntimeError(f"lira-hw {args[0]} never published {topic}")
            yield
        finally:
            process.send_signal(signal.SIGTERM)
            process.wait(timeout=20)


def _cpu(proc: psutil.Process) -> float:
    times = proc.cpu_times()
    return times.user + times.system
