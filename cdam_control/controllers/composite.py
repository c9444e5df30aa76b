"""The proposed controller with motor-side (collocated) damping of the cable: a singular-
perturbation composite.

A cable between rotor and link makes the joint elastic: the link (slow) sees the cable torque
z = K_s(θ − q); the rotor (fast) sees J_m θ̈ = u − z. Spong's composite control (M. W. Spong,
"Modeling and control of elastic joint robots", ASME J. Dyn. Sys. Meas. Control 109(4), 1987,
§4) adds to the slow (rigid) law u_s a corrective term on the deflection rate,

    u = u_s + K_v·(q̇ − θ̇)                                                         (Spong, eq 4.10)

which turns the fast subsystem into z̈ + (K_v/J_m)ż + (K_s/J_m)z = (slow terms): the cable mode
gets a damping ratio ζ = K_v / (2√(K_s J_m)), without changing the slow law at the slow time scale.
Here u_s is the proposed LESO + AST-FONTSMC law (eqs 9–19, `proposed.proposed_law`, unsaturated),
q̇ its LESO estimate q̂̇, and θ̇ a filtered difference of the C610's rotor angle (8192 counts per
rotor turn through 36:1: 0.0012° at the joint, 36× finer than the joint encoder). The LESO is fed
the torque that goes out (u, saturated), so N̂ keeps meaning the lumped disturbance.

The motor angle comes from `motor_states` (driver_node): the node refuses to run this controller
without it, and a missing or stale θ gives zero torque (the law's θ is NaN → a non-finite torque
→ zero and a restart), never the link-side law alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cdam_control.config import check_pairs
from cdam_control.controllers.base import (
    FAULTED,
    SIG_U,
    Dim,
    FloatArray,
    Memory,
    Pair,
    ParamsError,
    Space,
    law,
    reset_law,
    saturate,
)
from cdam_control.controllers.proposed import (
    PROPOSED_C,
    PROPOSED_S,
    Proposed,
    ProposedParams,
    proposed_law,
    proposed_reset,
)
from cdam_control.controllers.proposed import SPACE as PROPOSED_SPACE
from cdam_control.filters import filtered_rate, lowpass_coefficient
from cdam_control.model import Vector
from cdam_control.observers import DQ_HAT, HELD


@dataclass(frozen=True)
class CompositeParams(ProposedParams):
    """The proposed controller's parameters, plus the motor-side damping."""

    SECTION: ClassVar[str] = "composite"

    k_v: Pair = field(
        default=(0.2, 0.2),
        metadata={"doc": "K_v, damping of the cable deflection rate: u += K_v (q̂̇ − θ̇) [N m s/rad], >= 0"},
    )
    motor_velocity_cutoff_hz: float = field(
        default=200.0, metadata={"doc": "cut-off of the filtered difference for θ̇ [Hz], below Nyquist"}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pairs(self, "composite", ("k_v",), lambda x: x >= 0, ">= 0")
        v = self.motor_velocity_cutoff_hz
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ParamsError(f"composite.motor_velocity_cutoff_hz: must be a positive number, got {v!r}")

    def check(self, h: float) -> None:
        """The proposed controller's sample-time rules, and the θ̇ filter's cut-off below Nyquist."""
        super().check(h)
        if self.motor_velocity_cutoff_hz >= 0.5 / h:
            raise ParamsError(
                f"composite.motor_velocity_cutoff_hz must be below Nyquist ({0.5 / h:g} Hz), "
                f"got {self.motor_velocity_cutoff_hz}"
            )


SPACE = Space(
    (*PROPOSED_SPACE.dims, Dim("k_v", 1e-3, 2.0)),
    PROPOSED_SPACE.to_params,
    PROPOSED_SPACE.from_params,
)

# C: the proposed law's, then K_v (2), the θ̇ filter coefficient λ, +∞ (2: the slow law's limits,
# the sum is what is saturated). S: the proposed law's, then the previous θ (2, NaN right after a
# restart), the filtered θ̇ (2).
COMPOSITE_C = PROPOSED_C.then("k_v", ("lp", 1), "unlimited")
_KV, _LP, _UNLIMITED = COMPOSITE_C.starts
COMPOSITE_S = PROPOSED_S.then("theta_prev", "dtheta")
_TH, _DTH = COMPOSITE_S.starts


@law
def composite_law(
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
    """u = u_s + K_v(q̂̇ − θ̇), u_s the proposed law (Spong 1987, eq 4.10)."""
    slow = proposed_law(C, S, mem, y, th, ref, C[_UNLIMITED : _UNLIMITED + 2], h, sig)
    v = np.empty(2)
    for i in range(2):
        if S[_TH + i] != S[_TH + i]:  # the first sample after a restart: no difference yet
            S[_TH + i] = th[i]
            S[_DTH + i] = S[DQ_HAT + i]
        S[_DTH + i] = filtered_rate(S[_DTH + i], th[i], S[_TH + i], C[_LP], h)
        S[_TH + i] = th[i]
        v[i] = sig[SIG_U + i] + C[_KV + i] * (S[DQ_HAT + i] - S[_DTH + i])
    flags = saturate(v[0], v[1], lim, sig)
    S[HELD] = sig[SIG_U]  # the LESO's held torque: what goes out
    S[HELD + 1] = sig[SIG_U + 1]
    return flags | (slow & FAULTED)


@reset_law
def composite_reset(
    C: FloatArray, S: FloatArray, mem: Memory, q: FloatArray, dq: FloatArray, n_hat: FloatArray
) -> None:
    """The proposed law's restart, and no previous θ: the first sample after it starts θ̇ at q̂̇."""
    proposed_reset(C, S, mem, q, dq, n_hat)
    for i in range(2):
        S[_TH + i] = np.nan
        S[_DTH + i] = 0.0


class Composite(Proposed):
    """LESO + AST-FONTSMC with motor-side damping of the cable (needs `motor_states`)."""

    name = "composite"
    LAW = composite_law
    RESET = composite_reset
    uses_motor_angle = True

    def __init__(self, params: CompositeParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        lp = lowpass_coefficient(params.motor_velocity_cutoff_hz, h)
        self.C = COMPOSITE_C.pack({"k_v": params.k_v, "lp": lp, "unlimited": (np.inf, np.inf)}, self.C)
        self.S = COMPOSITE_S.pack({"theta_prev": (np.nan, np.nan), "dtheta": (0.0, 0.0)}, self.S)
