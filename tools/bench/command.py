"""``lira-hw bench NAME``: benchmarks: bus, sim, learn, drivers, record, view, soak, calibration.

Each is a module of ``tools.bench`` (calibration: ``tools.calibration.bench``), imported only when chosen."""

from __future__ import annotations

import argparse
import importlib

from lira_hw.command_line import subcommands
from lira_hw.config import Config

BENCHES = {  # name: its module
    **{name: f"tools.bench.{name}" for name in ("bus", "sim", "learn", "drivers", "record", "view", "soak")},
    "calibration": "tools.calibration.bench",
}
JSON_FILE = ("calibration",)  # benches that may write their JSON to a file: --json [FILE]


SIMULATED = True  # runs on simulated time, on a bus of its own


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``bench NAME [its options]``: only the chosen benchmark's module is imported."""
    subcommands(parser, "bench", {name: f"benchmark: {name}" for name in BENCHES}, _prepare, metavar="NAME")


def _prepare(name: str, parser: argparse.ArgumentParser) -> None:
    """The options of benchmark ``name``: ``--json``, then its module's own."""
    if name in JSON_FILE:
        parser.add_argument(
            "--json", nargs="?", const="-", metavar="FILE", help="one JSON object to FILE (none: stdout)"
        )
    else:
        parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    importlib.import_module(BENCHES[name]).add_arguments(parser)


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the chosen benchmark."""
    return importlib.import_module(BENCHES[args.bench]).run(args, config)
