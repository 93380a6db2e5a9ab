"""``lira-hw experiment --scheduler``: runs spread over a Dask cluster give the labels local workers give.

A tiny setting (10 m courses, one obstacle, one teaching lap, no held-out laps) keeps it short; the
Dask side reuses the experts the local side trained, so only the 2 seeds x 3 strategies are redone.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from distributed import LocalCluster

from lira_hw import cli


def _argv(out: Path, *extra: str) -> list[str]:
    return [
        "--set",
        "sim.length=10",
        "--set",
        "sim.obstacles=1",
        "experiment",
        "--out",
        str(out),
        "--seeds",
        "2",
        "--laps",
        "1",
        "--heldout",
        "0",
        *extra,
    ]


def _labels(out: Path) -> dict[str, dict[str, int]]:
    return {p.stem: json.loads(p.read_text())["labels_by_source"] for p in (out / "runs").glob("*.json")}


def test_runs_over_a_dask_cluster_give_the_labels_of_local_workers(tmp_path, capsys):
    local, spread = tmp_path / "local", tmp_path / "dask"
    assert cli.main(_argv(local, "--workers", "2")) == 0
    assert len(_labels(local)) == 6
    spread.mkdir()
    shutil.copytree(local / "experts", spread / "experts")  # copy2: same files, same times, same key
    shutil.copy2(local / "experts.json", spread / "experts.json")
    capsys.readouterr()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert cli.main(_argv(spread, "--scheduler", cluster.scheduler_address)) == 0
    printed = capsys.readouterr().out
    assert "experts loaded" in printed and "the Dask cluster at" in printed and "computing 6" in printed
    assert _labels(spread) == _labels(local)


def test_a_scheduler_that_is_not_there_is_a_clear_error(tmp_path, capsys):
    argv = _argv(tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert cli.main(argv) == 2
    assert "no Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
