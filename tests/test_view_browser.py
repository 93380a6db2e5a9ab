"""``lira-hw view`` in a real Foxglove app in a real browser: Foxglove Studio 1.48 (the last open-source
one, which offers only ``foxglove.websocket.v1``, as Lichtblick does) in headless Chromium, with the
project's layout, on a mock robot and on a replayed sim log. It checks what a person would look at:
connected, ``/scan`` listed with a rate, no problem with any schema, the scan drawn in the 3D panel
(which follows ``base_link``), the camera image and the policy's view shown; from the sim log also the
course and the path. The screenshots stay in the test's tmp dir (the sim lap's studio.png is
docs/foxglove-studio.png). Skipped, with the reason, where Chromium or npm is missing.
"""

from __future__ import annotations

import re
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import studio_app
from conftest import free_port, stop_all
from PIL import Image, ImageStat
from test_driver_node_process import bus_args, lira_hw

CONNECT = 150.0  # [s] the app loads a 56 MB bundle: on a loaded 2-core machine that takes a while
SHOWN = 60.0  # [s] for a panel to show what it should once connected
SCAN_PIXELS = 300  # of the scan's points in the 3D panel (the mock's ~400 points draw thousands)
SIM_SCAN_PIXELS = 25  # the simulated lidar sees only the obstacles: here ~10 points on the first one
COURSE_PIXELS = 300  # of the course's line, and of the path, in the 3D panel
IMAGE_SPREAD = 40  # standard deviation of an image panel's red channel that only a drawn image reaches
LAP_TICKS = 160  # 32 s of simulated time
QUIET = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}


@pytest.fixture(scope="module")
def studio(tmp_path_factory) -> Iterator[tuple[str, Any]]:
    """The page's base URL and a browser context, for both tests (the second load is quicker)."""
    work = tmp_path_factory.mktemp("studio")
    with studio_app.browser(work / "profile") as context:  # the browser first: no fetch without one
        modules = studio_app.bundle()
        with studio_app.serving(modules, work) as base:
            yield base, context


def _open(studio: tuple[str, Any], view_port: int) -> Any:
    base, context = studio
    page = context.new_page()
    page.goto(studio_app.app_url(base, view_port), wait_until="commit")
    return page


def _until(check: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while not (result := check()):
        assert time.monotonic() < deadline, f"the app did not show {what} within {timeout:.0f} s"
        time.sleep(1.0)
    return result


def _connected(page: Any, robot: str) -> None:
    """The data source names the server ("lira-hw <robot>") once the WebSocket is open."""
    page.get_by_text(f"lira-hw {robot}").wait_for(timeout=CONNECT * 1000)


def _rate(page: Any, topic: str) -> float | None:
    """The rate the topic list shows for ``topic`` [Hz], None while it shows none."""
    field = page.locator(f'[data-topic="{topic}"][data-topic-stat="frequency"]')
    if field.count() == 0:
        return None
    match = re.match(r"([\d.]+) Hz", field.first.inner_text())
    return float(match[1]) if match else None


def _panel(page: Any, title: str) -> Any:
    """The panel whose toolbar shows ``title``."""
    return page.locator(".mosaic-window").filter(has=page.get_by_text(title, exact=True)).first


def _shot(panel: Any, path: Path) -> Image.Image:
    panel.screenshot(path=str(path))
    return Image.open(path).convert("RGB")


Colour = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]  # r, g, b -> which pixels


def _pixels(image: Image.Image, like: Colour) -> int:
    """How many pixels of the 3D view are ``like`` a colour: not its toolbar, nor the buttons on its right."""
    rgb = np.asarray(image, dtype=np.int16)[40:, :-60]
    return int(np.count_nonzero(like(rgb[..., 0], rgb[..., 1], rgb[..., 2])))


def _scan(r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The scan's points, in the layout's cyan (#00c8ff)."""
    return (r < 40) & (g > 180) & (b > 220)


def _course(r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The course's painted centre line: black (obstacles a dark grey)."""
    top, bottom = np.maximum(np.maximum(r, g), b), np.minimum(np.minimum(r, g), b)
    return (top < 60) & (top - bottom < 12)


def _blue(r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The odometry's path, in the layout's blue (#3ca0ff)."""
    return (r > 40) & (r < 110) & (g > 130) & (g < 180) & (b > 220)


def _images_shown(page: Any, tmp_path: Path) -> None:
    """The camera panel and the policy's view each draw an image: the spread of its grey levels is far
    above a panel's "Waiting for images" (seen: 27 waiting under Studio's tooltip, 50-80 drawn)."""
    for topic, name in (("/image/compressed", "camera.png"), ("/image", "policy_view.png")):
        panel, shot = _panel(page, topic), tmp_path / name
        drawn = lambda p=panel, f=shot: ImageStat.Stat(_shot(p, f)).stddev[0] > IMAGE_SPREAD  # noqa: E731
        _until(drawn, SHOWN, f"an image on {topic}")


def _no_schema_problem(page: Any) -> None:
    page.get_by_text("Problems", exact=True).click()
    text = page.inner_text("body")
    page.get_by_text("Topics", exact=True).click()
    assert "Failed to parse" not in text and "No problems found" in text, text[:2000]


def test_a_mock_robot_in_foxglove_studio(studio, bus_config, tmp_path) -> None:
    port = free_port()
    args = bus_args(bus_config)
    driver = lira_hw("up", "--backend", "mock", "--set", "gamepad.enabled=false", *args, **QUIET)
    view = lira_hw("view", "--port", str(port), *args, **QUIET)
    try:
        page = _open(studio, port)
        _connected(page, bus_config["robot"]["name"])
        three_d = _panel(page, "3D")
        _until(lambda: _pixels(_shot(three_d, tmp_path / "3d.png"), _scan) > SCAN_PIXELS, SHOWN, "the scan")
        _images_shown(page, tmp_path)
        rate = _until(lambda: _rate(page, "/scan"), SHOWN, "a rate for /scan")
        _no_schema_problem(page)
        page.screenshot(path=str(tmp_path / "studio.png"))
    finally:
        assert not stop_all(view, driver), "a process did not stop on SIGTERM"
    assert 5.0 < rate < 20.0  # the mock lidar's 10 Hz


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory, policy_dir) -> tuple[Any, Path]:
    """A short simulated teaching lap (the scripted teacher, LIRA deciding), recorded: (config, log)."""
    from lira_hw import config as config_mod
    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import make_strategy
    from tools.teaching.laps import run_lap

    sets = [f"bus.port={free_port()}", "robot.name=studiosim", "sim.length=12", "sim.obstacles=2"]
    config = config_mod.load(None, sets)  # obstacles close by, for the scan to hit
    policies = load_policy_set(policy_dir, config)
    strategy = make_strategy("lira", policies.experts, policies.novice, config)
    path = tmp_path_factory.mktemp("logs") / "lap.mcap"
    run_lap(config, strategy, teaching=True, record=path, max_ticks=LAP_TICKS)
    return config, path


def test_a_replayed_sim_lap_in_foxglove_studio(studio, sim_log, tmp_path) -> None:
    """The app is open before the replay starts, as a person watching a log would have it."""
    config, log = sim_log
    port = free_port()
    args = bus_args(config)
    view = lira_hw("view", "--port", str(port), *args, **QUIET)
    replay = None
    try:
        page = _open(studio, port)
        _connected(page, config["robot"]["name"])
        replay = lira_hw("replay", str(log), "--rate", "2", *args, **QUIET)
        three_d = _panel(page, "3D")
        wanted = {
            "scan": (_scan, SIM_SCAN_PIXELS),
            "course": (_course, COURSE_PIXELS),
            "path": (_blue, COURSE_PIXELS),
        }
        most = dict.fromkeys(wanted, 0)  # each is seen at some moment, as a person watching sees it

        def drawn() -> bool:
            shot = _shot(three_d, tmp_path / "3d.png")
            for name, (colour, _) in wanted.items():
                most[name] = max(most[name], _pixels(shot, colour))
            return all(most[name] > enough for name, (_, enough) in wanted.items())

        try:
            _until(drawn, SHOWN, "the scan, the course and the path")
        except AssertionError as failed:
            raise AssertionError(f"{failed}: most pixels seen {most}") from None
        _images_shown(page, tmp_path)
        _until(lambda: _rate(page, "/scan"), SHOWN, "a rate for /scan")
        _no_schema_problem(page)
        page.screenshot(path=str(tmp_path / "studio.png"))
    finally:
        assert not stop_all(replay, view), "a process did not stop on SIGTERM"
