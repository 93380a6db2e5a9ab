"""``lira-hw bench NAME``: dispatch to ``tools.bench_NAME`` (bus, sim, learn, drivers, record, view, soak,
calibration)."""

from __future__ import annotations

import argparse
import importlib

from lira_hw import cli
from lira_hw.config import Config

BENCHES = ("bus", "sim", "learn", "drivers", "record", "view", "soak", "calibration")
JSON_FILE = ("calibration",)  # benches that may write their JSON to a file: --json [FILE]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``bench NAME [its options]``: only the chosen benchmark's module is imported."""
    sub = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    argv = cli.current_argv
    chosen = next((a for a in argv if a in BENCHES), None)
    for name in BENCHES:
        p = sub.add_parser(name, help=f"benchmark: {name}")
        cli.add_nested_common(p)
        if name in JSON_FILE:
            p.add_argument(
                "--json", nargs="?", const="-", metavar="FILE", help="one JSON object to FILE (none: stdout)"
            )
        else:
            p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
        if name == chosen:
            importlib.import_module(f"tools.bench_{name}").add_arguments(p)


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the chosen benchmark."""
    return importlib.import_module(f"tools.bench_{args.bench}").run(args, config)
