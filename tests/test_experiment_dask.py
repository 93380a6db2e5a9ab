"""``lira-hw experiment --scheduler``: runs spread over a Dask cluster give the labels local workers give.

A tiny setting (10 m courses, one obstacle, one teaching lap, no held-out laps) keeps it short, and
both sides start from the same small experts (conftest's ``policy_dir``, kept as the experiment keeps
trained ones), so only the 3 strategies of 1 seed run, once on local workers and once on Dask.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from distributed import LocalCluster

from lira_hw import cli
from lira_hw import config as config_mod
from tools.teaching import keys

SETTINGS = ["sim.length=10", "sim.obstacles=1"]


def _argv(out: Path, *extra: str) -> list[str]:
    return [
        *(arg for setting in SETTINGS for arg in ("--set", setting)),
        "experiment",
        "--out",
        str(out),
        "--seeds",
        "1",
        "--laps",
        "1",
        "--heldout",
        "0",
        *extra,
    ]


def _labels(out: Path) -> dict[str, dict[str, int]]:
    return {
        f"{p.parent.name}/{p.stem}": json.loads(p.read_text())["labels_by_source"]
        for p in (out / "runs").glob("*/*-seed*.json")
    }


def _with_experts(out: Path, policies: Path) -> Path:
    """``out`` holding ``policies`` as experts trained under the experiment's settings."""
    config = config_mod.load(None, SETTINGS).with_overrides({"sim.world": "paper-course"})
    shutil.copytree(policies, out / "experts")  # copy2: the same times, so the same experts' key
    reports = [
        {"sensor": s, "world": w, "total_labels": 150, "labels": [150], "success": True}
        for s, w in (("lidar", "forest"), ("camera", "line"))
    ]
    (out / "experts.json").write_text(json.dumps({"key": keys.experts_key(config), "reports": reports}))
    return out


def test_runs_over_a_dask_cluster_give_the_labels_of_local_workers(tmp_path, policy_dir, capsys):
    local, spread = (
        _with_experts(tmp_path / "local", policy_dir),
        _with_experts(tmp_path / "dask", policy_dir),
    )
    assert cli.main(_argv(local, "--workers", "2")) == 0
    assert len(_labels(local)) == 3
    assert "experts loaded" in capsys.readouterr().out
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert cli.main(_argv(spread, "--scheduler", cluster.scheduler_address)) == 0
    printed = capsys.readouterr().out
    assert "experts loaded" in printed and "the Dask cluster at" in printed and "computing 3" in printed
    assert _labels(spread) == _labels(local)


def test_a_scheduler_that_is_not_there_is_a_clear_error(tmp_path, capsys):
    argv = _argv(tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert cli.main(argv) == 2
    assert "no Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err


def test_a_sweep_of_users_runs_over_a_dask_cluster_as_on_local_workers(tmp_path, policy_dir, capsys):
    sweep = ("--strategies", "lira", "--sweep", "teacher.reaction=0.8")
    local, spread = (
        _with_experts(tmp_path / "local", policy_dir),
        _with_experts(tmp_path / "dask", policy_dir),
    )
    assert cli.main([*_argv(local, "--workers", "2"), *sweep]) == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert cli.main([*_argv(spread, "--scheduler", cluster.scheduler_address), *sweep]) == 0
    assert "computing 2" in capsys.readouterr().out  # one run per user, neither taken for the other
    assert len(_labels(local)) == 2 and _labels(spread) == _labels(local)
    for out in (local, spread):
        md = (out / "sensitivity.md").read_text()
        assert "- default user: human labels LIRA" in md and "- teacher.reaction=0.8: human labels LIRA" in md
        assert (out / "users" / "teacher.reaction=0.8" / "results.md").exists()
        assert not (out / "results.md").exists()  # a sweep leaves OUT's own report alone
