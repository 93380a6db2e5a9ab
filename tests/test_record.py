"""The recorder over a real zenoh session: every bus topic type into ROS 2-profile MCAP, read back by
``mcap_ros2`` and ``rosbags``; splitting; malformed and dropped messages counted."""

from __future__ import annotations

import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_for
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from lira_hw import bus, cli, msgs
from lira_hw.logs import Log
from lira_hw.nodes.recorder import Recorder
from tools.bench.record import example_message


def publish(session: bus.Session, topics: list[str], n: int, t0: float = 1000.0) -> dict[str, list[bytes]]:
    """Publish ``n`` example messages on each topic, interleaved; the CDR bytes sent, by topic."""
    pubs = {t: session.publisher(t) for t in topics}
    deadline = time.monotonic() + 5
    while not all(p.matched for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.02)
    sent: dict[str, list[bytes]] = {t: [] for t in topics}
    for i in range(n):
        for t in topics:
            data = msgs.encode(example_message(t, t0 + 0.01 * i, i))
            pubs[t].put_raw(data)
            sent[t].append(data)
        time.sleep(0.002)
    return sent


def wait_written(rec: Recorder, total: int, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while rec.stats.written.total() + rec.stats.malformed.total() < total and time.monotonic() < deadline:
        time.sleep(0.02)


def test_every_topic_type_decodes_with_mcap_ros2_and_rosbags(bus_config, tmp_path):
    path = tmp_path / "mix.mcap"
    topics = list(bus.TOPICS)
    n = 6
    for slow in ("image/compressed", "course"):  # made once, not while the recorder awaits the clock
        example_message(slow, 0.0, 0)
    with bus.open_session(bus_config) as s, Recorder(s, path) as rec:
        sent = publish(s, topics, n)
        wait_written(rec, n * len(topics))
    stats = rec.stats
    assert stats.written == Counter(dict.fromkeys(topics, n))
    assert not stats.dropped and not stats.malformed
    clock_times = {
        round(msgs.seconds(msgs.decode(d, "rosgraph_msgs/msg/Clock").clock) * 1e9) for d in sent["clock"]
    }

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == n * len(topics)
        assert {c.compression for c in summary.chunk_indexes} == {"lz4"}
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {f"/{t}" for t in topics}
        for t in topics:
            channel = by_topic[f"/{t}"]
            schema = summary.schemas[channel.schema_id]
            msgtype = bus.TOPICS[t].msgtype
            assert (schema.name, schema.encoding, channel.message_encoding) == (msgtype, "ros2msg", "cdr")
            assert schema.data.decode() == msgs.msgdef(msgtype)
            assert channel.metadata["topic_type_hash"] == msgs.type_hash(msgtype)
            assert "reliability: reliable" in channel.metadata["offered_qos_profiles"]
        decoded: dict[str, list] = {}
        for _schema, channel, message, obj in reader.iter_decoded_messages(log_time_order=False):
            t = channel.topic[1:]
            decoded.setdefault(t, []).append((message, obj))
    for t in topics:
        assert [m.data for m, _ in decoded[t]] == sent[t]
        assert [m.sequence for m, _ in decoded[t]] == list(range(1, n + 1))
        originals = [msgs.decode(d, bus.TOPICS[t].msgtype) for d in sent[t]]
        for (message, _obj), original in zip(decoded[t], originals, strict=True):
            stamp = msgs.stamp_of(original)
            if stamp is not None:  # publish time is the stamp
                assert message.publish_time == round(stamp * 1e9)
            assert message.log_time in clock_times  # a clock on the bus: log time is its latest time
    scan, scan0 = decoded["scan"][0][1], msgs.decode(sent["scan"][0], "sensor_msgs/msg/LaserScan")
    assert np.allclose(scan.ranges, scan0.ranges) and scan.header.frame_id == "laser"
    decision = decoded["decision"][3][1]
    assert decision.source == example_message("decision", 0, 3).source
    assert bytes(decoded["image/compressed"][0][1].data)[:2] == b"\xff\xd8"  # a JPEG

    with AnyReader([path]) as ar:
        conns = {c.topic: c for c in ar.connections}
        assert {c: (conns[c].msgtype, conns[c].msgcount) for c in conns} == {
            f"/{t}": (bus.TOPICS[t].msgtype, n) for t in topics
        }
        got: dict[str, list[bytes]] = {}
        for conn, _, raw in ar.messages():
            obj = ar.deserialize(raw, conn.msgtype)
            assert obj.__msgtype__ == conn.msgtype
            got.setdefault(conn.topic[1:], []).append(bytes(raw))
        gt = [ar.deserialize(r, "lira_msgs/msg/GroundTruth") for r in got["ground_truth"]]
    assert got == sent
    assert [g.x for g in gt] == [msgs.decode(d, "lira_msgs/msg/GroundTruth").x for d in sent["ground_truth"]]


def test_split_by_size_gives_numbered_files_that_read_back_as_one_log(bus_config, tmp_path):
    path = tmp_path / "run.mcap"
    with (
        bus.open_session(bus_config) as s,
        Recorder(s, path, topics=["scan", "odom"], chunk_size=4000, split_size=0.01) as rec,
    ):
        sent = publish(s, ["scan", "odom"], 40)
        wait_written(rec, 80)
    files = rec.files
    assert len(files) >= 3
    assert [f.name for f in files] == [f"run_{i}.mcap" for i in range(len(files))]
    assert not path.exists()
    log = Log(path)  # the recording's name finds its numbered files, in order
    assert log.files == files
    got: dict[str, list[bytes]] = {}
    for m in log.raw():
        got.setdefault(m.topic, []).append(m.data)
    assert got == sent
    counts = Counter()
    for f in files:
        with AnyReader([f]) as ar:
            counts.update({c.topic: c.msgcount for c in ar.connections})
    assert counts == {"/scan": 40, "/odom": 40}


def test_wait_written_waits_for_the_last_messages_in_flight(bus_config, tmp_path):
    with bus.open_session(bus_config) as s, Recorder(s, tmp_path / "tail.mcap", topics=["scan"]) as rec:
        publish(s, ["scan"], 3)
        assert rec.wait_written({"scan": 3}, timeout=5.0)
        assert not rec.wait_written({"scan": 4}, timeout=0.2)  # a fourth never comes
    assert len(list(Log(tmp_path / "tail.mcap").raw())) == 3


def test_malformed_messages_are_counted_and_not_written(bus_config, tmp_path):
    path = tmp_path / "bad.mcap"
    with bus.open_session(bus_config) as s, Recorder(s, path, topics=["scan", "joy"]) as rec:
        sent = publish(s, ["scan"], 3)
        s.zenoh.put(s.key("joy"), b"\x00\x01\x00\x00garbage")
        s.zenoh.put(s.key("scan"), sent["scan"][0][:20])  # truncated
        wait_written(rec, 5)
    assert rec.stats.malformed == {"joy": 1, "scan": 1}
    assert rec.stats.written == {"scan": 3}
    assert [m.data for m in Log(path).raw()] == sent["scan"]


def test_a_full_queue_drops_and_counts(bus_config, tmp_path, monkeypatch):
    release = threading.Event()
    write = Recorder._write

    def slow_write(self, *item):
        release.wait(5)
        return write(self, *item)

    monkeypatch.setattr(Recorder, "_write", slow_write)
    with (
        bus.open_session(bus_config) as s,
        Recorder(s, tmp_path / "q.mcap", topics=["joy"], queue_size=2) as rec,
    ):
        publish(s, ["joy"], 20)
        deadline = time.monotonic() + 5
        while rec.stats.dropped["joy"] < 20 - 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        release.set()
        wait_written(rec, 3)
    stats = rec.stats
    assert stats.dropped["joy"] == 20 - stats.written["joy"] > 0
    assert len(list(Log(tmp_path / "q.mcap").raw())) == stats.written["joy"]


def test_cli_records_for_a_duration_to_a_timestamped_file(bus_config, capsys):
    sets = [f"bus.port={bus_config['bus']['port']}", f"robot.name={bus_config['robot']['name']}"]
    logs = Path(bus_config["record"]["dir"])
    argv = ["record", "--duration", "0.3", "--topics", "scan", "--compression", "zstd"]
    assert cli.main([*argv, *[x for kv in sets for x in ("--set", kv)], "--set", f"record.dir={logs}"]) == 0
    files = list(logs.glob(f"{bus_config['robot']['name']}_*.mcap"))
    assert len(files) == 1 and str(files[0]) in capsys.readouterr().out
    summary = Log(files[0]).summary()
    assert summary.messages == 0 and not summary.truncated  # a finished, empty log


def test_split_by_time_starts_a_new_file_when_a_message_comes_after_the_period(bus_config, tmp_path):
    path = tmp_path / "timed.mcap"
    with bus.open_session(bus_config) as s, Recorder(s, path, topics=["clock"], split_time=0.3) as rec:
        sent = publish(s, ["clock"], 3)
        time.sleep(0.5)
        sent["clock"] += publish(s, ["clock"], 3, t0=2000.0)["clock"]
        wait_written(rec, 6)
    assert [f.name for f in rec.files] == ["timed_0.mcap", "timed_1.mcap"]
    assert [len(list(Log(f).raw())) for f in rec.files] == [3, 3]
    assert [m.data for m in Log(path).raw()] == sent["clock"]


def test_a_failing_disk_is_reported_at_close(bus_config, tmp_path, monkeypatch):
    from lira_hw.errors import LiraError
    from lira_hw.nodes import recorder as recorder_mod

    def full_disk(self, *args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recorder_mod.McapFile, "write", full_disk)
    with bus.open_session(bus_config) as s:
        rec = Recorder(s, tmp_path / "full.mcap", topics=["joy"]).start()
        publish(s, ["joy"], 3)
        deadline = time.monotonic() + 5
        while rec.error is None and time.monotonic() < deadline:
            time.sleep(0.02)
        with pytest.raises(LiraError, match="No space left"):
            rec.close()


def test_log_time_is_receipt_time_without_a_clock_and_sim_time_with_one(bus_config, tmp_path):
    wall, sim = tmp_path / "wall.mcap", tmp_path / "sim.mcap"
    with bus.open_session(bus_config) as s:
        with Recorder(s, wall) as rec:
            began = time.time_ns()
            publish(s, ["scan", "cmd_vel"], 5)
            wait_written(rec, 10)
            ended = time.time_ns()
        with Recorder(s, sim) as rec:  # a lockstep sim: sensors, then the tick's clock, then its decision
            pubs = {t: s.publisher(t) for t in ("scan", "clock", "decision")}
            assert wait_for(lambda: all(p.matched for p in pubs.values()))
            for k in range(5):  # one at a time, as the sim waits for each tick's answer
                for i, t in enumerate(pubs):
                    pubs[t].put(msgs.clock_msg(0.2 * k) if t == "clock" else example_message(t, 0.2 * k, k))
                    if k or i:  # (tick 0's scan waits in the recorder for the first clock)
                        assert wait_for(lambda n=3 * k + i + 1: rec.stats.written.total() == n, 10)
    assert all(began <= m.log_time <= ended for m in Log(wall).raw())
    got: dict[str, list[int]] = {}
    for m in Log(sim).raw():
        got.setdefault(m.topic, []).append(m.log_time)
    # each message carries the latest clock time (the first scan waited for the first clock)
    ticks = [round(0.2 * k * 1e9) for k in range(5)]
    assert got == {"scan": [0, *ticks[:-1]], "clock": ticks, "decision": ticks}
    summary = Log(sim).summary()
    assert summary.duration == pytest.approx(0.8)
