"""What both soaks share: a process's resident memory, descriptors and threads, sampled with psutil,
and the growth of each between samples once the warm-up is over; stopping the processes they start."""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
from dataclasses import dataclass
from typing import Any

from lira_hw.errors import LiraError

WARMUP = 0.25  # of the run: growth counts from the first sample at or after it


@dataclass
class Sample:
    """One process at one moment."""

    rss_mb: float
    fds: int
    threads: int


def after_warmup(at_s: list[float], minutes: float, what: str, advice: str) -> int:
    """The first sample at or after the warm-up (``WARMUP`` of the run), refused with ``advice`` when
    fewer than two samples follow it: growth needs two points to be measured between."""
    warmup = WARMUP * minutes * 60.0
    warm = next((i for i, at in enumerate(at_s) if at >= warmup), len(at_s))
    if len(at_s) - warm < 2:
        raise LiraError(
            f"only {len(at_s)} {what} in {minutes} min, {len(at_s) - warm} after the warm-up "
            f"({warmup:.0f} s): run longer or {advice}"
        )
    return warm


def growth_figures(samples: list[dict[str, Sample]], warm: int, names: tuple[str, ...]) -> dict[str, Any]:
    """Each process's growth from the first sample and from sample ``warm`` (after the warm-up) to the
    last; the largest of each figure over the processes. ``fd_rise_after_warmup``: the most descriptors
    any process held above its count at sample ``warm`` at any later sample (a session that came or
    went and left a link behind shows here even if a later one closed another)."""
    last = samples[-1]
    growth = {name: _growth(samples[0][name], last[name]) for name in names}
    warmed = {name: _growth(samples[warm][name], last[name]) for name in names}
    trends = {name: _trend([s[name].rss_mb for s in samples[warm:]]) for name in names}
    rise = {name: max(s[name].fds for s in samples[warm:]) - samples[warm][name].fds for name in names}
    return {
        "fd_rise_after_warmup": max(rise.values()),
        "fd_rise_by_process": rise,
        "rss_growth_mb": round(max(g["rss_mb"] for g in growth.values()), 2),
        "fd_growth": max(g["fds"] for g in growth.values()),
        "thread_growth": max(g["threads"] for g in growth.values()),
        "rss_growth_mb_after_warmup": round(max(g["rss_mb"] for g in warmed.values()), 2),
        "fd_growth_after_warmup": max(g["fds"] for g in warmed.values()),
        "thread_growth_after_warmup": max(g["threads"] for g in warmed.values()),
        "growth_by_process": growth,
        "growth_by_process_after_warmup": warmed,
        "rss_trend_mb_after_warmup": round(max(trends.values()), 2),
        "rss_trend_by_process": {name: round(v, 2) for name, v in trends.items()},
    }


def _trend(rss_mb: list[float]) -> float:
    """The rise of the least-squares line through ``rss_mb`` from its first sample to its last: a leak
    rises, a sawtooth (a buffer that fills and is freed, as each split log file's MCAP index) moves the
    last sample but not the line."""
    if len(rss_mb) < 2:
        return 0.0
    return statistics.linear_regression(range(len(rss_mb)), rss_mb).slope * (len(rss_mb) - 1)


def machine_figures(wall: float, load_start: tuple[float, ...], cpu_percent: float) -> dict[str, Any]:
    """The run's wall time and how busy the machine was."""
    return {
        "wall_s": round(wall, 1),
        "load_average_start": [round(v, 2) for v in load_start],
        "load_average_end": [round(v, 2) for v in os.getloadavg()],
        "machine_cpu_percent": cpu_percent,
        "cpus": os.cpu_count(),
    }


def _growth(first: Sample, last: Sample) -> dict[str, Any]:
    return {
        "rss_mb": round(last.rss_mb - first.rss_mb, 2),
        "fds": last.fds - first.fds,
        "threads": last.threads - first.threads,
    }


def sample(process: Any) -> Sample:
    with process.oneshot():
        return Sample(process.memory_info().rss / 1e6, process.num_fds(), process.num_threads())


def stop_process(proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def kill_all(procs: dict[str, subprocess.Popen[str]]) -> None:
    for proc in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait()
