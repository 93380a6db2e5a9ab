"""Replay over a real zenoh session: the recorded messages come back, byte for byte, in order."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from test_record import publish, wait_written

from lira_hw import bus, cli
from lira_hw.logs import Log
from lira_hw.nodes.recorder import McapFile, Recorder
from lira_hw.nodes.replayer import Replayer

TOPICS = ["scan", "image/compressed", "joy", "decision", "cmd_vel"]


def record(config, path: Path, n: int = 12) -> dict[str, list[bytes]]:
    with bus.open_session(config) as s, Recorder(s, path, topics=TOPICS) as rec:
        sent = publish(s, TOPICS, n)
        wait_written(rec, n * len(TOPICS))
    assert rec.stats.written.total() == n * len(TOPICS)
    return sent


class Listener:
    """Raw payloads per topic and their arrival order across topics."""

    def __init__(self, session: bus.Session, topics: list[str]) -> None:
        self.got: dict[str, list[bytes]] = {t: [] for t in topics}
        self.order: list[str] = []
        self.lock = threading.Lock()
        for t in topics:
            session.subscribe_raw(t, self._on(t))

    def _on(self, topic: str):
        def on_sample(sample) -> None:
            with self.lock:
                self.got[topic].append(sample.payload.to_bytes())
                self.order.append(topic)

        return on_sample

    def wait(self, total: int, timeout: float = 5.0) -> None:
        deadline = time.monotonic() + timeout
        while len(self.order) < total and time.monotonic() < deadline:
            time.sleep(0.02)


def test_replay_republishes_the_same_messages_in_order(bus_config, tmp_path):
    path = tmp_path / "run.mcap"
    sent = record(bus_config, path)
    recorded_order = [m.topic for m in Log(path).raw()]
    with bus.open_session(bus_config) as s:
        listener = Listener(s, TOPICS)
        replayer = Replayer(s, path, rate=2.0)
        assert replayer.total == len(recorded_order)
        stats = replayer.run()
        listener.wait(len(recorded_order))
    assert stats.sent == {t: len(v) for t, v in sent.items()} and stats.passes == 1
    assert listener.got == sent
    # topics arrive on separate subscriber threads; within a topic the order is the log's, and the
    # interleaving across topics follows the recorded timing (the recorded order up to thread jitter)
    assert sorted(listener.order) == sorted(recorded_order)
    span = Log(path).summary().duration
    print(f"replayed {stats.sent.total()} messages of a {span:.3f} s log at rate 2 in {stats.elapsed:.3f} s")


def test_replay_as_fast_as_possible_of_chosen_topics_and_looped(bus_config, tmp_path):
    path = tmp_path / "run.mcap"
    sent = record(bus_config, path, n=8)
    with bus.open_session(bus_config) as s:
        listener = Listener(s, TOPICS)
        fast = Replayer(s, path, topics=["scan", "/joy"], as_fast_as_possible=True)
        stats = fast.run()
        listener.wait(16)
        assert stats.sent == {"scan": 8, "joy": 8}
        assert listener.got["scan"] == sent["scan"] and listener.got["joy"] == sent["joy"]
        assert not listener.got["decision"]

        looped = Replayer(s, path, topics=["decision"], loop=True, as_fast_as_possible=True)
        looped.run(lambda m: looped.stop() if looped.stats.sent.total() >= 3 * 8 else None)
        listener.wait(16 + 24)
    assert looped.stats.passes == 3 and looped.stats.sent == {"decision": 24}
    assert listener.got["decision"] == sent["decision"] * 3


def test_replay_skips_foreign_topics_and_types(bus_config, tmp_path):
    path = tmp_path / "foreign.mcap"
    f = McapFile(path)
    good = bytes.fromhex("00010000") + bytes(48)  # a Twist of zeros
    f.write("cmd_vel", "geometry_msgs/msg/Twist", 1, 1, good)
    f.write("chatter", "std_msgs/msg/String", 2, 2, bytes.fromhex("000100000300000068690000"))
    f.write("scan", "std_msgs/msg/String", 3, 3, bytes.fromhex("000100000300000068690000"))
    f.close()
    with bus.open_session(bus_config) as s:
        listener = Listener(s, ["cmd_vel", "scan"])
        stats = Replayer(s, path, as_fast_as_possible=True).run()
        listener.wait(1)
    assert stats.sent == {"cmd_vel": 1} and stats.skipped == {"chatter": 1, "scan": 1}
    assert listener.got == {"cmd_vel": [good], "scan": []}


def test_cli_replay(bus_config, tmp_path, capsys):
    path = tmp_path / "run.mcap"
    sent = record(bus_config, path, n=5)
    with bus.open_session(bus_config) as s:
        listener = Listener(s, TOPICS)
        sets = [
            "--set",
            f"bus.port={bus_config['bus']['port']}",
            "--set",
            f"robot.name={bus_config['robot']['name']}",
        ]
        assert cli.main(["replay", str(path), "--rate", "5", *sets]) == 0
        listener.wait(25)
    assert listener.got == sent
    assert "sent 25 messages on 5 topics" in capsys.readouterr().err
