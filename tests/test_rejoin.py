"""A process that leaves and rejoins the bus again and again leaves the long-lived processes as they
were: a driver node, a teach node, a recorder and a view each end with the descriptors they had after
the first rejoin, and with no memory trend (issue 36).

The visitor is one process that opens a session, waits until it is linked to every process of the
bus, and closes it, 30 times over: as the soak's driver does every lap and a simulation every run.
On the multihop gossip of zenoh 1.10 a closed peer session's runtime dialled the peers it had just
left (their gossip reached it while it was closing its links one by one), and that transport, one
TCP link in each process, outlived the session for good.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time

import psutil
from conftest import free_port, stop_all, wait_for
from test_driver_node_process import bus_args, lira_hw

from lira_hw import bus

REJOINS = 30
START = 120.0  # [s] processes start slowly on a loaded machine (the teach node imports TensorFlow)
LINKED = 30.0  # [s] for a visiting session to be linked to every process of the bus
VISIT = 0.3  # [s] a visit's stay once linked
SETTLE = 0.2  # [s] after a visit: a transport that outlives its session was opened within ~0.1 s of it
# The leak of issue 36 took each process 3.6-4.9 MB up over these rejoins, one link each; without it
# the trend was -0.2 to +0.5 MB.
MEMORY_TREND_MB = 3.0


def _visits(sets: list[str], others: int) -> None:
    """The visitor: ``REJOINS`` times, open a session, wait until it is linked to ``others`` zenoh
    neighbours and has the driver's odometry, stay ``VISIT`` s, close it; a line on stdout after each
    close, the next visit on a line from stdin."""
    from lira_hw import config as config_mod

    config = config_mod.load(None, sets)
    for visit in range(REJOINS):
        with bus.open_session(config, "lira_visitor") as session:
            odom = session.latest("odom")
            linked = wait_for(lambda s=session: _neighbours(s) >= others, LINKED)
            linked = linked and odom.wait(LINKED) is not None
            time.sleep(VISIT)
        print(json.dumps({"visit": visit + 1, "linked": linked}), flush=True)
        if not sys.stdin.readline():
            return


def _neighbours(session: bus.Session) -> int:
    """How many zenoh sessions ``session`` has a transport with."""
    info = session.zenoh.info
    return len(info.peers_zid()) + len(info.routers_zid())


def _trend(values: list[float]) -> float:
    """The rise of the least-squares line through ``values``, first to last."""
    return statistics.linear_regression(range(len(values)), values).slope * (len(values) - 1)


def test_a_session_that_leaves_and_rejoins_30_times_leaves_the_others_as_they_were(
    bus_config, policy_dir, tmp_path
) -> None:
    sets = [*bus_args(bus_config), "--set", "camera.enabled=false"]
    argv = {
        "driver": ["up", "--backend", "mock"],
        "teach": ["teach", "--policies", str(policy_dir)],
        "recorder": ["record", "-o", str(tmp_path / "rejoin.mcap")],
        "view": ["view", "--port", str(free_port())],
    }
    procs: dict[str, subprocess.Popen] = {}
    visitor = None
    with bus.open_session(bus_config) as session:  # holds the rendezvous: every process is a guest
        try:
            for name, args in argv.items():
                with (tmp_path / f"{name}.log").open("w") as err:
                    procs[name] = lira_hw(*args, *sets, stdout=subprocess.DEVNULL, stderr=err)

            def up() -> bool:
                assert all(p.poll() is None for p in procs.values()), _logs(tmp_path, procs)
                nodes, alive = set(session.nodes(0.2)), session.alive(0.2)
                return {"driver", "teach"} <= nodes and {"recorder", "view"} <= alive

            assert wait_for(up, START), _logs(tmp_path, procs)
            visitor = subprocess.Popen(
                [sys.executable, __file__, *bus_args(bus_config)[1::2], str(1 + len(procs))],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            handles = {name: psutil.Process(p.pid) for name, p in procs.items()}
            fds: dict[str, list[int]] = {name: [] for name in procs}
            rss: dict[str, list[float]] = {name: [] for name in procs}
            for visit in range(REJOINS):
                if visit:
                    visitor.stdin.write("\n")  # the next visit
                    visitor.stdin.flush()
                line = visitor.stdout.readline()
                assert line and json.loads(line)["linked"], "the visitor was not linked to every process"
                time.sleep(SETTLE)
                for name, h in handles.items():
                    fds[name].append(h.num_fds())
                    rss[name].append(h.memory_info().rss / 1e6)
            # the visitor still runs, between visits: what its sessions left would still be open
            settled = wait_for(lambda: all(h.num_fds() == fds[n][0] for n, h in handles.items()), 10.0)
            final = {name: h.num_fds() for name, h in handles.items()}
            visitor.stdin.close()
            assert visitor.wait(30) == 0
        finally:
            stop_all(visitor, *procs.values())
    trends = {name: round(_trend(values[1:]), 2) for name, values in rss.items()}
    print(f"\nfds after each rejoin: {json.dumps(fds)}\nat the end: {final}")
    print(f"RSS trend from the second rejoin on [MB]: {trends}")
    assert settled, f"descriptors after the first rejoin {[v[0] for v in fds.values()]}, at the end {final}"
    assert all(trend <= MEMORY_TREND_MB for trend in trends.values()), trends


def _logs(tmp_path, procs) -> str:
    """The end of each process's stderr, for a process that did not come up."""
    return "\n".join(f"{name}: {(tmp_path / f'{name}.log').read_text()[-2000:]}" for name in procs)


if __name__ == "__main__":
    _visits(sys.argv[1:3], int(sys.argv[3]))
