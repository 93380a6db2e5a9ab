"""``lira-hw bench record``: the full sensor mix over the bus into a recorder, per chunk compression.

A publisher process sends 10 Hz 130-beam scans, 30 Hz 640x480 JPEG and 32x32 mono8 images, 50 Hz joy
and 20 Hz odometry for ``--duration`` seconds; a recorder process (``lira-hw record``) writes them.
Reported per compression: messages sent, recorded and dropped, payload MB/s, file size and MB/s, the
recorder process's CPU % over the publishing window (psutil). ``example_message`` makes a plausible
message for any bus topic; the record and replay tests use it too.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import bus, frames, msgs
from lira_hw import config as config_mod
from lira_hw.config import Config
from lira_hw.interfaces import Frame, Imu, Odometry, Range, Scan, Twist
from lira_hw.logs import Log

# topic -> rate [Hz] of the sensor mix
MIX: dict[str, float] = {"scan": 10.0, "image/compressed": 30.0, "image": 30.0, "joy": 50.0, "odom": 20.0}
COMPRESSIONS = ("lz4", "zstd", "none")
SOURCES = ("human", "novice", "expert0", "expert1", "average")


@cache
def _jpegs() -> tuple[bytes, ...]:
    """Distinct 640x480 JPEGs (gradients and noise), encoded once; more than a chunk holds, so that
    chunk compression cannot just find repeats."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:480, 0:640]
    out = []
    for k in range(32):
        img = np.stack([(xx + 20 * k) % 256, (yy + 10 * k) % 256, (xx + yy) // 5 % 256], axis=-1)
        img = (img + rng.integers(0, 40, img.shape)).clip(0, 255).astype(np.uint8)
        out.append(bytes(msgs.frame_to_compressed(Frame(0.0, img, "camera"), 85).data))
    return tuple(out)


def example_message(topic: str, t: float, i: int) -> Any:
    """A plausible message of bus topic ``topic`` stamped ``t``, varying with the index ``i``."""
    rng = np.random.default_rng(i)
    if topic == "scan":
        n = 130
        return msgs.scan_to_msg(
            Scan(
                t, -math.radians(65), math.radians(130) / (n - 1), rng.uniform(0.2, 3.0, n), np.full(n, 47.0)
            )
        )
    if topic == "image":
        return msgs.frame_to_image(Frame(t, rng.integers(0, 256, (32, 32), dtype=np.uint8), "camera"))
    if topic == "image/compressed":
        jpeg = _jpegs()[i % len(_jpegs())]
        return msgs.T["sensor_msgs/msg/CompressedImage"](
            header=msgs.header(t, "camera"), format="jpeg", data=np.frombuffer(jpeg, dtype=np.uint8)
        )
    if topic == "joy":
        return msgs.joy_to_msg(t, (0.0, 0.01 * (i % 100), 0.0, -0.5), (i % 2, 0, 0, 1))
    if topic in ("odom", "tf"):
        odom = Odometry(t, 0.01 * i, 0.002 * i, 0.001 * i, 0.1, 0.05)
        return msgs.odometry_to_msg(odom) if topic == "odom" else msgs.odometry_to_tf(odom)
    if topic == "tf_static":
        return frames.static_transforms(config_mod.defaults(), t)
    if topic == "battery":
        return msgs.battery_to_msg(t, 11.8 - 0.001 * i)
    if topic.startswith("range/"):
        return msgs.range_to_msg(Range(t, topic.replace("/", "_"), 0.1 + 0.01 * (i % 50)))
    if topic == "imu":
        return msgs.imu_to_msg(Imu(t, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.1), (0.0, 0.0, 9.81)))
    if topic == "cmd_vel":
        return msgs.twist_to_msg(Twist(0.1, 0.01 * (i % 20)))
    if topic == "leds":
        return msgs.bool_msg(i % 2 == 0)
    if topic == "clock":
        return msgs.clock_msg(t)
    if topic == "decision":
        labelled = i % 3 != 2
        return msgs.decision_msg(
            t,
            strategy="lira",
            source=SOURCES[i % len(SOURCES)],
            queried=i % 4 == 0,
            labelled=labelled,
            label_source=("human" if i % 2 else "expert0") if labelled else "",
            policy_names=["lidar", "camera"],
            policy_linear=[0.1, 0.12],
            policy_angular=[0.0, 0.05],
            policy_variance=[0.2, 0.6],
            theta=0.4,
            novice_size=i,
        )
    if topic == "ground_truth":
        gt = msgs.T["lira_msgs/msg/GroundTruth"]
        return gt(
            stamp=msgs.time_msg(t),
            world="paper-course",
            seed=0,
            x=0.01 * i,
            y=0.0,
            yaw=0.0,
            distance=0.01 * i,
            progress=0.001 * i,
            course_length=30.0,
            collision=False,
            collisions=0,
            done=False,
        )
    if topic == "course":
        from sim.course import course_markers
        from sim.world import make_world

        return course_markers(make_world("paper-course", i, length=30.0))
    raise ValueError(f"no example for topic {topic!r}")


# ---------------------------------------------------------------------------------------------
# The publisher process


def publish_mix(config: Config, duration: float, rates: dict[str, float] = MIX) -> dict[str, Any]:
    """Publish the mix at its rates for ``duration`` s once every topic has a subscriber.

    Returns the messages sent by topic and the payload bytes sent.
    """
    for name in rates:  # JPEGs and serializers made now, not as a late burst in the first second
        msgs.encode(example_message(name, 0.0, 0))
    with bus.open_session(config) as session:
        pubs = {name: session.publisher(name) for name in rates}
        deadline = time.monotonic() + 30.0
        while not all(p.matched for p in pubs.values()):
            if time.monotonic() > deadline:
                raise TimeoutError("no recorder subscribed within 30 s")
            time.sleep(0.05)
        time.sleep(0.2)  # let every subscriber's declaration settle
        print("start", flush=True)
        start = time.monotonic()
        due = dict.fromkeys(rates, start)
        index = dict.fromkeys(rates, 0)
        payload = 0
        while True:
            name = min(due, key=due.__getitem__)
            if due[name] >= start + duration:
                break
            delay = due[name] - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            data = msgs.encode(example_message(name, time.time(), index[name]))
            pubs[name].put_raw(data)
            payload += len(data)
            index[name] += 1
            due[name] += 1.0 / rates[name]
        return {"sent": {name: p.sent for name, p in pubs.items()}, "bytes": payload}


def _publisher_main() -> None:
    from lira_hw import config as config_mod

    parser = argparse.ArgumentParser(description="publish the record benchmark's sensor mix")
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--robot", required=True)
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--scale", type=float, default=1.0)
    a = parser.parse_args()
    config = config_mod.load(None, [f"bus.port={a.port}", f"robot.name={a.robot}"])
    rates = {name: rate * a.scale for name, rate in MIX.items()}
    print(json.dumps(publish_mix(config, a.duration, rates)), flush=True)


# ---------------------------------------------------------------------------------------------
# The benchmark


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--duration``, ``--compression`` and ``--scale``."""
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of traffic per compression")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every rate (headroom test)")
    parser.add_argument(
        "--compression", nargs="+", choices=COMPRESSIONS, default=list(COMPRESSIONS), help="which to run"
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the mix through a recorder per compression; print a table or one JSON object."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="lira-bench-record-") as tmp, Progress(console=console) as bar:
        task = bar.add_task("bench record", total=len(args.compression))
        for comp in args.compression:
            bar.update(task, description=f"recording with {comp}")
            results[comp] = _one_run(comp, args.duration, args.scale, Path(tmp))
            bar.advance(task)
    if args.json:
        flat: dict[str, Any] = {
            "duration": args.duration,
            "rates_hz": {k: v * args.scale for k, v in MIX.items()},
        }
        for comp, r in results.items():
            flat.update({f"{k}_{comp}": v for k, v in r.items()})
        print(json.dumps(flat, indent=2))
    else:
        from rich.table import Table

        columns = (
            "compression",
            "sent",
            "recorded",
            "dropped",
            "MB/s",
            "file MB",
            "file MB/s",
            "recorder CPU %",
        )
        table = Table(*columns)
        for comp, r in results.items():
            table.add_row(
                comp, str(r["sent"]), str(r["recorded"]), str(r["dropped"]), f"{r['mb_per_s']:.2f}",
                f"{r['file_mb']:.1f}", f"{r['file_mb_per_s']:.2f}", f"{r['recorder_cpu_percent']:.1f}",
            )  # fmt: skip
        Console().print(table)
    return 0


def _one_run(compression: str, duration: float, scale: float, tmp: Path) -> dict[str, Any]:
    import psutil

    port, robot = _free_port(), f"bench{os.getpid()}"
    out = tmp / f"bench_{compression}.mcap"
    common = ["--set", f"bus.port={port}", "--set", f"robot.name={robot}"]
    recorder = subprocess.Popen(
        [sys.executable, "-m", "lira_hw.cli", "record", "-o", str(out), "--compression", compression,
         "--topics", *MIX, *common],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    publisher = subprocess.Popen(
        [sys.executable, "-m", "tools.bench.record", "--port", str(port), "--robot", robot,
         "--duration", str(duration), "--scale", str(scale)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        proc = psutil.Process(recorder.pid)
        assert publisher.stdout is not None
        if publisher.stdout.readline().strip() != "start":
            raise RuntimeError("the benchmark publisher did not start")
        cpu0, t0 = sum(proc.cpu_times()[:2]), time.monotonic()
        report = json.loads(publisher.stdout.readline())
        cpu1, t1 = sum(proc.cpu_times()[:2]), time.monotonic()
        publisher.wait(30)
        time.sleep(0.3)  # the last messages reach the recorder
        recorder.send_signal(signal.SIGTERM)
        _, err = recorder.communicate(timeout=60)
        if recorder.returncode not in (0, 130):
            raise RuntimeError(f"recorder exited with {recorder.returncode}: {err[-2000:]}")
    finally:
        for p in (publisher, recorder):
            if p.poll() is None:
                p.kill()
                p.wait()
    sent = report["sent"]
    summary = Log(out).summary()
    recorded = {name: t.count for name, t in summary.topics.items()}
    size = out.stat().st_size
    return {
        "sent": sum(sent.values()),
        "recorded": summary.messages,
        "dropped": sum(max(0, n - recorded.get(name, 0)) for name, n in sent.items()),
        "mb_per_s": report["bytes"] / 1e6 / (t1 - t0),
        "file_mb_per_s": size / 1e6 / (t1 - t0),
        "file_mb": size / 1e6,
        "recorder_cpu_percent": 100.0 * (cpu1 - cpu0) / (t1 - t0),
        "sent_by_topic": sent,
        "recorded_by_topic": recorded,
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


if __name__ == "__main__":
    _publisher_main()
