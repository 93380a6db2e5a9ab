"""Laps of teaching, driving-alone and demonstration logs as episodes: one frame per decision tick.

Each recording (a file, or the numbered files of a split recording) is one lap: ``lira-hw sim``
writes a file per lap, expert training one per demonstration round. Every ``/decision`` is a frame,
paired with what the teach node decided from: the latest ``/image`` and ``/scan`` stamped at or
before it, the latest ``/odom`` (the state) and the gamepad's ``/joy`` (blue and green) when fresh.
Ticks before the first image and scan had nothing to decide from and are skipped (counted). A log
with a gap between ticks, one cut short, or one without decisions is refused with the reason:
an episode's frames are ``1 / fps`` apart, so a gap cannot be papered over.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import msgs
from lira_hw.errors import LiraError
from lira_hw.gamepad_profile import get_profile
from lira_hw.learning.observation import lidar_view
from lira_hw.logs import Log, PathLike, log_files, ros_topic

SENSOR_TOPICS = ("image", "scan", "odom", "joy")
GAP = 1.5  # a step between two decisions longer than this many periods is a gap
NOT_CONSULTED = -1.0  # the variance of a policy a decision did not consult


class ExportError(LiraError, ValueError):
    """A log cannot be exported: the message names the file and the reason; nothing is written."""


@dataclass
class Episode:
    """One lap: its task text, the log it came from, and one row per decision tick."""

    task: str
    log: str
    stamps: np.ndarray  # decision stamps on the log's clock [s]
    images: np.ndarray  # N x H x W x 3 uint8
    scan: np.ndarray  # N x beams float32: the policy's view of the scan, in [0, 1]
    state: np.ndarray  # N x 2 float32: odometry twist [m/s, rad/s]
    action: np.ndarray  # N x 2 float32: commanded twist (/cmd_vel) [m/s, rad/s]
    decisions: list[Any]  # the decision messages, for LIRA's own columns
    joy: list[tuple[bool, bool]]  # blue and green held, per tick
    skipped: int = 0  # ticks before the first image and scan

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def labels(self) -> Counter[str]:
        """Labels given in the lap, by who gave them."""
        return Counter(d.label_source for d in self.decisions if d.labelled)


@dataclass
class _Stream:
    """One sensor topic of a recording, sorted by stamp."""

    stamps: np.ndarray
    messages: list[Any]

    @classmethod
    def of(cls, found: list[tuple[float, Any]]) -> _Stream:
        found.sort(key=lambda item: item[0])
        return cls(np.array([s for s, _ in found], dtype=np.float64), [m for _, m in found])

    def at(self, stamp: float) -> Any | None:
        """The latest message stamped at or before ``stamp``; None before the first."""
        i = int(np.searchsorted(self.stamps, stamp, side="right")) - 1
        return self.messages[i] if i >= 0 else None

    def fresh_at(self, stamp: float, stale_after: float) -> Any | None:
        """``at(stamp)`` if it is at most ``stale_after`` old, else None."""
        i = int(np.searchsorted(self.stamps, stamp, side="right")) - 1
        return self.messages[i] if i >= 0 and stamp - self.stamps[i] <= stale_after else None


@dataclass
class Recordings:
    """The recordings of the paths given, each a list of files (split ones together)."""

    groups: list[list[Path]] = field(default_factory=list)

    @classmethod
    def of(cls, paths: Iterable[PathLike]) -> Recordings:
        """A file or a split recording's name is one recording; a directory holds one per file or
        split set, in name order (a simulation's log times restart at zero with every lap, and a
        copy's file times are the copy's); ``LogNotFound`` or ``BadLog`` for a path that is none."""
        groups: list[list[Path]] = []
        for path in map(Path, paths):
            files = log_files(path)
            if not path.is_dir():
                groups.append(files)
                continue
            by_name: dict[str, list[Path]] = {}
            for f in files:
                split = re.fullmatch(r"(.+)_\d+", f.stem)
                by_name.setdefault(split.group(1) if split else f.stem, []).append(f)
            groups.extend(by_name.values())
        return cls(groups)


def decision_count(files: list[Path]) -> int:
    """How many decisions a recording holds, from its index (for progress)."""
    topic = Log(files).summary().topics.get("decision")
    return topic.count if topic is not None else 0


def read_episode(
    files: list[Path], config: Mapping[str, Any], advance: Callable[[int], None] | None = None
) -> Episode:
    """The lap recorded in ``files`` (``advance(n)`` as n more ticks are read); ``ExportError`` for a
    log cut short, without decisions, with a clock that goes back or with a gap between ticks."""
    name = ", ".join(map(str, files))
    log = Log(files)
    decisions: list[Any] = []
    found: dict[str, list[tuple[float, Any]]] = {topic: [] for topic in SENSOR_TOPICS}
    for record, msg in log.messages(["decision", *SENSOR_TOPICS]):
        stamp = msgs.stamp_of(msg)
        if stamp is None:
            continue
        if record.topic == "decision":
            if record.msgtype == "lira_msgs/msg/Decision":
                decisions.append(msg)
        else:
            found[record.topic].append((stamp, msg))
    if log.truncated:
        raise ExportError(
            f"{name} is cut short (its recorder was stopped before it closed the file): "
            f"`lira-hw log recover {files[0]}` rewrites what it holds into a complete log to export"
        )
    if not decisions:
        held = ", ".join(sorted(ros_topic(t) for t in log.summary().topics)) or "nothing"
        raise ExportError(
            f"{name} has no /decision messages: not a teaching, driving-alone or demonstration log "
            f"(it holds {held})"
        )
    streams = {topic: _Stream.of(found[topic]) for topic in SENSOR_TOPICS}
    stamps = np.array([msgs.seconds(d.stamp) for d in decisions])
    _check_ticks(name, stamps)
    return _episode(name, decisions, stamps, streams, config, advance or (lambda n: None))


def _check_ticks(name: str, stamps: np.ndarray) -> None:
    """``ExportError`` when the decisions' clock goes back or skips ticks."""
    steps = np.diff(stamps)
    if not len(steps):
        return
    back = np.flatnonzero(steps <= 0)
    if len(back):
        i = int(back[0])
        raise ExportError(
            f"{name}: the decisions' clock goes back at {stamps[i] - stamps[0]:.2f} s "
            f"({stamps[i]:.3f} s, then {stamps[i + 1]:.3f} s): record each run to a file of its own"
        )
    period = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP * period)
    if len(gaps):
        i = int(gaps[0])
        raise ExportError(
            f"{name} has a gap: no decision for {steps[i]:.2f} s after {stamps[i] - stamps[0]:.2f} s into "
            f"the lap (ticks are {period:.2f} s apart; {len(gaps)} gap(s) in all): an episode's frames "
            "must follow each other at the tick rate"
        )


def _episode(
    name: str,
    decisions: list[Any],
    stamps: np.ndarray,
    streams: Mapping[str, _Stream],
    config: Mapping[str, Any],
    advance: Callable[[int], None],
) -> Episode:
    """Pair each decision with its sensors; the ticks before the first image and scan are skipped."""
    stale_after = float(config["teach"]["stale_after"])
    profile = get_profile(config["gamepad"]["profile"])
    first = max((s.stamps[0] if len(s.stamps) else np.inf) for s in (streams["image"], streams["scan"]))
    if not np.isfinite(first) or first > stamps[-1]:
        raise ExportError(f"{name} has decisions but no /image and /scan before the last of them")
    keep = np.flatnonzero(stamps >= first)
    advance(len(decisions) - len(keep))
    images, scans, states, joys = [], [], [], []
    previous = np.zeros(2)
    for i in keep:
        d, t = decisions[i], float(stamps[i])
        images.append(_rgb(msgs.image_to_frame(streams["image"].at(t)).image, name))
        scans.append(lidar_view(msgs.msg_to_scan(streams["scan"].at(t)), config))
        odom = streams["odom"].at(t)
        if odom is not None:
            o = msgs.msg_to_odometry(odom)
            states.append((o.linear, o.angular))
        else:  # a demonstration log has no /odom: the twist the base executed over the last period
            states.append(tuple(previous))
        previous = np.array([d.linear, d.angular])
        joy = streams["joy"].fresh_at(t, stale_after)
        if joy is None:
            joys.append((False, False))
        else:
            pad = profile.decode(tuple(joy.axes), tuple(joy.buttons), t)
            joys.append((pad.deadman, pad.long_term))
        advance(1)
    shapes = {im.shape for im in images}
    if len(shapes) > 1:
        raise ExportError(f"{name}: camera frames change size within the lap ({sorted(shapes)})")
    kept = [decisions[i] for i in keep]
    return Episode(
        task=task_of(kept),
        log=name,
        stamps=stamps[keep],
        images=np.stack(images),
        scan=np.array(scans, dtype=np.float32),
        state=np.array(states, dtype=np.float32),
        action=np.array([(d.linear, d.angular) for d in kept], dtype=np.float32),
        decisions=kept,
        joy=joys,
        skipped=len(decisions) - len(keep),
    )


def _rgb(image: np.ndarray, name: str) -> np.ndarray:
    """An HxWx3 uint8 frame of a mono8 or rgb8 image."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ExportError(f"{name}: a camera frame is {image.dtype} {image.shape}, not mono8 or rgb8")
    return np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image


def task_of(decisions: list[Any]) -> str:
    """The lap's kind, as its task text: demonstration by an expert, the novice alone, or teaching."""
    strategy = Counter(d.strategy for d in decisions if d.strategy).most_common(1)
    name = strategy[0][0] if strategy else ""
    if name == "demonstration":
        sensor = next((str(d.policy_names[0]) for d in decisions if len(d.policy_names)), "")
        return f"demonstration by the {sensor} expert" if sensor else "demonstration by an expert"
    if name == "novice-alone":
        return "the novice driving alone"
    return f"teaching ({name or 'unknown strategy'})"


def tick_rate(episodes: Iterable[Episode], default: float) -> int:
    """The laps' tick rate [Hz], one for all (a LeRobot dataset has one fps); ``default`` for laps of
    a single tick; ``ExportError`` when they differ."""
    rates = {e.log: round(1.0 / float(np.median(np.diff(e.stamps)))) for e in episodes if len(e) > 1}
    if len(set(rates.values())) > 1:
        listed = ", ".join(f"{log} {fps} Hz" for log, fps in rates.items())
        raise ExportError(f"the laps tick at different rates ({listed}): export each rate on its own")
    return next(iter(rates.values()), round(default))


def policy_names(episodes: Iterable[Episode]) -> list[str]:
    """Every policy the decisions consulted: the novice first, then the experts by name."""
    names = {str(n) for e in episodes for d in e.decisions for n in d.policy_names}
    return sorted(names, key=lambda n: (n != "novice", n))


def lira_columns(episode: Episode, policies: list[str]) -> dict[str, np.ndarray]:
    """LIRA's own columns of an episode (see ``lerobot.LIRA_FEATURES``)."""
    ds = episode.decisions
    variance = np.full((len(ds), len(policies)), NOT_CONSULTED, dtype=np.float32)
    column = {name: k for k, name in enumerate(policies)}
    for i, d in enumerate(ds):
        for n, v in zip(d.policy_names, d.policy_variance, strict=False):
            variance[i, column[str(n)]] = v
    return {
        "lira.source": np.array([d.source for d in ds], dtype=object),
        "lira.label_source": np.array([d.label_source if d.labelled else "" for d in ds], dtype=object),
        "lira.labelled": np.array([bool(d.labelled) for d in ds]),
        "lira.label": np.array(
            [(d.label_linear, d.label_angular) if d.labelled else (0.0, 0.0) for d in ds], dtype=np.float32
        ),
        "lira.blue": np.array([blue for blue, _ in episode.joy]),
        "lira.green": np.array([green for _, green in episode.joy]),
        "lira.queried": np.array([bool(d.queried) for d in ds]),
        "lira.variance": variance,
        "lira.theta": np.array([d.theta for d in ds], dtype=np.float32),
        "lira.stamp": episode.stamps.astype(np.float64),
    }
