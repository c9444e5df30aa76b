"""Tracking and control-effort figures (Table 2 of the paper: RMSE and MAE in degrees)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class TrackingMetrics:
    """Per-joint RMSE and MAE of e = q_r − q, in degrees (MAE: maximum absolute error, as in
    Table 2 where MAE > RMSE)."""

    rmse_deg: tuple[float, float]
    mae_deg: tuple[float, float]


def tracking_metrics(q_r: ArrayLike, q: ArrayLike) -> TrackingMetrics:
    """RMSE and MAE [deg] per joint of the error q_r − q (arrays of shape (n, joints) [rad])."""
    e = np.degrees(np.asarray(q_r, dtype=float) - np.asarray(q, dtype=float))
    if e.ndim != 2 or e.shape[0] == 0:
        raise ValueError(f"expected errors of shape (n > 0, joints), got {e.shape}")
    rmse = np.sqrt(np.mean(e * e, axis=0))
    mae = np.max(np.abs(e), axis=0)
    return TrackingMetrics(tuple(float(v) for v in rmse), tuple(float(v) for v in mae))  # type: ignore[arg-type]


def reduction(proposed: float, baseline: float) -> float:
    """How much lower `proposed` is than `baseline`, in % of the baseline."""
    return 100.0 * (baseline - proposed) / baseline if baseline != 0 else math.nan


def total_variation_rate(u: ArrayLike, h: float) -> np.ndarray:
    """Σ|Δu| per second for each joint: a chattering measure of the control effort [N·m/s]."""
    u = np.asarray(u, dtype=float)
    return np.sum(np.abs(np.diff(u, axis=0)), axis=0) / (h * max(len(u) - 1, 1))
