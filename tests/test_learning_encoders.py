"""Autoencoders: they learn a code that reconstructs unseen views, train reproducibly, and round-trip."""

from __future__ import annotations

import re

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.errors import PolicyError
from lira_hw.learning import synthetic
from lira_hw.learning.encoders import Encoder, train_encoder

CONFIG = config_mod.defaults()


@pytest.fixture(scope="module")
def views():
    rng = np.random.default_rng(0)
    lidar, _ = synthetic.lidar_demos(500, CONFIG, rng)
    camera, _ = synthetic.camera_demos(500, CONFIG, rng)
    return {"lidar": lidar, "camera": camera}


@pytest.fixture(scope="module")
def trained(views):
    return {sensor: train_encoder(sensor, v[:400], 8, seed=0, epochs=15) for sensor, v in views.items()}


@pytest.mark.parametrize("sensor", ["lidar", "camera"])
def test_code_reconstructs_unseen_views_better_than_the_mean(views, trained, sensor):
    held_out = views[sensor][400:]
    baseline = float(np.mean((held_out - views[sensor][:400].mean(axis=0)) ** 2))
    assert trained[sensor].reconstruction_error(held_out) < 0.6 * baseline


@pytest.mark.parametrize("sensor", ["lidar", "camera"])
def test_latents_are_bounded_and_batched(views, trained, sensor):
    codes = trained[sensor].encode(views[sensor][:7])
    assert codes.shape == (7, 8) and codes.dtype == np.float64
    assert np.all(np.abs(codes) <= 1)


def test_training_is_reproducible_for_a_seed(views):
    lidar = views["lidar"][:200]
    a, b = (train_encoder("lidar", lidar, 4, seed=3, epochs=3).encode(lidar) for _ in range(2))
    c = train_encoder("lidar", lidar, 4, seed=4, epochs=3).encode(lidar)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_save_and_load_give_the_same_codes(views, trained, tmp_path):
    trained["camera"].save(tmp_path / "camera.pt")
    loaded = Encoder.load(tmp_path / "camera.pt")
    assert (loaded.sensor, loaded.input_shape, loaded.latent) == ("camera", (32, 32), 8)
    some = views["camera"][:5]
    np.testing.assert_array_equal(loaded.encode(some), trained["camera"].encode(some))


def test_loading_a_missing_or_foreign_file_names_it(tmp_path):
    with pytest.raises(PolicyError, match="missing"):
        Encoder.load(tmp_path / "nope.pt")
    (tmp_path / "junk.pt").write_bytes(b"not torch")
    with pytest.raises(PolicyError, match=re.escape("junk.pt")):
        Encoder.load(tmp_path / "junk.pt")


def test_views_of_the_wrong_shape_are_refused(trained):
    with pytest.raises(ValueError, match="lidar views"):
        trained["lidar"].encode(np.zeros((2, 64)))
