"""Every bus message type round-trips through CDR, and the interface converters are lossless."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from lira_hw import bus, config, frames, msgs
from lira_hw.errors import ProtocolError
from lira_hw.interfaces import Frame, Imu, Odometry, Range, Scan, Twist


def sample_messages() -> dict[str, Any]:
    """One non-trivial message for every topic of ``bus.TOPICS``."""
    rng = np.random.default_rng(1)
    ranges = rng.uniform(0.2, 5.0, 130).astype(np.float32)
    ranges[7] = np.inf  # a miss
    scan = Scan(12.5, -math.radians(65), math.radians(1), ranges, np.full(130, 47.0, np.float32))
    view = rng.integers(0, 256, (32, 32), dtype=np.uint8)
    photo = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    samples = {
        "scan": msgs.scan_to_msg(scan),
        "image": msgs.frame_to_image(Frame(12.5, view)),
        "image/compressed": msgs.frame_to_compressed(Frame(12.5, photo), 90),
        "joy": msgs.joy_to_msg(12.5, (0.0, 0.5, -1.0, 0.0, 0.0, 0.0), (1, 0, 0, 0, 1, 0)),
        "odom": msgs.odometry_to_msg(Odometry(12.5, 1.0, -2.0, 0.7, 0.15, -0.4)),
        "battery": msgs.battery_to_msg(12.5, 11.8),
        "imu": msgs.imu_to_msg(
            Imu(12.5, (0.0, 0.0, 0.38268343, 0.92387953), (0.01, 0.02, 0.3), (0.1, 0, 9.8))
        ),
        "cmd_vel": msgs.twist_to_msg(Twist(0.12, -0.9)),
        "leds": msgs.bool_msg(True),
        "clock": msgs.clock_msg(1234.56789),
        "decision": msgs.decision_msg(
            12.5,
            strategy="lira",
            source="expert:lidar",
            linear=0.1,
            angular=0.2,
            queried=False,
            labelled=True,
            label_source="expert:lidar",
            policy_names=["novice", "lidar", "camera"],
            policy_linear=[0.1, 0.11, 0.05],
            policy_angular=[0.2, 0.19, -0.4],
            policy_variance=[0.8, 0.1, 0.3],
            theta=0.4,
            novice_size=42,
            reason="one expert confident",
        ),
        "ground_truth": msgs.T["lira_msgs/msg/GroundTruth"](
            stamp=msgs.time_msg(12.5),
            world="paper-course",
            seed=3,
            x=1.0,
            y=2.0,
            yaw=0.5,
            distance=0.02,
            progress=10.5,
            course_length=120.0,
            collision=False,
            collisions=1,
            done=False,
        ),
    }
    samples["tf"] = msgs.odometry_to_tf(Odometry(12.5, 1.0, -2.0, 0.7, 0.15, -0.4))
    samples["tf_static"] = frames.static_transforms(config.defaults(), 12.5)
    from sim.course import course_markers
    from sim.world import make_world

    samples["course"] = course_markers(make_world("paper-course", 3, length=30.0))
    for corner in ("fl", "fr", "rl", "rr"):
        samples[f"range/{corner}"] = msgs.range_to_msg(Range(12.5, f"range_{corner}", 0.42))
    return samples


SAMPLES = sample_messages()


def assert_same(got: Any, want: Any, path: str = "msg") -> None:
    """Plain message structures are equal, floats to float32 precision (many ROS fields are float32)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), path
        for key in want:
            assert_same(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_same(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert math.isclose(got, want, rel_tol=1e-6, abs_tol=1e-9), f"{path}: {got} != {want}"
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


def test_samples_cover_every_topic() -> None:
    assert set(SAMPLES) == set(bus.TOPICS)
    for name, msg in SAMPLES.items():
        assert msg.__msgtype__ == bus.TOPICS[name].msgtype


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_cdr_round_trip_keeps_every_field(name: str) -> None:
    msg = SAMPLES[name]
    data = msgs.encode(msg)
    assert data[:4] == b"\x00\x01\x00\x00"  # little-endian CDR encapsulation header
    decoded = msgs.decode(data, msg.__msgtype__)
    assert_same(msgs.to_plain(decoded), msgs.to_plain(msg))
    assert msgs.encode(decoded) == data  # and the decoded message encodes to the same bytes


@pytest.mark.parametrize("name", ["scan", "cmd_vel", "odom", "decision"])
def test_decode_refuses_foreign_or_truncated_bytes(name: str) -> None:
    msgtype = bus.TOPICS[name].msgtype
    data = msgs.encode(SAMPLES[name])
    for bad in (b"", b"garbage", data[: len(data) // 2], msgs.encode(msgs.bool_msg(True))):
        with pytest.raises(ProtocolError, match=msgtype):
            msgs.decode(bad, msgtype)


def test_interface_converters_are_lossless() -> None:
    ranges = np.array([0.5, np.inf, 2.25], np.float32)
    scan = Scan(3.25, -0.5, 0.5, ranges, np.array([1, 2, 3], np.float32), 0.1, 8.0, 0.125, "laser")
    back = msgs.msg_to_scan(msgs.decode(msgs.encode(msgs.scan_to_msg(scan)), "sensor_msgs/msg/LaserScan"))
    np.testing.assert_array_equal(back.ranges, scan.ranges)
    np.testing.assert_array_equal(back.intensities, scan.intensities)
    assert (back.stamp, back.angle_min, back.angle_increment, back.range_max, back.scan_time) == (
        3.25,
        -0.5,
        0.5,
        8.0,
        0.125,
    )

    odom = Odometry(5.5, 1.0, 2.0, -3.0, 0.2, -1.5)
    got = msgs.msg_to_odometry(msgs.odometry_to_msg(odom))
    assert got.stamp == odom.stamp and got.x == odom.x and got.linear == odom.linear
    assert got.yaw == pytest.approx(odom.yaw, abs=1e-12)

    assert msgs.msg_to_twist(msgs.twist_to_msg(Twist(0.1, -0.2))) == Twist(0.1, -0.2)
    nan_twist = msgs.T["geometry_msgs/msg/Twist"](
        linear=msgs.T["geometry_msgs/msg/Vector3"](x=float("nan"), y=0.0, z=0.0),
        angular=msgs.T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5),
    )
    assert msgs.msg_to_twist(nan_twist) == Twist()  # non-finite means stop

    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    frame = msgs.image_to_frame(msgs.frame_to_image(Frame(1.0, rgb)))
    np.testing.assert_array_equal(frame.image, rgb)
    gray = np.full((16, 16), 128, np.uint8)
    jpeg = msgs.compressed_to_frame(msgs.frame_to_compressed(Frame(1.0, gray), 95))
    assert jpeg.image.shape == (16, 16) and abs(int(jpeg.image.mean()) - 128) <= 1


def test_stamp_of_reads_header_stamp_and_clock() -> None:
    assert msgs.stamp_of(SAMPLES["scan"]) == pytest.approx(12.5)
    assert msgs.stamp_of(SAMPLES["decision"]) == pytest.approx(12.5)
    assert msgs.stamp_of(SAMPLES["clock"]) == pytest.approx(1234.56789)
    assert msgs.stamp_of(SAMPLES["cmd_vel"]) is None
