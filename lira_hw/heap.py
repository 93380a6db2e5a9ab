"""Hand freed heap back to the OS now and then, so a long-running node's resident memory is what it holds.

glibc keeps what a process frees: after a burst (a loaded machine, a recorder behind its messages) the
freed pages stay resident, spread over one arena per allocating thread, and zenoh and Python have many.
A burst of 84 MB in 2 kB messages, nearly all freed, stays resident until trimmed, then 5 MB remain.
``malloc_trim`` returns the free pages; where the C library is not glibc, nothing here does anything.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from functools import cache
from typing import Any

TRIM_EVERY = 10.0  # [s] between trims: the first in an 830 MB process took 2.8 ms, later ones ~0


@cache
def _malloc_trim() -> Any:
    """glibc's ``malloc_trim``, or None on another C library."""
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def trim() -> bool:
    """Return the heap's free pages to the OS; False where that cannot be done (not glibc)."""
    malloc_trim = _malloc_trim()
    if malloc_trim is None:
        return False
    malloc_trim(0)  # ctypes lets go of the GIL for the call
    return True


def trim_every(seconds: float = TRIM_EVERY) -> threading.Event:
    """Trim every ``seconds`` on a daemon thread until the returned event is set."""
    stop = threading.Event()
    if _malloc_trim() is not None:
        threading.Thread(target=_trim_until, args=(stop, seconds), name="heap-trim", daemon=True).start()
    return stop


def _trim_until(stop: threading.Event, seconds: float) -> None:
    while not stop.wait(seconds):
        trim()
