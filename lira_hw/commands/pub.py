"""``lira-hw pub``: drive the robot from a terminal; always ends with a zero twist.

``lira-hw pub cmd_vel --linear 0.1 --angular 0.5 --rate 10 --duration 2`` sends the command at the
rate (faster than the base's ``cmd_timeout``, or the base stops itself) and a zero twist at the end,
also on Ctrl-C. ``lira-hw pub leds --on`` switches the query light.
"""

from __future__ import annotations

import argparse
import time

from lira_hw import bus, msgs, tls
from lira_hw.config import Config
from lira_hw.errors import LiraError
from lira_hw.interfaces import Twist
from lira_hw.timing import wait_until

MATCH_WAIT = 2.0  # how long to wait for a subscriber before sending anyway [s]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``pub cmd_vel --linear X --angular Z [--rate HZ] [--duration S]`` or ``pub leds [--on]``."""
    parser.add_argument("topic", choices=("cmd_vel", "leds"), help="what to publish")
    parser.add_argument("--linear", type=float, default=0.0, help="cmd_vel: linear x [m/s]")
    parser.add_argument("--angular", type=float, default=0.0, help="cmd_vel: angular z [rad/s]")
    parser.add_argument("--on", action="store_true", help="leds: light on (default off)")
    parser.add_argument("--rate", type=float, default=10.0, help="messages per second")
    parser.add_argument(
        "--duration", type=float, default=None, help="seconds to publish (default: until Ctrl-C)"
    )


def wait_for_subscriber(publisher: bus.Publisher, timeout: float) -> bool:
    """True once someone listens to ``publisher`` (early puts reach nobody), False after ``timeout``."""
    return wait_until(lambda: publisher.matched, timeout)


def run(args: argparse.Namespace, config: Config) -> int:
    """Publish at ``--rate`` for ``--duration`` (or until Ctrl-C), then a zero twist for ``cmd_vel``."""
    if args.rate <= 0:
        raise LiraError(f"--rate must be > 0, got {args.rate}")
    msg = (
        msgs.twist_to_msg(Twist(args.linear, args.angular))
        if args.topic == "cmd_vel"
        else msgs.bool_msg(args.on)
    )
    tls.may_command(config["bus"])
    with bus.open_session(config, "lira_pub") as session:
        publisher = session.publisher(args.topic)
        if not wait_for_subscriber(publisher, MATCH_WAIT):
            print(f"lira-hw pub: nobody subscribes to {args.topic} yet; sending anyway")
        start = time.monotonic()
        try:
            while args.duration is None or time.monotonic() - start < args.duration:
                publisher.put(msg)
                time.sleep(max(0.0, start + publisher.sent / args.rate - time.monotonic()))
        finally:
            if args.topic == "cmd_vel":
                publisher.put(msgs.twist_to_msg(Twist()))
    return 0
