"""Train a single-sensor expert by demonstration, in-process on the simulated world (paper Sec. IV-A).

Round 0: the scripted teacher drives a lap and every tick is a label (behavioural cloning), with small
seeded perturbations of the executed command so the demonstrations also show how to recover. Then
the expert drives on its own while the teacher watches; wherever the teacher would take over it does,
and those ticks are added as labels (the expert keeps its earlier data). Training stops when the
expert drives a whole lap without a takeover or a collision: that is "drives the world on its own".
The label count is the paper's Table I.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lira_hw.config import Config
from lira_hw.interfaces import Twist
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.policy import GPPolicy, train_expert

LOG = logging.getLogger(__name__)
SENSOR_WORLDS = {"lidar": "forest", "camera": "line"}
# The LiDAR cannot see the line, so while its expert learns the teacher steps in only for obstacles
# and for wandering far off (it still demonstrates the way back, which the expert may not learn).
TEACHER_FOR = {
    "lidar": {"teacher.distance_tol": 1.0, "teacher.heading_tol_deg": 80.0, "teacher.command_tol": 2.5},
    "camera": {},
}


@dataclass
class ExpertReport:
    """How an expert was trained: labels per round, and how its last lap went."""

    sensor: str
    world: str
    seed: int
    labels: list[int] = field(default_factory=list)  # new labels per round
    takeovers: list[int] = field(default_factory=list)  # teacher takeovers in each evaluation lap
    collisions: list[int] = field(default_factory=list)
    rms_distance: list[float] = field(default_factory=list)
    success: bool = False

    @property
    def total_labels(self) -> int:
        """All labels the expert took (Table I)."""
        return sum(self.labels)


def views(world, config: Config) -> dict[str, np.ndarray]:
    """Both sensors' policy views of the world's current state."""
    return {"lidar": lidar_view(world.scan(), config), "camera": camera_view(world.image(), config)}


def _lap_ticks(world, config: Config) -> int:
    """Ticks a lap may take: the course at 60 % of the top speed, plus a margin."""
    return int(world.spec.length / (0.6 * config["base"]["max_linear"]) * config["teach"]["rate"]) + 50


def train_by_demonstration(
    sensor: str,
    config: Config,
    *,
    world_name: str | None = None,
    seed: int | None = None,
    max_rounds: int = 5,
    progress: Callable[[str], None] | None = None,
) -> tuple[GPPolicy, ExpertReport]:
    """Collect demonstrations for ``sensor`` until its expert drives its world alone; the expert and report."""
    from sim.physics import SimWorld
    from sim.teacher import TeacherGamepad
    from sim.world import make_world

    config = config.with_overrides(TEACHER_FOR[sensor])
    sim = config["sim"]
    name = world_name or SENSOR_WORLDS[sensor]
    seed = int(sim["seed"] if seed is None else seed)
    length = sim["length"] or None
    spec = make_world(name, seed, length=length, obstacle_size=sim["obstacle_size"])
    report = ExpertReport(sensor, name, seed)
    rng = np.random.default_rng([seed, 11])
    obs_views: list[np.ndarray] = []
    actions: list[tuple[float, float]] = []
    say = progress or (lambda text: None)
    expert: GPPolicy | None = None
    for round_ in range(max_rounds):
        with SimWorld.from_config(config, spec) as world:
            pad = TeacherGamepad.from_config(config, world=world)
            ticks, new, collisions, distances = _lap_ticks(world, config), 0, 0, []
            for _ in range(ticks):
                truth = world.ground_truth()
                if truth.done:
                    break
                desired = pad.teacher.desired_action(truth)
                view = views(world, config)[sensor]
                if expert is None:
                    label, executed = True, _perturbed(desired, rng, config)
                else:
                    pad.observe_command(world.command)
                    state = pad.read()
                    label = state.deadman
                    executed = desired if label else Twist(*expert.predict({sensor: view}).action)
                if label:
                    obs_views.append(view)
                    actions.append((desired.linear, desired.angular))
                    new += 1
                world.command = executed
                world.step()
                collisions += int(world.ground_truth().collision)
                distances.append(truth.distance)
            takeovers = pad.takeovers if expert is not None else 0
            finished = world.ground_truth().done
            pad.close()
        report.labels.append(new)
        if expert is not None:
            report.takeovers.append(takeovers)
            report.collisions.append(collisions)
            report.rms_distance.append(float(np.sqrt(np.mean(np.square(distances)))) if distances else 0.0)
            say(
                f"{sensor} expert round {round_}: {takeovers} takeovers, {collisions} collisions, {new} labels"
            )
            if takeovers == 0 and collisions == 0 and finished:
                report.success = True
                break
        expert = train_expert(sensor, np.array(obs_views), np.array(actions), config)
        say(f"{sensor} expert trained on {len(actions)} labels")
    return expert, report  # type: ignore[return-value]


def _perturbed(desired: Twist, rng: np.random.Generator, config: Config) -> Twist:
    """The teacher's command with seeded noise on the steering, so demonstrations include recoveries."""
    noise = rng.normal(0.0, 0.25 * config["base"]["max_angular"])
    return Twist(desired.linear, desired.angular + noise)


def table(reports: list[ExpertReport]) -> str:
    """The paper's Table I: labels each expert took to drive its world alone."""
    lines = ["expert   world    labels  rounds  last lap", "-------  -------  ------  ------  --------"]
    for r in reports:
        last = (
            f"{r.takeovers[-1]} takeovers, {r.collisions[-1]} collisions" if r.takeovers else "not evaluated"
        )
        status = "" if r.success else "  (did not drive alone yet)"
        lines.append(f"{r.sensor:<7}  {r.world:<7}  {r.total_labels:>6}  {len(r.labels):>6}  {last}{status}")
    return "\n".join(lines)


def train_and_store(
    sensor: str,
    config: Config,
    policies: Path,
    *,
    world_name: str | None = None,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> ExpertReport:
    """Train ``sensor``'s expert and write it into the policy set at ``policies`` with a fresh novice.

    Experts of other sensors already in the set are kept; the novice is rebuilt from all of them.
    """
    from lira_hw.errors import PolicyError
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set

    expert, report = train_by_demonstration(
        sensor, config, world_name=world_name, seed=seed, progress=progress
    )
    experts = [expert]
    if (policies / "manifest.json").exists():
        try:
            experts += [e for e in load_policy_set(policies, config).experts if e.name != sensor]
        except PolicyError as exc:
            LOG.warning("not keeping the experts of %s: %s", policies, exc)
    experts.sort(key=lambda e: e.name)
    save_policy_set(policies, experts, make_novice(experts, config), config)
    return report
