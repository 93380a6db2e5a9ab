"""``lira-hw bench calibration``: the AUROC, the judged lap and the whole command on a tiny real run."""

from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.cli import main
from lira_hw.learning.gp import Hyperparameters, OnlineGP
from lira_hw.learning.policy import GPPolicy, action_scale
from sim.physics import SimWorld
from sim.world import make_world
from tools.calibration.judge import (
    PUSH,
    USER,
    TickSample,
    _with_takeovers,
    auroc,
    auroc_interval,
    figures,
    judge_lap,
    line_in_view,
    taught_label_off,
    view_ceiling,
    warning_auroc,
)
from tools.teaching.pushes import Pushes


def _pairwise_auroc(scores, positives) -> float:
    """The definition: P(a positive scores above a negative), ties counting one half."""
    pos = [s for s, p in zip(scores, positives, strict=True) if p]
    neg = [s for s, p in zip(scores, positives, strict=True) if not p]
    wins = sum((a > b) + 0.5 * (a == b) for a, b in itertools.product(pos, neg))
    return wins / (len(pos) * len(neg))


def test_auroc_of_known_cases():
    wrong = [False, False, True, True]
    assert auroc([0.1, 0.2, 0.8, 0.9], wrong) == 1.0  # unsure exactly where wrong
    assert auroc([0.9, 0.8, 0.2, 0.1], wrong) == 0.0  # unsure exactly where right
    assert auroc([0.3, 0.3, 0.3, 0.3], wrong) == 0.5  # one value everywhere tells nothing
    assert math.isnan(auroc([0.1, 0.2], [True, True]))  # no right tick: undefined
    rng = np.random.default_rng(3)
    scores = rng.integers(0, 5, 200) / 4  # many ties
    positives = rng.random(200) < 0.3 + 0.4 * scores
    assert auroc(scores, positives) == pytest.approx(_pairwise_auroc(scores, positives))


def _mistakes(rng: np.random.Generator, runs: int, n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """``n`` ticks with ``runs`` mistakes of 5 ticks each, and an s that is higher there but noisy,
    its noise holding for 5 ticks as a policy's s does along its path."""
    wrong = np.zeros(n, dtype=bool)
    for start in rng.choice(np.arange(0, n - 5, 10), runs, replace=False):
        wrong[start : start + 5] = True
    return np.repeat(rng.normal(0, 1, n // 5), 5) + wrong, wrong


def test_the_auroc_interval_is_wide_for_a_few_mistakes_and_narrow_for_many():
    rng = np.random.default_rng(2)
    widths = {}
    for runs in (4, 200):  # the same s for a mistake, 20 wrong ticks in 4 runs or 1000 in 200
        s, wrong = _mistakes(rng, runs)
        low, high = auroc_interval(s, wrong)
        assert low <= auroc(s, wrong) <= high
        widths[runs] = high - low
    assert widths[4] > 0.2 and widths[200] < 0.08  # four mistakes cannot tell 0.7 from 0.9
    assert auroc_interval(s, np.zeros_like(wrong)) is None  # no wrong tick: no AUROC, no interval
    assert auroc_interval(s, wrong) == auroc_interval(s, wrong)  # seeded: the same figures twice
    result = figures([TickSample(float(v), bool(w), "p", True) for v, w in zip(s, wrong, strict=True)], 0.5)
    assert result["wrong_runs"] == 200 and result["wrong_ticks"] == 1000


def test_a_collision_its_reference_makes_too_counts_right_as_taught():
    right = [TickSample(0.1, False, "p", True)] * 50
    speed = [TickSample(0.9, True, "p", True, linear_off=True)] * 5  # unsure where it drove too fast
    taught = [TickSample(0.0, True, "p", True, collision=True, reference_collision=True)] * 5
    own = [TickSample(0.0, True, "p", True, collision=True, reference_collision=False)] * 5
    result = figures(right + speed + taught, 0.5)
    assert result["auroc"] < 0.6 and result["auroc_as_taught"] == 1.0
    assert figures(right + speed + own, 0.5)["auroc_as_taught"] == figures(right + speed + own, 0.5)["auroc"]
    assert result["collision_ticks_reference_too"] == 5


class ConstantEncoder:
    """A camera encoder that maps every view to the same latent: the policy sees one situation."""

    sensor, latent = "camera", 2

    def encode(self, views: np.ndarray) -> np.ndarray:
        return np.zeros((len(views), self.latent))


def test_a_policy_confidently_wrong_is_confident_at_nearly_every_wrong_tick():
    config = config_mod.defaults()
    # taught once to reverse and spin, at the only latent it will ever see: s ~ 0 everywhere
    gp = OnlineGP(Hyperparameters(np.ones(2), 1.0, 1e-4), 2, 10, np.zeros((1, 2)), np.array([[-1.0, 1.0]]))
    policy = GPPolicy("spinner", {"camera": ConstantEncoder()}, gp, action_scale(config))
    spec = make_world("line", 1000, length=12.0)
    ticks = judge_lap(policy, spec, config, max_ticks=60)
    result = figures(ticks, float(config["learning"]["theta"]))
    assert result["ticks"] == 60 and result["wrong_ticks"] >= 55
    assert result["confident_when_wrong"] > 0.95
    assert result["taught_wrong_when_wrong"] > 0.95  # wrong at the one view it was taught: aliased
    assert {t.view for t in ticks} == {(0.0, 0.0)}  # the one input it ever saw, kept for the view ceiling
    # the scripted user took over (a stall, or the robot leaving the course), so the lap went on
    assert any(t.driver.startswith("user:") for t in ticks)
    assert any(t.driver == "spinner" for t in ticks)


def test_a_pushed_lap_has_the_same_pushes_for_the_same_seed_and_they_are_not_judged():
    config = config_mod.defaults()
    gp = OnlineGP(Hyperparameters(np.ones(2), 1.0, 1e-4), 2, 10, np.zeros((1, 2)), np.array([[0.1, 0.0]]))
    policy = GPPolicy("creeper", {"camera": ConstantEncoder()}, gp, action_scale(config))  # 0.1 m/s ahead
    spec = make_world("line", 1000, length=12.0)
    laps = [
        judge_lap(policy, spec, config, max_ticks=60, pushes=Pushes(seed, every=4.0)) for seed in (7, 7, 8)
    ]
    pushed = [[i for i, t in enumerate(lap) if t.driver == PUSH] for lap in laps]
    assert pushed[0] == pushed[1] and [t.distance for t in laps[0]] == [t.distance for t in laps[1]]
    assert pushed[0] and pushed[0][0] == 20  # the first push at 4 s of sim time (5 Hz), none before
    assert [t.distance for t in laps[0]] != [t.distance for t in laps[2]]  # another seed, other pushes
    result = figures(laps[0], float(config["learning"]["theta"]))
    assert result["push_ticks"] == len(pushed[0]) and result["ticks"] == 60 - len(pushed[0])
    assert laps[0][pushed[0][-1] + 1].driver == "creeper"  # afterwards the policy drives again


def test_line_in_view_agrees_with_the_rendered_camera_image():
    config = config_mod.defaults()
    spec = make_world("line", 1000, length=12.0)
    with SimWorld.from_config(config, spec) as world:
        x, y, yaw = spec.start
        world.set_pose(x + 2.0, y, yaw)  # on the line, looking along it
        assert line_in_view(spec, world.pose, world.camera)
        assert (world.image().image < 100).sum() > 20
        world.set_pose(x + 2.0, y + 1.5, yaw + math.pi / 2)  # beside the line, looking away from it
        assert not line_in_view(spec, world.pose, world.camera)
        assert (world.image().image < 100).sum() == 0


def _fractions(entry: dict) -> None:
    for key in ("auroc", "confident_when_wrong", "unsure_when_right"):
        assert key in entry
        assert entry[key] is None or 0.0 <= entry[key] <= 1.0, (key, entry[key])
    assert entry["ticks"] == entry["wrong_ticks"] + entry["right_ticks"] > 0
    assert entry["wrong_runs"] <= entry["wrong_ticks"] and (entry["wrong_runs"] > 0) == (
        entry["wrong_ticks"] > 0
    )
    if "collision_ticks" in entry:  # a collision its reference would make too is one of its collisions
        assert 0 <= entry["collision_ticks_reference_too"] <= entry["collision_ticks"]
    if entry["auroc_interval"] is not None:
        low, high = entry["auroc_interval"]
        assert 0.0 <= low <= high <= 1.0
    for part in ("steering", "speed"):  # the other part not counted: fewer or as many wrong ticks
        if part in entry:
            _fractions(entry[part])
            assert entry[part]["wrong_ticks"] <= entry["wrong_ticks"]


def test_bench_calibration_teaches_a_novice_and_writes_each_policys_figures(tmp_path, bus_config, policy_dir):
    out, result_file = tmp_path / "calibration", tmp_path / "calibration.json"
    argv = ["bench", "calibration", "--experts", str(policy_dir), "--laps", "1", "--layouts", "1"]
    argv += ["--out", str(out), "--json", str(result_file), "--set", "sim.length=12"]
    argv += ["--set", f"bus.port={bus_config['bus']['port']}"]
    assert main(argv) == 0
    result = json.loads(result_file.read_text())
    assert set(result["policies"]) == {"novice", "camera", "lidar"}
    _fractions(result["policies"]["novice"])
    for expert, world in (("camera", "line"), ("lidar", "forest")):
        entry = result["policies"][expert]
        assert entry["world"] == world
        _fractions(entry)
        _fractions(entry["paper_course"])
        # judged against the demonstrator it learnt from, and against the user as well
        assert entry["judged_against"] == "demonstrator" and entry["paper_course"]["judged_against"] == "user"
        assert entry["vs_demonstrator"]["wrong_ticks"] == entry["wrong_ticks"]
        _fractions(entry["vs_user"])
        # its own world with the user's pushes, undisturbed beside it; pushes only counted, not judged
        assert entry["laps"] == "pushed" and entry["push_ticks"] > 0
        _fractions(entry["undisturbed"])
        _fractions(entry["undisturbed"]["vs_user"])
        assert entry["undisturbed"]["push_ticks"] == entry["paper_course"]["push_ticks"] == 0
    assert result["policies"]["camera"]["wrong_ticks"] > 0  # pushed off its line, it goes wrong
    assert result["policies"]["camera"]["auroc"] is not None
    novice = result["policies"]["novice"]
    assert (
        novice["laps"] == "undisturbed" and novice["push_ticks"] == 0 and novice["pushed"]["push_ticks"] > 0
    )
    assert (
        "steering" in result["policies"]["novice"]
        and "steering" in result["policies"]["lidar"]["paper_course"]
    )
    assert result["policies"]["lidar"]["view_ceiling_auroc"] is None  # one layout: no other to fit on
    assert result["doubt_outcomes"] == {"camera": None, "lidar": None, "novice": None}  # the default: none
    share = result["unasked_while_confident"]
    assert share is None or 0.0 <= share <= 1.0
    assert result["seeds"] == [1000]
    assert (out / "calibration.png").stat().st_size > 10_000
    with open(result["ticks_csv"]) as f:  # every judged tick, readable by another tool
        rows = list(csv.DictReader(f))
    assert len(rows) == sum(lap["ticks"] for lap in result["laps"])
    for lap in result["laps"]:  # which side of the line each lap kept, and how far off it ran
        key = (lap["policy"], lap["world"], str(lap["seed"]), str(lap["pushed"]))
        d = np.array(
            [float(r["distance"]) for r in rows if (r["policy"], r["world"], r["seed"], r["pushed"]) == key]
        )
        assert lap["mean_offset_m"] == pytest.approx(d.mean(), abs=1e-3)
        assert lap["rms_offset_m"] == pytest.approx(np.sqrt((d * d).mean()), abs=1e-3)
    novice_rows = [r for r in rows if r["policy"] == "novice" and r["pushed"] == "False"]
    assert len(novice_rows) == result["policies"]["novice"]["ticks"]
    assert sum(r["wrong"] == "True" for r in novice_rows) == result["policies"]["novice"]["wrong_ticks"]
    # each row has the policy's command and the reference's: its speed is off where they differ
    tol = result["agree_tol"] * config_mod.defaults()["base"]["max_linear"]
    judged = [r for r in novice_rows if r["driver"] != PUSH and r["reference_linear"] != "nan"]
    assert judged
    for r in judged:
        gap = abs(float(r["linear"]) - float(r["reference_linear"]))
        assert abs(gap - tol) < 1e-9 or (gap > tol) == (r["linear_off"] == "True")
    # the taught set is kept with its teaching summary: measured again as it is, the same novice (its
    # GP rebuilt from the saved data may differ in the last bits, and a lap is chaotic at that scale)
    again = tmp_path / "again.json"
    argv = ["bench", "calibration", "--policies", str(out / "policies"), "--seeds", "1000"]
    argv += ["--out", str(tmp_path / "again"), "--json", str(again), "--set", "sim.length=12"]
    assert main(argv) == 0
    novice, before = json.loads(again.read_text())["policies"]["novice"], result["policies"]["novice"]
    assert novice["ticks"] == pytest.approx(before["ticks"], rel=0.1)
    assert novice["wrong_rate"] == pytest.approx(before["wrong_rate"], abs=0.1)
    measured = json.loads(again.read_text())
    assert measured["unasked_while_confident"] == share


def test_bench_calibration_refuses_a_taught_layout_as_held_out(capsys):
    assert main(["bench", "calibration", "--seeds", "1000", "0"]) == 2
    assert "--seeds: 0 is the layout taught on (sim.seed)" in capsys.readouterr().err
    assert main(["bench", "calibration", "--layouts", "0"]) == 2
    assert "--layouts must be at least 1" in capsys.readouterr().err


def test_the_taught_label_is_the_one_at_the_nearest_point_as_the_kernel_sees_it():
    """Two taught points: (1, 0) is nearer in raw units, (0, 3) in the kernel's (lengthscales 0.1, 10)."""
    X, Y = np.array([[1.0, 0.0], [0.0, 3.0]]), np.array([[1.0, 0.0], [0.0, 0.0]])
    gp = OnlineGP(Hyperparameters(np.array([0.1, 10.0]), 1.0, 1e-2), 2, 10, X, Y)
    policy = GPPolicy("p", {"camera": ConstantEncoder()}, gp, [1.0, 1.0])
    x = np.zeros(2)
    assert taught_label_off(policy, x, np.array([0.0, 0.1]), 0.25) is False  # (0, 3)'s label fits
    assert taught_label_off(policy, x, np.array([1.0, 0.0]), 0.25) is True
    empty = GPPolicy("e", {"camera": ConstantEncoder()}, OnlineGP(gp.hyper, 2, 10), [1.0, 1.0])
    assert taught_label_off(empty, x, np.zeros(2), 0.25) is None


def _layout(rng: np.random.Generator, wrong_where, n: int = 300) -> list[TickSample]:
    """``n`` ticks at random 2-D inputs, wrong where ``wrong_where(inputs)``; every tenth a push's."""
    views = rng.uniform(-1, 1, (n, 2))
    wrong = wrong_where(views)
    return [
        TickSample(0.0, bool(w), PUSH if i % 10 == 0 else "p", True, view=tuple(v))
        for i, (v, w) in enumerate(zip(views, wrong, strict=True))
    ]


def test_the_view_ceiling_tells_mistakes_the_view_shows_from_mistakes_it_does_not():
    rng = np.random.default_rng(5)
    visible = [_layout(rng, lambda v: v[:, 0] > 0.3) for _ in range(3)]  # wrong at one side of the view
    assert view_ceiling(visible) > 0.95
    coin = [_layout(rng, lambda v: rng.random(len(v)) < 0.5) for _ in range(3)]  # wrong by chance
    assert 0.4 < view_ceiling(coin) < 0.6
    # aliased: the same views wrong on one layout and right on the other, as where the path the
    # user follows is not in the view; fitted to the other layout, the vote is wrong-way round
    aliased = [_layout(rng, lambda v: v[:, 0] > 0), _layout(rng, lambda v: v[:, 0] <= 0)]
    assert view_ceiling(aliased) < 0.1
    assert view_ceiling(visible[:1]) is None  # one layout: nothing to fit on
    assert view_ceiling([[replace(t, view=()) for t in lap] for lap in visible]) is None  # no inputs
    # a push's ticks are not judged: wrong everywhere, they change nothing
    pushed = [[replace(t, wrong=True) if t.driver == PUSH else t for t in lap] for lap in visible]
    assert view_ceiling(pushed) == view_ceiling(visible)


def test_s_as_a_warning_counts_the_ticks_within_a_second_before_the_user_steps_in_unasked():
    # the policy drives; the user steps in (safety) at ticks 10 and 30, a push at 20 is not stepping in
    drivers = ["p"] * 40
    drivers[10:13] = [f"{USER}:safety"] * 3
    drivers[20:23] = [PUSH] * 3
    drivers[30:32] = [f"{USER}:stall"] * 2
    s = [0.9 if i in (5, 6, 7, 8, 9, 25, 26, 27, 28, 29) else 0.01 for i in range(40)]
    ticks = _with_takeovers([TickSample(v, False, d, True) for v, d in zip(s, drivers, strict=True)], 5)
    soon = [i for i, t in enumerate(ticks) if t.takeover_soon]
    assert soon == [5, 6, 7, 8, 9, 25, 26, 27, 28, 29]  # 5 ticks (1 s at 5 Hz) before each onset
    assert warning_auroc(ticks) == 1.0  # s rose exactly there
    flat = [replace(t, s=0.1) for t in ticks]
    assert warning_auroc(flat) == 0.5
    assert warning_auroc([replace(t, takeover_soon=False) for t in ticks]) is None
