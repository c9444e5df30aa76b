"""The paper's controller: LESO + adaptive super-twisting FONTSM control (eqs 9–10, 14–19).

Per joint i, with the LESO estimates q̂, q̂̇, N̂ (eq 9):

    e = q_r − q̂,  ė = q̇_r − q̂̇
    s = ė + a₁·D^{b₁}[sig(e)^{c₁}] + a₂·D^{b₂−1}[sig(e)^{c₂}]                       (10)
    dη̂₁/dt = −θ₁ if η̂₁ ≥ η_max;  −θ₂ if η_min < η̂₁ < η_max and |s| < Δ;
             +θ₁ if η̂₁ ≤ η_min, or inside the band with |s| ≥ Δ                  (16, as a rate)
    η̂₂ = θ₃·η̂₁                                                                    (17)
    φ = q̈_r + a₁D^{b₁+1}[sig(e)^{c₁}] + a₂D^{b₂}[sig(e)^{c₂}] + η̂₁sig(s)^{0.5} + η̂₂∫sgn(s)dt
    u = M̄·φ + N̂                                                                   (18), (19)

Eq (19) as printed uses s₁ and η̂₂₁ for joint 2; it means s₂, η̂₁₂, η̂₂₂ (docs/design.md §4, erratum 2).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numba import njit

from cdam_control.config import check_pairs
from cdam_control.controllers.base import (
    DDQ_R,
    DQ_R,
    Q_R,
    SIG_ETA1,
    SIG_ETA2,
    SIG_S,
    Controller,
    Dim,
    FloatArray,
    Memory,
    Pair,
    ParamsError,
    Space,
    law,
    leso_epilogue,
    reset_law,
    saturate,
    sig_pow,
)
from cdam_control.fractional import FractionalBank, FractionalMemory, gl_push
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

# Longest exact fractional window: the sums cost ~4 µs per 1000 samples (bench/bench_fractional.py).
MAX_FRAC_WINDOW = 5000


@njit(cache=True, nogil=True)
def eta_rate(eta: float, s: float, eta_min: float, eta_max: float, theta1: float, theta2: float, delta: float) -> float:
    """dη̂₁/dt of eq (16), read as a rate (the paper omits the dot)."""
    if eta >= eta_max:
        return -theta1
    if eta > eta_min and abs(s) < delta:
        return -theta2
    return theta1


class ThetaOrderWarning(UserWarning):
    """θ₂ ≤ θ₁: the adaptive gain does not decrease faster inside the band (erratum 1)."""


@dataclass(frozen=True)
class ProposedParams:
    """Table 1 (proposed) plus the values the paper leaves open (docs/design.md §4, item 5)."""

    SECTION: ClassVar[str] = "proposed"  # the parameter section its messages name

    m_bar: Pair = field(
        default=(0.01, 0.04), metadata={"doc": "M̄, diagonal inertia estimate [kg m^2] per joint (eq 4), > 0"}
    )
    a1: Pair = field(default=(1.5, 1.3), metadata={"doc": "a₁ of the FONTSM surface (eq 10), > 0"})
    a2: Pair = field(default=(1.5, 1.0), metadata={"doc": "a₂ of the FONTSM surface (eq 10), > 0"})
    b1: Pair = field(
        default=(0.05, 0.5), metadata={"doc": "b₁, fractional order of the derivative term (eq 10), 0 < b1 < 1"}
    )
    b2: Pair = field(
        default=(0.99, 0.7), metadata={"doc": "b₂, order of the D^(b2-1) integral term (eq 10), 0 < b2 < 1"}
    )
    c1: Pair = field(default=(0.85, 0.7), metadata={"doc": "c₁, exponent of sig(e) (eq 10), 0 < c1 < 1"})
    c2: Pair = field(default=(0.99, 0.7), metadata={"doc": "c₂, exponent of sig(e) (eq 10), 0 < c2 < 1"})
    eta_max: Pair = field(default=(100.0, 80.0), metadata={"doc": "η₁max of the adaptive law (eq 16), > eta_min"})
    eta_min: Pair = field(default=(1.0, 1.0), metadata={"doc": "η₁min of the adaptive law (eq 16), >= 0"})
    theta1: Pair = field(default=(60.0, 80.0), metadata={"doc": "θ₁, adaptation rate (eq 16) [1/s], > 0"})
    theta2: Pair = field(
        default=(30.0, 30.0),
        metadata={"doc": "θ₂, decrease rate inside the band (eq 16) [1/s], > 0 (the text wants > theta1)"},
    )
    theta3: Pair = field(default=(0.5, 0.5), metadata={"doc": "θ₃, η̂₂ = θ₃ η̂₁ (eq 17), > 0"})
    omega_o: Pair = field(
        default=(1800.0, 1300.0), metadata={"doc": "LESO bandwidth ω_o [rad/s] (eq 9), 0 < omega_o*h <= 5"}
    )
    # Not in the paper:
    delta: Pair = field(default=(0.05, 0.05), metadata={"doc": "Δ, |s| band of eq 16 [rad/s], > 0 (not in the paper)"})
    eta_init: Pair = field(default=(1.0, 1.0), metadata={"doc": "initial η̂₁, in [eta_min, eta_max] (not in the paper)"})
    frac_window: int = field(
        default=500,
        metadata={
            "doc": f"exact Grünwald–Letnikov window [samples], 2 to {MAX_FRAC_WINDOW} (not in the paper)",
            "range": (2, MAX_FRAC_WINDOW),
        },
    )
    frac_horizon: float = field(
        default=3600.0, metadata={"doc": "lag up to which the fractional tail is accurate [s], > 0 (not in the paper)"}
    )

    def __post_init__(self) -> None:
        p = self.SECTION
        check_pairs(
            self, p, ("m_bar", "a1", "a2", "theta1", "theta2", "theta3", "omega_o", "delta"), lambda x: x > 0, "> 0"
        )
        check_pairs(self, p, ("c1", "c2"), lambda x: 0 < x < 1, "in (0, 1) (paper, eq 10)")
        # b₂ − 1 must stay a fractional integral of order < 1 in floating point, and b₁ + 1 < 2.
        check_pairs(
            self, p, ("b1", "b2"), lambda x: 1e-6 <= x <= 1 - 1e-6, "in (0, 1) (paper, eq 10), within [1e-6, 1 - 1e-6]"
        )
        check_pairs(self, p, ("eta_min",), lambda x: x >= 0, ">= 0")
        check_pairs(self, p, ("eta_max", "eta_init"), lambda x: x > 0, "> 0")
        for i in range(2):
            if not self.eta_min[i] < self.eta_max[i]:
                raise ParamsError(
                    f"{p}.eta_min must be < {p}.eta_max, got {list(self.eta_min)} and {list(self.eta_max)}"
                )
            if not self.eta_min[i] <= self.eta_init[i] <= self.eta_max[i]:
                raise ParamsError(f"{p}.eta_init must lie in [eta_min, eta_max], got {list(self.eta_init)}")
        if (
            isinstance(self.frac_window, bool)
            or not isinstance(self.frac_window, int)
            or not 2 <= self.frac_window <= MAX_FRAC_WINDOW
        ):
            raise ParamsError(
                f"{p}.frac_window: must be an integer of 2 to {MAX_FRAC_WINDOW} samples (each tick sums "
                f"8 x frac_window weights: {MAX_FRAC_WINDOW} costs ~20 us of the 1 ms period here), "
                f"got {self.frac_window!r}"
            )
        if (
            isinstance(self.frac_horizon, bool)
            or not isinstance(self.frac_horizon, (int, float))
            or not (math.isfinite(self.frac_horizon) and self.frac_horizon > 0)
        ):
            raise ParamsError(f"{p}.frac_horizon: must be a positive number of seconds, got {self.frac_horizon!r}")
        if any(t2 <= t1 for t1, t2 in zip(self.theta1, self.theta2, strict=False)):
            warnings.warn(
                f"{p}.theta2 {list(self.theta2)} <= theta1 {list(self.theta1)}: the paper's text needs "
                "theta2 > theta1 (faster decrease inside the band); Table 1 prints theta1 = 60 > theta2 = 30. "
                "Kept as given.",
                ThetaOrderWarning,
                stacklevel=3,
            )

    def check(self, h: float) -> None:
        """Rules that depend on the sample time."""
        check_observer_bandwidth(self.SECTION, self.omega_o, h)


def _to_params(v: Any, base: Any) -> dict[str, Any]:
    # eta_max = eta_min·eta_ratio keeps η_min < η_max; η̂₁ starts at η_min.
    kw = {k: x for k, x in v.items() if k != "eta_ratio"}
    kw["eta_max"] = (v["eta_min"][0] * v["eta_ratio"][0], v["eta_min"][1] * v["eta_ratio"][1])
    kw["eta_init"] = v["eta_min"]
    return kw


def _from_params(p: Any) -> dict[str, Any]:
    return {"eta_ratio": tuple(mx / max(mn, 1e-12) for mx, mn in zip(p.eta_max, p.eta_min, strict=True))}


# frac_window and frac_horizon are numerics, not gains: not searched.
SPACE = Space(
    (
        Dim("m_bar", 1e-3, 0.1),
        Dim("omega_o", 20.0, 3000.0),
        Dim("a1", 0.1, 1000.0),
        Dim("a2", 0.1, 1000.0),
        Dim("b1", 0.02, 0.99, log=False),
        Dim("b2", 0.02, 0.99, log=False),
        Dim("c1", 0.5, 0.99, log=False),
        Dim("c2", 0.5, 0.99, log=False),
        Dim("eta_min", 0.01, 50.0),
        Dim("eta_ratio", 1.5, 1000.0),
        Dim("theta1", 0.1, 1000.0),
        Dim("theta2", 0.1, 1000.0),
        Dim("theta3", 0.01, 5.0),
        Dim("delta", 1e-3, 1.0),
    ),
    _to_params,
    _from_params,
)

# C: the LESO block, then a₁, a₂, c₁, c₂, η_min, η_max, θ₁, θ₂, θ₃, Δ, η̂₁(0), two joints each,
# named as the parameters they hold.
PROPOSED_C = LESO_C.then(
    "a1", "a2", "c1", "c2", "eta_min", "eta_max", "theta1", "theta2", "theta3", "delta", "eta_init"
)  # fmt: skip
_A1, _A2, _C1, _C2, _EMIN, _EMAX, _TH1, _TH2, _TH3, _DELTA, _EINIT = PROPOSED_C.starts
# S: the LESO block, then η̂₁, ∫sgn(s)dt, the fractional ring index.
PROPOSED_S = LESO_S.then("eta1", "int_sgn", ("ring", 1))
_ETA, _INT, _RING = PROPOSED_S.starts


@law
def proposed_law(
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
    """LESO sample (eq 9), the FONTSM surface (eq 10) with its fractional operators, the adaptive
    gains (eqs 16–17) and the super-twisting law (eqs 18–19)."""
    leso_update(C, S, y, h)
    e0 = ref[Q_R, 0] - S[Q_HAT]
    e1 = ref[Q_R, 1] - S[Q_HAT + 1]
    de0 = ref[DQ_R, 0] - S[DQ_HAT]
    de1 = ref[DQ_R, 1] - S[DQ_HAT + 1]
    nh0 = -C[M_BAR] * S[X3_HAT]
    nh1 = -C[M_BAR + 1] * S[X3_HAT + 1]
    # signals sig(e)^c₁ (joints 1, 2), sig(e)^c₂; operators (D^{b₁}, D^{b₁+1}), (D^{b₂−1}, D^{b₂})
    f = np.empty(4)
    f[0] = sig_pow(e0, C[_C1])
    f[1] = sig_pow(e1, C[_C1 + 1])
    f[2] = sig_pow(e0, C[_C2])
    f[3] = sig_pow(e1, C[_C2 + 1])
    d = np.empty((4, 2))
    w, g, dec, buf, tail = mem
    S[_RING] = gl_push(w, g, dec, buf, tail, int(S[_RING]), f, d)
    v0 = 0.0
    v1 = 0.0
    for i in range(2):
        a1 = C[_A1 + i]
        a2 = C[_A2 + i]
        si = (de0 if i == 0 else de1) + a1 * d[i, 0] + a2 * d[2 + i, 0]
        eta = S[_ETA + i]
        rate = eta_rate(eta, si, C[_EMIN + i], C[_EMAX + i], C[_TH1 + i], C[_TH2 + i], C[_DELTA + i])
        eta = max(eta + h * rate, 0.0)  # eq 16, forward Euler
        S[_ETA + i] = eta
        eta2 = C[_TH3 + i] * eta
        sgn = 1.0 if si > 0.0 else (-1.0 if si < 0.0 else 0.0)
        S[_INT + i] += h * sgn
        phi = ref[DDQ_R, i] + a1 * d[i, 1] + a2 * d[2 + i, 1] + eta * math.copysign(math.sqrt(abs(si)), si)
        phi += eta2 * S[_INT + i]
        sig[SIG_S + i] = si
        sig[SIG_ETA1 + i] = eta
        sig[SIG_ETA2 + i] = eta2
        if i == 0:
            v0 = C[M_BAR] * phi + nh0
        else:
            v1 = C[M_BAR + 1] * phi + nh1
    flags = saturate(v0, v1, lim, sig)
    leso_epilogue(S, sig, e0, e1, de0, de1, nh0, nh1)
    return flags


@reset_law
def proposed_reset(C: FloatArray, S: FloatArray, mem: Memory, q: FloatArray, dq: FloatArray, n_hat: FloatArray) -> None:
    """The LESO's restart, η̂₁ at its initial value, no integral of sgn(s), the fractional memory
    cleared."""
    leso_reset(C, S, q, dq, n_hat)
    for i in range(2):
        S[_ETA + i] = C[_EINIT + i]
        S[_INT + i] = 0.0
    S[_RING] = 0.0
    _w, _g, _dec, buf, tail = mem
    buf[:, :] = 0.0
    tail[:, :] = 0.0


class Proposed(Controller):
    """LESO + AST-FONTSMC for two joints."""

    name = "proposed"
    LAW = proposed_law
    RESET = proposed_reset

    def __init__(self, params: ProposedParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        p = params
        b1, b2 = p.b1, p.b2
        orders = [[b1[0], b1[0] + 1], [b1[1], b1[1] + 1], [b2[0] - 1, b2[0]], [b2[1] - 1, b2[1]]]
        self.fractional = FractionalBank(orders, h, FractionalMemory(window=p.frac_window, horizon=p.frac_horizon))
        gains = {name: getattr(p, name) for name in PROPOSED_C.names}  # named as the parameters
        self.C = PROPOSED_C.pack(gains, leso_constants(p.omega_o, p.m_bar, h))
        self.S = PROPOSED_S.pack({"eta1": p.eta_init, "int_sgn": (0.0, 0.0), "ring": 0.0}, np.zeros(LESO_S.size))
        w, g, dec = self.fractional.weights
        self.memory = (w, g, dec, np.zeros((4, 2 * p.frac_window)), np.zeros((4, dec.shape[0])))

    @property
    def eta1(self) -> list[float]:
        """The adaptive gain η̂₁ per joint (eq 16)."""
        return PROPOSED_S.view(self.S, "eta1").tolist()

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        """(q̂̇, N̂) of the LESO."""
        return LESO_S.view(self.S, "dq_hat").tolist(), leso_n_hat(self.C, self.S)
