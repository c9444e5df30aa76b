"""The cable damping from free decays (cdam_control/identify/decay.py), on a rotor and a link
joined by a cable whose every term is known: kicks found, the pole recovered through the
encoders' steps, and the runs that cannot give it refused with the reason."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdam_control.identify.decay import Decays, cable_decays, kick_instants
from cdam_control.identify.recording import Recording

J, M, K_S = 7e-4, 0.02, 400.0  # a stiff cable: its mode at 121 Hz
ROTOR_STEP = 2 * math.pi / (8192 * 36)  # the C610's count at the joint
JOINT_STEP = math.radians(0.044)


def k_d_at(zeta: float) -> float:
    return 2.0 * zeta * math.sqrt(K_S * J * M / (J + M))


def two_mass(
    zeta: float,
    v: float,
    kick: float,
    seconds: float = 6.0,
    dt: float = 1e-3,
    load: float = 0.3,
    alternate: bool = False,
) -> Recording:
    """A rotor J driving a link M through the cable, both slewing at `v` against a constant load
    (the motor torque balances it: no acceleration, the cable stretched by load/K_s), a kick of
    `kick` N m every 0.1 s in the direction of motion (or of alternate signs), exact integration of the linear modes,
    the angles read through the encoders' steps and a little torque noise."""
    rng = np.random.default_rng(0)
    k_d = k_d_at(zeta)
    n = round(seconds / dt)
    # state x = [θ, q, θ̇, q̇]; u on the rotor, the load on the link
    A = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [-K_S / J, K_S / J, -k_d / J, k_d / J],
            [K_S / M, -K_S / M, k_d / M, -k_d / M],
        ]
    )
    B = np.array([[0, 0], [0, 0], [1 / J, 0], [0, -1 / M]])
    from scipy.linalg import expm

    big = expm(np.block([[A, B], [np.zeros((2, 6))]]) * dt)
    Ad, Bd = big[:4, :4], big[:4, 4:]
    s = math.copysign(1.0, v)
    x = np.array([load * s / K_S, 0.0, v, v])
    u = np.full(n, load * s) + rng.normal(0.0, 2e-3, n)
    at = np.arange(100, n, 100)
    u[at] += kick * (np.where(np.arange(len(at)) % 2, -1.0, 1.0) if alternate else s)
    xs = np.zeros((n, 4))
    for k in range(n):
        xs[k] = x
        x = Ad @ x + Bd @ np.array([u[k], load * s])
    theta = np.round(xs[:, 0] / ROTOR_STEP) * ROTOR_STEP
    q = np.round(xs[:, 1] / JOINT_STEP) * JOINT_STEP
    two = lambda a: np.column_stack([a, a])  # noqa: E731 (the second joint a copy)
    return Recording(Path("two_mass"), dt, two(q), two(theta), two(u), "joint", two(u), None, two(u))


def mode_hz() -> float:
    return math.sqrt(K_S * (1 / J + 1 / M)) / (2 * math.pi)


@pytest.mark.parametrize("zeta", [0.02, 0.06, 0.15])
def test_the_decays_give_the_cable_damping_through_the_encoders_steps(zeta: float) -> None:
    rec = two_mass(zeta, v=0.8, kick=0.25)
    got = cable_decays([rec], 0, [len(rec.q)], K_S, mode_hz() * 1.1, [0.0], 0.0, [None])
    assert isinstance(got, Decays), got
    assert got.windows >= 50
    assert got.f_mode == pytest.approx(mode_hz(), rel=0.05)
    assert got.zeta == pytest.approx(zeta, rel=0.15)
    assert got.k_d == pytest.approx(k_d_at(zeta), rel=0.15)
    assert 0.0 < got.se < 0.2 * got.k_d


def test_a_run_without_kicks_or_with_the_rotor_still_is_refused_with_why() -> None:
    none = two_mass(0.05, v=0.8, kick=0.0)
    why = cable_decays([none], 0, [len(none.q)], K_S, mode_hz(), [0.0], 0.0, [None])
    assert isinstance(why, str) and "no kicks" in why
    still = two_mass(0.05, v=0.1, kick=0.25, alternate=True)  # the ring reverses the rotor
    why = cable_decays([still], 0, [len(still.q)], K_S, mode_hz(), [0.0], 0.0, [None])
    assert isinstance(why, str) and why.startswith("0 of its 59 kicks rang with the rotor slewing")


def test_windows_a_jackknife_leaves_out_are_not_used() -> None:
    rec = two_mass(0.05, v=0.8, kick=0.25)
    drop = np.zeros(len(rec.q), dtype=bool)
    drop[: len(drop) // 2] = True
    full = cable_decays([rec], 0, [len(rec.q)], K_S, mode_hz(), [0.0], 0.0, [None], spread=False)
    half = cable_decays([rec], 0, [len(rec.q)], K_S, mode_hz(), [0.0], 0.0, [drop], spread=False)
    assert isinstance(full, Decays) and isinstance(half, Decays)
    assert half.windows < 0.55 * full.windows and half.se == 0.0


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(10, 990), min_size=1, max_size=20, unique=True),
    st.floats(0.2, 0.5),
    st.integers(0, 2**32 - 1),
    st.booleans(),
)
def test_every_kick_is_found_and_nothing_else(at: list[int], size: float, seed: int, split: bool) -> None:
    at = sorted(at)
    if np.any(np.diff(at) <= 5):  # kicks apart, as Kicks spaces them
        at = at[::2]
        if np.any(np.diff(at) <= 5):
            return
    rng = np.random.default_rng(0)
    t = np.arange(1000) * 1e-3
    u = 0.5 * np.sin(2 * math.pi * 2.0 * t) + rng.uniform(-0.02, 0.02, 1000)  # a law's chatter
    sign = rng.choice([-1.0, 1.0], len(at))
    if split:  # as a bag's torque about each instant has it: half on the sample before
        u[np.array(at) - 1] += 0.4 * size * sign
        size *= 0.6
    u[at] += size * sign
    found = kick_instants(u).tolist()
    assert len(found) == len(at)
    assert all(f == k or (split and f == k - 1) for f, k in zip(found, at, strict=True))  # a split one: either
