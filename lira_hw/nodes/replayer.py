"""``lira-hw replay``: republish a recorded log's raw CDR onto the bus, at its own pace or faster.

Messages go out in recorded order with blocking congestion control, so a burst (a simulation's
messages share their tick's log time) loses nothing; with ``rate`` R the gaps between their log
times are divided by R; ``as_fast_as_possible`` sends back to back, so the pace is what the
subscribers take. ``lockstep`` replays a simulated teaching log into a live teach node the
way the simulator drove it: after each ``clock`` it waits for the teach node's decision of that tick,
and it does not replay what the teach node itself publishes. Topics that are not bus topics, or whose
type differs from the bus's, are skipped and counted.
"""

from __future__ import annotations

import argparse
import dataclasses
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.errors import LiraError
from lira_hw.logs import Log, LogMessage, ros_topic
from lira_hw.timing import wait_until

TEACH_OUTPUTS = ("cmd_vel", "decision", "leds")  # what a teach node publishes: never replayed in lockstep


@dataclass
class ReplayStats:
    """What a replay sent, per bus topic; what it skipped (not a bus topic, wrong type); passes done."""

    sent: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)
    passes: int = 0
    elapsed: float = 0.0
    unanswered: int = 0  # lockstep: clock ticks with no decision within the timeout


class Replayer:
    """Republishes a log: ``Replayer(session, "run.mcap", rate=2).run()``; ``stop()`` from another thread."""

    def __init__(
        self,
        session: bus.Session,
        paths: str | Path | Iterable[str | Path],
        *,
        rate: float = 1.0,
        loop: bool = False,
        topics: Iterable[str] | None = None,
        as_fast_as_possible: bool = False,
        wait_subscribers: float = 1.0,
        lockstep: bool = False,
        step_timeout: float = 1.0,
    ) -> None:
        if rate <= 0:
            raise LiraError(f"replay rate must be > 0, got {rate}")
        self.session = session
        self.log = Log(paths)
        self.rate = rate
        self.loop = loop
        self.topics = None if topics is None else [t.lstrip("/") for t in topics]
        for name in self.topics or ():
            bus.topic(name)  # LiraError for a name that is not a bus topic
        self.lockstep = lockstep
        self.step_timeout = step_timeout
        self._decisions = session.latest("decision") if lockstep else None
        if lockstep:
            self.topics = [t for t in (self.topics or bus.TOPICS) if t not in TEACH_OUTPUTS]
        self.as_fast_as_possible = as_fast_as_possible or lockstep
        self.wait_subscribers = wait_subscribers
        self.summary = self.log.summary()
        self.stats = ReplayStats()
        self._stop = threading.Event()
        self._publishers: dict[str, bus.Publisher] = {}

    @property
    def total(self) -> int:
        """Messages one pass sends."""
        return sum(t.count for name, t in self.summary.topics.items() if self._replayable(name, t.msgtype))

    def stop(self) -> None:
        """Make ``run`` return after the message in flight."""
        self._stop.set()

    def run(self, progress: Callable[[LogMessage], None] | None = None) -> ReplayStats:
        """Replay (every pass when looping) until done or stopped; ``progress(m)`` after each send."""
        self._declare()
        start = time.monotonic()
        try:
            while self._pass(progress):
                self.stats.passes += 1
                if not self.loop or not self.stats.sent:
                    break
        finally:
            self.stats.elapsed = time.monotonic() - start
        return self.stats

    def _replayable(self, name: str, msgtype: str) -> bool:
        spec = bus.TOPICS.get(name)
        wanted = self.topics is None or name in self.topics
        return wanted and spec is not None and spec.msgtype == msgtype

    def _declare(self) -> None:
        """Publishers for the log's topics, then a short wait so that subscribers see them."""
        for name, t in self.summary.topics.items():
            if not self._replayable(name, t.msgtype):
                continue
            spec = dataclasses.replace(bus.topic(name), block=True)  # a log's messages are not to be dropped
            self._publishers[name] = self.session.publisher(name, spec)
        wait_until(
            lambda: all(p.matched for p in self._publishers.values()), self.wait_subscribers, poll=0.02
        )

    def _pass(self, progress: Callable[[LogMessage], None] | None) -> bool:
        """One pass over the log; False when stopped before its end."""
        first: int | None = None
        held: LogMessage | None = None
        wall = time.monotonic()
        for m in self.log.raw(self.topics):
            pub = self._publishers.get(m.topic)
            if pub is None or pub.spec.msgtype != m.msgtype:
                self.stats.skipped[m.topic] += 1
                continue
            if first is None:
                first = m.log_time
            if not self.as_fast_as_possible:
                delay = wall + (m.log_time - first) * 1e-9 / self.rate - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return False
            if self._stop.is_set():
                return False
            if self.lockstep:
                # only a stamped message of a later tick closes one: a tf's publish time is its receipt
                if held is not None and msgs.stamped(m.msgtype) and m.publish_time > held.publish_time:
                    self._tick(held, progress)
                    held = None
                if m.topic == "clock":
                    held = m  # the tick's sensors may stand after its clock in the log: send them first
                    continue
            self._send(pub, m, progress)
        if held is not None:
            self._tick(held, progress)
        return True

    def _send(self, pub: bus.Publisher, m: LogMessage, progress: Callable[[LogMessage], None] | None) -> None:
        pub.put_raw(m.data)
        self.stats.sent[m.topic] += 1
        if progress is not None:
            progress(m)

    def _tick(self, clock: LogMessage, progress: Callable[[LogMessage], None] | None) -> None:
        """Lockstep: send a tick's clock, then wait for the teach node's decision of that tick."""
        self._send(self._publishers["clock"], clock, progress)
        tick = msgs.seconds(msgs.decode(clock.data, clock.msgtype).clock)
        if self._decisions is not None and self._decisions.wait(self.step_timeout, newer_than=tick) is None:
            self.stats.unanswered += 1


# ---------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``replay FILE [--rate R] [--loop] [--topics ...] [--as-fast-as-possible]``."""
    parser.add_argument("files", nargs="+", metavar="FILE", help="MCAP log (file, split files or directory)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor on the recorded timing")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these bus topics")
    parser.add_argument(
        "--as-fast-as-possible", action="store_true", help="no timing: as fast as the subscribers take it"
    )
    parser.add_argument(
        "--lockstep", action="store_true", help="a sim log into a teach node: wait for its decision each tick"
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Replay with a progress bar; Ctrl-C stops."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    with bus.open_session(config, "lira_replay") as session:
        replayer = Replayer(
            session,
            args.files,
            rate=args.rate,
            loop=args.loop,
            topics=args.topics,
            as_fast_as_possible=args.as_fast_as_possible,
            lockstep=args.lockstep,
            step_timeout=config["sim"]["step_timeout"],
        )
        columns = (TextColumn("replay"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console) as bar:
            task = bar.add_task("replay", total=replayer.total)

            total = max(replayer.total, 1)

            def advance(m: LogMessage) -> None:
                bar.update(task, completed=(replayer.stats.sent.total() - 1) % total + 1)

            try:
                replayer.run(advance)
            except KeyboardInterrupt:
                replayer.stop()
    stats = replayer.stats
    console.print(
        f"sent {stats.sent.total()} messages on {len(stats.sent)} topics in {stats.elapsed:.1f} s"
        f" ({stats.passes} pass{'es' if stats.passes != 1 else ''})"
    )
    for name, n in sorted(stats.skipped.items()):
        console.print(f"skipped {n} messages of {ros_topic(name)} (not a bus topic or another type)")
    return 0
