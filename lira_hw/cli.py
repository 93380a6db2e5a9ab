"""The ``lira-hw`` command: one subcommand per job, each in its own module, imported only when run.

Commands are found through the entry-point group ``lira_hw.commands`` (``name = "module"``), as
backends are: this package registers its own in pyproject.toml, and another package adds commands
with entries of its own. A command module offers ``add_arguments(parser)`` and ``run(args, config)
-> int``; one that always simulates says ``SIMULATED = True``, one that may offers ``simulates(args)
-> bool`` (it then runs on a bus of its own), and ``JOINS = True`` when it may ``--join`` the
configured bus. ``--config`` and ``--set`` work before and after every command and subcommand name
(``lira_hw.command_line``). SIGTERM is turned into ``KeyboardInterrupt`` so that every ``with``
block (zenoh sessions, devices) closes and the robot is left stopped. Every command runs its numeric
libraries on one thread (``lira_hw.threads``), set before numpy loads, so a run repeats bit for bit,
and hands its freed heap back to the OS every few seconds (``lira_hw.heap``), so a node that runs for
hours holds what it uses, not its busiest minute. TensorFlow and PyBullet load without their
start-up noise on stderr unless ``-v`` (``prepare_libraries``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import os
import re
import signal
import sys
from importlib.metadata import entry_points
from pathlib import Path
from types import FrameType

from lira_hw.threads import pin_numeric_threads

pin_numeric_threads()  # before lira_hw.config imports numpy: BLAS reads its thread count once, at load

from lira_hw import config as config_mod  # noqa: E402
from lira_hw import heap, library_noise  # noqa: E402
from lira_hw.command_line import add_common, merge_common, subcommands  # noqa: E402
from lira_hw.errors import LiraError  # noqa: E402

ENTRY_POINT_GROUP = "lira_hw.commands"  # name = "module": a command, registered by its owner


def commands() -> dict[str, str]:
    """Every registered command's module by name (``lira-hw --help`` lists them in this order)."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def help_line(module: str) -> str:
    r"""A command's one-line help: the first line of its module's docstring, read without importing it
    (so ``lira-hw --help`` needs no optional dependency), less a leading ``\`\`lira-hw NAME\`\`: ``."""
    spec = importlib.util.find_spec(module)
    source = Path(spec.origin).read_text() if spec and spec.origin else ""
    match = re.search(r'^"""(.*)$', source, re.MULTILINE)
    first = match.group(1).removesuffix('"""') if match else ""
    return re.sub(r"^``lira-hw [^`]*``: ", "", first).replace("``", "").rstrip(".")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every registered command; only the chosen command's module is imported."""
    parser = argparse.ArgumentParser(prog="lira-hw", description=__doc__.splitlines()[0])
    add_common(parser, "global_")
    registered = commands()
    if not registered:
        raise LiraError("no command is registered: reinstall lira-hw (pip install -e .)")

    def prepare(name: str, sub: argparse.ArgumentParser) -> None:
        module = importlib.import_module(registered[name])
        module.add_arguments(sub)
        if getattr(module, "JOINS", False):
            sub.add_argument(
                "--join", action="store_true", help="simulate on the configured bus, not one of its own"
            )

    helps = {name: help_line(module) for name, module in registered.items()}
    subcommands(parser, "command", helps, prepare, prefix="")
    return parser


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def prepare_libraries(verbose: int) -> None:
    """How TensorFlow and PyBullet load, here and in worker processes: TensorFlow on the CPU and
    without its info and warnings, both without their start-up noise (``lira_hw.library_noise``);
    their errors still show. ``-v`` shows all of it."""
    os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")  # fitting runs on the CPU
    if verbose:
        os.environ.setdefault(library_noise.SHOW, "1")
    else:
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    argv = sys.argv[1:] if argv is None else argv
    signal.signal(signal.SIGTERM, _terminate)
    trimming = heap.trim_every()
    try:
        args = merge_common(build_parser().parse_args(argv))
        prepare_libraries(args.verbose)
        logging.basicConfig(
            level=logging.WARNING - 10 * min(args.verbose, 2),
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        )
        config = config_mod.load(args.config, args.set)
        module = importlib.import_module(commands()[args.command])
        simulates = getattr(module, "simulates", None)
        if getattr(module, "SIMULATED", False) or (simulates is not None and simulates(args)):
            from lira_hw.bus import isolate

            config, where = isolate(config, join=getattr(args, "join", False))
            print(f"lira-hw: {where}", file=sys.stderr)
        return int(module.run(args, config) or 0)
    except LiraError as exc:
        print(f"lira-hw: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        trimming.set()


if __name__ == "__main__":
    sys.exit(main())
