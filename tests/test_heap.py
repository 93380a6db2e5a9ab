"""Freed heap goes back to the OS: the pages a burst of messages left behind are not kept resident."""

from __future__ import annotations

import threading

import psutil
import pytest

from lira_hw import heap

pytestmark = pytest.mark.skipif(heap._malloc_trim() is None, reason="the C library is not glibc")

BURST = 40_000  # messages of 2 kB: larger than Python's small-object pool, smaller than glibc's mmap


def _rss_mb() -> float:
    return psutil.Process().memory_info().rss / 1e6


def test_trim_returns_what_a_burst_freed():
    kept: list[bytes] = []

    def burst() -> None:  # on a thread of its own, as zenoh's are: its own arena
        messages = [bytes([i % 251]) * 2048 for i in range(BURST)]
        kept.extend(messages[::50])  # one in fifty lives on: the arena cannot just shrink from its top

    before = _rss_mb()
    thread = threading.Thread(target=burst)
    thread.start()
    thread.join()
    after_burst = _rss_mb()
    assert after_burst - before > 40, "the burst did not stay resident; nothing to measure"
    assert heap.trim()
    after_trim = _rss_mb()
    assert after_trim - before < (after_burst - before) / 4, (before, after_burst, after_trim)
    assert len(kept) == BURST // 50


def test_trimming_stops_when_told():
    stop = heap.trim_every(0.01)
    names = {t.name for t in threading.enumerate()}
    stop.set()
    assert "heap-trim" in names
    for t in threading.enumerate():
        if t.name == "heap-trim":
            t.join(1.0)
    assert "heap-trim" not in {t.name for t in threading.enumerate()}
