"""Joint reference trajectories: sine, cycloidal (back and forth), step.

Each reference is a frozen dataclass whose `sample(t)` returns (q_r, q̇_r, q̈_r) at the times t
(a number or an array), each of shape t.shape + (2,). Times are seconds from the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]
Sample = tuple[FloatArray, FloatArray, FloatArray]


class Reference(Protocol):
    def sample(self, t: ArrayLike) -> Sample: ...


def _pair(name: str, v: Pair, positive: bool = False) -> None:
    ok = (
        isinstance(v, tuple)
        and len(v) == 2
        and all(isinstance(x, (int, float)) and math.isfinite(x) and (x > 0 if positive else True) for x in v)
    )
    if not ok:
        raise ValueError(f"{name}: expected two finite numbers{' > 0' if positive else ''}, got {v!r}")


@dataclass(frozen=True)
class Sine:
    """q_r = offset + amplitude·sin(2πt/period)."""

    offset: Pair
    amplitude: Pair
    period: Pair

    def __post_init__(self) -> None:
        _pair("offset", self.offset)
        _pair("amplitude", self.amplitude)
        _pair("period", self.period, positive=True)

    def sample(self, t: ArrayLike) -> Sample:
        t = np.asarray(t, dtype=float)[..., None]
        w = 2.0 * math.pi / np.array(self.period)
        a = np.array(self.amplitude)
        ph = w * t
        return np.array(self.offset) + a * np.sin(ph), a * w * np.cos(ph), -a * w * w * np.sin(ph)


@dataclass(frozen=True)
class Cycloidal:
    """Cycloidal moves of `delta` in `period` seconds each (DESIGN.md §5):

        q = q₀ + Δq(τ/T − sin(2πτ/T)/2π),  q̇ = Δq/T·(1 − cos(2πτ/T)),  q̈ = 2πΔq/T²·sin(2πτ/T)

    With `back_and_forth`, even moves go q₀ → q₀ + Δq and odd moves come back, so the reference
    is periodic with zero velocity and acceleration at every reversal; otherwise it holds q₀ + Δq
    after the first move.
    """

    start: Pair
    delta: Pair
    period: float
    back_and_forth: bool = True

    def __post_init__(self) -> None:
        _pair("start", self.start)
        _pair("delta", self.delta)
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period: expected a number > 0, got {self.period!r}")

    def sample(self, t: ArrayLike) -> Sample:
        t = np.asarray(t, dtype=float)
        T = float(self.period)
        if self.back_and_forth:
            m = np.floor(np.maximum(t, 0.0) / T)
            tau = np.clip(t - m * T, 0.0, T)
            sign = np.where(m % 2 == 0, 1.0, -1.0)[..., None]
            base = np.where(m % 2 == 0, 0.0, 1.0)[..., None]
        else:
            tau = np.clip(t, 0.0, T)
            sign = np.ones((*t.shape, 1))
            base = np.zeros((*t.shape, 1))
        x = (tau / T)[..., None]
        ph = 2.0 * math.pi * x
        d = np.array(self.delta)
        q = np.array(self.start) + d * (base + sign * (x - np.sin(ph) / (2.0 * math.pi)))
        dq = sign * d / T * (1.0 - np.cos(ph))
        ddq = sign * 2.0 * math.pi * d / T**2 * np.sin(ph)
        return q, dq, ddq


@dataclass(frozen=True)
class Step:
    """q_r = start, then start + delta from t_step on (velocity and acceleration zero)."""

    start: Pair
    delta: Pair
    t_step: float = 0.5

    def __post_init__(self) -> None:
        _pair("start", self.start)
        _pair("delta", self.delta)

    def sample(self, t: ArrayLike) -> Sample:
        t = np.asarray(t, dtype=float)[..., None]
        q = np.array(self.start) + np.array(self.delta) * (t >= self.t_step)
        z = np.zeros_like(q)
        return q, z, z.copy()
