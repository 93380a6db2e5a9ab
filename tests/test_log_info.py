"""``lira-hw log info`` and ``lira_hw.logs`` on complete logs and on logs cut inside their last chunk."""

from __future__ import annotations

import json
from collections import Counter

import pytest
from mcap.reader import make_reader
from test_record import publish, wait_written

from lira_hw import bus, cli, msgs
from lira_hw.logs import Log, LogNotFound
from lira_hw.nodes.recorder import McapFile, Recorder
from tools.bench.record import example_message
from tools.logs.info import describe


def test_info_counts_topics_rates_and_labels(bus_config, tmp_path, capsys):
    path = tmp_path / "teach.mcap"
    n = 30
    with bus.open_session(bus_config) as s, Recorder(s, path, topics=["decision", "scan"]) as rec:
        sent = publish(s, ["decision", "scan"], n)
        wait_written(rec, 2 * n)
    decisions = [msgs.decode(d, "lira_msgs/msg/Decision") for d in sent["decision"]]
    expected_labels = Counter(d.label_source for d in decisions if d.labelled)
    assert len(expected_labels) == 2  # the example varies who labels

    info = describe(Log(path))
    assert info["complete"] and info["messages"] == 2 * n and info["compression"] == ["lz4"]
    assert info["topics"]["/decision"]["type"] == "lira_msgs/msg/Decision"
    assert info["topics"]["/scan"] == {
        "type": "sensor_msgs/msg/LaserScan",
        "count": n,
        "rate_hz": pytest.approx(n / info["duration"]),
    }
    labels = info["labels"]
    assert labels["ticks"] == n
    assert labels["labelled"] == dict(expected_labels)
    assert labels["labelled_total"] == sum(d.labelled for d in decisions)
    assert labels["queried"] == sum(d.queried for d in decisions)
    assert labels["acted"] == dict(Counter(d.source for d in decisions))

    assert cli.main(["log", "info", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["labels"] == labels
    assert cli.main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "/decision" in out and f"labels      {labels['labelled_total']}" in out


def _cut_log(tmp_path, n: int = 200):
    """A complete log of ``n`` odometry messages in small chunks, and its chunk indexes."""
    path = tmp_path / "full.mcap"
    f = McapFile(path, "zstd", chunk_size=3000)
    for i in range(n):
        f.write("odom", "nav_msgs/msg/Odometry", i, i, msgs.encode(example_message("odom", float(i), i)))
    f.close()
    with path.open("rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    return path, chunks


@pytest.mark.parametrize("torn", [True, False], ids=["inside-a-chunk", "at-a-chunk-boundary"])
def test_a_log_cut_short_reads_back_all_complete_chunks(tmp_path, torn):
    full, chunks = _cut_log(tmp_path)
    assert len(chunks) > 5
    last = chunks[4]
    cut = last.chunk_start_offset + (last.chunk_length // 2 if torn else 0)
    path = tmp_path / "cut.mcap"
    path.write_bytes(full.read_bytes()[:cut])
    expected = chunks[3].message_end_time + 1  # log time i: the messages of the four whole chunks
    log = Log(path)
    stamps = [msgs.stamp_of(msg) for _, msg in log.messages()]
    assert stamps == [float(i) for i in range(expected)]
    assert log.truncated == [path]
    info = describe(Log(path))
    assert not info["complete"] and info["messages"] == expected and info["chunks"] == 4
    assert info["compression"] == ["zstd"]


def test_missing_log_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(LogNotFound):
        Log(tmp_path / "nothing.mcap")
    assert cli.main(["log", "info", str(tmp_path / "nothing.mcap")]) == 2
    assert "no MCAP log" in capsys.readouterr().err


def test_a_directory_of_split_files_is_one_log(tmp_path):
    for k in range(3):
        f = McapFile(tmp_path / "rec" / f"run_{k}.mcap")
        for i in range(4):
            t = 10 * k + i
            f.write("clock", "rosgraph_msgs/msg/Clock", t, t, msgs.encode(msgs.clock_msg(float(t))))
        f.close()
    log = Log(tmp_path / "rec")
    assert [p.name for p in log.files] == ["run_0.mcap", "run_1.mcap", "run_2.mcap"]
    assert [msgs.stamp_of(m) for _, m in log.messages(["/clock"])] == [
        10.0 * k + i for k in range(3) for i in range(4)
    ]
    summary = log.summary()
    assert summary.messages == 12 and not summary.truncated and summary.duration == pytest.approx(23e-9)
