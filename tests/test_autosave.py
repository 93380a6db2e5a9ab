"""Autosave of the taught novice: when a correction ends, every ``teach.autosave`` seconds while it
changed, on close; resumed by the next teach node; a save cut between its two renames is put back."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import wait_for

from lira_hw import config as config_mod
from lira_hw.learning.policy import make_novice
from lira_hw.learning.policy_set import load_policy_set
from lira_hw.learning.strategy import make_strategy
from lira_hw.learning.two_scale_gp import TwoScaleGP
from lira_hw.nodes.autosave import Autosaver, resume


def _tick(label_source: str | None):
    """What ``Autosaver.on_tick`` reads of a tick: its decision's label and who gave it."""
    if label_source is None:
        return SimpleNamespace(decision=None)
    return SimpleNamespace(decision=SimpleNamespace(label=(0.1, 0.0), label_source=label_source))


def _teach(novice, n: int, rng) -> None:
    for _ in range(n):
        novice.gp.add(rng.normal(size=novice.gp.dim), np.array([0.5, 0.0]))


@pytest.fixture
def taught(policy_dir, tmp_path):
    config = config_mod.defaults().with_overrides({"teach.autosave": 3600.0})
    policies = load_policy_set(policy_dir, config)
    return config, policies, tmp_path / "taught"


def _saved_points(path: Path) -> int:
    return load_policy_set(path).novice.size


def test_a_correction_that_ends_is_saved_in_the_background(taught):
    config, policies, path = taught
    saver = Autosaver(path, policies.experts, policies.novice, config)
    rng = np.random.default_rng(0)
    try:
        for _ in range(3):
            _teach(policies.novice, 4, rng)
            saver.on_tick(_tick("human"))
        assert saver.saves == 0  # still correcting
        saver.on_tick(_tick("expert:lidar"))  # the person let go
        assert wait_for(lambda: saver.saves == 1, 60.0)
        assert _saved_points(path) == 12
        _teach(policies.novice, 5, rng)
    finally:
        saver.close()
    assert saver.saves == 2 and saver.last_ok and _saved_points(path) == 17  # and once more on close


def test_labels_are_saved_every_autosave_seconds_and_nothing_when_nothing_changed(taught):
    config, policies, path = taught
    saver = Autosaver(
        path, policies.experts, policies.novice, config.with_overrides({"teach.autosave": 0.05})
    )
    try:
        time.sleep(0.1)  # the period is over
        saver.on_tick(_tick(None))  # stale sensors: nothing learnt, nothing to save
        time.sleep(0.3)
        assert saver.saves == 0
        _teach(policies.novice, 3, np.random.default_rng(1))
        saver.on_tick(_tick("expert:camera"))  # a label from an expert
        assert wait_for(lambda: saver.saves == 1, 60.0)
    finally:
        saver.close()
    assert _saved_points(path) == 3


def test_a_new_teach_node_resumes_from_the_saved_set(taught, policy_dir):
    config, policies, path = taught
    _, origin = resume(policy_dir, path, config)
    assert origin == f"teaching from {policy_dir} (novice: 0 points)"
    _teach(policies.novice, 7, np.random.default_rng(2))
    Autosaver(path, policies.experts, policies.novice, config).close()
    resumed, origin = resume(policy_dir, path, config)
    assert origin == f"resuming from {path} (novice: 7 points)"
    np.testing.assert_array_equal(resumed.novice.gp.inputs, policies.novice.gp.inputs)


def test_a_two_scale_novice_is_saved_and_resumed_with_both_its_scales(taught, policy_dir):
    config, policies, path = taught
    config = config.with_overrides({"learning.novice_confidence_cap": 1.0})
    novice = make_novice(policies.experts, config)
    _teach(novice, 6, np.random.default_rng(4))
    novice.gp.confidence_gp.add(np.full(novice.gp.dim, 9.0), np.zeros(1))  # a view only it was unsure of
    Autosaver(path, policies.experts, novice, config).close()
    resumed, origin = resume(policy_dir, path, config)
    assert origin == f"resuming from {path} (novice: 6 points)"
    gp = resumed.novice.gp
    assert isinstance(gp, TwoScaleGP) and gp.confidence_gp.n == 7
    np.testing.assert_array_equal(gp.confidence_gp.inputs, novice.gp.confidence_gp.inputs)


def test_a_save_killed_between_its_renames_is_put_back(taught, policy_dir):
    config, policies, path = taught
    _teach(policies.novice, 4, np.random.default_rng(3))
    Autosaver(path, policies.experts, policies.novice, config).close()
    # What a kill between "old set aside" and "new set in place" leaves: the old set moved aside and
    # the unfinished new one in a temporary directory.
    aside = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
    os.rmdir(aside)
    os.rename(path, aside)
    Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    _, origin = resume(policy_dir, path, config)
    assert origin == f"resuming from {path} (novice: 4 points)"
    Autosaver(path, policies.experts, policies.novice, config).close()  # the new teach node's
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_the_doubts_learnt_while_teaching_are_saved_and_resumed_the_experts_too(taught, policy_dir):
    config, policies, path = taught
    config = config.with_overrides({"learning.doubt_lengthscale_cap": 1.0})
    strategy = make_strategy("lira", policies.experts, make_novice(policies.experts, config), config)
    rng = np.random.default_rng(5)
    views = {e.name: rng.normal(size=e.gp.dim) for e in policies.experts}
    for expert in policies.experts:  # each shown wrong at a view of its own
        expert.doubt.learn(views[expert.name], True, 0.2)
    strategy.novice.doubt.learn(np.zeros(strategy.novice.gp.dim), True, 0.2)
    saver = Autosaver(path, policies.experts, strategy.novice, config)
    saver.request("a test")
    for expert in policies.experts:  # more outcomes after that save: the last one, on close, has them
        expert.doubt.learn(-views[expert.name], False, 0.2)
    saver.close()  # and the last save has it all
    resumed, _ = resume(policy_dir, path, config)
    for before, after in zip(policies.experts, resumed.experts, strict=True):
        assert after.doubt.n == 2
        assert after.doubt.at(views[before.name]) == pytest.approx(before.doubt.at(views[before.name]))
    assert resumed.novice.doubt.n == 1 and resumed.novice.doubt.at(np.zeros(strategy.novice.gp.dim)) > 0.49
