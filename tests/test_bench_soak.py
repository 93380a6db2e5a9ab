"""``bench soak``'s growth figures: growth counts from the first lap; after the warm-up it is reported
beside, so a warm-up that levels off can be told from a leak."""

from __future__ import annotations

import argparse

import pytest

from tools.bench.soak import PROCESSES, Watch, _result
from tools.bench.soak_watch import Sample

CHECKED = {"ticks": 1000, "lost_decisions": 0}


def _watch(rss_of_lap) -> Watch:
    """20 laps of a minute each; ``rss_of_lap(name, lap)`` is each process's memory at the lap's end."""
    watch = Watch()
    for lap in range(20):
        watch.laps.append({"lap": lap + 1, "at_s": 60.0 * (lap + 1), "done": True, "timeouts": 0})
        watch.laps[-1]["novice_points"] = 300
        watch.at_lap_end.append({name: Sample(rss_of_lap(name, lap), 20, 15) for name in PROCESSES})
    return watch


def _soak(watch: Watch) -> dict:
    return _result(argparse.Namespace(minutes=20.0, length=0.0), watch, CHECKED, 1200.0, (1.0, 1.0, 1.0), 50)


def test_a_warm_up_that_levels_off_is_growth_and_shows_as_none_after_the_warm_up():
    # the recorder as measured: +2 MB a lap for its first four laps (4 min of 20), then flat
    result = _soak(_watch(lambda name, lap: 80.0 + 2.0 * min(lap, 4) if name == "recorder" else 100.0))
    assert result["warmup_s"] == 300.0 and result["warmup_laps"] == 4
    assert result["rss_growth_mb"] == 8.0
    assert result["growth_by_process"]["recorder"]["rss_mb"] == 8.0
    assert result["rss_growth_mb_after_warmup"] == 0.0


def test_a_leak_shows_both_from_the_first_lap_and_after_the_warm_up():
    result = _soak(_watch(lambda name, lap: 100.0 + 0.5 * lap if name == "driver" else 80.0))
    assert result["rss_growth_mb"] == pytest.approx(0.5 * 19)
    assert result["rss_growth_mb_after_warmup"] == pytest.approx(0.5 * (19 - 4))
    assert result["growth_by_process_after_warmup"]["driver"]["rss_mb"] == pytest.approx(7.5)
    assert result["thread_growth"] == 0 and result["fd_growth"] == 0


def test_the_hw_soak_passes_on_no_growth_after_warm_up_and_fails_on_a_long_coast():
    from lira_hw import config as config_mod
    from tools.bench import soak_hw

    watch = soak_hw.Watch(coasts=[0.0, 0.52, 0.1])
    for i in range(12):  # a rejoin every 5 minutes of an hour, the recorder warming up in the first 15
        watch.at_s.append(300.0 * i + 30.0)
        rss = {"driver": 100.0, "recorder": 80.0 + 2.0 * min(i, 3)}
        watch.at_rejoin.append({name: Sample(rss[name], 30, 12) for name in soak_hw.PROCESSES})
    args = argparse.Namespace(minutes=60.0)
    config = config_mod.defaults()
    result = soak_hw._result(args, config, watch, CHECKED, 3600.0, (1.0, 1.0, 1.0), 50)
    assert result["rss_growth_mb"] == 6.0 and result["rss_growth_mb_after_warmup"] == 0.0
    assert result["longest_coast_s"] == 0.52 and result["coast_limit_s"] == 0.6
    assert soak_hw.ok(result)
    watch.coasts.append(0.9)  # the base kept going after the teach node left: the watchdog failed
    assert not soak_hw.ok(soak_hw._result(args, config, watch, CHECKED, 3600.0, (1.0,) * 3, 50))


def test_the_hw_soak_tells_a_sawtooth_from_a_leak_by_its_trend():
    from lira_hw import config as config_mod
    from tools.bench import soak_hw

    def soak(recorder_rss) -> dict:
        watch = soak_hw.Watch(coasts=[0.1])
        for i in range(20):  # a rejoin every 3 minutes of an hour
            watch.at_s.append(180.0 * i + 30.0)
            rss = {"driver": 100.0, "recorder": recorder_rss(i)}
            watch.at_rejoin.append({name: Sample(rss[name], 30, 12) for name in soak_hw.PROCESSES})
        args = argparse.Namespace(minutes=60.0)
        return soak_hw._result(args, config_mod.defaults(), watch, CHECKED, 3600.0, (1.0,) * 3, 50)

    # each split log file's index filling and freed: 80 -> 89 MB and back, the last sample at a peak
    sawtooth = soak(lambda i: 80.0 + 3.0 * (i % 4))
    assert sawtooth["rss_growth_mb_after_warmup"] > 5 and sawtooth["rss_trend_mb_after_warmup"] <= 1.5
    assert soak_hw.ok(sawtooth)
    leak = soak(lambda i: 80.0 + 3.0 * (i % 4) + 0.6 * i)  # the sawtooth on a rising floor
    assert leak["rss_trend_by_process"]["recorder"] > 5
    assert not soak_hw.ok(leak)


def test_a_soak_too_short_to_measure_growth_after_its_warm_up_is_refused_with_what_to_change():
    from lira_hw.errors import LiraError
    from tools.bench.soak_watch import after_warmup

    assert after_warmup([60.0 * i for i in range(1, 21)], 20.0, "laps", "shorten --length") == 4
    with pytest.raises(
        LiraError, match=r"only 3 rejoins in 60\.0 min, 1 after the warm-up .*lower --leave-every"
    ):
        after_warmup([300.0, 600.0, 1000.0], 60.0, "rejoins", "lower --leave-every")


def test_a_descriptor_left_by_one_rejoin_after_the_warm_up_fails_both_soaks_even_if_one_closes_later():
    from lira_hw import config as config_mod
    from tools.bench import soak_hw
    from tools.bench.soak import passed

    def leaking(lap: int) -> int:  # one link left at lap 8, another process's descriptor closed at lap 15
        return 20 + (lap >= 8) - (lap >= 15)

    watch = _watch(lambda name, lap: 100.0)
    for lap, samples in enumerate(watch.at_lap_end):
        samples["driver"] = Sample(100.0, leaking(lap), 15)
    result = _soak(watch)
    assert result["fd_growth"] == 0 and result["fd_rise_after_warmup"] == 1
    assert result["fd_rise_by_process"] == {"driver": 1, "teach": 0, "recorder": 0}
    assert len(result["fds_by_lap"]["driver"]) == 20  # every lap: every rejoin
    assert passed(_soak(_watch(lambda name, lap: 100.0))) and not passed(result)

    hw = soak_hw.Watch(coasts=[0.1])
    for i in range(20):
        hw.at_s.append(180.0 * i + 30.0)
        hw.at_rejoin.append({name: Sample(100.0, leaking(i), 12) for name in soak_hw.PROCESSES})
    args, config = argparse.Namespace(minutes=60.0), config_mod.defaults()
    assert not soak_hw.ok(soak_hw._result(args, config, hw, CHECKED, 3600.0, (1.0,) * 3, 50))
