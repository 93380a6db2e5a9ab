"""``lira-hw bench sim``: how much faster than real time the simulator runs, in-process and over the bus.

In-process: the devices are read and the teacher drives, tick after tick, as a demonstration
collector would. Lockstep: a ``SimNode`` in a thread with its own zenoh session, answered on each
``clock`` by a trivial controller in another session, as the teach node would. ``--course`` also lets
the teacher drive the whole course in-process and reports its distance to the centre line.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.interfaces import Twist
from sim.devices import SimBase, SimCamera, SimLidar
from sim.drive import drive
from sim.gamepad import TeacherGamepad
from sim.node import SimNode
from sim.physics import SimWorld
from sim.planner import Planner, PlannerParams
from sim.world import WorldSpec


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ticks``, ``--world``, ``--course`` (``--json`` comes from ``lira-hw bench``)."""
    parser.add_argument("--ticks", type=int, default=500, help="control ticks per measurement")
    parser.add_argument("--world", help="world to run in (default: sim.world)")
    parser.add_argument("--course", action="store_true", help="also let the teacher drive the whole course")
    parser.add_argument("--plot", metavar="PNG", help="with --course: plot the course and the teacher's path")


def bench_inprocess(config: Config, ticks: int) -> dict[str, float]:
    """Ticks per second with every device read and the teacher driving, no bus."""
    world = SimWorld.from_config(config)
    with (
        SimBase.from_config(config, world=world) as base,
        SimLidar(world) as lidar,
        SimCamera(world) as camera,
        TeacherGamepad.from_config(config, world=world) as pad,
    ):
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(ticks):
            lidar.read(), camera.read(), base.odometry(), pad.read()
            action = pad.planner.desired_action(world.ground_truth())
            base.drive(action.linear, action.angular)
            world.step()
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    world.close()
    return {
        "ticks_per_second": ticks / wall,
        "realtime_factor": ticks * world.period / wall,
        "realtime_factor_cpu": ticks * world.period / cpu,
    }


def bench_lockstep(config: Config, ticks: int) -> dict[str, float]:
    """Ticks per second of a lockstep ``SimNode`` answered on every clock by a trivial controller.

    The controller answers with a command and a decision, as a teach node does, so the node waits
    for both each tick (and never for a decision that will not come).
    """
    config = config.with_overrides({"sim.lockstep": True})
    node = SimNode(config, gamepad="teacher")
    clocks: list[float] = []
    with bus.open_session(config) as session:
        cmd, decision = session.publisher("cmd_vel"), session.publisher("decision")
        forward = msgs.twist_to_msg(Twist(0.1, 0.2))

        def answer(msg: Any) -> None:  # as a teach node does: the tick's command, then its decision
            clocks.append(time.perf_counter())
            cmd.put(forward)
            decision.put(msgs.decision_msg(msgs.seconds(msg.clock), source="bench", linear=0.1, angular=0.2))

        session.subscribe("clock", answer)
        cpu = time.process_time()
        thread = node.start(max_ticks=ticks)
        thread.join()
        cpu = time.process_time() - cpu
    if len(clocks) < 2:
        raise RuntimeError("the sim node published no clock")
    wall = clocks[-1] - clocks[0]
    done = len(clocks) - 1
    return {
        "ticks_per_second": done / wall,
        "realtime_factor": done * node.world.period / wall,
        "realtime_factor_cpu": done * node.world.period / cpu,
        "timeouts": float(node.timeouts),
    }


def run(args: argparse.Namespace, config: Config) -> int:
    """Measure and print (a table, or one JSON object with ``--json``)."""
    if args.world:
        config = config.with_overrides({"sim.world": args.world})
    result: dict[str, Any] = {
        "world": config["sim"]["world"],
        "seed": config["sim"]["seed"],
        "ticks": args.ticks,
    }
    inproc = bench_inprocess(config, args.ticks)
    lock = bench_lockstep(config, args.ticks)
    result |= {
        "realtime_factor_inprocess": inproc["realtime_factor"],
        "ticks_per_second_inprocess": inproc["ticks_per_second"],
        "realtime_factor_inprocess_cpu": inproc["realtime_factor_cpu"],
        "realtime_factor_lockstep": lock["realtime_factor"],
        "realtime_factor_lockstep_cpu": lock["realtime_factor_cpu"],
        "ticks_per_second_lockstep": lock["ticks_per_second"],
        "lockstep_timeouts": int(lock["timeouts"]),
    }
    if args.course:
        world = SimWorld.from_config(config)
        path: list[tuple[float, float]] = []
        with world:
            planner = Planner(world.spec, PlannerParams.from_config(config), world.robot)
            course = drive(world, planner, on_tick=lambda truth, *_: path.append((truth.x, truth.y)))
        if args.plot:
            plot_course(world.spec, path, args.plot, f"teacher: RMS {course.rms_distance:.2f} m to the line")
        result |= {
            "course_length": world.spec.length,
            "course_done": course.done,
            "course_collisions": course.collisions,
            "course_rms_distance": course.rms_distance,
            "course_min_clearance": course.min_clearance,
            "course_sim_time": course.sim_time,
            "course_wall_time": course.wall_time,
        }
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"sim: {result['world']} seed {result['seed']}, {result['ticks']} ticks")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for key, value in result.items():
        if key in ("world", "seed", "ticks"):
            continue
        table.add_row(key, f"{value:.3f}" if isinstance(value, float) else str(value))
    Console().print(table)


def plot_course(spec: WorldSpec, path: list[tuple[float, float]], out: str, title: str) -> None:
    """A PNG of the world from above: centre line, obstacles, walls and the driven path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    line = np.array(spec.centre)
    fig, ax = plt.subplots(figsize=(14, 5))
    ax.plot(line[:, 0], line[:, 1], "k-" if spec.painted else "k:", lw=2, label="centre line")
    for o in spec.obstacles:
        ax.add_patch(plt.Circle((o.x, o.y), o.radius, color="tab:red"))
    for w in spec.walls:
        c, s = np.cos(w.yaw) * w.length / 2, np.sin(w.yaw) * w.length / 2
        ax.plot([w.x - c, w.x + c], [w.y - s, w.y + s], color="0.4", lw=2)
    if path:
        xy = np.array(path)
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=1, label="driven")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{spec.name} seed {spec.seed}: {title}")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
