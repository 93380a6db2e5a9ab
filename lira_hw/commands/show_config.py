"""``lira-hw config``: print the effective config."""

from __future__ import annotations

import argparse

from lira_hw.config import Config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``lira-hw config`` takes no arguments of its own."""


def run(args: argparse.Namespace, config: Config) -> int:
    """Print the effective config as TOML."""
    print(config.to_toml(), end="")
    return 0
