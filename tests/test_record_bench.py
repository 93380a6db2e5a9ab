"""``lira-hw bench record`` runs end to end (publisher and recorder processes) and reports its figures."""

from __future__ import annotations

import json

from lira_hw import cli


def test_bench_record_reports_drops_rate_and_cpu(capsys, monkeypatch):
    argv = ["bench", "record", "--duration", "1", "--compression", "lz4", "--json"]
    monkeypatch.setattr("sys.argv", ["lira-hw", *argv])  # the bench command reads sys.argv
    assert cli.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    sent, recorded = report["sent_by_topic_lz4"], report["recorded_by_topic_lz4"]
    assert set(sent) == {"scan", "image/compressed", "image", "joy", "odom"}
    assert sent["joy"] > sent["scan"] > 0  # 50 Hz against 10 Hz
    assert report["dropped_lz4"] == sum(max(0, n - recorded.get(t, 0)) for t, n in sent.items())
    assert report["recorded_lz4"] == sum(recorded.values()) > 0
    assert report["recorder_cpu_percent_lz4"] > 0 and report["mb_per_s_lz4"] > 0
