"""Rigid-flexible coupling dynamics of the 2-DOF cable-driven arm, eqs (1)–(2).

    M(q)q̈ + C(q,q̇)q̇ + G(q) + τ_ext = τ_c,        τ_c = K_s·dz(θ − q) + K_d(θ̇ − q̇)
    Jθ̈ + Dθ̇ + F_c·tanh(θ̇/v_c) + τ_c = u

for a planar two-link arm in the vertical plane (Spong's M, C, G; docs/design.md §5). All motor-side
quantities (θ, J, D, F_c, u) are referred to the joint through the transmission. `dz` is the
cable-slack dead zone of half-width `slack` (the cable transmits nothing while it is slack,
which is where the paper's largest errors occur, at joint reversal); Coulomb friction is
smoothed over `v_c` so that RK4 stays accurate. A payload is a point mass at the end effector.

State x = [q₁, q₂, q̇₁, q̇₂, θ₁, θ₂, θ̇₁, θ̇₂]. The input is held over each sample (zero-order
hold) and integrated with RK4 substeps chosen so that ω_flex·h_sub ≤ 0.2.

The arithmetic is scalar Python on purpose: for eight states it is several times faster than
numpy's per-call overhead, which matters at 1 kHz.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cdam_control.config import ConfigError, load_yaml
from cdam_control.law_arrays import ArrayLayout

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]
Vector = Sequence[float] | FloatArray  # a per-joint value: a list, a tuple or an array


# What an arm of this package can be (SI units): generous for a bench-scale rig, and far below
# what overflows the dynamics (a link of 1e10 m would still be simulated; of 1e300 m, it overflows).
PLANT_UPPER_BOUNDS: dict[str, float] = {
    "m1": 50.0,
    "m2": 50.0,
    "l1": 5.0,
    "l2": 5.0,
    "lc1": 5.0,
    "lc2": 5.0,
    "i1": 50.0,
    "i2": 50.0,
    "g": 30.0,
    "k_s": 1e6,
    "k_d": 1e4,
    "j_m": 10.0,
    "d_m": 100.0,
    "coulomb": 100.0,
    "coulomb_velocity": 10.0,
    "slack": 0.5,
    "payload": 50.0,
}


@dataclass(frozen=True)
class PlantParams:
    """Plant parameters (SI units, joint side). Defaults live in config/plant.yaml; each value
    has a sign rule and an upper bound (`PLANT_UPPER_BOUNDS`)."""

    m1: float
    m2: float
    l1: float
    l2: float
    lc1: float
    lc2: float
    i1: float
    i2: float
    g: float
    k_s: Pair
    k_d: Pair
    j_m: Pair
    d_m: Pair
    coulomb: Pair
    coulomb_velocity: float
    slack: Pair
    payload: float = 0.0

    def __post_init__(self) -> None:
        self._check_signs()
        for name, top in PLANT_UPPER_BOUNDS.items():
            v = getattr(self, name)
            if any(x > top for x in (v if isinstance(v, tuple) else (v,))):
                raise ConfigError(
                    f"plant parameter '{name}' must be at most {top:g} (a bench-scale arm of this package), got {v!r}"
                )

    def _check_signs(self) -> None:
        positive = ("m1", "m2", "l1", "l2", "lc1", "lc2", "i1", "i2", "coulomb_velocity")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"plant parameter '{name}' must be a positive number, got {v!r}")
        if not (isinstance(self.g, (int, float)) and math.isfinite(self.g) and self.g >= 0):
            raise ConfigError(f"plant parameter 'g' must be a number >= 0, got {self.g!r}")
        if not (isinstance(self.payload, (int, float)) and math.isfinite(self.payload) and self.payload >= 0):
            raise ConfigError(f"plant parameter 'payload' must be a number >= 0, got {self.payload!r}")
        for name, strictly in (
            ("k_s", True),
            ("j_m", True),
            ("k_d", False),
            ("d_m", False),
            ("coulomb", False),
            ("slack", False),
        ):
            v = getattr(self, name)
            ok = (
                isinstance(v, tuple)
                and len(v) == 2
                and all(isinstance(x, (int, float)) and math.isfinite(x) and (x > 0 if strictly else x >= 0) for x in v)
            )
            if not ok:
                rule = "> 0" if strictly else ">= 0"
                raise ConfigError(f"plant parameter '{name}' must be a list of two numbers {rule}, got {v!r}")
        if self.lc1 > self.l1 or self.lc2 > self.l2:
            raise ConfigError("plant parameters 'lc1'/'lc2' (centres of mass) must lie within 'l1'/'l2'")

    @classmethod
    def from_mapping(cls, data: Any, source: str = "plant parameters") -> PlantParams:
        """A plant from a mapping of its parameters; ConfigError naming `source` and the parameter
        that is unknown, missing or breaks a rule."""
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping of plant parameters, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(
                f"{source}: unknown plant parameter(s) {', '.join(unknown)}; accepted: {', '.join(names)}"
            )
        required = [f.name for f in fields(cls) if f.default is MISSING]
        missing = [n for n in required if n not in data]
        if missing:
            raise ConfigError(f"{source}: missing plant parameter(s) {', '.join(missing)}")
        kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> PlantParams:
        """A plant from a YAML file (default: the package's `plant.yaml`)."""
        path, data = load_yaml("plant.yaml" if path is None else path)
        return cls.from_mapping(data, source=str(path))

    def with_(self, **changes: Any) -> PlantParams:
        """A copy with `changes` (checked as any set is)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """The parameters as a plain mapping (what a plant file holds)."""
        return asdict(self)

    # Effective link-2 parameters with the payload at the tip (parallel-axis theorem).
    def link2(self) -> tuple[float, float, float]:
        """Link 2 with the payload at its tip: (mass [kg], centre of mass from joint 2 [m], inertia
        about it [kg m^2])."""
        m = self.m2 + self.payload
        lc = (self.m2 * self.lc2 + self.payload * self.l2) / m
        i = self.i2 + self.m2 * (self.lc2 - lc) ** 2 + self.payload * (self.l2 - lc) ** 2
        return m, lc, i


@njit(cache=True, nogil=True, inline="always")
def cable_torque(k: float, kd: float, slack: float, deflection: float, rate: float) -> float:
    """K_s·dz(θ − q) + K_d(θ̇ − q̇), transmitted only while the cable is taut (|θ − q| > slack)."""
    if deflection > slack:
        return k * (deflection - slack) + kd * rate
    if deflection < -slack:
        return k * (deflection + slack) + kd * rate
    return 0.0


# `Plant.constants`, what `derivative` and `plant_step` take: a, b, d, g₁, g₂ (M, C, G), then
# per joint K_s, K_d, slack, J, D, F_c, and the one friction velocity v_c.
PLANT_CONSTANTS = ArrayLayout.of(
    ("a", 1), ("b", 1), ("d", 1), ("g1", 1), ("g2", 1),
    "k_s", "k_d", "slack", "j_m", "d_m", "coulomb", ("coulomb_velocity", 1),
)  # fmt: skip
_A, _B, _D, _G1, _G2, _KS, _KD, _SLACK, _JM, _DM, _FC, _VC = PLANT_CONSTANTS.starts


@njit(cache=True, nogil=True, inline="always")
def derivative(P: FloatArray, x: FloatArray, u1: float, u2: float, e1: float, e2: float, out: FloatArray) -> None:
    """ẋ = f(x, u, τ_ext) of eqs (1)–(2) into `out`; `P` is `Plant.constants` (PLANT_CONSTANTS):
    a, b, d, g₁, g₂ (M = [[a + 2b cos q₂, d + b cos q₂], [d + b cos q₂, d]], G), K_s (2), K_d (2),
    slack (2), J (2), D (2), F_c (2), v_c. x = q₁, q₂, q̇₁, q̇₂, θ₁, θ₂, θ̇₁, θ̇₂."""
    a, b, d, g1c, g2c = P[_A], P[_B], P[_D], P[_G1], P[_G2]
    q1, q2, dq1, dq2, t1, t2, dt1, dt2 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    c2 = math.cos(q2)
    m11 = a + 2.0 * b * c2
    m12 = d + b * c2
    hh = -b * math.sin(q2)
    # C(q, q̇) q̇ with C = [[h q̇₂, h(q̇₁ + q̇₂)], [−h q̇₁, 0]]
    cq1 = hh * dq2 * dq1 + hh * (dq1 + dq2) * dq2
    cq2 = -hh * dq1 * dq1
    g2 = g2c * math.cos(q1 + q2)
    g1 = g1c * math.cos(q1) + g2
    tc1 = cable_torque(P[_KS], P[_KD], P[_SLACK], t1 - q1, dt1 - dq1)
    tc2 = cable_torque(P[_KS + 1], P[_KD + 1], P[_SLACK + 1], t2 - q2, dt2 - dq2)
    r1 = tc1 - cq1 - g1 - e1
    r2 = tc2 - cq2 - g2 - e2
    det = m11 * d - m12 * m12
    vc = P[_VC]
    out[0] = dq1
    out[1] = dq2
    out[2] = (d * r1 - m12 * r2) / det
    out[3] = (m11 * r2 - m12 * r1) / det
    out[4] = dt1
    out[5] = dt2
    out[6] = (u1 - P[_DM] * dt1 - P[_FC] * math.tanh(dt1 / vc) - tc1) / P[_JM]
    out[7] = (u2 - P[_DM + 1] * dt2 - P[_FC + 1] * math.tanh(dt2 / vc) - tc2) / P[_JM + 1]


@njit(cache=True, nogil=True)
def plant_step(P: FloatArray, x: FloatArray, u1: float, u2: float, e1: float, e2: float, h: float, n: int) -> None:
    """RK4 over h with the input held, n substeps, in place on `x` (`Plant.step`)."""
    dt = h / n
    half = 0.5 * dt
    sixth = dt / 6.0
    ka = np.empty(8)
    kb = np.empty(8)
    kc = np.empty(8)
    kd = np.empty(8)
    xt = np.empty(8)
    for _ in range(n):
        derivative(P, x, u1, u2, e1, e2, ka)
        for i in range(8):
            xt[i] = x[i] + half * ka[i]
        derivative(P, xt, u1, u2, e1, e2, kb)
        for i in range(8):
            xt[i] = x[i] + half * kb[i]
        derivative(P, xt, u1, u2, e1, e2, kc)
        for i in range(8):
            xt[i] = x[i] + dt * kc[i]
        derivative(P, xt, u1, u2, e1, e2, kd)
        for i in range(8):
            x[i] += sixth * (ka[i] + 2.0 * (kb[i] + kc[i]) + kd[i])


class Plant:
    """Integrates eqs (1)–(2) under a held input. `step(u, tau_ext, h)` advances by h."""

    def __init__(self, params: PlantParams, substep_limit: float = 0.2) -> None:
        self.params = params
        p = params
        m2, lc2, i2 = p.link2()
        # M = [[a + 2b cos q₂, d + b cos q₂], [d + b cos q₂, d]]
        self._a = p.m1 * p.lc1**2 + m2 * (p.l1**2 + lc2**2) + p.i1 + i2
        self._b = m2 * p.l1 * lc2
        self._d = m2 * lc2**2 + i2
        self._g1 = (p.m1 * p.lc1 + m2 * p.l1) * p.g
        self._g2 = m2 * lc2 * p.g
        self._ks = p.k_s
        self._kd = p.k_d
        self._j = p.j_m
        self._dm = p.d_m
        self._fc = p.coulomb
        self._vc = p.coulomb_velocity
        self._slack = p.slack
        self.substep_limit = substep_limit
        # The constants `derivative` and `plant_step` take (one copy of the dynamics for the class,
        # cdam-sim's compiled loop and plant_sim_node).
        rigid = {"a": self._a, "b": self._b, "d": self._d, "g1": self._g1, "g2": self._g2}
        cable_motor = {"k_s": p.k_s, "k_d": p.k_d, "slack": p.slack, "j_m": p.j_m, "d_m": p.d_m}
        friction = {"coulomb": p.coulomb, "coulomb_velocity": self._vc}
        self.constants = PLANT_CONSTANTS.pack({**rigid, **cable_motor, **friction})
        self._xa = np.zeros(8)
        # compiled (or loaded from numba's cache) now, at start-up, not in a 1 kHz period
        plant_step(self.constants, self._xa, 0.0, 0.0, 0.0, 0.0, 1e-3, 1)
        self.x = [0.0] * 8

    # --- model terms -------------------------------------------------------------------
    def mass_matrix(self, q2: float) -> FloatArray:
        """M(q₂) of eq (1), 2×2 [kg m^2]."""
        c2 = math.cos(q2)
        m12 = self._d + self._b * c2
        return np.array([[self._a + 2 * self._b * c2, m12], [m12, self._d]])

    def gravity(self, q1: float, q2: float) -> FloatArray:
        """G(q) of eq (1), per joint [N m]."""
        c12 = math.cos(q1 + q2)
        return np.array([self._g1 * math.cos(q1) + self._g2 * c12, self._g2 * c12])

    def rigid_torque(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """u = (M(q) + J)q̈ + C(q, q̇)q̇ + G(q) + Dq̇ + F_c tanh(q̇/v_c) for a stiff cable: the
        motor torque a motion needs (arrays of shape (n, 2))."""
        q1, q2, dq1, dq2, a1, a2 = q[:, 0], q[:, 1], dq[:, 0], dq[:, 1], ddq[:, 0], ddq[:, 1]
        c2, s2, c12 = np.cos(q2), np.sin(q2), np.cos(q1 + q2)
        m11, m12 = self._a + 2 * self._b * c2, self._d + self._b * c2
        h = -self._b * s2
        u1 = m11 * a1 + m12 * a2 + h * (2 * dq1 * dq2 + dq2 * dq2) + self._g1 * np.cos(q1) + self._g2 * c12
        u2 = m12 * a1 + self._d * a2 - h * dq1 * dq1 + self._g2 * c12
        out = np.column_stack([u1, u2])
        for i, dqi, ai in ((0, dq1, a1), (1, dq2, a2)):
            out[:, i] += self._j[i] * ai + self._dm[i] * dqi + self._fc[i] * np.tanh(dqi / self._vc)
        return out

    def flex_frequency(self) -> float:
        """Highest joint-flexibility frequency ω_flex = √(K(1/J + 1/M_min)) [rad/s], with
        M_min = M₂₂, the smallest link inertia any joint sees within |q₂| ≤ 150°."""
        m11_min = self._a + 2.0 * self._b * math.cos(math.radians(150.0))
        m_min = min(self._d, m11_min)
        return max(math.sqrt(k * (1.0 / j + 1.0 / m_min)) for k, j in zip(self._ks, self._j, strict=False))

    def substeps(self, h: float) -> int:
        """Integration substeps per sample time `h`, so that each resolves the fastest cable mode
        (ω_flex·h/n ≤ substep_limit)."""
        return max(1, math.ceil(self.flex_frequency() * h / self.substep_limit))

    def energy(self, x: list[float] | FloatArray) -> float:
        """Kinetic + gravitational + cable-spring energy (conserved when D, K_d, F_c, u, τ_ext = 0)."""
        q1, q2, dq1, dq2, t1, t2, dt1, dt2 = (float(v) for v in x)
        m = self.mass_matrix(q2)
        dq = np.array([dq1, dq2])
        kin = 0.5 * dq @ m @ dq + 0.5 * (self._j[0] * dt1**2 + self._j[1] * dt2**2)
        pot = self._g1 * math.sin(q1) + self._g2 * math.sin(q1 + q2)
        spring = 0.0
        for i, d in enumerate((t1 - q1, t2 - q2)):
            b = self._slack[i]
            excess = max(abs(d) - b, 0.0)
            spring += 0.5 * self._ks[i] * excess**2
        return float(kin + pot + spring)

    # --- integration -------------------------------------------------------------------
    def reset(self, q: Vector, dq: Vector = (0.0, 0.0), u: Vector | None = None) -> None:
        """Start at rest-consistent state: link at q, cables pre-deflected to carry u (default:
        the gravity torque, so the arm starts in static equilibrium)."""
        q_l = [float(v) for v in q]
        dq_l = [float(v) for v in dq]
        hold = self.gravity(q_l[0], q_l[1]) if u is None else np.asarray(u, dtype=float)
        theta = []
        for i in range(2):
            t = float(hold[i]) / self._ks[i]
            theta.append(q_l[i] + t + math.copysign(self._slack[i], t) if t != 0.0 else q_l[i])
        self.x = [q_l[0], q_l[1], dq_l[0], dq_l[1], theta[0], theta[1], dq_l[0], dq_l[1]]

    def step(self, u: Vector, tau_ext: Vector = (0.0, 0.0), h: float = 1e-3, n_sub: int | None = None) -> list[float]:
        """Advance by h with u and τ_ext held (RK4, `substeps(h)` of them unless `n_sub`), compiled
        and without the GIL: plant_sim's loop thread shares its process with the driver's."""
        n = self.substeps(h) if n_sub is None else n_sub
        xa = self._xa
        xa[:] = self.x
        plant_step(self.constants, xa, float(u[0]), float(u[1]), float(tau_ext[0]), float(tau_ext[1]), float(h), int(n))
        self.x = xa.tolist()
        return self.x


def base_parameters(p: PlantParams) -> tuple[float, float, float, float, float]:
    """(a, b, d, g₁, g₂) of M, C, G (model.Plant's constants)."""
    pl = Plant(p)
    return pl._a, pl._b, pl._d, pl._g1, pl._g2


def effective_inertia(p: PlantParams, pose: Pair = (-0.6, 0.6)) -> tuple[float, float]:
    """M̄ᵢ = Jᵢ + Mᵢᵢ(q₂ of the pose): what a controller's M̄ (b₀ = 1/M̄) should be."""
    a, b, d, _, _ = base_parameters(p)
    return p.j_m[0] + a + 2.0 * b * math.cos(pose[1]), p.j_m[1] + d
