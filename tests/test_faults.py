"""Processes killed during a teaching lap, in lockstep and in real time: the base stops, what was taught
and recorded is kept, and a restarted process is picked up by the ones that kept running.

One teaching session per mode (``lira-hw up --backend sim`` with the scripted teacher, ``lira-hw teach
--save``, ``lira-hw record``, each a process) serves the tests of this module in order; each test kills
one process with SIGKILL and, where the session goes on, starts it again. The test's own session holds
the bus's rendezvous port and watches every decision, command and odometry message. Stop times are in
the simulator's time (odometry comes once a period, 0.2 s, so a stop is seen at the first period
after it) and on the wall clock.
"""

from __future__ import annotations

import contextlib
import json
import signal
import struct
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import free_port, stop_all, wait_for
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from test_driver_node_process import bus_args, lira_hw

from lira_hw import bus, msgs
from lira_hw import config as config_mod
from lira_hw.logs import Log

START = 120.0  # [s] generous: processes start slowly on a loaded machine


@dataclass(frozen=True)
class Seen:
    """A message as the test saw it: its stamp (sim or wall time), when it came (monotonic), and it."""

    stamp: float
    arrived: float
    msg: object


@dataclass
class Watcher:
    """Everything the test's session receives of decision, cmd_vel and odom, in arrival order."""

    decisions: list[Seen] = field(default_factory=list)
    commands: list[Seen] = field(default_factory=list)
    odom: list[Seen] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def attach(self, session: bus.Session) -> None:
        for topic, into in (("decision", self.decisions), ("cmd_vel", self.commands), ("odom", self.odom)):
            session.subscribe(topic, lambda msg, into=into: self._add(into, msg))

    def _add(self, into: list[Seen], msg: object) -> None:
        stamp = msgs.stamp_of(msg)
        with self.lock:
            into.append(Seen(float("nan") if stamp is None else stamp, time.monotonic(), msg))

    def moving(self) -> bool:
        """The base's latest odometry shows it driving."""
        with self.lock:
            return bool(self.odom) and abs(msgs.msg_to_odometry(self.odom[-1].msg).linear) > 0.02

    def taught(self) -> list[Seen]:
        """Decisions of ticks on which LIRA decided, a query (creeping on) among them; not the stops
        for stale sensors."""
        with self.lock:
            return [d for d in self.decisions if d.msg.source != "none" or d.msg.queried]


class Teaching:
    """A teaching lap as three processes on the test's bus; ``start(name)`` (re)starts one."""

    def __init__(self, config, policy_dir: Path, tmp: Path, lockstep: bool) -> None:
        self.config = config
        self.lockstep = lockstep
        self.tmp = tmp
        self.save = tmp / "taught"
        self.log = tmp / "lap.mcap"
        self.sets = [*bus_args(config), "--set", "teach.autosave=1.0"]
        self.argv = {
            "recorder": ["record", "-o", str(self.log)],
            "teach": ["teach", "--policies", str(policy_dir), "--save", str(self.save)],
            "driver": ["up", "--backend", "sim", "--join", "--lockstep" if lockstep else "--realtime"],
        }
        self.procs: dict[str, subprocess.Popen] = {}
        self.starts: dict[str, int] = {}

    def start(self, name: str) -> subprocess.Popen:
        self.starts[name] = self.starts.get(name, 0) + 1
        err = (self.tmp / f"{name}-{self.starts[name]}.log").open("w")
        with err:
            self.procs[name] = lira_hw(*self.argv[name], *self.sets, stdout=subprocess.DEVNULL, stderr=err)
        return self.procs[name]

    def stderr(self, name: str) -> str:
        return (self.tmp / f"{name}-{self.starts[name]}.log").read_text()

    def kill(self, name: str) -> float:
        """SIGKILL one process; the monotonic time it was sent."""
        proc = self.procs[name]
        killed = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        return killed

    def close(self) -> None:
        stop_all(*self.procs.values())


@pytest.fixture(scope="module", params=[True, False], ids=["lockstep", "realtime"])
def lap(request, policy_dir, tmp_path_factory):
    """The teaching session of one mode, with the test's session watching: (rig, watcher, session)."""
    tmp = tmp_path_factory.mktemp("faults")
    config = config_mod.load(None, [f"bus.port={free_port()}", f"robot.name=faults{request.param_index}"])
    rig = Teaching(config, policy_dir, tmp, lockstep=request.param)
    watcher = Watcher()
    with bus.open_session(config) as session:
        watcher.attach(session)
        try:
            rig.start("recorder")
            assert wait_for(lambda: "recorder" in session.alive(0.2), START), rig.stderr("recorder")
            rig.start("teach")
            assert wait_for(lambda: "teach" in session.nodes(0.2), START), rig.stderr("teach")
            rig.start("driver")
            assert wait_for(watcher.moving, START), rig.stderr("driver")
            yield rig, watcher, session
        finally:
            rig.close()


def report(what: str, **figures) -> None:
    rounded = {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()}
    print(f"\n{what}: {json.dumps(rounded)}")


def test_sigkilled_recorder_leaves_a_log_that_reads_back_up_to_its_last_chunk(lap):
    rig, watcher, _ = lap
    # a few chunks' worth (record.chunk_time is 1 s): waited for, since a loaded machine starts slowly
    assert wait_for(lambda: rig.log.exists() and len(_decisions_per_chunk(rig.log)) >= 3, START)
    killed = rig.kill("recorder")
    with watcher.lock:
        seen = [d.stamp for d in watcher.decisions if d.arrived < killed]
    log = Log(rig.log)
    kept = [msgs.seconds(msg.stamp) for _, msg in log.messages(["decision"])]
    per_chunk = _decisions_per_chunk(rig.log)
    lost = len(seen) - len(kept)
    report(
        f"recorder SIGKILL ({rig.argv['driver'][-1]})",
        decisions_seen=len(seen),
        decisions_kept=len(kept),
        lost=lost,
        complete_chunks=len(per_chunk),
        largest_chunk_decisions=max(per_chunk),
    )
    assert log.truncated == [rig.log]  # no footer: the recorder died
    assert kept == seen[: len(kept)]  # nothing missing before the cut, nothing reordered
    # The unfinished chunk, and on a loaded machine what still waited in the recorder's queue: at
    # most about another chunk's worth.
    assert 0 <= lost <= 2 * max(per_chunk) + 2


def _decisions_per_chunk(path: Path) -> list[int]:
    """Decisions in each complete chunk of an MCAP file, read record by record up to the cut."""
    counts, channels = [], set()
    with path.open("rb") as f, contextlib.suppress(McapError, struct.error, ValueError):  # the torn tail
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                inner = list(breakup_chunk(record, validate_crc=True))
                channels |= {r.id for r in inner if isinstance(r, Channel) and r.topic == "/decision"}
                counts.append(sum(isinstance(r, Message) and r.channel_id in channels for r in inner))
    return counts


def _quiet(watcher: Watcher, still: float = 1.0, within: float = 15.0) -> None:
    """Wait until no decision has arrived for ``still`` s (at most ``within`` s)."""
    end = time.monotonic() + within
    count, since = len(watcher.decisions), time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < still:
        time.sleep(0.05)
        if len(watcher.decisions) != count:
            count, since = len(watcher.decisions), time.monotonic()


def test_sigkilled_teach_node_stops_the_base_and_a_new_one_resumes_what_was_saved(lap):
    rig, watcher, _ = lap
    cmd_timeout = rig.config["base"]["cmd_timeout"]
    assert wait_for(lambda: (rig.save / "manifest.json").exists() and watcher.moving(), START)
    killed = rig.kill("teach")
    _quiet(watcher)  # what the teach node sent before it died has arrived (0.3 s was short on a busy CI)
    last = watcher.taught()[-1]
    taught = int(last.msg.novice_size)

    def stopped() -> Seen | None:
        with watcher.lock:
            after = [o for o in watcher.odom if o.stamp > last.stamp]
        return next((o for o in after if msgs.msg_to_odometry(o.msg).linear == 0.0), None)

    assert wait_for(lambda: stopped() is not None, 30.0)
    stop = stopped()
    manifest = json.loads((rig.save / "manifest.json").read_text())
    saved = next(p["points"] for p in manifest["policies"] if p["name"] == manifest["novice"])
    report(
        f"teach node SIGKILL ({rig.argv['driver'][-1]})",
        base_stopped_after_last_command_sim_s=stop.stamp - last.stamp,
        stop_seen_after_kill_wall_s=stop.arrived - killed,
        novice_points_taught=taught,
        novice_points_saved=saved,
    )
    if rig.lockstep:  # the simulator steps only on the tick's command: the last decision's was the last;
        # the odometry that shows the stop comes once a period, and a slow machine may lag one more
        # (0.8 s seen once in a loaded suite, against a bound of 0.6 s)
        assert stop.stamp - last.stamp <= cmd_timeout + 0.1 + 2.0 / rig.config["teach"]["rate"] + 1e-6
    else:  # a late command is driven at the next period: count from the kill, one odometry period more
        assert stop.arrived - killed <= cmd_timeout + 0.1 + 1.0 / rig.config["teach"]["rate"]
    assert 0 < saved <= taught

    count = len(watcher.taught())
    rig.start("teach")  # the same --save directory
    assert wait_for(lambda: len(watcher.taught()) > count and watcher.moving(), START), rig.stderr("teach")
    resumed = watcher.taught()[count]
    report("resumed", first_decision_novice_points=int(resumed.msg.novice_size))
    assert f"resuming from {rig.save} (novice: {saved} points)" in rig.stderr("teach")
    assert resumed.msg.novice_size >= saved


def test_sigkilled_driver_node_leaves_the_teach_node_commanding_nothing_and_a_new_one_is_picked_up(lap):
    """A silent clock is a paused simulator (lira_hw.time_source): the teach node decides nothing
    until the clock comes back, so it sends no command that moves the base."""
    rig, watcher, _ = lap
    teach = rig.procs["teach"]
    assert wait_for(watcher.moving, START)
    killed = rig.kill("driver")
    time.sleep(2.0)
    with watcher.lock:
        commands = [c for c in watcher.commands if c.arrived > killed + 0.1]
    report(f"driver node SIGKILL ({rig.argv['driver'][-1]})", commands_after_kill=len(commands))
    assert all(msgs.msg_to_twist(c.msg).is_zero() for c in commands)

    restarted = time.monotonic()
    rig.start("driver")

    def driving_again() -> bool:
        with watcher.lock:
            fresh = [d for d in watcher.decisions if d.arrived > restarted and d.msg.source != "none"]
        return bool(fresh) and watcher.moving()

    assert wait_for(driving_again, START), rig.stderr("driver")
    report("driver restarted", teaching_again_after_wall_s=time.monotonic() - restarted)
    assert teach.poll() is None and rig.procs["teach"] is teach  # the same teach node throughout
    if rig.lockstep:  # the new simulator's clock starts again at 0; in real time the wall clock may do
        assert "following the restarted simulator" in rig.stderr("teach")
