"""``lira-hw topics``: which topics are live, at what rate, how many were malformed; which devices are up.

Listens to every key of the robot for ``--duration`` seconds, decodes each sample with its topic's
type (so a malformed payload is counted, not shown), then prints a table, or one JSON object with
``--json``. Device presence comes from the drivers' liveliness tokens (a device the config enables
that holds no token is listed as down: unplugged, still connecting, or no driver node running);
the bus line says whether the bus is keyed, as whom, and who this process is linked to (by
certificate name on a TLS link).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import Counter
from typing import Any

import zenoh

from lira_hw import bus, keys, msgs, tls
from lira_hw.config import Config
from lira_hw.errors import ProtocolError
from lira_hw.interfaces import DEVICE_KINDS
from lira_hw.rates import TopicRates


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``topics [--duration S] [--json]``."""
    parser.add_argument("--duration", type=float, default=3.0, help="seconds to listen")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


class TopicCensus:
    """Counts every sample under the robot's keys: per topic received, malformed, and the rate."""

    def __init__(self, session: bus.Session, window: float) -> None:
        self.rates = TopicRates(window=window)
        self.malformed: Counter[str] = Counter()
        self._session = session
        self._lock = threading.Lock()
        session.subscribe_raw("**", self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        name = self._session.topic_of(sample.key_expr)
        spec = bus.TOPICS.get(name)
        try:
            if spec is None:
                raise ProtocolError(f"no topic {name!r}")
            msgs.decode(sample.payload.to_bytes(), spec.msgtype)
        except ProtocolError:
            with self._lock:
                self.malformed[name] += 1
            return
        self.rates.tick(name)

    def report(self, alive: set[str], expected: tuple[str, ...] = ()) -> dict[str, Any]:
        """``{"topics": {name: {type, rate_hz, messages, malformed}}, "devices": [...], "down": [...],
        "nodes": {role: [who]}, "bus": {keyed, certificate, peers}}``; "down" lists the devices of
        ``expected`` that are not alive."""
        with self._lock:  # the session counts what its codec refused (ROS 2 mode: no attachment, ...)
            malformed = dict(self.malformed + self._session.malformed)
        names = sorted(set(self.rates.topics()) | set(malformed))
        topics = {
            name: {
                "type": bus.TOPICS[name].msgtype if name in bus.TOPICS else None,
                "rate_hz": round(self.rates.rate(name), 2),
                "messages": self.rates.counts[name],
                "malformed": malformed.get(name, 0),
            }
            for name in names
        }
        return {
            "topics": topics,
            "devices": sorted(alive),
            "down": sorted(set(expected) - alive),
            "nodes": self._session.nodes(),
            "bus": bus_status(self._session),
        }


def bus_status(session: bus.Session) -> dict[str, Any]:
    """Whether the bus is keyed, this process's certificate name, and the peers it is linked to."""
    cfg = session.config["bus"]
    name = keys.identity(keys.read_certificate(cfg["tls_cert"])).name if cfg["tls_cert"] else None
    return {"keyed": tls.keyed(cfg), "certificate": name, "peers": session.peers()}


def run(args: argparse.Namespace, config: Config) -> int:
    """Listen for ``--duration`` seconds and print what was seen."""
    with bus.open_session(config, "lira_topics") as session:
        census = TopicCensus(session, window=args.duration)
        time.sleep(args.duration)
        report = census.report(session.alive(), tuple(k for k in DEVICE_KINDS if config[k]["enabled"]))
    if args.json:
        print(json.dumps(report))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"lira/{config['robot']['name']}: {args.duration:g} s")
    for column in ("topic", "type", "rate [Hz]", "messages", "malformed"):
        table.add_column(column, justify="right" if column not in ("topic", "type") else "left")
    for name, row in report["topics"].items():
        table.add_row(
            name, row["type"] or "?", f"{row['rate_hz']:.1f}", str(row["messages"]), str(row["malformed"])
        )
    console = Console()
    console.print(table)
    console.print("devices alive: " + (", ".join(report["devices"]) or "none"))
    if report["down"]:
        console.print("devices down: " + ", ".join(report["down"]))
    nodes = [f"{role} ({', '.join(who)})" for role, who in sorted(report["nodes"].items())]
    console.print("nodes: " + (", ".join(nodes) or "none"))
    state = report["bus"]
    keyed = f"keyed (mutual TLS, as {state['certificate']!r})" if state["keyed"] else "open (no TLS)"
    console.print(f"bus: {keyed}; linked to " + (", ".join(state["peers"]) or "nobody"))
    return 0
