"""ZOH current-observer LESO: pole placement and convergence (eq 9)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdam_control.observers import Leso, leso_error_matrix, leso_gains

H = 1e-3


@pytest.mark.parametrize("omega_o", [160.0, 380.0, 1300.0, 1800.0])
def test_poles_at_exp_minus_omega_h(omega_o: float) -> None:
    a = leso_error_matrix(omega_o, H)
    beta = math.exp(-omega_o * H)
    # A triple pole: the characteristic polynomial is (z − β)³.
    np.testing.assert_allclose(np.poly(a), np.poly([beta] * 3), atol=1e-12)
    assert np.max(np.abs(np.linalg.eigvals(a))) < 1.0


def test_forward_euler_would_ring() -> None:
    """Why not forward Euler: its pole 1 − ω_o h is −0.8 at the paper's 1800 rad/s."""
    assert 1.0 - 1800.0 * H == pytest.approx(-0.8)
    assert math.exp(-1800.0 * H) == pytest.approx(0.1653, abs=1e-4)


def test_gains_shape_and_values() -> None:
    g = leso_gains([100.0, 200.0], H)
    assert g.shape == (2, 3)
    beta = math.exp(-0.1)
    assert g[0, 0] == pytest.approx(1 - beta**3)
    assert g[0, 2] == pytest.approx((1 - beta) ** 3 / H**2)


def test_estimates_constant_disturbance_exactly() -> None:
    """Plant q̈ = u/M̄ + x₃ with constant x₃ (i.e. N = −M̄x₃), sampled exactly: x̂₃ → x₃, N̂ → N."""
    m_bar = np.array([0.01, 0.04])
    x3 = np.array([-30.0, 12.0])
    obs = Leso([1800.0, 300.0], m_bar, H)
    obs.reset([0.0, 0.0])
    q = np.zeros(2)
    dq = np.zeros(2)
    rng = np.random.default_rng(0)
    u = np.zeros(2)
    for _ in range(400):
        obs.update(q, u)
        u = rng.uniform(-0.1, 0.1, size=2)  # arbitrary known input, held for one period
        acc = u / m_bar + x3
        q = q + H * dq + 0.5 * H * H * acc
        dq = dq + H * acc
    obs.update(q, u)
    np.testing.assert_allclose(obs.x3, x3, rtol=1e-6)
    np.testing.assert_allclose(obs.n_hat, -m_bar * x3, rtol=1e-6)
    np.testing.assert_allclose(obs.dq, dq, rtol=1e-6, atol=1e-9)


def test_reset_sets_state() -> None:
    obs = Leso([100.0, 100.0], [0.1, 0.1], H)
    obs.reset([1.0, 2.0], dq=[0.5, 0.0], n_hat=[0.2, -0.1])
    np.testing.assert_allclose(obs.q, [1, 2])
    np.testing.assert_allclose(obs.n_hat, [0.2, -0.1])
