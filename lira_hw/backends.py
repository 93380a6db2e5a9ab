"""Backend registry: a backend name maps each device kind to a ``module:Class`` imported lazily.

Backends are found through the entry-point group ``lira_hw.backends`` (as python-can's
``can.interface`` and gpiozero's ``gpiozero_pin_factories``): an entry ``<backend>.<kind> =
"module:Class"`` offers a device, ``<backend>.node = "module:function"`` a node that runs the backend
instead of the driver node (the simulator, which also owns the clock), ``<backend>.flags =
"module:FLAGS"`` its own options of ``lira-hw up`` (``Flags``). This package registers ``hw``
and ``sim`` in its pyproject.toml; a third-party backend installs as a package with its own entries.
The core knows only its ``mock`` backend. The onboard driver node imports only what the chosen
backend needs, so it never pulls in TensorFlow or PyBullet, and a missing optional dependency becomes
one ``DriverNotAvailable`` naming the extra. A device entry names a class, which offers
``from_config(config, **kwargs)``, or a function ``(config, **kwargs) -> Device`` that chooses one
(the ROSbot base: the driver of the firmware that answers).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from lira_hw.config import Config
from lira_hw.errors import DriverNotAvailable
from lira_hw.interfaces import Device

ENTRY_POINT_GROUP = "lira_hw.backends"
NODE = "node"  # the entry of a backend that runs as its own node
FLAGS = "flags"  # the entry of a backend's own options of ``lira-hw up``: a ``Flags``


@dataclass(frozen=True)
class Flags:
    """A backend's own options of ``lira-hw up`` (``<backend>.flags = "module:FLAGS"``): added to the
    command line, turned into config keys (``overrides``) and keyword options of the backend's node."""

    add_arguments: Callable[[argparse.ArgumentParser], None]
    overrides: Callable[[argparse.Namespace], dict[str, Any]]
    node_options: Callable[[argparse.Namespace], dict[str, Any]] = lambda args: {}
    simulated: bool = False  # runs on simulated time: a bus of its own unless --join


def _registered() -> tuple[dict[str, dict[str, str]], dict[str, str]]:
    """Every backend's ``{kind: "module:Class"}`` from the installed entry points, and the pip
    requirement that brings each backend's dependencies (``lira-hw[hw]``) where its package has one."""
    backends: dict[str, dict[str, str]] = {
        "mock": {
            "base": "lira_hw.mock:MockBase",
            "lidar": "lira_hw.mock:MockLidar",
            "camera": "lira_hw.mock:MockCamera",
            "gamepad": "lira_hw.mock:MockGamepad",
        }
    }
    extras: dict[str, str] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        backend, _, kind = ep.name.partition(".")
        backends.setdefault(backend, {})[kind] = ep.value
        dist = ep.dist
        if dist is not None and backend in (dist.metadata.get_all("Provides-Extra") or ()):
            extras[backend] = f"{dist.name}[{backend}]"
    return backends, extras


BACKENDS, EXTRAS = _registered()


def names() -> tuple[str, ...]:
    """The names of every registered backend (for ``--backend`` choices)."""
    return tuple(sorted(BACKENDS))


def _load(backend: str, kind: str) -> Any:
    try:
        target = BACKENDS[backend][kind]
    except KeyError:
        known = ", ".join(sorted(BACKENDS))
        stale = "; none is registered: reinstall lira-hw (pip install -e .)" if len(BACKENDS) == 1 else ""
        raise DriverNotAvailable(f"no {kind} in backend {backend!r} (backends: {known}{stale})") from None
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        extra = EXTRAS.get(backend)
        hint = f"; install it with: pip install '{extra}'" if extra else ""
        raise DriverNotAvailable(f"{backend} {kind} needs {exc.name or exc}{hint}") from None
    return getattr(module, attr)


def device_class(backend: str, kind: str) -> type[Device] | Callable[..., Device]:
    """The class (or opening function) that implements ``kind`` for ``backend``, imported now."""
    return _load(backend, kind)


def node_runner(backend: str) -> Callable[..., int] | None:
    """The function that runs ``backend`` as its own node instead of the driver node, or None."""
    return _load(backend, NODE) if NODE in BACKENDS.get(backend, {}) else None


def flags() -> dict[str, Flags]:
    """Every backend's own ``lira-hw up`` options by backend name, imported now (small modules)."""
    return {name: _load(name, FLAGS) for name, entries in sorted(BACKENDS.items()) if FLAGS in entries}


def open_device(backend: str, kind: str, config: Config, **kwargs: Any) -> Device:
    """Open the ``kind`` device of ``backend`` as the config says."""
    target = device_class(backend, kind)
    if not isinstance(target, type):  # a function that opens the right class
        return target(config, **kwargs)
    from_config = getattr(target, "from_config", None)
    return from_config(config, **kwargs) if from_config else target(**kwargs)
