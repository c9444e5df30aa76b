"""Conditions a gain set can be checked against before it runs (warnings, not rules).

The paper's own condition (eq 34, η̂₁ ≥ (k₁ + 4θ₂₁² − 2f₁₁)/(8θ₂₁k₁) + 4θ₂₁f₁₁/k₁) cannot be
evaluated: k₁ is a free coefficient of the Lyapunov function, and f₁₁ bounds the derivative of
the LESO's estimation error, which the paper does not give. What can be stated and checked here:

* **LADRC** — the loop is linear, so its discrete closed loop on the nominal plant (a double
  integrator with b₀ = 1/M̄ per joint, the ZOH current-observer LESO, the PD law, and the rig's
  one-sample transport delay) is stable iff its spectral radius is < 1.
* **AST (proposed)** — the super-twisting gains must stay positive: η_min > 0 (eq 16 lets η̂₁ fall
  to η_min, and η̂₂ = θ₃η̂₁). (θ₂ > θ₁, erratum 1, is warned about by the parameter set itself.)
  The rest of the proposed law (sig(e)^c with c < 1, fractional operators) has no linearisation at
  e = 0, so no spectral condition is stated for it; its LESO alone is stable for every ω_o > 0 by
  construction (triple pole at e^(−ω_o h)).
* **FNTSMC** — the switching torque M̄·ω must be below the torque limit, or the controller is
  saturated by construction whatever the plant.

`violations()` returns one line per broken condition; an empty list means none was found.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdam_control.controllers import FntsmcParams, LadrcParams, ProposedParams
from cdam_control.observers import leso_gains


def _leso_loop_radius(omega_o: float, m_bar: float, h: float, kp: float, kd: float, delay: int = 1) -> float:
    """Spectral radius of one joint's discrete loop: plant q̈ = u/M̄ (ZOH), the current-observer
    LESO with the torque it commanded, u = M̄(−k_p ẑ₁ − k_d ẑ₂ − ẑ₃), `delay` samples of transport."""
    b = 1.0 / m_bar
    l1, l2, l3 = leso_gains([omega_o], h)[0]
    # state: q, q̇ (plant), ẑ (3, last estimate), u_{k-1} (the last command, in flight when delayed)
    n = 2 + 3 + 1

    def step(s: np.ndarray) -> np.ndarray:
        q, dq, z1, z2, z3, u1 = s
        acc = z3 + b * u1  # LESO predicts with the torque it commanded last
        zp1 = z1 + h * (z2 + 0.5 * h * acc)
        zp2 = z2 + h * acc
        innov = q - zp1
        z1n, z2n, z3n = zp1 + l1 * innov, zp2 + l2 * innov, z3 + l3 * innov
        u = m_bar * (-kp * z1n - kd * z2n - z3n)
        applied = u1 if delay else u
        qn = q + h * dq + 0.5 * h * h * b * applied
        dqn = dq + h * b * applied
        return np.array([qn, dqn, z1n, z2n, z3n, u])

    a = np.column_stack([step(e) for e in np.eye(n)])
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def violations(name: str, params: Any, h: float, torque_limit: tuple[float, float]) -> list[str]:
    """The conditions of this module that `params` of controller `name` break."""
    out: list[str] = []
    if isinstance(params, LadrcParams):
        for i in range(2):
            wc = params.omega_c[i]
            r = _leso_loop_radius(params.omega_o[i], params.m_bar[i], h, wc * wc, 2.0 * wc)
            if r >= 1.0:
                out.append(
                    f"ladrc joint {i + 1}: the discrete closed loop on the nominal plant (b0 = 1/m_bar, "
                    f"one-sample delay) is unstable (spectral radius {r:.4f} >= 1): omega_c {wc:g} with "
                    f"omega_o {params.omega_o[i]:g} rad/s at h = {h:g} s"
                )
    elif isinstance(params, ProposedParams):
        for i in range(2):
            if params.eta_min[i] <= 0.0:
                out.append(f"proposed joint {i + 1}: eta_min = 0 lets the super-twisting gains vanish (eq 16)")
    elif isinstance(params, FntsmcParams):
        for i in range(2):
            tau = params.m_bar[i] * params.omega[i]
            if tau > torque_limit[i]:
                out.append(
                    f"fntsmc joint {i + 1}: switching torque m_bar*omega = {tau:g} N m exceeds the torque limit "
                    f"{torque_limit[i]:g} N m: saturated by construction"
                )
    return out
