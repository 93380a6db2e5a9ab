"""A policy set on disk: the experts, the novice, their encoders, and what they were built with.

One directory: ``manifest.json`` (format version, library versions, the config sections used, the
hyperparameters and shapes), one ``encoder-<sensor>.pt`` per sensor and one ``gp-<policy>.npz`` of
GP data per policy (with its doubt's outcomes, when it has one). It is written to a temporary
directory beside the target, fsynced, read back, and only then renamed into place, so a crash or a
bad policy never replaces a good set. Loading needs numpy, scipy and torch, never TensorFlow.
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.metadata
import json
import os
import platform
import shutil
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw.errors import PolicyError
from lira_hw.learning.doubt import Doubt
from lira_hw.learning.encoders import Encoder
from lira_hw.learning.gp import Hyperparameters, OnlineGP
from lira_hw.learning.policy import ACTIONS, GPPolicy
from lira_hw.learning.two_scale_gp import TwoScaleGP

FORMAT = 1
MANIFEST = "manifest.json"
_SECTIONS = ("observation", "learning", "base")


@dataclass
class PolicySet:
    """The experts and the novice of one teaching setup, and the manifest they came with."""

    experts: list[GPPolicy]
    novice: GPPolicy
    manifest: dict[str, Any]


def save_policy_set(
    path: str | Path, experts: Sequence[GPPolicy], novice: GPPolicy, config: Mapping[str, Any]
) -> Path:
    """Write the set to ``path`` atomically; an existing set there is replaced only by a good one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        _write(tmp, experts, novice, config)
        load_policy_set(tmp)  # read back before it may replace anything
        _swap_in(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def load_policy_set(path: str | Path, config: Mapping[str, Any] | None = None) -> PolicySet:
    """Read a set; with ``config``, also check that its views and velocity limits match it.

    Anything missing, broken or incompatible raises ``PolicyError`` naming the file and the problem.
    """
    path = Path(path)
    manifest = _manifest(path)
    try:
        encoders = {sensor: Encoder.load(path / name) for sensor, name in manifest["encoders"].items()}
        for sensor, encoder in encoders.items():
            if encoder.sensor != sensor:
                raise PolicyError(f"{path}: encoder for {sensor} holds a {encoder.sensor} encoder")
        if config is not None:
            _check_compatible(path, manifest, encoders, config)
        learning = (config or manifest["config"])["learning"]
        cap = int(learning["max_points"])
        policies = {entry["name"]: _policy(path, entry, encoders, cap) for entry in manifest["policies"]}
        experts = [policies[name] for name in manifest["experts"]]
        novice = policies[manifest["novice"]]
    except (KeyError, TypeError) as exc:
        raise PolicyError(f"{path / MANIFEST}: missing or malformed entry {exc}") from None
    return PolicySet(experts, novice, manifest)


def _write(tmp: Path, experts: Sequence[GPPolicy], novice: GPPolicy, config: Mapping[str, Any]) -> None:
    policies = [*experts, novice]
    encoders: dict[str, Any] = {}
    for policy in policies:
        for sensor, encoder in policy.encoders.items():
            if not isinstance(encoder, Encoder):
                raise PolicyError(f"policy {policy.name}: its {sensor} encoder is not a trained Encoder")
            if encoders.setdefault(sensor, encoder) is not encoder:
                raise PolicyError(f"two different {sensor} encoders in one policy set")
    for sensor, encoder in encoders.items():
        encoder.save(tmp / f"encoder-{sensor}.pt")
    entries = []
    for policy in policies:
        name = f"gp-{policy.name}.npz"
        with (tmp / name).open("wb") as f:
            np.savez(f, **policy.arrays())
        entry = {
            "name": policy.name,
            "sensors": list(policy.sensors),
            "file": name,
            "points": policy.size,
            "hyperparameters": policy.gp.hyper.to_dict(),
            "action_scale": [float(v) for v in policy.action_scale],
        }
        if isinstance(policy.gp, TwoScaleGP):
            entry["confidence_hyperparameters"] = policy.gp.confidence.to_dict()
        if policy.doubt is not None:
            entry["doubt_lengthscales"] = [float(v) for v in policy.doubt.lengthscales]
        entries.append(entry)
    manifest = {
        "format": FORMAT,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": _versions(),
        "config": {section: dict(config[section]) for section in _SECTIONS},
        "encoders": {sensor: f"encoder-{sensor}.pt" for sensor in encoders},
        "policies": entries,
        "experts": [expert.name for expert in experts],
        "novice": novice.name,
    }
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    for file in tmp.iterdir():
        _fsync(file)
    _fsync(tmp)


def _swap_in(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path``; an old set is moved aside first and deleted only after."""
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
        os.rmdir(old)
        os.rename(path, old)
    try:
        os.rename(tmp, path)
    except BaseException:
        if old is not None:
            os.rename(old, path)
        raise
    _fsync(path.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _manifest(path: Path) -> dict[str, Any]:
    if path.exists() and not path.is_dir():
        raise PolicyError(f"{path} is a file: a policy set is a directory (with {MANIFEST})")
    if not path.is_dir():
        raise PolicyError(f"policy set {path} does not exist (train experts or relearn first)")
    try:
        manifest = json.loads((path / MANIFEST).read_text())
    except FileNotFoundError:
        raise PolicyError(f"{path} has no {MANIFEST}: not a policy set") from None
    except (OSError, ValueError) as exc:
        raise PolicyError(f"{path / MANIFEST} is not readable JSON: {exc}") from None
    if not isinstance(manifest, dict):
        raise PolicyError(f"{path / MANIFEST} is not a JSON object")
    if manifest.get("format") != FORMAT:
        raise PolicyError(
            f"{path}: policy set format {manifest.get('format')!r}, this version reads {FORMAT}; relearn it"
        )
    return manifest


def _policy(path: Path, entry: dict[str, Any], encoders: dict[str, Encoder], cap: int) -> GPPolicy:
    file = path / entry["file"]
    try:
        with np.load(file, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
        X, Y = arrays["X"], arrays["Y"]
    except FileNotFoundError:
        raise PolicyError(f"{file} is missing") from None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise PolicyError(f"{file} is not readable GP data: {exc}") from None
    try:
        hyper = Hyperparameters.from_dict(entry["hyperparameters"])
        for name, rows in arrays.items():
            if len(rows) > cap:
                raise ValueError(f"{len(rows)} points ({name}) exceed learning.max_points={cap}")
        gp: OnlineGP | TwoScaleGP
        if "confidence_hyperparameters" in entry:
            confidence = Hyperparameters.from_dict(entry["confidence_hyperparameters"])
            X_confidence = arrays.get("X_confidence")
            if X_confidence is None:
                raise ValueError("confidence_hyperparameters without the confidence's inputs (X_confidence)")
            gp = TwoScaleGP(hyper, confidence, len(ACTIONS), cap, X, Y, X_confidence)
        else:
            gp = OnlineGP(hyper, len(ACTIONS), cap, X, Y)
        doubt = None
        if "doubt_lengthscales" in entry:
            if "X_doubt" not in arrays or "Y_doubt" not in arrays:
                raise ValueError("doubt_lengthscales without the doubt's outcomes (X_doubt, Y_doubt)")
            doubt = Doubt(np.asarray(entry["doubt_lengthscales"]), arrays["X_doubt"], arrays["Y_doubt"])
        policy_encoders = {sensor: encoders[sensor] for sensor in entry["sensors"]}
        return GPPolicy(entry["name"], policy_encoders, gp, entry["action_scale"], doubt)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise PolicyError(f"{file}: policy {entry['name']} is inconsistent: {exc}") from None


def _check_compatible(
    path: Path, manifest: dict[str, Any], encoders: dict[str, Encoder], config: Mapping[str, Any]
) -> None:
    obs = config["observation"]
    expected = {"lidar": (int(obs["lidar_beams"]),), "camera": (int(obs["image_size"]),) * 2}
    for sensor, encoder in encoders.items():
        if sensor in expected and encoder.input_shape != expected[sensor]:
            raise PolicyError(
                f"{path}: the {sensor} encoder takes views of shape {encoder.input_shape}, the config "
                f"makes {expected[sensor]} (observation section); relearn or use the set's config"
            )
    saved = manifest["config"]["observation"]
    for key in ("lidar_fov_deg", "lidar_range_max"):
        if float(saved[key]) != float(obs[key]):
            raise PolicyError(f"{path}: built with observation.{key}={saved[key]}, the config has {obs[key]}")
    limits = [float(config["base"]["max_linear"]), float(config["base"]["max_angular"])]
    for entry in manifest["policies"]:
        if not np.allclose(entry["action_scale"], limits):
            raise PolicyError(
                f"{path}: policy {entry['name']} was built for velocity limits {entry['action_scale']}, "
                f"the config has {limits} (base.max_linear, base.max_angular)"
            )


def _versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for dist in ("lira-hw", "numpy", "scipy", "torch", "gpflow", "tensorflow"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            versions[dist] = importlib.metadata.version(dist)
    return versions


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
