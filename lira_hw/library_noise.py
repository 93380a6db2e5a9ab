"""Loading TensorFlow and PyBullet without their start-up noise on stderr, and nothing else hidden.

Both print from C when they load: PyBullet its build time, TensorFlow (whatever
``TF_CPP_MIN_LOG_LEVEL`` says) absl's pre-init warning and ``E0000 ... Unable to register cuDNN
factory`` lines, which read as errors on a robot with no GPU. ``filtered()`` sends file descriptor 2
through a small filter process while they load: it drops the lines of ``NOISE`` and passes every other
line at once (lira-hw's own warnings, a real error). A process of its own, not a thread, so that a
library that aborts the interpreter mid-import loses none of its last words: the filter reads the pipe
to its end. With ``LIRA_HW_LIBRARY_LOGS=1`` (``lira-hw -v`` sets it) nothing is filtered.

Run as a script, this file is that filter: stdin to stdout less the noise (stdlib only, started
with ``python -I -S``).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from types import ModuleType

SHOW = "LIRA_HW_LIBRARY_LOGS"  # "1": the libraries' start-up logs are shown, not filtered
_TF_HEADER = rb"(?:\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+: [IWE] \S+/|[IWE]\d{4} \d\d:\d\d:\S+ +\d+ )"
NOISE = re.compile(
    rb"pybullet build time: \w{3} [ \d]\d \d{4} \d\d:\d\d:\d\d"
    rb"|WARNING: All log messages before absl::InitializeLog\(\) is called are written to STDERR"
    rb"|" + _TF_HEADER + rb"cuda_(?:dnn|blas|fft)\.cc:\d+\] Unable to register cu\w+ factory: "
    rb"Attempting to register factory for plugin cu\w+ when one has already been registered"
    rb"|" + _TF_HEADER + rb"cuda_driver\.cc:\d+\] failed call to cuInit: .*"
)  # each a whole line; the CUDA ones are TensorFlow's probe of a GPU that CUDA_VISIBLE_DEVICES="" hides
DRAIN = 5.0  # [s] at most to wait for the filter to pass on the last lines once the libraries loaded
_lock = threading.RLock()
_depth = 0  # filtered() blocks open (in the thread holding _lock)


def is_noise(line: bytes) -> bool:
    """True for a line (with or without its newline) that ``filtered()`` drops."""
    return NOISE.fullmatch(line.rstrip(b"\r\n")) is not None


def quiet_import(name: str) -> ModuleType:
    """``importlib.import_module(name)``, through the filter when it loads (not once it is loaded)."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    with filtered():
        return importlib.import_module(name)


@contextlib.contextmanager
def filtered() -> Iterator[None]:
    """Within the block, stderr (fd 2, C's writes too) goes through the noise filter; order is kept.

    Without a filter where ``SHOW`` asks so, or where fd 2 or a filter process cannot be had; an inner
    block (or another thread's, which waits for this one) adds no second filter.
    """
    global _depth
    with _lock:
        child = None if _depth or os.environ.get(SHOW) == "1" else _start_filter()
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
            if child is not None:
                _stop_filter(*child)


def _start_filter() -> tuple[subprocess.Popen[bytes], int] | None:
    """The filter process with fd 2 now writing to it, and the saved fd of the real stderr; or None."""
    if not sys.executable or not os.path.isfile(__file__):  # no interpreter or no script to run
        return None
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to filter
        return None
    read, write = os.pipe()
    try:
        with os.fdopen(read, "rb", buffering=0) as source:
            child = subprocess.Popen(
                [sys.executable, "-I", "-S", __file__],
                stdin=source,
                stdout=saved,
                stderr=saved,
                start_new_session=True,  # a Ctrl-C in the terminal stops the command, not its filter
            )
    except OSError:
        os.close(write)
        os.close(saved)
        return None
    os.dup2(write, 2)
    os.close(write)
    return child, saved


def _stop_filter(child: subprocess.Popen[bytes], saved: int) -> None:
    sys.stderr.flush()
    os.dup2(saved, 2)  # the pipe's last writer here closed: the filter reads to its end and exits
    os.close(saved)
    with contextlib.suppress(subprocess.TimeoutExpired):
        child.wait(DRAIN)  # a process started in the block may hold the pipe: it finishes later


def _filter() -> None:
    """stdin to stdout, a line at a time, without the noise, to the end of stdin."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    source, sink = sys.stdin.buffer, sys.stdout.buffer
    for line in iter(source.readline, b""):
        if not is_noise(line):
            sink.write(line)
            sink.flush()


if __name__ == "__main__":
    _filter()
