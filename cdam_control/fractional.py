"""Fractional-order operators for the FONTSM surface and control law (eqs 10–12, 18).

Riemann–Liouville operators from t₀ = the last reset, evaluated one sample at a time by the
Grünwald–Letnikov sum (docs/design.md §4, item 6)

    D^α f(tₙ) ≈ h^(−α) Σₖ wₖ f(tₙ₋ₖ),   w₀ = 1,  wₖ = wₖ₋₁ (1 − (α + 1)/k),

for any real α (α < 0 is the fractional integral I^(−α) of eq 12).

Per-step cost must not grow with run time, yet the fractional integral has weights that are not
summable (wₖ ~ k^(ν−1)/Γ(ν)), so a short-memory truncation drifts without bound. We therefore
split the sum:

* **window** (k < L): the exact GL weights, a dot product with a ring buffer of the last L samples;
* **tail** (k ≥ L): the weights' asymptote wₖ ≈ k^(−α−1)/Γ(−α)·(1 + α(α+1)/(2k)), each power
  law written as a sum of exponentials
  (the "diffusive" or Yuan–Agrawal representation) from the trapezoidal rule on

      τ^(−γ) = 1/Γ(γ) ∫ exp(γu − e^u τ) du,   γ = α + 1 > 0,

  whose nodes sⱼ = e^(uⱼ) become first-order recursive filters fed by the sample leaving the
  window. The trapezoidal rule on this integrand converges geometrically in the node spacing;
  nodes cover τ ∈ [L·h, horizon] to a relative tolerance `tol`.

Cost per step: O(L + J) per operator, J ≈ 50–80 nodes, independent of run time. Accuracy is
checked in `test/test_fractional.py` against analytic Riemann–Liouville values
(D^α 1 = t^(−α)/Γ(1−α), D^α t^p = Γ(p+1)/Γ(p+1−α) t^(p−α)) and against the full-memory sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def rgamma(x: float) -> float:
    """1/Γ(x), zero at the poles (x = 0, −1, −2, …)."""
    if x <= 0 and float(x).is_integer():
        return 0.0
    return 1.0 / math.gamma(x)


def gl_weights(alpha: float, n: int) -> FloatArray:
    """The first `n` Grünwald–Letnikov weights w₀ … wₙ₋₁ of order `alpha`."""
    w = np.empty(n)
    if n == 0:
        return w
    w[0] = 1.0
    k = np.arange(1, n, dtype=float)
    w[1:] = np.cumprod(1.0 - (alpha + 1.0) / k)
    return w


@dataclass(frozen=True)
class FractionalMemory:
    """How the GL sum is bounded: exact window of `window` samples, exponential tail accurate
    to relative `tol` for lags up to `horizon` seconds.

    500 samples is the shortest window measured (bench/bench_fractional.py) that keeps every
    operator within the error bounds of test/test_fractional.py with margin (analytic
    Riemann–Liouville values 1.3e-3 against 5e-3; 300 samples gives 7.8e-3), at about half the
    cost of 1000: below it the weights' asymptote that the tail uses is not yet accurate enough
    for the orders above 1 (D^(b₁+1)), whose values are small differences of large terms.
    """

    window: int = 500
    horizon: float = 3600.0
    tol: float = 1e-6
    node_spacing: float = 0.5

    def __post_init__(self) -> None:
        if not (isinstance(self.window, int) and self.window >= 2):
            raise ValueError(f"fractional window must be an integer >= 2 samples, got {self.window!r}")
        if not (self.horizon > 0 and math.isfinite(self.horizon)):
            raise ValueError(f"fractional horizon must be a positive number of seconds, got {self.horizon!r}")
        if not (0 < self.tol < 1):
            raise ValueError(f"fractional tol must be in (0, 1), got {self.tol!r}")
        if not (0 < self.node_spacing <= 1):
            raise ValueError(f"fractional node_spacing must be in (0, 1], got {self.node_spacing!r}")


def exponential_nodes(gamma_min: float, t_min: float, memory: FractionalMemory) -> FloatArray:
    """Log-spaced rates sⱼ such that Σ cⱼ e^(−sⱼτ) represents τ^(−γ) for τ ∈ [t_min, horizon],
    every γ ≥ gamma_min."""
    s_max = 40.0 / t_min  # e^(−40) and beyond: nothing left inside the tail
    # s_min = (tol·γΓ(γ))^(1/γ) / horizon, in logs (it underflows for small γ), and no lower than
    # e^(−700): a tail then stays accurate for lags up to e^700 s whatever γ.
    log_s_min = (math.log(memory.tol) + math.log(gamma_min * math.gamma(gamma_min))) / gamma_min
    log_s_min = max(log_s_min - math.log(memory.horizon), -700.0)
    u = np.arange(log_s_min, math.log(s_max) + memory.node_spacing, memory.node_spacing)
    return np.exp(u)


@njit(cache=True, nogil=True)
def gl_push(
    w: FloatArray,
    g: FloatArray,
    decay: FloatArray,
    buf: FloatArray,
    y: FloatArray,
    i: int,
    f: FloatArray,
    out: FloatArray,
) -> int:
    """One sample of every operator of a bank: the sample leaving the window (buf[:, i]) enters the
    tail filters y, f enters the window, out[s, o] = window · w[s, o] + tail · g[s, o]. Returns the
    next ring index.

    Compiled, and called by both `FractionalBank.push` and the closed loop of `kernel.py`, so the two
    sum in the same order and agree to the last bit. Every dot product is summed in index order
    (no reassociation); the 4 × 2 bank of the proposed controller runs its eight sums side by side,
    which gives the same sums with eight independent add chains instead of two.
    """
    n_sig, n_ops, L = w.shape
    J = decay.shape[0]
    for s in range(n_sig):
        old = buf[s, i]
        for j in range(J):
            y[s, j] = y[s, j] * decay[j]
            y[s, j] += old
        buf[s, i] = f[s]
        buf[s, i + L] = f[s]
    if n_sig == 4 and n_ops == 2:
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
        for k in range(i + 1, i + 1 + L):
            m = k - i - 1
            v0 = buf[0, k]
            v1 = buf[1, k]
            v2 = buf[2, k]
            v3 = buf[3, k]
            a0 += w[0, 0, m] * v0
            a1 += w[0, 1, m] * v0
            a2 += w[1, 0, m] * v1
            a3 += w[1, 1, m] * v1
            a4 += w[2, 0, m] * v2
            a5 += w[2, 1, m] * v2
            a6 += w[3, 0, m] * v3
            a7 += w[3, 1, m] * v3
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = a0, a1, a2, a3
        out[2, 0], out[2, 1], out[3, 0], out[3, 1] = a4, a5, a6, a7
    else:
        for s in range(n_sig):
            for o in range(n_ops):
                acc = 0.0
                for m in range(L):
                    acc += w[s, o, m] * buf[s, i + 1 + m]
                out[s, o] = acc
    for s in range(n_sig):
        for o in range(n_ops):
            tail = 0.0
            for j in range(J):
                tail += g[s, o, j] * y[s, j]
            out[s, o] = out[s, o] + tail
    return (i + 1) % L


class FractionalBank:
    """GL operators of orders `orders[s, o]` applied to signals s = 0 … S−1, sample by sample.

    `push(f)` takes the newest sample of every signal (shape (S,)) and returns D^α f at that
    sample for every (signal, operator) pair (shape (S, O)). Samples before the first push
    count as zero (the Riemann–Liouville convention with t₀ at reset).
    """

    def __init__(self, orders: ArrayLike, h: float, memory: FractionalMemory | None = None) -> None:
        self.memory = memory or FractionalMemory()
        self.h = float(h)
        self.orders = np.atleast_2d(np.asarray(orders, dtype=float))
        if not np.all(np.isfinite(self.orders)):
            raise ValueError("fractional orders must be finite")
        n_sig, n_ops = self.orders.shape
        L = self.memory.window
        self._L = L
        # Window weights, reversed so that they dot with the buffer in chronological order,
        # with h^(−α) folded in.
        w = np.empty((n_sig, n_ops, L))
        for s in range(n_sig):
            for o in range(n_ops):
                a = self.orders[s, o]
                w[s, o] = gl_weights(a, L)[::-1] * self.h ** (-a)
        self._w = w
        # Tail: τ^(−γ) ≈ Σ cⱼ e^(−sⱼτ); h^(−α) wₖ ≈ h/Γ(−α) (kh)^(−γ).
        gammas = self.orders + 1.0
        t_min = L * self.h
        active = gammas[np.array([[rgamma(-a) != 0.0 for a in row] for row in self.orders])]
        gamma_min = float(active.min()) if active.size else 1.0
        if gamma_min <= 0:
            raise ValueError("fractional integrals of order >= 1 are not supported (need alpha > -1)")
        self._s = exponential_nodes(gamma_min, t_min, self.memory)
        u = np.log(self._s)
        g = np.empty((n_sig, n_ops, self._s.size))
        for s in range(n_sig):
            for o in range(n_ops):
                a = self.orders[s, o]
                gam = a + 1.0
                # wₖ = k^(−γ)/Γ(−α)·(1 + α(α+1)/(2k) + O(k⁻²)): both power laws share the nodes.
                c0 = np.exp(gam * u) * rgamma(gam)
                c1 = np.exp((gam + 1.0) * u) * rgamma(gam + 1.0) * 0.5 * a * (a + 1.0) * self.h
                g[s, o] = self.memory.node_spacing * self.h * rgamma(-a) * (c0 + c1) * np.exp(-self._s * t_min)
        self._g = g
        self._decay = np.exp(-self._s * self.h)
        self._buf = np.zeros((n_sig, 2 * L))
        self._y = np.zeros((n_sig, self._s.size))
        self._i = 0
        # The first call of a compiled function builds numba's typing registry (~55,000 Python
        # objects): here, at start-up, before a node freezes what start-up made (cdam_common.node.run),
        # not in the first period, where every later full collection would walk them (10–15 ms).
        gl_push(w, g, self._decay, self._buf.copy(), self._y.copy(), 0, np.zeros(n_sig), np.empty((n_sig, n_ops)))

    @property
    def n_nodes(self) -> int:
        """The number of exponential nodes that stand in for the memory beyond the window."""
        return int(self._s.size)

    @property
    def weights(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(window weights (k, 2, L), tail weights (k, 2, J), node decays (J,)): what `gl_push` takes."""
        return self._w, self._g, self._decay

    def reset(self) -> None:
        """Forget the past: the window and the tail filters back to zero."""
        self._buf.fill(0.0)
        self._y.fill(0.0)
        self._i = 0

    def push(self, f: ArrayLike) -> FloatArray:
        """Take one sample of each signal (`f`, shape (signals,)) and return every operator's
        output, shape (signals, orders)."""
        out = np.empty(self.orders.shape)
        self._i = gl_push(self._w, self._g, self._decay, self._buf, self._y, self._i, np.asarray(f, dtype=float), out)
        return out


def rl_power(alpha: float, p: float, t: ArrayLike) -> FloatArray:
    """Analytic Riemann–Liouville D^α t^p = Γ(p+1)/Γ(p+1−α) t^(p−α) (p > −1), from t₀ = 0."""
    t = np.asarray(t, dtype=float)
    return math.gamma(p + 1.0) * rgamma(p + 1.0 - alpha) * t ** (p - alpha)
