"""Stability conditions: the LADRC spectral condition against simulation, and the other checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdam_control.controllers import FntsmcParams, Ladrc, LadrcParams, ProposedParams
from cdam_control.stability import _leso_loop_radius, rotor_loop_radius, violations

H = 1e-3


def simulate_linear_loop(params: LadrcParams, steps: int = 4000) -> float:
    """The Ladrc class on the nominal plant q̈ = u/m̄ with one sample of transport delay, far from
    the torque limit: the largest |q| over the last 500 steps, from a 1 mrad start."""
    c = Ladrc(params, H, (1e9, 1e9))
    q = np.array([1e-3, 1e-3])
    dq = np.zeros(2)
    m = np.array(params.m_bar)
    c.reset(np.zeros(2))
    in_flight = np.zeros(2)
    tail = 0.0
    for k in range(steps):
        u = c.step(q, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        acc = in_flight / m
        q = q + H * dq + 0.5 * H * H * acc
        dq = dq + H * acc
        in_flight = u
        if k >= steps - 500:
            tail = max(tail, float(np.max(np.abs(q))))
    return tail


@pytest.mark.parametrize(
    ("omega_c", "omega_o", "stable"),
    [
        (26.0, 380.0, True),
        (400.0, 380.0, True),
        (1500.0, 380.0, False),
        (1000.0, 1800.0, False),
        (3000.0, 100.0, False),
    ],
)
def test_ladrc_spectral_condition_predicts_the_simulated_loop(omega_c: float, omega_o: float, stable: bool) -> None:
    p = LadrcParams(omega_c=(omega_c, omega_c), omega_o=(omega_o, omega_o), m_bar=(0.01, 0.01))
    r = _leso_loop_radius(omega_o, 0.01, H, omega_c**2, 2 * omega_c)
    assert (r < 0.999) if stable else (r > 1.001)
    tail = simulate_linear_loop(p)
    if stable:
        assert tail < 1e-4 and not violations("ladrc", p, H, (1.8, 1.8))
    else:
        assert tail > 1e-2 and len(violations("ladrc", p, H, (1.8, 1.8))) == 2


def test_table_1_and_retuned_sets() -> None:
    assert violations("ladrc", LadrcParams(), H, (1.8, 1.8)) == []
    v = violations("fntsmc", FntsmcParams(), H, (1.8, 1.8))  # Table 1: 2.0 and 4.0 N m of switching
    assert len(v) == 2 and "saturated by construction" in v[0] and "= 4 N m" in v[1]
    assert violations("fntsmc", FntsmcParams(omega=(50.0, 200.0), m_bar=(0.0185, 0.0023)), H, (1.8, 1.8)) == []
    assert violations("proposed", ProposedParams(), H, (1.8, 1.8)) == []
    v = violations("proposed", ProposedParams(eta_min=(0.0, 1.0), eta_init=(0.5, 1.0)), H, (1.8, 1.8))
    assert len(v) == 1 and "eta_min = 0" in v[0] and v[0].startswith("proposed joint 1")
    from cdam_control.controllers.composite import CompositeParams

    v = violations("composite", CompositeParams(eta_min=(0.0, 1.0), eta_init=(0.5, 1.0)), H, (1.8, 1.8))
    assert len(v) == 1 and v[0].startswith("composite joint 1: eta_min = 0")


@pytest.mark.parametrize(
    ("omega_c", "omega_o", "m_bar"), [(26.0, 380.0, 0.01), (78.0, 160.0, 0.04), (50.0, 33.0, 0.04)]
)
def test_ladrc_gain_margin_is_where_the_closed_loop_turns_unstable(
    omega_c: float, omega_o: float, m_bar: float
) -> None:
    """The gain margin read off the loop gain is the plant-gain factor at which the closed loop's
    spectral radius (an independent computation: the loop's state matrix) reaches 1."""
    from cdam_control.stability import ladrc_margins

    gm, pm = ladrc_margins(omega_c, omega_o, m_bar, H)
    assert 1.0 < gm < 100.0 and 0.0 < pm < 90.0
    kp, kd = omega_c**2, 2 * omega_c
    assert _leso_loop_radius(omega_o, m_bar, H, kp, kd, plant_gain=0.98 * gm) < 1.0
    assert _leso_loop_radius(omega_o, m_bar, H, kp, kd, plant_gain=1.02 * gm) > 1.0


def test_cable_modes_of_the_default_plant() -> None:
    from cdam_control.model import PlantParams, effective_inertia
    from cdam_control.stability import cable_modes

    p = PlantParams.from_yaml()
    m = effective_inertia(p)
    w = cable_modes(p)
    for j in range(2):
        assert w[j] == pytest.approx(math.sqrt(p.k_s[j] * (1 / p.j_m[j] + 1 / m[j])), rel=1e-12)
    stiffer = cable_modes(p.with_(k_s=(4 * p.k_s[0], 4 * p.k_s[1])))
    assert stiffer == pytest.approx((2 * w[0], 2 * w[1]), rel=1e-12)


def test_the_rotor_loop_without_damping_is_the_rotors_own_decay() -> None:
    j_m, d_m = 6e-4, 5e-4
    assert rotor_loop_radius(0.0, j_m, H, 200.0, d_m) == pytest.approx(1.0 - H * d_m / j_m, rel=1e-12)
    radii = [rotor_loop_radius(k, j_m, H, 200.0, d_m) for k in (0.05, 0.5, 1.0)]
    assert radii[0] < 1.0 < radii[1] < radii[2]  # damping first, then the delay wins
    assert rotor_loop_radius(0.3, 0.7 * j_m, H, 200.0, d_m) > rotor_loop_radius(0.3, j_m, H, 200.0, d_m)


def test_the_rotor_loop_boundary_is_where_the_composite_loses_the_plant() -> None:
    """The predicted k_v limit, against the composite of controller_nominal.yaml on the nominal
    model.py plant: 0.8x of it tracks, 1.25x of it does not; the plant-aware check flags only the
    second. (The condition is linear and friction-free: the rotor's dry friction and the rest of
    the law decide how far past it a set still holds; controller_tuned.yaml's holds to 2x.)"""
    import warnings
    from dataclasses import replace
    from pathlib import Path

    from cdam_control import kernel
    from cdam_control.controllers import make_controller
    from cdam_control.model import PlantParams
    from cdam_control.params import load_controller_config
    from cdam_control.scenarios import SCENARIOS
    from cdam_control.stability import rotor_k_v_limit

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_controller_config(Path(__file__).resolve().parents[1] / "config" / "controller_nominal.yaml")
    plant = PlantParams.from_yaml()
    fc = cfg.composite.motor_velocity_cutoff_hz
    k_crit = rotor_k_v_limit(plant.j_m[0], H, fc, plant.d_m[0])
    assert rotor_loop_radius(k_crit, plant.j_m[0], H, fc, plant.d_m[0]) == pytest.approx(1.0, abs=1e-9)
    rmse = {}
    for f in (0.8, 1.25):
        p = replace(cfg.composite, k_v=(f * k_crit, f * k_crit))
        run = kernel.simulate(SCENARIOS["sim1"], make_controller("composite", p, H, (1.8, 1.8)), 6.0)
        rmse[f] = max(run.metrics.rmse_deg)
        flagged = violations("composite", p, H, (1.8, 1.8), plant)
        assert bool(flagged) == (f > 1.0) and not violations("composite", p, H, (1.8, 1.8))
    assert rmse[0.8] < 0.2 and rmse[1.25] > 2.0, rmse
