"""A recorder killed with SIGKILL (``lira-hw record`` in a subprocess) leaves a footerless file from
which every message but those of the last, unfinished chunk reads back."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from rosbags.highlevel import AnyReader
from rosbags.highlevel.anyreader import AnyReaderError

from lira_hw import bus, cli, msgs
from lira_hw.logs import Log
from tools.bench.record import example_message

CHUNK_TIME = 0.2


def test_sigkilled_recorder_loses_at_most_its_last_chunk(bus_config, tmp_path):
    path = tmp_path / "killed.mcap"
    sets = {
        "bus.port": bus_config["bus"]["port"],
        "robot.name": bus_config["robot"]["name"],
        "record.chunk_time": CHUNK_TIME,
        "record.chunk_size": 6000,  # a few scans per chunk
    }
    argv = [sys.executable, "-m", "lira_hw.cli", "record", "-o", str(path), "--topics", "scan"]
    for key, value in sets.items():
        argv += ["--set", f"{key}={value}"]
    with bus.open_session(bus_config) as s:
        recorder = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            pub = s.publisher("scan")
            deadline = time.monotonic() + 20
            while not ("recorder" in s.alive(0.2) and pub.matched):
                assert time.monotonic() < deadline and recorder.poll() is None, "recorder did not start"
            sent = 0

            def put() -> None:
                nonlocal sent
                pub.put(example_message("scan", float(sent), sent))  # the stamp is the index
                sent += 1

            for _ in range(30):  # phase A, then long enough for its chunks to be closed and written
                put()
                time.sleep(0.005)
            phase_a = sent
            time.sleep(5 * CHUNK_TIME)
            killed_at = None
            for k in range(60):  # phase B: killed in the middle of it
                put()
                if k == 30:
                    os.kill(recorder.pid, signal.SIGKILL)
                    killed_at = sent
                time.sleep(0.005)
        finally:
            recorder.kill()
            recorder.wait()
    assert recorder.returncode == -signal.SIGKILL

    log = Log(path)
    indices = [round(msgs.stamp_of(msg)) for _, msg in log.messages()]
    print(f"published {sent} ({killed_at} before the kill), read back {len(indices)}")
    assert log.truncated == [path]  # no footer
    assert indices == list(range(len(indices)))  # nothing missing before the cut, nothing reordered
    assert phase_a <= len(indices) <= killed_at
    summary = Log(path).summary()
    assert summary.topics["scan"].count == len(indices) and summary.truncated == [path]
    with pytest.raises(AnyReaderError), AnyReader([path]):  # an indexed reader needs the footer
        pass

    # `lira-hw log recover` turns what is readable into a complete log that indexed readers open
    assert cli.main(["log", "recover", str(path)]) == 0
    recovered = path.with_suffix(".recovered.mcap")
    with AnyReader([recovered]) as ar:
        assert [
            round(ar.deserialize(raw, c.msgtype).header.stamp.sec) for c, _, raw in ar.messages()
        ] == indices
