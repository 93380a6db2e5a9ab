"""Bad input to every command that reads a file or a device: one clear line, a non-zero exit, no
traceback, and the input left exactly as it was (content and mtime).

Inputs: missing, empty, a directory, unreadable (mode 000, the command run without root's power to
read any file: CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH dropped, as for a normal user), not the format
(a text file), truncated (cut before the first message or entry) and foreign (an MCAP written by the
plain ``mcap`` writer with JSON messages; a directory with another tool's manifest; another tool's
TOML). Cells that are not bad input are left out: an empty TOML file is a valid config (all defaults),
a missing ``--save`` or ``record`` directory is created, and a log cut after some messages reads back up
to the cut by design (test_record_kill). ``up`` is not in the matrix: the driver node reopens a missing
device with backoff by design; ``probe`` is the one-shot check of a device path.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import free_port
from mcap.writer import Writer

from lira_hw import cli

ROOT = Path(__file__).resolve().parents[1]
CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, PR_CAPBSET_DROP = 1, 2, 24


def _text(path: Path) -> Path:
    path.write_text("notes from the lab: the robot went left\n")
    return path


def _log(path: Path) -> Path:
    """A real lira-hw log: a few scans and decisions through the recorder's writer."""
    from lira_hw import bus, msgs
    from lira_hw.nodes.recorder import McapFile
    from tools.bench.record import example_message

    f = McapFile(path)
    for i in range(20):
        for topic in ("scan", "decision"):
            f.write(
                topic,
                bus.TOPICS[topic].msgtype,
                i * 10**8,
                i * 10**8,
                msgs.encode(example_message(topic, i, i)),
            )
    f.close()
    return path


def _foreign(path: Path, usable: bool = False) -> Path:
    """An MCAP of another tool: JSON messages on its own topics (and a lira-hw scan when ``usable``)."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone-else/1.0")
        schema = w.register_schema("Status", "jsonschema", b'{"type": "object"}')
        channel = w.register_channel("/status", "json", schema)
        for i in range(5):
            w.add_message(channel, i * 10**8, json.dumps({"battery": 12.0 - i}).encode(), i * 10**8)
        if usable:
            from lira_hw import bus, msgs
            from tools.bench.record import example_message

            scan = w.register_schema(
                "sensor_msgs/msg/LaserScan", "ros2msg", msgs.msgdef(bus.TOPICS["scan"].msgtype).encode()
            )
            scans = w.register_channel("/scan", "cdr", scan)
            for i in range(5):
                w.add_message(scans, i * 10**8, msgs.encode(example_message("scan", i, i)), i * 10**8)
        w.finish()
    return path


def _cut(path: Path, keep: int) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[:keep])
    return path


def _unreadable(path: Path) -> Path:
    path.chmod(0)
    return path


def _policy_copy(policy_dir: Path, path: Path) -> Path:
    shutil.copytree(policy_dir, path)
    return path


# kind -> (make the input in tmp, what the error says)
LOG_INPUTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "missing": (lambda tmp, pol: tmp / "run.mcap", "no MCAP log at"),
    "empty": (lambda tmp, pol: _cut(_log(tmp / "run.mcap"), 0), "is empty: not an MCAP log"),
    "directory": (lambda tmp, pol: _mkdir(tmp / "logs"), "no MCAP log at"),
    "unreadable": (lambda tmp, pol: _unreadable(_log(tmp / "run.mcap")), "Permission denied"),
    "text": (lambda tmp, pol: _text(tmp / "notes.txt"), "is not an MCAP log"),
    "truncated": (lambda tmp, pol: _cut(_log(tmp / "run.mcap"), 60), "cut short before its first message"),
    "foreign": (lambda tmp, pol: _foreign(tmp / "other.mcap"), "holds nothing lira-hw decodes"),
}
POLICY_INPUTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "missing": (lambda tmp, pol: tmp / "set", "does not exist"),
    "empty": (lambda tmp, pol: _mkdir(tmp / "set"), "has no manifest.json"),
    "file": (lambda tmp, pol: _text(tmp / "set"), "a policy set is a directory"),
    "unreadable": (
        lambda tmp, pol: _unreadable(_policy_copy(pol, tmp / "set") / "manifest.json").parent,
        "Permission denied",
    ),
    "text": (
        lambda tmp, pol: _text(_policy_copy(pol, tmp / "set") / "manifest.json").parent,
        "not readable JSON",
    ),
    "truncated": (
        lambda tmp, pol: _cut(_policy_copy(pol, tmp / "set") / "gp-novice.npz", 100).parent,
        "is not readable GP data",
    ),
    "foreign": (
        lambda tmp, pol: _manifest(tmp / "set", {"name": "model", "version": 3}),
        "policy set format None",
    ),
}
CONFIG_INPUTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "missing": (lambda tmp, pol: tmp / "robot.toml", "No such file or directory"),
    "directory": (lambda tmp, pol: _mkdir(tmp / "robot.toml"), "Is a directory"),
    "unreadable": (
        lambda tmp, pol: _unreadable(_write(tmp / "robot.toml", "[base]\ncmd_timeout = 0.3\n")),
        "Permission denied",
    ),
    "text": (lambda tmp, pol: _text(tmp / "robot.toml"), "is not valid TOML"),
    "truncated": (
        lambda tmp, pol: _write(tmp / "robot.toml", "[base]\ncmd_timeout = 0.3\n[lid"),
        "is not valid TOML",
    ),
    "foreign": (
        lambda tmp, pol: _write(tmp / "robot.toml", (ROOT / "pyproject.toml").read_text()),
        "unknown section",
    ),
}
RECORD_OUTPUTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "existing-log": (lambda tmp, pol: _log(tmp / "run.mcap"), "exists: not writing over it"),
    "directory": (lambda tmp, pol: _mkdir(tmp / "run.mcap"), "exists: not writing over it"),
    "under-a-file": (lambda tmp, pol: _text(tmp / "logs") / "run.mcap", "is a file, not a directory"),
    "unwritable": (lambda tmp, pol: _readonly_dir(tmp / "logs") / "run.mcap", "Permission denied"),
}
DEVICE_INPUTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "missing": (lambda tmp, pol: tmp / "ttyUSB9", "no such device"),
    "directory": (lambda tmp, pol: _mkdir(tmp / "ttyUSB9"), "not a serial device: a directory"),
    "text": (lambda tmp, pol: _text(tmp / "ttyUSB9"), "not a serial device: a regular file"),
    "unreadable": (
        lambda tmp, pol: _unreadable(_text(tmp / "ttyUSB9")),
        "not a serial device: a regular file",
    ),
}


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _manifest(path: Path, content: dict) -> Path:
    path.mkdir()
    (path / "manifest.json").write_text(json.dumps(content))
    return path


def _readonly_dir(path: Path) -> Path:
    path.mkdir()
    path.chmod(0o555)
    return path


# command -> (argv given the input and a scratch dir, inputs, whether it prints lira-hw's one-line error)
COMMANDS: dict[str, tuple[Callable[[Path, Path], list[str]], dict, bool]] = {
    "log-info": (lambda p, tmp: ["log", "info", str(p)], LOG_INPUTS, True),
    "log-recover": (lambda p, tmp: ["log", "recover", str(p), "-o", str(tmp / "out.mcap")], LOG_INPUTS, True),
    "replay": (lambda p, tmp: ["replay", str(p), "--as-fast-as-possible"], LOG_INPUTS, True),
    "relearn": (lambda p, tmp: ["relearn", str(p), "--out", str(tmp / "relearnt")], LOG_INPUTS, True),
    "teach-policies": (
        lambda p, tmp: ["teach", "--policies", str(p), "--max-ticks", "1"],
        POLICY_INPUTS,
        True,
    ),
    "config": (lambda p, tmp: ["--config", str(p), "config"], CONFIG_INPUTS, True),
    "record-output": (lambda p, tmp: ["record", "-o", str(p), "--duration", "0.5"], RECORD_OUTPUTS, True),
    "probe": (
        lambda p, tmp: ["probe", str(p), "--no-cameras", "--no-gamepads", "--timeout", "0.05"],
        DEVICE_INPUTS,
        False,
    ),
}
# relearn reads a log for its decisions, and says so when it finds none
SAYS = {("relearn", "truncated"): "no /decision messages", ("relearn", "foreign"): "no /decision messages"}
CELLS = [(command, kind) for command, (_, inputs, _) in COMMANDS.items() for kind in inputs]


def _fingerprint(path: Path) -> dict[str, tuple[int, str]]:
    """mtime and content hash of a file, or of every file under a directory (as root reads them)."""
    if not path.exists():
        return {}
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(f): (f.stat().st_mtime_ns, hashlib.sha256(f.read_bytes()).hexdigest()) for f in files}


def _as_a_user() -> None:
    """In the child: drop the capabilities that let root read and write any file, then exec."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


@pytest.mark.parametrize(("command", "kind"), CELLS, ids=[f"{c}-{k}" for c, k in CELLS])
def test_bad_input_gets_one_clear_line_and_a_nonzero_exit_and_is_left_alone(
    command, kind, policy_dir, tmp_path, capfd
):
    argv_of, inputs, one_line = COMMANDS[command]
    make, says = inputs[kind]
    says = SAYS.get((command, kind), says)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    path = make(tmp_path, policy_dir)
    before = _fingerprint(path)
    argv = ["--set", f"bus.port={free_port()}", "--set", "robot.name=badinput", *argv_of(path, scratch)]
    if kind in ("unreadable", "unwritable"):  # root reads anything: run it as a user would
        run = subprocess.run(
            [sys.executable, "-m", "lira_hw.cli", *argv], cwd=ROOT, capture_output=True, text=True,
            preexec_fn=_as_a_user, timeout=120,
        )  # fmt: skip
        code, out, err = run.returncode, run.stdout, run.stderr
    else:
        code = cli.main(argv)
        out, err = capfd.readouterr()
    print(f"exit {code}: {err.strip() or out.strip()}")
    assert code != 0
    assert "Traceback" not in err + out
    assert says in err + out
    assert str(path.name) in err + out
    if one_line:
        errors = [line for line in err.splitlines() if line.startswith("lira-hw: error:")]
        assert len(errors) == 1 and errors[0] == err.strip().splitlines()[-1]
    assert _fingerprint(path) == before  # never written to
    assert not (scratch / "out.mcap").exists() and not (scratch / "relearnt").exists()


@pytest.mark.parametrize("command", ["log-info", "replay"])
def test_a_text_file_is_not_an_mcap_log(command, tmp_path, capfd):
    notes = _text(tmp_path / "notes.txt")
    argv = ["--set", f"bus.port={free_port()}", *COMMANDS[command][0](notes, tmp_path)]
    assert cli.main(argv) == 2
    assert capfd.readouterr().err.strip() == (
        f"lira-hw: error: {notes} is not an MCAP log (it does not start with the MCAP magic bytes)"
    )


def test_a_foreign_log_with_usable_topics_is_read_for_what_it_has(tmp_path, capfd):
    log = _foreign(tmp_path / "other.mcap", usable=True)
    before = _fingerprint(log)
    assert cli.main(["log", "info", str(log), "--json"]) == 0
    info = json.loads(capfd.readouterr().out)
    assert info["topics"]["/scan"] == {
        "type": "sensor_msgs/msg/LaserScan",
        "count": 5,
        "rate_hz": pytest.approx(12.5),
    }
    assert info["topics"]["/status"]["type"] == "Status [json]"
    assert cli.main(["--set", f"bus.port={free_port()}", "replay", str(log), "--as-fast-as-possible"]) == 0
    err = capfd.readouterr().err
    assert "sent 5 messages on 1 topics" in err and "skipped 5 messages of /status" in err
    assert _fingerprint(log) == before
