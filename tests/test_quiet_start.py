"""A first run reads clean: TensorFlow and PyBullet load without their start-up noise on stderr (the
pybullet build time, absl's pre-init warning, the ``E0000 ... cuDNN factory`` lines), while lira-hw's
own warnings, a library's real error and a crash's last words still show, and ``-v`` brings the
libraries' lines back."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

NOISE = ("pybullet build time", "absl::InitializeLog", "Unable to register", "cuInit", "E0000")

# what a command does: lira-hw's set-up for -v or not, then the seams where the libraries load
LOADS = """
import logging, sys
from lira_hw import cli
cli.prepare_libraries(int(sys.argv[1]))
from sim.physics import import_pybullet
import_pybullet()
if sys.argv[2] == "tensorflow":
    from lira_hw.learning.gp import import_gpflow
    import_gpflow()
    import tensorflow as tf
    tf.constant(1.0) + 1  # TensorFlow runs: its devices are up
logging.getLogger("lira_hw.test").warning("lira-hw's own warning")
"""

# what a library that dies while it loads leaves: a harmless line, a real error, then abort()
DIES = """
import os
from lira_hw import library_noise
with library_noise.filtered():
    os.write(2, b"pybullet build time: Jan 29 2025 23:17:20\\n")
    os.write(2, b"E0000 00:00:1798164375.484033 9589 cuda_dnn.cc:8310] cuDNN: a real error\\n")
    os.abort()
"""


def _stderr(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("TF_CPP_MIN_LOG_LEVEL", "LIRA_HW_LIBRARY_LOGS")}
    return subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True)


def test_tensorflow_and_pybullet_load_without_noise_on_stderr() -> None:
    run = _stderr(LOADS, "0", "tensorflow")
    assert run.returncode == 0, run.stderr
    assert run.stderr == "lira-hw's own warning\n"


def test_verbose_brings_the_libraries_lines_back() -> None:
    run = _stderr(LOADS, "1", "pybullet")
    assert run.returncode == 0, run.stderr
    assert "pybullet build time: " in run.stderr
    assert "lira-hw's own warning" in run.stderr


def test_a_real_error_and_a_crash_still_show() -> None:
    run = _stderr(DIES)
    assert run.returncode == -signal.SIGABRT
    assert run.stderr.splitlines() == [
        "E0000 00:00:1798164375.484033 9589 cuda_dnn.cc:8310] cuDNN: a real error"
    ]
