"""Baseline: linear active disturbance rejection control (LADRC, ref [48] of the paper).

The same ZOH-discretised LESO as the proposed controller (eq 9) with bandwidth ω_o, and a PD law
on the estimated states with bandwidth ω_c (k_p = ω_c², k_d = 2ω_c):

    u = M̄·(k_p(q_r − ẑ₁) + k_d(q̇_r − ẑ₂) + q̈_r − ẑ₃)

The paper gives no b₀ for LADRC; we use b₀ = 1/M̄ with the proposed controller's M̄ (Table 1),
exposed as `ladrc.m_bar`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cdam_control.controllers.base import NAN, Controller, FloatArray, Pair, check_pairs
from cdam_control.controllers.proposed import check_observer_bandwidth
from cdam_control.model import Vector
from cdam_control.observers import Leso, as_floats


@dataclass(frozen=True)
class LadrcParams:
    omega_c: Pair = field(
        default=(26.0, 78.0), metadata={"doc": "controller bandwidth ω_c [rad/s]: k_p = ω_c², k_d = 2ω_c, > 0"}
    )
    omega_o: Pair = field(default=(380.0, 160.0), metadata={"doc": "LESO bandwidth ω_o [rad/s], 0 < omega_o*h <= 5"})
    m_bar: Pair = field(default=(0.01, 0.04), metadata={"doc": "b₀ = 1/m_bar [kg m^2], > 0 (not in the paper)"})

    def __post_init__(self) -> None:
        check_pairs(self, "ladrc", ("omega_c", "omega_o", "m_bar"), lambda x: x > 0, "> 0")

    def check(self, h: float) -> None:
        check_observer_bandwidth("ladrc", self.omega_o, h)


class Ladrc(Controller):
    name = "ladrc"

    def __init__(self, params: LadrcParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        self.leso = Leso(params.omega_o, params.m_bar, h)
        self._kp = [w * w for w in params.omega_c]
        self._kd = [2.0 * w for w in params.omega_c]

    @property
    def gains(self) -> tuple[list[float], list[float]]:
        """(k_p, k_d) per joint: ω_c², 2ω_c."""
        return self._kp, self._kd

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        self.leso.reset(q, dq, n_hat)
        self.u = [0.0, 0.0]

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        return list(self.leso.dq), self.leso.n_hat

    def step(self, q: Vector, q_r: Vector, dq_r: Vector, ddq_r: Vector) -> FloatArray:
        leso = self.leso
        leso.update(q, self.u)
        qr, dqr, ddqr = as_floats(q_r), as_floats(dq_r), as_floats(ddq_r)
        m, kp, kd = self.params.m_bar, self._kp, self._kd
        e = [qr[0] - leso.q[0], qr[1] - leso.q[1]]
        de = [dqr[0] - leso.dq[0], dqr[1] - leso.dq[1]]
        u = self._saturate(
            m[0] * (kp[0] * e[0] + kd[0] * de[0] + ddqr[0] - leso.x3[0]),
            m[1] * (kp[1] * e[1] + kd[1] * de[1] + ddqr[1] - leso.x3[1]),
        )
        nan = [NAN, NAN]
        self._sig = [*e, *de, *leso.q, *leso.dq, *leso.n_hat, *nan, *nan, *nan, *u]
        return np.array(u)
