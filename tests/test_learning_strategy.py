"""Every branch of the per-tick decision, each from a situation: where the experts' and the novice's
data are, and what the human does. The sensors' latents are 1-D features here (the view is the
latent), so each situation is a point (lidar feature, camera feature) and its meaning is plain.
"""

from __future__ import annotations

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw import msgs
from lira_hw.interfaces import GamepadState
from lira_hw.learning.gp import Hyperparameters, OnlineGP
from lira_hw.learning.policy import GPPolicy, action_scale, make_novice
from lira_hw.learning.strategy import Decision, HumanInput, make_strategy

# the novice as the paper makes it, with the experts' hyperparameters: a label is then learnt only near
# its view, so each decision below can be checked exactly (test_learning_policy covers the default)
CONFIG = config_mod.defaults().with_overrides({"learning.novice_lengthscales": "experts"})
THETA = CONFIG["learning"]["theta"]
SLOW = CONFIG["learning"]["slowdown"]
STRAIGHT = np.array([0.2, 0.0])
TURN = np.array([0.1, 2.0])
FAR = 5.0  # a feature value far from every policy's data


class Feature:
    """The view is already the latent (a 1-D feature); counts how often it is asked."""

    def __init__(self, sensor: str) -> None:
        self.sensor, self.latent, self.calls = sensor, 1, 0

    def encode(self, views: np.ndarray) -> np.ndarray:
        self.calls += 1
        return np.asarray(views, dtype=np.float64).reshape(len(views), 1)


def expert(sensor: str, action_at) -> GPPolicy:
    """An expert with demonstrations on [0, 1] of its feature; ``action_at(x)`` gives the label."""
    xs = np.linspace(0.0, 1.0, 41)[:, None]
    scale = action_scale(CONFIG)
    Y = np.array([action_at(x) for x in xs[:, 0]]) / scale
    gp = OnlineGP(Hyperparameters([0.1], 1.0, 1e-4), 2, 2000, xs, Y)
    return GPPolicy(sensor, {sensor: Feature(sensor)}, gp, scale)


@pytest.fixture
def lira():
    """LiDAR: straight everywhere. Camera: straight on [0, 0.5], a turn beyond (sees a 'line')."""
    experts = [
        expert("lidar", lambda x: STRAIGHT),
        expert("camera", lambda x: STRAIGHT if x <= 0.5 else TURN),
    ]
    return make_strategy("lira", experts, make_novice(experts, CONFIG), CONFIG)


def obs(lidar: float, camera: float) -> dict[str, np.ndarray]:
    return {"lidar": np.array([lidar]), "camera": np.array([camera])}


def human(action=None, long_term: bool = False) -> HumanInput:
    if action is None:
        return HumanInput(long_term=long_term)
    return HumanInput(active=True, linear=action[0], angular=action[1], long_term=long_term)


def executed(d: Decision) -> np.ndarray:
    return np.array([d.linear, d.angular])


def test_human_in_control_is_executed_and_taught(lira):
    d = lira.decide(obs(0.5, 0.9), human([0.05, -1.0]))
    assert d.source == "human" and not d.queried
    np.testing.assert_allclose(executed(d), [0.05, -1.0])
    assert d.label == (0.05, -1.0) and d.label_source == "human"
    assert d.novice_size == 1 and "added" in d.reason
    after = lira.novice.predict(obs(0.5, 0.9))
    np.testing.assert_allclose(after.action, [0.05, -1.0], atol=1e-3)


def test_confident_novice_acts_alone(lira):
    lira.decide(obs(0.5, 0.9), human([0.05, -1.0]))
    d = lira.decide(obs(0.5, 0.9), human())
    assert d.source == "novice" and d.label is None and not d.queried
    assert d.policy_variance[0] < THETA
    np.testing.assert_allclose(executed(d), [0.05, -1.0], atol=1e-3)
    assert d.novice_size == 1


def test_one_confident_expert_acts_and_labels_the_novice(lira):
    d = lira.decide(obs(0.5, FAR), human())
    assert d.source == "expert:lidar" and d.label_source == "expert:lidar" and not d.queried
    np.testing.assert_allclose(executed(d), STRAIGHT, atol=1e-3)
    np.testing.assert_allclose(d.label, STRAIGHT, atol=1e-3)
    assert d.novice_size == 1
    d = lira.decide(obs(FAR, 0.9), human())
    assert d.source == "expert:camera"
    np.testing.assert_allclose(executed(d), TURN, atol=0.05)


def test_far_more_confident_expert_wins_over_a_doubtful_one(lira):
    camera = lira.experts["camera"]
    # Just past the camera's data it is still "confident" (s < theta) but far less than the LiDAR.
    xc = next(
        x
        for x in np.linspace(1.0, 1.5, 501)
        if 0.75 * THETA < camera.predict({"camera": [x]}).variance < THETA
    )
    d = lira.decide(obs(0.5, xc), human())
    assert d.policy_variance[2] < THETA and d.policy_variance[1] < 0.01
    assert d.source == "expert:lidar" and not d.queried, d.reason


def test_agreeing_experts_are_averaged(lira):
    d = lira.decide(obs(0.5, 0.2), human())
    assert d.source == "average" and d.label_source == "average" and not d.queried
    np.testing.assert_allclose(executed(d), STRAIGHT, atol=0.02)


def test_disagreeing_experts_slow_down_and_query(lira):
    d = lira.decide(obs(0.5, 0.9), human())
    assert d.queried and d.source == "none" and d.label is None and "disagree" in d.reason
    assert all(s < THETA for s in d.policy_variance[1:])
    novice_action = np.array([d.policy_linear[0], d.policy_angular[0]])
    np.testing.assert_allclose(executed(d), SLOW * novice_action)
    assert d.novice_size == 0


def test_nobody_confident_queries(lira):
    d = lira.decide(obs(FAR, FAR), human())
    assert d.queried and d.label is None and "no expert confident" in d.reason
    assert all(s >= THETA for s in d.policy_variance)


def test_long_term_expert_kept_while_confident_then_dropped(lira):
    # Queried at an ambiguity, the human turns with green held: the camera's action is closest.
    d = lira.decide(obs(0.5, 0.9), human(TURN, long_term=True))
    assert d.long_term_expert == "camera" and d.source == "human"
    # Elsewhere (the novice is unsure, the experts still disagree) the camera keeps driving.
    d = lira.decide(obs(0.2, 0.8), human(long_term=True))
    assert d.source == "expert:camera" and not d.queried and d.long_term_expert == "camera"
    assert d.policy_variance[0] >= THETA and d.label_source == "expert:camera"
    # The camera loses its confidence: dropped, and the ambiguity is resolved afresh (LiDAR alone).
    d = lira.decide(obs(0.7, FAR), human(long_term=True))
    assert d.long_term_expert == "" and d.source == "expert:lidar" and "dropped" in d.reason


def test_long_term_expert_dropped_when_the_novice_is_confident_or_green_released(lira):
    lira.decide(obs(0.5, 0.9), human(TURN, long_term=True))
    d = lira.decide(obs(0.5, 0.9), human(long_term=True))  # where the novice was just taught
    assert d.source == "novice" and d.long_term_expert == "" and "novice confident" in d.reason
    lira.decide(obs(0.5, 0.9), human(TURN, long_term=True))
    d = lira.decide(obs(0.2, 0.8), human())
    assert d.long_term_expert == "" and d.queried and "green released" in d.reason


def test_new_correction_in_long_term_mode_reselects_the_expert(lira):
    lira.decide(obs(0.5, 0.9), human(TURN, long_term=True))
    d = lira.decide(obs(0.3, 0.7), human([0.19, 0.1], long_term=True))
    assert d.long_term_expert == "lidar"


def test_points_are_added_only_where_the_novice_is_unsure(lira):
    sizes = [lira.decide(obs(0.5, 0.9), human([0.05, -1.0])).novice_size for _ in range(4)]
    assert sizes == [1, 1, 1, 1]
    sizes = [lira.decide(obs(x, 0.9), human([0.05, -1.0])).novice_size for x in (2.0, 3.0, 4.0)]
    assert sizes == [2, 3, 4]


def test_no_expert_baseline_asks_where_the_novice_is_unsure(lira):
    no_expert = make_strategy("no-expert", list(lira.experts.values()), lira.novice, CONFIG)
    d = no_expert.decide(obs(0.5, 0.2), human())  # the experts agree, but they are not asked
    assert d.queried and d.source == "none" and d.label is None
    d = no_expert.decide(obs(0.5, 0.2), human(STRAIGHT))
    assert d.source == "human" and d.label_source == "human"
    assert no_expert.decide(obs(0.5, 0.2), human()).source == "novice"


def test_averaging_baseline_averages_even_disagreeing_experts(lira):
    averaging = make_strategy("averaging", list(lira.experts.values()), lira.novice, CONFIG)
    d = averaging.decide(obs(0.5, 0.9), human())
    assert d.source == "average" and not d.queried and d.label_source == "average"
    np.testing.assert_allclose(executed(d), (STRAIGHT + TURN) / 2, atol=1e-2)


def test_each_sensor_is_encoded_once_per_tick(lira):
    for _ in range(3):
        lira.decide(obs(0.5, 0.9), human([0.05, -1.0]))  # novice and both experts predict, novice learns
    assert [lira.encoders[s].calls for s in ("lidar", "camera")] == [3, 3]


def test_replaying_the_same_inputs_gives_the_same_decisions():
    def run() -> list[Decision]:
        experts = [expert("lidar", lambda x: STRAIGHT), expert("camera", lambda x: TURN * x)]
        strategy = make_strategy("lira", experts, make_novice(experts, CONFIG), CONFIG)
        rng = np.random.default_rng(3)
        out = []
        for _ in range(30):
            a = rng.uniform(-1, 1, 2) * [0.2, 3.0]
            h = human(a, long_term=bool(rng.integers(2))) if rng.random() < 0.3 else human()
            out.append(strategy.decide(obs(*rng.uniform(-0.5, 1.5, 2)), h))
        return out

    first, second = run(), run()
    assert first == second
    assert {d.source for d in first} >= {"human", "expert:lidar"}


def test_decision_travels_as_a_ros_message(lira):
    d = lira.decide(obs(0.5, 0.9), human([0.05, -1.0]))
    back = msgs.decode(msgs.encode(msgs.decision_msg(12.5, **d.to_msg_fields())), "lira_msgs/msg/Decision")
    assert back.source == "human" and back.labelled and back.label_linear == pytest.approx(0.05)
    assert list(back.policy_names) == ["novice", "lidar", "camera"] and back.novice_size == 1
    assert back.theta == pytest.approx(THETA) and back.strategy == "lira"
    np.testing.assert_allclose(back.policy_variance, d.policy_variance)


def test_human_input_from_the_gamepad():
    state = GamepadState(stamp=0.0, linear=0.5, angular=-1.0, deadman=True, long_term=True)
    h = HumanInput.from_gamepad(state, CONFIG)
    assert h.active and h.long_term
    assert h.linear == pytest.approx(0.1) and h.angular == pytest.approx(-CONFIG["base"]["max_angular"])
    assert not HumanInput.from_gamepad(GamepadState(stamp=0.0, linear=0.5), CONFIG).active


def test_unknown_strategy_is_refused(lira):
    with pytest.raises(ValueError, match="no-expert"):
        make_strategy("greedy", [], lira.novice, CONFIG)


def test_with_doubts_the_person_shows_lira_which_confident_expert_not_to_follow():
    config = CONFIG.with_overrides({"learning.doubt_lengthscale_cap": 1.0})
    experts = [
        expert("lidar", lambda x: STRAIGHT),
        expert("camera", lambda x: STRAIGHT if x <= 0.5 else TURN),
    ]
    lira = make_strategy("lira", experts, make_novice(experts, config), config)
    assert all(e.doubt is not None and e.doubt.n == 0 for e in experts)  # each given an empty doubt
    # both experts know this view and disagree (the camera sees its line, the LiDAR nothing): ask
    assert lira.decide(obs(0.2, 0.7), human()).queried
    for _ in range(3):  # the person turns with the line where the LiDAR expert would go straight
        lira.decide(obs(0.2, 0.9), human(TURN))
    lidar, camera = lira.experts["lidar"], lira.experts["camera"]
    assert lidar.predict(obs(0.2, 0.9)).variance >= THETA  # shown wrong at its view 0.2: unsure there
    assert camera.predict(obs(0.2, 0.9)).variance < THETA  # shown right
    assert lidar.predict(obs(0.8, 0.9)).variance < THETA  # its other views are as sure as before
    d = lira.decide(obs(0.2, 0.7), human())  # the novice has not seen camera 0.7: LIRA resolves
    assert d.source == "expert:camera" and not d.queried and "only this expert confident" in d.reason
    # without doubts the same labels leave the experts as they were: LIRA asks again
    plain = [expert("lidar", lambda x: STRAIGHT), expert("camera", lambda x: STRAIGHT if x <= 0.5 else TURN)]
    lira = make_strategy("lira", plain, make_novice(plain, CONFIG), CONFIG)
    for _ in range(3):
        lira.decide(obs(0.2, 0.9), human(TURN))
    assert plain[0].doubt is None and lira.decide(obs(0.2, 0.7), human()).queried
