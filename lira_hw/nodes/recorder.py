"""``lira-hw record``: bus topics to MCAP with the ROS 2 profile, so a log reads like a ``ros2 bag``.

Schemas are ``ros2msg`` with the full concatenated definition, messages ``cdr``, channels carry the
``offered_qos_profiles`` and ``topic_type_hash`` metadata that rosbag2 writes, chunks are compressed
and a Statistics record closes the file. The zenoh callbacks run on zenoh's receiving thread and only
queue the raw bytes with their receipt time, so that bounded queue is the one buffer: a full one drops
and counts (zenoh's default, a Python thread per topic, puts an unbounded queue before it, and cost the
recorder 18 threads). One writer thread checks them (malformed ones are counted, not written), takes the
publish time from the message stamp and writes. A chunk is closed at least every ``record.chunk_time``
seconds and flushed to the OS, so a killed recorder loses at most its last chunk.

Log time is the receipt time, or, when the bus carries a ``clock`` (a simulator), the latest clock
time, as rosbag2 records with ``use_sim_time``: a lockstep log then plays at the simulated pace.
Which of the two is decided by the first 3 s of messages (they wait that long for a clock).
"""

from __future__ import annotations

import argparse
import logging
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, Self

import zenoh
from mcap.writer import CompressionType, Writer

import lira_hw
from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.disk_room import MARGIN, chunk_bound, room, summary_bound
from lira_hw.errors import DiskFull, LiraError, ProtocolError
from lira_hw.logs import ros_topic
from lira_hw.timing import wait_until

LOG = logging.getLogger(__name__)

COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}

# rosbag2's default offered QoS (reliable, volatile, keep last 10, no deadlines), as Jazzy writes it.
_INFINITE = "\n    sec: 9223372036\n    nsec: 854775807"
OFFERED_QOS = (
    "- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n"
    f"  deadline:{_INFINITE}\n  lifespan:{_INFINITE}\n  liveliness: automatic\n"
    f"  liveliness_lease_duration:{_INFINITE}\n  avoid_ros_namespace_conventions: false"
)


class McapFile:
    """One MCAP file with the ROS 2 profile; a topic's schema and channel are written on first use.

    It closes its chunks itself (at ``chunk_size`` uncompressed bytes), so it knows at every message
    the most that finishing the file can take; ``write`` raises ``DiskFull`` rather than start what
    would not fit, and ``close`` then still writes the summary.
    """

    def __init__(self, path: Path, compression: str = "lz4", chunk_size: int = 1 << 20) -> None:
        self.path = path
        self.chunk_size = chunk_size
        blocking = next((p for p in path.parents if p.exists()), None)
        if blocking is not None and not blocking.is_dir():
            raise LiraError(f"cannot write {path}: {blocking} is a file, not a directory")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = path.open("wb")
        except OSError as exc:
            raise LiraError(f"cannot write {path}: {exc.strerror}") from None
        # Chunks are closed here, never by the writer (it would close one only past chunk_size).
        self._writer = Writer(self._file, chunk_size=1 << 62, compression=COMPRESSION[compression])
        self._writer.start(profile="ros2", library=f"lira-hw/{lira_hw.__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: Counter[str] = Counter()
        self.messages = 0
        self._pending = self._pending_messages = 0  # the chunk in progress
        self._chunks = self._schema_bytes = self._channel_bytes = 0

    def write(self, topic: str, msgtype: str, log_time: int, publish_time: int, data: bytes) -> None:
        """Add one CDR message of bus topic ``topic``; ``DiskFull``, writing nothing, if it would not fit."""
        self._check_room(len(data), 0 if topic in self._channels else len(msgs.msgdef(msgtype)) + 2048)
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._register(topic, msgtype)
        self._sequence[topic] += 1
        self._writer.add_message(channel, log_time, data, publish_time, self._sequence[topic])
        self.messages += 1
        self._pending += len(data) + 31  # a Message record's header
        self._pending_messages += 1
        if self._pending >= self.chunk_size:
            self.flush()

    def _check_room(self, message: int, registration: int) -> None:
        """``DiskFull`` unless a ``message``-byte message (and a new schema and channel of at most
        ``registration`` bytes) still leaves room to finish the file."""
        channels = len(self._channels) + 1
        need = (
            chunk_bound(self._pending + message + 31 + registration, self._pending_messages + 1, channels)
            + summary_bound(
                self._schema_bytes + registration, self._channel_bytes, self._chunks + 1, channels
            )
            + MARGIN
        )
        left = room(self.path, self._file.tell())
        if left < need:
            raise DiskFull(
                f"{self.path}: {left / 1e6:.2f} MB left on its disk or under the file-size limit; "
                f"the log was finished there, complete with its summary ({self.messages} messages)"
            )

    def _register(self, topic: str, msgtype: str) -> int:
        schema = self._schemas.get(msgtype)
        if schema is None:
            text = msgs.msgdef(msgtype).encode()
            schema = self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding="ros2msg", data=text
            )
            self._schema_bytes += len(msgtype) + len(text) + 64
            self._pending += len(msgtype) + len(text) + 64
        metadata = {"offered_qos_profiles": OFFERED_QOS, "topic_type_hash": msgs.type_hash(msgtype)}
        size = len(topic) + sum(len(k) + len(v) + 8 for k, v in metadata.items()) + 64
        self._channel_bytes += size
        self._pending += size
        return self._writer.register_channel(ros_topic(topic), "cdr", schema, metadata)

    @property
    def size(self) -> int:
        """Bytes on disk so far (closed chunks)."""
        return self._file.tell()

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS."""
        self._writer.flush()
        self._chunks += self._pending_messages > 0
        self._pending = self._pending_messages = 0

    def close(self) -> None:
        """Write the summary and footer and close the file; idempotent."""
        if self._file.closed:
            return
        try:
            self._writer.finish()
        finally:
            self._file.close()


@dataclass
class RecordStats:
    """What a recorder did, per bus topic: written, dropped (queue full), malformed (not written)."""

    written: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    malformed: Counter[str] = field(default_factory=Counter)
    bytes: int = 0
    files: list[Path] = field(default_factory=list)


_STOP = object()
SIM_TIME_WAIT = 3.0  # [s] the first messages wait this long for a clock before log time is receipt time


class LogTime:
    """Log times of recorded messages: receipt time, or the latest ``clock`` once one came in time.

    ``admit(item)`` returns the items ready to write with their log time; items that came before the
    choice is made wait (at most ``wait`` s, see ``expire``).
    """

    def __init__(self, clock_recorded: bool, wait: float = SIM_TIME_WAIT) -> None:
        self.sim: bool | None = None if clock_recorded else False
        self.wait = wait
        self._clock = 0
        self._held: list[tuple[Any, float]] = []

    def admit(self, item: tuple[str, bytes, int], now: float) -> list[tuple[str, bytes, int, int]]:
        """``item`` and any that waited, each with its log time, once the time source is known."""
        name, data, received = item
        if name == "clock":
            try:
                self._clock = round(msgs.seconds(msgs.decode(data, bus.topic("clock").msgtype).clock) * 1e9)
                self.sim = True if self.sim is None else self.sim
            except ProtocolError:
                pass  # the writer counts it
        if self.sim is None:
            self._held.append((item, now))
            return self.expire(now)
        return [*self._release(), (name, data, received, self._clock if self.sim else received)]

    @property
    def deadline(self) -> float:
        """When the first waiting item stops waiting (monotonic s; inf when none waits)."""
        return self._held[0][1] + self.wait if self._held else math.inf

    def expire(self, now: float) -> list[tuple[str, bytes, int, int]]:
        """The waiting items, with receipt times, when no clock came within ``wait`` of the first."""
        if self._held and (now is math.inf or now - self._held[0][1] >= self.wait):
            self.sim = False
        return self._release() if self.sim is not None else []

    def _release(self) -> list[tuple[str, bytes, int, int]]:
        held, self._held = self._held, []
        return [(n, d, r, self._clock if self.sim else r) for (n, d, r), _ in held]


class Recorder:
    """Records bus topics to MCAP until closed: ``with Recorder(session, path) as rec: ...``.

    ``topics`` are bus topic names (all of ``bus.TOPICS`` when None). Unset options come from the
    ``[record]`` config section. With ``split_size`` (MB) or ``split_time`` (s) the recording goes to
    numbered files ``<stem>_0.mcap``, ``<stem>_1.mcap``, ...; ``files`` lists those written so far.
    """

    def __init__(
        self,
        session: bus.Session,
        path: str | Path | None = None,
        *,
        topics: Iterable[str] | None = None,
        compression: str | None = None,
        chunk_size: int | None = None,
        chunk_time: float | None = None,
        split_size: float | None = None,
        split_time: float | None = None,
        queue_size: int | None = None,
    ) -> None:
        cfg = session.config["record"]
        self.session = session
        self.path = Path(path) if path is not None else default_path(session.config)
        names = list(bus.TOPICS) if topics is None else [t.lstrip("/") for t in topics]
        self.topics = {name: bus.topic(name).msgtype for name in names}
        self.compression = compression or cfg["compression"]
        if self.compression not in COMPRESSION:
            raise LiraError(f"unknown compression {self.compression!r}; use lz4, zstd or none")
        self.chunk_size = chunk_size or cfg["chunk_size"]
        self.chunk_time = chunk_time or cfg["chunk_time"]
        self.split_size = (cfg["split_size"] if split_size is None else split_size) * 1e6
        self.split_time = cfg["split_time"] if split_time is None else split_time
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size or cfg["queue_size"])
        self._stats = RecordStats()
        self._lock = threading.Lock()
        self._subscribers: list[Any] = []
        self._thread: threading.Thread | None = None
        self._file: McapFile | None = None
        self._closed = False
        self.error: BaseException | None = None  # what stopped the writer thread, if anything

    # -- lifecycle

    def start(self) -> Self:
        """Open the first file and subscribe; messages are recorded from now on."""
        self._file = self._open(0)
        self._thread = threading.Thread(target=self._write_loop, name="recorder-writer", daemon=True)
        self._thread.start()
        for name in self.topics:
            self._subscribers.append(self.session.subscribe_raw(name, self._callback(name), direct=True))
        return self

    def close(self) -> None:
        """Stop subscribing, write what is queued, finish the file; re-raises a writer failure."""
        if self._closed:
            return
        self._closed = True
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        while self._thread is not None and self._thread.is_alive():
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                continue
        if self._thread is not None:
            self._thread.join()
        if isinstance(self.error, DiskFull):
            raise DiskFull(f"recording stopped, the disk is full: {self.error}") from None
        if self.error is not None:
            raise LiraError(f"recording to {self.path} failed: {self.error}") from self.error

    def wait_written(self, counts: Mapping[str, int], timeout: float) -> bool:
        """Wait until at least ``counts[topic]`` messages of each topic are written; False on timeout.

        Close only drains what has arrived: a run's last messages may still be in flight on the bus.
        """
        return wait_until(lambda: all(self.stats.written[t] >= n for t, n in counts.items()), timeout)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> RecordStats:
        """A snapshot of the counts so far."""
        with self._lock:
            s = self._stats
            return RecordStats(
                Counter(s.written), Counter(s.dropped), Counter(s.malformed), s.bytes, list(s.files)
            )

    @property
    def files(self) -> list[Path]:
        """The files written so far (one unless split)."""
        return self.stats.files

    # -- the zenoh side: tiny

    def _callback(self, name: str) -> Any:
        put = self._queue.put_nowait

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                put((name, sample.payload.to_bytes(), time.time_ns()))
            except queue.Full:
                with self._lock:
                    self._stats.dropped[name] += 1

        return on_sample

    # -- the writer thread

    def _write_loop(self) -> None:
        assert self._file is not None
        opened = next_flush = time.monotonic()
        index = 0
        pending = False
        log_time = LogTime("clock" in self.topics)
        try:
            while True:
                try:
                    wake = min(next_flush, log_time.deadline)
                    item = self._queue.get(timeout=max(0.0, wake - time.monotonic()))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                now = time.monotonic()
                for ready in log_time.admit(item, now) if item is not None else log_time.expire(now):
                    full = self.split_size and self._file.size >= self.split_size
                    if self._file.messages and (
                        full or (self.split_time and now - opened >= self.split_time)
                    ):
                        self._file.close()  # a new file when a message comes: no empty files
                        index += 1
                        self._file = self._open(index)
                        opened = now
                    pending |= self._write(*ready)
                if now >= next_flush:
                    if pending:
                        self._file.flush()
                        pending = False
                    next_flush = now + self.chunk_time
            for ready in log_time.expire(math.inf):
                self._write(*ready)
        except BaseException as exc:  # disk full, permissions...: said at close; the queue fills, drops
            self.error = exc
            LOG.error("recorder stopped: %s", exc)
        try:
            self._file.close()
        except BaseException as exc:
            self.error = self.error or exc

    def _write(self, name: str, data: bytes, received: int, log_time: int) -> bool:
        msgtype = self.topics[name]
        try:
            stamp = msgs.stamp_of(msgs.decode(data, msgtype))
        except ProtocolError:
            with self._lock:
                self._stats.malformed[name] += 1
            return False
        assert self._file is not None
        publish = received if stamp is None else max(0, round(stamp * 1e9))
        self._file.write(name, msgtype, log_time, publish, data)
        with self._lock:
            self._stats.written[name] += 1
            self._stats.bytes += len(data)
        return True

    def _open(self, index: int) -> McapFile:
        split = bool(self.split_size or self.split_time)
        path = self.path.with_name(f"{self.path.stem}_{index}{self.path.suffix}") if split else self.path
        mcap = McapFile(path, self.compression, self.chunk_size)
        with self._lock:
            self._stats.files.append(path)
        return mcap


def default_path(config: Config) -> Path:
    """``<record.dir>/<robot>_<UTC timestamp>.mcap``."""
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    return Path(config["record"]["dir"]) / f"{config['robot']['name']}_{stamp}.mcap"


# ---------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: output file, topics, splitting, compression, duration."""
    parser.add_argument(
        "-o", "--output", metavar="FILE", help="output file (default: record.dir/<robot>_<time>.mcap)"
    )
    parser.add_argument(
        "--topics", nargs="+", metavar="TOPIC", help=f"bus topics (default: all of {', '.join(bus.TOPICS)})"
    )
    parser.add_argument(
        "--max-size",
        "--split-size",
        dest="split_size",
        type=float,
        metavar="MB",
        help="start a new numbered file after this many MB (as ros2 bag record --max-bag-size)",
    )
    parser.add_argument(
        "--max-duration",
        "--split-time",
        dest="split_time",
        type=float,
        metavar="S",
        help="start a new numbered file after this many seconds (as ros2 bag record --max-bag-duration)",
    )
    parser.add_argument(
        "--compression", choices=sorted(COMPRESSION), help="chunk compression (default: record.compression)"
    )
    parser.add_argument(
        "--duration", type=float, metavar="S", help="stop after this many seconds (default: until Ctrl-C)"
    )


def run(args: argparse.Namespace, config: Config) -> int:
    """Record until ``--duration`` has passed, Ctrl-C or SIGTERM; print what was recorded."""
    from rich.console import Console
    from rich.live import Live

    console = Console(stderr=True)
    if args.output and Path(args.output).exists():
        raise LiraError(f"{args.output} exists: not writing over it; give another --output")
    with bus.open_session(config, "lira_recorder") as session:
        recorder = Recorder(
            session,
            args.output,
            topics=args.topics,
            compression=args.compression,
            split_size=args.split_size,
            split_time=args.split_time,
        )
        start = time.monotonic()
        end = start + args.duration if args.duration else float("inf")
        code = 0
        try:
            with recorder, Live(_status(recorder, 0.0), console=console, refresh_per_second=2) as live:
                session.presence("recorder")
                try:
                    while time.monotonic() < end and recorder.error is None:
                        time.sleep(min(0.5, max(0.0, end - time.monotonic())))
                        live.update(_status(recorder, time.monotonic() - start))
                except KeyboardInterrupt:
                    pass
        except DiskFull as exc:  # the log is whole: say so, and list it like any other
            console.print(f"lira-hw record: {exc}", style="bold red", markup=False)
            code = 1
    stats = recorder.stats
    console.print(_table(stats))
    for path in stats.files:
        print(path)
    return code


def _status(recorder: Recorder, elapsed: float) -> str:
    s = recorder.stats
    return (
        f"recording {s.files[-1] if s.files else recorder.path}  {elapsed:6.1f} s  "
        f"{sum(s.written.values())} msgs  {s.bytes / 1e6:.1f} MB  "
        f"dropped {sum(s.dropped.values())}  malformed {sum(s.malformed.values())}"
    )


def _table(stats: RecordStats) -> Any:
    from rich.table import Table

    table = Table("topic", "written", "dropped", "malformed", title="recorded")
    for name in sorted(set(stats.written) | set(stats.dropped) | set(stats.malformed)):
        table.add_row(
            ros_topic(name), str(stats.written[name]), str(stats.dropped[name]), str(stats.malformed[name])
        )
    return table
