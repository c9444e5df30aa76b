"""Linear extended state observer (LESO, eq 9), discretised exactly.

Per joint the plant seen by the observer is eq (6)–(8): q̈ = M̄⁻¹u + x₃ with the extended state
x₃ = −M̄⁻¹N (N the lumped disturbance of eq 5). The continuous observer of eq (9) places a triple
pole at −ω_o (L = [3ω_o, 3ω_o², ω_o³], i.e. ξ = [3, 3ω_o, ω_o²] in the paper's notation).

Forward Euler of eq (9) puts that pole at 1 − ω_o·h (−0.8 for ω_o = 1800 rad/s at 1 kHz), which
rings at Nyquist. We use the zero-order-hold "current observer" of Miklosovic, Radke & Gao (2006):

    predict  z̄ₖ = Φ ẑₖ₋₁ + Γ uₖ₋₁            Φ = e^(Āh),  Γ = ∫₀ʰ e^(Āτ) dτ B̄
    correct  ẑₖ = z̄ₖ + L_c (yₖ − z̄ₖ,₁)

with L_c chosen so that the estimation error ẑ − z evolves by (I − L_c C)Φ, whose three
eigenvalues sit at β = e^(−ω_o h):

    L_c = [1 − β³,  3(1 − β)²(1 + β)/(2h),  (1 − β)³/h²].

All arrays are per joint (vectorised); the observer knows nothing of ROS.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cdam_control.model import Vector

FloatArray = NDArray[np.float64]


def leso_gains(omega_o: Vector, h: float) -> FloatArray:
    """Current-observer gains L_c (shape (n, 3)) for a triple discrete pole at e^(−ω_o h)."""
    beta = np.exp(-np.asarray(omega_o, dtype=float) * h)
    return np.stack([1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h, (1.0 - beta) ** 3 / h**2], axis=-1)


def leso_error_matrix(omega_o: float, h: float) -> FloatArray:
    """(I − L_c C) Φ: the discrete estimation-error dynamics of one joint's observer."""
    phi = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    lc = leso_gains([omega_o], h)[0]
    c = np.array([[1.0, 0.0, 0.0]])
    return (np.eye(3) - lc[:, None] @ c) @ phi


def as_floats(x: Vector) -> list[float]:
    """A per-joint vector as a list of Python floats (cheaper than numpy for two joints)."""
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


class Leso:
    """LESO for n decoupled joints: ẑ = [q̂, q̂̇, x̂₃] per joint, N̂ = −M̄ x̂₃.

    State and gains are lists of Python floats: for two joints the scalar loop is several times
    faster than numpy's per-call overhead (bench/bench_controllers.py).
    """

    def __init__(self, omega_o: Vector, m_bar: Vector, h: float) -> None:
        self.h = float(h)
        self.set_gains(omega_o, m_bar)
        n = len(self.m_bar)
        self.q = [0.0] * n
        self.dq = [0.0] * n
        self.x3 = [0.0] * n

    def set_gains(self, omega_o: Vector, m_bar: Vector) -> None:
        self.omega_o = as_floats(omega_o)
        self.m_bar = as_floats(m_bar)
        self.b0 = [1.0 / m for m in self.m_bar]
        lc = leso_gains(self.omega_o, self.h)
        self._l1, self._l2, self._l3 = lc[:, 0].tolist(), lc[:, 1].tolist(), lc[:, 2].tolist()

    @property
    def gains(self) -> tuple[list[float], list[float], list[float]]:
        """The current-observer gains L_c (l₁, l₂, l₃), per joint."""
        return self._l1, self._l2, self._l3

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        n = len(self.m_bar)
        self.q = as_floats(q)
        self.dq = [0.0] * n if dq is None else as_floats(dq)
        self.x3 = [0.0] * n if n_hat is None else [-v / m for v, m in zip(as_floats(n_hat), self.m_bar, strict=True)]

    @property
    def n_hat(self) -> list[float]:
        """Lumped-disturbance estimate N̂ = −M̄·x̂₃."""
        return [-m * x for m, x in zip(self.m_bar, self.x3, strict=True)]

    def update(self, y: Vector, u_prev: Vector) -> None:
        """One sample: predict with the torque held over the last period, correct with y."""
        h = self.h
        y = as_floats(y)
        u = as_floats(u_prev)
        q, dq, x3 = self.q, self.dq, self.x3
        for i in range(len(q)):
            acc = x3[i] + self.b0[i] * u[i]
            dq_pred = dq[i] + h * acc
            q_pred = q[i] + h * (dq[i] + 0.5 * h * acc)
            innov = y[i] - q_pred
            q[i] = q_pred + self._l1[i] * innov
            dq[i] = dq_pred + self._l2[i] * innov
            x3[i] += self._l3[i] * innov
