"""ROS 2 mode against a ROS-2-side peer written from rmw_zenoh's protocol (tests/ros2_peer.py):
the graph it reads, /scan and /odom it receives, its /cmd_vel driving the mock base, what is dropped,
the router, tf, and lira-hw's own echo and recorder in ROS 2 mode."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from conftest import free_port, wait_for
from ros2_peer import HASHES, LATCHED_1, RELIABLE_10, ROS, SENSOR_DATA, RosPeer

from lira_hw import bus, msgs, ros2
from lira_hw.interfaces import Twist
from lira_hw.logs import Log
from lira_hw.nodes.driver import DriverNode
from lira_hw.nodes.recorder import Recorder

ROOT = Path(__file__).resolve().parents[1]
Twist3 = ROS.types["geometry_msgs/msg/Twist"]
Vector3 = ROS.types["geometry_msgs/msg/Vector3"]


def twist(linear: float, angular: float) -> object:
    return Twist3(linear=Vector3(x=linear, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=angular))


@pytest.fixture
def ros2_config(bus_config):
    return bus_config.with_overrides({"bus.ros2": True})


@pytest.fixture
def driver(ros2_config):
    """A mock-backend driver node in ROS 2 mode, the first process on the port (so the router)."""
    with (
        bus.open_session(ros2_config, "lira_driver") as session,
        DriverNode(ros2_config, "mock", session, kinds=("base", "lidar")) as node,
    ):
        assert wait_for(lambda: {"base", "lidar"} <= set(node.devices))
        yield node


@pytest.fixture
def peer(ros2_config, driver):
    with RosPeer(ros2_config["bus"]["port"]) as p:
        yield p


# -- wire details, against the published values


def test_type_hashes_are_the_published_ones() -> None:
    for msgtype, published in HASHES.items():
        assert msgs.type_hash(msgtype) == published, msgtype


def test_qos_strings_and_attachment_bytes_are_rmw_zenohs() -> None:
    assert ros2.SENSOR.token() == SENSOR_DATA
    assert ros2.DEFAULT.token() == RELIABLE_10
    assert ros2.QOS["tf_static"].token() == LATCHED_1
    assert ros2.QOS["tf"].token() == "::,100:,:,:,,"
    # the decoded example of a sample rmw_zenoh accepts: seq 1, the source time, 0x10, the GID
    gid = bytes.fromhex("b63061e627ee8b82f574e18b087f3542")
    expected = bytes.fromhex("0100000000000000e77c10cc4541f11810b63061e627ee8b82f574e18b087f3542")
    assert ros2.attachment(1, gid, 1797289494329720039) == expected
    assert ros2.attachment_problem(expected) is None
    assert ros2.attachment_problem(None) == "no attachment"
    assert ros2.attachment_problem(expected[:20]) == "bad attachment"
    assert "Jazzy < 0.2.4" in ros2.attachment_problem(b"\x0fsequence_number" + bytes(62))


def test_namespace_domain_and_humble_shape_the_keys(ros2_config) -> None:
    config = ros2_config.with_overrides(
        {"bus.ros2_namespace": "/robot1", "bus.ros2_domain": 2, "bus.ros2_distro": "humble"}
    )
    with bus.open_session(config, "lidar") as s, RosPeer(config["bus"]["port"], domain=2) as p:
        assert s.codec.key("scan") == "2/robot1/scan/sensor_msgs::msg::dds_::LaserScan_/TypeHashNotSupported"
        s.publisher("scan")
        graphs = []
        assert wait_for(lambda: graphs.append(p.graph()) or bool(graphs[-1].endpoints), timeout=30.0)
        graph = graphs[-1]
        assert graph.nodes == {"/robot1/lidar"}
        (endpoint,) = graph.endpoints
        assert (endpoint.kind, endpoint.topic, endpoint.type_hash, endpoint.qos) == (
            "MP",
            "/robot1/scan",
            "TypeHashNotSupported",
            SENSOR_DATA,
        )


# -- a ROS 2 node and the driver node


def test_ros2_node_lists_lira_hw_nodes_and_topics_with_types(ros2_config, driver, peer) -> None:
    with (
        bus.open_session(ros2_config, "lira_teach") as teach,
        bus.open_session(ros2_config, "lira_sim") as sim,
    ):
        for name in ("cmd_vel", "decision", "leds"):
            teach.publisher(name)
        for name in ("scan", "image"):
            teach.subscribe(name, lambda m: None)
        sim.publisher("clock")
        want = {
            "/scan": "sensor_msgs/msg/LaserScan",
            "/odom": "nav_msgs/msg/Odometry",
            "/battery": "sensor_msgs/msg/BatteryState",
            "/imu": "sensor_msgs/msg/Imu",
            "/range/fl": "sensor_msgs/msg/Range",
            "/range/rr": "sensor_msgs/msg/Range",
            "/tf": "tf2_msgs/msg/TFMessage",
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/cmd_vel": "geometry_msgs/msg/Twist",
            "/leds": "std_msgs/msg/Bool",
            "/decision": "lira_msgs/msg/Decision",
            "/clock": "rosgraph_msgs/msg/Clock",
            "/image": "sensor_msgs/msg/Image",
        }

        seen = {}

        def listed() -> bool:  # one whole snapshot: under load a liveliness query can come back short
            seen["graph"] = graph = peer.graph()
            topics = graph.topics()
            nodes = {"/lira_driver", "/lira_teach", "/lira_sim"}
            stamped = {"geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"}  # the driver takes both
            return (
                all(topics.get(t) == ({ty} if t != "/cmd_vel" else stamped) for t, ty in want.items())
                and nodes <= graph.nodes
            )

        assert wait_for(listed, timeout=30.0), peer.graph().topics()
        graph = seen["graph"]
        qos = {(e.node, e.kind, e.topic): e.qos for e in graph.endpoints}
        assert qos["/lira_driver", "MP", "/scan"] == SENSOR_DATA  # sensor data: best effort
        assert qos["/lira_driver", "MS", "/cmd_vel"] == RELIABLE_10  # commands: reliable
        assert qos["/lira_teach", "MP", "/cmd_vel"] == RELIABLE_10
        assert qos["/lira_driver", "MP", "/tf_static"] == LATCHED_1
        hashes = {
            e.topic: e.type_hash for e in graph.endpoints if e.msgtype != "geometry_msgs/msg/TwistStamped"
        }
        assert hashes["/scan"] == HASHES["sensor_msgs/msg/LaserScan"]
        assert hashes["/cmd_vel"] == HASHES["geometry_msgs/msg/Twist"]


def test_ros2_node_receives_scan_and_tf(ros2_config, driver, peer) -> None:
    scans = peer.subscribe("/scan", "sensor_msgs/msg/LaserScan", SENSOR_DATA)
    tf = peer.subscribe("/tf", "tf2_msgs/msg/TFMessage", "::,100:,:,:,,")
    assert wait_for(lambda: len(scans) >= 3 and len(tf) >= 1, timeout=10.0)
    scan, att = scans.items[-1]
    assert scan.__msgtype__ == "sensor_msgs/msg/LaserScan" and len(scan.ranges) == 360
    assert scan.header.frame_id == "laser"
    sequences = [int.from_bytes(a[:8], "little") for _, a in scans.items]
    assert len(att) == 33 and att[16] == 16 and sequences == sorted(sequences) and sequences[0] >= 1
    assert abs(int.from_bytes(att[8:16], "little") / 1e9 - time.time()) < 5.0
    assert len({a[17:] for _, a in scans.items}) == 1  # one GID per publisher
    (t,) = tf.latest().transforms
    assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
    # a node started later still gets the latched mounts
    static = peer.subscribe("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED_1, latched=True)
    assert wait_for(lambda: len(static) >= 1, timeout=10.0)
    mounts = {m.child_frame_id: m for m in static.latest().transforms}
    assert set(mounts) == {"laser", "camera"} and mounts["laser"].header.frame_id == "base_link"
    assert mounts["laser"].transform.translation.z == pytest.approx(ros2_config["lidar"]["mount_xyz"][2])


def stamped(linear: float, angular: float) -> object:
    """A ``geometry_msgs/TwistStamped`` stamped now, as Nav2 on Jazzy sends it."""
    now = time.time_ns()
    header = ROS.types["std_msgs/msg/Header"](
        stamp=ROS.types["builtin_interfaces/msg/Time"](sec=now // 10**9, nanosec=now % 10**9),
        frame_id="base_link",
    )
    return ROS.types["geometry_msgs/msg/TwistStamped"](header=header, twist=twist(linear, angular))


def _drive(pub, linear: float, angular: float, stop: threading.Event, make=twist) -> threading.Thread:
    def loop() -> None:
        while not stop.is_set():
            pub.put(make(linear, angular))
            stop.wait(0.05)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return thread


def _odom_follows(odom, linear: float, angular: float, tol: float = 0.02) -> bool:
    m = odom.latest()
    if m is None:
        return False
    return abs(m.twist.twist.linear.x - linear) <= tol and abs(m.twist.twist.angular.z - angular) <= tol


def test_ros2_cmd_vel_drives_the_base_and_a_second_source_is_refused(ros2_config, driver, peer) -> None:
    odom = peer.subscribe("/odom", "nav_msgs/msg/Odometry")
    cmd = peer.publisher("/cmd_vel", "geometry_msgs/msg/Twist")
    stop = threading.Event()
    thread = _drive(cmd, 0.15, 0.5, stop)
    try:
        assert wait_for(lambda: _odom_follows(odom, 0.15, 0.5), timeout=10.0)
        # lira-hw's own controller (a teach node) meanwhile: refused, counted, the base stays with ROS
        with bus.open_session(ros2_config, "lira_teach") as teach:
            mine = teach.publisher("cmd_vel")
            assert wait_for(lambda: mine.matched)
            for _ in range(5):
                mine.put(msgs.twist_to_msg(Twist(0.05, 0.0)))
                time.sleep(0.05)
            assert wait_for(lambda: sum(driver.commands.refused.values()) >= 5)
            assert _odom_follows(odom, 0.15, 0.5)
            assert driver.commands.name(driver.commands.holder) == "/teleop"
            # the ROS node stops: after the command timeout the teach node may drive
            stop.set()
            thread.join()
            deadline = time.monotonic() + 10.0
            while not _odom_follows(odom, 0.05, 0.0) and time.monotonic() < deadline:
                mine.put(msgs.twist_to_msg(Twist(0.05, 0.0)))
                time.sleep(0.05)
            assert _odom_follows(odom, 0.05, 0.0)
    finally:
        stop.set()


def test_nav2s_twist_stamped_drives_clipped_with_the_watchdog_and_one_source(
    ros2_config, driver, peer
) -> None:
    odom = peer.subscribe("/odom", "nav_msgs/msg/Odometry")
    nav2 = peer.publisher("/cmd_vel", "geometry_msgs/msg/TwistStamped")
    limit = driver.config["base"]["max_linear"]
    stop = threading.Event()
    thread = _drive(nav2, 1.0, 0.5, stop, make=stamped)
    try:
        assert wait_for(lambda: _odom_follows(odom, limit, 0.5), timeout=10.0)  # clipped as a Twist is
        subscribed = {(e.node, e.msgtype) for e in peer.graph().endpoints if e.kind == "MS"}
        assert ("/lira_driver", "geometry_msgs/msg/TwistStamped") in subscribed  # ros2 topic info shows it
        with RosPeer(ros2_config["bus"]["port"], "teleop2") as other:  # a second ROS 2 source: refused
            teleop = other.publisher("/cmd_vel", "geometry_msgs/msg/Twist")
            for _ in range(5):
                teleop.put(twist(-0.1, 0.0))
                time.sleep(0.05)
            assert wait_for(lambda: sum(driver.commands.refused.values()) >= 5)
        assert _odom_follows(odom, limit, 0.5)
        assert driver.commands.name(driver.commands.holder) == "/teleop"
    finally:
        stop.set()
        thread.join()
    assert wait_for(lambda: _odom_follows(odom, 0.0, 0.0, tol=1e-9), timeout=5.0)  # the watchdog


def test_ros2_cmd_vel_is_clipped_and_the_watchdog_stops_it(driver, peer) -> None:
    odom = peer.subscribe("/odom", "nav_msgs/msg/Odometry")
    cmd = peer.publisher("/cmd_vel", "geometry_msgs/msg/Twist")
    stop = threading.Event()
    thread = _drive(cmd, 1.0, 0.0, stop)
    try:
        assert wait_for(lambda: _odom_follows(odom, driver.config["base"]["max_linear"], 0.0), timeout=10.0)
    finally:
        stop.set()
        thread.join()
    assert wait_for(lambda: _odom_follows(odom, 0.0, 0.0, tol=1e-9), timeout=5.0)


def test_samples_without_attachment_or_of_another_hash_are_dropped_and_counted(driver, peer) -> None:
    session = driver.session
    key = peer.key("/cmd_vel", "geometry_msgs/msg/Twist")
    wrong_hash = key.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64
    accel = "0/cmd_vel/geometry_msgs::msg::dds_::Accel_/" + ROS.hash_rihs01("geometry_msgs/msg/Accel")
    good = bytes(ROS.serialize_cdr(twist(0.1, 0.0), "geometry_msgs/msg/Twist"))
    attachment = bytes(8) + bytes(8) + b"\x10" + bytes(16)
    assert wait_for(lambda: "/lira_driver" in peer.graph().nodes)
    for _ in range(3):
        peer.z.put(key, good)  # no attachment
        peer.z.put(wrong_hash, good, attachment=attachment)
        peer.z.put(accel, good, attachment=attachment)
        peer.z.put(key, b"\x00\x01\x00\x00\x01", attachment=attachment)  # bad CDR
        peer.z.put(key, good, attachment=b"\x01\x02")  # a broken attachment
    expected = {
        ("cmd_vel", "no attachment"): 3,
        ("cmd_vel", "type hash RIHS01_" + "0" * 64): 3,
        ("cmd_vel", "type geometry_msgs/msg/Accel"): 3,
        ("cmd_vel", "bad CDR"): 3,
        ("cmd_vel", "bad attachment"): 3,
    }
    assert wait_for(lambda: all(session.dropped[k] == n for k, n in expected.items())), session.dropped
    assert session.malformed["cmd_vel"] == 15 and session.received["cmd_vel"] == 0
    base = driver.devices["base"]
    assert all(c.twist.is_zero() for c in base.commands)


# -- the router


def test_first_process_opens_the_router_and_later_ones_join_an_existing_one(ros2_config) -> None:
    port = ros2_config["bus"]["port"]
    with bus.open_session(ros2_config) as first, RosPeer(port) as p:  # nothing listened: first is the router
        assert wait_for(lambda: str(first.zenoh.info.zid()) in {str(z) for z in p.z.info.routers_zid()})
    # an rmw_zenohd already there (a plain zenoh router on the port, as rmw_zenohd is): lira-hw joins it
    other = ros2_config.with_overrides({"bus.port": free_port()})
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{other['bus']['port']}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    with (
        zenoh.open(c) as router,
        bus.open_session(other, "lira_driver") as s,
        RosPeer(other["bus"]["port"]) as p,
    ):
        assert wait_for(lambda: str(router.info.zid()) in {str(z) for z in s.zenoh.info.routers_zid()})
        inbox = p.subscribe("/cmd_vel", "geometry_msgs/msg/Twist")
        assert wait_for(lambda: "/lira_driver" in p.graph().nodes)
        pub = s.publisher("cmd_vel")
        assert wait_for(lambda: pub.matched)
        pub.put(msgs.twist_to_msg(Twist(0.1, 0.2)))
        assert wait_for(lambda: len(inbox) == 1)
        assert inbox.latest().angular.z == pytest.approx(0.2)


# -- lira-hw's own tools in ROS 2 mode


def _overrides(config) -> list[str]:
    return [
        f"--set=bus.port={config['bus']['port']}",
        f"--set=robot.name={config['robot']['name']}",
        f"--set=bus.ros2={str(config['bus']['ros2']).lower()}",
    ]


def test_echo_works_in_ros2_mode(ros2_config, driver) -> None:
    out = subprocess.run(
        [
            *(
                sys.executable,
                "-m",
                "lira_hw.cli",
                "echo",
                "scan",
                "--count",
                "1",
                "--json",
                "--timeout",
                "20",
            ),
            *_overrides(ros2_config),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    assert len(json.loads(out.stdout.splitlines()[0])["ranges"]) == 360


def _record(config, path: Path) -> dict[str, str]:
    """Topic -> type of a recording of the mock driver node (base and lidar)."""
    with (
        bus.open_session(config, "lira_recorder") as s,
        Recorder(s, path) as rec,
        bus.open_session(config, "lira_driver") as ds,
        DriverNode(config, "mock", ds, kinds=("base", "lidar")),
    ):
        assert rec.wait_written({"scan": 3, "odom": 3, "tf": 3, "tf_static": 1}, timeout=20.0)
    return {topic: t.msgtype for topic, t in Log(path).summary().topics.items()}


def test_recorder_in_ros2_mode_records_the_same_topics(bus_config, tmp_path) -> None:
    default = _record(bus_config, tmp_path / "default.mcap")
    ros = _record(bus_config.with_overrides({"bus.ros2": True}), tmp_path / "ros2.mcap")
    assert ros == default
    assert {"scan", "odom", "tf", "tf_static", "battery"} <= set(ros)


def test_the_simulator_steps_in_lockstep_in_ros2_mode(ros2_config) -> None:
    from sim.node import SimNode

    config = ros2_config.with_overrides({"sim.world": "line", "sim.length": 6.0, "sim.lockstep": True})
    with bus.open_session(config, "controller") as session, RosPeer(config["bus"]["port"]) as peer:
        cmd = session.publisher("cmd_vel")
        session.subscribe("clock", lambda msg: cmd.put(msgs.twist_to_msg(Twist(0.1, 0.0))))
        clocks = peer.subscribe("/clock", "rosgraph_msgs/msg/Clock", "2::,1:,:,:,,")
        node = SimNode(config, gamepad="none")
        thread = node.start(max_ticks=10)
        thread.join(timeout=60)
        assert not thread.is_alive()
        assert wait_for(lambda: len(clocks) >= 10)
    assert node.ticks == 10 and node.timeouts == 0
    assert node.truth.x == pytest.approx(0.1 * 0.2 * 9, abs=0.03)  # 0.1 m/s for the ticks after the first


def test_a_simulated_process_cannot_drive_the_hardware_in_ros2_mode(ros2_config, driver) -> None:
    with bus.open_session(ros2_config.with_overrides({"bus.simulated": True}), "lira_sim") as sim:
        cmd = sim.publisher("cmd_vel")
        assert wait_for(lambda: cmd.matched)
        for _ in range(3):
            cmd.put(msgs.twist_to_msg(Twist(0.1, 0.0)))
        assert wait_for(lambda: driver.session.refused["cmd_vel"] == 3)
    assert all(c.twist.is_zero() for c in driver.devices["base"].commands)
