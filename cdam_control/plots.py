"""Comparison plots like the paper's Figs 6, 7 and 9: tracking, errors and torques per joint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Series:
    """One run as the plots draw it: times, reference and measured angles, and the torque."""

    name: str
    t: FloatArray  # (n,) [s]
    q_r: FloatArray  # (n, 2) [rad]
    q: FloatArray  # (n, 2) [rad]
    u: FloatArray  # (n, 2) [N m]


def roughness(u: FloatArray) -> float:
    """Mean |Δu| per sample: how much a torque trace chatters."""
    return float(np.mean(np.abs(np.diff(u)))) if len(u) > 1 else 0.0


def line_styles(series: list[Series], joint: int) -> list[tuple[Series, dict[str, Any]]]:
    """The drawing order and line style of each series for one joint: the roughest torque first
    (behind); one that chatters (mean |Δu| over 3x the calmest's) thin and translucent."""
    rough = {s.name: roughness(s.u[:, joint]) for s in series}
    calm = max(min(rough.values()), 1e-9)
    out = []
    for z, s in enumerate(sorted(series, key=lambda s: -rough[s.name])):
        chatters = rough[s.name] > 3.0 * calm
        style: dict[str, Any] = {
            "lw": 0.3 if chatters else 0.9,
            "alpha": 0.45 if chatters else 1.0,
            "zorder": z + 2,
            "label": s.name + (" (chatters: thin, behind)" if chatters else ""),
        }
        out.append((s, style))
    return out


def plot_comparison(
    series: list[Series], title: str, path: Path, torque_limit: tuple[float, float] | None = None
) -> None:
    """Every series in every panel. In the torque panels a trace that chatters (a 1 kHz
    switching law paints its band solid) is drawn thin and translucent, behind the smoother ones,
    so that none hides another; the torque limits are marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    first = series[0]
    colours = {s.name: f"C{k}" for k, s in enumerate(series)}
    for j in range(2):
        axes[0, j].plot(first.t, np.degrees(first.q_r[:, j]), "k--", lw=1.2, label="reference", zorder=100)
        for s, style in line_styles(series, j):
            style["color"] = colours[s.name]
            axes[0, j].plot(s.t, np.degrees(s.q[:, j]), **style)
            axes[1, j].plot(s.t, np.degrees(s.q_r[:, j] - s.q[:, j]), **style)
            axes[2, j].plot(s.t, s.u[:, j], **style)
        if torque_limit is not None:
            for v in (-torque_limit[j], torque_limit[j]):
                axes[2, j].axhline(v, color="r", ls=":", lw=0.8, zorder=1)
            axes[2, j].text(first.t[0], torque_limit[j], " torque limit", color="r", fontsize=7, va="bottom")
        axes[2, j].legend(loc="upper right", fontsize=7)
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
