"""``lira-hw bench drivers``: the driver node's CPU per device and memory; RPLiDAR decode beside PyPI's;
the base's command latency, cmd_vel on the bus to the wheel frame on the wire (``tools.bench.base_latency``).

0. The driver node (``lira-hw up --backend hw``) as its own process, under each device's load alone
   and all four together (``tools.bench.node_load``: camera 640x480 MJPEG at 30 Hz from a generated video,
   RPLiDAR at 10 Hz and the base at 20 Hz over ptys with the emulators, pygame's gamepad), and the
   teach node at 5 Hz with a 2000-point novice beside it. ``--baseline DIR`` measures the driver node
   of another checkout (say a worktree of an older commit) the same way in the same run.
1. Pure decode (no port): standard, express legacy and dense streams through our decoders and the
   revolution assembler, fed in 4 KiB reads.
2. Through a pty, the same standard-scan bytes: our ``RPLidar`` driver, and ``rplidar.RPLidar``
   with its ``iter_measurments`` generator. A feeder answers the requests and then writes the
   stream as fast as the reader takes it, so each figure is the reader's own ceiling.

What the PyPI package needed here: its ``start_motor``/``stop_motor`` call ``setDTR`` which fails
with ENOTTY on a pty; the instance's ``setDTR`` is replaced by a no-op after ``connect`` (a real
USB adapter has DTR). Version 0.9.2 reads ``in_waiting`` as a property, so its in_waiting bug
(a method call in later master) does not bite; ``max_buf_meas=0`` stops it from throwing away
input it considers a backlog, which a full-speed feeder always is.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw.config import Config
from tools.bench.base_latency import measure

SPR = 360  # samples per revolution


DEVICES = ("camera", "lidar", "base", "gamepad")
BUDGET = {"driver_cpu_percent": 15.0, "driver_rss_mb": 150.0, "teach_cpu_percent": 5.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sample count and pty run length; node window, baseline checkout, which parts."""
    parser.add_argument("--samples", type=int, default=360 * 500, help="samples per decode run")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of each pty run")
    parser.add_argument("--node-seconds", type=float, default=10.0, help="measured window per node run")
    parser.add_argument(
        "--baseline", type=Path, metavar="DIR", help="also measure the driver node of the checkout in DIR"
    )
    parser.add_argument(
        "--novice-points", type=int, default=2000, help="novice data size of the measured teach node"
    )
    parser.add_argument("--part", choices=("all", "node", "decode"), default="all", help="what to run")
    parser.add_argument("--commands", type=int, default=200, help="cmd_vel messages per base latency run")


def _timed(fn) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def decode_runs(samples: int) -> dict[str, float]:
    """Samples per second and CPU seconds per million samples for each stream kind, no port."""
    from drivers.emulators.rplidar_device import express_scan_bytes, standard_scan_bytes
    from drivers.emulators.sources import SyntheticRoom
    from drivers.rplidar.protocol import CapsuleDecoder, StandardDecoder
    from drivers.rplidar.scan import ScanAssembler

    room = SyntheticRoom()
    streams = {
        "standard": (standard_scan_bytes(room, samples, SPR), StandardDecoder),
        "express": (express_scan_bytes(room, samples // 32, SPR), lambda: CapsuleDecoder(dense=False)),
        "dense": (
            express_scan_bytes(room, samples // 40, SPR, dense=True),
            lambda: CapsuleDecoder(dense=True),
        ),
    }
    out: dict[str, float] = {}
    for name, (data, make) in streams.items():
        decoder, assembler = make(), ScanAssembler(SPR)

        def run(decoder=decoder, assembler=assembler, data=data) -> None:
            for i in range(0, len(data), 4096):
                assembler.add(decoder.feed(data[i : i + 4096]))

        wall, cpu = _timed(run)
        out[f"decode_{name}_samples_per_s"] = decoder.samples / wall
        out[f"decode_{name}_cpu_s_per_msample"] = cpu / decoder.samples * 1e6
    return out


def _feeder(blob: bytes):
    """A pty RPLiDAR that answers INFO/HEALTH/SCAN and then streams ``blob`` over and over."""
    from drivers.emulators.pty_device import PtyDevice
    from drivers.emulators.rplidar_device import descriptor

    class Feeder(PtyDevice):
        def __init__(self) -> None:
            super().__init__()
            self.streaming = threading.Event()
            self.bytes_sent = 0

        def on_bytes(self, data: bytes, now: float) -> None:
            for i in range(len(data) - 1):
                if data[i] != 0xA5:
                    continue
                cmd = data[i + 1]
                if cmd == 0x25:
                    self.streaming.clear()
                elif cmd == 0x50:
                    self.write(descriptor(20, False, 0x04) + bytes((0x28, 27, 1, 5)) + bytes(16))
                elif cmd == 0x52:
                    self.write(descriptor(3, False, 0x06) + struct.pack("<BH", 0, 0))
                elif cmd == 0x20:
                    self.write(descriptor(5, True, 0x81))
                    self.streaming.set()
                    threading.Thread(target=self._stream, daemon=True).start()

        def _stream(self) -> None:
            while self.streaming.is_set() and self.plugged:
                if not self.write_all(blob, timeout=1.0):
                    return
                self.bytes_sent += len(blob)

    return Feeder().start()


def pty_ours(blob: bytes, seconds: float) -> dict[str, float]:
    """Our driver on the pty: samples per second (whole turns) and CPU seconds per million samples."""
    from drivers.rplidar import RPLidar

    with _feeder(blob) as feeder, RPLidar(feeder.port, timeout=1.0) as lidar:
        lidar.read(timeout=5.0)
        n0, t0, c0 = lidar.counts["scans"], time.perf_counter(), time.process_time()
        time.sleep(seconds)
        n1, t1, c1 = lidar.counts["scans"], time.perf_counter(), time.process_time()
    samples = (n1 - n0) * SPR
    return {"samples_per_s": samples / (t1 - t0), "cpu_s_per_msample": (c1 - c0) / max(samples, 1) * 1e6}


def pty_pypi(blob: bytes, seconds: float) -> dict[str, float]:
    """``rplidar.RPLidar.iter_measurments`` on the pty, patched only where a pty lacks DTR."""
    import rplidar

    class PtyRPLidar(rplidar.RPLidar):
        def connect(self) -> None:
            super().connect()
            self._serial_port.setDTR = lambda *_: None  # ENOTTY on a pty

    with _feeder(blob) as feeder:
        lidar = PtyRPLidar(feeder.port, timeout=1)
        try:
            it = lidar.iter_measurments(max_buf_meas=0)
            next(it)
            count, t0, c0 = 0, time.perf_counter(), time.process_time()
            deadline = t0 + seconds
            for _ in it:
                count += 1
                if count % 1000 == 0 and time.perf_counter() > deadline:
                    break
            t1, c1 = time.perf_counter(), time.process_time()
        finally:
            lidar.stop()
            lidar.disconnect()
    return {"samples_per_s": count / (t1 - t0), "cpu_s_per_msample": (c1 - c0) / count * 1e6}


def node_runs(config: Config, seconds: float, baseline: Path | None, points: int, progress: Any) -> dict:
    """% of a core and resident MB of the driver node per device and with all four, and of the teach node."""
    from tools.bench.node_load import DEVICE_TOPICS, Rig

    sources = {"ours": None, **({"baseline": baseline.resolve()} if baseline else {})}
    runs = [(who, kinds) for who in sources for kinds in [*((d,) for d in DEVICES), DEVICES]]
    task = progress.add_task("driver node", total=len(runs) + 1)
    out: dict[str, Any] = {"node_seconds": seconds, "load_average_1min": os.getloadavg()[0]}
    with Rig(config) as rig:
        for who, kinds in runs:
            name = "all" if len(kinds) > 1 else kinds[0]
            progress.update(task, description=f"driver node ({who}): {name}")
            topics = tuple(DEVICE_TOPICS[k] for k in kinds)
            load = rig.measure(
                ["up", "--backend", "hw", *rig.settings(kinds)], topics, seconds, source=sources[who]
            )
            out[f"{who}_{name}_cpu_percent"], out[f"{who}_{name}_rss_mb"] = load.cpu_percent, load.rss_mb
            out.update({f"{who}_{name}_{t.replace('/', '_')}_hz": hz for t, hz in load.rates.items()})
            progress.advance(task)
        progress.update(task, description=f"teach node, {points} novice points, beside the driver node")
        policies = _policy_set(config, rig.tmp / "policies", points)
        settings = rig.settings(DEVICES)
        with rig.running(["up", "--backend", "hw", *settings], "scan"):
            teach = ["teach", "--policies", str(policies), "--set", "teach.clock=wall", *settings]
            load = rig.measure(teach, ("decision",), seconds)
        out["teach_cpu_percent"], out["teach_rss_mb"] = load.cpu_percent, load.rss_mb
        out["teach_decision_hz"] = load.rates["decision"]
        progress.advance(task)
    out["load_average_1min_after"] = os.getloadavg()[0]
    return out


def _policy_set(config: Config, path: Path, points: int) -> Path:
    """Experts cloned from synthetic demonstrations and a novice holding ``points`` of their scenes."""
    import numpy as np

    from lira_hw.learning import synthetic
    from lira_hw.learning.policy import make_novice, train_expert
    from lira_hw.learning.policy_set import save_policy_set

    config = config.with_overrides({"learning.max_points": max(points, config["learning"]["max_points"])})
    rng = np.random.default_rng(0)
    lidar, lidar_actions = synthetic.lidar_demos(points, config, rng)
    camera, camera_actions = synthetic.camera_demos(points, config, rng)
    demos = min(300, points)
    experts = [
        train_expert("lidar", lidar[:demos], lidar_actions[:demos], config),
        train_expert("camera", camera[:demos], camera_actions[:demos], config),
    ]
    novice = make_novice(experts, config)
    latents = [experts[0].encoders["lidar"].encode(lidar), experts[1].encoders["camera"].encode(camera)]
    novice.gp.reset(np.hstack(latents), (lidar_actions + camera_actions) / 2 / novice.action_scale)
    save_policy_set(path, experts, novice, config)
    return path


def _node_table(result: dict[str, Any], baseline: bool) -> Any:
    from rich.table import Table

    from tools.bench.node_load import DEVICE_TOPICS

    table = Table(
        title=f"driver node: % of one core over {result['node_seconds']:g} s, resident MB, the device's "
        f"rate as served (all four: the camera's); load average {result['load_average_1min']:.1f} -> "
        f"{result['load_average_1min_after']:.1f} on {os.cpu_count()} cores"
    )
    table.add_column("devices")
    columns = ["ours", *(["baseline"] if baseline else [])]
    for who in columns:
        for unit in ("CPU %", "MB", "Hz"):
            table.add_column(f"{who} {unit}", justify="right")
    for name in (*DEVICES, "all"):
        topic = DEVICE_TOPICS["camera" if name == "all" else name].replace("/", "_")
        cells = [
            f"{result[f'{w}_{name}_{k}']:.1f}"
            for w in columns
            for k in ("cpu_percent", "rss_mb", f"{topic}_hz")
        ]
        table.add_row(name if name != "all" else "all four", *cells)
    teach = (result["teach_cpu_percent"], result["teach_rss_mb"], result["teach_decision_hz"])
    table.add_row("teach node", *(f"{v:.1f}" for v in teach))
    return table


def _budget_lines(result: dict[str, Any]) -> list[str]:
    figures = {
        "driver_cpu_percent": result["ours_all_cpu_percent"],
        "driver_rss_mb": result["ours_all_rss_mb"],
        "teach_cpu_percent": result["teach_cpu_percent"],
    }
    return [
        f"{key}: {value:.1f} (goal <= {BUDGET[key]:g}): {'met' if value <= BUDGET[key] else 'NOT met'}"
        for key, value in figures.items()
    ]


def base_latency_figures(config: Config, firmware: str, commands: int) -> dict[str, float]:
    """p50 / p99 [ms] of cmd_vel on the bus to the frame on the wire, and the commands lost."""
    from lira_hw.bus import isolate

    # A bus of its own (no remote endpoints) where this process is the wall-clock teleoperator of a hw
    # driver node on an emulated firmware: its commands must not be marked simulated, or the node drops them.
    isolated = isolate(config)[0].with_overrides({"bus.simulated": False})
    latencies, missed = measure(isolated, firmware, commands)
    key = "base_" + firmware.replace("-", "")
    p50, p99 = np.percentile(latencies * 1e3, [50, 99]) if len(latencies) else (float("nan"),) * 2
    return {f"{key}_latency_p50_ms": float(p50), f"{key}_latency_p99_ms": float(p99), f"{key}_missed": missed}


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the node and decode benchmarks; print tables, or one JSON object with ``--json``."""
    from rich.console import Console
    from rich.progress import Progress

    if args.part != "decode":
        with Progress(transient=True, disable=args.json) as progress:
            node = node_runs(config, args.node_seconds, args.baseline, args.novice_points, progress)
        if args.json and args.part == "node":
            print(json.dumps(node))
            return 0
        if not args.json:
            console = Console()
            console.print(_node_table(node, args.baseline is not None))
            for line in _budget_lines(node):
                console.print(line)
        if args.part == "node":
            return 0
    else:
        node = {}

    from drivers.emulators.rplidar_device import standard_scan_bytes
    from drivers.emulators.sources import SyntheticRoom
    from drivers.rosbot.detect import FIRMWARES

    result: dict[str, float] = dict(node)
    blob = standard_scan_bytes(SyntheticRoom(), SPR * 50, SPR)
    with Progress(transient=True, disable=args.json) as progress:
        task = progress.add_task("decoding", total=5)
        result.update(decode_runs(args.samples))
        progress.update(task, advance=1, description="our driver through a pty")
        ours = pty_ours(blob, args.seconds)
        progress.update(task, advance=1, description="rplidar 0.9.2 through a pty")
        pypi = pty_pypi(blob, args.seconds)
        for firmware in reversed(FIRMWARES):
            progress.update(task, advance=1, description=f"cmd_vel to the {firmware} wheel frame")
            result.update(base_latency_figures(config, firmware, args.commands))
        progress.update(task, advance=1)
    result["rplidar_samples_per_s"] = ours["samples_per_s"]
    result["rplidar_cpu_s_per_msample"] = ours["cpu_s_per_msample"]
    result["pypi_samples_per_s"] = pypi["samples_per_s"]
    result["pypi_cpu_s_per_msample"] = pypi["cpu_s_per_msample"]
    result["rplidar_ratio_vs_pypi"] = ours["samples_per_s"] / pypi["samples_per_s"]
    for who in ("rplidar", "pypi"):  # what a real A2 at 2000 samples/s would cost
        result[f"{who}_cpu_percent_at_2k_per_s"] = result[f"{who}_cpu_s_per_msample"] * 2000 / 1e6 * 100
    if args.json:
        print(json.dumps(result))
        return 0
    from rich.table import Table

    table = Table(title="RPLiDAR decoding (standard scan: 5 B/sample; express: 84 B/32; dense: 84 B/40)")
    table.add_column("what")
    table.add_column("samples/s", justify="right")
    table.add_column("CPU s per 1e6 samples", justify="right")
    for name in ("standard", "express", "dense"):
        table.add_row(
            f"decode {name} (bytes, no port)",
            f"{result[f'decode_{name}_samples_per_s']:,.0f}",
            f"{result[f'decode_{name}_cpu_s_per_msample']:.2f}",
        )
    table.add_row(
        "lira-hw RPLidar, standard, pty", f"{ours['samples_per_s']:,.0f}", f"{ours['cpu_s_per_msample']:.2f}"
    )
    table.add_row(
        "rplidar 0.9.2 iter_measurments, pty",
        f"{pypi['samples_per_s']:,.0f}",
        f"{pypi['cpu_s_per_msample']:.2f}",
    )
    console = Console()
    console.print(table)
    base = Table(
        title=f"Base: cmd_vel on the bus to the wheel frame on the wire ({args.commands} commands at 20 Hz)"
    )
    for column in ("firmware", "p50 [ms]", "p99 [ms]", "lost"):
        base.add_column(column, justify="left" if column == "firmware" else "right")
    for firmware in reversed(FIRMWARES):
        key = "base_" + firmware.replace("-", "")
        base.add_row(
            firmware,
            f"{result[f'{key}_latency_p50_ms']:.2f}",
            f"{result[f'{key}_latency_p99_ms']:.2f}",
            str(result[f"{key}_missed"]),
        )
    console.print(base)
    ours_pct, pypi_pct = result["rplidar_cpu_percent_at_2k_per_s"], result["pypi_cpu_percent_at_2k_per_s"]
    console.print(
        f"ratio vs PyPI: {result['rplidar_ratio_vs_pypi']:.1f}x; CPU at a real A2's 2000 samples/s: "
        f"lira-hw {ours_pct:.2f} %, PyPI {pypi_pct:.2f} %"
    )
    return 0
