"""``lira-hw relearn``: rebuild the experts and the novice offline from teaching and demonstration logs.

Every labelled ``/decision`` of a log is paired with the sensor views the teach node decided from:
the latest ``/scan`` and ``/image`` stamped at or before the decision, and no older than
``teach.stale_after`` (a tick without both was not decided on, so its label is skipped and counted).
Demonstration ticks (``strategy="demonstration"``, written by expert training) give each expert's
dataset; every other labelled tick is a label of the novice, in log order. Each expert with
demonstrations is retrained (encoder and GP, seeded); the others come from an ``--experts`` set. The
novice is rebuilt empty from the experts and the paper's update rule is replayed over its labels in
order: with the original encoders this is the novice of the run, with retrained ones a new,
consistent one. With a risk (``learning.risk_horizon``) every teaching decision is replayed, so that
the takeovers teach the novice's doubt as on the teach node. The set is written atomically; a bad
log raises ``RelearnError`` and writes nothing.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lira_hw import msgs
from lira_hw.errors import BadLog, ProtocolError, RelearnError
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.strategy import NoviceAlone
from lira_hw.logs import Log, PathLike
from lira_hw.nodes.teach import SENSORS

if TYPE_CHECKING:
    from lira_hw.learning.policy_set import PolicySet

DEMONSTRATION = "demonstration"  # the strategy of ticks written by expert training


# ---------------------------------------------------------------------------------------------
# Datasets


@dataclass
class Dataset:
    """Labelled ticks: both sensors' views, the label [m/s, rad/s], who gave it, when, from which log."""

    lidar: np.ndarray  # N x beams, in [0, 1]
    camera: np.ndarray  # N x size x size, in [0, 1]
    labels: np.ndarray  # N x 2
    sources: np.ndarray  # N label sources ("human", "expert:lidar", "average", "teacher", ...)
    stamps: np.ndarray  # N decision stamps [s]
    logs: np.ndarray  # N paths of the log each tick came from
    novice_sizes: np.ndarray  # N sizes the online novice had after the tick (its decision's novice_size)

    def __len__(self) -> int:
        return len(self.labels)

    def views(self, sensor: str) -> np.ndarray:
        """The views of ``sensor`` ("lidar" or "camera")."""
        return {"lidar": self.lidar, "camera": self.camera}[sensor]

    @classmethod
    def of(cls, rows: Sequence[_Row], config: Mapping[str, Any]) -> Dataset:
        """The dataset of ``rows`` in their order (an empty one has the config's view shapes)."""
        obs = config["observation"]
        beams, size = int(obs["lidar_beams"]), int(obs["image_size"])
        return cls(
            np.array([r.lidar for r in rows]).reshape(len(rows), beams),
            np.array([r.camera for r in rows]).reshape(len(rows), size, size),
            np.array([r.label for r in rows], dtype=np.float64).reshape(len(rows), 2),
            np.array([r.source for r in rows], dtype=str),
            np.array([r.stamp for r in rows], dtype=np.float64),
            np.array([r.log for r in rows], dtype=str),
            np.array([r.novice_size for r in rows], dtype=np.int64),
        )


@dataclass(frozen=True)
class _Row:
    lidar: np.ndarray
    camera: np.ndarray
    label: tuple[float, float]
    source: str
    stamp: float
    log: str
    novice_size: int


@dataclass
class LogReport:
    """What one log gave: used labels per source (demonstrations as ``demo:<sensor>``), and what not."""

    path: str
    decisions: int = 0
    labels: Counter[str] = field(default_factory=Counter)
    stale: int = 0  # labelled ticks without a fresh scan and image: skipped
    bad: int = 0  # labelled ticks whose sensor message or decision could not be used: skipped
    malformed: int = 0  # messages that did not decode
    truncated: bool = False
    thetas: set[float] = field(default_factory=set)  # theta of the teaching ticks

    @property
    def used(self) -> int:
        """Labels taken into a dataset."""
        return sum(self.labels.values())


@dataclass
class Datasets:
    """Per-expert demonstration datasets, the novice's labels in log order, and a report per log."""

    demonstrations: dict[str, Dataset]
    teaching: Dataset
    reports: list[LogReport]
    teaching_experts: set[str]  # experts the teaching runs consulted (their decisions' policy names)
    ticks: list[Tick] = field(default_factory=list)  # every teaching decision, with a risk only


@dataclass(frozen=True)
class Tick:
    """One teaching decision as the risk sees it: the index of its label in the teaching dataset (-1:
    none), who drove (its source), whether the robot asked, and the views of a tick the novice drove
    unlabelled (None where it did not drive, or its views were stale)."""

    label: int
    source: str
    queried: bool
    views: dict[str, np.ndarray] | None = None


class _Sensor:
    """One sensor topic of a log: messages sorted by stamp, views computed once when first asked for."""

    def __init__(self, sensor: str, messages: list[tuple[float, Any]], config: Mapping[str, Any]) -> None:
        order = np.argsort(np.array([s for s, _ in messages], dtype=np.float64), kind="stable")
        self.stamps = np.array([messages[i][0] for i in order], dtype=np.float64)
        self.messages = [messages[i][1] for i in order]
        self.sensor, self.config = sensor, config
        self._views: dict[int, np.ndarray | None] = {}

    def view_at(self, stamp: float, stale_after: float) -> tuple[np.ndarray | None, str]:
        """The view of the latest message stamped <= ``stamp``; None and "stale" or "bad" if unusable."""
        i = int(np.searchsorted(self.stamps, stamp, side="right")) - 1
        if i < 0 or stamp - self.stamps[i] > stale_after:
            return None, "stale"
        if i not in self._views:
            try:
                if self.sensor == "lidar":
                    view = lidar_view(msgs.msg_to_scan(self.messages[i]), self.config)
                else:
                    view = camera_view(msgs.image_to_frame(self.messages[i]), self.config)
                self._views[i] = view if np.all(np.isfinite(view)) else None
            except (ProtocolError, ValueError):
                self._views[i] = None
        view = self._views[i]
        return view, "" if view is not None else "bad"


def read_log(
    path: PathLike, config: Mapping[str, Any]
) -> tuple[dict[str, list[_Row]], list[_Row], LogReport, set[str], list[Tick]]:
    """Demonstration rows by sensor, teaching rows in log order, the report, the experts consulted,
    and with a risk every teaching decision (``Tick``, labels indexed into the teaching rows).

    A log may hold several runs whose clock starts again (a directory of lap logs): a decision
    stamped before the previous one starts a new run, paired only with sensors of its own run (those
    stamped too early for any later decision of the run before).
    """
    try:
        log = Log(path)
    except BadLog as exc:  # not an MCAP log, unreadable: a log without decisions, said plainly
        raise RelearnError(f"{exc}; nothing written") from None
    report = LogReport(str(path))
    stale_after = float(config["teach"]["stale_after"])
    # with a risk, every decision of a strategy that teaches it (not a demonstration, not a lap alone)
    risky = float(config["learning"]["risk_horizon"]) > 0
    untaught = (DEMONSTRATION, NoviceAlone.name)
    topic_sensor = {topic: sensor for sensor, topic in SENSORS.items()}
    runs: list[tuple[dict[str, list[tuple[float, Any]]], list[Any]]] = [({s: [] for s in SENSORS}, [])]
    pending: dict[str, list[tuple[float, Any]]] = {sensor: [] for sensor in SENSORS}
    last = -math.inf  # stamp of the latest decision of the current run
    for record, msg in log.messages([*SENSORS.values(), "decision"]):
        stamp = msgs.stamp_of(msg)
        if stamp is None:
            continue
        if record.topic != "decision":  # too old for this run's next decisions: maybe the next run's
            sensor = topic_sensor[record.topic]
            (pending if stamp < last - stale_after else runs[-1][0])[sensor].append((stamp, msg))
            continue
        if record.msgtype != "lira_msgs/msg/Decision":
            continue
        if stamp < last:
            runs.append((pending, []))
        pending = {sensor: [] for sensor in SENSORS}
        last = stamp
        report.decisions += 1
        if msg.labelled or (risky and msg.strategy not in untaught):
            runs[-1][1].append(msg)
    report.malformed = sum(log.malformed.values())
    report.truncated = bool(log.truncated)
    demos: dict[str, list[_Row]] = {}
    teaching: list[_Row] = []
    experts: set[str] = set()
    ticks: list[Tick] = []
    for sensor_msgs, decisions in runs:
        sensors = {sensor: _Sensor(sensor, found, config) for sensor, found in sensor_msgs.items()}
        for d in decisions:
            if not d.labelled:  # kept for the risk alone
                ticks.append(_tick(d, -1, sensors, stale_after))
                continue
            row, sensor = _row(d, sensors, stale_after, report)
            if sensor:
                demos.setdefault(sensor, []).append(row)
                report.labels[f"demo:{sensor}"] += 1
                continue
            if row is not None:
                teaching.append(row)
                report.labels[row.source] += 1
                report.thetas.add(float(d.theta))
                experts.update(str(n) for n in d.policy_names if n != "novice")
            if risky and d.strategy not in untaught:
                ticks.append(_tick(d, -1 if row is None else len(teaching) - 1, sensors, stale_after))
    return demos, teaching, report, experts, ticks


def _tick(d: Any, label: int, sensors: Mapping[str, _Sensor], stale_after: float) -> Tick:
    """Decision ``d`` as the risk sees it, with the views of a tick the novice drove (never labelled)."""
    views = None
    if d.source == "novice":
        stamp = msgs.seconds(d.stamp)
        found = {sensor: topic.view_at(stamp, stale_after)[0] for sensor, topic in sensors.items()}
        views = found if all(v is not None for v in found.values()) else None
    return Tick(label, str(d.source), bool(d.queried), views)


def _row(
    d: Any, sensors: Mapping[str, _Sensor], stale_after: float, report: LogReport
) -> tuple[_Row | None, str]:
    """The row of labelled decision ``d`` and the expert it demonstrates ("" for a novice label);
    None when its sensors were stale or it is broken (counted in ``report``)."""
    stamp = msgs.seconds(d.stamp)
    label = (float(d.label_linear), float(d.label_angular))
    views, why = {}, ""
    for sensor, topic in sensors.items():
        views[sensor], problem = topic.view_at(stamp, stale_after)
        why = why or problem
    demo = d.strategy == DEMONSTRATION
    sensor = str(d.policy_names[0]) if demo and len(d.policy_names) else ""
    if why == "" and (not np.all(np.isfinite(label)) or (demo and sensor not in SENSORS)):
        why = "bad"
    if why:
        report.stale += why == "stale"
        report.bad += why == "bad"
        return None, ""
    source, size = str(d.label_source), int(d.novice_size)
    return _Row(views["lidar"], views["camera"], label, source, stamp, report.path, size), sensor


def build_datasets(logs: Iterable[PathLike], config: Mapping[str, Any]) -> Datasets:
    """The datasets of ``logs`` (in the order given).

    ``RelearnError`` for a log without decisions (empty, not MCAP, cut at the start), a log whose
    labelled decisions are all unusable, and logs without a single label between them. A log of
    unlabelled decisions only (an evaluation lap, a demonstration round the expert drove alone) is
    fine and gives nothing.
    """
    demos: dict[str, list[_Row]] = {}
    teaching: list[_Row] = []
    reports: list[LogReport] = []
    experts: set[str] = set()
    ticks: list[Tick] = []
    for path in logs:
        log_demos, log_teaching, report, log_experts, log_ticks = read_log(path, config)
        if report.decisions == 0 or (report.used == 0 and report.stale + report.bad > 0):
            raise RelearnError(f"{path}: {_nothing_to_learn(report)}; nothing written")
        for sensor, rows in log_demos.items():
            demos.setdefault(sensor, []).extend(rows)
        ticks += [t if t.label < 0 else replace(t, label=t.label + len(teaching)) for t in log_ticks]
        teaching.extend(log_teaching)
        reports.append(report)
        experts |= log_experts
    if not reports:
        raise RelearnError("no logs given")
    if not any(r.used for r in reports):
        decisions = sum(r.decisions for r in reports)
        raise RelearnError(f"{decisions} decisions in {len(reports)} log(s), none labelled; nothing written")
    return Datasets(
        {sensor: Dataset.of(rows, config) for sensor, rows in sorted(demos.items())},
        Dataset.of(teaching, config),
        reports,
        experts,
        ticks,
    )


def _nothing_to_learn(report: LogReport) -> str:
    """Why a log gave no label, in words."""
    if report.decisions == 0:
        torn = " (not an MCAP log, or cut before its first decision)" if report.truncated else ""
        return f"no /decision messages{torn}"
    return (
        f"{report.stale + report.bad} labelled decisions, none usable: {report.stale} without a /scan "
        f"and /image at most teach.stale_after old, {report.bad} with a broken sensor message or label"
    )


# ---------------------------------------------------------------------------------------------
# Relearning


@dataclass
class RelearnResult:
    """The written policy set, the datasets it came from, where each expert came from, and timings [s]."""

    policy_set: PolicySet
    datasets: Datasets
    expert_origin: dict[str, str]
    seconds: dict[str, float]
    config_theta: float
    novice_sizes: np.ndarray  # the replayed novice's size after each teaching label
    refit: bool = False


def relearn(
    logs: Sequence[PathLike],
    config: Mapping[str, Any],
    out: PathLike,
    experts: PathLike | None = None,
    *,
    refit: bool = False,
    progress: bool = False,
) -> PolicySet:
    """Relearn from ``logs`` and write the policy set to ``out`` (see ``relearn_with_report``)."""
    return relearn_with_report(logs, config, out, experts, refit=refit, progress=progress).policy_set


def relearn_with_report(
    logs: Sequence[PathLike],
    config: Mapping[str, Any],
    out: PathLike,
    experts: PathLike | None = None,
    *,
    refit: bool = False,
    progress: bool = False,
) -> RelearnResult:
    """Datasets from ``logs``; experts retrained from demonstrations or kept from the ``experts`` set;
    the novice replayed over its labels (and with ``refit`` refitted); written atomically to ``out``."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from lira_hw.learning.policy import train_expert
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set

    seconds: dict[str, float] = {}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), disable=not progress) as bar:
        clock = _Stopwatch(seconds)
        task = bar.add_task("reading logs", total=len(logs))
        data = _read_all(logs, config, lambda: bar.advance(task))
        clock.lap("read logs")
        kept = {e.name: e for e in load_policy_set(experts, config).experts} if experts else {}
        origin = {name: f"kept from {experts}" for name in kept}
        # The kept set's order first (it is the order of the novice's input), then the others sorted.
        new = set(data.demonstrations) | data.teaching_experts
        needed = [*kept, *sorted(new - set(kept))]
        missing = [s for s in needed if s not in kept and s not in data.demonstrations]
        if missing:
            raise RelearnError(
                f"no demonstrations of {', '.join(missing)} in the logs and no --experts set with "
                f"{'that expert' if len(missing) == 1 else 'those experts'}; nothing written"
            )
        few = [f"{len(d)} of {s}" for s, d in data.demonstrations.items() if len(d) < 2]
        if few:
            raise RelearnError(f"too few demonstrations ({', '.join(few)}): need 2 or more; nothing written")
        for sensor, demos in data.demonstrations.items():
            task = bar.add_task(f"training the {sensor} expert on {len(demos)} demonstrations", total=1)
            kept[sensor] = train_expert(sensor, demos.views(sensor), demos.labels, config)
            origin[sensor] = f"trained on {len(demos)} demonstrations"
            bar.advance(task)
            clock.lap(f"train {sensor}")
        policies = [kept[name] for name in needed]
        task = bar.add_task(f"replaying {len(data.teaching)} novice labels", total=len(data.teaching))
        novice, sizes = replay_novice(policies, data.teaching, config, lambda: bar.advance(task), data.ticks)
        clock.lap("replay novice")
        if refit:
            task = bar.add_task(f"refitting the novice on its {novice.size} points", total=1)
            novice = refit_novice(novice, config)
            bar.advance(task)
            clock.lap("refit novice")
        task = bar.add_task(f"writing {out}", total=1)
        save_policy_set(out, policies, novice, config)
        written = load_policy_set(out, config)
        bar.advance(task)
        clock.lap("write")
    theta = float(config["learning"]["theta"])
    return RelearnResult(written, data, origin, seconds, theta, sizes, refit)


def _read_all(logs: Sequence[PathLike], config: Mapping[str, Any], step: Callable[[], None]) -> Datasets:
    def each() -> Iterable[PathLike]:
        for path in logs:
            yield path
            step()

    return build_datasets(each(), config)


def replay_novice(
    experts: Sequence[Any],
    teaching: Dataset,
    config: Mapping[str, Any],
    step: Callable[[], None] | None = None,
    ticks: Sequence[Tick] = (),
) -> tuple[Any, np.ndarray]:
    """A novice made from ``experts`` that learnt ``teaching``'s labels in order (the paper's update),
    and its size after each label; with doubts (``learning.doubt_lengthscale_cap``), each human label
    also teaches every policy's doubt, and with a risk (``learning.risk_horizon``) every one of
    ``ticks`` teaches the novice's, as on the teach node.

    Views are encoded one at a time like on the teach node, so with the run's encoders the result is
    the run's novice.
    """
    from lira_hw.learning.policy import encode_views, give_doubts, make_novice, teach_doubts
    from lira_hw.learning.risk import Risk

    novice = make_novice(experts, config)
    give_doubts(experts, novice, config)
    risk = Risk.from_config(novice, experts, config)
    learning = config["learning"]
    theta, agree_tol = float(learning["theta"]), float(learning["agree_tol"])
    doubts = float(learning["doubt_lengthscale_cap"]) > 0  # as the teach node's Strategy.doubts
    sizes = np.zeros(len(teaching), dtype=np.int64)

    def learn(i: int) -> dict[str, np.ndarray]:
        obs = {sensor: teaching.views(sensor)[i] for sensor in novice.sensors}
        latents = encode_views(novice.encoders, obs)
        if doubts and teaching.sources[i] == "human":
            teach_doubts((novice, *experts), latents, teaching.labels[i], theta, agree_tol)
        novice.update_latents(latents, teaching.labels[i], theta)
        sizes[i] = novice.size
        if step is not None:
            step()
        return latents

    if risk is None:
        for i in range(len(teaching)):
            learn(i)
        return novice, sizes
    for tick in ticks:  # the novice drives only unlabelled ticks, so a tick has a label or views
        latents = learn(tick.label) if tick.label >= 0 else None
        if tick.views is not None:
            latents = encode_views(novice.encoders, {s: tick.views[s] for s in novice.sensors})
        risk.tick(tick.source, latents, tick.source == "human", tick.queried)
    return novice, sizes


def refit_novice(novice: Any, config: Mapping[str, Any]) -> Any:
    """The novice with its hyperparameters refitted (GPflow, marginal likelihood) on its final data.

    The data (inputs and Eq. 3-corrected targets) stay as they are; only the kernel and the noise
    change, and the GP is refactorised with them (a two-scale novice keeps its confidence's).
    """
    from lira_hw.learning.gp import fit_hyperparameters

    if novice.size < 2:
        raise RelearnError(f"--refit needs a novice with at least 2 points, it has {novice.size}")
    arrays = novice.arrays()
    hyper = fit_hyperparameters(arrays["X"], arrays["Y"], seed=int(config["learning"]["seed"]))
    return novice.like(arrays, hyper)


class _Stopwatch:
    """Seconds per stage into ``seconds``."""

    def __init__(self, seconds: dict[str, float]) -> None:
        self.seconds, self.last = seconds, time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = now - self.last
        self.last = now


# ---------------------------------------------------------------------------------------------
# Command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw relearn``."""
    parser.add_argument("logs", nargs="+", metavar="FILE", help="teaching and demonstration logs (MCAP)")
    parser.add_argument("--out", required=True, metavar="DIR", help="where to write the policy set")
    parser.add_argument(
        "--experts",
        metavar="DIR",
        help="policy set to keep experts from where the logs have no demonstrations",
    )
    parser.add_argument(
        "--plot", metavar="FILE", help="plot labels per log and source and the novice's growth (PNG)"
    )
    parser.add_argument(
        "--refit",
        action="store_true",
        help="refit the novice's hyperparameters on its final data (GPflow) and rebuild its GP",
    )


def run(args: argparse.Namespace, config: Any) -> int:
    """Relearn and print what each log gave, where each policy came from, and the time taken."""
    from rich.console import Console

    result = relearn_with_report(args.logs, config, args.out, args.experts, refit=args.refit, progress=True)
    Console().print(summary_table(result))
    print(_summary_line(result, args.out))
    if args.plot:
        print(f"plot: {plot(result, args.plot)}")
    return 0


SOURCES = ("human", "expert:lidar", "expert:camera", "average", "demo:lidar", "demo:camera")


def summary_table(result: RelearnResult) -> Any:
    """Labels used per log and source (demonstrations as ``demo:<sensor>``), and the ticks skipped."""
    from rich.table import Table

    table = Table(title="labels per log and source")
    for column, justify in (("log", "left"), ("source", "left"), ("labels", "right")):
        table.add_column(column, justify=justify)
    for r in result.datasets.reports:
        rows = [(s, r.labels[s]) for s in SOURCES if r.labels[s]]
        rows += [(s, n) for s, n in sorted(r.labels.items()) if s not in SOURCES]
        rows += [(why, n) for why, n in (("skipped: stale sensors", r.stale), ("skipped: bad", r.bad)) if n]
        name = Path(r.path).name + (" (cut short)" if r.truncated else "")
        for i, (source, n) in enumerate(rows):
            table.add_row(name if i == 0 else "", source, str(n), end_section=i == len(rows) - 1)
    return table


def plot(result: RelearnResult, path: PathLike) -> Path:
    """Labels per log and source (stacked bars), and the novice's size over its labels: as logged
    online and as replayed (the two lines coincide when the encoders are the run's)."""
    from tools.plots import SOURCE_COLOURS, _pyplot

    plt = _pyplot()
    reports, teaching = result.datasets.reports, result.datasets.teaching
    fig, (bars, growth) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    names = [Path(r.path).name for r in reports]
    bottom = np.zeros(len(reports))
    for source in sorted({s for r in reports for s in r.labels}, key=_source_order):
        counts = np.array([r.labels[source] for r in reports], dtype=float)
        bars.bar(names, counts, bottom=bottom, label=source, color=SOURCE_COLOURS.get(source))
        bottom += counts
    bars.set_ylabel("labels used")
    bars.set_title("labels per log and source")
    bars.legend(fontsize="small")
    bars.tick_params(axis="x", labelrotation=20)
    ticks = np.arange(1, len(teaching) + 1)
    growth.step(ticks, teaching.novice_sizes, where="post", lw=3, alpha=0.5, label="online (log)")
    growth.step(ticks, result.novice_sizes, where="post", lw=1.2, color="black", label="replayed")
    growth.set_xlabel("novice label (log order)")
    growth.set_ylabel("novice points")
    growth.set_title(f"novice: {result.policy_set.novice.size} points from {len(teaching)} labels")
    growth.legend(fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _source_order(source: str) -> tuple[int, str]:
    return (SOURCES.index(source) if source in SOURCES else len(SOURCES), source)


def _summary_line(result: RelearnResult, out: PathLike) -> str:
    ps = result.policy_set
    experts = "; ".join(f"{name}: {how}" for name, how in sorted(result.expert_origin.items()))
    refit = " (hyperparameters refitted)" if result.refit else ""
    stages = ", ".join(f"{name} {s:.1f} s" for name, s in result.seconds.items())
    theta = float(result.config_theta)
    logged = sorted({t for r in result.datasets.reports for t in r.thetas} - {theta})
    note = (
        f"\nnote: the teaching ran with theta {', '.join(map(str, logged))}, replayed with {theta}"
        if logged
        else ""
    )
    return (
        f"wrote {out}: novice {ps.novice.size} points from {len(result.datasets.teaching)} labels{refit}; "
        f"experts {experts}\ntime {sum(result.seconds.values()):.1f} s ({stages}){note}"
    )
