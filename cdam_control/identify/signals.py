"""The signals as the fit takes them: zero-phase low-pass, derivatives, decimation and the
period average."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cdam_control.identify.recording import IdentifyError, Recording
from cdam_control.identify.thresholds import MAX_PERIOD_JUMP, REPEAT_SHARE, STAIRCASE_HOLDS, FloatArray


@dataclass
class Filtered:
    """The angles low-passed and differentiated: link q, q̇, q̈ and, where recorded, motor θ, θ̇,
    θ̈."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    th: FloatArray | None
    dth: FloatArray | None
    ddth: FloatArray | None


def filtered(rec: Recording, cutoff: float, sl: slice) -> Filtered:
    """The angles low-passed at `cutoff` and differentiated."""

    def f(x: FloatArray) -> FloatArray:
        return lowpass(x[sl], cutoff, rec.dt)

    def d(x: FloatArray) -> FloatArray:
        return np.gradient(x, rec.dt, axis=0)

    q = f(rec.q)
    dq = d(q)
    th = dth = ddth = None
    if rec.theta is not None:
        th = f(rec.theta)
        dth = d(th)
        ddth = d(dth)
    return Filtered(q, dq, d(dq), th, dth, ddth)


def lstsq(X: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Least squares with column scaling; (estimate, standard errors, residuals, correlation
    matrix of the estimates)."""
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    beta_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    r = y - Xs @ beta_s
    dof = max(len(y) - X.shape[1], 1)
    cov = (r @ r / dof) * np.linalg.pinv(Xs.T @ Xs)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.maximum(np.outer(sd, sd), 1e-300)
    return beta_s / scale, sd / scale, r, corr


def lowpass(x: FloatArray, cutoff: float, dt: float) -> FloatArray:
    """Zero-phase 4th-order Butterworth along time."""
    from scipy.signal import butter, sosfiltfilt

    return np.asarray(sosfiltfilt(butter(4, cutoff, fs=1.0 / dt, output="sos"), x, axis=0))


def dequantized(x: FloatArray, dt: float) -> FloatArray:
    """A quantised angle (an encoder's steps) as the line through its transitions: where the
    reading changes between two samples, the angle passed the boundary between the two codes,
    half-way between them, half a sample before the new one; between transitions, linear. The
    staircase's error is a function of the angle, so it follows the motion, and a fit that
    takes it as noise is biased by it (fit 2's cable stiffness read 0.3–3 % low with the joint
    encoder's 0.044° steps, which hold on 10–25 % of a bring-up run's samples). Only a
    staircase is read so: a reading that holds on fewer than STAIRCASE_HOLDS of its samples (a
    continuous one, which never repeats a value exactly), or changes fewer than twice, is
    returned as it is."""
    x = np.asarray(x, dtype=float)
    change = np.flatnonzero(np.diff(x) != 0.0) + 1
    if len(change) < 2 or len(change) > (1.0 - STAIRCASE_HOLDS) * (len(x) - 1):
        return x
    t = (change - 0.5) * dt
    return np.interp(np.arange(len(x)) * dt, t, 0.5 * (x[change] + x[change - 1]))


class NotPeriodicError(IdentifyError):
    """The torque repeats but the response does not: no average to fit."""


@dataclass
class Averaged:
    """The recording's periods averaged into one (repeated three times, so filters settle), and
    where they and the held-out ones lie."""

    rec: Recording  # the averaged period, three times over
    periods: int
    note: str
    held_out: int  # where the held-out periods start in the recording
    left_out: slice | None = None  # the raw samples of the period a jackknife average leaves out
    start: int = 0  # where the first averaged period starts in the recording
    samples: int = 0  # per period

    def mean(self, x: FloatArray) -> FloatArray:
        """A raw series (samples along axis 0) averaged over the same periods, three times over."""
        n_t, count = self.samples, self.periods
        p = x[self.start : self.start + count * n_t].reshape(count, n_t, *x.shape[1:])
        if self.left_out is not None:
            p = np.delete(p, (self.left_out.start - self.start) // n_t, axis=0)
        avg = p.mean(axis=0)
        return np.concatenate([avg, avg, avg])


def period_average(rec: Recording, period: float, validate: float = 0.0, leave_out: int | None = None) -> Averaged:
    """The average over the whole periods of `rec` in which the torque repeats with `period`
    (the excitation's; levelling or a ramp before them does not repeat), but the last `validate`
    share of them, held out (`Averaged.held_out`, the index they start at): a disturbance or
    noise that does not repeat with the excitation averages out, by 1/P for P periods (a random
    one by 1/√P). The period-to-period spread of the angle says how much there was.
    `leave_out`: the average without that period (the jackknife over periods)."""
    n_t = round(period / rec.dt)
    end = len(rec.u)
    if not (n_t >= 10 and 2 * n_t <= end):
        raise IdentifyError(
            f"{rec.path}: --period {period:g} s needs at least two whole periods ({end * rec.dt:.1f} s of data)"
        )
    # The excitation: the torque of an open-loop run (as commanded, where the bag has it); in a
    # closed-loop one (a reference that moves was recorded) the reference, since the torque
    # carries whatever the controller rejects.
    closed = rec.q_r is not None and float(np.max(np.ptp(rec.q_r, axis=0))) > 1e-6
    if closed and rec.q_r is not None:
        u = rec.q_r - np.mean(rec.q_r, axis=0)
    else:
        u = rec.u if rec.u_command is None else rec.u_command
    diff = np.sqrt(np.mean((u[n_t:] - u[:-n_t]) ** 2, axis=1))
    scale = float(np.sqrt(np.mean(u**2)))
    # a sample repeats when the excitation one period later is the same within REPEAT_SHARE of its RMS
    repeats = np.convolve(diff <= REPEAT_SHARE * scale, np.ones(n_t) / n_t, mode="valid") >= 0.99
    if not repeats.any():
        what = "reference" if closed else "torque"
        raise IdentifyError(
            f"{rec.path}: the {what} does not repeat with --period {period:g} s anywhere (give the "
            "excitation's period, or leave --period out)"
        )
    # the latest stretch of repeating periods
    last = int(np.flatnonzero(repeats)[-1])
    first = last
    while first - n_t >= 0 and repeats[first - n_t]:
        first -= n_t
    total = (last - first) // n_t + 2
    start = last + 2 * n_t - total * n_t
    held = min(round(validate * total), total - 2) if validate > 0 else 0
    if validate > 0 and held < 1:
        raise IdentifyError(
            f"{rec.path}: {total} periods of {period:g} s repeat: at least 3 are needed to hold one out "
            "(play more periods, or --validate 0)"
        )
    count = total - held
    cut = slice(start, start + count * n_t)

    q_p = rec.q[cut].reshape(count, n_t, 2)
    q_avg = q_p.mean(axis=0)
    jump = np.abs(q_avg[-1] - q_avg[0]) / np.maximum(np.ptp(q_avg, axis=0), 1e-12)
    if np.any(jump > MAX_PERIOD_JUMP):
        # the response wanders from period to period (slack and dry friction at rest): its
        # average is no period of a motion, and the fit takes the run as it is
        j = int(np.argmax(jump))
        raise NotPeriodicError(
            f"{rec.path.name}: not averaged: joint {j + 1}'s response does not repeat with the torque "
            f"(its average ends {100 * jump[j]:.0f} % of its range from where it starts); the run is fitted as it is"
        )
    spread = np.degrees(np.sqrt(np.mean((q_p - q_p.mean(axis=0)) ** 2, axis=(0, 1))))
    left = None if leave_out is None else slice(start + leave_out * n_t, start + (leave_out + 1) * n_t)
    shell = Averaged(rec, count, "", start + count * n_t, left, start, n_t)
    mean = shell.mean
    th = None if rec.theta is None else mean(rec.theta)
    u_held = None if rec.u_held is None else mean(rec.u_held)
    q_r = None if rec.q_r is None else mean(rec.q_r)
    avg = Recording(rec.path, rec.dt, mean(rec.q), th, mean(rec.u), rec.angle, u_held, q_r)
    note = (
        f"{rec.path.name}: averaged over {count} periods of {period:g} s "
        f"{'(of the reference: a closed-loop run) ' if closed else ''}from t = {start * rec.dt:.1f} s "
        f"({held} held out); "
        f"the angle's period-to-period spread {spread[0]:.3f} / {spread[1]:.3f} deg (of the average: "
        f"/{math.sqrt(count):.1f})"
    )
    return replace(shell, rec=avg, note=note)
