"""A real Foxglove app in a real browser for the suite: Foxglove Studio 1.48 (the prebuilt bundle of npm
``@foxglove/studio-base``, with React 17), on the page of tests/studio/, in Debian's Chromium driven
headless by Playwright.

The bundle is fetched once with npm into ``~/.cache/lira-hw/`` (``$XDG_CACHE_HOME`` if set), never into
the repository; the page, the bundle and the layout are served from loopback by a small HTTP server.
The layout is docs/foxglove-layout.json, made for the Foxglove app; Studio 1.x opens it as it is but for
its image panels (the camera, the policy's view): Studio's is ``ImageViewPanel`` (the app's ``Image``
came later), so those are renamed for it.
What cannot be had here (Chromium, npm, Playwright, the registry) is a ``pytest.skip`` naming it.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import json
import os
import shutil
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import pytest

PACKAGES = ("@foxglove/studio-base@1.48.0", "react@17.0.2", "react-dom@17.0.2")  # exact, as tested
CHROMIUM = "/usr/bin/chromium"  # Debian's; Playwright's own browser download cannot be had here
# a closed network: without these Chromium stalls on its own services
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
PAGE = Path(__file__).parent / "studio"
LAYOUT = Path(__file__).parents[1] / "docs" / "foxglove-layout.json"
IMAGE, STUDIO_IMAGE = "Image!", "ImageViewPanel!"  # the Foxglove app's image panel, and Studio 1.x's


def cache_dir() -> Path:
    """Where the bundle is kept between runs: outside the repository."""
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "lira-hw" / "foxglove-studio-1.48.0"


def bundle() -> Path:
    """The ``node_modules`` holding Studio's bundle and React, fetched with npm the first time."""
    modules = cache_dir() / "node_modules"
    if (modules / "@foxglove/studio-base/assets/index.js").is_file():
        return modules
    npm = shutil.which("npm")
    if npm is None:
        pytest.skip("npm is not installed: it fetches Foxglove Studio's bundle (apt-get install npm)")
    command = [npm, "install", "--prefix", str(cache_dir()), "--no-save", "--no-package-lock"]
    command += ["--ignore-scripts", "--no-audit", "--no-fund", *PACKAGES]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        pytest.skip(f"npm did not fetch {', '.join(PACKAGES)} within 10 min")
    if done.returncode != 0:
        pytest.skip(f"npm could not fetch {', '.join(PACKAGES)}: {done.stderr.strip()[-300:]}")
    return modules


class _Files(http.server.SimpleHTTPRequestHandler):
    """The page at /, the bundle under /assets, React under /react and /react-dom, the layout."""

    extensions_map: ClassVar[dict[str, str]] = {
        **http.server.SimpleHTTPRequestHandler.extensions_map,
        ".wasm": "application/wasm",
    }

    def __init__(self, *args: Any, modules: Path, layout: Path, **kwargs: Any) -> None:
        self.modules, self.layout = modules, layout
        super().__init__(*args, directory=str(PAGE), **kwargs)

    def translate_path(self, path: str) -> str:
        path = path.split("?", 1)[0]
        if path == "/layout.json":
            return str(self.layout)
        for prefix, root in (
            ("/assets/", self.modules / "@foxglove/studio-base/assets"),
            ("/react/", self.modules / "react"),
            ("/react-dom/", self.modules / "react-dom"),
        ):
            if path.startswith(prefix):
                return str(root / path.removeprefix(prefix))
        return super().translate_path(path)

    def log_message(self, format: str, *args: Any) -> None:
        pass


def studio_layout() -> dict[str, Any]:
    """docs/foxglove-layout.json for Studio 1.x: each image panel as its ``ImageViewPanel``."""
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    for name in [name for name in panels if name.startswith(IMAGE)]:
        image = panels.pop(name)
        panels[name.replace(IMAGE, STUDIO_IMAGE)] = {"cameraTopic": image["imageMode"]["imageTopic"]}
    layout["layout"] = json.loads(json.dumps(layout["layout"]).replace(f'"{IMAGE}', f'"{STUDIO_IMAGE}'))
    return layout


@contextlib.contextmanager
def serving(modules: Path, workdir: Path) -> Iterator[str]:
    """The page served on a loopback port (its layout written in ``workdir``): yields its base URL."""
    layout = workdir / "layout.json"
    layout.write_text(json.dumps(studio_layout()))
    handler = functools.partial(_Files, modules=modules, layout=layout)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def browser(profile: Path) -> Iterator[Any]:
    """A headless Chromium context with a fresh profile in ``profile``, at 1600x1000."""
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium; .ci/run installs it)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright comes with lira-hw[dev]")
    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile),
            executable_path=CHROMIUM,
            headless=True,
            args=list(FLAGS),
            viewport={"width": 1600, "height": 1000},
        )
        try:
            yield context
        finally:
            context.close()


def app_url(base: str, view_port: int) -> str:
    """Studio's deep link: connect to the view on ``view_port`` and open the lira-hw layout."""
    return f"{base}/?ds=foxglove-websocket&ds.url=ws://127.0.0.1:{view_port}&layoutId=lira"
