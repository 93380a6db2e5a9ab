"""``lira-hw bench bus``: CDR encode/decode cost per message type and publish-to-receive latency.

Codec: ``rosbags`` (what the bus uses) timed beside ``mcap_ros2``'s dynamic serializer on the same
messages, with the ``ros2msg`` schema from ``msgs.msgdef``, as a reference. Latency: a peer process
(``python -m tools.bench.bus --echo-peer``) subscribes through ``lira_hw.bus`` on a free loopback
port; this process publishes 130-beam scans at 10 Hz, then 640x480 JPEG images at 30 Hz, each
restamped with the wall clock just before ``put`` (CDR encode included, JPEG encode not); the peer
records receive time minus stamp after decoding, so the figure is what a subscriber of the bus sees.
``--tls`` runs the latency part twice in one go, over tcp and then over mutual TLS (this process
listening as a robot, the peer connecting with a teacher certificate of a throwaway CA). The tcp run
is repeated in ROS 2 mode (``bus.ros2``: rmw_zenoh keys, the attachment on every sample and its check
on receipt), so the cost of ROS 2 mode shows side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import bus, keys, msgs, ros2
from lira_hw.config import Config
from lira_hw.interfaces import Frame, Odometry, Scan, Twist

ROOT = Path(__file__).resolve().parents[1]
LATENCY_TOPICS = {"scan": 10.0, "image/compressed": 30.0}  # topic -> publish rate [Hz]
WARMUP = "warmup"  # frame_id of the untimed messages sent first


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the bus benchmark."""
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of publishing per latency run")
    parser.add_argument("--codec-repeat", type=int, default=300, help="encodes/decodes timed per type")
    parser.add_argument(
        "--tls", action="store_true", help="latency over tcp and over mutual TLS, side by side"
    )


# ---------------------------------------------------------------------------------------------
# Messages


def camera_frame(stamp: float) -> Frame:
    """A 640x480 rgb8 frame with texture (a smooth scene plus sensor noise), for a realistic JPEG size."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:480, 0:640]
    scene = 128 + 60 * np.sin(x / 37.0) * np.cos(y / 23.0) + rng.normal(0, 6, (480, 640))
    rgb = np.stack([scene, scene * 0.8 + 20, 255 - scene], axis=-1)
    return Frame(stamp, np.clip(rgb, 0, 255).astype(np.uint8))


def scan_130(stamp: float) -> Scan:
    """A 130-beam scan over the forward 130 degrees, as the policy sees it."""
    angles = np.radians(np.linspace(-65, 65, 130))
    ranges = (1.5 + np.cos(3 * angles)).astype(np.float32)
    return Scan(stamp, float(angles[0]), float(angles[1] - angles[0]), ranges, np.full(130, 47.0, np.float32))


def codec_samples() -> dict[str, Any]:
    """One message of each kind the bus carries most."""
    jpeg = msgs.frame_to_compressed(camera_frame(1.0), 85)
    return {
        "scan": msgs.scan_to_msg(scan_130(1.0)),
        "image": msgs.frame_to_image(Frame(1.0, np.zeros((32, 32), np.uint8))),
        "image/compressed": jpeg,
        "odom": msgs.odometry_to_msg(Odometry(1.0, 1.0, 2.0, 0.3, 0.1, 0.2)),
        "cmd_vel": msgs.twist_to_msg(Twist(0.1, 0.2)),
        "joy": msgs.joy_to_msg(1.0, (0.0,) * 6, (0,) * 12),
        "decision": msgs.decision_msg(
            1.0, policy_names=["novice", "lidar", "camera"], policy_linear=[0.1] * 3
        ),
    }


# ---------------------------------------------------------------------------------------------
# Codec timing


def _per_call_us(fn: Any, arg: Any, repeat: int) -> float:
    fn(arg)  # warm caches and lazy code generation
    best = math.inf
    for _ in range(3):  # best of three batches: the machine is shared
        start = time.perf_counter()
        for _ in range(repeat):
            fn(arg)
        best = min(best, (time.perf_counter() - start) / repeat)
    return best * 1e6


def _plain_arrays(msg: Any) -> Any:
    """The message with numpy arrays as lists (what mcap_ros2's encoder iterates best)."""
    if hasattr(msg, "__msgtype__"):
        return {
            name: _plain_arrays(getattr(msg, name))
            for name in msg.__dataclass_fields__
            if not name.startswith("__")
        }
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    return msg


def bench_codec(repeat: int) -> dict[str, dict[str, Any]]:
    """Per type: bytes, rosbags encode/decode [us], mcap_ros2 encode/decode [us], identical bytes."""
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    results: dict[str, dict[str, Any]] = {}
    for name, msg in codec_samples().items():
        msgtype = msg.__msgtype__
        data = msgs.encode(msg)
        schema_name, schema = msgtype, msgs.msgdef(msgtype)
        encoder = serialize_dynamic(schema_name, schema)[schema_name]
        decoder = generate_dynamic(schema_name, schema)[schema_name]
        plain = _plain_arrays(msg)
        n = max(5, repeat // 50) if len(data) > 10_000 else repeat  # mcap_ros2 packs bytes one by one
        results[name] = {
            "type": msgtype,
            "bytes": len(data),
            "encode_us": _per_call_us(msgs.encode, msg, n),
            "decode_us": _per_call_us(lambda d, t=msgtype: msgs.decode(d, t), data, n),
            "encode_us_mcap_ros2": _per_call_us(encoder, plain, n),
            "decode_us_mcap_ros2": _per_call_us(decoder, data, n),
            "same_bytes_as_mcap_ros2": bytes(encoder(plain)) == data,
        }
    return results


def bench_ros2_codec(config: Config, repeat: int) -> dict[str, float]:
    """What ROS 2 mode adds per scan [us]: making the attachment (send) and checking key and attachment
    (receive), timed on a real ROS 2 mode session of its own."""
    config = config.with_overrides({"bus.ros2": True, "bus.port": bus.free_port(), "robot.name": "bench"})
    with bus.open_session(config, "lira_bench") as session:
        codec = session.codec
        assert isinstance(codec, ros2.Ros2Codec)
        attachment = codec.publisher("scan")
        key, raw = codec.key("scan"), attachment()
        return {
            "attachment_us": _per_call_us(lambda _: attachment(), None, repeat * 10),
            "check_us": _per_call_us(lambda _: codec.check(key, raw), None, repeat * 10),
        }


# ---------------------------------------------------------------------------------------------
# Latency between two processes


def echo_peer(config: Config) -> int:
    """The receiving side: record (receive time - stamp) per topic until stdin closes, print JSON."""
    latencies: dict[str, list[float]] = {topic: [] for topic in LATENCY_TOPICS}

    def recorder(topic: str) -> Any:
        def on_msg(msg: Any) -> None:
            latency = (time.time() - msgs.stamp_of(msg)) * 1e3
            if msg.header.frame_id != WARMUP:
                latencies[topic].append(latency)

        return on_msg

    with bus.open_session(config) as session:
        for topic in LATENCY_TOPICS:
            session.subscribe(topic, recorder(topic))
        print("ready", flush=True)
        sys.stdin.read()  # the publisher closes our stdin when it is done
    print(json.dumps(latencies), flush=True)
    return 0


def _publish_for(publisher: bus.Publisher, make: Any, rate: float, duration: float) -> int:
    start = time.monotonic()
    sent = 0
    while time.monotonic() - start < duration:
        publisher.put(make(time.time()))
        sent += 1
        time.sleep(max(0.0, start + sent / rate - time.monotonic()))
    return sent


def tls_overrides(pki: Path) -> tuple[dict[str, Any], list[str]]:
    """Config of a robot listening on mutual TLS, and the peer's ``--set`` values as a teacher."""
    keys.init_ca(pki)
    keys.issue(pki, "bench-robot", "robot", ("127.0.0.1",))
    keys.issue(pki, "bench-teacher", "teacher")
    endpoint = f"tls/127.0.0.1:{bus.free_port()}"
    robot = {
        "bus.listen": [endpoint],
        "bus.tls_ca": str(pki / "ca.crt"),
        "bus.tls_cert": str(pki / "bench-robot.crt"),
        "bus.tls_key": str(pki / "bench-robot.key"),
    }
    peer = [
        f"bus.port={bus.free_port()}",  # a rendezvous of its own: it reaches us over TLS only
        f'bus.connect=["{endpoint}"]',
        f"bus.tls_ca={pki / 'ca.crt'}",
        f"bus.tls_cert={pki / 'bench-teacher.crt'}",
        f"bus.tls_key={pki / 'bench-teacher.key'}",
    ]
    return robot, peer


def bench_latency(config: Config, duration: float, pki: Path | None = None) -> dict[str, dict[str, Any]]:
    """p50/p99/max one-way latency [ms] and losses for scans at 10 Hz and JPEG images at 30 Hz; over
    mutual TLS with throwaway keys made in ``pki`` when given, else over loopback tcp."""
    config = config.with_overrides({"bus.port": bus.free_port(), "robot.name": f"bench{bus.free_port()}"})
    overrides = [
        f"bus.port={config['bus']['port']}",
        f"robot.name={config['robot']['name']}",
        f"bus.ros2={str(config['bus']['ros2']).lower()}",
    ]
    if pki is not None:
        robot, peer_keys = tls_overrides(pki)
        config = config.with_overrides(robot)
        overrides += peer_keys
    peer = subprocess.Popen(
        [sys.executable, "-m", "tools.bench.bus", "--echo-peer", *overrides],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:  # keyed: this process listens on the robot's endpoint, as the driver node does
        with bus.open_session(config, owner=pki is not None) as session:
            publishers = {topic: session.publisher(topic) for topic in LATENCY_TOPICS}
            if peer.stdout.readline().strip() != "ready":
                raise RuntimeError("the echo peer did not start")
            deadline = time.monotonic() + 20
            while not all(p.matched for p in publishers.values()):
                if time.monotonic() > deadline:
                    raise RuntimeError("the echo peer never subscribed")
                time.sleep(0.01)
            time.sleep(0.2)
            # Messages are built once (JPEG encoding is the camera's cost, not the bus's) and only
            # restamped; the CDR encode in put() is part of the measured latency.
            templates = {
                "scan": msgs.scan_to_msg(scan_130(0.0)),
                "image/compressed": msgs.frame_to_compressed(camera_frame(0.0), 85),
            }

            def restamped(topic: str, frame_id: str | None = None) -> Any:
                msg = templates[topic]
                frame = frame_id or msg.header.frame_id
                return lambda t: dataclasses.replace(msg, header=msgs.header(t, frame))

            for topic in templates:  # first messages pay one-off costs (rosbags compiles its decoder)
                _publish_for(publishers[topic], restamped(topic, WARMUP), 50.0, 0.1)
            makers = {topic: restamped(topic) for topic in templates}
            sent = {
                topic: _publish_for(publishers[topic], makers[topic], rate, duration)
                for topic, rate in LATENCY_TOPICS.items()
            }
            time.sleep(0.2)
            links = session.peers()
        out, _ = peer.communicate(timeout=30)
    finally:
        if peer.poll() is None:
            peer.kill()
    received = json.loads(out.splitlines()[-1])
    results: dict[str, dict[str, float]] = {}
    for topic, rate in LATENCY_TOPICS.items():
        values = np.asarray(received[topic])
        results[topic] = {
            "rate_hz": rate,
            "sent": sent[topic],
            "received": int(values.size),
            "p50_ms": float(np.percentile(values, 50)) if values.size else math.nan,
            "p99_ms": float(np.percentile(values, 99)) if values.size else math.nan,
            "max_ms": float(values.max()) if values.size else math.nan,
            "over_2ms": int((values > 2.0).sum()),
            "link": "tls" if pki is not None else "tcp",
            "peer_certificates": links if pki is not None else [],
        }
    return results


# ---------------------------------------------------------------------------------------------
# Report


def run(args: argparse.Namespace, config: Config) -> int:
    """Run both parts and print a table, or one JSON object with ``--json``."""
    codec = bench_codec(args.codec_repeat)
    ros2_codec = bench_ros2_codec(config, args.codec_repeat)
    load_before = os.getloadavg()[0]
    latency = bench_latency(config.with_overrides({"bus.ros2": False}), args.duration)
    latency_ros2 = bench_latency(config.with_overrides({"bus.ros2": True}), args.duration)
    scan_ros2 = latency_ros2["scan"]
    if args.tls:
        with tempfile.TemporaryDirectory() as pki:
            tls = bench_latency(config.with_overrides({"bus.ros2": False}), args.duration, Path(pki))
        latency = {f"{topic} tcp": row for topic, row in latency.items()}
        latency |= {f"{topic} tls": row for topic, row in tls.items()}
        latency = dict(sorted(latency.items()))
    scan = latency.get("scan") or latency["scan tcp"]
    image = latency.get("image/compressed") or latency["image/compressed tcp"]
    summary = {
        "scan_latency_p50_ms": scan["p50_ms"],
        "scan_latency_p99_ms": scan["p99_ms"],
        "image_latency_p50_ms": image["p50_ms"],
        "image_latency_p99_ms": image["p99_ms"],
        "scan_latency_p50_ms_ros2": scan_ros2["p50_ms"],
        "scan_latency_p99_ms_ros2": scan_ros2["p99_ms"],
        "ros2_scan_p50_extra_us": (scan_ros2["p50_ms"] - scan["p50_ms"]) * 1e3,
        "ros2_attachment_us": ros2_codec["attachment_us"],
        "ros2_check_us": ros2_codec["check_us"],
        "image_bytes": codec["image/compressed"]["bytes"],
        "scan_encode_us": codec["scan"]["encode_us"],
        "scan_decode_us": codec["scan"]["decode_us"],
        "scan_encode_us_mcap_ros2": codec["scan"]["encode_us_mcap_ros2"],
        "scan_decode_us_mcap_ros2": codec["scan"]["decode_us_mcap_ros2"],
        "load_avg_1min": [load_before, os.getloadavg()[0]],  # before and after: tails follow the load
        "cpus": os.cpu_count(),
        "codec": codec,
        "latency": latency,
        "latency_ros2": latency_ros2,
    }
    if args.tls:  # what mutual TLS adds to the median, per topic
        summary["tls_added_p50_ms"] = {
            topic: latency[f"{topic} tls"]["p50_ms"] - latency[f"{topic} tcp"]["p50_ms"]
            for topic in LATENCY_TOPICS
        }
    if args.json:
        print(json.dumps(summary))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="CDR codec per message [us] (best of 3 batches)")
    for column in (
        "topic",
        "bytes",
        "encode",
        "decode",
        "encode mcap_ros2",
        "decode mcap_ros2",
        "same bytes",
    ):
        table.add_column(column, justify="left" if column == "topic" else "right")
    for name, row in codec.items():
        table.add_row(
            name,
            str(row["bytes"]),
            f"{row['encode_us']:.1f}",
            f"{row['decode_us']:.1f}",
            f"{row['encode_us_mcap_ros2']:.1f}",
            f"{row['decode_us_mcap_ros2']:.1f}",
            "yes" if row["same_bytes_as_mcap_ros2"] else "NO",
        )
    lat = Table(title=f"publish -> receive between two processes, loopback ({args.duration:g} s each)")
    columns = ("topic", "link", "rate [Hz]", "sent", "received", "p50 [ms]", "p99 [ms]", "max [ms]", "> 2 ms")
    for column in columns:
        lat.add_column(column, justify="left" if column in ("topic", "link") else "right")
    rows = [(name.split()[0], row) for name, row in latency.items()]
    rows += [(f"{name} (ROS 2 mode)", row) for name, row in latency_ros2.items()]
    for name, row in rows:
        lat.add_row(
            name.split()[0],
            row["link"],
            f"{row['rate_hz']:g}",
            str(row["sent"]),
            str(row["received"]),
            f"{row['p50_ms']:.3f}",
            f"{row['p99_ms']:.3f}",
            f"{row['max_ms']:.3f}",
            str(row["over_2ms"]),
        )
    console = Console()
    console.print(table)
    console.print(lat)
    for topic, added in summary.get("tls_added_p50_ms", {}).items():
        console.print(f"mutual TLS adds {added * 1e3:+.0f} us to the median latency of {topic}")
    console.print(
        f"ROS 2 mode: scan p50 {summary['ros2_scan_p50_extra_us']:+.0f} us; per sample "
        f"{ros2_codec['attachment_us']:.2f} us to make the attachment, "
        f"{ros2_codec['check_us']:.2f} us to check it"
    )
    load = summary["load_avg_1min"]
    console.print(f"load average {load[0]:.2f} -> {load[1]:.2f} on {summary['cpus']} CPUs")
    return 0


def main() -> int:
    """``python -m tools.bench.bus --echo-peer --set ...``: the peer side of the latency run."""
    from lira_hw import config as config_mod

    parser = argparse.ArgumentParser(description="peer of lira-hw bench bus")
    parser.add_argument("--echo-peer", action="store_true", required=True)
    parser.add_argument("overrides", nargs="*", metavar="SECTION.KEY=VALUE")
    args = parser.parse_args()
    return echo_peer(config_mod.load(None, args.overrides))


if __name__ == "__main__":
    sys.exit(main())
