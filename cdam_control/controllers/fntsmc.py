"""Baseline: fast nonsingular terminal sliding mode control (FNTSMC, ref [49] of the paper).

    s = e + k₁·sig(e)^α + k₂·sig(ė)^β,            1 < β < 2,  α > β
    u = M̄·[q̈_r + (k₂β)⁻¹·sig(ė)^(2−β)·(1 + k₁α|e|^(α−1)) + ω·sgn(s)]

with e = q_r − q from the measurement and ė from a first-order filtered difference of it
(cut-off `velocity_cutoff_hz`): this baseline has no observer, so it has no disturbance
estimate either. The paper leaves open what ω is; we read it as the gain of the switching
reaching term in units of acceleration (rad/s²), so M̄·ω is the switching torque. M̄ is not given
for FNTSMC either; we use the proposed controller's (Table 1). It is the controller that is
expected to chatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdam_control.controllers.base import Controller, FloatArray, Pair, ParamsError, check_pairs, sig


@dataclass(frozen=True)
class FntsmcParams:
    alpha: Pair = (3.5, 4.0)
    beta: Pair = (1.6, 1.6)
    k1: Pair = (2.0, 2.0)
    k2: Pair = (1.0, 1.0)
    omega: Pair = (200.0, 100.0)
    m_bar: Pair = (0.01, 0.04)
    velocity_cutoff_hz: float = 50.0

    def __post_init__(self) -> None:
        check_pairs(self, "fntsmc", ("k1", "k2", "omega", "m_bar"), lambda x: x > 0, "> 0")
        check_pairs(self, "fntsmc", ("beta",), lambda x: 1 < x < 2, "in (1, 2)")
        check_pairs(self, "fntsmc", ("alpha",), lambda x: x > 0, "> 0")
        if any(a <= b for a, b in zip(self.alpha, self.beta, strict=False)):
            raise ParamsError(f"fntsmc.alpha must be > fntsmc.beta, got {list(self.alpha)} and {list(self.beta)}")
        v = self.velocity_cutoff_hz
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ParamsError(f"fntsmc.velocity_cutoff_hz: must be a positive number, got {v!r}")

    def check(self, h: float) -> None:
        if self.velocity_cutoff_hz >= 0.5 / h:
            raise ParamsError(
                f"fntsmc.velocity_cutoff_hz must be below Nyquist ({0.5 / h:g} Hz), got {self.velocity_cutoff_hz}"
            )


class Fntsmc(Controller):
    name = "fntsmc"

    def __init__(self, params: FntsmcParams, h: float, torque_limit: ArrayLike) -> None:
        super().__init__(params, h, torque_limit)
        p = params
        self._alpha, self._beta = np.array(p.alpha), np.array(p.beta)
        self._k1, self._k2 = np.array(p.k1), np.array(p.k2)
        self._omega, self._m_bar = np.array(p.omega), np.array(p.m_bar)
        self._lp = 1.0 - math.exp(-2.0 * math.pi * p.velocity_cutoff_hz * h)
        self._q_prev = np.zeros(2)
        self._dq = np.zeros(2)

    def reset(self, q: ArrayLike) -> None:
        self._q_prev = np.array(q, dtype=float)
        self._dq[:] = 0.0
        self.u[:] = 0.0

    def step(self, q: ArrayLike, q_r: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike) -> FloatArray:
        q = np.asarray(q, dtype=float)
        self._dq += self._lp * ((q - self._q_prev) / self.h - self._dq)
        self._q_prev = q.copy()
        e = np.asarray(q_r) - q
        de = np.asarray(dq_r) - self._dq
        a, b, k1, k2 = self._alpha, self._beta, self._k1, self._k2
        s = e + k1 * sig(e, a) + k2 * sig(de, b)
        eq = sig(de, 2.0 - b) * (1.0 + k1 * a * np.abs(e) ** (a - 1.0)) / (k2 * b)
        u = self._saturate(self._m_bar * (np.asarray(ddq_r) + eq + self._omega * np.sign(s)))
        sg = self.signals
        sg[0], sg[1], sg[2], sg[3], sg[5], sg[8] = e, de, q, self._dq, s, u
        return u
