"""The ``sim`` backend's own options of ``lira-hw up``: world, seed, pacing, window, who teaches.

Registered as the backend's ``flags`` entry (lira_hw.backends.Flags), so the driver node's command
line offers them without knowing them; each flag given sets its ``sim.*`` key.
"""

from __future__ import annotations

import argparse
from typing import Any

from lira_hw.backends import Flags


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--world``, ``--seed``, ``--lockstep``/``--realtime``, ``--gui`` and ``--gamepad``."""
    parser.add_argument("--world", help="sim: world name (sim.world)")
    parser.add_argument("--seed", type=int, help="sim: world seed (sim.seed)")
    step = parser.add_mutually_exclusive_group()
    step.add_argument("--lockstep", dest="lockstep", action="store_true", default=None, help="sim: lockstep")
    step.add_argument("--realtime", dest="lockstep", action="store_false", help="sim: follow the wall clock")
    parser.add_argument("--gui", action="store_true", default=None, help="sim: show the PyBullet window")
    parser.add_argument(
        "--gamepad", choices=("teacher", "hw"), default="teacher", help="sim: scripted teacher or a real pad"
    )


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``sim.*`` config keys the flags given on the command line set."""
    flags = {
        "sim.world": args.world,
        "sim.seed": args.seed,
        "sim.lockstep": args.lockstep,
        "sim.gui": args.gui,
    }
    return {key: value for key, value in flags.items() if value is not None}


def node_options(args: argparse.Namespace) -> dict[str, Any]:
    """The simulator node's keyword options: who holds the gamepad."""
    return {"gamepad": args.gamepad}


FLAGS = Flags(add_arguments, overrides, node_options, simulated=True)
