"""``lira-hw export FORMAT``: teaching data out to other tools.

``lerobot LOG_OR_DIR... --out DIR``: one LeRobotDataset (v3.0) of teaching, driving-alone and
demonstration logs, one episode per lap and one frame per decision tick (``tools.logs.lerobot``).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

from lira_hw.command_line import subcommands
from lira_hw.config import Config

FORMATS = {"lerobot": "a LeRobotDataset v3.0: an episode per lap, a frame per decision tick"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``export FORMAT [its options]``."""
    subcommands(parser, "format", FORMATS, _prepare, metavar="FORMAT")


def _prepare(name: str, parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "logs",
        nargs="+",
        metavar="LOG_OR_DIR",
        help="MCAP logs: files, split recordings, directories of them",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="the dataset's directory (its root)")
    parser.add_argument(
        "--repo-id", metavar="NAME", help="the dataset's name on the Hub (default: lira-hw/<name of --out>)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing dataset at --out")


def run(args: argparse.Namespace, config: Config) -> int:
    """Export the logs; print what was written."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from tools.logs.episodes import Recordings, decision_count, read_episode, tick_rate
    from tools.logs.lerobot import check_installed, check_out, write_dataset

    out = Path(args.out)
    check_installed()  # before reading anything
    check_out(out, args.force)
    started = time.monotonic()
    recordings = Recordings.of(args.logs).groups
    console = Console(stderr=True)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        ticks = sum(decision_count(files) for files in recordings)
        reading = bar.add_task(f"reading {len(recordings)} laps", total=ticks)
        episodes = [read_episode(files, config, lambda n: bar.advance(reading, n)) for files in recordings]
        fps = tick_rate(episodes, config["teach"]["rate"])
        frames = sum(len(e) for e in episodes)
        writing = bar.add_task("writing frames", total=frames)
        write_dataset(
            episodes,
            out,
            fps=fps,
            repo_id=args.repo_id or f"lira-hw/{out.resolve().name}",
            force=args.force,
            advance=lambda n: bar.advance(writing, n),
        )
    labels: Counter[str] = Counter()
    for e in episodes:
        labels.update(e.labels)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    skipped = sum(e.skipped for e in episodes)
    print(
        f"wrote {out}: {len(episodes)} episodes, {frames} frames at {fps} fps, {size / 1e6:.2f} MB "
        f"in {time.monotonic() - started:.1f} s"
    )
    print("labels by source: " + (", ".join(f"{k} {v}" for k, v in sorted(labels.items())) or "none"))
    if skipped:
        print(f"skipped {skipped} ticks before the first /image and /scan of their lap")
    return 0
