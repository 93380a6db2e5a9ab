"""``lira-hw bench soak --backend hw``: the robot as it lives for days, on the wire-level emulators.

The hardware driver node (``lira-hw up --backend hw``) serves the CORE2 firmware emulator (rosserial
and micro-ROS by turns, on one pty link), the RPLiDAR emulator and a generated MJPEG video as the
camera; it owns the robot's keyed endpoint (mutual TLS on loopback, keys made for the run). A
recorder (``lira-hw record``) joins it on the robot's loopback rendezvous. A teach node runs on the
"laptop" (a client of the TLS endpoint, a teacher's certificate) and leaves every ``--leave-every``
s, by SIGTERM and SIGKILL by turns (a closed laptop, a lost one), and rejoins at once; every
``--reset-every`` s the firmware resets (micro-ROS reboots, rosserial loses its topics) or the
board comes back on the other protocol. The driver's and the recorder's memory, fds and threads
are sampled after each rejoin, once the teach node decides again; ``longest_coast_s`` is the longest
the emulated base kept moving after the teach node left, within ``base.cmd_timeout`` plus one
firmware period when the driver's watchdog works. ``lost_decisions``: decisions a robot-side
subscriber got that the recorder's log lacks.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lira_hw import bus, keys, msgs
from lira_hw import config as config_mod
from lira_hw.config import Config
from lira_hw.errors import LiraError
from lira_hw.logs import Log
from tools.bench.soak_watch import (
    Sample,
    after_warmup,
    growth_figures,
    kill_all,
    machine_figures,
    sample,
    stop_process,
)

PROCESSES = ("driver", "recorder")  # the long-lived ones; the teach node is restarted on purpose
FIRMWARE_PERIOD = 0.1  # [s] the driver repeats a standing command this often, and the firmware obeys it
MOTION_POLL = 0.01  # [s] how often the emulated base's velocity is read
QUIET = 11.0  # [s] zenoh's transient threads of a session's coming or going end after 10 s idle
SPLIT_MB = 500  # a recorder running for days splits its log: a file's MCAP index stays in memory
JOIN_TIMEOUT = 240.0  # [s] a loaded machine imports the teach node's TensorFlow slowly


@dataclass
class Watch:
    """What the soak saw: samples after each rejoin, coasts after each leave, rejoin times."""

    at_rejoin: list[dict[str, Sample]] = field(default_factory=list)
    at_s: list[float] = field(default_factory=list)
    coasts: list[float] = field(default_factory=list)
    rejoin_s: list[float] = field(default_factory=list)
    resets: list[str] = field(default_factory=list)
    decisions: set[float] = field(default_factory=set)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)
    last_moving: float = 0.0  # [monotonic s] when the emulated base last moved


class Board:
    """The CORE2 emulator on one stable pty link: reset in its protocol, or reborn on the other one."""

    def __init__(self, room: Any, link: Path) -> None:
        self.room, self.link = room, link
        self.kinds = itertools.cycle(("micro-ros", "rosserial"))
        self.kind = next(self.kinds)
        self.firmware = self._start(self.kind)
        self.events = itertools.cycle(("reset", "swap"))

    def _start(self, kind: str) -> Any:
        from drivers.emulators.microros_firmware import MicroRosFirmware
        from drivers.emulators.rosbot_firmware import RosbotFirmware

        cls = MicroRosFirmware if kind == "micro-ros" else RosbotFirmware
        return cls(self.room, link=self.link).start()

    def event(self) -> str:
        """The next firmware event; what it was, e.g. ``"micro-ros reset"``."""
        if next(self.events) == "reset":
            if self.kind == "micro-ros":
                self.firmware.reboot()
            else:
                self.firmware.drop_link()
            return f"{self.kind} reset"
        self.firmware.close()
        self.kind = next(self.kinds)
        self.firmware = self._start(self.kind)
        return f"now {self.kind}"

    def close(self) -> None:
        """Unplug the board."""
        self.firmware.close()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The hw soak's own options (``--minutes``, ``--policies``, ``--keep`` are the sim soak's)."""
    parser.add_argument(
        "--leave-every", type=float, default=180.0, help="hw: the laptop's teach node leaves this often [s]"
    )
    parser.add_argument(
        "--reset-every", type=float, default=150.0, help="hw: the firmware resets this often [s]"
    )


def soak(config: Config, args: argparse.Namespace, policies: Path, out: Path, console: Any) -> dict[str, Any]:
    """Run the driver node on the emulators, a recorder and a leaving teach node; read the log back."""
    import psutil

    from drivers.emulators.camera_video import write_mjpeg
    from drivers.emulators.rplidar_device import RPLidarEmulator
    from drivers.emulators.sources import SyntheticRoom

    pki, port = out / "pki", bus.free_port()
    robot, laptop = _keyed(pki, bus.free_port(), bus.free_port(), port, f"soakhw{os.getpid()}")
    room = SyntheticRoom()
    video = write_mjpeg(out / "camera.avi", frames=60)
    board = Board(room, out / "ttyROSBOT")
    watch, procs = Watch(), {}
    stop = threading.Event()
    started = time.monotonic()
    load_start = os.getloadavg()
    psutil.cpu_percent()
    log_path = out / "soak.mcap"
    with contextlib.ExitStack() as stack:
        stack.callback(board.close)
        lidar = stack.enter_context(RPLidarEmulator(room, scan_hz=10.0, link=out / "ttyRPLIDAR"))
        devices = {
            "base.port": board.link,
            "lidar.port": lidar.port,
            "camera.source": video,
            "gamepad.enabled": "false",
        }
        robot_args = robot + [a for k, v in devices.items() for a in ("--set", f"{k}={v}")]
        stack.callback(kill_all, procs)
        procs["driver"] = _spawn("driver", ["up", "--backend", "hw"], robot_args, out)
        record = ["record", "-o", str(log_path), "--split-size", str(SPLIT_MB)]
        procs["recorder"] = _spawn("recorder", record, robot[:4], out)
        hub = stack.enter_context(bus.open_session(config_mod.load(None, robot[1:4:2])))
        hub.subscribe("decision", lambda m: watch.decisions.add(round(msgs.seconds(m.stamp), 6)))
        _await(hub, lambda: {"base", "lidar", "camera"} <= hub.alive(0.5), procs, "the driver's devices")
        handles = {name: psutil.Process(p.pid) for name, p in procs.items()}
        moving = threading.Thread(target=_watch_motion, args=(room, stop, watch), daemon=True)
        moving.start()
        teach_argv = ["teach", "--policies", str(policies), "--save", str(out / "taught")]
        seconds, next_reset = args.minutes * 60.0, args.reset_every
        for leave in itertools.count():
            joined = time.monotonic()
            procs["teach"] = _spawn("teach", teach_argv, laptop, out, append=leave > 0)
            first = len(watch.decisions)
            _await(hub, lambda n=first: len(watch.decisions) > n + 5, procs, "the teach node's decisions")
            watch.rejoin_s.append(round(time.monotonic() - joined, 2))
            stop.wait(QUIET)
            watch.at_s.append(time.monotonic() - started)
            watch.at_rejoin.append({name: sample(h) for name, h in handles.items()})
            until = joined + args.leave_every
            while (now := time.monotonic()) < until and now - started < seconds:
                if now - started >= next_reset:
                    watch.resets.append(board.event())
                    next_reset += args.reset_every
                _check_alive(procs, out)
                for name, h in handles.items():
                    rss = sample(h).rss_mb
                    watch.peak_rss_mb[name] = max(watch.peak_rss_mb.get(name, 0.0), rss)
                console.print(
                    f"soak hw: {now - started:5.0f} s, leave {leave}, {len(watch.decisions)} decisions, "
                    f"resets {len(watch.resets)}, coasts {watch.coasts}",
                    end="\r",
                )
                time.sleep(1.0)
            if time.monotonic() - started >= seconds:
                break
            _leave(procs.pop("teach"), leave, watch, room)
        stop_process(procs.pop("teach"))
        stop.set()
        moving.join(2)
        for name in PROCESSES:
            stop_process(procs[name])
    wall = time.monotonic() - started
    logs = sorted(out.glob(f"{log_path.stem}_*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    return _result(args, config, watch, _check_log(logs, watch), wall, load_start, psutil.cpu_percent())


def _keyed(
    pki: Path, robot_port: int, laptop_port: int, tls_port: int, name: str
) -> tuple[list[str], list[str]]:
    """``--set`` options of the robot's and the laptop's keyed configs, with keys made in ``pki``."""
    keys.init_ca(pki)
    keys.issue(pki, "rosbot", "robot", ("127.0.0.1",))
    keys.issue(pki, "laptop", "teacher")

    def sets(port: int, who: str, endpoint: str) -> list[str]:
        values = {
            "robot.name": name,
            "bus.port": port,
            "bus.tls_ca": pki / "ca.crt",
            "bus.tls_cert": pki / f"{who}.crt",
            "bus.tls_key": pki / f"{who}.key",
            endpoint: f'["tls/127.0.0.1:{tls_port}"]',
        }
        return [a for k, v in values.items() for a in ("--set", f"{k}={v}")]

    return sets(robot_port, "rosbot", "bus.listen"), sets(laptop_port, "laptop", "bus.connect")


def _watch_motion(room: Any, stop: threading.Event, watch: Watch) -> None:
    """Keep the time of the emulated base's last motion in ``watch`` (``last_moving``)."""
    while not stop.wait(MOTION_POLL):
        linear, angular = room.velocity()
        if linear or angular:
            watch.last_moving = time.monotonic()


def _leave(proc: subprocess.Popen[str], leave: int, watch: Watch, room: Any) -> None:
    """End the teach node (SIGTERM, then SIGKILL, by turns) and note how long the base kept moving."""
    left = time.monotonic()
    if leave % 2:
        proc.kill()
        proc.wait()
    else:
        stop_process(proc)
    deadline = left + 10.0
    while any(room.velocity()) and time.monotonic() < deadline:
        time.sleep(MOTION_POLL)
    watch.coasts.append(round(max(0.0, watch.last_moving - left), 3))


def _check_log(paths: list[Path], watch: Watch) -> dict[str, Any]:
    """Decisions the hub saw that the log (split in ``paths``) lacks; whether every file is whole."""
    logged: set[float] = set()
    messages = size = malformed = 0
    complete = True
    for path in paths:
        log = Log(path)
        logged |= {round(msgs.seconds(msg.stamp), 6) for _, msg in log.messages(["decision"])}
        summary = log.summary()
        messages, size = messages + summary.messages, size + summary.size
        complete = complete and not summary.truncated
        malformed += sum(log.malformed.values())
    return {
        "decisions": len(watch.decisions),
        "lost_decisions": len(watch.decisions - logged),
        "log_files": len(paths),
        "log_messages": messages,
        "log_mb": round(size / 1e6, 1),
        "log_complete": complete,
        "log_malformed": malformed,
    }


def _result(
    args: argparse.Namespace,
    config: Config,
    watch: Watch,
    checked: dict[str, Any],
    wall: float,
    load_start: tuple[float, ...],
    cpu_percent: float,
) -> dict[str, Any]:
    warm = after_warmup(watch.at_s, args.minutes, "rejoins", "lower --leave-every")
    limit = config["base"]["cmd_timeout"] + FIRMWARE_PERIOD
    return {
        "backend": "hw",
        "minutes": args.minutes,
        "rejoins": len(watch.at_rejoin) - 1,
        "lost_decisions": checked["lost_decisions"],
        **growth_figures(watch.at_rejoin, warm, PROCESSES),
        "longest_coast_s": max(watch.coasts, default=0.0),
        "coast_limit_s": round(limit, 3),
        "coasts_s": watch.coasts,
        "rejoin_s": watch.rejoin_s,
        "firmware_events": watch.resets,
        "warmup_rejoins": warm,
        "warmup_s": round(watch.at_s[warm], 1),
        "rss_mb_by_rejoin": {n: [round(s[n].rss_mb, 1) for s in watch.at_rejoin] for n in PROCESSES},
        "threads_by_rejoin": {n: [s[n].threads for s in watch.at_rejoin] for n in PROCESSES},
        "fds_by_rejoin": {n: [s[n].fds for s in watch.at_rejoin] for n in PROCESSES},
        "peak_rss_mb": {name: round(v, 1) for name, v in watch.peak_rss_mb.items()},
        **{k: v for k, v in checked.items() if k != "lost_decisions"},
        **machine_figures(wall, load_start, cpu_percent),
    }


def ok(result: dict[str, Any]) -> bool:
    """The hw soak's pass: memory not trending up after the warm-up, no fd (not even for one rejoin) or
    thread growth, nothing lost, no coast beyond the limit."""
    return (
        result["rss_trend_mb_after_warmup"] <= 5
        and result["fd_growth_after_warmup"] == 0
        and result["fd_rise_after_warmup"] == 0
        and result["thread_growth_after_warmup"] == 0
        and result["lost_decisions"] == 0
        and result["longest_coast_s"] <= result["coast_limit_s"]
    )


def _spawn(
    name: str, argv: list[str], sets: list[str], out: Path, append: bool = False
) -> subprocess.Popen[str]:
    with (out / f"soak-{name}.log").open("a" if append else "w") as errors:
        return subprocess.Popen(
            [sys.executable, "-m", "lira_hw.cli", *sets, *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=errors,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "SDL_VIDEODRIVER": "dummy"},
        )


def _check_alive(procs: dict[str, subprocess.Popen[str]], out: Path) -> None:
    for name, p in procs.items():
        if p.poll() is not None:
            raise LiraError(f"the {name} process exited early ({p.returncode}); see {out}/soak-{name}.log")


def _await(hub: bus.Session, ready: Any, procs: dict[str, subprocess.Popen[str]], what: str) -> None:
    deadline = time.monotonic() + JOIN_TIMEOUT
    while not ready():
        for name, p in procs.items():
            if p.poll() is not None:
                raise LiraError(f"the {name} process exited with {p.returncode} before {what} came")
        if time.monotonic() > deadline:
            raise LiraError(f"{what} did not come within {JOIN_TIMEOUT:.0f} s")
        time.sleep(0.2)
