"""Joint reference trajectories: sine, cycloidal (back and forth), step, multisine (excitation).

Each reference is a frozen dataclass whose `sample(t)` returns (q_r, q̇_r, q̈_r) at the times t
(a number or an array), each of shape t.shape + (2,). Times are seconds from the start. A
trajectory as a controller receives it, and the motion checks, are `joint_trajectory`'s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cdam_control.joint_trajectory import MAX_TRAJECTORY_POINTS, TrajectoryError, check_motion

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]
Sample = tuple[FloatArray, FloatArray, FloatArray]


class Reference(Protocol):
    """A reference trajectory: `sample(t)` gives (q_r, q̇_r, q̈_r) at the times `t` [s]."""

    def sample(self, t: ArrayLike) -> Sample:
        """(q_r, q̇_r, q̈_r) at the times `t` [s], each of shape t.shape + (2,)."""


def _pair(name: str, v: Pair, positive: bool = False, nonnegative: bool = False) -> None:
    """Refuse anything but two finite numbers (> 0 if `positive`, >= 0 if `nonnegative`)."""
    ok = (
        isinstance(v, tuple)
        and len(v) == 2
        and all(
            isinstance(x, (int, float))
            and math.isfinite(x)
            and (x > 0 if positive else True)
            and (x >= 0 if nonnegative else True)
            for x in v
        )
    )
    if not ok:
        bound = " > 0" if positive else " >= 0" if nonnegative else ""
        raise ValueError(f"{name}: expected two finite numbers{bound}, got {v!r}")


@dataclass(frozen=True)
class Sine:
    """q_r = offset + amplitude·sin(2πt/period)."""

    offset: Pair
    amplitude: Pair
    period: Pair

    def __post_init__(self) -> None:
        _pair("offset", self.offset)
        _pair("amplitude", self.amplitude)
        _pair("period", self.period, positive=True)

    def sample(self, t: ArrayLike) -> Sample:
        """(q_r, q̇_r, q̈_r) at the times `t` [s]."""
        t = np.asarray(t, dtype=float)[..., None]
        w = 2.0 * math.pi / np.array(self.period)
        a = np.array(self.amplitude)
        ph = w * t
        return np.array(self.offset) + a * np.sin(ph), a * w * np.cos(ph), -a * w * w * np.sin(ph)


@dataclass(frozen=True)
class Cycloidal:
    """Cycloidal moves of `delta` in `period` seconds each (docs/design.md §5):

        q = q₀ + Δq(τ/T − sin(2πτ/T)/2π),  q̇ = Δq/T·(1 − cos(2πτ/T)),  q̈ = 2πΔq/T²·sin(2πτ/T)

    With `back_and_forth`, even moves go q₀ → q₀ + Δq and odd moves come back, so the reference
    is periodic with zero velocity and acceleration at every reversal; otherwise it holds q₀ + Δq
    after the first move.
    """

    start: Pair
    delta: Pair
    period: float
    back_and_forth: bool = True

    def __post_init__(self) -> None:
        _pair("start", self.start)
        _pair("delta", self.delta)
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period: expected a number > 0, got {self.period!r}")

    def sample(self, t: ArrayLike) -> Sample:
        """(q_r, q̇_r, q̈_r) at the times `t` [s]."""
        t = np.asarray(t, dtype=float)
        T = float(self.period)
        if self.back_and_forth:
            m = np.floor(np.maximum(t, 0.0) / T)
            tau = np.clip(t - m * T, 0.0, T)
            sign = np.where(m % 2 == 0, 1.0, -1.0)[..., None]
            base = np.where(m % 2 == 0, 0.0, 1.0)[..., None]
        else:
            tau = np.clip(t, 0.0, T)
            sign = np.ones((*t.shape, 1))
            base = np.zeros((*t.shape, 1))
        x = (tau / T)[..., None]
        ph = 2.0 * math.pi * x
        d = np.array(self.delta)
        q = np.array(self.start) + d * (base + sign * (x - np.sin(ph) / (2.0 * math.pi)))
        dq = sign * d / T * (1.0 - np.cos(ph))
        ddq = sign * 2.0 * math.pi * d / T**2 * np.sin(ph)
        return q, dq, ddq


@dataclass(frozen=True)
class Held:
    """`reference` started `hold` seconds late: its first point held until then (a rig's start:
    at rest at the first pose for a while before the move)."""

    reference: Reference
    hold: float

    def __post_init__(self) -> None:
        if not (isinstance(self.hold, (int, float)) and math.isfinite(self.hold) and self.hold >= 0):
            raise ValueError(f"hold: expected a number of seconds >= 0, got {self.hold!r}")

    def sample(self, t: ArrayLike) -> Sample:
        """The start pose, still, until `hold` [s], then the wrapped reference delayed by it."""
        t = np.asarray(t, dtype=float)
        q, dq, ddq = self.reference.sample(np.maximum(t - self.hold, 0.0))
        waiting = (t < self.hold)[..., None]
        return q, np.where(waiting, 0.0, dq), np.where(waiting, 0.0, ddq)


@dataclass(frozen=True)
class Step:
    """q_r = start, then start + delta from t_step on (velocity and acceleration zero)."""

    start: Pair
    delta: Pair
    t_step: float = 0.5

    def __post_init__(self) -> None:
        _pair("start", self.start)
        _pair("delta", self.delta)

    def sample(self, t: ArrayLike) -> Sample:
        """(q_r, q̇_r, q̈_r) at the times `t` [s]: the start, then start + delta from `t_step`."""
        t = np.asarray(t, dtype=float)[..., None]
        q = np.array(self.start) + np.array(self.delta) * (t >= self.t_step)
        z = np.zeros_like(q)
        return q, z, z.copy()


@dataclass(frozen=True)
class Multisine:
    """An excitation for identification: on each joint, equal-amplitude sines at the harmonics
    of 1/period within `band` [Hz], with Schroeder phases φ_k = −πk(k−1)/K (a low crest factor),
    scaled so that the joint moves at most ±amplitude about `offset`. Joint 1 takes the even
    harmonics and joint 2 the odd ones, so the two inputs are uncorrelated over a period.
    Periodic in `period`, with exact velocity and acceleration."""

    offset: Pair
    amplitude: Pair
    band: Pair = (0.2, 2.0)
    period: float = 10.0
    # s over which the sines fade in (quintic smootherstep): from rest at `offset`, as an arm at
    # rest can follow; the periods after it repeat (what cdam-identify --period averages)
    fade_in: float = 0.0

    def __post_init__(self) -> None:
        _pair("offset", self.offset)
        _pair("amplitude", self.amplitude, nonnegative=True)  # a bound on the motion, not a signed gain
        if not (isinstance(self.fade_in, (int, float)) and math.isfinite(self.fade_in) and self.fade_in >= 0):
            raise ValueError(f"fade_in: expected a number >= 0 [s], got {self.fade_in!r}")
        _pair("band", self.band, positive=True)
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period: expected a number > 0, got {self.period!r}")
        lo, hi = self.band
        if not lo < hi:
            raise ValueError(f"band: expected low < high [Hz], got {self.band!r}")
        if any(len(h) == 0 for h in self.harmonics()):
            raise ValueError(f"band: {self.band!r} Hz holds no harmonic of 1/period = {1 / self.period:g} Hz per joint")

    def harmonics(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The harmonics of 1/period in the band: (even ones, odd ones), one set per joint."""
        lo, hi = self.band
        k = np.arange(max(1, math.ceil(lo * self.period)), math.floor(hi * self.period) + 1)
        return k[k % 2 == 0], k[k % 2 == 1]

    def terms(self, joint: int) -> tuple[FloatArray, FloatArray, float]:
        """One joint's sines: angular frequencies, Schroeder phases and the common amplitude."""
        k = self.harmonics()[joint]
        n = len(k)
        phase = -math.pi * np.arange(1, n + 1) * np.arange(n) / n
        w: FloatArray = 2.0 * math.pi * k.astype(np.float64) / self.period
        grid = np.linspace(0.0, self.period, 20 * int(k.max()) + 1)
        peak = float(np.abs(np.sin(np.outer(grid, w) + phase).sum(axis=1)).max())
        return w, phase, self.amplitude[joint] / peak

    def sample(self, t: ArrayLike) -> Sample:
        """(q_r, q̇_r, q̈_r) at the times `t` [s], faded in and out."""
        t = np.asarray(t, dtype=float)
        out = [np.zeros((*t.shape, 2)) for _ in range(3)]
        r, dr, ddr = self._fade(t)
        for j in range(2):
            w, phase, a = self.terms(j)
            ph = t[..., None] * w + phase
            s = a * np.sin(ph).sum(axis=-1)
            ds = a * (w * np.cos(ph)).sum(axis=-1)
            dds = -a * (w * w * np.sin(ph)).sum(axis=-1)
            out[0][..., j] = self.offset[j] + r * s
            out[1][..., j] = dr * s + r * ds
            out[2][..., j] = ddr * s + 2.0 * dr * ds + r * dds
        return out[0], out[1], out[2]

    def _fade(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """r = 10x³ − 15x⁴ + 6x⁵ of x = t/fade_in in [0, 1], with its derivatives (0 at both ends)."""
        if self.fade_in <= 0:
            one = np.ones(t.shape)
            return one, np.zeros(t.shape), np.zeros(t.shape)
        x = np.clip(t / self.fade_in, 0.0, 1.0)
        inside = (t > 0) & (t < self.fade_in)
        r = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
        dr = np.where(inside, 30.0 * x * x * (1.0 - x) ** 2 / self.fade_in, 0.0)
        ddr = np.where(inside, 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / self.fade_in**2, 0.0)
        return r, dr, ddr


def sample_reference(ref: Reference, duration: float, spacing: float) -> tuple[FloatArray, Sample]:
    """Points of `ref` every `spacing` seconds over [0, duration], for a JointTrajectory."""
    n = max(2, math.floor(duration / spacing + 1e-9) + 1)
    t = np.arange(n, dtype=np.float64) * spacing
    return t, ref.sample(t)


# What reference_node publishes, by name.
REFERENCE_KINDS = ("cycloidal", "sine", "step", "multisine")


def build_reference(
    kind: str,
    start: tuple[float, float],
    amplitude: tuple[float, float],
    period: float,
    band: tuple[float, float] = (0.2, 2.0),
) -> Reference:
    """A reference of one of REFERENCE_KINDS: `start`/`amplitude` are the move's start and size
    (cycloidal, step) or the offset and amplitude (sine, multisine)."""
    if kind == "multisine":  # faded in over its first period: it starts at rest at `start`
        return Multisine(offset=start, amplitude=amplitude, band=band, period=period, fade_in=period)
    if kind == "sine":
        return Sine(offset=start, amplitude=amplitude, period=(period, period))
    if kind == "cycloidal":
        return Cycloidal(start=start, delta=amplitude, period=period)
    if kind == "step":
        return Step(start=start, delta=amplitude, t_step=period / 2.0)
    raise ValueError(f"reference: '{kind}' is not one of {', '.join(REFERENCE_KINDS)}")


def reference_points(
    ref: Reference,
    repetitions: int,
    period: float,
    spacing: float,
    rigid_torque: Callable[[FloatArray, FloatArray, FloatArray], FloatArray],
    lower: Sequence[float],
    upper: Sequence[float],
    torque_limit: Sequence[float],
) -> tuple[FloatArray, Sample]:
    """The points of `repetitions` periods of `ref` every `spacing` s, refused (ValueError,
    saying why) before anything moves: too many for one message, outside the joint range, or
    needing more torque than the limit on the plant model (`rigid_torque(q, dq, ddq)`)."""
    points = repetitions * period / spacing
    if points > MAX_TRAJECTORY_POINTS:
        raise ValueError(
            f"repetitions x period / spacing = {points:.3g} points; at most {MAX_TRAJECTORY_POINTS:,} in one "
            "trajectory (fewer repetitions, or a coarser spacing)"
        )
    t, (q, dq, ddq) = sample_reference(ref, repetitions * period, spacing)
    try:
        check_motion(t, q, rigid_torque(q, dq, ddq), lower, upper, torque_limit)
    except TrajectoryError as exc:
        raise ValueError(f"reference refused: {exc}") from None
    return t, (q, dq, ddq)
