"""``python -m drivers.emulators``: an emulated ROSbot base and RPLiDAR on ptys, until Ctrl-C.

Try the real drivers without a robot, e.g. ``lira-hw probe`` or ``lira-hw up --backend hw`` with
the ports it prints. The lidar and the base share one synthetic room, so driving changes the scan.
The command line it prints puts that driver node on a bus of its own (a free loopback port, robot
``emulated``), never on the bus of a robot this machine may be part of.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import tempfile
import threading
from pathlib import Path

from drivers.emulators.microros_firmware import MicroRosFirmware
from drivers.emulators.rosbot_firmware import RosbotFirmware
from drivers.emulators.rplidar_device import MODELS, RPLidarEmulator
from drivers.emulators.sources import SyntheticRoom
from drivers.rosbot.detect import FIRMWARES, MICROROS, ROSSERIAL
from lira_hw.bus import free_port


def main(argv: list[str] | None = None) -> int:
    """Serve both emulators behind stable links in ``--dir``."""
    parser = argparse.ArgumentParser(prog="python -m drivers.emulators", description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "lira-emulators")
    parser.add_argument("--lidar-model", choices=sorted(MODELS), default="a2")
    parser.add_argument("--garbage", type=float, default=0.0, help="chance of junk in each lidar write")
    parser.add_argument(
        "--firmware",
        choices=FIRMWARES,
        default=ROSSERIAL,
        help="the base's firmware: ROS 1 (rosserial) or ROS 2 (micro-ROS, as ROSbot 2R / 2 PRO ship)",
    )
    args = parser.parse_args(argv)
    args.dir.mkdir(parents=True, exist_ok=True)
    room = SyntheticRoom()
    base_link, lidar_link = args.dir / "ttyROSBOT", args.dir / "ttyRPLIDAR"
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    firmware = MicroRosFirmware if args.firmware == MICROROS else RosbotFirmware
    with (
        firmware(room, link=base_link),
        RPLidarEmulator(room, model=args.lidar_model, garbage=args.garbage, link=lidar_link),
    ):
        lidar = f"RPLiDAR {args.lidar_model.upper()} on {lidar_link}"
        print(f"ROSbot {args.firmware} firmware on {base_link}, {lidar}")
        print(f"try: lira-hw probe {base_link} {lidar_link}")
        own_bus = f"--set bus.port={free_port()} --set robot.name=emulated"  # never a real robot's bus
        print(f"     lira-hw --set base.port={base_link} --set lidar.port={lidar_link} {own_bus} \\")
        print(
            "         up --backend hw    # a bus of its own: give teach, echo and pub the same --set",
            flush=True,
        )
        with contextlib.suppress(KeyboardInterrupt):
            done.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
