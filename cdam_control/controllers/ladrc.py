"""Baseline: linear active disturbance rejection control (LADRC, ref [48] of the paper).

The same ZOH-discretised LESO as the proposed controller (eq 9) with bandwidth ω_o, and a PD law
on the estimated states with bandwidth ω_c (k_p = ω_c², k_d = 2ω_c):

    u = M̄·(k_p(q_r − ẑ₁) + k_d(q̇_r − ẑ₂) + q̈_r − ẑ₃)

The paper gives no b₀ for LADRC; we use b₀ = 1/M̄ with the proposed controller's M̄ (Table 1),
exposed as `ladrc.m_bar`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdam_control.controllers.base import Controller, FloatArray, Pair, check_pairs
from cdam_control.controllers.proposed import check_observer_bandwidth
from cdam_control.observers import Leso


@dataclass(frozen=True)
class LadrcParams:
    omega_c: Pair = (26.0, 78.0)
    omega_o: Pair = (380.0, 160.0)
    m_bar: Pair = (0.01, 0.04)

    def __post_init__(self) -> None:
        check_pairs(self, "ladrc", ("omega_c", "omega_o", "m_bar"), lambda x: x > 0, "> 0")

    def check(self, h: float) -> None:
        check_observer_bandwidth("ladrc", self.omega_o, h)


class Ladrc(Controller):
    name = "ladrc"

    def __init__(self, params: LadrcParams, h: float, torque_limit: ArrayLike) -> None:
        super().__init__(params, h, torque_limit)
        self.leso = Leso(params.omega_o, params.m_bar, h)
        wc = np.array(params.omega_c)
        self._kp, self._kd = wc**2, 2.0 * wc
        self._m_bar = np.array(params.m_bar)

    def reset(self, q: ArrayLike) -> None:
        self.leso.reset(q)
        self.u[:] = 0.0

    def step(self, q: ArrayLike, q_r: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike) -> FloatArray:
        leso = self.leso
        leso.update(q, self.u)
        e = np.asarray(q_r) - leso.q
        de = np.asarray(dq_r) - leso.dq
        u = self._saturate(self._m_bar * (self._kp * e + self._kd * de + np.asarray(ddq_r) - leso.x3))
        sg = self.signals
        sg[0], sg[1], sg[2], sg[3], sg[4], sg[8] = e, de, leso.q, leso.dq, leso.n_hat, u
        return u
