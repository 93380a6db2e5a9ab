"""Relearning from MCAP logs: datasets with the right views, labels and sources; experts retrained
deterministically; the novice of an online run reproduced by replaying its labels; bad logs refused."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lira_hw import cli, msgs
from lira_hw import config as config_mod
from lira_hw.interfaces import Frame, Scan
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.policy_set import load_policy_set
from lira_hw.learning.strategy import HumanInput, make_strategy
from lira_hw.logs import LogNotFound
from lira_hw.nodes.recorder import McapFile
from tools.logs.relearn import RelearnError, build_datasets, relearn, relearn_with_report

CONFIG = config_mod.defaults()
PERIOD = 0.2  # 5 Hz ticks
T0 = 1000.0


class LogWriter:
    """Writes scans, images and decisions into a ROS 2-profile MCAP file, as the recorder does."""

    def __init__(self, path: Path, seed: int = 0) -> None:
        self.file = McapFile(path)
        self.rng = np.random.default_rng(seed)

    def put(self, topic: str, msg, t: float) -> None:
        ns = round(t * 1e9)
        self.file.write(topic, msg.__msgtype__, ns, ns, msgs.encode(msg))

    def sensors(self, t: float):
        """A scan (one obstacle) and an image (a dark line) of a random place, stamped ``t``.

        Returns the views relearning must pair with a tick, and the place (bearing [rad] and
        distance [m] of the obstacle, column of the line [px]).
        """
        bearing, distance, column = (
            self.rng.uniform(-0.9, 0.9),
            self.rng.uniform(0.5, 2.5),
            self.rng.uniform(4, 28),
        )
        angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
        ranges = np.where(np.abs(angles - bearing) < 0.2, distance, 3.5) + self.rng.normal(0, 0.01, 360)
        scan = msgs.scan_to_msg(Scan(t, -math.pi, 2 * math.pi / 360, ranges))
        image = np.where(np.abs(np.arange(32) - column) < 2.5, 30, 200)[None, :].repeat(32, axis=0)
        image = np.clip(image + self.rng.normal(0, 5, (32, 32)), 0, 255).astype(np.uint8)
        frame = msgs.frame_to_image(Frame(t, image))
        self.put("scan", scan, t)
        self.put("image", frame, t)
        views = {"lidar": _view("lidar", scan), "camera": _view("camera", frame)}
        return views, (bearing, distance, column)

    def decision(self, t: float, **fields) -> None:
        self.put("decision", msgs.decision_msg(t, **fields), t)

    def close(self) -> None:
        self.file.close()


def _view(sensor: str, msg) -> np.ndarray:
    """The view of a message after the CDR round trip, computed the way the teach node does."""
    msg = msgs.decode(msgs.encode(msg), msg.__msgtype__)
    if sensor == "lidar":
        return lidar_view(msgs.msg_to_scan(msg), CONFIG)
    return camera_view(msgs.image_to_frame(msg), CONFIG)


def demo_fields(sensor: str, label: tuple[float, float]) -> dict:
    return {
        "strategy": "demonstration",
        "source": "teacher",
        "labelled": True,
        "label_source": "teacher",
        "label_linear": label[0],
        "label_angular": label[1],
        "policy_names": [sensor],
    }


def teach_fields(source: str, label: tuple[float, float] | None) -> dict:
    fields = {
        "strategy": "lira",
        "source": source,
        "theta": 0.4,
        "policy_names": ["novice", "camera", "lidar"],
    }
    if label is not None:
        fields |= {
            "labelled": True,
            "label_source": source,
            "label_linear": label[0],
            "label_angular": label[1],
        }
    return fields


# ---------------------------------------------------------------------------------------------
# Datasets (no training)


def test_datasets_pair_each_label_with_the_views_the_teach_node_saw(tmp_path):
    log = LogWriter(tmp_path / "mixed.mcap")
    expected = {"lidar": [], "camera": [], "teaching": []}
    plan = (
        [("demo", "lidar")] * 6
        + [("demo", "camera")] * 4
        + [("teach", "human")] * 5
        + [("teach", "expert:lidar")] * 3
        + [("teach", "average")] * 2
        + [("teach", None)] * 4
    )
    t = T0
    for k, (kind, who) in enumerate(plan):
        t = T0 + k * PERIOD
        views, _ = log.sensors(t)
        # A newer scan that the recorder logged before the decision: not what the node decided from.
        log.put("scan", msgs.scan_to_msg(Scan(t + 0.1, -math.pi, 0.1, np.full(63, 0.5))), t + 0.1)
        label = (0.01 * k, -0.02 * k)
        if kind == "demo":
            log.decision(t, **demo_fields(who, label))
            expected[who].append((views, label))
        else:
            log.decision(t, **teach_fields(who or "novice", label if who else None))
            if who:
                expected["teaching"].append((views, label, who))
    # A labelled tick 0.7 s after the last sensors (teach.stale_after is 0.5 s): skipped, counted.
    log.decision(t + 0.7, **teach_fields("human", (0.1, 0.0)))
    log.file.write("scan", "sensor_msgs/msg/LaserScan", 1, 1, b"\x00\x01garbage")
    log.close()

    data = build_datasets([tmp_path / "mixed.mcap"], CONFIG)

    assert sorted(data.demonstrations) == ["camera", "lidar"]
    for sensor in ("lidar", "camera"):
        demos = data.demonstrations[sensor]
        assert len(demos) == len(expected[sensor])
        assert set(demos.sources) == {"teacher"}
        np.testing.assert_array_equal(demos.labels, [label for _, label in expected[sensor]])
        for other in ("lidar", "camera"):
            np.testing.assert_array_equal(demos.views(other), [v[other] for v, _ in expected[sensor]])
    teaching = data.teaching
    assert list(teaching.sources) == [who for _, _, who in expected["teaching"]]
    np.testing.assert_array_equal(teaching.labels, [label for _, label, _ in expected["teaching"]])
    np.testing.assert_array_equal(teaching.lidar, [v["lidar"] for v, _, _ in expected["teaching"]])
    np.testing.assert_array_equal(teaching.camera, [v["camera"] for v, _, _ in expected["teaching"]])
    np.testing.assert_allclose(np.diff(teaching.stamps), PERIOD, atol=1e-6)
    assert teaching.lidar.shape == (10, 130) and teaching.camera.shape == (10, 32, 32)
    (report,) = data.reports
    assert report.decisions == len(plan) + 1 and report.stale == 1 and report.malformed == 1
    assert dict(report.labels) == {
        "demo:lidar": 6,
        "demo:camera": 4,
        "human": 5,
        "expert:lidar": 3,
        "average": 2,
    }
    assert data.teaching_experts == {"camera", "lidar"} and report.thetas == {0.4}


def test_datasets_of_several_logs_keep_the_order_and_the_log_of_origin(tmp_path):
    paths = []
    for n, name in enumerate(("first.mcap", "second.mcap")):
        log = LogWriter(tmp_path / name, seed=n)
        for k in range(3 + n):
            t = T0 + k * PERIOD
            log.sensors(t)
            log.decision(t, **teach_fields("human", (0.1 * n, 0.01 * k)))
        log.close()
        paths.append(tmp_path / name)
    data = build_datasets(paths, CONFIG)
    assert list(data.teaching.logs) == [str(paths[0])] * 3 + [str(paths[1])] * 4
    assert list(data.teaching.labels[:, 0]) == [0.0] * 3 + [0.1] * 4
    assert data.demonstrations == {} and [r.used for r in data.reports] == [3, 4]
    # An evaluation lap (decisions, none labelled) among them gives nothing and is no error.
    _unlabelled_log(tmp_path / "alone.mcap")
    data = build_datasets([paths[0], tmp_path / "alone.mcap", paths[1]], CONFIG)
    assert [r.used for r in data.reports] == [3, 0, 4] and len(data.teaching) == 7


def test_runs_whose_clock_restarts_in_one_log_are_paired_each_with_its_own_sensors(tmp_path):
    """A directory of two laps is one log; the second lap's sim clock starts again at the same time."""
    expected = []
    for lap in range(2):
        log = LogWriter(tmp_path / "laps" / f"lap_{lap}.mcap", seed=lap)
        for k in range(5):
            t = T0 + k * PERIOD
            views = log.sensors(t) if lap == 0 or k > 0 else None  # lap 1 tick 0: no sensors yet
            log.decision(t, **teach_fields("human", (0.1, 0.01 * (5 * lap + k))))
            if views is not None:
                expected.append((views[0], 0.01 * (5 * lap + k)))
        log.close()
    data = build_datasets([tmp_path / "laps"], CONFIG)
    assert data.reports[0].stale == 1 and len(data.teaching) == 9
    np.testing.assert_array_equal(data.teaching.labels[:, 1], [label for _, label in expected])
    np.testing.assert_array_equal(data.teaching.lidar, [v["lidar"] for v, _ in expected])
    np.testing.assert_array_equal(data.teaching.camera, [v["camera"] for v, _ in expected])


def _no_sensor_log(path: Path) -> None:
    log = LogWriter(path)
    for k in range(4):
        log.decision(T0 + k * PERIOD, **teach_fields("human", (0.1, 0.0)))
    log.close()


def _unlabelled_log(path: Path) -> None:
    log = LogWriter(path)
    for k in range(4):
        log.sensors(T0 + k * PERIOD)
        log.decision(T0 + k * PERIOD, **teach_fields("novice", None))
    log.close()


def _empty_log(path: Path) -> None:
    McapFile(path).close()


def _garbage_file(path: Path) -> None:
    path.write_bytes(b"this is not an MCAP file at all" * 10)


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (_empty_log, "no /decision messages"),
        (_garbage_file, "not an MCAP log"),
        (_unlabelled_log, "4 decisions in 1 log\\(s\\), none labelled"),
        (_no_sensor_log, "4 labelled decisions, none usable: 4 without a /scan and /image"),
    ],
)
def test_a_log_without_usable_labels_is_a_clear_error_and_writes_nothing(tmp_path, capsys, make, why):
    path = tmp_path / "bad.mcap"
    make(path)
    with pytest.raises(RelearnError, match=why):
        relearn([path], CONFIG, tmp_path / "out")
    assert cli.main(["relearn", str(path), "--out", str(tmp_path / "out")]) == 2
    assert why.replace("\\", "") in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap"]


def test_a_missing_log_or_missing_experts_are_clear_errors(tmp_path):
    with pytest.raises(LogNotFound):
        relearn([tmp_path / "nothing.mcap"], CONFIG, tmp_path / "out")
    # Teaching labels that consulted two experts, but no demonstrations and no --experts set.
    log = LogWriter(tmp_path / "teach.mcap")
    for k in range(3):
        log.sensors(T0 + k * PERIOD)
        log.decision(T0 + k * PERIOD, **teach_fields("human", (0.1, 0.0)))
    log.close()
    with pytest.raises(RelearnError, match="no demonstrations of camera, lidar"):
        relearn([tmp_path / "teach.mcap"], CONFIG, tmp_path / "out")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# Policies (trains small experts: module-scoped)


def _demo_label(sensor: str, place: tuple[float, float, float]) -> tuple[float, float]:
    """What each expert's demonstrator does: steer away from the obstacle, or toward the line."""
    bearing, distance, column = place
    if sensor == "lidar":
        return (0.05 + 0.05 * distance, -np.sign(bearing) * (2.5 - distance) * 0.8)
    return (0.15, (16.0 - column) / 12.0 * 1.5)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A demonstration log, a policy set relearned from it, and an online LIRA run logged with it."""
    tmp = tmp_path_factory.mktemp("relearn")
    demo = LogWriter(tmp / "demo.mcap", seed=1)
    for k in range(60):
        t = T0 + k * PERIOD
        _, place = demo.sensors(t)
        sensor = "lidar" if k % 2 else "camera"
        demo.decision(t, **demo_fields(sensor, _demo_label(sensor, place)))
    demo.close()
    first = relearn([tmp / "demo.mcap"], CONFIG, tmp / "first")

    # Online: the teach node's strategy on the logged views, a human stepping in every third tick.
    # The run revisits the demonstrated places (same seed), so the experts are confident there.
    online = load_policy_set(tmp / "first", CONFIG)
    strategy = make_strategy("lira", online.experts, online.novice, CONFIG)
    _teach_online(strategy, tmp / "teach.mcap")
    return tmp, first, strategy.novice


def _teach_online(strategy, path) -> None:
    """40 ticks of the teach node's ``strategy`` on the logged views, a human stepping in every third."""
    log = LogWriter(path, seed=1)
    for k in range(40):
        t = T0 + 100 + k * PERIOD
        obs, _ = log.sensors(t)
        human = HumanInput(active=True, linear=0.1, angular=0.6 * math.sin(k)) if k % 3 == 0 else HumanInput()
        decision = strategy.decide(obs, human)
        log.decision(t, **decision.to_msg_fields())
    log.close()


def _same_gp(a, b) -> None:
    np.testing.assert_array_equal(a.gp.inputs, b.gp.inputs)
    np.testing.assert_array_equal(a.gp.targets, b.gp.targets)
    assert a.gp.hyper.to_dict() == b.gp.hyper.to_dict()


def test_relearning_the_same_logs_twice_gives_identical_policies_and_the_online_novice(run):
    tmp, first, online_novice = run
    assert [e.name for e in first.experts] == ["camera", "lidar"] and first.novice.size == 0
    assert [e.size for e in first.experts] == [30, 30]
    result = relearn_with_report([tmp / "demo.mcap", tmp / "teach.mcap"], CONFIG, tmp / "second")
    again = result.policy_set
    for a, b in zip(first.experts, again.experts, strict=True):
        _same_gp(a, b)  # retrained from the same demonstrations: the same expert, bit for bit
    labels = len(result.datasets.teaching)
    sources = set(result.datasets.teaching.sources)
    assert labels >= 14 and "human" in sources and sources & {"expert:lidar", "expert:camera", "average"}
    assert online_novice.size > 0
    _same_gp(again.novice, online_novice)  # replaying the labels in order is the run's novice
    np.testing.assert_array_equal(result.novice_sizes, result.datasets.teaching.novice_sizes)


def test_with_doubts_relearning_replays_every_policys_doubt_as_the_run_learnt_it(run, tmp_path):
    tmp, _, _ = run
    # theta 0.5: only a view a policy knew is judged for its doubt, and with the experts' lengthscales
    # capped (learning.expert_lengthscale_cap) the novice of these 40 ticks was confident at none at 0.2
    config = CONFIG.with_overrides({"learning.doubt_lengthscale_cap": 1.0, "learning.theta": 0.5})
    online = load_policy_set(tmp / "first", config)
    strategy = make_strategy("lira", online.experts, online.novice, config)
    _teach_online(strategy, tmp_path / "teach.mcap")
    again = relearn([tmp_path / "teach.mcap"], config, tmp_path / "again", experts=tmp / "first")
    for a, b in zip([*online.experts, strategy.novice], [*again.experts, again.novice], strict=True):
        assert b.doubt.n == a.doubt.n > 0, b.name
        np.testing.assert_array_equal(b.doubt.gp.inputs, a.doubt.gp.inputs)
        np.testing.assert_array_equal(b.doubt.gp.targets, a.doubt.gp.targets)
    assert (again.novice.doubt.gp.targets > 0.5).any()  # the person did show the novice wrong


def test_with_a_risk_relearning_replays_the_takeovers_into_the_doubts(run, tmp_path):
    tmp, _, _ = run
    # every policy's risk (the novice's is a part of it); theta 0.5 lets the novice drive between the
    # person's takeovers (see the doubts' test); a horizon of 1 tick
    config = CONFIG.with_overrides(
        {"learning.risk_horizon": 0.2, "learning.risk_policies": "all", "learning.theta": 0.5}
    )
    online = load_policy_set(tmp / "first", config)
    strategy = make_strategy("lira", online.experts, online.novice, config)
    _teach_online(strategy, tmp_path / "teach.mcap")
    assert strategy.risk.takeovers > 0
    again = relearn([tmp_path / "teach.mcap"], config, tmp_path / "again", experts=tmp / "first")
    pairs = zip([strategy.novice, *online.experts], [again.novice, *again.experts], strict=True)
    for a, b in pairs:
        assert b.doubt.n == a.doubt.n > 0, b.name
        np.testing.assert_array_equal(b.doubt.gp.inputs, a.doubt.gp.inputs)
        np.testing.assert_array_equal(b.doubt.gp.targets, a.doubt.gp.targets)
    outcomes = again.novice.doubt.gp.targets.ravel()
    assert outcomes.min() < 0.5 < outcomes.max()  # taken over, and driven on safely


def test_relearning_with_kept_experts_replays_the_novice_and_refit_changes_only_its_kernel(run, capsys):
    tmp, first, online_novice = run
    kept = [relearn([tmp / "teach.mcap"], CONFIG, tmp / name, experts=tmp / "first") for name in ("c1", "c2")]
    _same_gp(kept[0].novice, kept[1].novice)
    _same_gp(kept[0].novice, online_novice)
    for a, b in zip(first.experts, kept[0].experts, strict=True):
        _same_gp(a, b)

    out = tmp / "refit"
    args = ["relearn", str(tmp / "teach.mcap"), "--out", str(out), "--experts", str(tmp / "first"), "--refit"]
    args += ["--plot", str(tmp / "relearn.png")]
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "teach.mcap" in printed and "human" in printed
    assert f"novice {online_novice.size} points" in printed and "hyperparameters refitted" in printed
    assert (tmp / "relearn.png").stat().st_size > 10_000
    refit = load_policy_set(out, CONFIG).novice
    np.testing.assert_array_equal(refit.gp.inputs, online_novice.gp.inputs)
    np.testing.assert_array_equal(refit.gp.targets, online_novice.gp.targets)
    assert refit.gp.hyper.to_dict() != online_novice.gp.hyper.to_dict()


def test_a_bad_log_never_replaces_a_good_policy_set(run, tmp_path):
    tmp = run[0]
    before = {p.name: p.read_bytes() for p in (tmp / "first").iterdir()}
    _empty_log(tmp_path / "empty.mcap")
    with pytest.raises(RelearnError):
        relearn([tmp / "teach.mcap", tmp_path / "empty.mcap"], CONFIG, tmp / "first", experts=tmp / "first")
    assert {p.name: p.read_bytes() for p in (tmp / "first").iterdir()} == before


def test_a_recorded_lockstep_lap_over_the_bus_relearns_to_the_novice_it_taught(run, bus_config, tmp_path):
    """The real thing: sim node, teach node and recorder on a zenoh session; the log's labels replayed
    with the run's experts give the run's novice exactly (the pairing is the teach node's)."""
    from tools.teaching.laps import run_lap

    tmp, first, _ = run
    strategy = make_strategy("lira", first.experts, load_policy_set(tmp / "first").novice, bus_config)
    run_lap(bus_config, strategy, teaching=True, record=tmp_path / "lap.mcap", max_ticks=80)
    result = relearn_with_report([tmp_path / "lap.mcap"], bus_config, tmp_path / "out", experts=tmp / "first")
    (report,) = result.datasets.reports
    assert report.decisions >= 80 and report.used > 0 and report.stale == 0 and report.malformed == 0
    assert result.policy_set.novice.size == strategy.novice.size > 0
    np.testing.assert_array_equal(result.novice_sizes, result.datasets.teaching.novice_sizes)
    _same_gp(result.policy_set.novice, strategy.novice)


def test_refit_of_a_novice_too_small_to_fit_is_refused_and_writes_nothing(run, tmp_path):
    tmp = run[0]
    log = LogWriter(tmp_path / "one.mcap")
    log.sensors(T0)
    log.decision(T0, **teach_fields("human", (0.1, 0.2)))
    log.close()
    with pytest.raises(RelearnError, match="--refit needs a novice with at least 2 points, it has 1"):
        relearn([tmp_path / "one.mcap"], CONFIG, tmp_path / "out", experts=tmp / "first", refit=True)
    assert not (tmp_path / "out").exists()
    assert relearn([tmp_path / "one.mcap"], CONFIG, tmp_path / "out", experts=tmp / "first").novice.size == 1
