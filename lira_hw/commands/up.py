"""``lira-hw up``: the driver node of a backend onto the bus, with a live status table until Ctrl-C.

A backend that registers a node (``--backend sim``: the simulator, which also publishes the clock)
runs that node instead. A backend's own options (the simulator's ``--world``, ``--seed``, ...) are
declared by that backend (its ``flags`` entry) and set its config keys.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from typing import Any

from lira_hw import bus
from lira_hw.backends import flags as backend_flags
from lira_hw.backends import names as backend_names
from lira_hw.backends import node_runner
from lira_hw.config import Config
from lira_hw.nodes.driver import TOPICS_OF, DriverNode
from lira_hw.nodes.liveness import Liveness

JOINS = True  # a simulating backend may --join the configured bus


def simulates(args: argparse.Namespace) -> bool:
    """A simulating backend runs on simulated time, on a bus of its own unless ``--join``."""
    flags = backend_flags().get(args.backend)
    return flags is not None and flags.simulated


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``up --backend NAME``, the options the backends declare (``--world`` for sim, ...) and ``--record``."""
    parser.add_argument("--backend", choices=backend_names(), default="hw", help="device backend")
    for flags in backend_flags().values():
        flags.add_arguments(parser)
    parser.add_argument(
        "--record",
        nargs="?",
        const="",
        metavar="FILE",
        help="also record every topic to MCAP (default file: record.dir/<robot>_<time>.mcap)",
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the driver node until Ctrl-C or SIGTERM."""
    flags = backend_flags().get(args.backend)
    if flags is not None:
        config = config.with_overrides(flags.overrides(args))
    runner = node_runner(args.backend)
    if runner is not None:  # a backend that is its own node (the simulator publishes the clock too)
        options = flags.node_options(args) if flags is not None else {}
        with contextlib.ExitStack() as stack:  # that node opens its own session: claim from another
            session = stack.enter_context(bus.open_session(config, "lira_up", owner=True))
            session.claim("driver")
            if args.record is not None:
                _start_recorder(stack, session, args.record)
            return int(runner(config, **options) or 0)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(bus.open_session(config, "lira_driver", owner=True))
        session.claim("driver")
        if args.record is not None:
            _start_recorder(stack, session, args.record)
        node = stack.enter_context(DriverNode(config, args.backend, session))
        stack.enter_context(Liveness(node))  # READY and watchdog pings when systemd runs the node
        try:
            _show_status(node)
        finally:
            node.stop()
    return 0


def _start_recorder(stack: contextlib.ExitStack, session: bus.Session, path: str) -> None:
    """Record every topic of ``session`` to ``path`` (the default file when empty) until ``stack`` closes."""
    from lira_hw.nodes.recorder import Recorder

    recorder = Recorder(session, path or None)
    stack.callback(lambda: print(f"recorded {', '.join(str(p) for p in recorder.files)}", file=sys.stderr))
    stack.enter_context(recorder)  # closed before the line above prints


def _show_status(node: DriverNode) -> None:
    """Live table of topic rates and device states on a terminal, a log line every 10 s otherwise."""
    if not sys.stdout.isatty():
        while True:
            time.sleep(10.0)
            print(
                f"driver ({node.backend}): {node.published.summary()}; {node.commands.summary()}", flush=True
            )
    from rich.live import Live

    with Live(_status_table(node), refresh_per_second=2, transient=True) as live:
        while True:
            time.sleep(0.5)
            live.update(_status_table(node))


def _status_table(node: DriverNode) -> Any:
    from rich.table import Table

    table = Table(
        title=f"lira-hw up --backend {node.backend}  (robot {node.session.robot})",
        caption=f"cmd_vel {node.commands.summary()}",
    )
    for column in ("device", "state", "opens", "failures", "topic", "rate [Hz]", "messages"):
        table.add_column(column, justify="right" if column in ("opens", "failures", "rate [Hz]") else "left")
    for kind, status in node.status.items():
        topics = [t for t in TOPICS_OF[kind] if node.published.counts[t]] or ["-"]
        state = status.state + (f" ({status.last_error})" if status.state == "down" else "")
        for i, topic in enumerate(topics):
            first = i == 0
            table.add_row(
                kind if first else "",
                state if first else "",
                str(status.opens) if first else "",
                str(status.failures) if first else "",
                topic,
                f"{node.published.rate(topic):.1f}" if topic != "-" else "",
                str(node.published.counts[topic]) if topic != "-" else "",
            )
    return table
