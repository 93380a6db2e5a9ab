"""``lira-hw export lerobot``: laps of teaching logs become a LeRobotDataset that LeRobot's own loader and
lerobot-doctor accept; bad logs and an occupied --out are refused with nothing written."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from lira_hw import cli, msgs
from lira_hw import config as config_mod
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import Frame, GamepadState, Odometry, Scan, Twist
from lira_hw.nodes.recorder import McapFile

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("av")

CONFIG = config_mod.defaults()
PERIOD = 0.2  # 5 Hz ticks
# LeRobot's loader needs torchvision, which does not load beside lira-hw's torch: .ci/run builds a
# venv of its own for it (LIRA_LEROBOT_PYTHON says where its python is).
LEROBOT_PYTHON = Path(
    os.environ.get("LIRA_LEROBOT_PYTHON", Path.home() / ".cache/lira-hw/lerobot-venv/bin/python")
)
SOURCES = ("human", "expert:lidar", "expert:camera", "average")


def write_lap(
    path: Path,
    ticks: int,
    kind: str,
    seed: int = 0,
    gap_at: int | None = None,
    chunk_size: int = 1 << 20,
) -> dict:
    """A lap as the teach node and the simulator record it: per tick a scan, a camera frame, odometry,
    the gamepad, /cmd_vel and the decision. ``kind``: "teach", "alone" or "demo" (no odometry, no
    gamepad, no /cmd_vel, as expert training writes). Returns what was logged, tick by tick."""
    rng = np.random.default_rng(seed)
    profile = get_profile(CONFIG["gamepad"]["profile"])
    f = McapFile(path, chunk_size=chunk_size)
    logged: dict[str, list] = {"images": [], "cmd": [], "labels": Counter(), "blue": [], "stamps": []}

    def put(topic: str, msg, t: float) -> None:
        ns = round(t * 1e9)
        f.write(topic, msg.__msgtype__, ns, ns, msgs.encode(msg))

    for k in range(ticks):
        t = 100.0 + (k + (3 if gap_at is not None and k >= gap_at else 0)) * PERIOD
        ranges = rng.uniform(0.3, 3.0, 360)
        put("scan", msgs.scan_to_msg(Scan(t, -math.pi, 2 * math.pi / 360, ranges)), t)
        image = np.clip(rng.normal(120, 50, (32, 32)), 0, 255).astype(np.uint8)
        image[:, (3 * k) % 32] = 20  # a dark line that moves: frames differ
        put("image", msgs.frame_to_image(Frame(t, image)), t)
        logged["images"].append(image)
        command = (float(rng.uniform(0, 0.5)), float(rng.uniform(-1, 1)))
        fields: dict = {"strategy": "lira", "source": "novice", "linear": command[0], "angular": command[1]}
        if kind == "demo":
            fields |= {"strategy": "demonstration", "source": "teacher", "policy_names": ["lidar"]}
            fields |= {"policy_variance": [0.1]}
        else:
            put("odom", msgs.odometry_to_msg(Odometry(t, linear=0.3, angular=-0.2)), t)
            blue = kind == "teach" and k % 4 == 0
            state = GamepadState(t, linear=0.5 if blue else 0.0, deadman=blue, connected=True)
            put("joy", msgs.joy_to_msg(t, *profile.encode(state)), t)
            logged["blue"].append(blue)
            fields |= {
                "strategy": "lira" if kind == "teach" else "novice-alone",
                "policy_names": ["novice", "camera", "lidar"],
                "policy_variance": rng.uniform(0, 1, 3),
                "theta": 0.4,
                "queried": k % 3 == 0,
            }
        if kind == "teach" and k % 2 == 0:
            source = SOURCES[(k // 2) % len(SOURCES)]
            fields |= {"labelled": True, "label_source": source, "label_linear": 0.2, "label_angular": 0.1}
            logged["labels"][source] += 1
        if kind != "demo":
            put("cmd_vel", msgs.twist_to_msg(Twist(*command)), t)
        put("decision", msgs.decision_msg(t, **fields), t)
        logged["cmd"].append(command)
        logged["stamps"].append(t)
    f.close()
    return logged


def export(*args: str) -> int:
    return cli.main(["export", "lerobot", *map(str, args)])


# ---------------------------------------------------------------------------------------------
# A dataset LeRobot reads


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A teaching lap, a lap alone and a demonstration round, exported from their directory."""
    logs = tmp_path_factory.mktemp("logs")
    laps = {
        "lap1_teach": write_lap(logs / "lap1_teach.mcap", 30, "teach", seed=1),
        "lap1_alone": write_lap(logs / "lap1_alone.mcap", 20, "alone", seed=2),
        "lidar_round0": write_lap(logs / "lidar_round0.mcap", 12, "demo", seed=3),
    }
    out = tmp_path_factory.mktemp("export") / "dataset"
    assert export(logs, "--out", out, "--repo-id", "lira-hw/test") == 0
    return out, laps


def _table(out: Path, name: str) -> dict:
    return pq.read_table(out / name).to_pydict()


def test_every_decision_is_a_frame_with_the_logged_command_and_labels(exported):
    out, laps = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 5
    assert info["lira_hw"]["version"] and info["robot_type"]
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(
        len(lap["cmd"]) for lap in laps.values()
    )
    episodes = _table(out, "meta/episodes/chunk-000/file-000.parquet")
    data = _table(out, "data/chunk-000/file-000.parquet")
    order = ["lap1_alone", "lap1_teach", "lidar_round0"]  # the directory's laps in name order
    tasks = ["the novice driving alone", "teaching (lira)", "demonstration by the lidar expert"]
    assert episodes["tasks"] == [[task] for task in tasks]
    for e, name in enumerate(order):
        rows = [i for i, ep in enumerate(data["episode_index"]) if ep == e]
        assert len(rows) == len(laps[name]["cmd"]) == episodes["length"][e]
        np.testing.assert_array_equal(
            np.array([data["action"][i] for i in rows]), np.array(laps[name]["cmd"], dtype=np.float32)
        )
        assert [data["timestamp"][i] for i in rows] == pytest.approx(np.arange(len(rows)) / 5, abs=1e-6)
        sources = Counter(data["lira.label_source"][i] for i in rows if data["lira.labelled"][i])
        assert sources == laps[name]["labels"]
    teach = [i for i, ep in enumerate(data["episode_index"]) if ep == 1]
    assert [data["lira.blue"][i] for i in teach] == laps["lap1_teach"]["blue"]
    assert [data["observation.state"][i] for i in teach] == [pytest.approx([0.3, -0.2])] * len(teach)
    demo = [i for i, ep in enumerate(data["episode_index"]) if ep == 2]
    names = info["features"]["lira.variance"]["names"]
    assert names == ["novice", "camera", "lidar"]
    assert all(data["lira.variance"][i][:2] == [-1.0, -1.0] for i in demo)  # not consulted
    stats = json.loads((out / "meta/stats.json").read_text())
    assert stats["action"]["count"] == [info["total_frames"]]
    assert np.array(stats["observation.images.camera"]["mean"]).shape == (3, 1, 1)


def test_lerobot_loads_it_and_a_dataloader_reads_every_frame(exported):
    if not LEROBOT_PYTHON.exists():
        pytest.skip(f"no LeRobot venv at {LEROBOT_PYTHON} (.ci/run builds it; set LIRA_LEROBOT_PYTHON)")
    out, laps = exported
    script = f"""
import json, sys
import torch
from ledataset.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("lira-hw/test", root={str(out)!r})
frames = 0
for batch in torch.utils.data.DataLoader(ds, batch_size=16):
    frames += len(batch["index"])
item = ds[5]  # the sixth frame of the first episode: lap1_alone
print(json.dumps({{
    "episodes": ds.num_episodes, "frames": ds.num_frames, "loaded": frames,
    "image": (item["observation.images.camera"] * 255).tolist(), "task": item["task"],
    "action": item["action"].tolist(),
}}))
"""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "HF_HOME": str(out.parent / "hf")}
    done = subprocess.run(
        [str(LEROBOT_PYTHON), "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    total = sum(len(lap["cmd"]) for lap in laps.values())
    assert (got["episodes"], got["frames"], got["loaded"]) == (3, total, total)
    assert got["task"] == "the novice driving alone"
    assert got["action"] == pytest.approx(laps["lap1_alone"]["cmd"][5], abs=1e-6)
    image = np.array(got["image"])  # 3 x H x W, each channel the logged grey
    assert np.abs(image - laps["lap1_alone"]["images"][5][None]).mean() < 3


def test_lerobot_doctor_finds_no_failure(exported):
    doctor = shutil.which("lerobot-doctor", path=str(Path(sys.executable).parent))
    if doctor is None:
        pytest.skip("lerobot-doctor is not installed (pip install -e '.[dev]')")
    out, _ = exported
    done = subprocess.run([doctor, "check", str(out), "--json"], capture_output=True, text=True, timeout=300)
    report = json.loads(done.stdout)
    failed = [c for c in report["checks"] if c["severity"] == "FAIL"]
    assert not failed, json.dumps(failed, indent=1)


# ---------------------------------------------------------------------------------------------
# Bad input: a clear message, a non-zero exit, nothing at --out


def _refused(capsys, tmp_path, *args) -> str:
    """Export ``args`` to tmp_path/out, expect it refused; the message, with nothing left behind."""
    before = set(tmp_path.iterdir())
    assert export(*args, "--out", tmp_path / "out") == 2
    assert set(tmp_path.iterdir()) == before  # no dataset, nothing half-written beside it
    return capsys.readouterr().err


def test_a_log_with_a_gap_is_refused(tmp_path, capsys):
    write_lap(tmp_path / "lap.mcap", 20, "teach", gap_at=10)
    err = _refused(capsys, tmp_path, tmp_path / "lap.mcap")
    assert f"{tmp_path / 'lap.mcap'} has a gap: no decision for 0.80 s after 1.80 s into the lap" in err


def test_a_log_cut_short_is_refused_with_how_to_recover_it(tmp_path, capsys):
    path = tmp_path / "lap.mcap"
    write_lap(path, 40, "teach", chunk_size=20_000)  # chunks of about four ticks
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # a recorder killed mid-run
    err = _refused(capsys, tmp_path, path)
    assert f"{path} is cut short" in err and f"lira-hw log recover {path}" in err


def test_logs_of_another_kind_are_refused(tmp_path, capsys):
    sensors = tmp_path / "sensors.mcap"  # a recording without the teach node: no decisions
    f = McapFile(sensors)
    msg = msgs.scan_to_msg(Scan(1.0, -math.pi, 2 * math.pi / 360, np.ones(360)))
    f.write("scan", msg.__msgtype__, 10**9, 10**9, msgs.encode(msg))
    f.close()
    err = _refused(capsys, tmp_path, sensors)
    assert f"{sensors} has no /decision messages: not a teaching, driving-alone or demonstration log" in err
    assert "(it holds /scan)" in err
    text = tmp_path / "notes.mcap"
    text.write_text("not a log")
    assert "is not an MCAP log" in _refused(capsys, tmp_path, text)


def test_one_bad_log_among_good_ones_writes_nothing(tmp_path, capsys):
    write_lap(tmp_path / "lap1.mcap", 20, "teach")
    write_lap(tmp_path / "lap2.mcap", 20, "teach", gap_at=5)
    assert "lap2.mcap has a gap" in _refused(capsys, tmp_path, tmp_path / "lap1.mcap", tmp_path / "lap2.mcap")


def test_an_existing_dataset_is_replaced_only_with_force(tmp_path, capsys):
    write_lap(tmp_path / "lap.mcap", 10, "alone")
    out = tmp_path / "out"
    assert export(tmp_path / "lap.mcap", "--out", out) == 0
    info = (out / "meta/info.json").read_text()
    write_lap(tmp_path / "lap.mcap", 15, "alone")
    assert export(tmp_path / "lap.mcap", "--out", out) == 2
    assert f"{out} exists: give --force to replace it" in capsys.readouterr().err
    assert (out / "meta/info.json").read_text() == info
    assert export(tmp_path / "lap.mcap", "--out", out, "--force") == 0
    assert json.loads((out / "meta/info.json").read_text())["total_frames"] == 15
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lap.mcap", "out"]
    other = tmp_path / "mine"
    (other / "notes").mkdir(parents=True)
    assert export(tmp_path / "lap.mcap", "--out", other, "--force") == 2
    assert "is not a LeRobot dataset: not replacing it" in capsys.readouterr().err
    assert (other / "notes").is_dir()


def test_a_write_that_fails_leaves_nothing_half_written(tmp_path):
    """The disk fills up mid-way (a file size limit): a clear message, and no trace at or beside --out."""
    write_lap(tmp_path / "lap.mcap", 300, "teach")
    out = tmp_path / "dataset" / "out"
    out.parent.mkdir()

    def limit() -> None:
        import resource
        import signal

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    lira = Path(sys.executable).parent / "lira-hw"
    done = subprocess.run(
        [str(lira), "export", "lerobot", str(tmp_path / "lap.mcap"), "--out", str(out)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert f"lira-hw: error: cannot write {out}" in done.stderr and "nothing written" in done.stderr
    assert list(out.parent.iterdir()) == []
