"""A third-party backend and a third-party command, each installed as a package of its own (a module
and a dist-info with entry points on the path, as pip leaves them), each with its own config section:
``lira-hw`` lists them, ``lira-hw config`` prints their sections, and a bad value is refused at start
with the key and the reason, as for the core's own keys."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lira_hw import backends
from lira_hw import config as config_mod
from lira_hw.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]

BACKEND = '''"""A LiDAR of Acme's, as a lira-hw backend."""

from lira_hw.config import Key, positive
from lira_hw.mock import MockLidar

SETTINGS = {"beams": Key(90, "beams per revolution", positive)}


class AcmeLidar(MockLidar):
    @classmethod
    def from_config(cls, config, **kwargs):
        return cls(beams=config["acme"]["beams"], **kwargs)
'''

COMMAND = '''"""``lira-hw hello``: greet the robot by name."""

from lira_hw.config import Key

SETTINGS = {"greeting": Key("hello", "what to say", lambda v: None if v.strip() else "must not be blank")}


def add_arguments(parser):
    parser.add_argument("--shout", action="store_true", help="in capitals")


def run(args, config):
    text = f"{config['hello']['greeting']}, {config['robot']['name']}"
    print(text.upper() if args.shout else text)
    return 0
'''


def _install(site: Path, name: str, module: str, source: str, entries: dict[str, list[str]]) -> None:
    """``module`` as pip would leave a package ``name``: the module and a dist-info with entry points."""
    (site / f"{module}.py").write_text(source)
    info = site / f"{name.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    groups = "".join(
        f"[{group}]\n" + "".join(f"{e}\n" for e in lines) + "\n" for group, lines in entries.items()
    )
    (info / "entry_points.txt").write_text(groups)


@pytest.fixture
def site(tmp_path: Path) -> Path:
    """A site directory holding the two third-party packages."""
    _install(
        tmp_path,
        "acme-scanner",
        "acme_scanner",
        BACKEND,
        {
            backends.ENTRY_POINT_GROUP: ["acme.lidar = acme_scanner:AcmeLidar"],
            config_mod.ENTRY_POINT_GROUP: ["acme = acme_scanner:SETTINGS"],
        },
    )
    _install(
        tmp_path,
        "hello-tool",
        "hello_tool",
        COMMAND,
        {
            "lira_hw.commands": ["hello = hello_tool"],
            config_mod.ENTRY_POINT_GROUP: ["hello = hello_tool:SETTINGS"],
        },
    )
    return tmp_path


def lira_hw(site: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    """``lira-hw ARGV`` in a new interpreter with ``site`` on its path."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, (str(site), os.environ.get("PYTHONPATH")))),
    }
    return subprocess.run(
        [sys.executable, "-m", "lira_hw.cli", *argv],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_third_party_command_runs_with_its_own_section(site: Path) -> None:
    listed = lira_hw(site, "--help")
    assert listed.returncode == 0 and "greet the robot by name" in listed.stdout
    said = lira_hw(site, "hello", "--shout", "--set", "hello.greeting=hi", "--set", "robot.name=r2")
    assert (said.returncode, said.stdout) == (0, "HI, R2\n"), said.stderr
    blank = lira_hw(site, "--set", "hello.greeting= ", "hello")
    assert blank.returncode == 2
    assert "config key 'hello.greeting': must not be blank" in blank.stderr


def test_lira_hw_config_prints_and_checks_the_third_party_sections(site: Path) -> None:
    printed = lira_hw(site, "config", "--set", "acme.beams=45")
    assert printed.returncode == 0, printed.stderr
    assert "[acme]\nbeams = 45  # beams per revolution\n" in printed.stdout
    assert '[hello]\ngreeting = "hello"  # what to say\n' in printed.stdout
    assert "[sim]" in printed.stdout and "[teacher]" in printed.stdout  # the package's own, registered alike
    bad = lira_hw(site, "config", "--set", "acme.beams=0")
    assert bad.returncode == 2 and "config key 'acme.beams': must be > 0, got 0" in bad.stderr
    unknown = lira_hw(site, "config", "--set", "acme.colour=red")
    assert (
        unknown.returncode == 2
        and "config key 'acme.colour': unknown key; [acme] has beams" in unknown.stderr
    )
    listed = lira_hw(site, "up", "--help")
    assert "acme" in listed.stdout  # a --backend choice


def test_the_third_party_backend_opens_with_its_section(site: Path, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(backends, "BACKENDS", backends._registered()[0])
    config_mod.schema.cache_clear()
    try:
        config = config_mod.load(None, ["acme.beams=45"])
        with backends.open_device("acme", "lidar", config) as lidar:
            assert len(lidar.read(1.0).ranges) == 45
        with pytest.raises(ConfigError, match=r"config key 'acme.beams': must be int, got str 'many'"):
            config_mod.load(None, ["acme.beams='many'"])
    finally:
        monkeypatch.undo()
        config_mod.schema.cache_clear()  # the sections as installed, for the tests after this one
