"""``lira-hw bench sim`` runs end to end and reports its figures (their size is for the bench, not here)."""

from __future__ import annotations

import argparse
import json

from tools.bench import sim as bench_sim


def test_bench_sim_prints_one_json_object_with_both_realtime_factors(bus_config, tmp_path, capsys):
    parser = argparse.ArgumentParser()
    parser.add_argument("--json", action="store_true")
    bench_sim.add_arguments(parser)
    plot = tmp_path / "course.png"
    args = parser.parse_args(["--json", "--ticks", "20", "--course", "--plot", str(plot)])
    config = bus_config.with_overrides({"sim.world": "paper-course", "sim.length": 12.0})
    assert bench_sim.run(args, config) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["realtime_factor_inprocess"] > 0 and result["realtime_factor_lockstep"] > 0
    assert result["lockstep_timeouts"] == 0
    assert result["course_done"] and result["course_collisions"] == 0
    assert plot.stat().st_size > 10_000
