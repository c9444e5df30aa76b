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

import numpy as np

from cdam_control.controllers.base import Controller, FloatArray, Pair, ParamsError, check_pairs
from cdam_control.fractional import FractionalBank, FractionalMemory
from cdam_control.model import Vector
from cdam_control.observers import Leso, as_floats

# ω_o·h above this makes β = e^(−ω_o h) < 0.7 % of a sample: the observer just copies the
# measurement (all noise, no estimate), so we refuse it.
MAX_OMEGA_H = 5.0
# Longest exact fractional window: the sums cost ~4 µs per 1000 samples (bench/bench_fractional.py).
MAX_FRAC_WINDOW = 5000


def check_observer_bandwidth(prefix: str, omega_o: Pair, h: float) -> None:
    for w in omega_o:
        if not (0.0 < w * h <= MAX_OMEGA_H):
            raise ParamsError(
                f"{prefix}.omega_o: omega_o*h must be in (0, {MAX_OMEGA_H}] at h = {h:g} s "
                f"(omega_o <= {MAX_OMEGA_H / h:g} rad/s), got {list(omega_o)}"
            )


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
        p = "proposed"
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
                    f"proposed.eta_min must be < proposed.eta_max, got {list(self.eta_min)} and {list(self.eta_max)}"
                )
            if not self.eta_min[i] <= self.eta_init[i] <= self.eta_max[i]:
                raise ParamsError(f"proposed.eta_init must lie in [eta_min, eta_max], got {list(self.eta_init)}")
        if (
            isinstance(self.frac_window, bool)
            or not isinstance(self.frac_window, int)
            or not 2 <= self.frac_window <= MAX_FRAC_WINDOW
        ):
            raise ParamsError(
                f"proposed.frac_window: must be an integer of 2 to {MAX_FRAC_WINDOW} samples (each tick sums "
                f"8 x frac_window weights: {MAX_FRAC_WINDOW} costs ~20 us of the 1 ms period here), "
                f"got {self.frac_window!r}"
            )
        if (
            isinstance(self.frac_horizon, bool)
            or not isinstance(self.frac_horizon, (int, float))
            or not (math.isfinite(self.frac_horizon) and self.frac_horizon > 0)
        ):
            raise ParamsError(f"proposed.frac_horizon: must be a positive number of seconds, got {self.frac_horizon!r}")
        if any(t2 <= t1 for t1, t2 in zip(self.theta1, self.theta2, strict=False)):
            warnings.warn(
                f"proposed.theta2 {list(self.theta2)} <= theta1 {list(self.theta1)}: the paper's text needs "
                "theta2 > theta1 (faster decrease inside the band); Table 1 prints theta1 = 60 > theta2 = 30. "
                "Kept as given.",
                ThetaOrderWarning,
                stacklevel=3,
            )

    def check(self, h: float) -> None:
        """Rules that depend on the sample time."""
        check_observer_bandwidth("proposed", self.omega_o, h)


class Proposed(Controller):
    """LESO + AST-FONTSMC for two joints."""

    name = "proposed"

    def __init__(self, params: ProposedParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        p = params
        self.leso = Leso(p.omega_o, p.m_bar, h)
        # Signals: sig(e)^c₁ for joints 1, 2, then sig(e)^c₂; operators: (D^{b₁}, D^{b₁+1}) on the
        # first pair, (D^{b₂−1}, D^{b₂}) on the second.
        b1, b2 = p.b1, p.b2
        orders = [[b1[0], b1[0] + 1], [b1[1], b1[1] + 1], [b2[0] - 1, b2[0]], [b2[1] - 1, b2[1]]]
        self.fractional = FractionalBank(orders, h, FractionalMemory(window=p.frac_window, horizon=p.frac_horizon))
        self.eta1 = list(p.eta_init)
        self.int_sgn = [0.0, 0.0]

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        self.leso.reset(q, dq, n_hat)
        self.fractional.reset()
        self.eta1 = list(self.params.eta_init)
        self.int_sgn = [0.0, 0.0]
        self.u = [0.0, 0.0]

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        return list(self.leso.dq), self.leso.n_hat

    def step(self, q: Vector, q_r: Vector, dq_r: Vector, ddq_r: Vector) -> FloatArray:
        h = self.h
        p = self.params
        leso = self.leso
        leso.update(q, self.u)
        qr, dqr, ddqr = as_floats(q_r), as_floats(dq_r), as_floats(ddq_r)
        e = [qr[0] - leso.q[0], qr[1] - leso.q[1]]
        de = [dqr[0] - leso.dq[0], dqr[1] - leso.dq[1]]
        c1, c2 = p.c1, p.c2
        d = self.fractional.push(
            [
                math.copysign(abs(e[0]) ** c1[0], e[0]),
                math.copysign(abs(e[1]) ** c1[1], e[1]),
                math.copysign(abs(e[0]) ** c2[0], e[0]),
                math.copysign(abs(e[1]) ** c2[1], e[1]),
            ]
        ).tolist()
        n_hat = leso.n_hat
        s = [0.0, 0.0]
        eta2 = [0.0, 0.0]
        u = [0.0, 0.0]
        for i in (0, 1):
            a1, a2 = p.a1[i], p.a2[i]
            si = de[i] + a1 * d[i][0] + a2 * d[2 + i][0]
            # eq 16 as a rate, forward Euler
            eta = self.eta1[i]
            rate = eta_rate(eta, si, p.eta_min[i], p.eta_max[i], p.theta1[i], p.theta2[i], p.delta[i])
            eta = max(eta + h * rate, 0.0)
            self.eta1[i] = eta
            eta2[i] = p.theta3[i] * eta
            sgn = (si > 0.0) - (si < 0.0)
            self.int_sgn[i] += h * sgn
            phi = ddqr[i] + a1 * d[i][1] + a2 * d[2 + i][1] + eta * math.copysign(math.sqrt(abs(si)), si)
            phi += eta2[i] * self.int_sgn[i]
            s[i] = si
            u[i] = p.m_bar[i] * phi + n_hat[i]
        u = self._saturate(u[0], u[1])
        self._sig = [*e, *de, *leso.q, *leso.dq, *n_hat, *s, *self.eta1, *eta2, *u]
        return np.array(u)
