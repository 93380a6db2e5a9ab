"""``lira-hw sim``, the main job, end to end on a short course with small experts."""

from __future__ import annotations

import json

from lira_hw.cli import main
from lira_hw.logs import Log


def test_the_simulated_session_writes_its_summary_plot_logs_and_policies(tmp_path, bus_config, policy_dir):
    out = tmp_path / "run"
    summary_file = tmp_path / "summary.json"
    argv = [
        "sim",
        "--out",
        str(out),
        "--policies",
        str(policy_dir),
        "--laps",
        "1",
        "--json",
        str(summary_file),
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        "sim.length=12",
    ]
    assert main(argv) == 0
    summary = json.loads(summary_file.read_text())
    for key in ("success", "collisions", "labels_human", "labels_expert", "queries", "rms_distance_m"):
        assert key in summary
    assert summary["teaching_laps"] == 1
    assert summary["labels_human"] + summary["labels_expert"] > 0
    assert (out / "trajectory.png").stat().st_size > 10_000
    assert (out / "offsets.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the offset along the course
    teach_log = Log(out / "lap1_teach.mcap")
    decisions = [m for _, m in teach_log.messages(["decision"])]
    labelled = [d for d in decisions if d.labelled]
    assert sum(d.label_source == "human" for d in labelled) == summary["labels_human"]
    assert len(labelled) - summary["labels_human"] == summary["labels_expert"]
    assert (out / "policies" / "manifest.json").exists()


def test_the_session_teaches_in_the_corridor_when_asked(tmp_path, bus_config, policy_dir):
    out = tmp_path / "run"
    summary_file = tmp_path / "summary.json"
    argv = [
        *("sim", "--world", "corridor", "--out", str(out), "--policies", str(policy_dir)),
        *("--laps", "1", "--no-record", "--json", str(summary_file)),
        *("--set", f"bus.port={bus_config['bus']['port']}"),
    ]
    assert main(argv) == 0
    summary = json.loads(summary_file.read_text())
    assert summary["teaching_laps"] == 1 and summary["labels_human"] + summary["labels_expert"] > 0
    assert (summary["world"], summary["seed"]) == ("corridor", 0)
    assert (out / "offsets.png").stat().st_size > 10_000 and (out / "trajectory.png").stat().st_size > 10_000
