"""Does a policy's confidence predict its mistakes? One lap driven by the policy, judged tick by tick.

The policy drives the world in-process (no bus), and the scripted user (``sim.gamepad``) watches: it
steps in for safety or a stall exactly as while teaching, so the lap goes on through the off-course
states the policy gets itself into. Each policy is judged against what it could know: an expert in
its own world against its own demonstrator (``tools.teaching.demonstrators``, which acts on that
expert's view alone), any other lap against the user's own command (``Planner.desired_action``; the
user sees the whole world, as the paper's human). The policy is *wrong* where its speed or its
steering is off the reference by more than its own tolerance (``speed_tol``, ``steer_tol``, in
units of the base's limits; ``learning.agree_tol`` unless given), where keeping its action would
bring the body within ``teacher.collision_margin`` of an obstacle within ``teacher.horizon``, or where the
demonstrator has no label for its view (the camera's with no line in view: no action there can be
known right). A calibrated policy is unsure (s >= ``learning.theta``) where it is wrong and confident
where it is right; ``takeover_soon`` says the user stepped in unasked within ``WARNING`` s, the moment
the person feels.

A policy that drives its own world well is never wrong there, which says nothing about whether it
knows when it would be. So a lap may be *pushed*: every ``Pushes.every`` seconds of sim time the user
drives a seeded random command for a short seeded time (a turn to one side at a random rate, at a
random speed up to the base's limit), then lets the policy drive on from wherever that left it. The
push ticks are recorded (driver ``user:push``) but not judged: the policy did not choose them.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw.config import Config
from lira_hw.interfaces import Twist
from lira_hw.learning.policy import GPPolicy, encode_views
from sim.sight import line_in_view
from sim.world import WorldSpec
from tools.teaching.laps import runs_of
from tools.teaching.pushes import Pushes

USER = "user"  # who drove a tick the scripted user held the gamepad (its reason follows, "user:safety")
PUSH = f"{USER}:push"  # who drove a tick of a push: recorded, never judged
CEILING_K = 25  # the view ceiling's vote: this many nearest ticks of the other layouts
WARNING = 1.0  # [s] s as a warning: the user steps in unasked within this long after a tick
# The AUROC's interval: a block bootstrap, since a mistake's ticks come in runs and are no independent
# draws. A block is 25 ticks (5 s at the 5 Hz LIRA decides at); INTERVAL of the resampled runs land in it.
BLOCK_TICKS, DRAWS, INTERVAL = 25, 400, 0.9


@dataclass(frozen=True)
class TickSample:
    """One tick of a judged lap: the policy's normalised variance, whether its action was wrong, who
    drove (the policy's name, ``user:<reason>``, or ``user:push`` for a push's ticks, never judged),
    whether the painted line was in the camera's view, why it was wrong (its speed or its steering off
    the reference by more than its tolerance, its action leading into a collision, no label for its
    view), and whether it was wrong against the user (``wrong_vs_user``: for a lap judged against a
    demonstrator, None otherwise); where it was: along the course and off its centre line [m]; whether
    the label taught at its nearest stored point was wrong here too (``taught_label_off``, None for a
    policy without data or a tick with no reference); whether the user stepped in unasked within
    ``WARNING`` s (``takeover_soon``); whether the reference's own command would collide too
    (``reference_collision``, None with no reference: a collision that doing as taught leads into);
    the policy's action and the reference's (m/s, rad/s; NaN where there is no reference), to see how
    far off it was; and the policy's input (its latents as its GP takes them), for ``view_ceiling``."""

    s: float
    wrong: bool
    driver: str
    line_in_view: bool
    linear_off: bool = False
    angular_off: bool = False
    collision: bool = False
    wrong_vs_user: bool | None = None
    progress: float = 0.0
    distance: float = 0.0
    taught_label_off: bool | None = None
    unlabelled: bool = False
    takeover_soon: bool = False
    reference_collision: bool | None = None
    linear: float = math.nan
    angular: float = math.nan
    reference_linear: float = math.nan
    reference_angular: float = math.nan
    view: tuple[float, ...] = field(default=(), repr=False, compare=False)


def taught_label_off(policy: GPPolicy, x: np.ndarray, desired: np.ndarray, agree_tol: float) -> bool | None:
    """True where the label stored at the point of ``policy``'s data nearest its input ``x`` (by the
    distance its kernel sees: scaled by its lengthscales) is more than ``agree_tol`` from ``desired``
    (both in units of the limits). Such a view was taught, with an action that is wrong here: no
    measure of how new a view is can flag it. None when the policy has no data."""
    gp = policy.gp
    if not gp.n:
        return None
    d2 = (((gp.inputs - x) / gp.hyper.lengthscales) ** 2).sum(axis=1)
    return bool(np.abs(gp.targets[int(np.argmin(d2))] - desired).max() > agree_tol)


def judged_ticks(samples: Sequence[TickSample]) -> list[TickSample]:
    """The ticks that are judged: all but a push's."""
    return [t for t in samples if t.driver != PUSH]


def steering_only(samples: Sequence[TickSample]) -> list[TickSample]:
    """The ticks with "wrong" only where the policy steered wrong, into a collision or without a label:
    its speed, however far off, does not count."""
    return [replace(t, wrong=t.angular_off or t.collision or t.unlabelled) for t in samples]


def speed_only(samples: Sequence[TickSample]) -> list[TickSample]:
    """The ticks with "wrong" only where the policy's speed was off (or it had no label)."""
    return [replace(t, wrong=t.linear_off or t.unlabelled) for t in samples]


def judged_by_user(samples: Sequence[TickSample]) -> list[TickSample]:
    """The ticks of a lap judged against a demonstrator, with "wrong" taken against the user instead."""
    if any(t.wrong_vs_user is None for t in samples):
        raise ValueError("these ticks were judged against the user already")
    return [replace(t, wrong=bool(t.wrong_vs_user)) for t in samples]


def warning_auroc(samples: Sequence[TickSample]) -> float | None:
    """The AUROC of s, over the ticks the policy drove, as a warning that the user steps in unasked
    within ``WARNING`` s: what the person feels. None with one class only."""
    driven = [t for t in samples if not t.driver.startswith(USER)]
    if not driven:
        return None
    value = auroc([t.s for t in driven], [t.takeover_soon for t in driven])
    return None if math.isnan(value) else value


def auroc(scores: Sequence[float] | np.ndarray, positives: Sequence[bool] | np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` as a predictor of ``positives`` (NaN with one class only).

    The Mann-Whitney statistic on ranks, ties taking their average rank: the chance that a random
    positive scores above a random negative, a tie counting one half.
    """
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(positives, dtype=bool)
    if s.shape != y.shape or s.ndim != 1:
        raise ValueError(f"need two equal 1-D sequences, got shapes {s.shape} and {y.shape}")
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return math.nan
    _, inverse, counts = np.unique(s, return_inverse=True, return_counts=True)
    average_rank = np.cumsum(counts) - (counts - 1) / 2.0  # ranks from 1, ties sharing their mean
    ranks = average_rank[inverse]
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def auroc_interval(scores: np.ndarray, positives: np.ndarray) -> list[float] | None:
    """Where the AUROC of another run as long could land: the central ``INTERVAL`` of its values over
    ``DRAWS`` resamples of blocks of ``BLOCK_TICKS`` consecutive ticks (seeded: the same figures each
    time). A few mistakes give a wide interval; None with one class only."""
    n = len(scores)
    if n == 0 or positives.all() or not positives.any():
        return None
    starts = np.arange(0, n, BLOCK_TICKS)
    rng = np.random.default_rng(0)
    values = []
    for _ in range(DRAWS):
        rows = (rng.choice(starts, len(starts))[:, None] + np.arange(BLOCK_TICKS)).ravel()
        rows = rows[rows < n]
        value = auroc(scores[rows], positives[rows])
        if not math.isnan(value):
            values.append(value)
    if not values:
        return None
    return [float(v) for v in np.quantile(values, [(1 - INTERVAL) / 2, (1 + INTERVAL) / 2])]


def _share(part: np.ndarray, of: np.ndarray) -> float | None:
    """The fraction of ``of`` (a mask) where ``part`` holds; None when ``of`` is empty."""
    n = int(of.sum())
    return float((part & of).sum() / n) if n else None


def _taught_collision(t: TickSample) -> bool:
    """Wrong only by a collision that the reference's own command leads into too: the policy did as its
    reference does (for an expert, as its demonstrator taught it from the same view)."""
    return t.collision and bool(t.reference_collision) and not (t.linear_off or t.angular_off or t.unlabelled)


def figures(samples: Sequence[TickSample], theta: float, *, bins: int = 10) -> dict[str, Any]:
    """Calibration figures of a policy's ticks: AUROC of s for "wrong" and its interval
    (``auroc_interval``), the same with a collision its reference makes too counted right
    (``auroc_as_taught``), the wrong ticks and how many runs they come in, the share of wrong ticks it was
    confident at, of right ticks it was unsure at, of no-line ticks it was unsure at, tick counts, and
    reliability bins (equal-count bins of s: mean s, rate of wrong ticks, ticks). A push's ticks are
    only counted (``push_ticks``), not judged."""
    pushed = len(samples)
    samples = judged_ticks(samples)
    pushed -= len(samples)
    s = np.array([t.s for t in samples], dtype=np.float64)
    wrong = np.array([t.wrong for t in samples], dtype=bool)
    no_line = np.array([not t.line_in_view for t in samples], dtype=bool)
    by_user = np.array([t.driver.startswith(USER) for t in samples], dtype=bool)
    taught_known = np.array([t.taught_label_off is not None for t in samples], dtype=bool)
    taught_off = np.array([bool(t.taught_label_off) for t in samples], dtype=bool)
    unsure = s >= theta
    value = auroc(s, wrong) if len(s) else math.nan
    as_taught = wrong & ~np.array([_taught_collision(t) for t in samples], dtype=bool)
    taught_value = auroc(s, as_taught) if len(s) else math.nan
    return {
        "auroc": None if math.isnan(value) else value,
        "auroc_interval": auroc_interval(s, wrong),
        "auroc_as_taught": None if math.isnan(taught_value) else taught_value,
        "auroc_as_taught_interval": auroc_interval(s, as_taught),
        "confident_when_wrong": _share(~unsure, wrong),
        "unsure_when_right": _share(unsure, ~wrong),
        "unsure_when_no_line": _share(unsure, no_line),
        "taught_wrong_when_wrong": _share(taught_off, wrong & taught_known),
        "taught_wrong_when_right": _share(taught_off, ~wrong & taught_known),
        "wrong_rate": _share(wrong, np.ones_like(wrong)),
        "warning_auroc": warning_auroc(samples),
        "ticks": len(s),
        "wrong_ticks": int(wrong.sum()),
        "wrong_runs": runs_of(list(wrong)),
        "wrong_linear_ticks": int(sum(t.linear_off for t in samples)),
        "wrong_angular_ticks": int(sum(t.angular_off for t in samples)),
        "collision_ticks": int(sum(t.collision for t in samples)),
        "collision_ticks_reference_too": int(
            sum(t.collision and bool(t.reference_collision) for t in samples)
        ),
        "unlabelled_ticks": int(sum(t.unlabelled for t in samples)),
        "right_ticks": int((~wrong).sum()),
        "no_line_ticks": int(no_line.sum()),
        "user_drove_ticks": int(by_user.sum()),
        "push_ticks": pushed,
        "s_median": float(np.median(s)) if len(s) else None,
        "s_p95": float(np.percentile(s, 95)) if len(s) else None,
        "s_max": float(s.max()) if len(s) else None,
        "reliability": reliability(s, wrong, bins),
    }


def view_ceiling(layouts: Sequence[Sequence[TickSample]], k: int = CEILING_K) -> float | None:
    """How well *any* function of the policy's view could tell its wrong ticks: the AUROC of each
    layout's judged ticks scored by the share wrong among the ``k`` judged ticks of the other layouts
    whose inputs lie nearest. A confidence fitted to these very mistakes could do about this well; near
    0.5, the mistakes are not in the view (the same view is right on one layout and wrong on another),
    and no variance, novelty or threshold can flag them. None with fewer than two layouts, no inputs
    or one class only."""
    groups = [g for g in map(judged_ticks, layouts) if g and g[0].view]
    if len(groups) < 2:
        return None
    scores, wrong = [], []
    for i, held_out in enumerate(groups):
        taught = [t for j, g in enumerate(groups) if j != i for t in g]
        X = np.array([t.view for t in taught], dtype=np.float64)
        y = np.array([t.wrong for t in taught], dtype=np.float64)
        scores.append(_nearest_share(X, y, np.array([t.view for t in held_out], dtype=np.float64), k))
        wrong.extend(t.wrong for t in held_out)
    value = auroc(np.concatenate(scores), wrong)
    return None if math.isnan(value) else value


def _nearest_share(X: np.ndarray, y: np.ndarray, Q: np.ndarray, k: int, chunk: int = 512) -> np.ndarray:
    """The mean of ``y`` over the ``k`` rows of ``X`` nearest each row of ``Q``, every input dimension
    measured in units of its spread in ``X`` (so no latent counts more for its scale alone)."""
    spread = X.std(axis=0)
    spread[spread < 1e-9] = 1.0
    X, Q = X / spread, Q / spread
    k = min(k, len(X))
    norms = (X**2).sum(axis=1)
    out = np.empty(len(Q))
    for start in range(0, len(Q), chunk):
        d2 = norms - 2.0 * Q[start : start + chunk] @ X.T  # |q|^2 is the same along a row
        nearest = np.argpartition(d2, k - 1, axis=1)[:, :k]
        out[start : start + chunk] = y[nearest].mean(axis=1)
    return out


def reliability(s: np.ndarray, wrong: np.ndarray, bins: int) -> list[dict[str, float]]:
    """Equal-count bins of s (so a squashed s still shows a trend): each bin's mean s, rate of wrong
    ticks and tick count."""
    if not len(s):
        return []
    order = np.argsort(s, kind="stable")
    out = []
    for rows in np.array_split(order, min(bins, len(s))):
        out.append({"s": float(s[rows].mean()), "wrong_rate": float(wrong[rows].mean()), "ticks": len(rows)})
    return out


def write_ticks(path: Path, laps: Mapping[tuple[str, str, int, bool], Sequence[TickSample]]) -> Path:
    """Every tick as a CSV row, by (policy, world, seed, pushed lap), for a closer look than the figures
    (without the policy's input, which would make a row as long as its latents)."""
    names = [f.name for f in fields(TickSample) if f.name != "view"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["policy", "world", "seed", "pushed", "tick", *names])
        for (policy, world, seed, pushed), samples in laps.items():
            for i, t in enumerate(samples):
                out.writerow([policy, world, seed, pushed, i, *(getattr(t, n) for n in names)])
    return path


def judge_lap(
    policy: GPPolicy,
    spec: WorldSpec,
    config: Config,
    *,
    progress: Callable[[float, float], None] | None = None,
    max_ticks: int | None = None,
    demonstrator: str | None = None,
    pushes: Pushes | None = None,
    speed_tol: float | None = None,
    steer_tol: float | None = None,
) -> list[TickSample]:
    """``policy`` drives ``spec`` once in-process with the scripted user watching; every tick judged.

    The user takes the gamepad for safety or a stall as while teaching (it is never asked); while it
    holds blue its command is executed. The lap ends at the end of the course or after as many ticks
    as a lap may take (``tools.teaching.laps.tick_limit``). With ``demonstrator`` (a sensor of
    ``tools.teaching.demonstrators.DEMONSTRATORS``) each tick is judged against what that expert's
    demonstrator does for the expert's view, and against the user as well (``wrong_vs_user``); else
    against the user. With ``pushes`` the user pushes the robot off its path now and then
    (``Pushes``); its safety takeover comes first.
    """
    from sim.gamepad import TeacherGamepad
    from sim.physics import SimWorld
    from tools.teaching.demonstrators import DEMONSTRATORS
    from tools.teaching.experts import views
    from tools.teaching.laps import tick_limit

    learning, teacher, base = config["learning"], config["teacher"], config["base"]
    agree_tol = float(learning["agree_tol"])
    tols = np.array(
        [agree_tol if speed_tol is None else speed_tol, agree_tol if steer_tol is None else steer_tol]
    )
    margin, horizon = float(teacher["collision_margin"]), float(teacher["horizon"])
    limits = np.array([base["max_linear"], base["max_angular"]], dtype=np.float64)
    samples: list[TickSample] = []
    with (
        SimWorld.from_config(config, spec) as world,
        TeacherGamepad.from_config(config, world=world) as user,
    ):
        demo = DEMONSTRATORS[demonstrator](world, config) if demonstrator else None
        sensors = tuple(dict.fromkeys((*policy.sensors, *((demo.sensor,) if demo else ()))))
        for _ in range(max_ticks or tick_limit(spec.length, config)):
            truth = world.ground_truth()
            if truth.done:
                break
            pad = user.read()  # the user judges what it saw last tick, as over the bus
            seen = views(world, config, sensors)  # no render a LiDAR never sees
            latents = encode_views(policy.encoders, {s: seen[s] for s in policy.sensors})
            pred = policy.predict_latents(latents)
            action = Twist(*(float(v) for v in np.clip(pred.action, -limits, limits)))
            desired = user.planner.desired_action(truth)
            gap = user.foresight.predicted_gap(
                truth.x, truth.y, truth.yaw, action.linear, action.angular, horizon
            )
            collision = gap < margin
            acted = np.array(user.params.normalised(action))
            by_user = np.abs(acted - user.params.normalised(desired)) > tols
            reference = desired if demo is None else demo.label(truth, seen[demo.sensor])
            unlabelled = reference is None  # the demonstrator has no label for this view
            reference_collision = (
                None
                if unlabelled
                else bool(
                    user.foresight.predicted_gap(
                        truth.x, truth.y, truth.yaw, reference.linear, reference.angular, horizon
                    )
                    < margin
                )
            )
            off = (
                np.zeros(2, bool) if unlabelled else np.abs(acted - user.params.normalised(reference)) > tols
            )
            linear_off, angular_off = bool(off[0]), bool(off[1])
            wrong = linear_off or angular_off or collision or unlabelled
            wrong_user = None if demo is None else bool(by_user.any() or collision)
            executed, driver = action, policy.name
            push = pushes.command(truth.stamp, limits) if pushes is not None else None
            if pad.active:
                executed = Twist(pad.linear * limits[0], pad.angular * limits[1])
                driver = f"{USER}:{user.reason}"
            elif push is not None:
                executed, driver = push, PUSH
            in_view = line_in_view(spec, world.pose, world.camera)
            why = (linear_off, angular_off, collision)
            where = (truth.progress, truth.distance)
            x = policy.features(latents)
            taught = (
                None
                if unlabelled
                else taught_label_off(policy, x, np.array(user.params.normalised(reference)), agree_tol)
            )
            view = tuple(float(v) for v in x)
            samples.append(
                TickSample(
                    pred.variance,
                    wrong,
                    driver,
                    in_view,
                    *why,
                    wrong_user,
                    *where,
                    taught,
                    unlabelled,
                    reference_collision=reference_collision,
                    linear=action.linear,
                    angular=action.angular,
                    reference_linear=math.nan if unlabelled else float(reference.linear),
                    reference_angular=math.nan if unlabelled else float(reference.angular),
                    view=view,
                )
            )
            source = policy.name if driver == policy.name else "human"
            user.observe_decision(
                truth.stamp, False, (policy.name,), (action.linear,), (action.angular,), source=source
            )
            user.observe_command(executed)
            world.command = executed
            world.step()
            if progress is not None:
                progress(truth.progress, spec.length)
    return _with_takeovers(samples, round(WARNING * float(config["teach"]["rate"])))


def _with_takeovers(samples: list[TickSample], within: int) -> list[TickSample]:
    """``samples`` with ``takeover_soon`` set where the user steps in unasked (for safety or a stall,
    not a push) within the next ``within`` ticks while the policy drove."""

    def stepped_in(t: TickSample) -> bool:
        return t.driver.startswith(USER) and t.driver != PUSH

    onsets = [
        i for i, t in enumerate(samples) if stepped_in(t) and (i == 0 or not stepped_in(samples[i - 1]))
    ]
    soon = np.zeros(len(samples), dtype=bool)
    for i in onsets:
        soon[max(0, i - within) : i] = True
    return [replace(t, takeover_soon=bool(flag)) for t, flag in zip(samples, soon, strict=True)]
