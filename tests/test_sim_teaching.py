"""``lira-hw sim``, the main job, end to end on a short course with small experts."""

from __future__ import annotations

import json

import pytest

from lira_hw.cli import main
from lira_hw.logs import Log
from tools.teaching.laps import Lap, TickRecord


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
    # the side the lap alone kept to, as its recorded ground truth shows it
    alone = [m.distance for _, m in Log(out / "lap1_alone.mcap").messages(["ground_truth"])]
    assert summary["mean_offset_m"] == pytest.approx(sum(alone) / len(alone), abs=0.02)
    assert summary["labels_human"] + summary["labels_expert"] > 0
    assert (out / "trajectory.png").stat().st_size > 10_000
    assert (out / "offsets.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the offset along the course
    teach_log = Log(out / "lap1_teach.mcap")
    decisions = [m for _, m in teach_log.messages(["decision"])]
    labelled = [d for d in decisions if d.labelled]
    assert sum(d.label_source == "human" for d in labelled) == summary["labels_human"]
    assert len(labelled) - summary["labels_human"] == summary["labels_expert"]
    # the person's effort, as the log shows it: control passed to the human at each run of its ticks
    human = [d.source == "human" for d in decisions]
    runs = sum(1 for i, h in enumerate(human) if h and (i == 0 or not human[i - 1]))
    assert summary["handoffs"] == runs
    assert summary["human_seconds"] == pytest.approx(0.2 * sum(human), abs=0.1)
    assert summary["human_control_share"] == pytest.approx(sum(human) / len(decisions), abs=0.01)
    lap = summary["laps"][0]
    assert lap["handoffs"] == runs and lap["queries"] == summary["queries"]
    # the check on the scripted user: no livelock (held without progress at most reset_after), no reset
    assert 0.0 <= summary["longest_held_without_progress_s"] <= 8.0
    assert summary["ticks_held_without_progress"] >= 0 and summary["resets"] == lap["resets"] == 0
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


def ticks(rows: list[tuple[str, float]]) -> list[TickRecord]:
    """Ticks 0.2 s apart, each (who drove, progress along the course)."""
    return [TickRecord(0.2 * i, 0.0, 0.0, 0.0, p, source, False, "") for i, (source, p) in enumerate(rows)]


def test_a_lap_counts_hand_offs_time_at_the_gamepad_and_holds_without_progress():
    rows = [("novice", 0.0), ("human", 0.1), ("human", 0.2), ("novice", 0.3)]  # a brief correction
    rows += [("human", 0.4)] * 8 + [("human", 0.5), ("human", 0.6)]  # held 1.4 s still, then on
    rows += [("expert:lidar", 0.7), ("human", 0.7), ("human", 0.7)]
    lap = Lap(teaching=True, ticks=ticks(rows))
    assert lap.handoffs == 3
    assert lap.human_seconds == pytest.approx(0.2 * 14)
    assert lap.human_control_share == pytest.approx(14 / 17)
    assert lap.longest_held_without_progress == pytest.approx(1.4)  # taken at 0.4 m, still there 1.4 s on
    assert lap.ticks_held_without_progress == 3  # those of 1.0, 1.2 and 1.4 s in the long hold
    assert lap.success is False  # never finished
    done = Lap(teaching=True, ticks=ticks(rows), finished=True)
    assert done.success and not Lap(teaching=True, ticks=ticks(rows), finished=True, resets=1).success
