"""Fractional operators against analytic Riemann–Liouville values and the full-memory sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdam_control.fractional import FractionalBank, FractionalMemory, gl_weights, rgamma, rl_power

H = 1e-3
# The orders the controller uses (b₁, b₁+1, b₂−1, b₂ for Table 1) and a few more.
ORDERS = [-0.5, -0.3, -0.01, 0.05, 0.5, 0.7, 1.05, 1.5]


def run_bank(orders: list[float], f: np.ndarray, memory: FractionalMemory | None = None) -> np.ndarray:
    bank = FractionalBank([orders], H, memory)
    return np.array([bank.push([v])[0] for v in f])


def test_gl_weights_recursion_and_integer_orders() -> None:
    np.testing.assert_allclose(gl_weights(1.0, 4), [1, -1, 0, 0])
    np.testing.assert_allclose(gl_weights(2.0, 5), [1, -2, 1, 0, 0])
    np.testing.assert_allclose(gl_weights(-1.0, 4), [1, 1, 1, 1])  # plain running sum
    w = gl_weights(0.5, 6)
    binom = [(-1) ** k * math.gamma(1.5) / (math.gamma(k + 1) * math.gamma(1.5 - k)) for k in range(6)]
    np.testing.assert_allclose(w, binom, rtol=1e-12)
    assert rgamma(0.0) == 0.0 and rgamma(-2.0) == 0.0
    assert rgamma(0.5) == pytest.approx(1 / math.sqrt(math.pi))


@pytest.mark.parametrize("p", [0.0, 1.0, 2.0])
def test_matches_analytic_riemann_liouville(p: float) -> None:
    """D^α t^p = Γ(p+1)/Γ(p+1−α) t^(p−α); p = 0 is D^α 1 = t^(−α)/Γ(1−α). 20 s is 20 windows."""
    n = 20_000
    t = np.arange(n) * H
    out = run_bank(ORDERS, t**p)
    for i, a in enumerate(ORDERS):
        for t_check in (0.5, 2.0, 10.0, 19.999):
            k = round(t_check / H)
            exact = rl_power(a, p, t[k])
            # GL is first order in h: relative error ~ c·h/t; 1.5 % at 0.5 s, 0.5 % beyond 2 s.
            tol = 1.5e-2 if t_check < 1 else 5e-3
            assert out[k, i] == pytest.approx(exact, rel=tol), (a, p, t_check)


def test_bounded_memory_equals_full_sum() -> None:
    """The window + exponential tail reproduces the full-memory GL sum well past the window."""
    rng = np.random.default_rng(1)
    n = 12_000
    f = np.cumsum(rng.normal(size=n)) * 1e-2 + np.sin(np.arange(n) * H * 3.0)
    mem = FractionalMemory(window=500)
    out = run_bank(ORDERS, f, mem)
    for i, a in enumerate(ORDERS):
        for k in (600, 5_000, n - 1):
            w = gl_weights(a, k + 1)
            full = H ** (-a) * np.dot(w, f[k::-1])
            scale = H ** (-a) * np.sum(np.abs(w)) * np.max(np.abs(f[: k + 1]))
            assert abs(out[k, i] - full) <= 1e-5 * scale, (a, k)


def test_fractional_integral_tail_does_not_drift() -> None:
    """Short memory alone loses the integral's history; ours keeps I^0.3 1 = t^0.3/Γ(1.3)."""
    n = 60_000  # 60 windows of 1 s
    out = run_bank([-0.3], np.ones(n))
    exact = rl_power(-0.3, 0.0, (n - 1) * H)
    assert out[-1, 0] == pytest.approx(exact, rel=1e-4)
    truncated = H**0.3 * np.sum(gl_weights(-0.3, 1000))
    assert abs(truncated - exact) / exact > 0.5  # what a 1 s short memory would report


def test_reset_restarts_from_zero_history() -> None:
    bank = FractionalBank([[0.5, -0.5]], H)
    first = [bank.push([1.0]).copy() for _ in range(50)]
    bank.reset()
    again = [bank.push([1.0]).copy() for _ in range(50)]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_cost_is_bounded() -> None:
    bank = FractionalBank([[0.5], [-0.3]], H, FractionalMemory(window=100))
    for _ in range(1000):
        bank.push([1.0, 2.0])
    assert bank._buf.shape == (2, 200)
    assert bank._y.shape == (2, bank.n_nodes) and bank.n_nodes < 200


@pytest.mark.parametrize(
    "kwargs",
    [{"window": 1}, {"window": 2.5}, {"horizon": 0.0}, {"horizon": math.inf}, {"tol": 0.0}, {"node_spacing": 2.0}],
)
def test_memory_rejects_bad_settings(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        FractionalMemory(**kwargs)


def test_rejects_integral_of_order_one_or_more() -> None:
    with pytest.raises(ValueError, match="alpha > -1"):
        FractionalBank([[-1.0]], H)
    with pytest.raises(ValueError, match="finite"):
        FractionalBank([[math.nan]], H)
