"""``lira-hw probe [PORT...]``: find and identify the robot's devices, for someone setting one up.

For each serial port it asks, in turn, an RPLiDAR (GET_INFO, GET_HEALTH at 115200/256000), a
rosserial firmware (request topics at 525000/500000/460800: the ROSbot ROS 1 firmware answers with
its topics) and a micro-ROS one (the ROS 2 firmware pings at 576000 by itself; the probe serves it
as an agent until it names its node and topics). Then it lists cameras (/dev/video*) and gamepads.
Nothing is moved: the lidar motor is left stopped and no wheel command is sent.
"""

from __future__ import annotations

import argparse
import glob
import grp
import os
import stat
import time
from dataclasses import dataclass, field

import serial

from drivers.rosbot import rosserial, xrce_framing
from drivers.rosbot.detect import BAUDS, MICROROS, ROSSERIAL
from drivers.rosbot.messages import deserialize, serialize
from drivers.rosbot.rosserial import ID_LOG, ID_TIME, REQUEST_TOPICS, TX_STOP
from drivers.rosbot.xrce import Agent
from drivers.rplidar.protocol import (
    CMD_GET_HEALTH,
    CMD_GET_INFO,
    CMD_STOP,
    TYPE_HEALTH,
    TYPE_INFO,
    find_descriptor,
    parse_health,
    parse_info,
    pwm_request,
    request,
)
from lira_hw.config import Config

LIDAR_BAUDS = (115200, 256000)
ROSSERIAL_BAUDS = (BAUDS[ROSSERIAL], 500000, 460800)  # the firmware's own first, then older builds'
MICROROS_BAUD = BAUDS[MICROROS]
MICROROS_SESSION_TIME = 10.0  # [s] once it pings: time for its session (a reset and a retry included)


@dataclass
class Finding:
    """What answered on one port."""

    port: str
    kind: str = "nothing"
    summary: str = "no answer"
    details: list[str] = field(default_factory=list)
    hint: str = ""


def _open(port: str, baud: int, dtr: bool | None = None) -> serial.Serial:
    ser = serial.Serial()
    ser.port, ser.baudrate, ser.timeout = port, baud, 0.02
    if dtr is not None:
        ser.dtr = dtr
    ser.open()
    return ser


def _answer(ser: serial.Serial, req: bytes, dtype: int, timeout: float) -> bytes | None:
    ser.write(request(CMD_STOP))
    time.sleep(0.01)
    ser.reset_input_buffer()
    ser.write(req)
    buf = bytearray()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        buf += ser.read(max(1, ser.in_waiting))
        found = find_descriptor(buf, dtype)
        if found and len(buf) >= found[1] + found[0].length:
            return bytes(buf[found[1] : found[1] + found[0].length])
    return None


def probe_rplidar(port: str, baud: int, timeout: float) -> Finding | None:
    """An RPLiDAR's model, firmware, serial number and health, or None if none answers."""
    with _open(port, baud, dtr=True) as ser:  # DTR high keeps an A1's motor still
        raw = _answer(ser, request(CMD_GET_INFO), TYPE_INFO, timeout)
        if raw is None:
            return None
        info = parse_info(raw)
        health = _answer(ser, request(CMD_GET_HEALTH), TYPE_HEALTH, timeout)
        status, code = parse_health(health) if health else ("no answer", 0)
        ser.write(pwm_request(0))
    f = Finding(
        port, "rplidar", f"RPLiDAR {info.model_name}, firmware {info.firmware_version}, health {status}"
    )
    f.details = [f"baud {baud}", f"hardware {info.hardware}", f"serial {info.serial}"]
    if status != "Good":
        f.details.append(f"error code {code:#06x}")
        f.hint = (
            "health is not Good: the driver resets it on start; if it stays, check power (use a powered hub)"
        )
    return f


def probe_rosserial(port: str, baud: int, timeout: float) -> Finding | None:
    """The topics a rosserial firmware announces (answering its time requests), or None."""
    parser, topics, logs = rosserial.FrameParser(), {}, []
    with _open(port, baud) as ser:
        ser.reset_input_buffer()
        ser.write(REQUEST_TOPICS)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for topic_id, payload in parser.feed(ser.read(max(1, ser.in_waiting))):
                if topic_id == ID_TIME:
                    t = time.time()
                    reply = {"data": {"secs": int(t), "nsecs": int(t % 1 * 1e9)}}
                    ser.write(rosserial.encode_frame(ID_TIME, serialize("std_msgs/Time", reply)))
                elif topic_id in (0, 1, 2, 3) and payload:
                    m = deserialize("rosserial_msgs/TopicInfo", payload)
                    topics[m["topic_name"]] = (
                        m["topic_id"],
                        m["message_type"],
                        "in" if topic_id in (0, 2) else "out",
                    )
                elif topic_id == ID_LOG:
                    logs.append(deserialize("rosserial_msgs/Log", payload)["msg"])
            if topics and "cmd_vel" in topics and time.monotonic() > deadline - timeout / 2:
                break
        ser.write(TX_STOP)
    if not parser.frames:
        return None
    rosbot = "cmd_vel" in topics and "pose" in topics
    f = Finding(port, "rosbot" if rosbot else ROSSERIAL)
    f.summary = ("ROSbot ROS 1 firmware (rosserial)" if rosbot else "a rosserial device") + f" at {baud} baud"
    pubs = ", ".join(f"{n} [{i}]" for n, (i, _, d) in sorted(topics.items()) if d == "in")
    subs = ", ".join(f"{n} [{i}]" for n, (i, _, d) in sorted(topics.items()) if d == "out")
    f.details = [*logs[:2], f"publishes: {pubs or '-'}", f"subscribes: {subs or '-'}"]
    if not topics:
        f.hint = (
            "rosserial frames but no topics: another program may hold the port, or the firmware is booting"
        )
    return f


def probe_microros(port: str, timeout: float, baud: int = MICROROS_BAUD) -> Finding | None:
    """The ROS 2 (micro-ROS) firmware pings for an agent by itself: be one until it names its node.

    The agent only answers (session, entities, time); it never publishes, so nothing moves. Once
    the probe lets go, the firmware's next in-session ping fails and it resets, ready for the driver.
    """
    parser, agent = xrce_framing.FrameParser(), Agent()
    with _open(port, baud) as ser:
        deadline = time.monotonic() + timeout
        heard = False
        while time.monotonic() < deadline and not agent.synced:
            for _, _, payload in parser.feed(ser.read(max(1, ser.in_waiting))):
                agent.handle(payload)
            for msg in agent.take():
                ser.write(xrce_framing.encode_frame(msg))
            if parser.frames and not heard:
                heard = True
                deadline = max(deadline, time.monotonic() + MICROROS_SESSION_TIME)
    if not parser.frames:
        return None
    node = agent.node_name
    f = Finding(port, MICROROS, f"ROSbot ROS 2 firmware (micro-ROS) at {baud} baud")
    if node is None:
        f.hint = "micro-ROS frames but no session yet: the board may be resetting; probe again"
        return f
    f.summary += f", node {node}"
    for direction, label in (("out", "publishes"), ("in", "subscribes")):
        names = sorted(t.removeprefix("rt/") for d, t, _, _ in agent.endpoints() if d == direction)
        f.details.append(f"{label}: {', '.join(names) or '-'}")
    return f


def identify(port: str, timeout: float, lidar_first: bool) -> Finding:
    """Ask ``port`` for each known device in turn."""
    unusable = _unusable(port)
    if unusable is not None:
        return unusable
    tries = [lambda b=b: probe_rplidar(port, b, timeout) for b in LIDAR_BAUDS]
    tries_base = [lambda b=b: probe_rosserial(port, b, timeout) for b in ROSSERIAL_BAUDS]
    tries_base.append(lambda: probe_microros(port, timeout))
    order = [*tries, *tries_base] if lidar_first else [*tries_base, *tries]
    for attempt in order:
        try:
            found = attempt()
        except (serial.SerialException, OSError, ValueError) as exc:
            return Finding(port, "error", f"cannot use the port: {exc}")
        if found is not None:
            return found
    return Finding(port, hint="nothing answered: wrong port or baud, or the device is off")


def _unusable(port: str) -> Finding | None:
    """What makes ``port`` no serial port this user can open (missing, not a terminal, no permission),
    found before anything is sent to it; None when it is one."""
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        return Finding(
            port, "missing", "no such device", hint="check the cable and the udev rules (ls -l /dev/tty*)"
        )
    except OSError as exc:
        return Finding(port, "error", f"cannot look at it: {exc.strerror}")
    if not stat.S_ISCHR(mode):
        what = (
            "a directory"
            if stat.S_ISDIR(mode)
            else "a regular file"
            if stat.S_ISREG(mode)
            else "not a device"
        )
        return Finding(port, "error", f"not a serial device: {what}")
    try:
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except PermissionError:
        gid = os.stat(port).st_gid
        try:
            group = grp.getgrgid(gid).gr_name
        except KeyError:
            group = str(gid)
        return Finding(
            port,
            "error",
            f"not readable and writable by this user (its group is {group}: join it, log in again)",
        )
    except OSError as exc:
        return Finding(port, "error", f"cannot open it: {exc.strerror}")
    try:
        if not os.isatty(fd):
            return Finding(port, "error", "not a serial device: a character device that is not a terminal")
    finally:
        os.close(fd)
    return None


def cameras() -> list[Finding]:
    """Every /dev/video* that delivers a frame."""
    import cv2

    out = []
    for path in sorted(glob.glob("/dev/video*")):
        cap = cv2.VideoCapture(path, cv2.CAP_V4L2)
        ok, frame = cap.read() if cap.isOpened() else (False, None)
        cap.release()
        if ok:
            out.append(Finding(path, "camera", f"camera {frame.shape[1]}x{frame.shape[0]}"))
    return out


def gamepads() -> list[Finding]:
    """Every joystick pygame sees, with the profile that fits its name and button count."""
    from drivers.gamepad.pygame_pad import pygame

    pygame.display.init()
    pygame.joystick.init()
    out = []
    for i in range(pygame.joystick.get_count()):
        js = pygame.joystick.Joystick(i)
        name, buttons = js.get_name(), js.get_numbuttons()
        profile = "f710-d" if "F710" in name and buttons >= 12 else "f710-x" if "F710" in name else "xbox"
        out.append(
            Finding(
                f"joystick {i}",
                "gamepad",
                f"{name}: {js.get_numaxes()} axes, {buttons} buttons",
                hint=f"gamepad.profile = {profile!r} (check with `lira-hw echo joy`)",
            )
        )
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Ports to probe (default: the configured ones and every USB serial port)."""
    parser.add_argument(
        "ports", nargs="*", metavar="PORT", help="serial ports (default: configured and USB ones)"
    )
    parser.add_argument("--timeout", type=float, default=0.5, help="seconds to wait for each answer")
    parser.add_argument("--no-cameras", action="store_true", help="skip /dev/video*")
    parser.add_argument("--no-gamepads", action="store_true", help="skip gamepads")


def run(args: argparse.Namespace, config: Config) -> int:
    """Probe and print a table; 0 when every asked port (or base and lidar) was identified."""
    from rich.console import Console
    from rich.markup import escape

    ports = list(args.ports)
    if not ports:
        ports = [config["base"]["port"], config["lidar"]["port"]]
        ports += sorted(glob.glob("/dev/ttyUSB*") + glob.glob("/dev/ttyACM*"))
    seen, unique = set(), []
    for p in ports:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    findings = [
        identify(p, args.timeout, lidar_first="LIDAR" in p.upper() or "USB" in p.upper()) for p in unique
    ]
    others = ([] if args.no_cameras else cameras()) + ([] if args.no_gamepads else gamepads())
    if not args.no_cameras and not any(f.kind == "camera" for f in others):
        others.append(
            Finding(
                "/dev/video*", "none", "no camera", hint="plug in the USB camera; camera.source selects it"
            )
        )
    if not args.no_gamepads and not any(f.kind == "gamepad" for f in others):
        others.append(
            Finding("gamepad", "none", "no gamepad", hint="plug in the receiver (F710: switch at D)")
        )
    console = Console(soft_wrap=True, highlight=False)
    good = {"rosbot", MICROROS, "rplidar", ROSSERIAL, "camera", "gamepad"}
    for f in findings + others:
        mark = "[green]ok[/]" if f.kind in good else "[yellow]--[/]"
        console.print(f"{mark} [bold]{escape(f.port)}[/]  {escape(f.summary)}")
        for line in f.details:
            console.print(f"     {escape(line)}")
        if f.hint:
            console.print(f"     [cyan]-> {escape(f.hint)}[/]")
    kinds = {f.kind for f in findings}
    if args.ports:
        return 0 if all(f.kind in ("rosbot", MICROROS, "rplidar", ROSSERIAL) for f in findings) else 1
    return 0 if "rplidar" in kinds and kinds & {"rosbot", MICROROS} else 1
