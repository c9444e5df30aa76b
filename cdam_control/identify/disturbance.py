"""Periodic disturbance lines: found in the fit's residual and fitted as sinusoids."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cdam_control.identify.columns import RIGID_NAMES, residual
from cdam_control.identify.report import Disturbance
from cdam_control.identify.thresholds import (
    DISTURBANCE_SHARE,
    EXCITED_LINE,
    LINE_GUARD,
    MAX_DISTURBANCES,
    FloatArray,
)


def _sinusoid_power(t: FloatArray, r: FloatArray, freqs: FloatArray) -> FloatArray:
    """The share of Σr² that a sinusoid at each of `freqs` [Hz] explains (least squares on the
    samples at times `t`, which need not be uniform: a Lomb–Scargle periodogram)."""
    out = np.empty(len(freqs))
    total = max(float(r @ r), 1e-300)
    for lo in range(0, len(freqs), 256):  # in blocks: a (frequencies × samples) matrix each
        w = 2.0 * math.pi * freqs[lo : lo + 256, None] * t[None, :]
        s, c = np.sin(w), np.cos(w)
        ss, cc, sc = (s * s).sum(1), (c * c).sum(1), (s * c).sum(1)
        rs, rc = s @ r, c @ r
        det = np.maximum(ss * cc - sc * sc, 1e-300)
        out[lo : lo + 256] = (cc * rs * rs - 2.0 * sc * rs * rc + ss * rc * rc) / det / total
    return out


def with_disturbance(
    X: FloatArray,
    y: FloatArray,
    halves: NDArray[np.bool_],
    t: FloatArray,
    bag_of: NDArray[np.int_],
    fitted: NDArray[np.bool_],
    cutoff: float,
    period: float | None = None,
    raw: dict[str, FloatArray] | None = None,
    excited: frozenset[int] | None = None,
) -> tuple[FloatArray, list[Disturbance]]:
    """Fit 1's regressor with a periodic disturbance torque where the residual holds one: per
    joint, up to MAX_DISTURBANCES sinusoids, each the strongest line of the residual's
    spectrum (up to the `cutoff`) that explains at least DISTURBANCE_SHARE of it. A ground or
    aerial rig meets such torques (a rotor's imbalance, a vibrating base); averaging over the
    excitation's periods removes one only where its phase turns over the periods. The sinusoid's
    amplitude and phase are fitted, per joint and bag, with the plant's parameters; its
    frequency is searched. On a line the excitation also drives, the two share that line's
    torque: the inertias are then set by the other lines (and their standard errors say so). Returns
    the regressor with the sin/cos columns appended and, per line found, (joint, frequency [Hz],
    amplitude [N m], share of the residual it explained). `fitted`: the rows fit 1 uses
    (the columns are filled on every row). `period`: the data are averaged over periods of it,
    and a line within LINE_GUARD of a multiple of 1/period is the excitation's or its harmonics'
    (what the plant's model has to explain), not a disturbance's; `raw` (`fit_columns` of the run
    the average came from) sets the frequency finer than one averaged period can. `excited`: the
    lines (multiples k of 1/period) the excitation drives (`excited_lines`); a multiple of
    1/period outside them is searched as any other frequency (a disturbance on a line of the
    period does not average out: drawn rig 4's 0.07 N m at 3.7998 Hz under a 0.2–1.5 Hz
    excitation biased M̄ by −6 / −8 % and left 2–4× the inertial torque's share in the
    residual, refused). None: every multiple is the excitation's."""
    found: list[Disturbance] = []
    n_p = len(RIGID_NAMES)
    for joint in (0, 1):
        rows = (halves if joint else ~halves) & fitted
        tj = t[rows]
        span = float(np.ptp(tj)) if len(tj) else 0.0
        if span <= 0.0:
            continue
        # the coarse search: an FFT of the residual on the samples' grid (zero where a sample is
        # left out), 4x zero-padded; then the exact least-squares power about its peak
        step = float(np.median(np.diff(np.unique(tj))))
        slot = np.round((tj - tj.min()) / step).astype(int)
        n_fft = 4 * (int(slot.max()) + 1)
        freqs = np.fft.rfftfreq(n_fft, step)
        search = (freqs >= 2.0 / span) & (freqs <= cutoff)
        terms = 0
        for _ in range(MAX_DISTURBANCES + 2):  # (a line the guard refuses is searched past)
            beta, *_ = np.linalg.lstsq(X[fitted], y[fitted], rcond=None)
            r = (y - X @ beta)[rows]
            if terms == MAX_DISTURBANCES or not search.any():
                break
            grid = np.zeros(n_fft)
            np.add.at(grid, slot, r)
            spectrum = np.where(search, np.abs(np.fft.rfft(grid)) ** 2, 0.0)
            k = int(np.argmax(spectrum))
            fine = np.linspace(freqs[max(k - 2, 0)], freqs[min(k + 2, len(freqs) - 1)], 33)
            p_fine = _sinusoid_power(tj, r, fine)
            if float(np.max(p_fine)) < DISTURBANCE_SHARE:
                break
            f = float(fine[int(np.argmax(p_fine))])
            # set finer on the raw run (longer than one averaged period)
            if raw is not None:
                r_raw = residual(raw, joint, beta[:n_p])
                fine = np.arange(f - 0.75 / span, f + 0.75 / span, 1.0 / (16.0 * float(np.ptp(raw["t"]))))
                f = float(fine[int(np.argmax(_sinusoid_power(raw["t"], r_raw, fine)))])
            # a line of the excitation (or its harmonics), or one already fitted (what a gap in
            # the fitted samples leaves of it leaks into its neighbours)
            harmonic = (
                period is not None
                and period > 0
                and abs(f * period - round(f * period)) < LINE_GUARD
                and (excited is None or round(f * period) in excited)
            )
            if harmonic or any(d.joint == joint and abs(d.frequency - f) < 1.0 / span for d in found):
                search &= np.abs(freqs - f) >= 1.0 / span
                continue
            cols, bags = [], []
            for b in np.unique(bag_of):
                on = (halves if joint else ~halves) & (bag_of == b)
                for fn in (np.sin, np.cos):
                    col = np.zeros(len(y))
                    col[on] = fn(2.0 * math.pi * f * t[on])
                    cols.append(col)
                bags.append((int(b), X.shape[1] + len(cols) - 2))
            X = np.column_stack([X, *cols])
            fitted_cols = np.column_stack(cols[:2])[rows]
            coef = np.linalg.lstsq(fitted_cols, r, rcond=None)[0]
            share = 1.0 - float(np.sum((r - fitted_cols @ coef) ** 2) / max(float(r @ r), 1e-300))
            found.append(Disturbance(joint, f, float(np.hypot(*coef)), share, bags))
            terms += 1
    return X, found


def excited_lines(signal: FloatArray) -> frozenset[int]:
    """The lines one averaged period of an excitation `signal` (samples along axis 0, a column per
    joint) drives: every k ≥ 1 whose power, on some joint, is EXCITED_LINE of the strongest."""
    spec = np.abs(np.fft.rfft(signal - signal.mean(axis=0), axis=0)) ** 2
    spec[0] = 0.0
    top = spec.max(axis=0)
    on = np.any(spec >= EXCITED_LINE * np.where(top > 0, top, np.inf), axis=1)
    return frozenset(int(k) for k in np.nonzero(on)[0])
