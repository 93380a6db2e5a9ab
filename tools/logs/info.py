"""``lira-hw log SUBCOMMAND``: inspect an MCAP log.

``info FILE...``: span, topics, compression, labels;
``recover FILE``: rewrite a log that a killed recorder left without a footer into a complete one, so
that indexed readers (rosbags, ``ros2 bag``, Foxglove's seeking) open it.

The label counts come from the decision topic (``lira_msgs/msg/Decision``, one per teaching tick):
ticks where a label was recorded grouped by who gave it (``label_source``), ticks where the robot
asked (``queried``), and who acted (``source``).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

from lira_hw import msgs
from lira_hw.command_line import add_common
from lira_hw.config import Config
from lira_hw.errors import LiraError
from lira_hw.logs import Log, ros_topic
from lira_hw.nodes.recorder import COMPRESSION, McapFile


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands: ``info``, ``recover``."""
    sub = parser.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    info = sub.add_parser("info", help="duration, topics with types, counts and rates, compression, labels")
    info.add_argument("files", nargs="+", metavar="FILE", help="MCAP log (file, split files or directory)")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    recover = sub.add_parser(
        "recover", help="rewrite a log without a footer (killed recorder) into a complete one"
    )
    for p in (info, recover):
        add_common(p, "nested_")  # --config and --set after the subcommand too
    recover.add_argument("files", nargs="+", metavar="FILE", help="MCAP log (file, split files or directory)")
    recover.add_argument(
        "-o", "--output", metavar="FILE", help="output (default: <first file>.recovered.mcap)"
    )
    recover.add_argument(
        "--compression", choices=sorted(COMPRESSION), default="lz4", help="chunk compression"
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the chosen subcommand."""
    return {"info": run_info, "recover": run_recover}[args.log_command](args)


def run_info(args: argparse.Namespace) -> int:
    """Print what a log holds, as a table or JSON."""
    info = describe(Log(args.files))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        _print(info)
    return 0


def run_recover(args: argparse.Namespace) -> int:
    """Rewrite the readable part of a log into one complete file; say what was kept and skipped."""
    log = Log(args.files)
    log.summary()  # BadLog for a file with nothing readable in it
    out = Path(args.output) if args.output else log.files[0].with_suffix(".recovered.mcap")
    written, skipped = recover(log, out, args.compression)
    cut = f" (cut short: {', '.join(map(str, log.truncated))})" if log.truncated else ""
    print(f"{out}: {written} messages{cut}")
    for topic, n in sorted(skipped.items()):
        print(f"skipped {n} messages of {ros_topic(topic)}: type unknown to lira-hw")
    return 0


def recover(log: Log, out: Path, compression: str = "lz4") -> tuple[int, Counter[str]]:
    """Copy every readable message of ``log`` into a complete MCAP file ``out``; (written, skipped)."""
    if out.resolve() in {f.resolve() for f in log.files}:
        raise LiraError(f"{out} is one of the log's own files; give another --output")
    skipped: Counter[str] = Counter()
    known = msgs.typestore.types
    f = McapFile(out, compression)
    try:
        for m in log.raw():
            if m.msgtype in known:
                f.write(m.topic, m.msgtype, m.log_time, m.publish_time, m.data)
            else:
                skipped[m.topic] += 1
    finally:
        f.close()
    return f.messages, skipped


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
