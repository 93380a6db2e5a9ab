"""The reliability plot: how often a policy is wrong against its normalised variance s."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tools.calibration.judge import reliability
from tools.plots import _pyplot, _save


def plot_reliability(panels: Mapping[str, Sequence[Any]], path: Path, theta: float, bins: int = 10) -> Path:
    """One panel per policy and world: the rate of wrong ticks in equal-count bins of the normalised
    variance s (log axis, so a squashed s still spreads out), ``theta`` marked; a calibrated policy
    rises from left to right and is mostly right left of theta."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.6), squeeze=False, sharey=True)
    for ax, (name, samples) in zip(axes[0], panels.items(), strict=True):
        s = np.array([t.s for t in samples], dtype=np.float64)
        wrong = np.array([t.wrong for t in samples], dtype=bool)
        rows = reliability(s, wrong, bins)
        if rows:
            x = np.maximum([r["s"] for r in rows], 1e-6)
            ax.plot(x, [r["wrong_rate"] for r in rows], "o-", color="#1f77b4")
            ax.axhline(float(wrong.mean()), color="#7f7f7f", lw=0.8, ls=":", label="overall")
        ax.axvline(theta, color="#d62728", lw=1, ls="--", label=f"theta {theta}")
        ax.set_xscale("log")
        ax.set_xlim(1e-4, 1.0)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{name} ({len(s)} ticks)", fontsize=9)
        ax.set_xlabel("normalised variance s (bin mean)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0, 0].set_ylabel("rate of wrong ticks")
    return _save(fig, path, "does the confidence predict the mistakes?")
