"""The experiment's reports from small fake run records: the corridor's tables beside the paper's
real-world figures, the person's effort, the sensitivity table with its computed orderings, and
runs keyed by their user so that one user's runs are never taken for another's."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from lira_hw import config as config_mod
from lira_hw.errors import ConfigError
from tools.experiment import command, reports
from tools.experiment import runs as experiment_runs
from tools.experiment.effort import effort_curve
from tools.experiment.sensitivity import write_sensitivity
from tools.teaching import keys
from tools.teaching.laps import Lap, TickRecord


def _lap(sources: list[str], teaching: bool = True, length: float = 24.0) -> Lap:
    """A lap along a straight course, a tick every 0.2 s and 0.04 m, driven by ``sources``."""
    ticks = [
        TickRecord(0.2 * i, 0.04 * i, 0.0, 0.1, 0.04 * i, s, False, "human" if s == "human" else "")
        for i, s in enumerate(sources)
    ]
    return Lap(teaching=teaching, ticks=ticks, finished=True, course_length=length, wall_time=1.0)


def _run(strategy: str, seed: int, human: int, rms: float, handoffs: int, expert: int = 0) -> dict:
    final = _lap(["novice"] * 10, teaching=False)
    return {
        "key": "k",
        "strategy": strategy,
        "seed": seed,
        "success": True,
        "labels_human": human,
        "labels_expert": expert,
        "labels_by_source": {"human": human, "expert:lidar": expert},
        "rms_distance_m": rms,
        "queries": 3,
        "query_ticks": 6,
        "teaching_laps": 1,
        "handoffs": handoffs,
        "human_seconds": human * 0.2,
        "human_control_share": 0.25,
        "interventions": {"asked": 3, "safety": 1, "stall": 0},
        "corrected_ticks": {"asked": 6, "safety": 2, "stall": 0},
        "unasked_over": {"novice": 1},
        "teaching_collisions": 0,
        "novice_points": human + expert,
        "effort_curve": {
            "distance_m": [0.0, 12.0, 24.0],
            "human_labels": [0, human // 2, human],
            "handoffs": [0, 1, handoffs],
        },
        "final_lap": reports.lap_to_json(final),
        "heldout": [
            {"seed": 1000, "success": True, "finished": True, "collisions": 0, "rms_distance_m": rms}
            | {"wall_time_s": 1.0, "sim_time_s": 10.0, "driving_time_s": 0.8}
        ],
        "laps": [{"sim_time_s": 10.0, "wall_time_s": 1.0, "driving_time_s": 0.8, "finished": True}],
        "wall_time_s": 60.0,
    }


EXPERTS = [
    {"sensor": "lidar", "world": "forest", "total_labels": 400, "success": True},
    {"sensor": "camera", "world": "corridor-empty", "total_labels": 300, "success": True},
]


def test_the_corridor_report_puts_the_papers_real_world_figures_beside_ours(tmp_path):
    config = config_mod.defaults().with_overrides({"sim.world": "corridor"})
    runs = [
        _run("no-expert", 0, 500, 0.30, 40),
        _run("lira", 0, 300, 0.25, 12, expert=80),
        _run("lira", 1, 340, 0.27, 14, expert=60),
    ]
    files = reports.write_results(tmp_path, config, EXPERTS, runs, ["no-expert", "lira"])
    assert files["results_md"] == tmp_path / "corridor.md" and not (tmp_path / "results.md").exists()
    md = files["results_md"].read_text()
    assert "| LidExpert | forest | 400 | 350 | 406 | yes |" in md  # Table I: sim and real-world columns
    assert "| CamExpert | corridor-empty | 300 | 455 | 378 | yes |" in md
    assert "| LIRA | 300.0 / 320.0 / 340.0 | 60.0 / 70.0 / 80.0 | 344 | 64 |" in md
    assert "| No Expert | 500.0 / 500.0 / 500.0 | 0.0 / 0.0 / 0.0 | not run | not run |" in md
    assert "mean 320 human and 70 expert labels (the paper's one real run: 344 and 64" in md
    # the person's effort: hand-offs, seconds at the gamepad, share, queries, labels per hand-off
    assert (
        "| LIRA | 13 (12-14) | 64 (60-68) | 25% (25%-25%) | 3 (3-3) | 320 (300-340) | 24.6 (24.3-25.0) |"
        in md
    )
    for name in ("corridor_human_labels.png", "corridor_effort.png", "corridor_offsets.png"):
        assert f"]({name})" in md
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "corridor.csv").read_text().splitlines()[0].count("handoffs") == 1


def test_effort_curve_counts_human_labels_and_handoffs_along_the_distance_taught():
    first = _lap(["novice"] * 5 + ["human"] * 3 + ["novice"] * 4 + ["human"] * 2 + ["novice"] * 6)
    second = _lap(["human"] * 2 + ["novice"] * 10)
    curve = effort_curve([first, second])
    assert curve["human_labels"][-1] == 7 and curve["handoffs"][-1] == 3
    assert curve["distance_m"][-1] == pytest.approx(0.04 * 19 + 0.04 * 11)  # the two laps' progress
    assert curve["human_labels"] == sorted(curve["human_labels"])  # cumulative


def test_sensitivity_orders_the_strategies_per_user_and_says_whether_the_order_holds(tmp_path):
    by_user = {
        "default user": [_run("no-expert", 0, 500, 0.30, 40), _run("lira", 0, 300, 0.25, 12)],
        "teacher.course_limit=0.3": [_run("no-expert", 0, 400, 0.20, 30), _run("lira", 0, 450, 0.22, 20)],
        "teacher.reaction=0.8": [_run("no-expert", 0, 600, 0.35, 50), _run("lira", 0, 320, 0.28, 15)],
    }
    md = write_sensitivity(tmp_path, "paper-course", by_user, ["no-expert", "lira"]).read_text()
    assert "[teacher.reaction=0.8](users/teacher.reaction=0.8/results.md)" in md
    assert "[default user](users/default-user/results.md)" in md
    lines = {
        line.split(":")[0]: line for line in md.splitlines() if line.startswith("- ") and "labels" in line
    }
    assert "human labels LIRA 300 < No Expert 500 (LIRA least)" in lines["- default user"]
    assert "RMS LIRA 0.250 < No Expert 0.300 (LIRA least)" in lines["- default user"]
    strict = lines["- teacher.course_limit=0.3"]
    assert "human labels No Expert 400 < LIRA 450 (LIRA not least: No Expert is)" in strict
    assert strict.count("the default user's order holds: **no**") == 2
    assert lines["- teacher.reaction=0.8"].count("the default user's order holds: **yes**") == 2
    assert (
        "| teacher.reaction=0.8 | LIRA | 1/1 | 320 (320-320) | 0 (0-0) | 15 (15-15) | 64 (64-64) | "
        "0.280 (0.280-0.280) |" in md
    )


def test_each_user_is_named_by_its_settings_and_a_sweep_of_another_key_is_refused():
    base = config_mod.defaults()
    found = command.users(base, ["teacher.course_limit=0.3", "teacher.reaction=0.8"])
    assert list(found) == ["default user", "teacher.course_limit=0.3", "teacher.reaction=0.8"]
    assert found["teacher.reaction=0.8"]["teacher"]["reaction"] == 0.8
    with pytest.raises(ConfigError, match="--sweep"):
        command.users(base, ["sim.length=10"])
    with pytest.raises(ConfigError, match=r"teacher\.reaction"):
        command.users(base, ["teacher.reaction=-1"])
    # the experts do not depend on the user, so every user is taught with the same experts
    assert keys.experts_key(base) == keys.experts_key(found["teacher.reaction=0.8"])
    assert keys.experts_key(base) != keys.experts_key(base.with_overrides({"teacher.hold": 2.0}))
    # nor on the keys only the novice reads: a novice or doubt setting keeps the stored experts
    novice = base.with_overrides(
        {"learning.doubt_lengthscale_cap": 1.0, "learning.novice_lengthscale_cap": 1.0}
    )
    assert keys.experts_key(novice) == keys.experts_key(base)
    assert keys.settings_key(novice) != keys.settings_key(base)  # but not its runs
    stored = json.loads((Path(__file__).parents[1] / "docs/results/experts.json").read_text())
    assert stored["key"] == keys.experts_key(base)  # the experts in docs/results are these


def test_the_runs_of_one_user_are_never_reused_for_another(tmp_path):
    base = config_mod.defaults()
    slow = base.with_overrides({"teacher.reaction": 0.8})
    jobs = [
        experiment_runs.Job("lira", 0, {}, str(tmp_path), 3, (), False, keys.settings_key(c, laps=3))
        for c in (base, slow)
    ]
    assert jobs[0].key != jobs[1].key and jobs[0].path != jobs[1].path  # kept side by side
    (jobs[0].run_dir / "policies").mkdir(parents=True)
    jobs[0].path.write_text(json.dumps({"key": jobs[0].key, "heldout": []}))
    assert experiment_runs.kept_result(jobs[0]) is not None
    assert experiment_runs.kept_result(jobs[1]) is None  # the slow user's run is still to be made


def test_the_report_says_whether_the_user_got_stuck():
    stuck = _run("lira", 0, 100, 0.3, 5) | {
        "longest_held_without_progress_s": 7.4,
        "ticks_held_without_progress": 105,
        "resets": 1,
    }
    free = _run("lira", 1, 100, 0.3, 5) | {
        "longest_held_without_progress_s": 1.6,
        "ticks_held_without_progress": 3,
    }
    (row,) = reports.stuck_table({"lira": [stuck, free]})
    assert row == ["LIRA", "7.4", "108", "1"]


def test_where_the_novice_was_unsure_is_kept_with_a_run_and_old_runs_still_load(tmp_path):
    from lira_hw import msgs
    from tools.teaching import laps

    unsure = msgs.decision_msg(1.0, policy_names=["novice", "lidar"], policy_variance=[0.35, 0.01], theta=0.2)
    sure = msgs.decision_msg(1.2, policy_names=["novice", "lidar"], policy_variance=[0.05, 0.5], theta=0.2)
    assert laps._novice_unsure(unsure) is True and laps._novice_unsure(sure) is False
    assert laps._novice_unsure(msgs.decision_msg(1.4)) is None and laps._novice_unsure(None) is None

    lap = _lap(["novice"] * 4, teaching=False)
    lap.ticks = [dataclasses.replace(t, novice_unsure=i == 2) for i, t in enumerate(lap.ticks)]
    kept = json.loads(json.dumps(reports.lap_to_json(lap)))
    assert [t.novice_unsure for t in reports.lap_from_json(kept).ticks] == [False, False, True, False]
    # a run kept before the field existed loads, with "not recorded"
    kept["fields"], kept["ticks"] = kept["fields"][:-1], [row[:-1] for row in kept["ticks"]]
    assert [t.novice_unsure for t in reports.lap_from_json(kept).ticks] == [None] * 4


def test_the_held_out_table_says_how_far_to_one_side_each_lap_kept():
    kept = _run("lira", 0, 100, 0.2, 3)
    lap = reports.lap_to_json(_lap(["novice"] * 10, teaching=False))  # 0.1 m left of the line throughout
    with_ticks = kept | {"heldout": [kept["heldout"][0] | {"lap": lap}]}
    (row,) = reports.heldout_table({"lira": [with_ticks]})
    assert row[-1] == "0.10 / 0.10 / 0.10"
    (row,) = reports.heldout_table({"lira": [kept]})  # a run kept without its held-out ticks
    assert row[-1] == "n/a"
    assert len(reports.HO_HEADER) == len(row)
