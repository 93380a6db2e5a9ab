"""``lira-hw status``: the robot on one screen, read off the bus: devices, battery, link, who drives, keys.

It listens for ``--duration`` seconds (``lira-hw topics``' census of every key of the robot) and
puts together: each device's presence and the rates of its topics, the battery voltage, the link
(who this process is linked to, how fresh the robot's messages are), who commands the base (the
teach node's decisions, or a bare ``cmd_vel`` publisher, or nobody), the claimed nodes, and whether the
bus is keyed (``lira-hw topics``' bus line: mutual TLS, and as whom).
``--watch`` keeps the screen up to date until Ctrl-C; ``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from typing import Any

from lira_hw import bus
from lira_hw.commands.topics import TopicCensus, bus_status
from lira_hw.config import Config
from lira_hw.nodes.driver import TOPICS_OF


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``status [--duration S] [--watch] [--json]``."""
    parser.add_argument("--duration", type=float, default=2.0, help="seconds to listen before showing")
    parser.add_argument("--watch", action="store_true", help="keep showing, refreshed, until Ctrl-C")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


class RobotStatus:
    """Listens to one robot's bus and reports its state; ``report()`` whenever asked."""

    def __init__(self, session: bus.Session, window: float) -> None:
        self.session = session
        self.census = TopicCensus(session, window=window)
        self.battery = session.latest("battery")
        self.decision = session.latest("decision")

    def report(self) -> dict[str, Any]:
        """``{"robot", "devices", "nodes", "battery", "link", "commander", "bus"}`` as plain values."""
        alive = self.session.alive()
        nodes = self.session.nodes()
        if "recorder" in alive:  # a recorder says it is there, without a claim
            nodes["recorder"] = [""]
        rates = self.census.rates
        devices = {
            kind: {
                "state": "up" if kind in alive else "down",
                "rates_hz": {t: round(rates.rate(t), 1) for t in topics if rates.counts[t]},
            }
            for kind, topics in TOPICS_OF.items()
        }
        return {
            "robot": self.session.robot,
            "devices": devices,
            "nodes": nodes,
            "battery": self._battery(),
            "link": self._link(),
            "commander": self._commander(nodes),
            "bus": bus_status(self.session),
        }

    def _battery(self) -> dict[str, Any] | None:
        value = self.battery.get()
        if value is None:
            return None
        msg, _ = value
        percent = None if math.isnan(msg.percentage) else round(100 * msg.percentage)
        return {
            "voltage": round(float(msg.voltage), 2),
            "percent": percent,
            "age_s": round(self.battery.age(), 1),
        }

    def _link(self) -> dict[str, Any]:
        ages = [a for t in self.census.rates.topics() if (a := self.census.rates.age(t)) is not None]
        return {
            "newest_message_age_s": round(min(ages), 2) if ages else None,
            "malformed": sum(self.census.malformed.values()),
        }

    def _commander(self, nodes: dict[str, list[str]]) -> dict[str, Any]:
        cmd_hz = round(self.census.rates.rate("cmd_vel"), 1)
        value = self.decision.get()
        fresh = value is not None and self.decision.age() < 2.0
        if fresh:
            msg = value[0]
            return {
                "who": "teach node",
                "strategy": msg.strategy,
                "acting": msg.source or "nobody (stale sensors: zero)",
                "cmd_vel_hz": cmd_hz,
            }
        if cmd_hz > 0:
            who = "an unnamed cmd_vel publisher (lira-hw pub, a teleop)"
            return {"who": who, "strategy": None, "acting": None, "cmd_vel_hz": cmd_hz}
        idle = "nobody (the teach node is up but silent)" if "teach" in nodes else "nobody"
        return {"who": idle, "strategy": None, "acting": None, "cmd_vel_hz": 0.0}


def run(args: argparse.Namespace, config: Config) -> int:
    """Listen, then show the robot's status (once, or refreshed with ``--watch``)."""
    with bus.open_session(config) as session:
        status = RobotStatus(session, window=args.duration)
        time.sleep(args.duration)
        if args.json:
            print(json.dumps(status.report()))
            return 0
        from rich.console import Console
        from rich.live import Live

        console = Console()
        if not args.watch:
            console.print(render(status.report()))
            return 0
        live = Live(render(status.report()), console=console, refresh_per_second=1)
        with live, contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(1.0)
                live.update(render(status.report()))
    return 0


def render(report: dict[str, Any]) -> Any:
    """The report as one rich renderable: a device table and a few lines under it."""
    from rich.console import Group
    from rich.table import Table

    table = Table(title=f"lira/{report['robot']}")
    for column in ("device", "state", "topic", "rate [Hz]"):
        table.add_column(column, justify="right" if column == "rate [Hz]" else "left")
    for kind, device in report["devices"].items():
        state = "[green]up[/]" if device["state"] == "up" else "[red]down[/]"
        rows = list(device["rates_hz"].items()) or [("-", None)]
        for i, (topic, hz) in enumerate(rows):
            table.add_row(
                kind if i == 0 else "", state if i == 0 else "", topic, "" if hz is None else f"{hz:.1f}"
            )
    battery = report["battery"]
    link, cmd, state = report["link"], report["commander"], report["bus"]
    lines = [
        "battery: "
        + (
            "no reading"
            if battery is None
            else f"{battery['voltage']:.2f} V"
            + (f" ({battery['percent']} %)" if battery["percent"] is not None else "")
            + f", {battery['age_s']:.1f} s ago"
        ),
        "link: linked to "
        + (", ".join(state["peers"]) or "nobody")
        + "; newest message "
        + ("none" if link["newest_message_age_s"] is None else f"{link['newest_message_age_s']:.2f} s ago")
        + (f"; {link['malformed']} malformed" if link["malformed"] else ""),
        f"base commanded by: {cmd['who']}"
        + (f" ({cmd['strategy']}, acting: {cmd['acting']})" if cmd["strategy"] else "")
        + (f", cmd_vel {cmd['cmd_vel_hz']:.1f} Hz" if cmd["cmd_vel_hz"] else ""),
        "bus: " + (f"keyed (mutual TLS, as {state['certificate']!r})" if state["keyed"] else "open (no TLS)"),
        "nodes: " + (", ".join(_node(role, who) for role, who in report["nodes"].items()) or "none"),
    ]
    return Group(table, *lines)


def _node(role: str, who: list[str]) -> str:
    named = [w for w in who if w]
    return f"{role} ({', '.join(named)})" if named else role
