"""One world per simulated robot: sim devices opened through the registry share it (reference-counted),
and a driver node on the sim backend publishes what the simulator's own node publishes."""

from __future__ import annotations

import math
import threading

import numpy as np
from conftest import wait_for

from lira_hw import backends, bus, msgs
from lira_hw.interfaces import Twist
from lira_hw.nodes.driver import DriverNode
from sim.node import SimNode

PERIOD = 0.2  # teach.rate 5 Hz: the control period of the world
COMMANDS = [Twist(0.2, math.sin(0.7 * k)) for k in range(12)]


def test_registry_devices_share_one_reference_counted_world(bus_config) -> None:
    config = bus_config.with_overrides({"sim.world": "forest", "sim.length": 10.0})
    devices = [backends.open_device("sim", kind, config) for kind in ("base", "lidar", "camera", "gamepad")]
    worlds = {id(d.world) for d in devices}
    assert len(worlds) == 1
    world = devices[0].world
    base = devices[0]
    base.drive(0.2, 0.0)
    assert wait_for(lambda: world.clock() >= PERIOD)  # lockstep: the command was one tick
    assert devices[1].read(1.0).stamp == world.clock()
    for device in devices[:-1]:
        device.close()
    assert not world.closed  # the gamepad still holds it
    devices[-1].close()
    assert world.closed


def _collect(session: bus.Session) -> dict[float, np.ndarray]:
    scans: dict[float, np.ndarray] = {}
    lock = threading.Lock()

    def on_scan(msg) -> None:
        with lock:
            scans.setdefault(round(msgs.seconds(msg.header.stamp), 6), np.asarray(msg.ranges).copy())

    session.subscribe("scan", on_scan)
    return scans


def _driver_node_scans(config) -> dict[float, np.ndarray]:
    """Scans of a driver node on ``--backend sim`` (lockstep: each cmd_vel is one tick)."""
    with bus.open_session(config) as node_session, bus.open_session(config) as peer:
        scans = _collect(peer)
        cmd = peer.publisher("cmd_vel")
        with DriverNode(config, "sim", node_session, kinds=("base", "lidar")):
            assert wait_for(lambda: 0.0 in scans, timeout=20.0) and wait_for(lambda: cmd.matched)
            for k, twist in enumerate(COMMANDS, start=1):
                cmd.put(msgs.twist_to_msg(twist))
                assert wait_for(lambda k=k: round(k * PERIOD, 6) in scans, timeout=20.0)
    return scans


def _sim_node_scans(config) -> dict[float, np.ndarray]:
    """Scans of the simulator's node answering each clock with the same commands."""
    node = SimNode(config, gamepad="none")
    with bus.open_session(config) as peer:
        scans = _collect(peer)
        cmd = peer.publisher("cmd_vel")

        answered: set[int] = set()

        def on_clock(msg) -> None:  # a controller: one command per tick (tick 0 may be offered again)
            tick = round(msgs.seconds(msg.clock) / PERIOD)
            if tick < len(COMMANDS) and tick not in answered:
                answered.add(tick)
                cmd.put(msgs.twist_to_msg(COMMANDS[tick]))

        peer.subscribe("clock", on_clock)
        thread = node.start(max_ticks=len(COMMANDS))
        thread.join(timeout=60)
        assert not thread.is_alive()
        assert wait_for(lambda: round(len(COMMANDS) * PERIOD, 6) in scans)
    return scans


def test_a_driver_node_on_sim_and_the_sim_node_publish_the_same_scans(bus_config) -> None:
    config = bus_config.with_overrides({"sim.world": "forest", "sim.length": 10.0, "sim.seed": 3})
    driver = _driver_node_scans(config)
    sim = _sim_node_scans(config)
    stamps = [round(k * PERIOD, 6) for k in range(len(COMMANDS) + 1)]
    for t in stamps:
        np.testing.assert_array_equal(driver[t], sim[t], err_msg=f"scans differ at t={t}")
    seen = np.array([driver[t] for t in stamps])
    assert np.isfinite(seen).any() and not (seen == seen[0]).all()  # obstacles in view, and it moved
    print(f"{len(stamps)} scans at the same sim times: identical from the driver node and the sim node")
