"""``lira-hw bench drivers --json`` runs end to end on a short budget and reports its figures: the decoders
beside PyPI's, and the driver and teach nodes measured as processes under their devices' load."""

from __future__ import annotations

import json

from lira_hw.cli import main


def test_bench_drivers_reports_throughput_beside_pypi(capsys):
    argv = [
        "bench",
        "drivers",
        "--json",
        "--part",
        "decode",
        "--samples",
        "7200",
        "--seconds",
        "0.3",
        "--commands",
        "10",
    ]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    for key in (
        "rplidar_samples_per_s",
        "rplidar_ratio_vs_pypi",
        "pypi_samples_per_s",
        "decode_standard_samples_per_s",
        "decode_express_samples_per_s",
        "decode_dense_samples_per_s",
    ):
        assert result[key] > 0
    for firmware in ("microros", "rosserial"):
        assert 0 < result[f"base_{firmware}_latency_p50_ms"] <= result[f"base_{firmware}_latency_p99_ms"]
        assert result[f"base_{firmware}_missed"] == 0
    assert result["rplidar_ratio_vs_pypi"] == result["rplidar_samples_per_s"] / result["pypi_samples_per_s"]


def test_bench_drivers_measures_the_nodes_under_their_devices_load(capsys):
    argv = ["bench", "drivers", "--json", "--part", "node", "--node-seconds", "2", "--novice-points", "60"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    served = {"camera": "image_compressed", "lidar": "scan", "base": "odom", "gamepad": "joy"}
    for device, topic in served.items():
        # measured: a node at 20 Hz may spend less than one 10 ms clock tick of CPU in the 2 s
        assert result[f"ours_{device}_cpu_percent"] >= 0 and result[f"ours_{device}_rss_mb"] > 20
        assert result[f"ours_{device}_{topic}_hz"] > 0  # the device's load was really there
        assert result[f"ours_all_{topic}_hz"] > 0
    assert sum(result[f"ours_{device}_cpu_percent"] for device in served) > 0
    assert result["teach_cpu_percent"] > 0 and result["teach_decision_hz"] > 0
