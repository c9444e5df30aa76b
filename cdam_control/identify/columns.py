"""The fits' regressor columns, on raw samples or a period average, and their residuals."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cdam_control.identify.recording import Recording
from cdam_control.identify.report import Disturbance
from cdam_control.identify.signals import Averaged, Filtered, filtered, lowpass
from cdam_control.identify.thresholds import (
    CABLE_CUTOFF,
    CABLE_HOLD,
    DISTURBANCE_SHARE,
    JACKKNIFE_BLOCKS,
    STICK_VELOCITY,
    STICK_WINDOW,
    FloatArray,
)

RIGID_NAMES = ("j_m1", "d_m1", "coulomb1", "j_m2", "d_m2", "coulomb2", "a", "d", "g1", "g2")


def _rigid_rows(fl: Filtered, vc: float, l1_over_g: float) -> tuple[FloatArray, FloatArray]:
    """Regressor of fit 1 (eqs (1)+(2) with τ_c eliminated): the rows of joint 1, of joint 2."""
    q1, q2 = fl.q[:, 0], fl.q[:, 1]
    dq1, dq2 = fl.dq[:, 0], fl.dq[:, 1]
    a1, a2 = fl.ddq[:, 0], fl.ddq[:, 1]
    th_d = fl.dq if fl.dth is None else fl.dth
    th_dd = fl.ddq if fl.ddth is None else fl.ddth
    c2, s2, c12 = np.cos(q2), np.sin(q2), np.cos(q1 + q2)
    yb1 = 2 * c2 * a1 + c2 * a2 - s2 * (2 * dq1 * dq2 + dq2 * dq2)
    yb2 = c2 * a1 + s2 * dq1 * dq1
    z = np.zeros_like(q1)
    fr1, fr2 = np.tanh(th_d[:, 0] / vc), np.tanh(th_d[:, 1] / vc)
    row1 = [th_dd[:, 0], th_d[:, 0], fr1, z, z, z, a1, a2, np.cos(q1), c12 + l1_over_g * yb1]
    row2 = [z, z, z, th_dd[:, 1], th_d[:, 1], fr2, z, a1 + a2, z, c12 + l1_over_g * yb2]
    return np.column_stack(row1), np.column_stack(row2)


def decimation(dt: float, cutoff: float) -> int:
    """Fit samples are every this many: about four per period of the cut-off."""
    return max(1, int(1.0 / (dt * 4.0 * cutoff)))


def raw_keep(n: int, dt: float, cutoff: float) -> slice:
    """The decimated samples of a raw run's first `n`, less the filter's transients at both ends."""
    edge = min(round(0.5 / dt), n // 10)
    return slice(edge, n - edge, decimation(dt, cutoff))


def fit_columns(
    rec: Recording,
    n: int,
    keep: slice | NDArray[np.intp],
    cutoff: float,
    vc: float,
    l1_over_g: float,
    avg: Averaged | None = None,
) -> dict[str, FloatArray]:
    """The fits' columns on `rec`'s first `n` samples, at `keep`: the regressor rows of fit 1
    per joint ("X1", "X2"), the torque "u" and the times "t" (fit 2 builds its own columns, at
    the rotor's bandwidth: `cable_columns`). Parallel filtering: the columns
    are built from lightly smoothed signals (for the derivatives), then every column and the
    torque pass the same low-pass, so the nonlinear columns (Coulomb, Coriolis) see the filter
    exactly as the torque does.
    With `avg`, `rec` is the raw run and the columns are those of its average: each built on
    the raw samples, then averaged as the torque is (the model is linear in its parameters, so
    the average torque is the average regressor's; a nonlinear column of the averaged angles is
    not: a rotor that rattles through a slack cable's dead band has a dry friction that
    averages to about zero where tanh of the averaged velocity says ±F_c)."""
    raw = len(rec.q) if avg is not None else n  # the samples the columns are built on
    pre = filtered(rec, min(4.0 * cutoff, 0.2 / rec.dt), slice(0, raw))
    X1, X2 = _rigid_rows(pre, vc, l1_over_g)
    cols = {"X1": X1, "X2": X2, "u": rec.u[:raw]}
    excluded = None
    if avg is not None:
        from scipy.ndimage import maximum_filter1d

        cols = {k: avg.mean(v) for k, v in cols.items()}
        # the raw samples that say nothing exact: a rotor held by its dry friction, and the
        # filters' edges (where the averaged periods start or end the run: in a bag that
        # begins with the excitation, say); at each phase, the share of the periods with one
        # within STICK_WINDOW
        if rec.theta is None:
            bad = np.zeros(rec.u.shape, dtype=bool)
        else:
            rotor = lowpass(rec.theta, min(CABLE_CUTOFF, 0.2 / rec.dt), rec.dt)
            bad = ~rotor_moving(np.gradient(rotor, rec.dt, axis=0), rec.dt)
        edge = round(0.5 / rec.dt)
        bad[:edge] = True
        bad[len(bad) - edge :] = True
        size = 2 * round(STICK_WINDOW / rec.dt) + 1
        excluded = maximum_filter1d(avg.mean(bad.astype(float)), size, axis=0)
    out = {k: lowpass(v, cutoff, rec.dt)[keep] for k, v in cols.items()}
    out["t"] = np.arange(n, dtype=float)[keep] * rec.dt
    if excluded is not None:
        out["excluded"] = excluded[keep]
    return out


def residual(cols: dict[str, FloatArray], joint: int, beta: NDArray[np.floating]) -> FloatArray:
    """What fit 1's plant (`beta`) leaves of a joint's torque on `cols` (`fit_columns`)."""
    return cols["u"][:, joint] - cols["X2" if joint else "X1"] @ beta


def absolute(
    found: list[Disturbance], coef: FloatArray, raw: list[dict[str, FloatArray] | None], beta: FloatArray
) -> list[Disturbance]:
    """Each disturbance's phasor in its bag's own time. A raw bag's is the fitted sin/cos
    amplitudes. An averaged one's is fitted again on the bag's raw samples (`raw`, None for a
    bag fitted raw) to what the plant (`beta`) leaves there: the average holds the periods'
    disturbances with their phases mixed (nothing of one whose phase turns over the periods).

    A line found on one joint is also fitted on the other joint's raw samples, and kept there
    where it explains DISTURBANCE_SHARE of that joint's residual: one source (a rotor, a
    vibrating base) drives the whole arm, and the average can leave one joint's share of it
    below the search's threshold while the raw samples, which the validation simulates, hold
    all of it. (Drawn rig 8, 0.09 N m at 1.03 Hz on both joints, found on joint 2 only: held-out
    VAF 87 / 61 %; with joint 1's line as well, 99.9 / 99.5 %.) Returned after `found`."""
    n_p = len(RIGID_NAMES)
    for dist in found:
        w = 2.0 * math.pi * dist.frequency
        for bag, col in dist.columns:
            cols = raw[bag]
            if cols is None:
                dist.phasors[bag] = complex(coef[col - n_p], coef[col + 1 - n_p])
                continue
            dist.phasors[bag] = _phasor(cols, dist.joint, beta, w)[0]
    also: list[Disturbance] = []
    runs = [(bag, cols) for bag, cols in enumerate(raw) if cols is not None]
    if not runs:
        return found  # fitted raw: fit 1's own search saw every joint's whole residual
    span = max(float(np.ptp(cols["t"])) for _, cols in runs)
    for dist in found:
        other = 1 - dist.joint
        if any(d.joint == other and abs(d.frequency - dist.frequency) * span < 1.0 for d in found + also):
            continue  # found there too
        fits = {bag: _phasor(cols, other, beta, 2.0 * math.pi * dist.frequency) for bag, cols in runs}
        phasor, share = max(fits.values(), key=lambda f: f[1])
        if share >= DISTURBANCE_SHARE:
            phasors = {bag: ph for bag, (ph, _) in fits.items()}
            also.append(Disturbance(other, dist.frequency, abs(phasor), share, [], phasors))
    return found + also


def _phasor(cols: dict[str, FloatArray], joint: int, beta: FloatArray, w: float) -> tuple[complex, float]:
    """The sinusoid at `w` [rad/s] fitted to what the plant (`beta`) leaves of `joint`'s torque on
    `cols` (`fit_columns`): its phasor (sin, cos amplitudes) and the share of the residual it explains."""
    t = cols["t"]
    r = residual(cols, joint, beta)
    a = np.column_stack([np.sin(w * t), np.cos(w * t)])
    b = np.linalg.lstsq(a, r, rcond=None)[0]
    share = 1.0 - float(np.sum((r - a @ b) ** 2) / max(float(r @ r), 1e-300))
    return complex(b[0], b[1]), share


def in_block(phase: FloatArray, block: int) -> NDArray[np.bool_]:
    """Whether each phase (in [0, 1) of the period) lies in block `block` of JACKKNIFE_BLOCKS."""
    return np.asarray(np.floor(phase * JACKKNIFE_BLOCKS) == block)


def dropped(n: int, avg: Averaged | None, block: int | None) -> NDArray[np.bool_] | None:
    """The raw samples a jackknife fit leaves out of fit 2: the left-out period, or every
    period's samples in the left-out block of the period (`avg`'s periods; None without)."""
    if avg is None or (avg.left_out is None and block is None):
        return None
    drop = np.zeros(n, dtype=bool)
    if avg.left_out is not None:
        drop[avg.left_out] = True
    if block is not None:
        k = np.arange(n)
        drop |= in_block(((k - avg.start) % avg.samples) / avg.samples, block)
    return drop


def rotor_moving(dth: FloatArray, dt: float) -> NDArray[np.bool_]:
    """Per sample (along axis 0) of a rotor velocity at its bandwidth, sampled every `dt`: no
    slower than STICK_VELOCITY for CABLE_HOLD either side (slower, dry friction may hold it)."""
    from scipy.ndimage import minimum_filter1d

    size = 2 * max(1, round(CABLE_HOLD / dt)) + 1
    return np.asarray(minimum_filter1d(np.abs(dth), size, axis=0) >= STICK_VELOCITY)
