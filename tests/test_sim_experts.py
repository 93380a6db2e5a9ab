"""``lira-hw sim`` keeps the experts it trained while the settings and the demonstrators' laws that
shaped them hold, and trains anew when they do not; experts brought from elsewhere are kept."""

from __future__ import annotations

import json
import shutil

import pytest

from lira_hw import config as config_mod
from tools.teaching import keys
from tools.teaching.session import load_or_train_experts


class Trained(Exception):
    """Raised in place of training, which takes minutes: the test asks only whether it would train."""


@pytest.fixture
def trains(monkeypatch) -> None:
    def train(*args, **kwargs):
        raise Trained

    monkeypatch.setattr("tools.teaching.experts.train_and_store", train)


@pytest.fixture
def stored(policy_dir, tmp_path):
    where = tmp_path / "experts"
    shutil.copytree(policy_dir, where)
    return where


def _load(where, **kwargs):
    config = config_mod.defaults()
    return load_or_train_experts(config, where, retrain=False, say=lambda text: None, **kwargs)


def _record(where, key: str) -> None:
    keys.experts_meta(where).write_text(json.dumps({"key": key, "reports": []}))


def test_experts_trained_with_these_settings_are_loaded(stored, trains) -> None:
    _record(stored, keys.experts_key(config_mod.defaults()))
    experts, reports = _load(stored, own=True)
    assert sorted(e.name for e in experts) == ["camera", "lidar"] and reports == []


def test_experts_from_elsewhere_are_kept(stored, trains) -> None:
    experts, _ = _load(stored, own=False)  # no key recorded: a set the user brought with --policies
    assert len(experts) == 2


@pytest.mark.parametrize(("own", "key"), [(True, None), (True, "other"), (False, "other")])
def test_experts_of_other_settings_or_an_older_release_are_trained_anew(stored, trains, own, key) -> None:
    if key is not None:
        _record(stored, key)
    with pytest.raises(Trained):
        _load(stored, own=own)
