"""The recorder on a robot: ``record --max-size`` / ``--max-duration`` split the log into numbered files,
and a full disk (a file-size limit in a subprocess, or a small filesystem) ends the file cleanly, with
its summary; every file written reads back with ``mcap_ros2``."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages

from lira_hw import bus, cli, msgs
from lira_hw.errors import DiskFull
from lira_hw.nodes.recorder import Recorder
from tools.bench.record import example_message

ROOT = Path(__file__).resolve().parents[1]
LIMITED_RECORD = """
import resource, sys
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from lira_hw import cli
sys.exit(cli.main(sys.argv[2:]))
"""


class Publisher:
    """Publishes scans and JPEG frames from a thread, as a robot would, until stopped.

    The messages are encoded up front, so the recorder sees them from its first second on.
    """

    def __init__(self, config, topics=("scan", "image/compressed"), period: float = 0.005) -> None:
        self.session = bus.open_session(config)
        self.pubs = {t: self.session.publisher(t) for t in topics}
        self.payloads = {
            t: [msgs.encode(example_message(t, 1000.0 + i, i)) for i in range(32)] for t in topics
        }
        self.period = period
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        i = 0
        while not self._stop.wait(self.period):
            for topic, pub in self.pubs.items():
                pub.put_raw(self.payloads[topic][i % 32])
                self.sent += 1
            i += 1

    def __enter__(self) -> Publisher:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.session.close()


def bus_settings(config) -> list[str]:
    return [
        "--set",
        f"bus.port={config['bus']['port']}",
        "--set",
        f"robot.name={config['robot']['name']}",
        "--set",
        "record.chunk_size=20000",
    ]


def read_back(path: Path) -> tuple[int, int]:
    """(messages mcap_ros2 decodes, messages the file's summary counts)."""
    decoded = sum(1 for m in read_ros2_messages(path) if m.ros_msg is not None)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None, f"{path} has no summary"
    return decoded, summary.statistics.message_count


@pytest.mark.parametrize(
    "option", [["--max-size", "0.1"], ["--max-duration", "0.6"]], ids=["max-size", "max-duration"]
)
def test_record_splits_into_numbered_files_that_mcap_ros2_reads(bus_config, tmp_path, capsys, option) -> None:
    out = tmp_path / "robot.mcap"
    argv = ["record", "-o", str(out), "--topics", "scan", "image/compressed", "--duration", "3", *option]
    with Publisher(bus_config) as publisher:
        assert cli.main([*argv, *bus_settings(bus_config)]) == 0
    files = [Path(line) for line in capsys.readouterr().out.split()]
    assert len(files) >= 3 and files == [tmp_path / f"robot_{i}.mcap" for i in range(len(files))]
    counts = [read_back(f) for f in files]
    print(f"{option}: {len(files)} files, {[f.stat().st_size for f in files][:4]}... bytes, {counts[:4]}...")
    assert all(decoded == summarised > 0 for decoded, summarised in counts)
    assert sum(d for d, _ in counts) <= publisher.sent
    if option[0] == "--max-size":  # a file ends with the first chunk past the size (chunks here < 0.1 MB)
        assert all(0.1e6 <= f.stat().st_size < 0.2e6 for f in files[:-1])


def test_a_file_size_limit_ends_the_log_cleanly_with_its_summary(bus_config, tmp_path) -> None:
    out = tmp_path / "full.mcap"
    limit = 400_000
    argv = ["record", "-o", str(out), "--topics", "scan", "image/compressed", "--duration", "60"]
    with Publisher(bus_config):
        done = subprocess.run(
            [sys.executable, "-c", LIMITED_RECORD, str(limit), *argv, *bus_settings(bus_config)],
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 1, done.stderr
    assert "recording stopped, the disk is full" in done.stderr
    assert "complete with its summary" in done.stderr
    assert str(out) in done.stdout  # listed like any finished log
    assert 0 < out.stat().st_size <= limit
    decoded, summarised = read_back(out)
    print(
        f"limit {limit} B: file {out.stat().st_size} B, {decoded} messages decoded, {summarised} summarised"
    )
    assert decoded == summarised > 0


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small filesystem needs root")
def test_a_full_filesystem_ends_the_log_cleanly_with_its_summary(bus_config, tmp_path) -> None:
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)]).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        with Publisher(bus_config) as publisher, bus.open_session(bus_config) as session:
            recorder = Recorder(
                session, disk / "full.mcap", topics=["scan", "image/compressed"], chunk_size=20000
            )
            recorder.start()
            deadline = time.monotonic() + 60
            while recorder.error is None and time.monotonic() < deadline:
                time.sleep(0.05)
            with pytest.raises(DiskFull, match="complete with its summary"):
                recorder.close()
        assert publisher.sent > 0
        decoded, summarised = read_back(disk / "full.mcap")
        assert decoded == summarised > 0
    finally:
        subprocess.run(["umount", str(disk)])
