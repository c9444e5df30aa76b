"""`cdam-identify BAG [BAG ...] --out plant.yaml`: the plant of model.py from a recorded run.

The data: `joint_states` (link angles q, the joint encoders), `motor_states` (motor-side angle θ
and the torque of the delivered current u, from the C610 feedback) and, where `motor_states`
carries no effort, `torque_command`. Every signal goes through the same zero-phase low-pass
(Butterworth, `--cutoff`), is differentiated, and is decimated to about four samples per cutoff
period, the usual practice of robot identification (the filter is linear, so eqs (1)–(2) hold
for the filtered signals up to the products of the Coriolis terms).

Two linear least-squares fits, both linear in the parameters (numpy):

1. Eliminating the cable torque between eqs (1) and (2) gives, per joint,
       u = J θ̈ + D θ̇ + F_c tanh(θ̇/v_c) + M(q) q̈ + C(q, q̇) q̇ + G(q),
   linear in J, D, F_c and the base parameters a, d, g₁, g₂ of M, C, G (docs/design.md §5);
   b = m₂l₁l_c2 is tied to g₂ = m₂l_c2·g through the measured link length l₁ (b = g₂l₁/g).
   The effective inertias M̄ᵢ = Jᵢ + Mᵢᵢ(pose) (the controllers' M̄ = 1/b₀) are well determined
   even where J and the link inertia are not told apart (θ̈ ≈ q̈ below the cable mode).
   On a period average (`--period`) each column is built on the raw samples and then averaged,
   as the torque is, and the phases where a rotor was held by its dry friction in some period
   are left out (`_fit_columns`).
2. The cable, from the motor side at the rotor's bandwidth (100 Hz; the rotor's 8192 counts per
   turn bear two derivatives there, the joint encoder's 0.044° steps would not): with the cable
   torque τ̂ = u − J θ̈ − D θ̇ − F_c tanh(θ̇/v_c) of eq. (1) and fit 1's J, D, F_c, the deflection
       θ − q = τ̂/K_s − (K_d/K_s)(θ̇ − q̇) + β θ̈ + offset (+ slack · sgn τ̂ when the tension reverses),
   linear in the compliance 1/K_s (the deflection carries the noise, τ̂ is the regressor; β
   takes what fit 1's J misses). On each bag's raw samples, not a period average: a slack cable
   rattles through its band at tens of Hz, which does not repeat from period to period. A
   sample counts as taut only when |τ̂| stays above its level, with one sign and the rotor
   moving, for ±5 ms about it (the filter's support: near a take-up the filtered tension and
   deflection are smeared). The compliance is fitted above 20, 30 and 40 % of the peak
   tension (the ladder), the middle one kept and the spread carried in its standard error;
   the offset and slack then on every taut sample (≥ 20 % of the peak).

Standard errors come from the residuals of the decimated fit. A parameter whose relative
standard error exceeds 50 % (or that comes out non-physical) is reported as not identifiable and
keeps the prior's value in the written file. Validation on the held-out end of each bag: the
identified plant is simulated from the measured state every `--window` seconds with the
recorded torques, and VAF = 1 − var(y − ŷ)/var(y) per joint is reported.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cdam_control.cli import UsageError, run_main
from cdam_control.config import ConfigError, load_yaml
from cdam_control.model import Plant, PlantParams, base_parameters, effective_inertia

FloatArray = NDArray[np.float64]
FORMATS = ("text", "markdown", "json")
ANGLES = ("joint", "motor")
MIN_SECONDS = 10.0
NOT_IDENTIFIABLE_RSE = 0.5
SPLIT_CORRELATION = 0.9
TAUT_SHARE = 0.2
# fit 2 on the samples above these shares of the 99th-percentile tension (`_cable_ladder`)
CABLE_LADDER = (0.2, 0.3, 0.4)
CABLE_CUTOFF = 100.0  # Hz, fit 2's low-pass (at most 0.2/dt): the rotor's bandwidth
# The cable damping is fitted where the run drives the cable mode: at least MODE_TORQUE RMS of
# the joint's torque within ×/÷ MODE_BAND of its frequency, all of it below CABLE_CUTOFF.
MODE_BAND = 1.5
MODE_TORQUE = 1e-3  # N m: 5 mA at the ESC, five current steps
RUNG_MINORITY = 0.05
CABLE_HOLD = 0.005  # s either side: a sample is taut when all of this window is (`_cable_columns`)
LADDER_SPREAD = 1.2  # a note when the rungs' compliances differ by more than this factor
# Acceptance: the inertial torque of the run against the fit's residual (per joint), and the
# held-out VAF. Measured on model.py plants in closed loop: one slow sine of 0.05 rad passes a
# VAF test (gravity dominates, 99 %) at 4.3x / 0.8x with M_bar 26 % / 12 % off; of 0.3 rad,
# 7.3x / 3.1x and 4 % off; the identify scenario's multisine 84x / 47x and 0.1-0.4 % off; a
# motor-angle-only fit of it (the cable deflection unmodelled) 8.5x on joint 2 and within 10 %.
MIN_INERTIAL_EXCITATION = 5.0
STICK_VELOCITY = 0.05  # rad/s, motor side: slower, a rotor may be held by its dry friction
STICK_WINDOW = 0.01  # s: a phase this close to a held rotor's is left out of fit 1
MIN_MOVING_SHARE = 0.7
REPEAT_SHARE = 0.05
MAX_PERIOD_JUMP = 0.1  # of the averaged response's range, between its end and its start
MIN_VAF = 90.0
# A periodic disturbance in fit 1 (with_disturbance): a line that explains this share of a
# joint's residual, at most this many per joint.
DISTURBANCE_SHARE = 0.2
MAX_DISTURBANCES = 2
JACKKNIFE_BLOCKS = 5  # stretches of the period, each left out once (`jackknife`)
LINE_GUARD = 0.03  # of the line spacing 1/period, in a period average
MIN_WINDOW = 0.05
EXCITE_MORE = (
    "excite more: a larger amplitude or a band up to 2 Hz (the bring-up excitation, or "
    "`cdam-sim --scenario identify`), the prior's measured link lengths (--prior), the payload carried "
    "during the run in the prior, and no disturbance dominating the band"
)


class IdentifyError(Exception):
    """A bag that cannot be identified from; the message names the bag and the problem."""


@dataclass
class Recording:
    """One bag on a uniform time grid: link angle q, motor angle θ (relative: zero at start-up),
    the joint torque u the motors produced; `y` is the raw joint-encoder reading."""

    path: Path
    dt: float
    q: FloatArray  # (n, 2) the angle the identification takes as the link angle
    theta: FloatArray | None  # (n, 2) motor side, or None for a rig without joint encoders
    u: FloatArray  # (n, 2) about each state's instant (the mean of the held torques either side)
    angle: str
    u_held: FloatArray | None = None  # (n, 2) the torque held from each instant on (for simulation)
    q_r: FloatArray | None = None  # (n, 2) the controller's reference, in a closed-loop bag


# --- reading ---------------------------------------------------------------------------------


def _decode(reader: Any, conn: Any, reference: bool = False) -> list[tuple[int, list[str], list[Any]]]:
    """Every message of one topic (bag.decode): a JointState's, or a reference_sample's point."""
    from cdam_control.bag import decode

    return decode(reader, conn.msgtype, [bytes(raw) for _, _, raw in reader.messages(connections=[conn])], reference)


def _series(
    batch: list[tuple[int, list[str], list[Any]]], conn: Any, joints: list[str], path: Path, what: int
) -> tuple[FloatArray, FloatArray]:
    """(stamps [s], values (n, 2)) of a decoded topic; `what` 0/1/2 = position/velocity/effort."""
    t, rows = [], []
    for st, names, arrays in batch:
        missing = [j for j in joints if j not in names]
        if missing:
            raise IdentifyError(
                f"{path}: '{conn.topic}' names joints {', '.join(names)}; asked for {', '.join(joints)} (--joints)"
            )
        arr = arrays[what]
        if len(arr) != len(names):
            continue
        t.append(st * 1e-9)
        rows.append([float(arr[names.index(j)]) for j in joints])
    return np.array(t), np.array(rows).reshape(-1, 2)


def load_recording(
    path: str | Path, joints: list[str], angle: str = "joint", joint_offsets: tuple[float, float] | None = None
) -> Recording:
    """`angle` "joint": q from joint_states (joint encoders), θ from motor_states. "motor" (a
    rig without joint encoders): q is the motor-side angle, from motor_states + `joint_offsets`
    (the joint angles at start-up) when given, else from joint_states as driver_node publishes
    them for such a rig (publish_joint_states)."""
    from cdam_control.bag import NotABagError, open_bag

    p = Path(path)
    if not p.is_dir():
        raise IdentifyError(f"{p}: not a rosbag2 directory (give the directory that holds metadata.yaml)")
    try:
        with open_bag(p, lambda text: print(f"warning: {text}", file=sys.stderr)) as reader:
            conns = {c.topic.lstrip("/"): c for c in reader.connections}
            from_joint_states = angle == "joint" or joint_offsets is None
            need = ["motor_states"] + (["joint_states"] if from_joint_states else [])
            missing = [n for n in need if n not in conns]
            if missing:
                hint = (
                    "joint_states and motor_states are needed"
                    if angle == "joint"
                    else "with --angle motor, give --joint-offsets or record the driver's joint_states"
                )
                raise IdentifyError(
                    f"{p}: no '{', '.join(missing)}' topic (has: {', '.join(sorted(conns)) or 'none'}); {hint}"
                )
            motor = _decode(reader, conns["motor_states"])
            t_m, theta = _series(motor, conns["motor_states"], joints, p, 0)
            _, effort = _series(motor, conns["motor_states"], joints, p, 2)
            if effort.shape[0] != t_m.shape[0] or not np.any(effort):
                if "torque_command" not in conns:
                    raise IdentifyError(f"{p}: 'motor_states' carries no effort and there is no 'torque_command'")
                t_u, u_raw = _series(_decode(reader, conns["torque_command"]), conns["torque_command"], joints, p, 2)
                measured = False
            else:
                t_u, u_raw = t_m, effort
                measured = True
            reference = None  # a closed-loop bag: where the excitation repeats is where its reference does
            if "reference_sample" in conns:
                decoded = _decode(reader, conns["reference_sample"], True)
                sent = conns["reference_sample"].msgcount
                if len(decoded) < sent:
                    raise IdentifyError(
                        f"{p}: {sent - len(decoded)} of {sent} 'reference_sample' messages carry no point: the "
                        "controller publishes one point per tick, so the recording is damaged"
                    )
                reference = _series(decoded, conns["reference_sample"], joints, p, 0)
            if from_joint_states:
                t_q, q_raw = _series(_decode(reader, conns["joint_states"]), conns["joint_states"], joints, p, 0)
            else:
                assert joint_offsets is not None
                t_q, q_raw = t_m, theta + np.asarray(joint_offsets, dtype=float)
    except IdentifyError:
        raise
    except NotABagError as exc:
        raise IdentifyError(str(exc)) from None
    except Exception as exc:  # rosbags raises several types for damaged files
        raise IdentifyError(f"{p}: unreadable or truncated bag ({type(exc).__name__}: {exc})") from None
    series = [("joint/motor states", t_q, q_raw), ("motor_states", t_m, theta), ("torque", t_u, u_raw)]
    if reference is not None:
        series.append(("reference_sample", reference[0], np.zeros((len(reference[0]), 2))))  # (its values below)
    for name, t, values in series:
        if len(t) < 2:
            raise IdentifyError(f"{p}: '{name}' holds fewer than two samples")
        _check_series(p, name, t, values)
    dt = round(float(np.median(np.diff(t_q))), 9)  # stamps are integer nanoseconds
    if not dt > 0:
        raise IdentifyError(f"{p}: the joint-state stamps do not increase")
    start, end = max(t_q[0], t_m[0], t_u[0]), min(t_q[-1], t_m[-1], t_u[-1])
    if end - start < MIN_SECONDS:
        raise IdentifyError(
            f"{p}: too short: {max(end - start, 0):.1f} s of overlapping data, at least {MIN_SECONDS:g} s"
        )
    grid = start + dt * np.arange(int((end - start) / dt + 1e-6) + 1)
    q = np.column_stack([np.interp(grid, t_q, q_raw[:, j]) for j in range(2)])
    th = np.column_stack([np.interp(grid, t_m, theta[:, j]) for j in range(2)])
    # The torque about a state's instant is the mean of the held torques either side. A
    # command (torque_command) holds from its stamp on; a measured current (motor_states, the
    # C610's feedback) is what flowed over the period before its stamp.
    dt_u = float(np.median(np.diff(t_u)))
    lead = 0.5 * dt_u if measured else -0.5 * dt_u
    u = np.column_stack([np.interp(grid + lead, t_u, u_raw[:, j]) for j in range(2)])
    after = grid + (dt_u if measured else 0.0) + 1e-6 * dt
    held = u_raw[np.clip(np.searchsorted(t_u, after, side="right") - 1, 0, len(t_u) - 1)]
    if not np.all(np.isfinite(u)):
        raise IdentifyError(f"{p}: non-finite torques")
    q_r = None
    if reference is not None:
        t_r, r_raw = reference
        finite = np.all(np.isfinite(r_raw), axis=1)
        if not finite.all():  # the controller's reference, not a measurement: what is finite is still it
            print(
                f"warning: {p}: {int((~finite).sum())} of {len(finite)} reference_sample messages are not finite "
                "and are left out",
                file=sys.stderr,
            )
            t_r, r_raw = t_r[finite], r_raw[finite]
        if len(t_r) >= 2:
            q_r = np.column_stack([np.interp(grid, t_r, r_raw[:, j]) for j in range(2)])
            _check_reference_clock(p, q, q_r, dt)
    return Recording(p, dt, q, th if angle == "joint" else None, u, angle, held, q_r)


# A reference leads the measured angle by the loop's lag, milliseconds to a few tenths of a second
# for a soft arm; one that is seconds off was stamped on another clock.
MAX_REFERENCE_LAG = 0.5  # s
REFERENCE_MATCH_MARGIN = 0.2  # of the correlation coefficient


def _check_series(p: Path, name: str, t: FloatArray, values: FloatArray) -> None:
    """Refuse a topic whose stamps go back or whose values are not finite, naming where: either
    is a fault of the recording (a clock stepped, a sensor failed), which no fit should absorb."""
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0])
        raise IdentifyError(
            f"{p}: '{name}' stamps go back {t[i] - t[i + 1]:.3g} s at message {i + 1} of {len(t)} "
            f"({back.size} times in all): the clock stepped during the recording; identify needs one time base"
        )
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad.size:
        raise IdentifyError(
            f"{p}: '{name}' holds {bad.size} non-finite samples (the first at t = {t[bad[0]] - t[0]:.3f} s into it): "
            "a sensor or driver fault in the recording; identify from a clean run"
        )


def _check_reference_clock(p: Path, q: FloatArray, q_r: FloatArray, dt: float) -> None:
    """Refuse a reference stamped on another clock than the joint states: the measured angle of
    the joint that moves most must match it better within ±MAX_REFERENCE_LAG than at any other
    lag (correlation over the overlap, by FFT; a periodic reference matches at whole periods too,
    which is why the rule compares rather than takes the best lag)."""
    j = int(np.argmax(np.ptp(q_r, axis=0)))
    r, y = q_r[:, j] - q_r[:, j].mean(), q[:, j] - q[:, j].mean()
    if not (np.ptp(r) > 0 and np.ptp(y) > 0):
        return
    n = len(r)
    size = 1 << int(2 * n - 1).bit_length()
    xc = np.fft.irfft(np.fft.rfft(y, size) * np.conj(np.fft.rfft(r, size)), size)
    lags = np.concatenate([np.arange(0, n), np.arange(-(n - 1), 0)])
    xc = np.concatenate([xc[:n], xc[size - (n - 1) :]])
    # Pearson's coefficient over each lag's overlap: y[i + lag] with r[i]
    c1, c2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (y, y * y))
    d1, d2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (r, r * r))
    y0, y1 = np.maximum(lags, 0), n + np.minimum(lags, 0)
    r0, r1 = np.maximum(-lags, 0), n - np.maximum(lags, 0)
    m = (y1 - y0).astype(float)
    sy, sr = c1[y1] - c1[y0], d1[r1] - d1[r0]
    var = np.maximum((c2[y1] - c2[y0] - sy * sy / m) * (d2[r1] - d2[r0] - sr * sr / m), 1e-300)
    corr = (xc - sy * sr / m) / np.sqrt(var)
    near = np.abs(lags) * dt <= MAX_REFERENCE_LAG
    far = ~near & (np.abs(lags) <= n // 2)  # at least half the run overlapping
    if not far.any():
        return
    best_far = int(np.argmax(np.where(far, corr, -np.inf)))
    if corr[best_far] > float(corr[near].max()) + REFERENCE_MATCH_MARGIN:
        raise IdentifyError(
            f"{p}: joint {j + 1}'s angle follows 'reference_sample' {lags[best_far] * dt:+.2f} s off (correlation "
            f"{corr[best_far]:.2f} there, {float(corr[near].max()):.2f} within ±{MAX_REFERENCE_LAG:g} s, "
            "a loop's lag): "
            "the reference was stamped on another clock than the joint states"
        )


# --- the fit ---------------------------------------------------------------------------------


@dataclass
class Estimate:
    name: str
    value: float
    se: float
    unit: str
    identifiable: bool = True
    note: str = ""

    @property
    def rse(self) -> float:
        return self.se / abs(self.value) if self.value else math.inf


@dataclass
class Disturbance:
    """A periodic disturbance torque fit 1 found on one joint: e(t) = Im(A·exp(i2πft)) in each
    bag's own time (`phasors`, per bag; where its periods were averaged, fitted again on the
    bag's raw samples, `_absolute`)."""

    joint: int
    frequency: float  # [Hz]
    amplitude: float  # [N m], as first found
    share: float  # of the joint's residual it explained
    columns: list[tuple[int, int]]  # (bag, column of its sin; the cos follows)
    phasors: dict[int, complex] = field(default_factory=dict)


@dataclass
class Identified:
    params: PlantParams  # what the file holds: fitted values where identifiable, the prior's elsewhere
    estimates: list[Estimate]
    m_bar: tuple[float, float]
    vaf: tuple[float, float] = (math.nan, math.nan)
    nrmse: tuple[float, float] = (math.nan, math.nan)
    samples: int = 0
    bags: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    validation: list[tuple[FloatArray, FloatArray, FloatArray]] = field(default_factory=list)  # t, y, ŷ
    m_bar_se: tuple[float, float] = (math.nan, math.nan)  # the jackknife's, where one was made
    disturbances: list[Disturbance] = field(default_factory=list)  # fitted with the model (fit 1)


@dataclass
class Filtered:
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


def _lstsq(X: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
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


RIGID_NAMES = ("j_m1", "d_m1", "coulomb1", "j_m2", "d_m2", "coulomb2", "a", "d", "g1", "g2")


def lowpass(x: FloatArray, cutoff: float, dt: float) -> FloatArray:
    """Zero-phase 4th-order Butterworth along time."""
    from scipy.signal import butter, sosfiltfilt

    return np.asarray(sosfiltfilt(butter(4, cutoff, fs=1.0 / dt, output="sos"), x, axis=0))


class NotPeriodicError(IdentifyError):
    """The torque repeats but the response does not: no average to fit."""


@dataclass
class Averaged:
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
    # The excitation: the torque of an open-loop run; in a closed-loop one (a reference that
    # moves was recorded) the reference, since the torque carries whatever the controller rejects.
    closed = rec.q_r is not None and float(np.max(np.ptp(rec.q_r, axis=0))) > 1e-6
    u = rec.q_r - np.mean(rec.q_r, axis=0) if closed and rec.q_r is not None else rec.u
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


def fit(
    recs: list[Recording],
    prior: PlantParams,
    cutoff: float = 15.0,
    validate: float = 0.3,
    window: float = 0.5,
    force: bool = False,
    period: float | None = None,
    jackknife_periods: bool = True,
    _leave_out: int | None = None,
    _leave_block: int | None = None,
) -> Identified:
    """Fit the plant to `recs`. Raises IdentifyError for a run that cannot determine it (too
    little inertial excitation, a non-physical fit), unless `force`. With the excitation's
    `period` [s], the fit is made on the average of the periods the torque repeats over
    (`period_average`), which takes out what does not repeat with it: disturbances, noise; and
    (one bag, `jackknife_periods`) the standard errors are widened to the jackknife's over the
    periods where that is larger (`jackknife`)."""
    if not 0.0 <= validate < 0.9:
        raise IdentifyError(f"--validate: a share of each bag in [0, 0.9), got {validate}")
    l1_over_g = prior.l1 / prior.g
    vc = prior.coulomb_velocity
    parts: list[dict[str, FloatArray]] = []  # per bag, its `_fit_columns`
    notes: list[str] = []
    shares: list[float] = []  # held out per bag (with --period: its last periods)
    averaged = 0  # periods averaged (one bag)
    averages: list[Averaged | None] = []  # per bag, where its periods were averaged
    for rec in recs:
        n = len(rec.q)
        n_fit = round(n * (1.0 - validate))
        step = _decimation(rec.dt, cutoff)
        keep: slice | NDArray[np.intp]
        span, keep = slice(0, n_fit), _raw_keep(n_fit, rec.dt, cutoff)
        shares.append(validate)
        avg = None
        if period is not None:
            try:
                avg = period_average(rec, period, validate, _leave_out)
            except NotPeriodicError as exc:
                notes.append(str(exc))
        if avg is not None:
            averaged = avg.periods
            notes.append(avg.note)
            shares[-1] = 1.0 - avg.held_out / n
            # one averaged period, three times over: the filters see a periodic signal; the
            # middle copy is fitted
            m = 3 * avg.samples
            span, keep = slice(0, m), slice(m // 3, 2 * m // 3, step)
            if _leave_block is not None:
                idx = np.arange(m // 3, 2 * m // 3, step)
                keep = idx[~_in_block((idx - m // 3) / (m // 3), _leave_block)]
        parts.append(_fit_columns(rec, span.stop, keep, cutoff, vc, l1_over_g, avg))
        averages.append(avg)
    # Fit 1: inertia, friction, gravity (two-step weighted least squares, one weight per joint).
    # A rotor slower than STICK_VELOCITY may be held by dry friction (stiction): any torque
    # within ±F_c, which no friction law of θ̇ gives. Those samples are left out of fit 1.
    # (Unless that leaves too little of a slow run: then all of it.)
    moving = np.concatenate(
        [np.r_[np.abs(pt["X1"][:, 1]) >= STICK_VELOCITY, np.abs(pt["X2"][:, 4]) >= STICK_VELOCITY] for pt in parts]
    )
    # an average's phases where, in some period, a rotor was held (at the rotor's bandwidth) or
    # the filters were at the run's edge
    free = np.concatenate(
        [
            np.r_[pt["excluded"][:, 0], pt["excluded"][:, 1]] == 0
            if "excluded" in pt
            else np.ones(2 * len(pt["u"]), dtype=bool)
            for pt in parts
        ]
    )
    if (moving & free).mean() >= MIN_MOVING_SHARE:
        moving &= free
    elif moving.mean() < MIN_MOVING_SHARE:
        moving[:] = True
    X_all = np.vstack([np.vstack([pt["X1"], pt["X2"]]) for pt in parts])
    y_all = np.concatenate([np.concatenate([pt["u"][:, 0], pt["u"][:, 1]]) for pt in parts])
    halves_all = np.concatenate([np.r_[np.zeros(len(pt["u"])), np.ones(len(pt["u"]))] for pt in parts]).astype(bool)
    t_all = np.concatenate([np.r_[pt["t"], pt["t"]] for pt in parts])
    bag_rows = np.concatenate([np.full(2 * len(pt["u"]), k) for k, pt in enumerate(parts)])
    lines = period if any(a is not None for a in averages) else None
    # the raw samples an average came from, before its held-out periods (where a disturbance's
    # frequency and phase are set)
    raw = [
        None if a is None else _fit_columns(r, a.held_out, _raw_keep(a.held_out, r.dt, cutoff), cutoff, vc, l1_over_g)
        for r, a in zip(recs, averages, strict=True)
    ]
    first = next((x for x in raw if x is not None), None)
    X_all, found = with_disturbance(X_all, y_all, halves_all, t_all, bag_rows, moving, cutoff, lines, first)
    X, y, halves = X_all[moving], y_all[moving], halves_all[moving]
    notes += [
        f"joint {d.joint + 1}: a periodic disturbance of {d.amplitude * 1e3:.1f} mN m at {d.frequency:.3f} Hz is "
        f"fitted with the model ({100 * d.share:.0f} % of the residual)"
        for d in found
    ]
    beta, se, r, _ = _lstsq(X, y)
    w = np.where(halves, 1.0 / max(r[halves].std(), 1e-12), 1.0 / max(r[~halves].std(), 1e-12))
    beta, se, r, corr = _lstsq(X * w[:, None], y * w)
    n_p = len(RIGID_NAMES)  # the columns after them: the disturbance's amplitudes, not the plant's
    d_all = X_all[:, n_p:] @ beta[n_p:]  # the fitted disturbance torque at every sample
    disturbances = _absolute(found, beta[n_p:], raw, beta[:n_p])
    beta, se, X, corr = beta[:n_p], se[:n_p], X[:, :n_p], corr[:n_p, :n_p]
    est = dict(zip(RIGID_NAMES, zip(beta, se, strict=True), strict=True))
    # The effective inertias J + M_ii are the sums the controllers use; their standard errors
    # (from the estimates' covariance: J and the link inertia are strongly anti-correlated).
    for name, (i, j) in (("m_sum1", (0, 6)), ("m_sum2", (3, 7))):
        var = se[i] ** 2 + se[j] ** 2 + 2.0 * corr[i, j] * se[i] * se[j]
        est[name] = (float(beta[i] + beta[j]), float(math.sqrt(max(var, 0.0))))
    # A term whose torque stays below the fit's residual is swamped by what the model misses
    # (its standard error, which assumes the model exact, would not say so).
    resid = y - X @ beta - d_all[moving]
    rms_r = [float(np.sqrt(np.mean(resid[~halves] ** 2))), float(np.sqrt(np.mean(resid[halves] ** 2)))]
    small = {
        name: float(np.sqrt(np.mean((beta[c] * X[(~halves) if c < 3 else halves, c]) ** 2))) < rms_r[c >= 3]
        for c, name in enumerate(RIGID_NAMES[:6])
        if name.startswith("d_m")
    }
    # The inertial torque the run shows against what the model leaves unexplained: below a
    # few times the residual, the inertias are set by the model's errors, not by the data.
    qdd = np.concatenate([np.concatenate([pt["X1"][:, 6], pt["X1"][:, 7]]) for pt in parts])[moving]
    inertial = [
        float(np.sqrt(np.mean((est["m_sum1"][0] * qdd[~halves]) ** 2))),
        float(np.sqrt(np.mean((est["m_sum2"][0] * qdd[halves]) ** 2))),
    ]
    excitation = [inertial[0] / max(rms_r[0], 1e-12), inertial[1] / max(rms_r[1], 1e-12)]
    notes_pre = [
        f"joint {i + 1}: the run's inertial torque is {excitation[i]:.1f}x the fit's residual"
        for i in range(2)
        if excitation[i] < MIN_INERTIAL_EXCITATION
    ]
    # J and the link inertia are told apart only by the cable's deflection (θ̈ − q̈): where their
    # estimates are this correlated, only the sum is identified, and the prior's J is kept.
    split = [abs(corr[0, 6]) < SPLIT_CORRELATION, abs(corr[3, 7]) < SPLIT_CORRELATION]
    j_used = [beta[0] if split[0] else prior.j_m[0], beta[3] if split[1] else prior.j_m[1]]
    link_beta = beta[6:].copy()  # a, d, g1, g2 with a = (J1 + a) − J1 used
    link_beta[0] = beta[0] + beta[6] - j_used[0]
    prior_base = base_parameters(prior)
    # Fit 2: the cable, per joint.
    cable: dict[str, tuple[float, float]] = {}
    if recs[0].theta is None:
        notes.append("no joint encoders (--angle motor): the cable's stiffness, damping and slack are not identifiable")
    else:
        for i in range(2):
            # the cable at the rotor's bandwidth, on each bag's raw samples (a slack cable that
            # rattles through its band does not repeat from period to period)
            cc = [
                _cable_columns(
                    r,
                    i,
                    a.held_out if a is not None else round(len(r.q) * (1.0 - validate)),
                    j_used[i],
                    beta[3 * i + 1],
                    beta[3 * i + 2],
                    vc,
                    CABLE_CUTOFF,
                    _dropped(len(r.q), a, _leave_block),
                )
                for r, a in zip(recs, averages, strict=True)
            ]
            C = np.vstack([c[0] for c in cc])
            defl, level = np.concatenate([c[1] for c in cc]), np.concatenate([c[2] for c in cc])
            bag_of = np.concatenate([np.full(len(c[1]), k) for k, c in enumerate(cc)])
            # one offset per bag: the motor angle's zero is wherever the rig started
            offs = np.column_stack([(bag_of == k).astype(float) for k in range(len(parts))])
            b, s, rungs, with_slack = _cable_ladder(np.column_stack([C[:, :3], offs, C[:, 3]]), defl, level)
            comp, comp_se = b[0], s[0]
            if comp > 0:
                ks = 1.0 / comp
                cable[f"k_s{i + 1}"] = (ks, comp_se / comp**2)
                if len(rungs) > 1 and max(rungs) > LADDER_SPREAD * min(rungs) > 0:
                    notes.append(
                        f"joint {i + 1}: the cable's stiffness depends on the tension it is fitted above "
                        f"({', '.join(f'{1.0 / c:.0f}' for c in rungs)} N m/rad at "
                        f"{', '.join(f'{100 * sh:.0f}' for sh in CABLE_LADDER[: len(rungs)])} % of the peak): "
                        "this run does not resolve it better than that; its standard error spans them"
                    )
                # A mode's damping shows only in data around the mode: the run must drive the
                # cable there (excitation_node's high band), and fit 2 see the whole of it.
                link = link_beta[0] if i == 0 else link_beta[1]  # a or d: the link side of the cable
                f_mode = math.sqrt(ks * (1.0 / max(j_used[i], 1e-9) + 1.0 / max(link, 1e-9))) / (2 * math.pi)
                drive = min(_band_rms(r.u[:, i], r.dt, f_mode / MODE_BAND, f_mode * MODE_BAND) for r in recs)
                if f_mode * MODE_BAND <= CABLE_CUTOFF and drive >= MODE_TORQUE:
                    cable[f"k_d{i + 1}"] = (-b[1] * ks, s[1] * ks)
                else:
                    cable[f"k_d{i + 1}"] = (math.nan, math.inf)
                    why = (
                        f"lies above what fit 2 sees ({CABLE_CUTOFF:g} Hz)"
                        if f_mode * MODE_BAND > CABLE_CUTOFF
                        else f"is driven with {1e3 * drive:.2f} mN m RMS (at least {1e3 * MODE_TORQUE:g}: "
                        "excitation_node's high_torque)"
                    )
                    notes.append(
                        f"joint {i + 1}: the cable mode (~{f_mode:.0f} Hz) {why}, so the cable damping is not "
                        "identifiable: the prior's is written"
                    )
            else:
                cable[f"k_s{i + 1}"] = (math.nan, math.inf)
                cable[f"k_d{i + 1}"] = (math.nan, math.inf)
            if with_slack:
                cable[f"slack{i + 1}"] = (b[-1], s[-1])
            else:
                cable[f"slack{i + 1}"] = (math.nan, math.inf)
                notes.append(f"joint {i + 1}: the cable tension never reverses, so its slack is not identifiable")
            for k in range(len(parts)):  # θ_rel − q at zero cable torque, per bag
                cable[f"offset{i + 1}.{k}"] = (float(b[3 + k]), float(s[3 + k]))
    for name, swamped in small.items():
        if swamped:
            est[name] = (est[name][0], math.inf)  # reported as not identifiable
            notes.append(f"{name}: its torque is below the fit's residual, so it is not identifiable from this run")
    if notes_pre and not force:
        raise IdentifyError(
            f"{', '.join(str(r.path) for r in recs)}: the run does not excite the inertias: "
            + "; ".join(notes_pre)
            + f" (at least {MIN_INERTIAL_EXCITATION:g}x is needed, else the model's errors set M_bar); "
            + EXCITE_MORE
        )
    notes += [n + " (below the threshold; written with --force)" for n in notes_pre]
    if _leave_out is not None or _leave_block is not None:
        shares = [0.0] * len(recs)  # a jackknife fit: only its estimates are used, not the validation
    ident = _assemble(est, cable, split, prior, prior_base, recs, notes, cutoff, shares, window, disturbances)
    if period is not None and jackknife_periods and _leave_out is None and _leave_block is None and len(recs) == 1:
        jackknife(ident, recs, prior, cutoff, validate, window, period, averaged)
    return ident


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
    (what the plant's model has to explain), not a disturbance's; `raw` (`_fit_columns` of the run
    the average came from) sets the frequency finer than one averaged period can."""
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
                r_raw = _residual(raw, joint, beta[:n_p])
                fine = np.arange(f - 0.75 / span, f + 0.75 / span, 1.0 / (16.0 * float(np.ptp(raw["t"]))))
                f = float(fine[int(np.argmax(_sinusoid_power(raw["t"], r_raw, fine)))])
            # a line of the excitation (or its harmonics), or one already fitted (what a gap in
            # the fitted samples leaves of it leaks into its neighbours)
            harmonic = period is not None and period > 0 and abs(f * period - round(f * period)) < LINE_GUARD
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


def _decimation(dt: float, cutoff: float) -> int:
    """Fit samples are every this many: about four per period of the cut-off."""
    return max(1, int(1.0 / (dt * 4.0 * cutoff)))


def _raw_keep(n: int, dt: float, cutoff: float) -> slice:
    """The decimated samples of a raw run's first `n`, less the filter's transients at both ends."""
    edge = min(round(0.5 / dt), n // 10)
    return slice(edge, n - edge, _decimation(dt, cutoff))


def _fit_columns(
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
    the rotor's bandwidth: `_cable_columns`). Parallel filtering: the columns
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
            bad = ~_rotor_moving(np.gradient(rotor, rec.dt, axis=0), rec.dt)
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


def _residual(cols: dict[str, FloatArray], joint: int, beta: NDArray[np.floating]) -> FloatArray:
    """What fit 1's plant (`beta`) leaves of a joint's torque on `cols` (`_fit_columns`)."""
    return cols["u"][:, joint] - cols["X2" if joint else "X1"] @ beta


def _absolute(
    found: list[Disturbance], coef: FloatArray, raw: list[dict[str, FloatArray] | None], beta: FloatArray
) -> list[Disturbance]:
    """Each disturbance's phasor in its bag's own time. A raw bag's is the fitted sin/cos
    amplitudes. An averaged one's is fitted again on the bag's raw samples (`raw`, None for a
    bag fitted raw) to what the plant (`beta`) leaves there: the average holds the periods'
    disturbances with their phases mixed (nothing of one whose phase turns over the periods)."""
    n_p = len(RIGID_NAMES)
    for dist in found:
        w = 2.0 * math.pi * dist.frequency
        for bag, col in dist.columns:
            cols = raw[bag]
            if cols is None:
                dist.phasors[bag] = complex(coef[col - n_p], coef[col + 1 - n_p])
                continue
            t = cols["t"]
            b = np.linalg.lstsq(
                np.column_stack([np.sin(w * t), np.cos(w * t)]), _residual(cols, dist.joint, beta), rcond=None
            )[0]
            dist.phasors[bag] = complex(b[0], b[1])
    return found


def _in_block(phase: FloatArray, block: int) -> NDArray[np.bool_]:
    """Whether each phase (in [0, 1) of the period) lies in block `block` of JACKKNIFE_BLOCKS."""
    return np.asarray(np.floor(phase * JACKKNIFE_BLOCKS) == block)


def _dropped(n: int, avg: Averaged | None, block: int | None) -> NDArray[np.bool_] | None:
    """The raw samples a jackknife fit leaves out of fit 2: the left-out period, or every
    period's samples in the left-out block of the period (`avg`'s periods; None without)."""
    if avg is None or (avg.left_out is None and block is None):
        return None
    drop = np.zeros(n, dtype=bool)
    if avg.left_out is not None:
        drop[avg.left_out] = True
    if block is not None:
        k = np.arange(n)
        drop |= _in_block(((k - avg.start) % avg.samples) / avg.samples, block)
    return drop


def jackknife(
    ident: Identified,
    recs: list[Recording],
    prior: PlantParams,
    cutoff: float,
    validate: float,
    window: float,
    period: float,
    periods: int,
) -> None:
    """The uncertainty of every estimate, from two jackknifes (se² = (P−1)/P·Σ(θₖ − θ̄)² over
    P leave-one-out fits). Over periods: the fit repeated on the average of all periods but one,
    for each; what varies from period to period (a disturbance that does not repeat, noise, the
    arm wandering) shows in it. Over the period's blocks: the fit repeated without one of
    JACKKNIFE_BLOCKS stretches of the period (in every period), for each; each stretch moves the
    arm through other poses and speeds, so what the model gets wrong there (the friction law,
    the cable's take-up, a centre of mass off the link's axis) moves the estimates, where it
    repeats from period to period and the first jackknife cannot see it. The least-squares
    standard error assumes the model exact and the residuals white, and reads far smaller.
    Each estimate's standard error becomes the largest of the three. `periods`: how many the
    fit averaged (the same `validate` holds the same ones out)."""
    if periods < 3:
        return

    def leave_one_out(**kw: int) -> dict[str, float] | None:
        try:
            sub = fit(recs, prior, cutoff, validate, window, True, period, **kw)  # type: ignore[arg-type]
        except IdentifyError:
            return None
        return {e.name: e.value for e in sub.estimates} | {"m_bar1": sub.m_bar[0], "m_bar2": sub.m_bar[1]}

    spreads: list[dict[str, float]] = []
    over: list[str] = []
    for what, count, key in (("periods", periods, "_leave_out"), ("blocks", JACKKNIFE_BLOCKS, "_leave_block")):
        runs = [r for r in (leave_one_out(**{key: k}) for k in range(count)) if r is not None]
        if len(runs) < 3:
            ident.notes.append(f"jackknife over {what}: only {len(runs)} of {count} leave-one-out fits held")
            continue
        n = len(runs)

        def spread(name: str, runs: list[dict[str, float]] = runs, n: int = n) -> float:
            v = np.array([r[name] for r in runs if name in r and math.isfinite(r[name])])
            return float(math.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2))) if len(v) == n else math.inf

        spreads.append({name: spread(name) for name in [e.name for e in ident.estimates] + ["m_bar1", "m_bar2"]})
        over.append(f"{n} {what}")
    if not spreads:
        return
    ident.notes.append(
        f"standard errors: the largest of least squares and the jackknife over {' and over '.join(over)}"
    )

    def largest(name: str) -> float:
        return max((sp[name] for sp in spreads if math.isfinite(sp[name])), default=math.inf)

    for e in ident.estimates:
        jk = largest(e.name)
        if math.isfinite(jk) and jk > e.se:
            e.se = jk  # (what is written was chosen on the least-squares errors)
    ident.m_bar_se = (largest("m_bar1"), largest("m_bar2"))


def _cable_columns(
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
    τ̂ = u − J θ̈ − D θ̇ − F_c tanh(θ̇/v_c) with fit 1's J, D, F_c (eq. (1); the rotor's 8192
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
    th, q, u = (lowpass(x[:n, joint], fc, dt) for x in (rec.theta, rec.q, rec.u))
    dth = np.gradient(th, dt)
    ddth = np.gradient(dth, dt)
    relv = dth - np.gradient(q, dt)
    tau = u - j_m * ddth - d_m * dth - coulomb * np.tanh(dth / vc)
    size = 2 * max(1, round(CABLE_HOLD / dt)) + 1
    sign = np.sign(tau)
    steady = minimum_filter1d(sign, size) == maximum_filter1d(sign, size)
    moving = _rotor_moving(dth, dt)
    level = np.where(steady & moving, minimum_filter1d(np.abs(tau), size), 0.0)
    if drop is not None:
        level[drop[:n]] = 0.0
    keep = _raw_keep(n, dt, fc)
    C = np.column_stack([tau, relv, ddth, sign])[keep]
    return C, (th - q)[keep], level[keep]


def _band_rms(x: FloatArray, dt: float, lo: float, hi: float) -> float:
    """The RMS of `x` within [lo, hi] Hz (its spectrum's share there, by FFT)."""
    spec = np.fft.rfft(x - np.mean(x))
    f = np.fft.rfftfreq(len(x), dt)
    inside = (f >= lo) & (f <= hi)
    # Parseval: mean(x²) = (2/n²) Σ|X_k|² over the one-sided spectrum (DC and Nyquist aside)
    return float(math.sqrt(2.0 * float(np.sum(np.abs(spec[inside]) ** 2)) / len(x) ** 2))


def _rotor_moving(dth: FloatArray, dt: float) -> NDArray[np.bool_]:
    """Per sample (along axis 0) of a rotor velocity at its bandwidth, sampled every `dt`: no
    slower than STICK_VELOCITY for CABLE_HOLD either side (slower, dry friction may hold it)."""
    from scipy.ndimage import minimum_filter1d

    size = 2 * max(1, round(CABLE_HOLD / dt)) + 1
    return np.asarray(minimum_filter1d(np.abs(dth), size, axis=0) >= STICK_VELOCITY)


def _cable_ladder(
    C: FloatArray, defl: FloatArray, level: FloatArray
) -> tuple[FloatArray, FloatArray, list[float], bool]:
    """Fit 2, θ − q on the tension (C's columns: τ̂, θ̇ − q̇, θ̈, the offsets, sgn τ̂; `level`:
    each sample's tension level, `_cable_columns`), in two steps, on the taut samples (level ≥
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
            b_r, se_r, _, _ = _lstsq(cols, defl[on])
            rungs.append((float(b_r[0]), float(se_r[0])))
    if not rungs:
        return np.full(C.shape[1], math.nan), np.full(C.shape[1], math.inf), [], slack
    comp, comp_se = rungs[len(rungs) // 2]
    comp_se = max(comp_se, max(abs(c - comp) for c, _ in rungs) / 2.0)
    rest, rest_se, _, _ = _lstsq(C[taut, 1:], defl[taut] - comp * C[taut, 0])
    return np.r_[comp, rest], np.r_[comp_se, rest_se], [c for c, _ in rungs], slack


def _assemble(
    est: dict[str, tuple[float, float]],
    cable: dict[str, tuple[float, float]],
    split: list[bool],
    prior: PlantParams,
    prior_base: tuple[float, float, float, float, float],
    recs: list[Recording],
    notes: list[str],
    cutoff: float,
    validate: list[float],
    window: float,
    disturbances: list[Disturbance] | None = None,
) -> Identified:
    units = {
        "j_m": "kg m^2",
        "d_m": "N m s/rad",
        "coulomb": "N m",
        "a": "kg m^2",
        "d": "kg m^2",
        "g1": "N m",
        "g2": "N m",
        "k_s": "N m/rad",
        "k_d": "N m s/rad",
        "slack": "rad",
    }
    estimates: list[Estimate] = []

    def add(name: str, v: float, s: float, positive: bool = True) -> Estimate:
        e = Estimate(name, float(v), float(s), units[name if name in units else name[:-1]])
        e.identifiable = math.isfinite(v) and (v > 0 if positive else v >= 0) and e.rse <= NOT_IDENTIFIABLE_RSE
        if not e.identifiable:
            e.note = "not identifiable" + ("" if math.isfinite(v) and v > 0 else " (non-physical estimate)")
        estimates.append(e)
        return e

    fitted = {n: add(n, *est[n]) for n in RIGID_NAMES}
    for n, (v, s) in cable.items():
        if not n.startswith("offset"):
            fitted[n] = add(n, v, s)
    # The effective inertias: a sum whose parts may not be told apart.
    a_t = fitted["a"].value + fitted["j_m1"].value
    d_t = fitted["d"].value + fitted["j_m2"].value
    pair_ok = [math.isfinite(a_t) and a_t > 0, math.isfinite(d_t) and d_t > 0]
    if not all(pair_ok):
        raise IdentifyError(f"{recs[0].path}: the fitted inertias are not positive; the run does not excite the arm")

    def pick(name: str, prior_v: float) -> float:
        e = fitted.get(name)
        return e.value if e is not None and e.identifiable else prior_v

    # J and the link inertia: where the split is not identified, the prior's J and the rest to the link.
    j1 = pick("j_m1", prior.j_m[0])
    j2 = pick("j_m2", prior.j_m[1])
    for i, (name, link) in enumerate((("j_m1", "a"), ("j_m2", "d"))):
        if split[i] and fitted[name].identifiable and fitted[link].identifiable:
            continue
        for n in (name, link):
            fitted[n].identifiable = False
            fitted[n].note = "not identifiable apart (only J + M_ii is)"
        notes.append(f"joint {i + 1}: motor and link inertia are not told apart; their sum is (the prior's J kept)")
        if i == 0:
            j1 = min(prior.j_m[0], 0.5 * a_t)
        else:
            j2 = min(prior.j_m[1], 0.5 * d_t)
    a_v, d_v = a_t - j1, d_t - j2
    g1 = pick("g1", prior_base[3])
    g2 = pick("g2", prior_base[4])
    try:
        physical = _physical(prior, a_v, d_v, g1, g2)
    except IdentifyError as exc:
        raise IdentifyError(f"{', '.join(str(r.path) for r in recs)}: {exc}") from None
    ks = (pick("k_s1", prior.k_s[0]), pick("k_s2", prior.k_s[1]))
    kd = (pick("k_d1", prior.k_d[0]), pick("k_d2", prior.k_d[1]))
    slack = tuple(max(0.0, pick(f"slack{i + 1}", prior.slack[i])) for i in range(2))
    params = prior.with_(
        **physical,
        j_m=(j1, j2),
        d_m=(pick("d_m1", prior.d_m[0]), pick("d_m2", prior.d_m[1])),
        coulomb=(pick("coulomb1", prior.coulomb[0]), pick("coulomb2", prior.coulomb[1])),
        k_s=ks,
        k_d=kd,
        slack=slack,
        payload=0.0,
    )
    ident = Identified(params, estimates, effective_inertia(params), notes=notes, disturbances=disturbances or [])
    ident.samples = sum(len(r.q) for r in recs)
    ident.bags = [str(r.path) for r in recs]
    if any(v > 0 for v in validate):
        offsets = [
            (cable.get(f"offset1.{k}", (0.0, 0.0))[0], cable.get(f"offset2.{k}", (0.0, 0.0))[0])
            for k in range(len(recs))
        ]
        ident.vaf, ident.nrmse, ident.validation = validation(
            params, recs, validate, window, cutoff, offsets, ident.disturbances
        )
    return ident


def _physical(prior: PlantParams, a: float, d: float, g1: float, g2: float) -> dict[str, float]:
    """Masses, centres of mass and inertias that give the base parameters (a, b = g₂l₁/g, d, g₁,
    g₂) with the prior's link lengths; the centres of mass move inwards where the prior's would
    need a negative inertia. The dynamics depend on the base parameters only."""
    g, l1 = prior.g, prior.l1
    if not (g2 > 0 and d > 0 and g1 > 0 and a > d):
        raise IdentifyError(
            f"the fitted inertia and gravity terms are not physical (a = {a:.3g}, d = {d:.3g}, g1 = {g1:.3g}, "
            f"g2 = {g2:.3g}); {EXCITE_MORE}"
        )
    s2 = g2 / g  # m₂·l_c2
    # m₂ enters a and g₁ through l₁: the prior's l_c2 where that leaves room for link 1.
    m2 = min(s2 / prior.lc2, 0.9 * g1 / (g * l1), 0.9 * (a - d) / l1**2)
    lc2 = s2 / m2
    if lc2 > min(prior.l2, 0.95 * d / s2):
        raise IdentifyError(
            f"the fitted link-2 terms are not physical for l1 = {l1:g} m, l2 = {prior.l2:g} m of the prior "
            f"(d = {d:.3g}, g2 = {g2:.3g}, g1 = {g1:.3g}); {EXCITE_MORE}"
        )
    i2 = d - s2 * lc2
    s1 = g1 / g - m2 * l1  # m₁·l_c1
    rest = a - d - m2 * l1**2  # I₁ + m₁·l_c1²
    lc1 = min(prior.lc1, 0.95 * rest / s1)
    m1 = s1 / lc1
    i1 = rest - s1 * lc1
    return {"m1": m1, "m2": m2, "lc1": lc1, "lc2": lc2, "i1": i1, "i2": i2}


# --- validation ------------------------------------------------------------------------------


def validation(
    params: PlantParams,
    recs: list[Recording],
    share: float | list[float],
    window: float,
    cutoff: float,
    offsets: list[tuple[float, float]],
    disturbances: list[Disturbance] | None = None,
) -> tuple[tuple[float, float], tuple[float, float], list[tuple[FloatArray, FloatArray, FloatArray]]]:
    """Simulate `params` from the measured state every `window` s of each bag's held-out end
    (`share` of it, one for all or one per bag) with the recorded torques and the `disturbances`
    fit 1 found (continued into the held-out time); VAF [%] and NRMSE [% of the range] per
    joint of the angle y."""
    ys, yhats, traces = [], [], []
    shares = share if isinstance(share, list) else [share] * len(recs)
    for bag, (rec, off, share) in enumerate(zip(recs, offsets, shares, strict=True)):
        n = len(rec.q)
        start = round(n * (1.0 - share))
        tau_ext = np.zeros((n, 2))
        for dist in disturbances or []:
            if bag in dist.phasors:
                w = 2.0 * math.pi * dist.frequency
                tau_ext[:, dist.joint] += np.imag(dist.phasors[bag] * np.exp(1j * w * np.arange(n) * rec.dt))
        fl = filtered(rec, cutoff, slice(0, n))
        plant = Plant(params)
        n_sub = plant.substeps(rec.dt)
        per = max(2, round(window / rec.dt))
        u_sim = rec.u if rec.u_held is None else rec.u_held
        y_all, yh_all = [], []
        for k0 in range(start, n - 1, per):
            k1 = min(k0 + per, n)
            q0 = fl.q[k0]
            if fl.th is not None and fl.dth is not None:
                th0 = [fl.th[k0, 0] - off[0], fl.th[k0, 1] - off[1]]
                dth0 = list(fl.dth[k0])
            else:
                plant.reset(q0, fl.dq[k0], rec.u[k0])
                th0, dth0 = plant.x[4:6], plant.x[6:8]
            plant.x = [float(q0[0]), float(q0[1]), float(fl.dq[k0, 0]), float(fl.dq[k0, 1]), *th0, *dth0]
            sim = np.empty((k1 - k0, 2))
            for k in range(k0, k1):
                sim[k - k0] = plant.x[0:2] if rec.theta is not None else plant.x[4:6]
                plant.step(u_sim[k], tau_ext[k], rec.dt, n_sub)
                if not all(math.isfinite(v) for v in plant.x):
                    sim[k - k0 :] = np.nan
                    break
            y_all.append(rec.q[k0:k1])
            yh_all.append(sim)
        y, yh = np.vstack(y_all), np.vstack(yh_all)
        ys.append(y)
        yhats.append(yh)
        traces.append((np.arange(start, start + len(y)) * rec.dt, y, yh))
    y, yh = np.vstack(ys), np.vstack(yhats)
    err = y - yh
    vaf = tuple(float(100.0 * (1.0 - np.nanvar(err[:, j]) / np.var(y[:, j]))) for j in range(2))
    span = np.ptp(y, axis=0)
    nrmse = tuple(float(100.0 * np.sqrt(np.nanmean(err[:, j] ** 2)) / span[j]) for j in range(2))
    return vaf, nrmse, traces  # type: ignore[return-value]


# --- checks on the data ----------------------------------------------------------------------


def check_excitation(rec: Recording, torque_limit: float, resolution: float) -> None:
    span = np.ptp(rec.q, axis=0)
    if np.any(span < 20 * resolution):
        raise IdentifyError(
            f"{rec.path}: no excitation: the joints move {np.degrees(span).round(3).tolist()} deg "
            f"(at least 20 encoder steps, {math.degrees(20 * resolution):.2f} deg, are needed)"
        )
    saturated = np.mean(np.abs(rec.u) >= torque_limit * 0.999, axis=0)
    if np.any(saturated > 0.5):
        raise IdentifyError(
            f"{rec.path}: the torque is at the limit {torque_limit:g} N m most of the time "
            f"({(100 * saturated).round(0).tolist()} % of samples); the fit needs the torque the rig produced"
        )


# --- output ----------------------------------------------------------------------------------


def _fmt(e: Estimate) -> tuple[str, str, str]:
    if not e.identifiable:
        return e.name, "not identifiable", e.unit
    return e.name, f"{e.value:.4g} ± {e.se:.2g}", e.unit


def render(ident: Identified, fmt: str) -> str:
    if fmt == "json":
        return json.dumps(as_json(ident), indent=2, allow_nan=False)
    rows = [_fmt(e) for e in ident.estimates]
    rows += [(f"m_bar{i + 1}", f"{ident.m_bar[i]:.4g}", "kg m^2") for i in range(2)]
    rows += [(f"vaf{i + 1}", f"{ident.vaf[i]:.1f}", "%") for i in range(2)]
    rows += [(f"nrmse{i + 1}", f"{ident.nrmse[i]:.2f}", "%") for i in range(2)]
    if fmt == "markdown":
        lines = ["| parameter | estimate (± standard error) | unit |", "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    else:
        lines = [f"{'parameter':<10} {'estimate (± standard error)':<28} unit", "-" * 48]
        lines += [f"{a:<10} {b:<28} {c}" for a, b, c in rows]
    lines += [f"note: {n}" for n in ident.notes]
    return "\n".join(lines)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def as_json(ident: Identified) -> dict[str, Any]:
    return {
        "estimates": {
            e.name: {"value": _finite(e.value), "se": _finite(e.se), "unit": e.unit, "identifiable": e.identifiable}
            for e in ident.estimates
        },
        "m_bar": list(ident.m_bar),
        "m_bar_se": [_finite(v) for v in ident.m_bar_se],
        "vaf_pct": [_finite(v) for v in ident.vaf],
        "nrmse_pct": [_finite(v) for v in ident.nrmse],
        "notes": ident.notes,
        "disturbances": [
            {
                "joint": d.joint + 1,
                "frequency_hz": d.frequency,
                # in the bag's own time where known (the whole amplitude), else as the fit saw it
                "amplitude_nm": abs(d.phasors[0]) if 0 in d.phasors else d.amplitude,
                "share_of_residual": d.share,
            }
            for d in ident.disturbances
        ],
        "bags": ident.bags,
        "plant": {k: (list(v) if isinstance(v, tuple) else v) for k, v in ident.params.as_dict().items()},
    }


def plant_yaml(ident: Identified, settings: str) -> str:
    """The plant file: loads in cdam-sim --plant, plant_sim_node plant_file:= and cdam-tune --plant."""
    by = {e.name: e for e in ident.estimates}

    def comment(*names: str) -> str:
        parts = []
        for n in names:
            e = by.get(n)
            if e is None:
                parts.append(f"{n}: prior")
            elif e.identifiable:
                parts.append(f"{n} = {e.value:.4g} ± {e.se:.2g}")
            elif e.note.startswith("not identifiable apart"):
                parts.append(f"{n}: only the sum J + M_ii is identified; split with the prior's J")
            else:
                parts.append(f"{n}: not identifiable, the prior's {n} used")
        return "  # " + "; ".join(parts)

    p = ident.params
    lines = [
        "# Plant identified by cdam-identify (cdam_control/model.py, eqs (1)-(2)); SI units, joint side.",
        f"# From: {', '.join(ident.bags)} ({ident.samples} samples; {settings})",
        f"# Held-out fit: VAF {ident.vaf[0]:.1f} % / {ident.vaf[1]:.1f} %, "
        f"NRMSE {ident.nrmse[0]:.2f} % / {ident.nrmse[1]:.2f} % (joint 1 / 2).",
        f"# Effective inertias M_bar = J + M_ii(pose): {ident.m_bar[0]:.5g}, {ident.m_bar[1]:.5g} kg m^2 "
        "(the controllers' m_bar).",
        "# Link lengths, g and coulomb_velocity are the prior's; masses, centres of mass and inertias",
        "# reproduce the identified base parameters (a, b = g2 l1/g, d, g1, g2).",
        *[f"# note: {n}" for n in ident.notes],
        f"l1: {p.l1!r}",
        f"l2: {p.l2!r}",
        f"m1: {p.m1:.6g}" + comment("g1"),
        f"m2: {p.m2:.6g}" + comment("g2"),
        f"lc1: {p.lc1:.6g}",
        f"lc2: {p.lc2:.6g}",
        f"i1: {p.i1:.6g}" + comment("a"),
        f"i2: {p.i2:.6g}" + comment("d"),
        f"g: {p.g!r}",
        f"k_s: [{p.k_s[0]:.6g}, {p.k_s[1]:.6g}]" + comment("k_s1", "k_s2"),
        f"k_d: [{p.k_d[0]:.6g}, {p.k_d[1]:.6g}]" + comment("k_d1", "k_d2"),
        f"j_m: [{p.j_m[0]:.6g}, {p.j_m[1]:.6g}]" + comment("j_m1", "j_m2"),
        f"d_m: [{p.d_m[0]:.6g}, {p.d_m[1]:.6g}]" + comment("d_m1", "d_m2"),
        f"coulomb: [{p.coulomb[0]:.6g}, {p.coulomb[1]:.6g}]" + comment("coulomb1", "coulomb2"),
        f"coulomb_velocity: {p.coulomb_velocity!r}",
        f"slack: [{p.slack[0]:.6g}, {p.slack[1]:.6g}]" + comment("slack1", "slack2"),
        "payload: 0.0  # any payload carried during the run is part of m2, lc2, i2",
    ]
    return "\n".join(lines) + "\n"


def plot(ident: Identified, recs: list[Recording], out: Path, cutoff: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import coherence, csd, welch

    out.mkdir(parents=True, exist_ok=True)
    written = []
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for t, y, yh in ident.validation[:1]:
        for j in range(2):
            axes[j].plot(t, np.degrees(y[:, j]), lw=0.8, label="measured")
            axes[j].plot(t, np.degrees(yh[:, j]), lw=0.8, ls="--", label="identified plant, recorded torques")
            axes[j].set_ylabel(f"q{j + 1} [deg]")
            axes[j].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"held-out validation: VAF {ident.vaf[0]:.1f} % / {ident.vaf[1]:.1f} %")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "validation.png", dpi=120)
    plt.close(fig)
    written.append(out / "validation.png")
    rec = recs[0]
    if rec.theta is not None:
        fs = 1.0 / rec.dt
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
        for j in range(2):
            defl = rec.theta[:, j] - rec.q[:, j]
            f, puu = welch(rec.u[:, j], fs=fs, nperseg=4096)
            _, pud = csd(rec.u[:, j], defl, fs=fs, nperseg=4096)
            _, coh = coherence(rec.u[:, j], defl, fs=fs, nperseg=4096)
            axes[0, j].loglog(f[1:], np.abs(pud[1:] / puu[1:]), lw=0.8)
            axes[0, j].loglog(f[1:], np.full(len(f) - 1, 1.0 / ident.params.k_s[j]), ls="--", label="1/K_s")
            axes[0, j].set_title(f"joint {j + 1}: torque -> cable deflection (closed loop)", fontsize=9)
            axes[0, j].set_ylabel("|H| [rad/(N m)]")
            axes[0, j].legend(fontsize=8)
            axes[1, j].semilogx(f[1:], coh[1:], lw=0.8)
            axes[1, j].set_ylabel("coherence")
            axes[1, j].set_xlabel("f [Hz]")
            axes[1, j].set_ylim(0, 1.05)
        fig.suptitle(
            "u -> theta - q from the run: in closed loop the controller feeds the encoder steps back, "
            "so read |H| where the coherence is high and below the cable mode",
            fontsize=8,
        )
        fig.tight_layout()
        fig.savefig(out / "cable_frequency_response.png", dpi=120)
        plt.close(fig)
        written.append(out / "cable_frequency_response.png")
    return written


# --- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cdam-identify",
        description="Identify the plant of model.py (inertias, friction, gravity, cable) from recorded bags "
        "(joint_states, motor_states, torque_command) and write a plant file.",
    )
    ap.add_argument("bags", nargs="+", help="rosbag2 directories")
    ap.add_argument("--out", required=True, help="plant file to write (must not exist)")
    ap.add_argument("--prior", default="plant.yaml", help="plant whose lengths and unidentified values are kept")
    ap.add_argument("--joints", default="joint1,joint2", help="the two joint names, comma-separated")
    ap.add_argument(
        "--angle",
        choices=ANGLES,
        default="joint",
        help="joint: joint encoders in joint_states; motor: a rig without them (default %(default)s)",
    )
    ap.add_argument(
        "--joint-offsets",
        default=None,
        help="with --angle motor: the joint angles at start-up [rad], 'q1,q2' (else joint_states is used)",
    )
    ap.add_argument("--cutoff", type=float, default=15.0, help="low-pass cutoff [Hz] (default %(default)s)")
    ap.add_argument("--validate", type=float, default=0.3, help="held-out share of each bag (default %(default)s)")
    ap.add_argument(
        "--window",
        type=float,
        default=0.5,
        help="validation: simulate from the measured state every ... s (%(default)s)",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help=f"write the plant even when the run's inertial excitation is below {MIN_INERTIAL_EXCITATION:g}x the "
        f"residual or the held-out VAF below {MIN_VAF:g} %% (the file says so)",
    )
    ap.add_argument(
        "--period",
        type=float,
        default=None,
        help="the excitation's period [s] (excitation_node's `period`): fit the average of the periods the torque "
        "repeats over, which takes out disturbances and noise that do not repeat with it",
    )
    ap.add_argument("--torque-limit", type=float, default=1.8, help="the run's torque limit [N m]")
    ap.add_argument("--encoder-resolution", type=float, default=math.radians(0.044), help="[rad]")
    ap.add_argument("--format", choices=FORMATS, default="text")
    ap.add_argument("--plot", default=None, help="directory for validation and frequency-response plots")
    return ap


def run_cli(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    if len(joints) != 2:
        raise UsageError(f"--joints: give two joint names, got '{args.joints}'")
    if not (math.isfinite(args.window) and args.window >= MIN_WINDOW):
        raise UsageError(f"--window: at least {MIN_WINDOW:g} s of simulation per validation window, got {args.window}")
    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise UsageError(f"--cutoff: a positive frequency in Hz, got {args.cutoff}")
    if args.period is not None and not (math.isfinite(args.period) and args.period > 0):
        raise UsageError(f"--period: the excitation's period in seconds (> 0), got {args.period}")
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"--out: {out} exists (a plant file is never overwritten)")
    prior_path, data = load_yaml(args.prior)
    prior = PlantParams.from_mapping(data, source=str(prior_path))
    offsets = None
    if args.joint_offsets is not None:
        try:
            offsets = tuple(float(v) for v in args.joint_offsets.split(","))
        except ValueError:
            offsets = ()
        if len(offsets) != 2 or not all(math.isfinite(v) for v in offsets) or args.angle != "motor":
            raise UsageError(
                f"--joint-offsets: two angles [rad] 'q1,q2', with --angle motor; got '{args.joint_offsets}'"
            )
    recs = []
    for b in args.bags:
        rec = load_recording(b, joints, args.angle, offsets)  # type: ignore[arg-type]
        if args.cutoff >= 0.25 / rec.dt:
            raise UsageError(f"--cutoff: {args.cutoff} Hz must be below a quarter of the sample rate")
        check_excitation(rec, args.torque_limit, args.encoder_resolution)
        recs.append(rec)
    ident = fit(recs, prior, args.cutoff, args.validate, args.window, args.force, args.period)
    poor = [f"joint {i + 1}: {v:.1f} %" for i, v in enumerate(ident.vaf) if not v >= MIN_VAF]
    if poor and args.validate > 0:
        if not args.force:
            raise IdentifyError(
                f"{', '.join(ident.bags)}: the identified plant does not reproduce the held-out data (VAF "
                f"{', '.join(poor)}; at least {MIN_VAF:g} % is needed); no plant file written. {EXCITE_MORE}; "
                "or --force to write it anyway"
            )
        ident.notes.append(f"held-out VAF below {MIN_VAF:g} % ({', '.join(poor)}): written with --force")
    settings = f"cutoff {args.cutoff:g} Hz, angle from {args.angle}, last {args.validate:g} of each bag held out"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(plant_yaml(ident, settings))
    PlantParams.from_yaml(out)  # what was written loads
    print(render(ident, args.format))
    if args.plot:
        for p in plot(ident, recs, Path(args.plot), args.cutoff):
            print(f"wrote {p}", file=sys.stderr)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_main("cdam-identify", run_cli, argv, (UsageError, IdentifyError, ConfigError))


if __name__ == "__main__":
    sys.exit(main())
