"""``lira-hw expert``: train one expert by demonstration in the simulator (Table I).

A single-sensor expert, trained in-process on the simulated world (paper Sec. IV-A).

Round 0: the demonstrator drives ``teacher.demo_length`` metres and every tick its law gives a command
for is a label (behavioural cloning), with small seeded perturbations of the executed command so the
demonstrations also show how to recover, and every ``teacher.demo_push_every`` s a seeded push off
the path (``tools.teaching.pushes``; its views are labels too wherever the law has one, and the
views without one train the encoder). Each demonstrator acts on its expert's view alone
(``tools.teaching.demonstrators``), so the same view never gets two labels. The encoder and the GP
hyperparameters are fitted on them. Then the expert drives on its own while the demonstrator
watches; wherever it takes over, those ticks are labels added to the expert's GP (its encoder and
hyperparameters stay). Training stops when the expert covers a whole lap without a takeover or a
collision: that is "drives the world on its own". The label count is the paper's Table I.
"""

from __future__ import annotations

import argparse
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import msgs
from lira_hw.config import Config
from lira_hw.interfaces import Twist
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.policy import GPPolicy, encode_views, train_expert
from sim.world import SENSOR_WORLDS, SENSORS, training_world
from tools.teaching.demonstrators import DEMONSTRATORS
from tools.teaching.pushes import Pushes

LOG = logging.getLogger(__name__)


def experts_dir(out: Path, world: str) -> Path:
    """Where the experts for teaching in ``world`` are kept under ``out``: each teaching world's apart."""
    return out / ("experts" if world == "paper-course" else f"experts-{world}")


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

    def row(self) -> dict[str, Any]:
        """The report as JSON data, with its total: Table I's row as the experts' JSON keeps it."""
        return asdict(self) | {"total_labels": self.total_labels}


def views(world, config: Config, sensors: Sequence[str] = ("lidar", "camera")) -> dict[str, np.ndarray]:
    """The policy views of the world's current state, of both sensors or only of ``sensors``."""
    made = {
        "lidar": lambda: lidar_view(world.scan(), config),
        "camera": lambda: camera_view(world.image(), config),
    }
    return {sensor: made[sensor]() for sensor in sensors}


def _lap_ticks(world, config: Config) -> int:
    """Ticks a lap may take: the course at 60 % of the top speed, plus a margin."""
    return int(world.spec.length / (0.6 * config["base"]["max_linear"]) * config["teach"]["rate"]) + 50


def train_by_demonstration(
    sensor: str,
    config: Config,
    *,
    world_name: str | None = None,
    seed: int | None = None,
    max_rounds: int = 8,
    progress: Callable[[str], None] | None = None,
    log_dir: Path | None = None,
) -> tuple[GPPolicy, ExpertReport]:
    """Collect demonstrations for ``sensor`` until its expert drives its world alone; expert and report.

    With ``log_dir`` every round is also written there as an MCAP log (``/scan``, ``/image`` and a
    ``/decision`` per tick, labelled ones with ``label_source="teacher"``), for offline relearning.
    """
    from sim.physics import SimWorld
    from sim.world import make_world

    sim = config["sim"]
    teaching = sim["world"] if sim["world"] in SENSOR_WORLDS else "paper-course"
    name = training_world(sensor, world_name or teaching)
    seed = int(sim["seed"] if seed is None else seed)
    spec = make_world(name, seed, length=sim["length"] or None, obstacle_size=sim["obstacle_size"])
    report = ExpertReport(sensor, name, seed)
    rng = np.random.default_rng([seed, 11])
    every = float(config["teacher"]["demo_push_every"])
    approaches = DEMONSTRATORS[sensor].approaches
    pushes = Pushes(seed, every=every, approaches=approaches) if every > 0 else None
    data = Demonstrations()
    say = progress or (lambda text: None)
    expert: GPPolicy | None = None
    for round_ in range(max_rounds):
        log = DemoLog(log_dir / f"{sensor}_round{round_}.mcap", sensor) if log_dir else None
        try:
            with SimWorld.from_config(config, spec) as world:
                demo = DEMONSTRATORS[sensor](world, config)
                lap = _drive_round(world, demo, expert, sensor, config, rng, data, log, pushes)
        finally:
            if log is not None:
                log.close()
        report.labels.append(lap.labels)
        if expert is None:
            unlabelled = np.array(data.unlabelled) if data.unlabelled else None
            expert = train_expert(sensor, np.array(data.views), np.array(data.actions), config, unlabelled)
            say(f"{sensor} expert cloned from {lap.labels} demonstrations")
            continue
        report.takeovers.append(lap.takeovers)
        report.collisions.append(lap.collisions)
        report.rms_distance.append(lap.rms_distance)
        say(
            f"{sensor} expert round {round_}: {lap.takeovers} takeovers, {lap.collisions} collisions, "
            f"{lap.labels} new labels"
        )
        if lap.takeovers == 0 and lap.collisions == 0 and lap.covered:
            report.success = True
            break
    return expert, report  # type: ignore[return-value]


@dataclass
class Demonstrations:
    """Every label so far: the sensor's view and the demonstrator's action [m/s, rad/s]; and the views
    seen without a label (they train the expert's encoder, not its GP)."""

    views: list[np.ndarray] = field(default_factory=list)
    actions: list[tuple[float, float]] = field(default_factory=list)
    unlabelled: list[np.ndarray] = field(default_factory=list)


@dataclass
class RoundLap:
    """How one round's lap went."""

    labels: int = 0
    takeovers: int = 0
    collisions: int = 0
    covered: bool = False  # finished the course, or drove at least 90 % of its length
    distances: list[float] = field(default_factory=list)

    @property
    def rms_distance(self) -> float:
        """RMS distance to the centre line over the lap [m]."""
        return float(np.sqrt(np.mean(np.square(self.distances)))) if self.distances else 0.0


def _drive_round(
    world: Any,
    demo: Any,
    expert: GPPolicy | None,
    sensor: str,
    config: Config,
    rng: np.random.Generator,
    data: Demonstrations,
    log: DemoLog | None,
    pushes: Pushes | None = None,
) -> RoundLap:
    """One lap: the demonstrator drives (no expert yet) or watches the expert and takes over; a tick is a
    label where the demonstrator's law gives one for the expert's view (``tools.teaching.demonstrators``)."""
    lap, travelled = RoundLap(), 0.0
    limits = np.array([config["base"]["max_linear"], config["base"]["max_angular"]])
    demo_length = float(config["teacher"]["demo_length"]) or math.inf
    for _ in range(_lap_ticks(world, config)):
        truth = world.ground_truth()
        if truth.done or (expert is None and truth.progress >= demo_length):
            break
        view = views(world, config, (sensor,))[sensor]
        label: Twist | None
        push = None
        if pushes is not None and expert is None:
            push = pushes.command(truth.stamp, limits, demo.ahead(view))
        if expert is None:
            label = demo.label(truth, view)
            executed = push if push is not None else _perturbed(demo.drive(truth, view), rng, config)
        else:
            executed = Twist(*expert.predict({sensor: view}).action)
            took = demo.takes_over(truth, executed, view)
            label = demo.label(truth, view) if took else None
            executed = demo.drive(truth, view) if took else executed
        if label is not None:
            data.views.append(view)
            data.actions.append((label.linear, label.angular))
            lap.labels += 1
            if expert is not None and not expert.gp.full:
                _add_label(expert, sensor, view, label)
        elif expert is None:
            data.unlabelled.append(view)
        if log is not None:
            log.tick(world, executed, label)
        world.command = Twist(executed.linear, executed.angular + demo.shepherd(truth, view))
        world.step()
        lap.collisions += int(world.ground_truth().collision)
        lap.distances.append(truth.distance)
        travelled += abs(executed.linear) * world.period
    lap.takeovers = demo.takeovers if expert is not None else 0
    lap.covered = world.ground_truth().done or travelled >= 0.9 * world.spec.length
    return lap


class DemoLog:
    """An MCAP log of one demonstration round, shaped like a teaching log (same topics and types)."""

    def __init__(self, path: Path, sensor: str) -> None:
        from lira_hw.nodes.recorder import McapFile

        self.file = McapFile(path)
        self.sensor = sensor

    def _put(self, topic: str, msg: Any, t_ns: int) -> None:
        self.file.write(topic, msg.__msgtype__, t_ns, t_ns, msgs.encode(msg))

    def tick(self, world: Any, executed: Twist, label: Twist | None) -> None:
        """The sensors of this tick and its decision (labelled when the teacher gave ``label``)."""
        t = world.clock()
        t_ns = round(t * 1e9)
        self._put("scan", msgs.scan_to_msg(world.scan()), t_ns)
        self._put("image", msgs.frame_to_image(world.image()), t_ns)
        fields: dict[str, Any] = {
            "strategy": "demonstration",
            "source": "teacher" if label is not None else f"expert:{self.sensor}",
            "linear": executed.linear,
            "angular": executed.angular,
            "policy_names": [self.sensor],
        }
        if label is not None:
            fields |= {
                "labelled": True,
                "label_source": "teacher",
                "label_linear": label.linear,
                "label_angular": label.angular,
            }
        self._put("decision", msgs.decision_msg(t, **fields), t_ns)

    def close(self) -> None:
        """Finish the file."""
        self.file.close()


def _add_label(expert: GPPolicy, sensor: str, view: np.ndarray, action: Twist) -> None:
    """Add one demonstration to an expert's GP (its encoder and hyperparameters stay as fitted)."""
    x = expert.features(encode_views(expert.encoders, {sensor: view}))
    expert.gp.add(x, np.array([action.linear, action.angular]) / expert.action_scale)


def _perturbed(desired: Twist, rng: np.random.Generator, config: Config) -> Twist:
    """The teacher's command with seeded noise on the steering, so demonstrations include recoveries."""
    noise = rng.normal(0.0, 0.25 * config["base"]["max_angular"])
    return Twist(desired.linear, desired.angular + noise)


def table(reports: list[ExpertReport]) -> str:
    """The paper's Table I: labels each expert took to drive its world alone."""
    lines = [
        "expert   world           labels  rounds  last lap",
        "-------  --------------  ------  ------  --------",
    ]
    for r in reports:
        last = (
            f"{r.takeovers[-1]} takeovers, {r.collisions[-1]} collisions" if r.takeovers else "not evaluated"
        )
        status = "" if r.success else "  (did not drive alone yet)"
        lines.append(f"{r.sensor:<7}  {r.world:<14}  {r.total_labels:>6}  {len(r.labels):>6}  {last}{status}")
    return "\n".join(lines)


def train_and_store(
    sensor: str,
    config: Config,
    policies: Path,
    *,
    world_name: str | None = None,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
    log_dir: Path | None = None,
) -> ExpertReport:
    """Train ``sensor``'s expert and write it into the policy set at ``policies`` with a fresh novice.

    Experts of other sensors already in the set are kept; the novice is rebuilt from all of them.
    """
    from lira_hw.errors import PolicyError
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set

    expert, report = train_by_demonstration(
        sensor, config, world_name=world_name, seed=seed, progress=progress, log_dir=log_dir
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


SIMULATED = True  # runs on simulated time, on a bus of its own


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw expert``."""
    from sim.world import WORLDS

    parser.add_argument("sensor", choices=SENSORS, help="the expert to train")
    parser.add_argument("--policies", metavar="DIR", help="policy set to add it to (default: teach.policies)")
    parser.add_argument(
        "--world",
        choices=tuple(WORLDS),
        help="world to train in, or a world a novice is taught in for its expert's world there "
        "(paper-course: forest for lidar, line for camera; corridor: forest, corridor-empty); "
        "default: that of sim.world",
    )
    parser.add_argument("--seed", type=int, help="world seed (default: sim.seed)")


def run(args: argparse.Namespace, config: Config) -> int:
    """Train the expert and store it; 0 once it drives its world alone."""
    policies = Path(args.policies or config["teach"]["policies"])
    report = train_and_store(args.sensor, config, policies, world_name=args.world, seed=args.seed)
    print(table([report]))
    return 0 if report.success else 1
