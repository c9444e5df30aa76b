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

The arithmetic is one compiled function (`leso_update`) over a law's arrays; the observer knows
nothing of ROS.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cdam_control.law_arrays import ArrayLayout
from cdam_control.model import Vector

FloatArray = NDArray[np.float64]

# ω_o·h above this makes β = e^(−ω_o h) < 0.7 % of a sample: the observer just copies the
# measurement (all noise, no estimate), so we refuse it.
MAX_OMEGA_H = 5.0


def check_observer_bandwidth(prefix: str, omega_o: tuple[float, ...], h: float) -> None:
    """The sample-time rule of a LESO bandwidth: 0 < ω_o·h ≤ MAX_OMEGA_H."""
    from cdam_control.controllers.base import ParamsError

    for w in omega_o:
        if not (0.0 < w * h <= MAX_OMEGA_H):
            raise ParamsError(
                f"{prefix}.omega_o: omega_o*h must be in (0, {MAX_OMEGA_H}] at h = {h:g} s "
                f"(omega_o <= {MAX_OMEGA_H / h:g} rad/s), got {list(omega_o)}"
            )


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


# The LESO block of a law's arrays (two joints each): constants M̄, b₀ = 1/M̄, the gains l₁, l₂, l₃;
# state q̂, q̂̇, x̂₃ and the torque held over the last period. A LESO law's own blocks follow.
LESO_C = ArrayLayout.of("m_bar", "b0", "l1", "l2", "l3")
LESO_S = ArrayLayout.of("q_hat", "dq_hat", "x3_hat", "held")
# Where each pair starts (joint 1 there, joint 2 next): C[M_BAR + i], S[Q_HAT + i], ...
M_BAR, B0, L1, L2, L3 = LESO_C.starts
Q_HAT, DQ_HAT, X3_HAT, HELD = LESO_S.starts


def leso_constants(omega_o: Vector, m_bar: Vector, h: float) -> FloatArray:
    """The LESO block of a law's constants for bandwidths `omega_o` and inertias `m_bar`."""
    m = np.asarray(m_bar, dtype=float)
    lc = leso_gains(omega_o, h)
    return LESO_C.pack({"m_bar": m, "b0": 1.0 / m, "l1": lc[:, 0], "l2": lc[:, 1], "l3": lc[:, 2]})


@njit(cache=True, nogil=True)
def leso_update(C: FloatArray, S: FloatArray, y: FloatArray, h: float) -> None:
    """One sample of eq (9), ZOH current observer: predict with the held torque S[HELD:HELD+2],
    correct with the measurement y."""
    for i in range(2):
        acc = S[X3_HAT + i] + C[B0 + i] * S[HELD + i]
        dq_pred = S[DQ_HAT + i] + h * acc
        q_pred = S[Q_HAT + i] + h * (S[DQ_HAT + i] + 0.5 * h * acc)
        innov = y[i] - q_pred
        S[Q_HAT + i] = q_pred + C[L1 + i] * innov
        S[DQ_HAT + i] = dq_pred + C[L2 + i] * innov
        S[X3_HAT + i] += C[L3 + i] * innov


@njit(cache=True, nogil=True)
def leso_reset(C: FloatArray, S: FloatArray, q: FloatArray, dq: FloatArray, n_hat: FloatArray) -> None:
    """Estimates from a measured position (and a warm start of q̂̇, N̂); no torque held."""
    for i in range(2):
        S[Q_HAT + i] = q[i]
        S[DQ_HAT + i] = dq[i]
        S[X3_HAT + i] = -n_hat[i] / C[M_BAR + i]
        S[HELD + i] = 0.0


def leso_n_hat(C: FloatArray, S: FloatArray) -> list[float]:
    """N̂ = −M̄·x̂₃ per joint, from a LESO law's arrays."""
    return (-LESO_C.view(C, "m_bar") * LESO_S.view(S, "x3_hat")).tolist()


class Leso:
    """LESO for two decoupled joints: ẑ = [q̂, q̂̇, x̂₃] per joint, N̂ = −M̄ x̂₃. The arithmetic is
    `leso_update`, which the LESO controllers' laws call on their own arrays."""

    def __init__(self, omega_o: Vector, m_bar: Vector, h: float) -> None:
        self.h = float(h)
        self.omega_o = as_floats(omega_o)
        self.m_bar = as_floats(m_bar)
        if len(self.m_bar) != 2 or len(self.omega_o) != 2:
            raise ValueError("Leso: two joints")
        self.C = leso_constants(self.omega_o, self.m_bar, self.h)
        self.S = np.zeros(LESO_S.size)

    @property
    def gains(self) -> tuple[list[float], list[float], list[float]]:
        """The current-observer gains L_c (l₁, l₂, l₃), per joint."""
        l1, l2, l3 = (LESO_C.view(self.C, n).tolist() for n in ("l1", "l2", "l3"))
        return l1, l2, l3

    @property
    def q(self) -> list[float]:
        """q̂ per joint."""
        return LESO_S.view(self.S, "q_hat").tolist()

    @property
    def dq(self) -> list[float]:
        """q̂̇ per joint."""
        return LESO_S.view(self.S, "dq_hat").tolist()

    @property
    def x3(self) -> list[float]:
        """x̂₃ per joint, the extended state (N̂ = −M̄·x̂₃)."""
        return LESO_S.view(self.S, "x3_hat").tolist()

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        """Start from a measured position; `dq`, `n_hat` warm-start q̂̇ and N̂ (zero when not
        given)."""
        zero = np.zeros(2)
        f = lambda v: zero if v is None else np.asarray(v, dtype=float)  # noqa: E731
        leso_reset(self.C, self.S, np.asarray(q, dtype=float), f(dq), f(n_hat))

    @property
    def n_hat(self) -> list[float]:
        """Lumped-disturbance estimate N̂ = −M̄·x̂₃."""
        return leso_n_hat(self.C, self.S)

    def update(self, y: Vector, u_prev: Vector) -> None:
        """One sample: predict with the torque held over the last period, correct with y."""
        LESO_S.view(self.S, "held")[:] = np.asarray(u_prev, dtype=float)
        leso_update(self.C, self.S, np.asarray(y, dtype=float), self.h)
