"""Conditions a gain set can be checked against before it runs.

`unstable()` lists the conditions that are computed, not rules of thumb (a spectral radius of
the discrete loop on the nominal plant ≥ 1): controller_node refuses a set that breaks one.
`violations()` adds the rules of thumb, which are warned about.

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
* **Composite** — its damping term −k_v·θ̇ acts on the rotor through the filtered difference of
  θ and the one-sample delay. At the frequencies where that loop could fail the cable barely holds
  the rotor, so the loop is a free rotor inertia J_m under that feedback: stable iff its spectral
  radius is < 1 (`rotor_loop_radius`). It needs the plant's J_m, so it is checked where a plant is
  known (cdam-sim, cdam-tune, bench_margins), not in the node.

Each controller's `ControllerSpec` holds its `Conditions` (LADRC, PROPOSED, FNTSMC, COMPOSITE
below); a controller that declares none gets one line from `violations()` saying nothing was
checked, so that a new law is not taken as having passed. `violations()` returns one line per
broken condition; an empty list means none was found.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cdam_control.filters import lowpass_coefficient
from cdam_control.model import PlantParams, effective_inertia
from cdam_control.observers import leso_gains

if TYPE_CHECKING:  # the controllers' specs hold this module's conditions: no import of them here
    from cdam_control.controllers.composite import CompositeParams
    from cdam_control.controllers.fntsmc import FntsmcParams
    from cdam_control.controllers.ladrc import LadrcParams
    from cdam_control.controllers.proposed import ProposedParams

FloatArray = NDArray[np.float64]


def _leso_loop_radius(
    omega_o: float, m_bar: float, h: float, kp: float, kd: float, delay: int = 1, plant_gain: float = 1.0
) -> float:
    """Spectral radius of one joint's discrete loop: plant q̈ = g·u/M̄ (ZOH; g = `plant_gain`, 1 on
    the nominal plant), the current-observer LESO with the torque it commanded,
    u = M̄(−k_p ẑ₁ − k_d ẑ₂ − ẑ₃), `delay` samples of transport."""
    b = 1.0 / m_bar
    bp = plant_gain * b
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
        qn = q + h * dq + 0.5 * h * h * bp * applied
        dqn = dq + h * bp * applied
        return np.array([qn, dqn, z1n, z2n, z3n, u])

    a = np.column_stack([step(e) for e in np.eye(n)])
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def ladrc_loop_gain(omega_c: float, omega_o: float, m_bar: float, h: float, delay: int, theta: FloatArray) -> Any:
    """L(e^{jθ}) of one LADRC joint on its nominal plant, the loop broken at the plant input:
    L = −C(z)·z^(−delay)·P(z), P the ZOH double integrator with b = 1/M̄, C the LESO + PD law from
    y to u (its own torque fed back into the observer). The closed loop is 1 + L = 0."""
    b = 1.0 / m_bar
    kp, kd = omega_c * omega_c, 2.0 * omega_c
    lc = leso_gains([omega_o], h)[0]
    phi = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gam = np.array([0.5 * h * h * b, h * b, 0.0])
    corr = np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])
    az, bz = corr @ phi, corr @ gam
    k = m_bar * np.array([-kp, -kd, -1.0])
    # controller state [ẑ (3), u_{k−1}], input y_k, output u_k
    a_c = np.zeros((4, 4))
    a_c[:3, :3], a_c[:3, 3] = az, bz
    a_c[3, :3], a_c[3, 3] = k @ az, k @ bz
    b_c = np.concatenate([lc, [k @ lc]])
    c_c = a_c[3]
    d_c = float(k @ lc)
    z = np.exp(1j * np.asarray(theta))
    out = np.empty(z.shape, dtype=complex)
    for i, zi in enumerate(z.ravel()):
        c = c_c @ np.linalg.solve(zi * np.eye(4) - a_c, b_c) + d_c
        p = 0.5 * h * h * b * (zi + 1.0) / (zi - 1.0) ** 2
        out.ravel()[i] = -c * p * zi ** (-delay)
    return out


def ladrc_margins(omega_c: float, omega_o: float, m_bar: float, h: float, delay: int = 1) -> tuple[float, float]:
    """(gain margin, phase margin [deg]) of one LADRC joint's discrete loop with `delay` samples
    (the rig's one): the factor on the plant gain, and the phase, that would put the loop on the
    edge of instability. Read off L(e^{jθ}) on a dense grid up to Nyquist."""
    theta = np.geomspace(1e-4, np.pi, 20000)
    lg = ladrc_loop_gain(omega_c, omega_o, m_bar, h, delay, theta)
    mag, ph = np.abs(lg), np.unwrap(np.angle(lg))
    # phase crossovers: ∠L = −180° (mod 360°); the gain margin is the smallest 1/|L| there
    cross = np.nonzero(np.diff(np.floor((ph + np.pi) / (2 * np.pi))))[0]
    gm = min((1.0 / mag[i] for i in cross if mag[i] < 1.0), default=math.inf)
    gains = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
    pm = min(
        ((math.degrees(ph[i]) + 180.0) % 360.0 for i in gains),
        default=math.inf,
    )
    return float(gm), float(pm)


def cable_modes(plant: PlantParams, pose: tuple[float, float] = (-0.6, 0.6)) -> tuple[float, float]:
    """Each joint's cable mode ω = √(K_s(1/J_m + 1/M_eff)) [rad/s], M_eff the link inertia at `pose`."""
    m = effective_inertia(plant, pose)
    return (
        math.sqrt(plant.k_s[0] * (1.0 / plant.j_m[0] + 1.0 / m[0])),
        math.sqrt(plant.k_s[1] * (1.0 / plant.j_m[1] + 1.0 / m[1])),
    )


def rotor_loop_radius(k_v: float, j_m: float, h: float, cutoff_hz: float, d_m: float = 0.0) -> float:
    """Spectral radius of a free rotor (inertia `j_m`, viscous damping `d_m`) under the
    composite's damping torque −k_v·θ̇, θ̇ the low-passed difference of the sampled θ, applied
    one sample late, held over the period (Euler in the rotor's own damping, h·d_m/J_m ≪ 1).

    State (ω_k, ω_{k−1}, u_{k−1}, f_{k−1}, c_{k−1}): the difference d_k = (θ_k − θ_{k−1})/h ≈
    ω_{k−1} + h·u_{k−1}/(2 J_m), the filter f_k = f_{k−1} + λ(d_k − f_{k−1}), the command
    c_k = −k_v f_k, the torque applied over the period u_k = c_{k−1}, and
    ω_{k+1} = ω_k + h·(u_k − d_m ω_k)/J_m."""

    lam = lowpass_coefficient(cutoff_hz, h)
    f = np.array([0.0, lam, lam * h / (2.0 * j_m), 1.0 - lam, 0.0])
    a = np.zeros((5, 5))
    a[0] = [1.0 - h * d_m / j_m, 0.0, 0.0, 0.0, h / j_m]
    a[1, 0] = 1.0
    a[2, 4] = 1.0
    a[3] = f
    a[4] = -k_v * f
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def rotor_k_v_limit(j_m: float, h: float, cutoff_hz: float, d_m: float = 0.0) -> float:
    """The k_v at which `rotor_loop_radius` reaches 1 (about 780·J_m at 1 kHz and a 200 Hz θ̇)."""
    from scipy.optimize import brentq

    return float(brentq(lambda k: rotor_loop_radius(k, j_m, h, cutoff_hz, d_m) - 1.0, 1e-9, 1e4 * j_m / h))


def ladrc_unstable(params: LadrcParams, h: float, plant: PlantParams | None) -> list[str]:
    """LADRC's discrete closed loop on the nominal plant (b0 = 1/M̄, one-sample delay)."""
    out = []
    for i in range(2):
        wc = params.omega_c[i]
        r = _leso_loop_radius(params.omega_o[i], params.m_bar[i], h, wc * wc, 2.0 * wc)
        if r >= 1.0:
            out.append(
                f"ladrc joint {i + 1}: the discrete closed loop on the nominal plant (b0 = 1/m_bar, "
                f"one-sample delay) is unstable (spectral radius {r:.4f} >= 1): omega_c {wc:g} with "
                f"omega_o {params.omega_o[i]:g} rad/s at h = {h:g} s"
            )
    return out


def composite_unstable(params: CompositeParams, h: float, plant: PlantParams | None) -> list[str]:
    """The composite's rotor damping loop, where the plant's J_m is known."""
    out: list[str] = []
    if plant is None:
        return out
    for i in range(2):
        r = rotor_loop_radius(params.k_v[i], plant.j_m[i], h, params.motor_velocity_cutoff_hz, plant.d_m[i])
        if r >= 1.0:
            out.append(
                f"composite joint {i + 1}: the rotor damping loop is unstable (spectral radius {r:.3f} >= 1): "
                f"k_v {params.k_v[i]:g} on a rotor of J_m {plant.j_m[i]:g} kg m^2 through the one-sample delay "
                f"at h = {h:g} s; lower k_v"
            )
    return out


def proposed_rules(params: ProposedParams, h: float, torque_limit: tuple[float, float]) -> list[str]:
    """The super-twisting gains stay positive: η_min > 0 (eq 16)."""
    return [
        f"{params.SECTION} joint {i + 1}: eta_min = 0 lets the super-twisting gains vanish (eq 16)"
        for i in range(2)
        if params.eta_min[i] <= 0.0
    ]


def fntsmc_rules(params: FntsmcParams, h: float, torque_limit: tuple[float, float]) -> list[str]:
    """The switching torque M̄·ω below the torque limit."""
    out = []
    for i in range(2):
        tau = params.m_bar[i] * params.omega[i]
        if tau > torque_limit[i]:
            out.append(
                f"fntsmc joint {i + 1}: switching torque m_bar*omega = {tau:g} N m exceeds the torque limit "
                f"{torque_limit[i]:g} N m: saturated by construction"
            )
    return out


def _nothing(params: Any, h: float, other: Any) -> list[str]:
    return []


@dataclass(frozen=True)
class Conditions:
    """What can be checked of a controller's gain set before it runs, as its `ControllerSpec`
    declares it: `unstable(params, h, plant)`, the computed conditions (controller_node refuses
    a set that breaks one; `plant` is None where none is known), and `rules(params, h,
    torque_limit)`, the rules of thumb (warned about). Each returns one line per broken one."""

    unstable: Callable[[Any, float, PlantParams | None], list[str]] = _nothing
    rules: Callable[[Any, float, tuple[float, float]], list[str]] = _nothing


LADRC = Conditions(unstable=ladrc_unstable)
COMPOSITE = Conditions(unstable=composite_unstable, rules=proposed_rules)  # its AST part is the proposed law's
PROPOSED = Conditions(rules=proposed_rules)  # no spectral condition: see the module's docstring
FNTSMC = Conditions(rules=fntsmc_rules)


def conditions(name: str) -> Conditions | None:
    """The stability conditions controller `name` declares (None: it declares none)."""
    from cdam_control.controllers import spec_of

    return spec_of(name).conditions


def unstable(name: str, params: Any, h: float, plant: PlantParams | None = None) -> list[str]:
    """The computed stability conditions `params` of controller `name` break (with `plant`, also
    those that need the plant's values), as its spec declares them."""
    c = conditions(name)
    return c.unstable(params, h, plant) if c is not None else []


def check_stable(name: str, params: Any, h: float) -> None:
    """Raise ParamsError when `params` of controller `name` break a computed condition
    (`unstable()`): controller_node runs no such set."""
    from cdam_control.controllers.base import ParamsError

    broken = unstable(name, params, h)
    if broken:
        raise ParamsError(f"refused, the set would not be stable: {'; '.join(broken)}")


def violations(
    name: str, params: Any, h: float, torque_limit: tuple[float, float], plant: PlantParams | None = None
) -> list[str]:
    """The conditions of this module that `params` of controller `name` break (with `plant`, also
    those that need the plant's values): `unstable()`'s, then the rules of thumb. A controller
    that declares no conditions says so here (one line), so that none is taken for a pass."""
    c = conditions(name)
    if c is None:
        return [f"{name}: declares no stability conditions (its ControllerSpec has none): nothing was checked"]
    return c.unstable(params, h, plant) + c.rules(params, h, torque_limit)
