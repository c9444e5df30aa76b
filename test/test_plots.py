"""The comparison plot shows every series: a chattering torque is drawn thin and behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cdam_control.plots import Series, line_styles, plot_comparison


def _series(name: str, u: np.ndarray) -> Series:
    t = np.arange(len(u)) * 1e-3
    q = np.zeros((len(u), 2))
    return Series(name, t, q, q, np.column_stack([u, u]))


def test_a_chattering_torque_is_drawn_thin_and_behind_the_others(tmp_path: Path) -> None:
    n = 2000
    smooth = _series("ladrc", 0.5 * np.sin(np.arange(n) * 1e-3))
    chatter = _series("fntsmc", 1.5 * (-1.0) ** np.arange(n))  # bang-bang at 1 kHz
    styles = dict((s.name, st) for s, st in line_styles([smooth, chatter], 0))
    assert styles["fntsmc"]["zorder"] < styles["ladrc"]["zorder"]
    assert styles["fntsmc"]["lw"] < styles["ladrc"]["lw"] and styles["fntsmc"]["alpha"] < 1.0
    assert "chatters" in styles["fntsmc"]["label"] and styles["ladrc"]["label"] == "ladrc"
    plot_comparison([smooth, chatter], "t", tmp_path / "c.png", (1.8, 1.8))
    assert (tmp_path / "c.png").stat().st_size > 0
