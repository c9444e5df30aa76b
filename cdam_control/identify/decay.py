"""The cable damping from free decays: each kick (cdam_control/kicks.py) rings the cable at its
mode, and the ring's decay rate σ and frequency ω_n give the damping ratio ζ = σ/ω_n and
K_d = 2 ζ K_s / ω_n (a rotor J on a cable to a link M: ω_n² = K_s (1/J + 1/M), σ = K_d (1/J +
1/M)/2, so K_d = 2 K_s σ / ω_n², whatever J and M are). A pole is the same in the rotor angle,
the link angle and any sampling skew between them, which is what fit 2's regression at these
frequencies cannot say of its timing (docs/identification.md). Only windows in which the rotor
slews one way (its dry friction is then a constant, not a damper) and the cable stays taut are
taken; the law's torque over the window (the loop answers the ring) enters as a known input."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cdam_control.identify.recording import Recording
from cdam_control.identify.signals import dequantized, lowpass
from cdam_control.identify.thresholds import (
    DECAY_CYCLES,
    DECAY_MIN_CYCLES,
    DECAY_MIN_VELOCITY,
    DECAY_MIN_WINDOW,
    DECAY_TAUT_SHARE,
    DECAY_WINDOWS,
    JACKKNIFE_BLOCKS,
    KICK_DETECT,
    FloatArray,
)

PRE = 2  # samples of each window before its kick (the kick is part of the input)
MODE_RANGE = (0.6, 1.6)  # ω_n searched within this factor of fit 2's mode
MAX_MODE_SHARE = 0.25  # of the sample rate: a ring needs a few samples a period


@dataclass(frozen=True)
class Decays:
    """The decays of one joint: K_d [N m s/rad] and its standard error (a jackknife over
    JACKKNIFE_BLOCKS stretches of the windows), the mode [Hz] and ζ, and the windows taken."""

    k_d: float
    se: float
    f_mode: float
    zeta: float
    windows: int


def kick_instants(u: FloatArray, threshold: float = KICK_DETECT) -> NDArray[np.intp]:
    """The samples where torque `u` (one joint) carries a one-period pulse: what stands out of the
    running median (7 samples) at the sample and its two neighbours sums to more than
    `threshold` (a bag's torque about each instant splits a pulse over two samples; the law's
    own torque moves far less), at the largest such sample within 5 either side."""
    if len(u) < 7:
        return np.zeros(0, dtype=np.intp)
    from scipy.ndimage import maximum_filter1d
    from scipy.signal import medfilt

    r = u - medfilt(u, 7)
    total = np.abs(np.convolve(r, np.ones(3), "same"))
    peak = np.abs(r) >= maximum_filter1d(np.abs(r), 11)
    return np.nonzero((total > threshold) & peak)[0]


def _windows(
    rec: Recording,
    joint: int,
    n: int,
    offset: float,
    slack: float,
    length: int,
    f_mode: float,
    drop: NDArray[np.bool_] | None,
) -> tuple[list[tuple[FloatArray, FloatArray, int]], int]:
    """(deflection less its mean, torque increments, kick sample) of each usable kick window, and
    how many kicks there were."""
    assert rec.theta is not None
    dt = rec.dt
    u_cmd = rec.u_command if rec.u_command is not None else rec.u
    u = rec.u_held if rec.u_held is not None else rec.u
    # Fitted on the deflection as read (the joint encoder's steps are noise to an output-error
    # fit, which no filter can take out without reshaping the ring); whether the cable is taut is
    # told on the link angle low-passed well below the mode, which its steps (a 0.044° count a
    # sample at 0.8 rad/s) would otherwise decide.
    q = dequantized(rec.q[:n, joint], dt)
    defl = rec.theta[:n, joint] - q
    stretch = np.abs(rec.theta[:n, joint] - lowpass(q, 0.4 * f_mode, dt) - offset) - slack
    top = np.percentile(stretch, 99)
    v = lowpass(np.gradient(rec.theta[:n, joint], dt), 20.0, dt)
    good = stretch > DECAY_TAUT_SHARE * top
    if drop is not None:
        good &= ~drop[:n]
    shortest = round(DECAY_MIN_CYCLES / f_mode / dt)
    out = []
    kicks = kick_instants(u_cmd[:n, joint])
    for k in kicks:
        a, b = k - PRE, min(k + 3 + length, n)
        if a < 2 or b - a < shortest:
            continue
        # the window ends where the cable goes slack or the rotor slows (or a jackknife's gap)
        ok = good[a:b] & (np.sign(v[k]) * v[a:b] > DECAY_MIN_VELOCITY)
        m = int(np.argmin(ok)) if not ok.all() else b - a
        if m >= shortest:
            x = defl[a : a + m]
            out.append((x - x.mean(), u[a - 2 : a + m, joint] - u[a - 2, joint], int(k)))
    return out, len(kicks)


def _pole(wins: list[tuple[FloatArray, FloatArray, int]], w0: float, dt: float) -> tuple[float, float]:
    """(σ, ω_d) [1/s, rad/s] of the mode that best explains every window: per window, a free ring
    and the mode's response to the window's torque over a quadratic drift, fitted linearly for
    each pole. The torque enters one and two samples back (what was held from an instant on acts
    on the next sample; the second tap takes a sample of doubt in its timing), never the same
    instant's: at the CAN loop's timing that one is already the law's answer to the angle, and
    the ring's feedback would be read as the cable's damping (the 12 drawn rigs at delay 0: K_d
    within 50 % on 16 of 22 joints with the same-instant tap, 21 of 24 without)."""
    from scipy.optimize import least_squares
    from scipy.signal import lfilter

    grids = {len(x) for x, _, _ in wins}
    ts = {m: np.arange(m) * dt for m in grids}
    drifts = {m: np.column_stack([np.ones(m), ts[m] / ts[m][-1], (ts[m] / ts[m][-1]) ** 2]) for m in grids}

    def residuals(p: FloatArray) -> FloatArray:
        sigma, w = float(p[0]), float(p[1])
        r = math.exp(-sigma * dt)
        den = [1.0, -2.0 * r * math.cos(w * dt), r * r]
        free = {}
        for m, t in ts.items():
            e = np.exp(-sigma * t)
            free[m] = np.column_stack([e * np.cos(w * t), e * np.sin(w * t)])
        out = []
        for x, du, _ in wins:
            y = lfilter([1.0], den, du)
            B = np.column_stack([drifts[len(x)], free[len(x)], y[1:-1], y[:-2]])
            c, *_ = np.linalg.lstsq(B, x, rcond=None)
            out.append(x - B @ c)
        return np.concatenate(out)

    lo, hi = MODE_RANGE
    best = None
    for f in (0.85, 1.0, 1.2):
        r = least_squares(residuals, [0.05 * f * w0, f * w0], bounds=([0.0, lo * w0], [w0, hi * w0]))
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    return float(best.x[0]), float(best.x[1])


def cable_decays(
    recs: list[Recording],
    joint: int,
    ns: list[int],
    k_s: float,
    f_mode: float,
    offsets: list[float],
    slack: float,
    drops: list[NDArray[np.bool_] | None],
    spread: bool = True,
) -> Decays | str:
    """K_d of `joint` from the kicks' free decays in the first `ns` samples of each bag (fit 2's
    K_s, mode `f_mode` [Hz], per-bag deflection `offsets` and `slack` [rad] tell the windows
    where the cable is taut). Each window spans DECAY_CYCLES periods of the mode, or ends where
    the cable goes slack or the rotor slows, and is taken if DECAY_MIN_CYCLES are left. Returns the
    estimate, or why there is none (no kicks, fewer than DECAY_WINDOWS windows). `spread`: its
    standard error over JACKKNIFE_BLOCKS stretches of the windows (a jackknife fit of the whole
    identification has its own, and asks for none)."""
    dt = recs[0].dt
    if not f_mode < MAX_MODE_SHARE / dt:
        return f"its mode (~{f_mode:.0f} Hz) has fewer than {1 / MAX_MODE_SHARE:g} samples a period"
    w0 = 2.0 * math.pi * f_mode
    length = round(max(DECAY_MIN_WINDOW, DECAY_CYCLES / f_mode) / dt)
    wins = []
    kicks = 0
    for r, n, off, drop in zip(recs, ns, offsets, drops, strict=True):
        taken, found = _windows(r, joint, n, off, slack, length, f_mode, drop)
        wins += taken
        kicks += found
    if kicks == 0:
        return "the run has no kicks (controller_node's kick.torque)"
    if len(wins) < DECAY_WINDOWS:
        return (
            f"{len(wins)} of its {kicks} kicks rang with the rotor slewing and the cable taut "
            f"(at least {DECAY_WINDOWS} are needed)"
        )

    def k_d_of(ws: list[tuple[FloatArray, FloatArray, int]]) -> tuple[float, float, float]:
        sigma, wd = _pole(ws, w0, dt)
        wn = math.hypot(sigma, wd)
        return 2.0 * k_s * sigma / wn**2, wn / (2.0 * math.pi), sigma / wn

    k_d, f, zeta = k_d_of(wins)
    se = 0.0
    if spread:
        groups = np.array_split(np.arange(len(wins)), JACKKNIFE_BLOCKS)
        loo = [k_d_of(wins[: g[0]] + wins[g[-1] + 1 :])[0] for g in groups]  # each stretch left out
        g_n = len(groups)
        se = math.sqrt((g_n - 1) / g_n * float(np.sum((np.array(loo) - np.mean(loo)) ** 2)))
    return Decays(k_d, se, f, zeta, len(wins))
