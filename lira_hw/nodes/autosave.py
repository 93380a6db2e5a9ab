"""Nothing taught is lost: the teach node's novice saved atomically while teaching, and resumed on start.

``teach --save DIR`` hands each tick to an ``Autosaver``. It saves when the person finishes a
correction (the first tick after a run of human labels, which is how a query gets answered) and every
``teach.autosave`` seconds while the novice changed, so a crash loses at most that. The tick thread
only copies the novice's data (microseconds); a background thread builds and writes the policy set,
so a save never holds up the 5 Hz loop. A newer snapshot replaces one still waiting, so saves never
queue up. ``resume`` makes a new teach node start from what was saved.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw.config import Config
from lira_hw.learning.policy import GPPolicy
from lira_hw.learning.policy_set import PolicySet, load_policy_set, save_policy_set

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Snapshot:
    """What the policies learnt, by name, at one tick: enough to rebuild them off the tick thread (the
    novice's data, and every doubt)."""

    arrays: dict[str, dict[str, np.ndarray]]
    reason: str


def resume(policies: str | Path, save: str | Path | None, config: Config) -> tuple[PolicySet, str]:
    """The set to teach from: the one saved in ``save`` when there is one, else ``policies``.

    A save cut short between its two renames left the previous set beside ``save``: it is put back.
    Returns the set and a line saying where it came from.
    """
    if save is not None:
        save = Path(save)
        _restore_interrupted(save)
        if save.exists():  # a set to resume; anything else there is refused before teaching starts
            found = load_policy_set(save, config)
            return found, f"resuming from {save} (novice: {found.novice.size} points)"
    found = load_policy_set(policies, config)
    return found, f"teaching from {policies} (novice: {found.novice.size} points)"


def _restore_interrupted(save: Path) -> None:
    """Put back a set moved aside by a save that was killed between its two renames."""
    old = sorted(save.parent.glob(f".{save.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if old and not save.exists():
        os.rename(old[-1], save)
        LOG.warning("a save to %s was cut short: restored the set it was replacing", save)
    for leftover in old[:-1] if save.exists() else []:
        shutil.rmtree(leftover, ignore_errors=True)


class Autosaver:
    """Saves ``experts`` and the live ``novice`` to ``path`` in the background; ``close()`` saves last."""

    def __init__(
        self, path: str | Path, experts: Sequence[GPPolicy], novice: GPPolicy, config: Config
    ) -> None:
        self.path = Path(path)
        self.experts = list(experts)
        self.novice = novice
        self.config = config
        self.every = float(config["teach"]["autosave"])
        self.saves = 0
        self.failures = 0
        self.last_ok = True  # whether the latest write succeeded
        self.save_times: list[float] = []  # [s] per background save, for the record
        self._changed = False  # labels since the last snapshot
        self._correcting = False  # the previous tick had a human label
        self._due = time.monotonic() + self.every
        self._cond = threading.Condition()
        self._pending: _Snapshot | None = None
        self._closing = False
        for tmp in self.path.parent.glob(f".{self.path.name}.tmp-*"):  # a killed save's unfinished copy
            shutil.rmtree(tmp, ignore_errors=True)
        self._thread = threading.Thread(target=self._loop, name="autosave", daemon=True)
        self._thread.start()

    # -- the tick thread

    def on_tick(self, tick: Any) -> None:
        """``TeachNode.on_tick``: note labels; ask for a save when a correction ends or the period is up."""
        decision = tick.decision
        labelled = decision is not None and decision.label is not None
        human = labelled and decision.label_source == "human"
        self._changed |= labelled
        if self._correcting and not human:
            self.request("the human's correction ended")
        elif self.every > 0 and time.monotonic() >= self._due and self._changed:
            self.request(f"{self.every:g} s since the last save")
        self._correcting = human

    def request(self, reason: str) -> None:
        """Snapshot the novice now (on the caller's thread) and have it written in the background."""
        learning = [p for p in self.experts if p.doubt is not None] + [self.novice]
        snapshot = _Snapshot({p.name: p.arrays() for p in learning}, reason)
        self._changed = False
        self._due = time.monotonic() + self.every
        with self._cond:
            self._pending = snapshot  # a snapshot still waiting is older: replace it
            self._cond.notify()

    # -- the saving thread

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closing)
                snapshot, self._pending = self._pending, None
            if snapshot is None:
                return
            self._write(snapshot)

    def _write(self, snapshot: _Snapshot) -> None:
        started = time.perf_counter()
        try:
            taught = snapshot.arrays
            experts = [e.like(taught[e.name]) if e.name in taught else e for e in self.experts]
            save_policy_set(self.path, experts, self.novice.like(taught[self.novice.name]), self.config)
        except Exception as exc:  # a full disk must not stop teaching: say it, try again next time
            self.failures += 1
            self.last_ok = False
            LOG.error("autosave to %s failed: %s", self.path, exc)
            return
        self.saves += 1
        self.last_ok = True
        self.save_times.append(time.perf_counter() - started)
        LOG.info(
            "saved the novice (%d points) to %s: %s",
            len(snapshot.arrays[self.novice.name]["X"]),
            self.path,
            snapshot.reason,
        )

    def close(self) -> None:
        """Save the novice as it is now, wait for the write, stop the thread."""
        self.request("teaching ended")
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join()
