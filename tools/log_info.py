"""``lira-hw log SUBCOMMAND``: inspect MCAP logs. ``info FILE...``: span, topics, compression, labels.

The label counts come from the decision topic (``lira_msgs/msg/Decision``, one per teaching tick):
ticks where a label was recorded grouped by who gave it (``label_source``), ticks where the robot
asked (``queried``), and who acted (``source``).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from typing import Any

from lira_hw.config import Config
from lira_hw.logs import Log, ros_topic


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands: ``info``."""
    sub = parser.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    info = sub.add_parser("info", help="duration, topics with types, counts and rates, compression, labels")
    info.add_argument("files", nargs="+", metavar="FILE", help="MCAP log (file, split files or directory)")
    info.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the chosen subcommand."""
    return {"info": run_info}[args.log_command](args)


def run_info(args: argparse.Namespace) -> int:
    """Print what a log holds, as a table or JSON."""
    info = describe(Log(args.files))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        _print(info)
    return 0


def describe(log: Log) -> dict[str, Any]:
    """A JSON-ready description of a log: files, span, topics (type, count, rate), compression, labels."""
    summary = log.summary()
    duration = summary.duration
    info: dict[str, Any] = {
        "files": [str(f) for f in summary.files],
        "size_bytes": summary.size,
        "complete": not summary.truncated,
        "truncated": [str(f) for f in summary.truncated],
        "start": None if summary.start is None else summary.start * 1e-9,
        "end": None if summary.end is None else summary.end * 1e-9,
        "duration": duration,
        "messages": summary.messages,
        "chunks": summary.chunks,
        "compression": sorted(summary.compression),
        "topics": {
            ros_topic(name): {
                "type": t.msgtype,
                "count": t.count,
                "rate_hz": t.count / duration if duration > 0 else None,
            }
            for name, t in sorted(summary.topics.items())
        },
    }
    decision = summary.topics.get("decision")
    if decision is not None and decision.msgtype == "lira_msgs/msg/Decision":
        info["labels"] = label_counts(log)
    return info


def label_counts(log: Log) -> dict[str, Any]:
    """Decision ticks: total, labelled ones by label source, queried ones, who acted."""
    labelled: Counter[str] = Counter()
    acted: Counter[str] = Counter()
    ticks = queried = 0
    for _, d in log.messages(["decision"]):
        ticks += 1
        queried += bool(d.queried)
        acted[d.source] += 1
        if d.labelled:
            labelled[d.label_source] += 1
    return {
        "ticks": ticks,
        "labelled": dict(labelled.most_common()),
        "labelled_total": labelled.total(),
        "queried": queried,
        "acted": dict(acted.most_common()),
        "malformed": log.malformed["decision"],
    }


def _print(info: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    state = "complete" if info["complete"] else f"TRUNCATED (no footer): {', '.join(info['truncated'])}"
    console.print(f"files       {', '.join(info['files'])}")
    console.print(f"size        {info['size_bytes'] / 1e6:.2f} MB, {info['chunks']} chunks, {state}")
    console.print(f"compression {', '.join(info['compression']) or '-'}")
    console.print(f"duration    {info['duration']:.2f} s, {info['messages']} messages")
    table = Table("topic", "type", "count", "rate [Hz]")
    for name, t in info["topics"].items():
        rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.1f}"
        table.add_row(name, t["type"], str(t["count"]), rate)
    console.print(table)
    labels = info.get("labels")
    if labels:
        by_source = ", ".join(f"{k} {v}" for k, v in labels["labelled"].items()) or "none"
        acted = ", ".join(f"{k} {v}" for k, v in labels["acted"].items()) or "none"
        console.print(f"decisions   {labels['ticks']} ticks, {labels['queried']} queried")
        console.print(f"labels      {labels['labelled_total']}: {by_source}")
        console.print(f"acted       {acted}")
