"""The ``lira-hw`` command: one subcommand per job, each in its own module, imported only when run.

A command module offers ``add_arguments(parser)`` and ``run(args, config) -> int``. ``--config`` and
``--set`` work on every command; SIGTERM is turned into ``KeyboardInterrupt`` so that every ``with``
block (zenoh sessions, devices) closes and the robot is left stopped. Every command runs its numeric
libraries on one thread (``lira_hw.threads``), set before numpy loads, so a run repeats bit for bit,
and hands its freed heap back to the OS every few seconds (``lira_hw.heap``), so a node that runs for
hours holds what it uses, not its busiest minute.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
from collections.abc import Callable
from types import FrameType

from lira_hw.threads import pin_numeric_threads

pin_numeric_threads()  # before lira_hw.config imports numpy: BLAS reads its thread count once, at load

from lira_hw import config as config_mod  # noqa: E402
from lira_hw import heap  # noqa: E402
from lira_hw.errors import LiraError  # noqa: E402

# name -> (module, one-line help). Modules are imported only for the command that runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("lira_hw.commands.up", "run the driver node: devices of a backend (hw, sim, mock) onto the bus"),
    "teach": ("lira_hw.nodes.teach", "run LIRA: decide and command the base at 5 Hz, ask the human"),
    "expert": ("tools.expert_training", "train one expert by demonstration in the simulator (Table I)"),
    "sim": ("tools.sim_teaching", "the simulated teaching session: experts, novice, log, summary and plot"),
    "record": ("lira_hw.nodes.recorder", "record bus topics to MCAP"),
    "replay": ("lira_hw.nodes.replayer", "republish an MCAP log onto the bus"),
    "view": ("lira_hw.nodes.view", "serve the bus live to Foxglove (WebSocket), LIRA's decisions included"),
    "log": ("tools.log_info", "inspect an MCAP log"),
    "relearn": ("tools.relearn", "rebuild policies offline from teaching logs"),
    "experiment": ("tools.experiment", "reproduce the paper's experiments in simulation"),
    "echo": ("lira_hw.nodes.inspect_echo", "print decoded messages of a topic"),
    "pub": ("lira_hw.nodes.inspect_pub", "publish velocity commands"),
    "topics": ("lira_hw.nodes.inspect_topics", "list live topics with rates and device presence"),
    "status": (
        "lira_hw.nodes.status",
        "the robot on one screen: devices, battery, link, who drives, bus keys",
    ),
    "probe": ("drivers.probe", "find and identify the robot's devices"),
    "bench": ("tools.bench", "benchmarks: bus, sim, learn, drivers, record, view, soak, calibration"),
    "keys": ("lira_hw.keys", "make the certificates of a keyed bus: a CA, robots, teachers, observers"),
    "config": ("lira_hw.cli", "print the effective config"),
}

# Commands that simulate (when the test holds), and whether they may --join the configured bus. They
# run on simulated time, on a bus of their own by default, so no hardware driver obeys them.
SIMULATED: dict[str, tuple[Callable[[argparse.Namespace], bool], bool]] = {
    "sim": (lambda args: True, True),
    "up": (lambda args: args.backend == "sim", True),
    "experiment": (lambda args: True, False),
    "bench": (lambda args: True, False),
    "expert": (lambda args: True, False),
}


# The arguments being parsed, for commands whose own options depend on a sub-choice (``bench NAME``).
current_argv: list[str] = []


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``lira-hw config`` takes no arguments of its own."""


def run(args: argparse.Namespace, config: config_mod.Config) -> int:
    """Print the effective config as TOML."""
    print(config.to_toml(), end="")
    return 0


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser, with the arguments of the command named in ``argv`` (only that one is imported)."""
    parser = argparse.ArgumentParser(prog="lira-hw", description=__doc__.splitlines()[0])
    _add_common(parser, "global_")
    common = argparse.ArgumentParser(add_help=False)
    _add_common(common, "")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Set it on the imported module, which is not this one when run as ``python -m lira_hw.cli``.
    importlib.import_module("lira_hw.cli").current_argv = list(argv)
    chosen = next((a for a in argv if a in COMMANDS), None)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, parents=[common])
        if name == chosen:
            importlib.import_module(module).add_arguments(p)
            if SIMULATED.get(name, (None, False))[1]:
                p.add_argument(
                    "--join", action="store_true", help="simulate on the configured bus, not one of its own"
                )
    return parser


def _add_common(parser: argparse.ArgumentParser, prefix: str) -> None:
    # Before and after the command: separate destinations, so the subparser's defaults never
    # overwrite what was given before the command name.
    parser.add_argument("--config", dest=f"{prefix}config", metavar="FILE", help="robot config (TOML)")
    parser.add_argument(
        "--set",
        dest=f"{prefix}set",
        metavar="SECTION.KEY=VALUE",
        action="append",
        default=[],
        help="override a config key (repeatable)",
    )
    parser.add_argument(
        "-v", "--verbose", dest=f"{prefix}verbose", action="count", default=0, help="more log output"
    )


def add_nested_common(parser: argparse.ArgumentParser) -> None:
    """``--config``, ``--set`` and ``-v`` on a command's own subcommand (``bench NAME``), so they work
    after its name too; ``main`` merges them with those given earlier."""
    _add_common(parser, "nested_")


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # TensorFlow's start-up chatter is not for users
    os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")  # fitting runs on the CPU; skip the CUDA probe
    argv = sys.argv[1:] if argv is None else argv
    signal.signal(signal.SIGTERM, _terminate)
    trimming = heap.trim_every()
    try:
        args = build_parser(argv).parse_args(argv)
        # given after a nested choice too (``bench NAME --set ...``): see ``add_nested_common``
        args.config = getattr(args, "nested_config", None) or args.config or args.global_config
        args.set = args.global_set + args.set + getattr(args, "nested_set", [])
        args.verbose += args.global_verbose + getattr(args, "nested_verbose", 0)
        logging.basicConfig(
            level=logging.WARNING - 10 * min(args.verbose, 2),
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        )
        config = config_mod.load(args.config, args.set)
        simulated = SIMULATED.get(args.command)
        if simulated is not None and simulated[0](args):
            from lira_hw.bus import isolate

            config, where = isolate(config, join=getattr(args, "join", False))
            print(f"lira-hw: {where}", file=sys.stderr)
        return int(importlib.import_module(COMMANDS[args.command][0]).run(args, config) or 0)
    except LiraError as exc:
        print(f"lira-hw: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        trimming.set()


if __name__ == "__main__":
    sys.exit(main())
