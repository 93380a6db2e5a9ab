"""Shared fixtures: an isolated bus per test (its own loopback port) and headless settings."""

from __future__ import annotations

import os
import socket

import pytest

from lira_hw import config as config_mod

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def bus_config(tmp_path) -> config_mod.Config:
    """The default config on a private rendezvous port and robot name, so parallel tests never cross."""
    return config_mod.load(
        None, [f"bus.port={free_port()}", f"robot.name=test{os.getpid()}", f"record.dir={tmp_path / 'logs'}"]
    )
