"""``lira-hw bench bus`` runs end to end (short) and agrees with mcap_ros2 byte for byte.

Figures are printed by the benchmark itself; nothing here asserts a speed.
"""

from __future__ import annotations

import json

from lira_hw import cli


def test_bench_bus_json_reports_every_figure(capsys) -> None:
    args = ["bench", "bus", "--json", "--duration", "0.5", "--codec-repeat", "5"]
    assert cli.main(args) == 0
    report = json.loads(capsys.readouterr().out)
    for key in (
        "scan_latency_p50_ms",
        "scan_latency_p99_ms",
        "scan_latency_p50_ms_ros2",
        "ros2_attachment_us",
        "ros2_check_us",
        "image_latency_p99_ms",
        "scan_encode_us",
        "scan_encode_us_mcap_ros2",
    ):
        assert report[key] > 0, key
    for topic, row in [*report["latency"].items(), *report["latency_ros2"].items()]:
        # sensor topics drop under congestion by design: a loaded machine may lose one, shown as a figure
        assert row["sent"] >= 4 and 0 < row["received"] <= row["sent"], topic
    assert all(row["same_bytes_as_mcap_ros2"] for row in report["codec"].values())
    assert report["codec"]["scan"]["bytes"] > 130 * 4 * 2  # 130 ranges and 130 intensities, float32


def test_bench_bus_tls_measures_tcp_and_mutual_tls_side_by_side(capsys) -> None:
    args = ["bench", "bus", "--tls", "--json", "--duration", "0.5", "--codec-repeat", "5"]
    assert cli.main(args) == 0
    report = json.loads(capsys.readouterr().out)
    links = {name: row["link"] for name, row in report["latency"].items()}
    assert links == {
        "image/compressed tcp": "tcp",
        "image/compressed tls": "tls",
        "scan tcp": "tcp",
        "scan tls": "tls",
    }
    assert report["latency"]["scan tls"]["peer_certificates"] == ["bench-teacher"]  # it really was TLS
    for topic, row in report["latency"].items():  # losses are figures of the run, shown in its table
        assert row["sent"] >= 4 and 0 < row["received"] <= row["sent"], topic
    assert set(report["tls_added_p50_ms"]) == {"scan", "image/compressed"}
