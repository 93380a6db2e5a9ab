"""One thread for every numeric library, so a run gives the same numbers on any machine.

BLAS, OpenMP, TensorFlow and torch split sums over as many threads as there are cores, and the
order of a floating-point sum changes its last bits; in a teaching run one bit can flip a decision.
The variables are read when a library loads, so call this before numpy, torch or TensorFlow are
imported (worker processes started afterwards inherit them); a value already set is kept.
"""

from __future__ import annotations

import os
import sys

THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "TF_NUM_INTRAOP_THREADS",
    "TF_NUM_INTEROP_THREADS",
)


def pin_numeric_threads() -> None:
    """Set each numeric library's thread count to one (unless set already); torch too if loaded."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))
