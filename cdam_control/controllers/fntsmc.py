"""Baseline: fast nonsingular terminal sliding mode control (FNTSMC, ref [49] of the paper).

    s = e + k₁·sig(e)^α + k₂·sig(ė)^β,            1 < β < 2,  α > β
    u = M̄·[q̈_r + (k₂β)⁻¹·sig(ė)^(2−β)·(1 + k₁α|e|^(α−1)) + ω·sgn(s)]

with e = q_r − q from the measurement and ė from a first-order filtered difference of it
(cut-off `velocity_cutoff_hz`): this baseline has no observer, so it has no disturbance
estimate either. The paper leaves open what ω is; we read it as the gain of the switching
reaching term in units of acceleration (rad/s²), so M̄·ω is the switching torque. M̄ is not given
for FNTSMC either; we use the proposed controller's (Table 1). It is the controller that is
expected to chatter.

`boundary_layer` φ (not in the paper; 0, its sgn, by default) replaces sgn(s) by sat(s/φ): the
boundary layer of Slotine & Li (Applied Nonlinear Control, 1991, §7.3). On a rig whose cables
have slack, sgn(s) drives the hanging arm round its dead band in a limit cycle (the hold of
every run: docs/tuning.md); within |s| < φ the switching term is a gain of ω/φ instead.
That gain alone leaves a steady error wherever the switching term has to hold a load (gravity:
e = φ·G/(M̄ω)). `integral_rate` k₀ (not in the paper; 0, off, by default) adds the conditional
integrator of Seshagiri & Khalil (Automatica 41, 2005, eqs (8)–(9)):

    s = e + k₁·sig(e)^α + k₂·sig(ė)^β + k₀σ,     σ̇ = −k₀σ + φ·sat(s/φ),   σ(0) = 0

Inside the layer σ̇ is the surface without σ (an integral of it), so the load is taken by σ and
e → 0; outside it, σ decays to at most φ/k₀ (no wind-up). It needs φ > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cdam_control.config import check_pairs
from cdam_control.controllers.base import (
    DDQ_R,
    DQ_R,
    Q_R,
    SIG_DE,
    SIG_DQ_HAT,
    SIG_E,
    SIG_ETA1,
    SIG_ETA2,
    SIG_N_HAT,
    SIG_Q_HAT,
    SIG_S,
    Controller,
    Dim,
    FloatArray,
    Memory,
    Pair,
    ParamsError,
    Space,
    law,
    reset_law,
    saturate,
    sig_pow,
)
from cdam_control.filters import filtered_rate, lowpass_coefficient
from cdam_control.law_arrays import ArrayLayout
from cdam_control.model import Vector


@dataclass(frozen=True)
class FntsmcParams:
    """The FNTSMC baseline's gains (Table 1), with the rules each must keep."""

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
    boundary_layer: Pair = field(
        default=(0.0, 0.0),
        metadata={"doc": "φ: sat(s/φ) for sgn(s) [rad], >= 0 (0: the paper's sgn; not in the paper)"},
    )
    integral_rate: Pair = field(
        default=(0.0, 0.0),
        metadata={"doc": "k₀: the boundary layer's conditional integrator [1/s], >= 0 (0: none; not in the paper)"},
    )

    def __post_init__(self) -> None:
        check_pairs(self, "fntsmc", ("k1", "k2", "omega", "m_bar"), lambda x: x > 0, "> 0")
        check_pairs(self, "fntsmc", ("beta",), lambda x: 1 < x < 2, "in (1, 2)")
        check_pairs(self, "fntsmc", ("alpha",), lambda x: x > 0, "> 0")
        check_pairs(self, "fntsmc", ("boundary_layer", "integral_rate"), lambda x: x >= 0, ">= 0")
        if any(k > 0 and phi == 0 for k, phi in zip(self.integral_rate, self.boundary_layer, strict=False)):
            raise ParamsError(
                f"fntsmc.integral_rate needs a boundary_layer > 0 on its joint, got {list(self.integral_rate)} "
                f"with {list(self.boundary_layer)}"
            )
        if any(a <= b for a, b in zip(self.alpha, self.beta, strict=False)):
            raise ParamsError(f"fntsmc.alpha must be > fntsmc.beta, got {list(self.alpha)} and {list(self.beta)}")
        v = self.velocity_cutoff_hz
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ParamsError(f"fntsmc.velocity_cutoff_hz: must be a positive number, got {v!r}")

    def check(self, h: float) -> None:
        """The rule that depends on the sample time: the conditional integrator's rate below 1/h."""
        if any(k * h >= 1.0 for k in self.integral_rate):
            raise ParamsError(
                f"fntsmc.integral_rate must be below 1/h ({1.0 / h:g} 1/s), got {list(self.integral_rate)}"
            )
        if self.velocity_cutoff_hz >= 0.5 / h:
            raise ParamsError(
                f"fntsmc.velocity_cutoff_hz must be below Nyquist ({0.5 / h:g} Hz), got {self.velocity_cutoff_hz}"
            )


def _to_params(v: Any, base: Any) -> dict[str, Any]:
    # alpha = beta + alpha_gap keeps α > β; omega = tau_switch/m_bar: ω is read as an acceleration
    # gain (rad/s²) whose switching torque M̄·ω is searched below the torque limit.
    beta, gap, m, tau = v["beta"], v["alpha_gap"], v["m_bar"], v["tau_switch"]
    return {
        "beta": beta,
        "alpha": (beta[0] + gap[0], beta[1] + gap[1]),
        "k1": v["k1"],
        "k2": v["k2"],
        "m_bar": m,
        "omega": (tau[0] / m[0], tau[1] / m[1]),
        "velocity_cutoff_hz": v["velocity_cutoff_hz"],
        "boundary_layer": v["boundary_layer"],
        "integral_rate": v["integral_rate"],
    }


def _from_params(p: Any) -> dict[str, Any]:
    return {
        "alpha_gap": tuple(a - b for a, b in zip(p.alpha, p.beta, strict=True)),
        "tau_switch": tuple(m * w for m, w in zip(p.m_bar, p.omega, strict=True)),
    }


# Where the search also starts from a set with the paper's sgn (φ = 0): with the layer at the top
# of its range and the integrator at a quarter of its. Without such a start, the search (300
# trials over 16 dimensions) does not find the region where the two act together (docs/tuning.md).
LAYER_START = {"boundary_layer": (0.05, 0.05), "integral_rate": (5.0, 5.0)}


def _variants(p: Any) -> list[tuple[str, dict[str, Any]]]:
    if any(p.boundary_layer):
        return []
    what = " and ".join(f"{k} {v[0]:g}" for k, v in LAYER_START.items())
    return [(f"with {what}", LAYER_START)]


SPACE = Space(
    (
        Dim("beta", 1.05, 1.95, log=False),
        Dim("alpha_gap", 0.05, 3.0),
        Dim("k1", 0.01, 100.0),
        Dim("k2", 1e-3, 10.0),
        Dim("tau_switch", 1e-3, 1.8),
        Dim("m_bar", 1e-3, 0.1),
        Dim("velocity_cutoff_hz", 5.0, 200.0, per_joint=False),
        Dim("boundary_layer", 0.0, 0.1, log=False),  # (0: the paper's sgn)
        Dim("integral_rate", 0.0, 20.0, log=False),  # (used where boundary_layer > 0)
    ),
    _to_params,
    _from_params,
    _variants,
)

# C: α, β, k₁, k₂, ω, M̄ (two joints each), the filter coefficient λ, then φ, k₀ (two each);
# the pairs are named as the parameters they hold.
FNTSMC_C = ArrayLayout.of("alpha", "beta", "k1", "k2", "omega", "m_bar", ("lp", 1), "boundary_layer", "integral_rate")
_ALPHA, _BETA, _K1, _K2, _OMEGA, _M, _LP, _PHI, _K0 = FNTSMC_C.starts
# S: the previous measurement, the filtered q̇, the conditional integrator σ.
FNTSMC_S = ArrayLayout.of("q_prev", "dq", "sigma")
_QPREV, _DQ, _SIGMA = FNTSMC_S.starts


@law
def fntsmc_law(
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
    """The FNTSM surface and law on the measurement, with a filtered difference for q̇."""
    v0 = 0.0
    v1 = 0.0
    for i in range(2):
        S[_DQ + i] = filtered_rate(S[_DQ + i], y[i], S[_QPREV + i], C[_LP], h)
        a = C[_ALPHA + i]
        b = C[_BETA + i]
        k1 = C[_K1 + i]
        k2 = C[_K2 + i]
        ei = ref[Q_R, i] - y[i]
        dei = ref[DQ_R, i] - S[_DQ + i]
        k0 = C[_K0 + i]
        si = ei + k1 * sig_pow(ei, a) + k2 * sig_pow(dei, b) + k0 * S[_SIGMA + i]
        eq = sig_pow(dei, 2.0 - b) * (1.0 + k1 * a * abs(ei) ** (a - 1.0)) / (k2 * b)
        phi = C[_PHI + i]
        if phi > 0.0:
            sgn = max(-1.0, min(1.0, si / phi))
            S[_SIGMA + i] += h * (phi * sgn - k0 * S[_SIGMA + i])
        else:
            sgn = 1.0 if si > 0.0 else (-1.0 if si < 0.0 else 0.0)
        sig[SIG_E + i] = ei
        sig[SIG_DE + i] = dei
        sig[SIG_Q_HAT + i] = y[i]  # the measurement: no observer
        sig[SIG_DQ_HAT + i] = S[_DQ + i]
        sig[SIG_N_HAT + i] = np.nan
        sig[SIG_S + i] = si
        sig[SIG_ETA1 + i] = np.nan
        sig[SIG_ETA2 + i] = np.nan
        v = C[_M + i] * (ref[DDQ_R, i] + eq + C[_OMEGA + i] * sgn)
        if i == 0:
            v0 = v
        else:
            v1 = v
    S[_QPREV] = y[0]
    S[_QPREV + 1] = y[1]
    return saturate(v0, v1, lim, sig)


@reset_law
def fntsmc_reset(C: FloatArray, S: FloatArray, mem: Memory, q: FloatArray, dq: FloatArray, n_hat: FloatArray) -> None:
    """Start from a measured position: the previous measurement `q`, the velocity `dq`, no
    integral."""
    for i in range(2):
        S[_QPREV + i] = q[i]
        S[_DQ + i] = dq[i]
        S[_SIGMA + i] = 0.0


class Fntsmc(Controller):
    """The FNTSMC baseline on the measured angle, with a filtered difference for q̇ (no observer)."""

    name = "fntsmc"
    LAW = fntsmc_law
    RESET = fntsmc_reset

    def __init__(self, params: FntsmcParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        p = params
        lp = lowpass_coefficient(p.velocity_cutoff_hz, h)
        values = {name: getattr(p, name) for name in FNTSMC_C.names if name != "lp"}
        self.C = FNTSMC_C.pack({**values, "lp": lp})
        self.S = np.zeros(FNTSMC_S.size)

    @property
    def velocity_filter(self) -> float:
        """The filtered difference's coefficient: q̇ += λ((q − q_prev)/h − q̇), λ = 1 − e^(−2π f_c h)."""
        return float(self.C[_LP])

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        """(the filtered velocity, None): FNTSMC has no disturbance estimate."""
        return FNTSMC_S.view(self.S, "dq").tolist(), None
