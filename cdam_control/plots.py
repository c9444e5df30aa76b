"""Comparison plots like the paper's Figs 6, 7 and 9: tracking, errors and torques per joint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Series:
    name: str
    t: FloatArray  # (n,) [s]
    q_r: FloatArray  # (n, 2) [rad]
    q: FloatArray  # (n, 2) [rad]
    u: FloatArray  # (n, 2) [N m]


def plot_comparison(series: list[Series], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    first = series[0]
    for j in range(2):
        axes[0, j].plot(first.t, np.degrees(first.q_r[:, j]), "k--", lw=1.2, label="reference")
        for s in series:
            axes[0, j].plot(s.t, np.degrees(s.q[:, j]), lw=0.9, label=s.name)
            axes[1, j].plot(s.t, np.degrees(s.q_r[:, j] - s.q[:, j]), lw=0.8, label=s.name)
            axes[2, j].plot(s.t, s.u[:, j], lw=0.6, label=s.name)
        axes[0, j].set_title(f"joint {j + 1}")
        axes[0, j].set_ylabel("q [deg]")
        axes[1, j].set_ylabel("e = q_r - q [deg]")
        axes[2, j].set_ylabel("u [N m]")
        axes[2, j].set_xlabel("t [s]")
        for a in axes[:, j]:
            a.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
