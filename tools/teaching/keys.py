"""Digests of the settings that shape a result, and the JSON kept under them, so that experts or runs
kept from other settings, or from an older demonstrator law, are trained or run anew rather than
reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from lira_hw.config import Config
from sim.gamepad import UserParams

# The scripted user's own keys (``[teacher]`` as ``sim.gamepad.UserParams`` reads it): what --sweep
# varies; the experts' training never reads them, so every user is taught with the same experts.
USER_KEYS = tuple(UserParams.__dataclass_fields__)
# ``[learning]`` keys only the novice and the doubts read: the experts' training never does, so a
# change of them keeps the experts (and a key added later does not retrain the stored ones).
NOVICE_KEYS = (
    "novice_lengthscale_cap",
    "novice_lengthscales",
    "novice_noise",
    "novice_confidence_cap",
    "doubt_lengthscale_cap",
    "doubt_policies",
    "risk_horizon",
    "risk_lengthscale_cap",
    "risk_policies",
)
# Bump when a demonstrator's law changes (tools.teaching.demonstrators): experts stored with another
# are trained anew.
LAWS = 2


def settings_key(config: Config, *, leave_out: tuple[str, ...] = (), **extra: Any) -> str:
    """A digest of everything that shapes a result, so a run kept from other settings is not reused;
    ``leave_out``: ``section.key`` names that do not shape it."""
    sections = {s: dict(v) for s, v in config.items() if s not in ("bus", "robot", "record")}
    for name in leave_out:
        section, key = name.split(".")
        sections[section].pop(key, None)
    text = json.dumps({"config": sections, **extra}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def experts_key(config: Config) -> str:
    """The digest of what shapes the experts: the settings without the scripted user's own keys and
    the keys only the novice reads, and the demonstrators' laws (``LAWS``)."""
    return settings_key(
        config,
        leave_out=(*(f"teacher.{k}" for k in USER_KEYS), *(f"learning.{k}" for k in NOVICE_KEYS)),
        laws=LAWS,
    )


def write_json(path: Path, data: Any) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=True) + "\n")
    os.replace(tmp, path)


def record_experts(where: Path, key: str, reports: list[dict[str, Any]]) -> None:
    """Keep beside the experts at ``where`` the key they were trained under and their Table I rows."""
    write_json(experts_meta(where), {"key": key, "reports": reports})


def experts_meta(where: Path) -> Path:
    """The JSON beside an experts folder: their ``key`` and their Table I ``reports``."""
    return where.with_suffix(".json")


def stored_experts_key(where: Path) -> str | None:
    """The key the experts at ``where`` were trained under, or None where nothing recorded one."""
    try:
        return str(json.loads(experts_meta(where).read_text())["key"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
