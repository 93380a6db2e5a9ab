"""What every ``lira-hw`` command line shares: ``--config``, ``--set`` and ``-v`` before and after each
command name (and a subcommand's: ``bench NAME``, ``log info``, ``keys issue``), and subcommands whose
own arguments are added only once one is chosen, so that only the chosen module is imported.

A command module offers ``add_arguments(parser)`` and ``run(args, config) -> int``; one with
subcommands calls ``subcommands`` in its ``add_arguments``. ``merge_common`` folds the copies of the
common options into ``args.config``, ``args.set`` and ``args.verbose``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from typing import Any

# Before the command, after it, after its subcommand: separate destinations, so a subparser's
# defaults never overwrite what was given before its name.
PREFIXES = ("global_", "", "nested_")

Prepare = Callable[[str, argparse.ArgumentParser], None]


def add_common(parser: argparse.ArgumentParser, prefix: str) -> None:
    """``--config FILE``, ``--set SECTION.KEY=VALUE`` (repeatable) and ``-v``, into ``PREFIX<name>``."""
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


class _LazySubcommands(argparse._SubParsersAction):
    """Subparsers that get their own arguments (``prepare(name, parser)``) only when chosen."""

    def __init__(self, *args: Any, prepare: Prepare, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._prepare = prepare

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, *rest: Any
    ) -> None:
        chosen = self._name_parser_map.get(values[0])
        if chosen is not None:
            self._prepare(values[0], chosen)
        super().__call__(parser, namespace, values, *rest)


def subcommands(
    parser: argparse.ArgumentParser,
    dest: str,
    helps: Mapping[str, str],
    prepare: Prepare,
    *,
    metavar: str = "COMMAND",
    prefix: str = "nested_",
) -> None:
    """One subparser per name in ``helps``, each taking the common options; ``prepare`` adds the
    arguments of the one chosen (``prefix`` "" for the commands themselves, "nested_" below them)."""
    sub = parser.add_subparsers(
        dest=dest, metavar=metavar, required=True, action=_LazySubcommands, prepare=prepare
    )
    for name, help_text in helps.items():
        add_common(sub.add_parser(name, help=help_text, description=help_text), prefix)


def merge_common(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with one ``config`` (the last given wins), ``set`` (in the order given) and ``verbose``."""
    configs = [getattr(args, f"{p}config", None) for p in PREFIXES]
    args.config = next((c for c in reversed(configs) if c), None)
    args.set = [item for p in PREFIXES for item in getattr(args, f"{p}set", [])]
    args.verbose = sum(getattr(args, f"{p}verbose", 0) for p in PREFIXES)
    return args
