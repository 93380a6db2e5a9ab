"""``lira-hw view`` seen by a Foxglove WebSocket client written from the protocol's spec (not the SDK):
either name of the subprotocol, server info, every bus topic advertised with its ROS 2 schema, message
frames of a live teaching session, the derived frames (tf, paths, decision JSON), latched channels for a
late client, a stalled viewer, and the refusals."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port, stop_all, wait_for
from test_driver_node_process import bus_args, lira_hw
from websockets.exceptions import InvalidStatus

from lira_hw import bus, cli, msgs
from lira_hw.errors import DriverNotAvailable, LiraError
from lira_hw.geometry import yaw_of_quaternion
from lira_hw.interfaces import Odometry
from lira_hw.logs import ros_topic
from lira_hw.nodes.view import View, import_foxglove
from tools.bench.foxglove_client import SUBPROTOCOLS, FoxgloveClient
from tools.bench.record import example_message

DERIVED = {
    "/path": "nav_msgs/msg/Path",
    "/ground_truth/path": "nav_msgs/msg/Path",
    "/robot": "visualization_msgs/msg/MarkerArray",
}


def test_a_spec_client_sees_every_topic_and_the_frames_of_a_teaching_session(bus_config, policy_dir) -> None:
    port = free_port()
    args = bus_args(bus_config)
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    driver = lira_hw("up", "--backend", "mock", "--set", "gamepad.enabled=false", *args, **quiet)
    teach = view = None
    try:
        teach = lira_hw("teach", "--policies", str(policy_dir), "--set", "teach.clock=wall", *args, **quiet)
        view = lira_hw("view", "--port", str(port), *args, **quiet)
        with bus.open_session(bus_config) as peer:  # the teach node deciding (its imports take a while)
            assert peer.latest("decision").wait(300) is not None
        with FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=120) as client:
            assert client.subprotocol in SUBPROTOCOLS
            wanted = {ros_topic(name): spec.msgtype for name, spec in bus.TOPICS.items()} | DERIVED
            assert client.until(lambda: client.server_info and set(wanted) <= set(client.channels))
            assert client.server_info["op"] == "serverInfo" and "time" in client.server_info["capabilities"]
            for topic, msgtype in wanted.items():  # advertised from the start, with the recorder's schema
                channel = client.channels[topic]
                assert (channel["schemaName"], channel["encoding"]) == (msgtype, "cdr"), topic
                assert channel["schemaEncoding"] == "ros2msg" and channel["schema"] == msgs.msgdef(msgtype)
            decision_channel = client.channels["/lira/decision"]
            assert (decision_channel["encoding"], decision_channel["schemaEncoding"]) == (
                "json",
                "jsonschema",
            )
            _assert_every_object_spells_out_its_properties(json.loads(decision_channel["schema"]))

            client.subscribe("/scan", "/decision", "/lira/decision")
            assert client.until(
                lambda: all(len(client.received(t)) >= 5 for t in ("/scan", "/decision", "/lira/decision")),
                timeout=120,
            ), {t: len(client.received(t)) for t in ("/scan", "/decision", "/lira/decision")}
    finally:
        assert not stop_all(view, teach, driver), "a process did not stop on SIGTERM"
    scan = msgs.decode(client.received("/scan")[-1].payload, "sensor_msgs/msg/LaserScan")
    assert scan.header.frame_id == "laser" and len(scan.ranges) > 100
    frame = client.received("/decision")[-1]
    decision = msgs.decode(frame.payload, "lira_msgs/msg/Decision")
    assert decision.strategy == "lira" and frame.log_time == round(msgs.seconds(decision.stamp) * 1e9)
    shown = [json.loads(f.payload) for f in client.received("/lira/decision")]
    deciding = [d for d in shown if d["variance"]]
    assert deciding, "no decision with policies came through"
    schema = json.loads(client.channels["/lira/decision"]["schema"])  # advertised anew with the names
    _assert_every_object_spells_out_its_properties(schema)
    assert set(schema["properties"]["variance"]["properties"]) == set(deciding[-1]["variance"])
    for d in deciding:
        assert set(d["variance"]) == set(d["policy_linear"]) == set(d["confident"]) >= {"lidar", "camera"}
        assert d["source"] and d["theta"] == bus_config["learning"]["theta"]
        assert all(d["confident"][n] == (v < d["theta"]) for n, v in d["variance"].items())


def _assert_every_object_spells_out_its_properties(schema: dict, path: str = "") -> None:
    """What the apps' JSON schema parser needs (Foxglove Studio 1.x reads ``properties`` of each object)."""
    if schema.get("type") == "object":
        assert isinstance(schema.get("properties"), dict), f"{path or 'the schema'} has no properties"
        for name, field in schema["properties"].items():
            _assert_every_object_spells_out_its_properties(field, f"{path}.{name}")


@pytest.mark.parametrize("offered", [("foxglove.websocket.v1",), ("foxglove.sdk.v1",)])
def test_a_client_offering_either_name_of_the_protocol_connects(bus_config, offered) -> None:
    """foxglove.websocket.v1 alone is what Foxglove Studio 1.x and Lichtblick offer; foxglove.sdk.v1 alone,
    what a client of foxglove-sdk's own offers; the same v1 messages come under either."""
    with (
        bus.open_session(bus_config) as s,
        View(s, port=0) as view,
        FoxgloveClient(f"ws://127.0.0.1:{view.port}", subprotocols=offered) as client,
    ):
        assert client.subprotocol == offered[0]
        assert client.until(lambda: client.server_info and "/scan" in client.channels)
        client.subscribe("/scan")
        scans = s.publisher("scan")
        assert wait_for(lambda: view._channels["scan"].has_sinks())
        scans.put(example_message("scan", 5.0, 0))
        assert client.until(lambda: client.received("/scan"))
    assert client.received("/scan")[0].log_time == 5_000_000_000


def test_a_client_offering_neither_name_is_turned_away(bus_config) -> None:
    with (
        bus.open_session(bus_config) as s,
        View(s, port=0) as view,
        pytest.raises(InvalidStatus, match="400"),
    ):
        FoxgloveClient(f"ws://127.0.0.1:{view.port}", subprotocols=("chat",))


def test_a_late_client_gets_the_latched_channels_when_it_subscribes(bus_config) -> None:
    """The mounts were published before the view started and the course once, long before the client came
    (as a driver does at its start): it still gets each publisher's mounts, the course, the path and the
    robot, as foxglove_bridge delivers transient-local topics; and so does a second client after it."""
    from lira_hw import frames

    with bus.open_session(bus_config) as s, bus.open_session(bus_config) as driver:
        mounts = driver.publisher("tf_static")  # latched: its publisher keeps it for late subscribers
        mounts.put(frames.static_transforms(bus_config, 1.0))
        bumper = s.publisher("tf_static")  # another node's own mount
        bumper.put(msgs.tf_msg([msgs.transform_msg(1.0, "base_link", "bumper", (0.1, 0.0, 0.0), 0.0)]))
        with View(s, port=0) as view:
            pubs = {t: s.publisher(t) for t in ("course", "odom")}
            assert wait_for(lambda: all(p.matched for p in pubs.values()))
            pubs["course"].put(example_message("course", 0.0, 1))
            for k in range(10):
                pubs["odom"].put(_odom_at(2.0 + 0.1 * k, 0.1 * k, 0.0, 0.0))
            got = view.received
            assert wait_for(lambda: got["odom"] == 10 and got["tf_static"] == 2, 10), got
            assert wait_for(lambda: view.received["course"] == 1)
            for _ in range(2):  # a first late client, then a second
                with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client:
                    assert client.until(lambda: "/tf_static" in client.channels)
                    client.subscribe("/tf_static", "/course", "/path", "/robot")

                    def children():
                        return {
                            t.child_frame_id
                            for f in client.received("/tf_static")
                            for t in msgs.decode(f.payload, "tf2_msgs/msg/TFMessage").transforms
                        }

                    assert client.until(lambda: {"laser", "camera", "bumper"} <= children(), 10), children()
                    assert client.until(lambda: client.received("/course") and client.received("/robot"), 10)
                    assert client.until(lambda: _last_path_length(client, "/path") >= 10, 10)
    course = msgs.decode(client.received("/course")[-1].payload, "visualization_msgs/msg/MarkerArray")
    assert course.markers[0].header.frame_id == "map"


def _odom_at(t: float, x: float, y: float, yaw: float):
    return msgs.odometry_to_msg(Odometry(t, x, y, yaw, 0.1, 0.0))


def test_derived_frames_place_the_robot_in_the_map_and_draw_its_path(bus_config) -> None:
    with (
        bus.open_session(bus_config) as s,
        View(s, port=0) as view,
        FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client,
    ):
        assert client.until(lambda: {"/tf", "/path", "/course", "/robot"} <= set(client.channels))
        client.subscribe("/tf", "/path", "/ground_truth/path", "/course")
        pubs = {t: s.publisher(t) for t in ("odom", "ground_truth", "course")}
        assert wait_for(lambda: all(p.matched for p in pubs.values()))
        pubs["course"].put(example_message("course", 0.0, 1))
        # odometry drifted from the truth: 1 m behind and rotated by 90 degrees
        for k in range(20):
            t = 10.0 + 0.2 * k
            pubs["odom"].put(_odom_at(t, 0.1 * k, 0.0, 0.0))
            truth = example_message("ground_truth", t, k)
            truth.x, truth.y, truth.yaw = 0.0, 1.0 + 0.1 * k, math.pi / 2
            pubs["ground_truth"].put(truth)
            assert wait_for(lambda k=k: view.received["ground_truth"] > k)
        assert client.until(lambda: len(client.received("/course")) >= 1)

        def transforms():
            out = {}
            for f in client.received("/tf"):
                for tr in msgs.decode(f.payload, "tf2_msgs/msg/TFMessage").transforms:
                    out[(tr.header.frame_id, tr.child_frame_id)] = tr
            return out

        assert client.until(lambda: ("map", "odom") in transforms())
        assert client.until(lambda: _last_path_length(client, "/ground_truth/path") >= 10, 10)
    tf = transforms()
    assert {("odom", "base_link"), ("map", "odom")} <= set(tf)  # the mounts come on /tf_static
    map_odom = tf[("map", "odom")].transform
    # map -> odom maps the odometry's (x, 0) onto the true (0, 1 + x): a quarter turn, 1 m up
    assert (map_odom.translation.x, map_odom.translation.y) == pytest.approx((0.0, 1.0), abs=1e-6)
    q = map_odom.rotation
    assert yaw_of_quaternion(q.x, q.y, q.z, q.w) == pytest.approx(math.pi / 2)
    assert _last_path_length(client, "/path") >= 10  # poses every 5 cm of the 1.9 m driven
    course = msgs.decode(client.received("/course")[0].payload, "visualization_msgs/msg/MarkerArray")
    assert course.markers[0].header.frame_id == "map" and len(course.markers[0].points) > 10


def _last_path_length(client: FoxgloveClient, topic: str) -> int:
    frames = client.received(topic)
    return len(msgs.decode(frames[-1].payload, "nav_msgs/msg/Path").poses) if frames else 0


def test_a_stalled_viewer_never_holds_the_bus_back(bus_config) -> None:
    with bus.open_session(bus_config) as s, View(s, port=0) as view:
        stalled = FoxgloveClient(f"ws://127.0.0.1:{view.port}")
        assert stalled.until(lambda: "/image/compressed" in stalled.channels)
        stalled.subscribe("/image/compressed", "/decision")  # ...and never reads again
        images, decisions = s.publisher("image/compressed"), s.publisher("decision")
        assert wait_for(lambda: images.matched and decisions.matched)
        sent = threading.Event()

        def flood() -> None:  # decisions block on a congested link: they would stall here
            for i in range(400):
                images.put(example_message("image/compressed", 1.0 + 0.01 * i, i))
                decisions.put(example_message("decision", 1.0 + 0.01 * i, i))
            sent.set()

        threading.Thread(target=flood, daemon=True).start()
        assert sent.wait(120), "publishing stalled behind a viewer that does not read"
        assert wait_for(lambda: view.received["image/compressed"] + view.dropped >= 400, 60)
        with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as fresh:
            assert fresh.until(lambda: "/decision" in fresh.channels)
            fresh.subscribe("/decision")

            def answered() -> bool:  # until its subscription has reached the server
                decisions.put(example_message("decision", 99.0, 0))
                return fresh.until(lambda: fresh.received("/decision"), 0.5)

            assert wait_for(answered, 30)
        stalled.ws.close_socket()
    got = msgs.decode(fresh.received("/decision")[-1].payload, "lira_msgs/msg/Decision")
    assert msgs.seconds(got.stamp) == 99.0


def test_off_loopback_is_refused_unless_insecure(bus_config, capsys) -> None:
    argv = ["view", "--host", "0.0.0.0", *bus_args(bus_config)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "--insecure" in err and "ssh -L" in err


def test_a_missing_sdk_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)
    with pytest.raises(DriverNotAvailable, match=r"lira-hw\[view\]"):
        import_foxglove()


def test_decision_json_keeps_missing_variances_out_of_the_confident_set() -> None:
    from lira_hw.nodes.view import decision_json

    msg = msgs.decision_msg(
        3.0, policy_names=["novice", "lidar"], policy_variance=np.array([np.nan, 0.1]), theta=0.2
    )
    shown = decision_json(msg)
    assert shown["variance"] == {"novice": None, "lidar": 0.1}
    assert shown["confident"] == {"novice": False, "lidar": True}
    json.dumps(shown, allow_nan=False)  # what Foxglove parses: no NaN


def test_the_layout_shows_only_channels_the_view_advertises(bus_config) -> None:
    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    used: set[str] = set(panels["3D!lira"]["topics"])
    for panel in panels.values():
        for path in [p["value"] for p in panel.get("paths", [])] + [
            panel.get("path"),
            panel.get("topicPath"),
            panel.get("imageMode", {}).get("imageTopic"),
        ]:
            if path:
                used.add(path.split(".")[0])
    with (
        bus.open_session(bus_config) as s,
        View(s, port=0) as view,
        FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client,
    ):
        assert client.until(lambda: len(client.channels) == len(bus.TOPICS) + len(DERIVED) + 1)
    assert used <= set(client.channels), used - set(client.channels)
    assert {"/scan", "/path", "/course", "/robot", "/image/compressed", "/image", "/lira/decision"} <= used
    fields = {p["value"].split(".", 1)[1] for p in panels["Plot!confidence"]["paths"]}
    assert fields == {"variance.novice", "variance.lidar", "variance.camera", "theta"}


def test_a_port_in_use_is_a_clear_error(bus_config) -> None:
    with (
        bus.open_session(bus_config) as s,
        View(s, port=0) as first,
        pytest.raises(LiraError, match=f"cannot serve Foxglove on 127.0.0.1:{first.port}"),
    ):
        View(s, port=first.port).start()


def test_a_replayed_log_streams_like_the_live_bus(bus_config, tmp_path) -> None:
    from lira_hw.nodes.recorder import Recorder
    from lira_hw.nodes.replayer import Replayer

    path = tmp_path / "sim.mcap"
    with bus.open_session(bus_config) as s:
        with Recorder(s, path, topics=["clock", "scan", "decision"]) as rec:
            pubs = {t: s.publisher(t) for t in ("scan", "clock", "decision")}
            assert wait_for(lambda: all(p.matched for p in pubs.values()))
            for k in range(5):
                t = 0.2 * k
                pubs["scan"].put(example_message("scan", t, k))
                pubs["clock"].put(msgs.clock_msg(t))
                pubs["decision"].put(example_message("decision", t, k))
            assert rec.wait_written({"decision": 5, "scan": 5, "clock": 5}, timeout=30)
        with View(s, port=0) as view, FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client:
            assert client.until(lambda: "/lira/decision" in client.channels)
            client.subscribe("/scan", "/lira/decision")
            # a teach node's first decision names its policies: the channel comes anew with them, and
            # the client subscribes to it again
            pubs["decision"].put(example_message("decision", 0.0, 0))
            assert wait_for(lambda: view._policies)
            assert client.until(lambda: view._decision.has_sinks() and view._channels["scan"].has_sinks())
            Replayer(s, path, as_fast_as_possible=True).run()
            assert client.until(lambda: len(client.received("/lira/decision")) == 5, 30)
            assert client.until(lambda: len(client.received("/scan")) == 5, 30)
            last = round(0.2 * 4 * 1e9)  # the server's clock follows the log: its last time comes too
            assert client.until(lambda: bool(client.times) and max(client.times) == last, 30), client.times
    replayed = client.received("/lira/decision")
    stamps = [round(0.2 * k * 1e9) for k in range(5)]
    assert [f.log_time for f in replayed] == stamps  # the log's sim time
    assert [json.loads(f.payload)["stamp"] for f in replayed] == pytest.approx([0.2 * k for k in range(5)])
