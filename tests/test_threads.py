"""Every ``lira-hw`` command runs BLAS on one thread, whatever the machine's cores: the same seed then
gives the same labels in ``lira-hw sim`` and in the experiment's worker processes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

BLAS_THREADS = """
import ctypes, sys
import lira_hw.cli  # what the lira-hw script imports first
import numpy
numpy.ones((64, 64)) @ numpy.ones((64, 64))  # BLAS loaded and used
path = next(line.split()[-1] for line in open("/proc/self/maps") if "openblas" in line)
lib = ctypes.CDLL(path)
for name in ("openblas_get_num_threads64_", "scipy_openblas_get_num_threads64_", "openblas_get_num_threads"):
    if hasattr(lib, name):
        print(getattr(lib, name)())
        sys.exit(0)
sys.exit(3)
"""


def test_the_cli_pins_blas_to_one_thread_before_numpy_loads():
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    run = subprocess.run([sys.executable, "-c", BLAS_THREADS], env=env, capture_output=True, text=True)
    if run.returncode == 3 or "StopIteration" in run.stderr:
        pytest.skip("this numpy's BLAS is not an OpenBLAS that says its thread count")
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "1"
