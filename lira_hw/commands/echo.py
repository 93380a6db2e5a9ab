"""``lira-hw echo TOPIC``: print the decoded messages of a topic, like ``ros2 topic echo``.

``--json`` prints one JSON object a line with the ROS field names (every array in full); without it a
short readable line a message, with large arrays summarised. Malformed messages are dropped and
counted by the session, and the count is reported at the end.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
from typing import Any

import numpy as np

from lira_hw import bus, msgs
from lira_hw.config import Config

SHORT_ARRAY = 8  # arrays up to this long are printed in full in the readable form


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``echo TOPIC [--count N] [--json] [--timeout S]``."""
    parser.add_argument("topic", choices=sorted(bus.TOPICS), metavar="TOPIC", help="topic name, e.g. scan")
    parser.add_argument("--count", type=int, default=0, help="stop after N messages (default: never)")
    parser.add_argument("--json", action="store_true", help="one JSON object a line, ROS field names")
    parser.add_argument(
        "--timeout", type=float, default=None, help="give up (exit 1) when nothing came for S seconds"
    )


def summarise(value: Any) -> str:
    """A message as one readable line: nested fields in braces, stamps in seconds, big arrays summarised."""
    if hasattr(value, "__msgtype__"):
        if value.__msgtype__ == "builtin_interfaces/msg/Time":
            return f"{msgs.seconds(value):.6f}"
        fields = (name for name in value.__dataclass_fields__ if not name.startswith("__"))
        return "{" + ", ".join(f"{name}={summarise(getattr(value, name))}" for name in fields) + "}"
    if isinstance(value, np.ndarray | list | tuple):
        return _summarise_array(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    return repr(value) if isinstance(value, str) else str(value)


def _summarise_array(value: np.ndarray | list | tuple) -> str:
    if len(value) <= SHORT_ARRAY:
        items = value.tolist() if isinstance(value, np.ndarray) else value
        return "[" + ", ".join(summarise(v) for v in items) + "]"
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiub":
        return f"[{len(value)} items: {summarise(value[0])}, ...]"
    finite = arr[np.isfinite(arr)] if arr.dtype.kind == "f" else arr
    parts = [f"min {finite.min():.4g} max {finite.max():.4g} mean {finite.mean():.4g}"] if finite.size else []
    if finite.size != arr.size:
        parts.append(f"{arr.size - finite.size} non-finite")
    return f"[{arr.size} x {arr.dtype}: {', '.join(parts)}]"


def run(args: argparse.Namespace, config: Config) -> int:
    """Print messages until ``--count`` were printed, ``--timeout`` passed without one, or Ctrl-C."""
    received: queue.Queue[Any] = queue.Queue()
    printed = 0
    with bus.open_session(config, "lira_echo") as session:
        session.subscribe(args.topic, received.put)
        try:
            while not args.count or printed < args.count:
                try:
                    msg = received.get(timeout=args.timeout)
                except queue.Empty:
                    print(f"lira-hw echo: no {args.topic} message in {args.timeout} s", file=sys.stderr)
                    return 1
                line = json.dumps(msgs.to_plain(msg)) if args.json else summarise(msg)
                print(line, flush=True)
                printed += 1
        finally:
            dropped = session.malformed[args.topic]
            if dropped:
                print(f"lira-hw echo: dropped {dropped} malformed {args.topic} messages", file=sys.stderr)
    return 0
