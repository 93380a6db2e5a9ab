"""Backend registry: a backend name maps each device kind to a ``module:Class`` imported lazily.

The onboard driver node imports only what the chosen backend needs, so it never pulls in TensorFlow
or PyBullet, and a missing optional dependency becomes one ``DriverNotAvailable`` naming the extra.
Every device class offers ``from_config(config, **kwargs)``.
"""

from __future__ import annotations

import importlib
from typing import Any

from lira_hw.config import Config
from lira_hw.errors import DriverNotAvailable
from lira_hw.interfaces import Device

BACKENDS: dict[str, dict[str, str]] = {
    "mock": {
        "base": "lira_hw.mock:MockBase",
        "lidar": "lira_hw.mock:MockLidar",
        "camera": "lira_hw.mock:MockCamera",
        "gamepad": "lira_hw.mock:MockGamepad",
    },
    "hw": {
        "base": "drivers.rosbot:RosbotBase",
        "lidar": "drivers.rplidar:RPLidar",
        "camera": "drivers.camera:OpenCVCamera",
        "gamepad": "drivers.gamepad:PygameGamepad",
    },
    "sim": {
        "base": "sim.devices:SimBase",
        "lidar": "sim.devices:SimLidar",
        "camera": "sim.devices:SimCamera",
        "gamepad": "sim.teacher:TeacherGamepad",
    },
}

# The pip extra that brings what a backend needs.
EXTRAS: dict[str, str] = {"hw": "hw", "sim": "sim"}


def device_class(backend: str, kind: str) -> type[Device]:
    """The class that implements ``kind`` for ``backend``, imported now."""
    try:
        target = BACKENDS[backend][kind]
    except KeyError:
        known = ", ".join(BACKENDS)
        raise DriverNotAvailable(f"no {kind} in backend {backend!r} (backends: {known})") from None
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        extra = EXTRAS.get(backend)
        hint = f"; install it with: pip install 'lira-hw[{extra}]'" if extra else ""
        raise DriverNotAvailable(f"{backend} {kind} needs {exc.name or exc}{hint}") from None
    return getattr(module, class_name)


def open_device(backend: str, kind: str, config: Config, **kwargs: Any) -> Device:
    """Open the ``kind`` device of ``backend`` as the config says."""
    cls = device_class(backend, kind)
    from_config = getattr(cls, "from_config", None)
    return from_config(config, **kwargs) if from_config else cls(**kwargs)
