"""Fit 2, the cable: the compliance ladder on the taut samples, and whether the run drives the
cable mode."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cdam_control.identify.columns import raw_keep, rotor_moving
from cdam_control.identify.recording import Recording
from cdam_control.identify.signals import dequantized, lowpass, lstsq
from cdam_control.identify.thresholds import (
    CABLE_CUTOFF,
    CABLE_HOLD,
    CABLE_LADDER,
    RUNG_MINORITY,
    TAUT_SHARE,
    FloatArray,
)


def cable_columns(
    rec: Recording,
    joint: int,
    n: int,
    j_m: float,
    d_m: float,
    coulomb: float,
    vc: float,
    cutoff: float = CABLE_CUTOFF,
    drop: NDArray[np.bool_] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fit 2's columns for one joint on `rec`'s first `n` raw samples, low-passed at
    CABLE_CUTOFF (the rotor's bandwidth, not fit 1's): the cable torque from the motor side,
    τ̂ = u − J θ̈ − D θ̇ − F_c L[tanh(θ̇/v_c)] with fit 1's J, D, F_c (eq. (1), the friction
    passing the same low-pass L as the torque: parallel filtering, as fit 1's columns; the rotor's 8192
    counts per turn bear two derivatives at this bandwidth, the joint encoder's steps would
    not), θ̇ − q̇, θ̈ (so a J that fit 1 could not split from the link inertia does not bias
    1/K_s) and sgn τ̂; the deflection θ − q; and each sample's tension level, the least |τ̂|
    within CABLE_HOLD either side, 0 where τ̂ changes sign or the rotor is slower than
    STICK_VELOCITY in that window. Near a slack cable's take-up the filtered tension and
    deflection are smeared over the filter's support: a sample is trusted as taut only when
    all of its window is. The samples of `drop` (a jackknife's) are given level 0."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    dt = rec.dt
    assert rec.theta is not None
    fc = min(cutoff, 0.2 / dt)
    th = lowpass(rec.theta[:n, joint], fc, dt)
    q = lowpass(dequantized(rec.q[:n, joint], dt), fc, dt)  # the joint encoder's steps, as a line
    u = lowpass(rec.u[:n, joint], fc, dt)
    dth = np.gradient(th, dt)
    ddth = np.gradient(dth, dt)
    relv = dth - np.gradient(q, dt)
    # the dry friction filtered as the torque is (its steps at each reversal would otherwise be
    # noise in the tension at the cable mode, and bias 1/K_s towards zero)
    tau = u - j_m * ddth - d_m * dth - coulomb * lowpass(np.tanh(dth / vc), fc, dt)
    size = 2 * max(1, round(CABLE_HOLD / dt)) + 1
    sign = np.sign(tau)
    steady = minimum_filter1d(sign, size) == maximum_filter1d(sign, size)
    moving = rotor_moving(dth, dt)
    level = np.where(steady & moving, minimum_filter1d(np.abs(tau), size), 0.0)
    if drop is not None:
        level[drop[:n]] = 0.0
    keep = raw_keep(n, dt, fc)
    C = np.column_stack([tau, relv, ddth, sign])[keep]
    return C, (th - q)[keep], level[keep]


def band_rms(x: FloatArray, dt: float, lo: float, hi: float) -> float:
    """The RMS of `x` within [lo, hi] Hz (its spectrum's share there, by FFT)."""
    spec = np.fft.rfft(x - np.mean(x))
    f = np.fft.rfftfreq(len(x), dt)
    inside = (f >= lo) & (f <= hi)
    # Parseval: mean(x²) = (2/n²) Σ|X_k|² over the one-sided spectrum (DC and Nyquist aside)
    return float(math.sqrt(2.0 * float(np.sum(np.abs(spec[inside]) ** 2)) / len(x) ** 2))


def cable_ladder(
    C: FloatArray, defl: FloatArray, level: FloatArray
) -> tuple[FloatArray, FloatArray, list[float], bool]:
    """Fit 2, θ − q on the tension (C's columns: τ̂, θ̇ − q̇, θ̈, the offsets, sgn τ̂; `level`:
    each sample's tension level, `cable_columns`), in two steps, on the taut samples (level ≥
    TAUT_SHARE of the tension's 99th percentile: near zero tension the cable may be slack,
    transmitting nothing whatever its deflection, and those samples say nothing of K_s). The
    band (the sgn column) is fitted only where the taut tension reverses on at least 1 % of
    them.

    The compliance 1/K_s: on the samples whose level is at least each share of CABLE_LADDER
    of the peak. The middle rung is the estimate; its standard error is at least half the
    farthest rung's distance from it, so the ladder's ends lie within two. A rung whose
    tension is one-sided (the other sign on fewer than RUNG_MINORITY of its samples) is fitted
    on its majority side, without the band (the offset takes it).

    The rest (the damping and inertia terms, the offsets, the band): with that compliance, on
    every taut sample, where both sides of the band are seen. Returns the coefficients and
    standard errors in C's order (without the sgn column where no band is fitted), every rung's
    compliance, and whether the band was fitted."""
    top = np.percentile(np.abs(C[:, 0]), 99)
    taut = level >= TAUT_SHARE * top
    slack = bool(min(np.mean(C[taut, -1] > 0), np.mean(C[taut, -1] < 0)) >= 0.01) if taut.any() else False
    if not slack:
        C = C[:, :-1]
    rungs = []
    for share in CABLE_LADDER:
        on = level >= share * top
        cols = C[on]
        if slack and len(cols):
            pos = cols[:, -1] > 0
            if min(pos.mean(), 1.0 - pos.mean()) < RUNG_MINORITY:
                # one-sided: its few samples of the other sign would set the band with the slope
                on &= np.sign(C[:, -1]) == (1.0 if pos.mean() > 0.5 else -1.0)
                cols = C[on, :-1]
        if len(cols) >= 4 * cols.shape[1]:  # a rung of too few samples says nothing
            b_r, se_r, _, _ = lstsq(cols, defl[on])
            rungs.append((float(b_r[0]), float(se_r[0])))
    if not rungs:
        return np.full(C.shape[1], math.nan), np.full(C.shape[1], math.inf), [], slack
    comp, comp_se = rungs[len(rungs) // 2]
    comp_se = max(comp_se, max(abs(c - comp) for c, _ in rungs) / 2.0)
    rest, rest_se, _, _ = lstsq(C[taut, 1:], defl[taut] - comp * C[taut, 0])
    return np.r_[comp, rest], np.r_[comp_se, rest_se], [c for c, _ in rungs], slack
