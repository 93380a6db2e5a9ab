"""The teach node's time source: wall ticks, sim ticks, and auto switching once, never back on silence."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import wait_for

from lira_hw import bus, msgs
from lira_hw.interfaces import Scan
from lira_hw.time_source import TimeSource


def test_wall_ticks_at_the_period_and_ages_by_arrival(bus_config) -> None:
    with bus.open_session(bus_config) as session:
        source = TimeSource("wall", session.latest("clock"), 0.05)
        stop = threading.Event()
        ticks = [t for t in (source.next_tick(stop) for _ in range(40)) if t is not None][:3]
        assert len(ticks) == 3 and ticks[0] <= ticks[1] <= ticks[2] and not source.sim
        assert abs(ticks[0] - time.time()) < 60  # epoch seconds


def test_auto_follows_the_first_clock_and_stays_on_sim_time_through_silence(bus_config) -> None:
    with bus.open_session(bus_config) as session, bus.open_session(bus_config) as peer:
        source = TimeSource("auto", session.latest("clock"), 0.05)
        stop = threading.Event()
        assert source.next_tick(stop) is not None and not source.sim  # no clock yet: the wall's
        clock = peer.publisher("clock")
        assert wait_for(lambda: clock.matched)
        clock.put(msgs.clock_msg(42.0))
        stamps = [source.next_tick(stop) for _ in range(20)]
        assert 42.0 in stamps and source.sim
        silent = [source.next_tick(stop) for _ in range(10)]  # 0.5 s without a clock: a paused sim
        assert silent == [None] * 10 and source.sim
        clock.put(msgs.clock_msg(42.2))
        assert wait_for(lambda: source.next_tick(stop) == pytest.approx(42.2))
        late = session.latest("scan")
        assert source.age(
            late, msgs.scan_to_msg(Scan(41.9, 0.0, 0.1, np.ones(3, np.float32))), 42.2
        ) == pytest.approx(0.3)
