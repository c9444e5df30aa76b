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

from cdam_control.config import check_pairs
from cdam_control.controllers.base import (
    DDQ_R,
    DQ_R,
    Q_R,
    SIG_S,
    SIG_U,
    Controller,
    Dim,
    FloatArray,
    Memory,
    Pair,
    Space,
    law,
    leso_epilogue,
    no_signals,
    reset_law,
    saturate,
)
from cdam_control.model import Vector
from cdam_control.observers import (
    DQ_HAT,
    LESO_C,
    LESO_S,
    M_BAR,
    Q_HAT,
    X3_HAT,
    check_observer_bandwidth,
    leso_constants,
    leso_n_hat,
    leso_reset,
    leso_update,
)


@dataclass(frozen=True)
class LadrcParams:
    """The LADRC baseline's bandwidths and b₀ = 1/M̄, with the rules each must keep."""

    omega_c: Pair = field(
        default=(26.0, 78.0), metadata={"doc": "controller bandwidth ω_c [rad/s]: k_p = ω_c², k_d = 2ω_c, > 0"}
    )
    omega_o: Pair = field(default=(380.0, 160.0), metadata={"doc": "LESO bandwidth ω_o [rad/s], 0 < omega_o*h <= 5"})
    m_bar: Pair = field(default=(0.01, 0.04), metadata={"doc": "b₀ = 1/m_bar [kg m^2], > 0 (not in the paper)"})

    def __post_init__(self) -> None:
        check_pairs(self, "ladrc", ("omega_c", "omega_o", "m_bar"), lambda x: x > 0, "> 0")

    def check(self, h: float) -> None:
        """The rule that depends on the sample time: the LESO's ω_o·h within its stable range."""
        check_observer_bandwidth("ladrc", self.omega_o, h)


SPACE = Space((Dim("omega_c", 1.0, 300.0), Dim("omega_o", 20.0, 3000.0), Dim("m_bar", 1e-3, 0.1)))

# C: the LESO block, then k_p, k_d. S: the LESO block.
LADRC_C = LESO_C.then("k_p", "k_d")
_KP, _KD = LADRC_C.starts


@law
def ladrc_law(
    C: FloatArray,
    S: FloatArray,
    mem: Memory,
    y: FloatArray,
    th: FloatArray,
    ref: FloatArray,
    lim: FloatArray,
    h: float,
    sig: FloatArray,
) -> int:
    """u = M̄·(k_p(q_r − q̂) + k_d(q̇_r − q̂̇) + q̈_r − x̂₃), after the LESO sample (eq 9)."""
    leso_update(C, S, y, h)
    e0 = ref[Q_R, 0] - S[Q_HAT]
    e1 = ref[Q_R, 1] - S[Q_HAT + 1]
    de0 = ref[DQ_R, 0] - S[DQ_HAT]
    de1 = ref[DQ_R, 1] - S[DQ_HAT + 1]
    v0 = C[M_BAR] * (C[_KP] * e0 + C[_KD] * de0 + ref[DDQ_R, 0] - S[X3_HAT])
    v1 = C[M_BAR + 1] * (C[_KP + 1] * e1 + C[_KD + 1] * de1 + ref[DDQ_R, 1] - S[X3_HAT + 1])
    flags = saturate(v0, v1, lim, sig)
    leso_epilogue(S, sig, e0, e1, de0, de1, -C[M_BAR] * S[X3_HAT], -C[M_BAR + 1] * S[X3_HAT + 1])
    no_signals(sig, SIG_S, SIG_U)  # no surface, no adaptive gains
    return flags


@reset_law
def ladrc_reset(C: FloatArray, S: FloatArray, mem: Memory, q: FloatArray, dq: FloatArray, n_hat: FloatArray) -> None:
    """The LESO's restart from a measured position (warm-started q̂̇ and N̂)."""
    leso_reset(C, S, q, dq, n_hat)


class Ladrc(Controller):
    """LESO + a PD law on the estimated states, for two joints."""

    name = "ladrc"
    LAW = ladrc_law
    RESET = ladrc_reset

    def __init__(self, params: LadrcParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        kp = [w * w for w in params.omega_c]
        kd = [2.0 * w for w in params.omega_c]
        self.C = LADRC_C.pack({"k_p": kp, "k_d": kd}, leso_constants(params.omega_o, params.m_bar, h))
        self.S = np.zeros(LESO_S.size)

    @property
    def gains(self) -> tuple[list[float], list[float]]:
        """(k_p, k_d) per joint: ω_c², 2ω_c."""
        return LADRC_C.view(self.C, "k_p").tolist(), LADRC_C.view(self.C, "k_d").tolist()

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        """(q̂̇, N̂) of the LESO."""
        return LESO_S.view(self.S, "dq_hat").tolist(), leso_n_hat(self.C, self.S)
