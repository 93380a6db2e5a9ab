"""``lira-hw bench drivers``: RPLiDAR decode throughput and CPU, beside the ``rplidar`` package (PyPI 0.9.2),
and the base's command latency, cmd_vel on the bus to the wheel frame on the wire (``tools.base_latency``).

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
import struct
import threading
import time

import numpy as np

from lira_hw.config import Config

SPR = 360  # samples per revolution


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sample count and pty run length."""
    parser.add_argument("--samples", type=int, default=360 * 500, help="samples per decode run")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of each pty run")
    parser.add_argument("--commands", type=int, default=200, help="cmd_vel messages per base latency run")


def _timed(fn) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def decode_runs(samples: int) -> dict[str, float]:
    """Samples per second and CPU seconds per million samples for each stream kind, no port."""
    from drivers.rplidar.protocol import CapsuleDecoder, StandardDecoder
    from drivers.rplidar.scan import ScanAssembler
    from sim.emulators.rplidar_device import express_scan_bytes, standard_scan_bytes
    from sim.emulators.sources import SyntheticRoom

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
    from sim.emulators.pty_device import PtyDevice
    from sim.emulators.rplidar_device import descriptor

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


def base_latency_figures(config: Config, firmware: str, commands: int) -> dict[str, float]:
    """p50 / p99 [ms] of cmd_vel on the bus to the frame on the wire, and the commands lost."""
    from lira_hw.bus import isolate
    from tools.base_latency import measure

    # A bus of its own (no remote endpoints) where this process is the wall-clock teleoperator of a hw
    # driver node on an emulated firmware: its commands must not be marked simulated, or the node drops them.
    isolated = isolate(config)[0].with_overrides({"bus.simulated": False})
    latencies, missed = measure(isolated, firmware, commands)
    key = "base_" + firmware.replace("-", "")
    p50, p99 = np.percentile(latencies * 1e3, [50, 99]) if len(latencies) else (float("nan"),) * 2
    return {f"{key}_latency_p50_ms": float(p50), f"{key}_latency_p99_ms": float(p99), f"{key}_missed": missed}


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the decode and pty benchmarks; print a table, or one JSON object with ``--json``."""
    from rich.console import Console
    from rich.progress import Progress

    from sim.emulators.rplidar_device import standard_scan_bytes
    from sim.emulators.sources import SyntheticRoom

    result: dict[str, float] = {}
    blob = standard_scan_bytes(SyntheticRoom(), SPR * 50, SPR)
    with Progress(transient=True, disable=args.json) as progress:
        task = progress.add_task("decoding", total=5)
        result.update(decode_runs(args.samples))
        progress.update(task, advance=1, description="our driver through a pty")
        ours = pty_ours(blob, args.seconds)
        progress.update(task, advance=1, description="rplidar 0.9.2 through a pty")
        pypi = pty_pypi(blob, args.seconds)
        for firmware in ("micro-ros", "rosserial"):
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
    for firmware in ("micro-ros", "rosserial"):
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
