"""The backend registry: entry points, not names in the core; a third-party backend installs as a package."""

from __future__ import annotations

import ast
import importlib.metadata
from pathlib import Path

import pytest

from lira_hw import backends
from lira_hw.config import defaults
from lira_hw.errors import DriverNotAvailable

ROOT = Path(__file__).resolve().parents[1]


def test_hw_and_sim_come_from_the_entry_point_group() -> None:
    names = {ep.name for ep in importlib.metadata.entry_points(group=backends.ENTRY_POINT_GROUP)}
    assert {"hw.base", "hw.lidar", "hw.camera", "hw.gamepad", "sim.base", "sim.node"} <= names
    assert backends.BACKENDS["hw"]["base"] == "drivers.rosbot:open_base"
    assert backends.names() == ("hw", "mock", "sim")
    assert backends.EXTRAS == {"hw": "lira-hw[hw]", "sim": "lira-hw[sim]"}


def test_the_core_imports_or_names_no_drivers_sim_or_tools_module() -> None:
    for path in sorted((ROOT / "lira_hw").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                # a module named in a string (import_module, a command table), or a sim key
                names = [node.value] if node.value.startswith(("drivers.", "sim.", "tools.")) else []
            for name in names:
                assert not name.startswith(("drivers", "sim", "tools")), (
                    f"{path.relative_to(ROOT)} names {name}"
                )


def _install(site: Path, entries: str) -> None:
    """A third-party package as pip would leave it: its module and a dist-info with entry points."""
    (site / "acme_lidar.py").write_text(
        "from lira_hw.mock import MockLidar\n\nclass AcmeLidar(MockLidar):\n    pass\n"
    )
    (site / "acme_camera.py").write_text("import acme_vendor_sdk  # not installed\n")
    info = site / "acme_lira-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: acme-lira\nVersion: 1.0\nProvides-Extra: acme\n"
    )
    (info / "entry_points.txt").write_text(f"[{backends.ENTRY_POINT_GROUP}]\n{entries}")


def test_a_third_party_backend_installs_as_a_package(tmp_path, monkeypatch) -> None:
    _install(tmp_path, "acme.lidar = acme_lidar:AcmeLidar\nacme.camera = acme_camera:Camera\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registered, extras = backends._registered()
    monkeypatch.setattr(backends, "BACKENDS", registered)
    monkeypatch.setattr(backends, "EXTRAS", extras)
    assert "acme" in backends.names() and extras["acme"] == "acme-lira[acme]"
    with backends.open_device("acme", "lidar", defaults()) as lidar:
        assert type(lidar).__name__ == "AcmeLidar" and len(lidar.read(1.0).ranges) > 0
    with pytest.raises(DriverNotAvailable, match=r"acme camera needs acme_vendor_sdk; .*'acme-lira\[acme\]'"):
        backends.device_class("acme", "camera")


def test_a_missing_extra_names_what_to_install(monkeypatch) -> None:
    monkeypatch.setitem(backends.BACKENDS, "sim", {**backends.BACKENDS["sim"], "lidar": "pybullet_gone:X"})
    with pytest.raises(
        DriverNotAvailable, match=r"sim lidar needs pybullet_gone; .*pip install 'lira-hw\[sim\]'"
    ):
        backends.device_class("sim", "lidar")
