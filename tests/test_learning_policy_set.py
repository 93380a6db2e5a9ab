"""Policy sets on disk: they round-trip, replace a good set only with a good one, and name what is wrong."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.errors import PolicyError
from lira_hw.learning import synthetic
from lira_hw.learning.encoders import train_encoder
from lira_hw.learning.gp import Hyperparameters, OnlineGP
from lira_hw.learning.policy import GPPolicy, action_scale, encode_views, make_novice, new_doubt
from lira_hw.learning.policy_set import load_policy_set, save_policy_set

CONFIG = config_mod.defaults()


@pytest.fixture(scope="module")
def views():
    rng = np.random.default_rng(0)
    lidar, lidar_actions = synthetic.lidar_demos(120, CONFIG, rng)
    camera, camera_actions = synthetic.camera_demos(120, CONFIG, rng)
    return {"lidar": (lidar, lidar_actions), "camera": (camera, camera_actions)}


@pytest.fixture(scope="module")
def policies(views):
    """Experts on briefly trained encoders with fixed hyperparameters, a novice taught some labels."""
    experts = []
    for sensor, (v, actions) in views.items():
        encoder = train_encoder(sensor, v, 8, seed=0, epochs=2)
        hyper = Hyperparameters(np.full(8, 1.5), 0.5, 0.01)
        gp = OnlineGP(hyper, 2, 2000, encoder.encode(v), actions / action_scale(CONFIG))
        experts.append(GPPolicy(sensor, {sensor: encoder}, gp, action_scale(CONFIG)))
    novice = make_novice(experts, CONFIG)
    _teach(novice, views)
    return experts, novice


def _teach(novice, views) -> None:
    for i in range(5):
        novice.update({s: views[s][0][i * 10] for s in views}, [0.1, 0.2 * i], 0.4)


def obs_at(views, i):
    return {sensor: views[sensor][0][i] for sensor in views}


@pytest.mark.parametrize("confidence_cap", [0.0, 1.0])
def test_round_trip_gives_the_same_predictions(tmp_path, views, policies, confidence_cap):
    experts, novice = policies
    if confidence_cap:  # a novice whose confidence has lengthscales of its own (TwoScaleGP)
        novice = make_novice(
            experts, CONFIG.with_overrides({"learning.novice_confidence_cap": confidence_cap})
        )
        _teach(novice, views)
    save_policy_set(tmp_path / "set", experts, novice, CONFIG)
    loaded = load_policy_set(tmp_path / "set", CONFIG)
    assert [e.name for e in loaded.experts] == ["lidar", "camera"] and loaded.novice.size == novice.size
    for before, after in zip([*experts, novice], [*loaded.experts, loaded.novice], strict=True):
        for i in (3, 77):
            p, q = before.predict(obs_at(views, i)), after.predict(obs_at(views, i))
            np.testing.assert_allclose(q.action, p.action, rtol=0, atol=1e-12)
            assert q.variance == pytest.approx(p.variance, abs=1e-12)
    assert type(loaded.novice.gp) is type(novice.gp)
    if confidence_cap:
        assert loaded.novice.gp.confidence.to_dict() == novice.gp.confidence.to_dict()
        assert loaded.novice.gp.confidence_gp.n == novice.gp.confidence_gp.n
    manifest = loaded.manifest
    assert manifest["format"] == 1 and {"numpy", "torch", "python"} <= set(manifest["versions"])
    assert manifest["config"]["learning"]["theta"] == CONFIG["learning"]["theta"]


class _Feature:
    sensor, latent = "lidar", 8

    def encode(self, views):
        return np.asarray(views)[:, :8]


def test_a_failed_write_never_replaces_a_good_set(tmp_path, policies, monkeypatch):
    experts, novice = policies
    target = tmp_path / "set"
    save_policy_set(target, experts, novice, CONFIG)
    good = (target / "manifest.json").read_text()
    untrained = GPPolicy("lidar", {"lidar": _Feature()}, experts[0].gp, experts[0].action_scale)
    with pytest.raises(PolicyError, match="not a trained Encoder"):
        save_policy_set(target, [untrained, experts[1]], novice, CONFIG)

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", disk_full)
    with pytest.raises(OSError, match="No space"):
        save_policy_set(target, experts, make_novice(experts, CONFIG), CONFIG)
    monkeypatch.undo()
    assert (target / "manifest.json").read_text() == good
    assert load_policy_set(target, CONFIG).novice.size == novice.size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temporary directory left


def test_a_good_set_replaces_the_old_one(tmp_path, views, policies):
    experts, novice = policies
    target = tmp_path / "set"
    save_policy_set(target, experts, make_novice(experts, CONFIG), CONFIG)
    save_policy_set(target, experts, novice, CONFIG)
    assert load_policy_set(target).novice.size == novice.size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]


@pytest.fixture
def saved(tmp_path, policies):
    experts, novice = policies
    return save_policy_set(tmp_path / "set", experts, novice, CONFIG)


def test_missing_or_broken_parts_are_named(saved, tmp_path):
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy_set(tmp_path / "nothing")
    (saved / "gp-camera.npz").unlink()
    with pytest.raises(PolicyError, match=re.escape("gp-camera.npz is missing")):
        load_policy_set(saved)
    (saved / "encoder-lidar.pt").write_bytes(b"garbage")
    with pytest.raises(PolicyError, match=re.escape("encoder-lidar.pt")):
        load_policy_set(saved)
    (saved / "manifest.json").write_text("{not json")
    with pytest.raises(PolicyError, match=re.escape("manifest.json is not readable JSON")):
        load_policy_set(saved)


def test_a_two_scale_novice_without_its_confidence_inputs_is_refused(tmp_path, views, policies):
    experts, _ = policies
    novice = make_novice(experts, CONFIG.with_overrides({"learning.novice_confidence_cap": 1.0}))
    _teach(novice, views)
    saved = save_policy_set(tmp_path / "set", experts, novice, CONFIG)
    with np.load(saved / "gp-novice.npz") as data:
        np.savez(saved / "gp-novice.npz", X=data["X"], Y=data["Y"])  # X_confidence lost
    with pytest.raises(PolicyError, match=re.escape("gp-novice.npz: policy novice is inconsistent")) as err:
        load_policy_set(saved)
    assert "X_confidence" in str(err.value)


def test_an_other_format_version_is_refused(saved):
    manifest = json.loads((saved / "manifest.json").read_text())
    manifest["format"] = 99
    (saved / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(PolicyError, match="format 99"):
        load_policy_set(saved)


def test_a_set_built_for_other_views_or_limits_is_refused(saved):
    with pytest.raises(PolicyError, match="lidar encoder takes views of shape"):
        load_policy_set(saved, CONFIG.with_overrides({"observation.lidar_beams": 100}))
    with pytest.raises(PolicyError, match=re.escape("base.max_linear")):
        load_policy_set(saved, CONFIG.with_overrides({"base.max_linear": 0.5}))
    with pytest.raises(PolicyError, match="lidar_range_max"):
        load_policy_set(saved, CONFIG.with_overrides({"observation.lidar_range_max": 5.0}))


def test_loading_does_not_import_tensorflow(saved, policies):
    code = (
        "import sys; from lira_hw.learning.policy_set import load_policy_set; "
        f"s = load_policy_set({str(saved)!r}); "
        "print(s.novice.size, 'tensorflow' in sys.modules, 'gpflow' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == [str(policies[1].size), "False", "False"]


def test_doubts_round_trip_and_a_set_that_lost_them_is_refused(tmp_path, views, policies):
    experts, _ = policies
    config = CONFIG.with_overrides({"learning.doubt_lengthscale_cap": 1.0})
    novice = make_novice(experts, config)
    _teach(novice, views)
    lidar = GPPolicy(
        "lidar", experts[0].encoders, experts[0].gp, experts[0].action_scale, new_doubt(experts[:1], config)
    )
    for i, policy in enumerate((novice, lidar)):  # the person showed each wrong at one view, right at another
        latents = encode_views(policy.encoders, obs_at(views, 10))
        policy.doubt.learn(policy.features(latents), True, 0.2)
        policy.doubt.learn(policy.features(encode_views(policy.encoders, obs_at(views, 60 + i))), False, 0.2)
    saved = save_policy_set(tmp_path / "set", [lidar, experts[1]], novice, config)
    loaded = load_policy_set(saved, config)
    assert loaded.experts[1].doubt is None  # the camera expert had none
    for before, after in ((novice, loaded.novice), (lidar, loaded.experts[0])):
        assert after.doubt.n == 2
        np.testing.assert_array_equal(after.doubt.lengthscales, before.doubt.lengthscales)
        for i in (10, 60, 61, 90):
            assert after.predict(obs_at(views, i)).variance == pytest.approx(
                before.predict(obs_at(views, i)).variance, abs=1e-12
            )
    assert loaded.novice.predict(obs_at(views, 10)).variance > 0.49  # shown wrong there: it remembers
    with np.load(saved / "gp-lidar.npz") as data:
        np.savez(saved / "gp-lidar.npz", X=data["X"], Y=data["Y"])  # the doubt's outcomes lost
    with pytest.raises(PolicyError, match=re.escape("gp-lidar.npz: policy lidar is inconsistent")) as err:
        load_policy_set(saved)
    assert "X_doubt" in str(err.value)
