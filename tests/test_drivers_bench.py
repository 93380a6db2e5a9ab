"""``lira-hw bench drivers --json`` runs end to end on a short budget and reports its figures."""

from __future__ import annotations

import json

from lira_hw.cli import main


def test_bench_drivers_reports_throughput_beside_pypi(capsys):
    argv = ["bench", "drivers", "--json", "--samples", "7200", "--seconds", "0.3", "--commands", "10"]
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
