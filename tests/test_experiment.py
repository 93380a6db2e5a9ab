"""``lira-hw experiment``: experts, teaching runs in worker processes, results, and resuming a kept run.

The end-to-end test uses a tiny setting (10 m courses, one obstacle on the paper-course, one seed, two
strategies, one held-out seed) so that it stays well under the suite's budget; the CLI's ``--quick``
is the same code path on the 25 m course with two seeds.
"""

from __future__ import annotations

import csv
import json
import shutil

from lira_hw import cli
from lira_hw import config as config_mod
from tools.experiment import command, reports
from tools.experiment import runs as experiment_runs
from tools.teaching import keys
from tools.teaching.laps import Lap, TickRecord


def _argv(bus_config, out, *extra: str) -> list[str]:
    return [
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        f"robot.name={bus_config['robot']['name']}",
        "--set",
        "sim.length=10",
        "--set",
        "sim.obstacles=1",
        "experiment",
        "--out",
        str(out),
        "--seeds",
        "1",
        "--strategies",
        "no-expert",
        "lira",
        "--heldout",
        "1",
        *extra,
    ]


def test_experiment_writes_the_tables_and_resumes_without_recomputing(bus_config, tmp_path, capsys):
    out = tmp_path / "exp"
    rc = cli.main(_argv(bus_config, out, "--workers", "2"))
    first = capsys.readouterr().out
    assert "computing 2" in first

    runs = {p.stem: json.loads(p.read_text()) for p in (out / "runs").glob("*/*-seed*.json")}
    assert set(runs) == {"no-expert-seed0", "lira-seed0"}
    assert rc == 0  # results written: whether every novice learnt is a result, not a failure
    for r in runs.values():
        assert r["labels_human"] + r["labels_expert"] == sum(r["labels_by_source"].values())
        assert r["teaching_laps"] >= 1
        assert r["final_lap"]["ticks"] and not r["final_lap"]["teaching"]
        assert [h["seed"] for h in r["heldout"]] == [command.HELDOUT_BASE]
        assert (out / "runs" / r["key"] / f"{r['strategy']}-seed0" / "policies" / "manifest.json").exists()
    # No Expert learns from the human alone; LIRA takes labels from the experts too.
    assert runs["no-expert-seed0"]["labels_human"] > 0
    assert runs["no-expert-seed0"]["labels_expert"] == 0
    assert runs["lira-seed0"]["labels_expert"] > 0

    experts = json.loads((out / "experts.json").read_text())["reports"]
    assert {e["sensor"] for e in experts} == {"lidar", "camera"}
    assert all(e["total_labels"] > 0 for e in experts)

    md = (out / "results.md").read_text()
    for figure in ("350", "455", "0.23 / 0.29 / 0.33", "0.18 / 0.23 / 0.28", "Held-out"):
        assert figure in md
    assert "no numbers" in md  # Fig. 6 has no figures in the paper: said, not invented
    for r in runs.values():  # every intervention of the scripted user, with its reason
        assert set(r["interventions"]) == {"asked", "safety", "stall"}
        assert sum(lap["interventions"]["asked"] for lap in r["laps"]) == r["interventions"]["asked"]
        assert all(lap["step_timeouts"] == 0 for lap in r["laps"])  # lockstep never stepped on a timeout
        # who drove when it stepped in unasked: one source for each safety or stall intervention
        unasked = r["interventions"]["safety"] + r["interventions"]["stall"]
        assert sum(r["unasked_over"].values()) == unasked
        assert f"| {reports.PAPER_NAMES[r['strategy']]} | {unasked} |" in md
    assert "Who stepped in, and why" in md and "Lockstep periods stepped without" in md
    assert "## The person's effort" in md
    for r in runs.values():  # the effort curve ends where the run's totals are
        assert r["effort_curve"]["human_labels"][-1] == r["labels_human"]
        assert r["effort_curve"]["handoffs"][-1] == r["handoffs"] > 0
        assert 0 < r["human_control_share"] < 1 and r["human_seconds"] > 0
    for lap in (lap for r in runs.values() for lap in r["laps"]):  # driving is a part of the lap's wall time
        assert 0 < lap["driving_time_s"] <= lap["wall_time_s"]
    assert "per simulated second of driving" in md
    human = (runs["lira-seed0"]["labels_human"], runs["no-expert-seed0"]["labels_human"])
    verdict = "yes" if human[0] < human[1] else "no"
    assert f"Does LIRA need fewer human labels than No Expert? **{verdict}**" in md
    rms = runs["lira-seed0"]["rms_distance_m"]
    assert f"{rms:.3f} / {rms:.3f} / {rms:.3f}" in md  # the all-runs column, and the other if it drove alone

    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["kind"], r["strategy"]) for r in rows) == [
        ("heldout", "lira"),
        ("heldout", "no-expert"),
        ("teach", "lira"),
        ("teach", "no-expert"),
    ]
    teach = {r["strategy"]: r for r in rows if r["kind"] == "teach"}
    assert int(teach["no-expert"]["labels_human"]) == runs["no-expert-seed0"]["labels_human"]
    for png in ("human_labels.png", "effort.png", "offsets.png", "trajectories.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    kept = {p: p.stat().st_mtime_ns for p in [*(out / "runs").glob("*/*-seed*.json"), out / "experts.json"]}
    assert cli.main(_argv(bus_config, out, "--workers", "1")) == 0
    second = capsys.readouterr().out
    assert "experts loaded" in second
    assert "computed 0 runs, reused 2" in second
    assert {p: p.stat().st_mtime_ns for p in kept} == kept


def test_a_run_kept_under_other_settings_is_not_reused(tmp_path):
    base = config_mod.defaults()
    assert keys.settings_key(base) == keys.settings_key(base.with_overrides({"bus.port": 9999}))
    assert keys.settings_key(base) != keys.settings_key(base.with_overrides({"sim.length": 25.0}))
    job = experiment_runs.Job("lira", 3, {}, str(tmp_path), 3, (1000,), False, key="new")
    assert experiment_runs.kept_result(job) is None
    (job.run_dir / "policies").mkdir(parents=True)
    lap = {"seed": 1000, "success": True}
    kept = {"key": "new", "strategy": "lira", "seed": 3, "heldout": [lap, {"seed": 1001}]}
    job.path.write_text(json.dumps(kept | {"key": "old"}))
    assert experiment_runs.kept_result(job) is None
    job.path.write_text(json.dumps(kept))
    assert experiment_runs.kept_result(job) == kept | {"heldout": [lap]}  # only the held-out seeds asked for
    job.path.write_text(json.dumps(kept | {"heldout": []}))  # taught, but a held-out lap still to drive
    assert experiment_runs.kept_result(job) is None
    job.path.write_text('{"key": "new", "strat')  # a torn file is recomputed, not a crash
    assert experiment_runs.kept_result(job) is None


def test_a_kept_lap_comes_back_as_the_same_lap():
    ticks = [
        TickRecord(
            0.2 * i, 0.1 * i, 0.01 * i, 0.05 * (-1) ** i, 0.1 * i, "novice", i == 2, "human" if i else ""
        )
        for i in range(5)
    ]
    lap = Lap(teaching=False, ticks=ticks, collisions=1, finished=True, course_length=10.0, wall_time=2.5)
    back = reports.lap_from_json(json.loads(json.dumps(reports.lap_to_json(lap))))
    assert back == lap
    assert back.rms_distance == lap.rms_distance and back.labels == lap.labels


def test_findings_compare_lira_with_the_baselines_on_the_same_seeds():
    def run(strategy, seed, human, rms, expert=0):
        return {
            "strategy": strategy,
            "seed": seed,
            "labels_human": human,
            "labels_expert": expert,
            "rms_distance_m": rms,
            "success": True,
            "heldout": [{"success": True}, {"success": seed == 0}],
        }

    runs = [
        run("no-expert", 0, 300, 0.20),
        run("no-expert", 1, 100, 0.20),
        run("averaging", 0, 50, 0.10),
        run("averaging", 1, 60, 0.30),
        run("averaging", 2, 60, 0.01),  # no LIRA run on seed 2: not compared
        run("lira", 0, 120, 0.15, expert=40),
        run("lira", 1, 140, 0.22, expert=60),
    ]
    lines = reports.findings(reports.by_strategy(runs, command.STRATEGIES))
    assert (
        "fewer human labels than No Expert? **yes**: mean 130 vs 200 (ratio 0.65); lower on 1 of 2"
        in lines[0]
    )
    assert (
        "fewer human labels than Expert Averaging? **no**: mean 130 vs 55 (ratio 2.36); lower on 0 of 2"
        in lines[1]
    )
    assert "lower RMS distance than Expert Averaging? **yes**: mean 0.185 vs 0.2" in lines[3]
    assert "experts: 28% (100 of 360)" in lines[4]
    assert "No Expert 2/2, Expert Averaging 3/3, LIRA 2/2" in lines[5]
    assert "No Expert 3/4, Expert Averaging 4/6, LIRA 3/4" in lines[6]


def test_kept_experts_copied_elsewhere_keep_their_runs_and_other_experts_do_not(tmp_path):
    from tools.experiment.command import _experts_key

    kept = tmp_path / "experts"
    kept.mkdir()
    (tmp_path / "experts.json").write_text('{"key": "k"}')
    for name in ("manifest.json", "gp-lidar.npz"):
        (kept / name).write_bytes(name.encode() * 100)
    key = _experts_key(kept)
    copy = tmp_path / "elsewhere" / "experts"
    shutil.copytree(kept, copy, copy_function=shutil.copyfile)  # new files, new mtimes, same bytes
    shutil.copy(tmp_path / "experts.json", copy.with_suffix(".json"))
    assert key and _experts_key(copy) == key
    (copy / "gp-lidar.npz").write_bytes(b"retrained")
    assert _experts_key(copy) != key
    assert _experts_key(tmp_path / "none") == ""
