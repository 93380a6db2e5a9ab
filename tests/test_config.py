"""Config: bad keys and values are refused naming the key; --config/--set precedence; `lira-hw config`
prints TOML that reloads to the same config."""

from __future__ import annotations

import re
import tomllib

import pytest

from lira_hw import cli
from lira_hw import config as config_mod
from lira_hw.errors import ConfigError


@pytest.mark.parametrize(
    ("override", "key", "reason"),
    [
        ("base.bogus=1", "base.bogus", "unknown key"),
        ("nosuch.key=1", "nosuch.key", "unknown section"),
        ("base.cmd_timeout=-0.5", "base.cmd_timeout", "must be > 0"),
        ("base.rate=fast", "base.rate", "must be float"),
        ("bus.mode=mesh", "bus.mode", "must be one of peer, client, router"),
        ("learning.theta=1.5", "learning.theta", "must be in [0, 1]"),
        ("camera.enabled=3", "camera.enabled", "must be bool"),
        ("base.rate", "base.rate", "section.key=value"),
        ("gamepad.profile=nope", "gamepad.profile", "must be one of f710-d, f710-x, xbox"),
        ("sim.world=nowhere", "sim.world", "must be one of line, forest, paper-course"),
        ("teach.strategy=guess", "teach.strategy", "must be one of lira, no-expert, averaging"),
        ("lidar.model=a9", "lidar.model", "must be one of auto, a1, a2, a3"),
        ("base.max_linear=0", "base.max_linear", "must be > 0"),
        ("base.max_angular=-1", "base.max_angular", "must be > 0"),
    ],
)
def test_bad_override_is_refused_naming_the_key(override: str, key: str, reason: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(reason)) as info:
        config_mod.load(None, [override])
    assert info.value.key == key
    assert f"'{key}'" in str(info.value)


def test_bad_file_is_refused_naming_the_key(tmp_path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[lidar]\nbaudrate = -9600\n")
    with pytest.raises(ConfigError, match=r"lidar\.baudrate.*must be > 0"):
        config_mod.load(path)
    path.write_text("[lidar\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        config_mod.load(path)
    with pytest.raises(ConfigError, match="cannot read"):
        config_mod.load(tmp_path / "missing.toml")


def test_cli_reports_a_bad_key_and_exits_2(capsys) -> None:
    assert cli.main(["config", "--set", "base.max_linear=0"]) == 2
    assert "config key 'base.max_linear': must be > 0" in capsys.readouterr().err


def test_set_beats_file_beats_defaults(tmp_path, capsys) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('[base]\nrate = 5.0\ncmd_timeout = 0.3\n[robot]\nname = "r2"\n')
    assert cli.main(["--config", str(path), "config", "--set", "base.rate=7"]) == 0
    printed = tomllib.loads(capsys.readouterr().out)
    assert printed["base"]["rate"] == 7.0  # --set
    assert printed["base"]["cmd_timeout"] == 0.3  # the file
    assert printed["robot"]["name"] == "r2"
    assert printed["lidar"]["baudrate"] == 115200  # default
    # --set before and after the command name both count; the later one wins
    assert cli.main(["--set", "base.rate=2", "config", "--set", "base.rate=3"]) == 0
    assert tomllib.loads(capsys.readouterr().out)["base"]["rate"] == 3.0


def test_printed_config_reloads_to_the_same_config(tmp_path, capsys) -> None:
    overrides = ["bus.connect=['tcp/10.0.0.2:7447']", 'camera.source="/dev/video2"', "sim.seed=9"]
    assert cli.main(["config", *(arg for o in overrides for arg in ("--set", o))]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "effective.toml"
    path.write_text(text)
    want = config_mod.load(None, overrides)
    got = config_mod.load(path)
    assert {s: dict(v) for s, v in got.items()} == {s: dict(v) for s, v in want.items()}
    assert got["bus"]["connect"] == ["tcp/10.0.0.2:7447"]
    assert set(tomllib.loads(text)) == set(config_mod.schema())


def test_a_config_error_survives_pickling_between_processes() -> None:
    import pickle

    from lira_hw.errors import ConfigError

    error = pickle.loads(pickle.dumps(ConfigError("sim.length", "must be >= 6")))
    assert (error.key, error.reason, str(error)) == (
        "sim.length",
        "must be >= 6",
        str(ConfigError("sim.length", "must be >= 6")),
    )


def test_each_choice_list_is_the_one_its_registry_knows() -> None:
    """A key's choices are declared once, in the schema; the registries that serve them agree."""
    from lira_hw.gamepad_profile import PROFILES
    from lira_hw.learning.strategy import STRATEGIES
    from sim.world import WORLDS

    assert config_mod.choices("gamepad.profile") == tuple(PROFILES)
    assert set(config_mod.choices("teach.strategy")) == set(STRATEGIES)
    assert config_mod.choices("sim.world") == tuple(WORLDS)
    assert config_mod.choices("robot.name") == ()


def test_printed_config_lists_the_choices_of_a_key(capsys) -> None:
    assert cli.main(["config"]) == 0
    assert 'profile = "f710-d"  # button and axis layout (f710-d | f710-x | xbox)' in capsys.readouterr().out
