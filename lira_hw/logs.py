"""Reading MCAP logs: messages by topic in recorded order, raw or decoded with ``lira_hw.msgs``.

A log is one ``.mcap`` file, the numbered files of a split recording (``run_0.mcap``, ``run_1.mcap``,
...; pass ``run.mcap``, the files or their directory) or a file a killed recorder left without a
footer: records are read sequentially, so everything up to the first incomplete record (at most the
last chunk) reads back and the file is marked truncated. Topics are named as on the bus (``scan``,
``image/compressed``); in the file they are ROS topics (``/scan``).
"""

from __future__ import annotations

import re
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from lira_hw import msgs
from lira_hw.errors import BadLog, LogNotFound, ProtocolError

PathLike = str | Path


MAGIC = b"\x89MCAP0\r\n"  # every MCAP file starts (and a complete one ends) with these bytes


# What a torn tail can raise inside the mcap reader: short reads, bad lengths, broken compressed
# frames (lz4: RuntimeError, zstd: ZstdError), chunk CRC mismatches (ValueError).
_TORN = (McapError, struct.error, ValueError, RuntimeError, EOFError, IndexError, zstandard.ZstdError)


def ros_topic(topic: str) -> str:
    """The ROS topic of a bus topic: ``scan`` -> ``/scan``."""
    return "/" + topic.lstrip("/")


def bus_topic(topic: str) -> str:
    """The bus topic of a ROS topic: ``/scan`` -> ``scan``."""
    return topic.lstrip("/")


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One recorded message: bus topic, type, receipt (log) and stamp (publish) times in ns, CDR bytes."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    data: bytes

    def decode(self) -> Any:
        """The rosbags message; ``ProtocolError`` when the bytes are not a valid ``msgtype``."""
        return msgs.decode(self.data, self.msgtype)


@dataclass
class TopicSummary:
    """A topic of a log: its type and how many messages it has."""

    msgtype: str
    count: int = 0


@dataclass
class LogSummary:
    """What a log holds: files, time span (log time, ns), topics, compression, completeness."""

    files: list[Path]
    size: int = 0
    start: int | None = None
    end: int | None = None
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    compression: set[str] = field(default_factory=set)
    chunks: int = 0
    truncated: list[Path] = field(default_factory=list)

    @property
    def messages(self) -> int:
        """Messages in the whole log."""
        return sum(t.count for t in self.topics.values())

    @property
    def duration(self) -> float:
        """Seconds from the first to the last message."""
        return 0.0 if self.start is None or self.end is None else (self.end - self.start) * 1e-9


def log_files(paths: PathLike | Iterable[PathLike]) -> list[Path]:
    """The MCAP files of a log, in recording order; ``LogNotFound`` when one is missing."""
    items = [paths] if isinstance(paths, str | Path) else list(paths)
    files: list[Path] = []
    for item in map(Path, items):
        if item.is_dir():
            found = sorted(item.glob("*.mcap"), key=_natural)
        elif item.exists():
            found = [item]
        else:  # the name given to a split recording: its numbered files
            found = sorted(item.parent.glob(f"{item.stem}_*{item.suffix}"), key=_natural)
            found = [f for f in found if re.fullmatch(rf"{re.escape(item.stem)}_\d+", f.stem)]
        if not found:
            raise LogNotFound(f"no MCAP log at {item}")
        files.extend(found)
    for file in files:
        _check_magic(file)
    return files


def _check_magic(path: Path) -> None:
    """``BadLog`` unless ``path`` can be opened and starts like an MCAP file."""
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise BadLog(f"cannot read {path}: {exc.strerror}") from None
    if not head:
        raise BadLog(f"{path} is empty: not an MCAP log")
    if head != MAGIC:
        raise BadLog(f"{path} is not an MCAP log (it does not start with the MCAP magic bytes)")


def _msgtype(schema: str, encoding: str) -> str:
    """The message type lira-hw reads a channel as: its schema's name for CDR, else marked foreign."""
    return schema if encoding == "cdr" else f"{schema or 'no schema'} [{encoding or 'no encoding'}]"


def _natural(path: Path) -> list[Any]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


class Log:
    """A recording to read: ``for m in Log(path).raw(["scan"])`` or ``.messages(...)`` for decoded ones."""

    def __init__(self, paths: PathLike | Iterable[PathLike]) -> None:
        self.files = log_files(paths)
        self.truncated: list[Path] = []  # files whose tail was cut, found while reading
        self.malformed: Counter[str] = Counter()  # messages that did not decode, by topic

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Messages of ``topics`` (all when None) in file order, which is the order they were received."""
        wanted = None if topics is None else {bus_topic(t) for t in topics}
        for path in self.files:
            channels: dict[int, tuple[str, str]] = {}
            schemas: dict[int, str] = {}
            for record in self._records(path):
                if isinstance(record, Message):
                    topic, msgtype = channels.get(record.channel_id, ("", ""))
                    if topic and (wanted is None or topic in wanted):
                        yield LogMessage(topic, msgtype, record.log_time, record.publish_time, record.data)
                elif isinstance(record, Channel):
                    msgtype = _msgtype(schemas.get(record.schema_id, ""), record.message_encoding)
                    channels[record.id] = (bus_topic(record.topic), msgtype)
                elif isinstance(record, Schema):
                    schemas[record.id] = record.name

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[LogMessage, Any]]:
        """``(record, decoded message)`` pairs; messages that do not decode are skipped and counted."""
        for m in self.raw(topics):
            try:
                yield m, m.decode()
            except ProtocolError:
                self.malformed[m.topic] += 1

    def summary(self) -> LogSummary:
        """Topics, counts, span and compression: from the files' summary sections, or by reading them.

        ``BadLog`` for a file cut before its first message, or a log with topics none of which
        lira-hw decodes (a foreign log that has some is read for what it has).
        """
        summary = LogSummary(files=list(self.files))
        for path in self.files:
            summary.size += path.stat().st_size
            before = summary.messages
            if not self._add_indexed(path, summary):
                self._add_scanned(path, summary)
            if path in self.truncated and summary.messages == before:
                raise BadLog(f"{path} is cut short before its first message: nothing in it can be read")
        summary.truncated = list(self.truncated)
        if summary.topics and not any(t.msgtype in msgs.typestore.types for t in summary.topics.values()):
            found = ", ".join(f"{ros_topic(n)} ({t.msgtype})" for n, t in sorted(summary.topics.items()))
            raise BadLog(f"{', '.join(map(str, self.files))} holds nothing lira-hw decodes: {found}")
        return summary

    # -- reading

    def _records(self, path: Path) -> Iterator[Any]:
        """The records of a file with each chunk followed by its content; stops at a torn tail."""
        with path.open("rb") as f:
            records = StreamReader(f, emit_chunks=True, record_size_limit=1 << 31).records
            while True:
                try:
                    record = next(records)
                    if isinstance(record, Chunk):
                        inner = [record, *breakup_chunk(record, validate_crc=True)]
                    else:
                        inner = [record]
                except StopIteration:
                    return
                except _TORN:
                    if path not in self.truncated:
                        self.truncated.append(path)
                    return
                yield from inner

    def _add_indexed(self, path: Path, summary: LogSummary) -> bool:
        try:
            with path.open("rb") as f:
                index = SeekingReader(f).get_summary()
        except _TORN:
            return False
        if index is None or index.statistics is None:
            return False
        stats = index.statistics
        for cid, count in stats.channel_message_counts.items():
            channel = index.channels[cid]
            schema = index.schemas.get(channel.schema_id)
            msgtype = _msgtype(schema.name if schema else "", channel.message_encoding)
            _count(summary, bus_topic(channel.topic), msgtype, count)
        if stats.message_count:
            _span(summary, stats.message_start_time, stats.message_end_time)
        summary.compression.update(c.compression or "none" for c in index.chunk_indexes)
        summary.chunks += len(index.chunk_indexes)
        return True

    def _add_scanned(self, path: Path, summary: LogSummary) -> None:
        channels: dict[int, str] = {}
        schemas: dict[int, str] = {}
        for r in self._records(path):
            if isinstance(r, Message) and r.channel_id in channels:
                topic = channels[r.channel_id]
                _count(summary, topic, "", 1)
                _span(summary, r.log_time, r.log_time)
            elif isinstance(r, Chunk):
                summary.chunks += 1
                summary.compression.add(r.compression or "none")
            elif isinstance(r, Channel):
                channels[r.id] = bus_topic(r.topic)
                _count(summary, channels[r.id], _msgtype(schemas.get(r.schema_id, ""), r.message_encoding), 0)
            elif isinstance(r, Schema):
                schemas[r.id] = r.name


def _count(summary: LogSummary, topic: str, msgtype: str, n: int) -> None:
    entry = summary.topics.setdefault(topic, TopicSummary(msgtype))
    entry.msgtype = entry.msgtype or msgtype
    entry.count += n


def _span(summary: LogSummary, start: int, end: int) -> None:
    summary.start = start if summary.start is None else min(summary.start, start)
    summary.end = end if summary.end is None else max(summary.end, end)
