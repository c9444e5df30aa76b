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
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def leso_gains(omega_o: ArrayLike, h: float) -> FloatArray:
    """Current-observer gains L_c (shape (n, 3)) for a triple discrete pole at e^(−ω_o h)."""
    beta = np.exp(-np.asarray(omega_o, dtype=float) * h)
    return np.stack([1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h, (1.0 - beta) ** 3 / h**2], axis=-1)


def leso_error_matrix(omega_o: float, h: float) -> FloatArray:
    """(I − L_c C) Φ: the discrete estimation-error dynamics of one joint's observer."""
    phi = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    lc = leso_gains([omega_o], h)[0]
    c = np.array([[1.0, 0.0, 0.0]])
    return (np.eye(3) - lc[:, None] @ c) @ phi


class Leso:
    """LESO for n decoupled joints: ẑ = [q̂, q̂̇, x̂₃] per joint, N̂ = −M̄ x̂₃."""

    def __init__(self, omega_o: ArrayLike, m_bar: ArrayLike, h: float) -> None:
        self.h = float(h)
        self.set_gains(omega_o, m_bar)
        n = self.m_bar.size
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.x3 = np.zeros(n)

    def set_gains(self, omega_o: ArrayLike, m_bar: ArrayLike) -> None:
        self.omega_o = np.asarray(omega_o, dtype=float).copy()
        self.m_bar = np.asarray(m_bar, dtype=float).copy()
        self.b0 = 1.0 / self.m_bar
        lc = leso_gains(self.omega_o, self.h)
        self._l1, self._l2, self._l3 = lc[:, 0].copy(), lc[:, 1].copy(), lc[:, 2].copy()

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, n_hat: ArrayLike | None = None) -> None:
        self.q[:] = q
        self.dq[:] = 0.0 if dq is None else dq
        self.x3[:] = 0.0 if n_hat is None else -np.asarray(n_hat) / self.m_bar

    @property
    def n_hat(self) -> FloatArray:
        """Lumped-disturbance estimate N̂ = −M̄·x̂₃."""
        return -self.m_bar * self.x3

    def update(self, y: ArrayLike, u_prev: ArrayLike) -> None:
        """One sample: predict with the torque held over the last period, correct with y."""
        h = self.h
        acc = self.x3 + self.b0 * u_prev
        dq_pred = self.dq + h * acc
        q_pred = self.q + h * (self.dq + 0.5 * h * acc)
        innov = y - q_pred
        self.q = q_pred + self._l1 * innov
        self.dq = dq_pred + self._l2 * innov
        self.x3 = self.x3 + self._l3 * innov
