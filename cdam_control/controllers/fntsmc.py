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
from dataclasses import dataclass, field

import numpy as np

from cdam_control.controllers.base import NAN, Controller, FloatArray, Pair, ParamsError, check_pairs
from cdam_control.model import Vector
from cdam_control.observers import as_floats


@dataclass(frozen=True)
class FntsmcParams:
    alpha: Pair = field(default=(3.5, 4.0), metadata={"doc": "α of s = e + k1 sig(e)^α + k2 sig(ė)^β, > beta"})
    beta: Pair = field(default=(1.6, 1.6), metadata={"doc": "β, 1 < beta < 2"})
    k1: Pair = field(default=(2.0, 2.0), metadata={"doc": "k₁, > 0"})
    k2: Pair = field(default=(1.0, 1.0), metadata={"doc": "k₂, > 0"})
    omega: Pair = field(
        default=(200.0, 100.0), metadata={"doc": "switching gain ω [rad/s^2] (torque m_bar*omega), > 0"}
    )
    m_bar: Pair = field(default=(0.01, 0.04), metadata={"doc": "inertia estimate [kg m^2], > 0 (not in the paper)"})
    velocity_cutoff_hz: float = field(
        default=50.0, metadata={"doc": "cut-off of the filtered difference for ė [Hz], below Nyquist"}
    )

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

    def __init__(self, params: FntsmcParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        self._lp = 1.0 - math.exp(-2.0 * math.pi * params.velocity_cutoff_hz * h)
        self._q_prev = [0.0, 0.0]
        self._dq = [0.0, 0.0]

    @property
    def velocity_filter(self) -> float:
        """The filtered difference's coefficient: q̇ += λ((q − q_prev)/h − q̇), λ = 1 − e^(−2π f_c h)."""
        return self._lp

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        self._q_prev = as_floats(q)
        self._dq = [0.0, 0.0] if dq is None else as_floats(dq)
        self.u = [0.0, 0.0]

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        return list(self._dq), None

    def step(self, q: Vector, q_r: Vector, dq_r: Vector, ddq_r: Vector) -> FloatArray:
        p = self.params
        y, qr, dqr, ddqr = as_floats(q), as_floats(q_r), as_floats(dq_r), as_floats(ddq_r)
        e = [0.0, 0.0]
        de = [0.0, 0.0]
        s = [0.0, 0.0]
        u = [0.0, 0.0]
        for i in (0, 1):
            self._dq[i] += self._lp * ((y[i] - self._q_prev[i]) / self.h - self._dq[i])
            a, b, k1, k2 = p.alpha[i], p.beta[i], p.k1[i], p.k2[i]
            ei = qr[i] - y[i]
            dei = dqr[i] - self._dq[i]
            si = ei + k1 * math.copysign(abs(ei) ** a, ei) + k2 * math.copysign(abs(dei) ** b, dei)
            eq = math.copysign(abs(dei) ** (2.0 - b), dei) * (1.0 + k1 * a * abs(ei) ** (a - 1.0)) / (k2 * b)
            sgn = (si > 0.0) - (si < 0.0)
            e[i], de[i], s[i] = ei, dei, si
            u[i] = p.m_bar[i] * (ddqr[i] + eq + p.omega[i] * sgn)
        self._q_prev = y
        u = self._saturate(u[0], u[1])
        nan = [NAN, NAN]
        self._sig = [*e, *de, *y, *self._dq, *nan, *s, *nan, *nan, *u]
        return np.array(u)
