"""An excitation that needs no tuned controller (bring-up): an open-loop torque multisine about
the rest pose, ramped up from zero, inside an envelope of excursion and velocity that stops it.
ROS-free; `excitation_node` is its shell.

The torque is u(t) = G(q_rest) + r(t)·m(t): G the prior plant's gravity at the rest pose (zero for
the hanging pose of a balanced arm), m a multisine of torques (the `trajectories.Multisine`
construction: Schroeder phases, joint 1 on the even and joint 2 on the odd harmonics of
1/period within `band`), plus a small multisine over the cable modes (`high_torque` in
`high_band`, never levelled), and r a linear ramp from 0 to 1 over `ramp` seconds. A whole number of
periods is played, then zero. The envelope is checked on every joint state: a joint further than
`excursion` from the rest pose, or faster than `max_velocity`, ends the run with zero torque and
the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cdam_control.filters import filtered_rate, lowpass_coefficient
from cdam_control.model import Plant, PlantParams
from cdam_control.rig import Rig

if TYPE_CHECKING:
    from cdam_control.runs import Run
from cdam_control.trajectories import Multisine

Pair = tuple[float, float]
GUARD_CUT = 0.7  # what the guard leaves of every amplitude
# A level reached and then cut by the guard while its periods play is levelled again for at most
# RELEVEL_PERIODS periods, at most MAX_RELEVELS times; one more cut ends the run.
RELEVEL_PERIODS = 3
MAX_RELEVELS = 2


# The longest excitation planned [s]: the check before moving simulates all of it.
MAX_DURATION = 3600.0
# The high band's top [Hz]: cdam-identify's cable fit low-passes at 100 Hz.
MAX_HIGH_BAND = 100.0


class ExcitationError(ValueError):
    """An excitation refused before anything moves; the message says why."""


@dataclass(frozen=True)
class TorqueExcitation:
    """An open-loop torque excitation about the rest pose: the torque that holds it, a multisine of
    `torque` peak per joint over `band`, repeated `periods` times of `period` seconds."""

    rest: Pair  # link angles at rest [rad]
    torque: Pair  # peak multisine torque per joint [N m]
    band: Pair = (0.5, 4.0)  # [Hz]
    period: float = 10.0  # [s]
    periods: int = 6
    ramp: float = 5.0  # [s]
    hold: Pair = (0.0, 0.0)  # G(q_rest) [N m]
    # A second, small multisine over the cable modes (soft cables: 20-45 Hz), never levelled: it
    # barely moves the link, but the rotor encoder sees the cable deflect, which is what the cable
    # damping is identified from (docs/identification.md).
    high_torque: Pair = (0.0, 0.0)  # peak [N m]
    high_band: Pair = (15.0, 60.0)  # [Hz]

    def __post_init__(self) -> None:
        if not (isinstance(self.periods, int) and self.periods >= 1):
            raise ExcitationError(f"periods: a whole number >= 1, got {self.periods!r}")
        if not self.periods * self.period <= MAX_DURATION:
            raise ExcitationError(
                f"periods x period: at most {MAX_DURATION:g} s of excitation, got {self.periods} x {self.period:g} s"
            )
        if not (math.isfinite(self.ramp) and 0.0 <= self.ramp):
            raise ExcitationError(f"ramp: seconds >= 0, got {self.ramp!r}")
        if not all(math.isfinite(v) and v >= 0.0 for v in self.torque):
            raise ExcitationError(f"torque: two peak torques >= 0 [N m], got {list(self.torque)}")
        try:
            sines = Multisine(offset=(0.0, 0.0), amplitude=self.torque, band=self.band, period=self.period)
        except ValueError as exc:
            raise ExcitationError(str(exc)) from None
        object.__setattr__(self, "_sines", sines)
        # per joint: angular frequencies, phases, scale (computed once: 1 kHz callers)
        object.__setattr__(self, "_terms", [sines.terms(0), sines.terms(1)])
        high = None
        if any(self.high_torque):
            if not all(math.isfinite(v) and v >= 0.0 for v in self.high_torque):
                raise ExcitationError(f"high_torque: two peak torques >= 0 [N m], got {list(self.high_torque)}")
            lo, hi = self.high_band
            if not (self.band[1] < lo < hi <= MAX_HIGH_BAND):
                raise ExcitationError(
                    f"high_band: [low, high] Hz above the band's {self.band[1]:g} Hz and at most {MAX_HIGH_BAND:g} Hz "
                    f"(what cdam-identify's cable fit sees), got {list(self.high_band)}"
                )
            try:
                high = Multisine(offset=(0.0, 0.0), amplitude=self.high_torque, band=self.high_band, period=self.period)
            except ValueError as exc:
                raise ExcitationError(f"high_band: {exc}") from None
        object.__setattr__(self, "_high", high)
        object.__setattr__(self, "_high_terms", None if high is None else [high.terms(0), high.terms(1)])

    @property
    def duration(self) -> float:
        """The seconds the periods play (the ramp and the levelling not counted)."""
        return self.periods * self.period

    def torque_at(self, t: np.ndarray) -> np.ndarray:
        """(n, 2) torques at times `t` [s] from the start; zero after the last period."""
        t = np.asarray(t, dtype=float)
        m = self._sines.sample(t)[0]  # type: ignore[attr-defined]
        if self._high is not None:  # type: ignore[attr-defined]
            m = m + self._high.sample(t)[0]  # type: ignore[attr-defined]
        r = np.clip(t / self.ramp, 0.0, 1.0) if self.ramp > 0 else np.ones_like(t)
        u = np.asarray(self.hold) + r[..., None] * m
        u[(t < 0) | (t >= self.duration)] = 0.0
        return u

    def at(self, t: float) -> Pair:
        """u(t) for one instant (the node's tick; the same sums as `torque_at`)."""
        if not 0.0 <= t < self.duration:
            return 0.0, 0.0
        m, c = self.shape(t), self.cable_shape(t)
        return self.hold[0] + m[0] + c[0], self.hold[1] + m[1] + c[1]

    def shape(self, t: float) -> Pair:
        """The ramped multisine r(t)·m(t) at t ≥ 0, without the hold, periodic past the ramp."""
        return self._ramped(t, self._terms)  # type: ignore[attr-defined]

    def cable_shape(self, t: float) -> Pair:
        """The ramped high-band multisine at t ≥ 0 (zero without `high_torque`); not levelled."""
        terms = self._high_terms  # type: ignore[attr-defined]
        return (0.0, 0.0) if terms is None else self._ramped(t, terms)

    def _ramped(self, t: float, terms: list[Any]) -> Pair:
        r = min(t / self.ramp, 1.0) if self.ramp > 0 else 1.0
        m = []
        for j in range(2):
            w, phase, a = terms[j]
            m.append(r * a * float(np.sin(t * w + phase).sum()))
        return m[0], m[1]


@dataclass(frozen=True)
class Envelope:
    """Where an excitation may take the arm: `excursion` [rad] either side of `rest` per joint and
    `max_velocity` [rad/s]; `check` says what left it."""

    rest: Pair
    excursion: Pair  # [rad] from the rest pose, per joint
    max_velocity: float  # [rad/s]

    def check(self, q: Pair, dq: Pair) -> str:
        """'' inside, else why not."""
        for j in range(2):
            off = q[j] - self.rest[j]
            if not abs(off) <= self.excursion[j]:
                return (
                    f"joint {j + 1} at {math.degrees(off):+.1f} deg from the rest pose "
                    f"(excursion {math.degrees(self.excursion[j]):.1f} deg)"
                )
            if not abs(dq[j]) <= self.max_velocity:
                return f"joint {j + 1} moving at {dq[j]:.2f} rad/s (max_velocity {self.max_velocity:g} rad/s)"
        return ""


def hold_torque(prior: PlantParams, rest: Pair) -> Pair:
    """The torque that holds `rest` against the prior's gravity, per joint [N m]."""
    g = Plant(prior).gravity(rest[0], rest[1])
    return float(g[0]), float(g[1])


def check_before_moving(
    exc: TorqueExcitation, env: Envelope, prior: PlantParams, torque_limit: Pair, h: float = 1e-3
) -> None:
    """Refuse what the torque limit or the prior plant says the rig cannot take: a peak torque
    above the limit, or an open-loop response of the prior that leaves the envelope (simulated
    over the whole run)."""
    t = np.arange(0.0, exc.duration, h)
    u = exc.torque_at(t)
    peak = np.abs(u).max(axis=0)
    for j in range(2):
        if peak[j] > torque_limit[j]:
            raise ExcitationError(
                f"joint {j + 1} would need {peak[j]:.2f} N m (torque_limit {torque_limit[j]:g} N m): lower the torque"
            )
    plant = Plant(prior)
    plant.reset(exc.rest)
    n = plant.substeps(h)
    for k in range(len(t)):
        x = plant.step(u[k], (0.0, 0.0), h, n)
        why = env.check((x[0], x[1]), (x[2], x[3]))
        if why:
            raise ExcitationError(
                f"the prior plant leaves the envelope at t = {t[k]:.2f} s: {why}; lower the torque or the ramp, "
                "or widen the envelope if the rig allows"
            )


class Watch:
    """The envelope on a stream of joint states: velocity from a low-passed difference (the
    encoder steps would make a raw one read ~0.8 rad/s of noise), then `Envelope.check`."""

    def __init__(self, envelope: Envelope, cutoff_hz: float = 20.0) -> None:
        self.envelope = envelope
        self.cutoff_hz = cutoff_hz
        self._last: tuple[float, Pair] | None = None
        self.dq = [0.0, 0.0]

    def update(self, t: float, q: Pair) -> str:
        """Take the joint angles `q` at `t` [s]: '' while inside the envelope, else what left it."""
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            lam = lowpass_coefficient(self.cutoff_hz, dt)
            for j in range(2):
                self.dq[j] = filtered_rate(self.dq[j], q[j], self._last[1][j], lam, dt)
        self._last = (t, q)
        return self.envelope.check(q, (self.dq[0], self.dq[1]))


MAX_LEVELLING_PERIODS = 100


@dataclass(frozen=True)
class Levelling:
    """Amplitude levelling: after each period a joint short of its target excursion from the
    rest pose gets its multisine scaled up by target / (the period's largest excursion), by at
    most `step`× and never past `torque_limit`, until every joint has reached its target less
    `tolerance` (or `periods` periods have passed); then the excitation's own periods are played
    at that level. Levelling never scales a joint down (its excursion also follows the other
    joint's motion); a joint past `overshoot` × its target cuts every amplitude at once
    (`Player._guard`), which also catches dry friction letting go. An arm held by friction, or
    heavier than the prior, gets the torque it needs."""

    target: Pair  # [rad] largest excursion from the rest pose per period, per joint
    torque_limit: Pair
    periods: int = 8
    tolerance: float = 0.25
    step: float = 1.4
    overshoot: float = 2.0  # × target: cut the amplitudes at once

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) and v > 0.0 for v in self.target):
            raise ExcitationError(f"target_excursion: two angles > 0 [rad], got {list(self.target)}")
        if not (isinstance(self.periods, int) and 1 <= self.periods <= MAX_LEVELLING_PERIODS):
            raise ExcitationError(
                f"levelling_periods: a whole number >= 1 and <= {MAX_LEVELLING_PERIODS}, got {self.periods!r}"
            )

    def check_envelope(self, envelope: Envelope) -> None:
        """A target the envelope lets the arm reach: `overshoot` × target inside the excursion
        (the levelling cuts there), else the levelling could only end by leaving the envelope."""
        for j in range(2):
            if self.overshoot * self.target[j] > envelope.excursion[j]:
                raise ExcitationError(
                    f"target_excursion: joint {j + 1}'s {self.target[j]:g} rad x {self.overshoot:g} (where levelling "
                    f"cuts) is beyond its excursion {envelope.excursion[j]:g} rad; lower the target or widen the "
                    "envelope"
                )


class Player:
    """What the excitation does on each joint state, for excitation_node and the offline run
    (`play`): the envelope first, then the torque of the instant; zero once it has ended, and
    `ended` says how (0: every period played, 1: the envelope was left) and why. With a
    `Levelling`, the amplitudes are levelled first (`scale`, per joint)."""

    def __init__(self, excitation: TorqueExcitation, watch: Watch, levelling: Levelling | None = None) -> None:
        self.excitation = excitation
        self.watch = watch
        self.levelling = levelling
        self.ended: tuple[int, str] | None = None
        self.scale = [1.0, 1.0]
        self.levelled: float | None = None if levelling else 0.0  # when the level was reached [s]
        self.level_note = ""
        self._period = 0
        self._peak = [0.0, 0.0]
        self._levelling_periods = 0
        self._guarded = -1
        self.halved = 0  # times the guard cut the amplitudes
        self.relevelled = 0  # times a level reached was cut while its periods played
        self.log: list[str] = []  # what the levelling did, period by period (excitation_node logs it)
        # per joint, the lowest scale at which it went past `overshoot` × its target: later raises
        # stay below it (an arm whose friction lets go moves 4× as far for 1.3× the torque)
        self.ceiling = [math.inf, math.inf]

    @property
    def end(self) -> float:
        """When the excitation ends [s] (not known while levelling: infinity)."""
        e = self.excitation
        return math.inf if self.levelled is None else self.levelled + e.periods * e.period

    @property
    def longest(self) -> float:
        """The longest the plan can take [s]: every levelling period, every levelling again a
        cut may start (each after up to all of the periods), then the periods; past it the run
        has gone wrong (excitation_node stops it)."""
        e, lv = self.excitation, self.levelling
        periods = e.periods + 1
        if lv is not None:
            periods += lv.periods + MAX_RELEVELS * (e.periods + RELEVEL_PERIODS + 1)
        return periods * e.period + e.ramp

    def limit(self, j: int) -> float:
        """How far joint `j` may move from rest [rad] before the guard cuts every level: twice
        its target while levelling; once a level is reached (it held a whole period), halfway
        from there to the envelope's edge, so that the scatter of a stick-slip arm from period
        to period does not cut a level that held."""
        lv = self.levelling
        assert lv is not None
        cut = lv.overshoot * lv.target[j]
        return cut if self.levelled is None else 0.5 * (cut + self.watch.envelope.excursion[j])

    def on_state(self, t: float, q: Pair) -> Pair:
        """The torque for the joint angles `q` at `t` [s]: the excitation, levelled and guarded;
        zero once it has ended (`ended` says why)."""
        if self.ended is not None:
            return 0.0, 0.0
        why = self.watch.update(t, q)
        if why:
            self.ended = (1, f"outside the envelope: {why}")
            return 0.0, 0.0
        if self.levelling is not None:
            self._guard(t, q)
            if self.ended is not None:
                return 0.0, 0.0
            if self.levelled is None:
                self._level(t, q)
        if t >= self.end:
            e = self.excitation
            peaks = [round(s * a, 4) for s, a in zip(self.scale, e.torque, strict=True)]
            self.ended = (0, f"{e.periods} periods played at {peaks} N m peak{self.level_note}")
            return 0.0, 0.0
        m, c = self.excitation.shape(t), self.excitation.cable_shape(t)
        h = self.excitation.hold
        return h[0] + self.scale[0] * m[0] + c[0], h[1] + self.scale[1] * m[1] + c[1]

    def _guard(self, t: float, q: Pair) -> None:
        """A joint past `overshoot` × its target cuts every amplitude to GUARD_CUT at once (once a period),
        before the envelope has to stop the run: a rig whose friction lets go, or a resonance
        the other joint drives; a level reached is levelled again."""
        lv, e = self.levelling, self.excitation
        assert lv is not None
        p = int(t // e.period)
        if p == self._guarded:
            return
        past = [abs(q[j] - e.rest[j]) > self.limit(j) for j in range(2)]
        if any(past):
            j = past.index(True)
            self.log.append(
                f"joint {j + 1} at {math.degrees(abs(q[j] - e.rest[j])):.1f} deg, past "
                f"{math.degrees(self.limit(j)):.1f}, at {t:.1f} s: every level cut to {GUARD_CUT:g}"
            )
            self.ceiling = [min(c, s) if hit else c for c, s, hit in zip(self.ceiling, self.scale, past, strict=True)]
            self.scale = [GUARD_CUT * s for s in self.scale]
            self._guarded = p
            self.halved += 1
            if self.levelled is not None:
                if self.relevelled >= MAX_RELEVELS:
                    self.ended = (
                        1,
                        f"the level does not hold: cut while its periods played {self.relevelled + 1} times "
                        f"(joint {j + 1} past {math.degrees(self.limit(j)):.1f} deg)",
                    )
                    return
                self.relevelled += 1
                self.levelled = None
                self._period = p
                self._peak = [0.0, 0.0]
                self._levelling_periods = lv.periods - RELEVEL_PERIODS

    def _level(self, t: float, q: Pair) -> None:
        lv, e = self.levelling, self.excitation
        assert lv is not None
        p = int(t // e.period)
        if p > self._period:
            self._period = p
            self._levelling_periods += 1
            if self._guarded == p - 1:
                self._peak = [0.0, 0.0]  # the period was halved part-way: its peak says nothing
                return
            ratio = [lv.target[j] / max(self._peak[j], 1e-9) for j in range(2)]
            reached = all(r <= 1.0 + lv.tolerance for r in ratio)
            self.log.append(
                f"period {p}: {math.degrees(self._peak[0]):.1f} / {math.degrees(self._peak[1]):.1f} deg at levels "
                f"x{self.scale[0]:.2f} / x{self.scale[1]:.2f}"
            )
            if reached or self._levelling_periods >= lv.periods:
                self.levelled = p * e.period
                got = ", ".join(f"{math.degrees(x):.1f}" for x in self._peak)
                want = ", ".join(f"{math.degrees(x):.1f}" for x in lv.target)
                how = "levelled" if reached else "not levelled"
                self.level_note = f" ({how} in {self._levelling_periods} periods: {got} deg, target {want})"
                return
            for j in range(2):
                s = self.scale[j] * min(max(ratio[j], 1.0), lv.step)
                if s > self.scale[j] and math.isfinite(self.ceiling[j]):
                    # below a scale that overshot: halfway there (geometrically), never onto it
                    s = min(s, math.sqrt(self.scale[j] * self.ceiling[j]))
                room = (lv.torque_limit[j] - abs(e.hold[j]) - e.high_torque[j]) / max(e.torque[j], 1e-12)
                self.scale[j] = min(s, room)
            self._peak = [0.0, 0.0]
        for j in range(2):
            self._peak[j] = max(self._peak[j], abs(q[j] - e.rest[j]))


@dataclass
class Played:
    """An excitation run on a simulated rig, sampled at the joint states (rig.Rig's periods)."""

    t: np.ndarray  # (n,) [s]
    x: np.ndarray  # (n, 8) the plant's state at each period's start
    y: np.ndarray  # (n, 2) the encoders' reading
    u: np.ndarray  # (n, 2) the torque commanded on it
    applied: np.ndarray  # (n, 2) what the motors produced over the period
    ended: tuple[int, str]

    def as_run(self) -> Run:
        """The run as cdam-sim records one (`sim.write_bag` writes its bag): no reference, no
        controller signals."""
        from cdam_control.controllers import SIGNALS
        from cdam_control.runs import Run

        n = len(self.t)
        zeros = np.zeros((n, 2))
        signals = np.zeros((n, len(SIGNALS), 2))
        return Run(
            "bringup",
            "excitation",
            self.t,
            self.x[:, :2],
            self.y,
            zeros,
            zeros,
            zeros,
            self.u,
            self.applied,
            signals,
            self.x[:, 4:],
            0.0,
        )


def play(player: Player, rig: Rig, h: float) -> Played:
    """The excitation of `player` on `rig` (one command per period, as the node on the rig does
    it: the command of a state acts from that period on), until it ends."""
    n = math.ceil(player.longest / h) + 2
    x: list[list[float]] = []
    y: list[list[float]] = []
    u: list[Pair] = []
    ua: list[list[float]] = []
    for k in range(n):
        meas = rig.measured()
        cmd = player.on_state(k * h, (meas[0], meas[1]))
        x.append(list(rig.plant.x))
        y.append(meas)
        u.append(cmd)
        ua.append(rig.step([cmd[0], cmd[1]]))
        if player.ended is not None:
            break
    assert player.ended is not None

    def a(rows: list[Any]) -> np.ndarray:
        return np.array(rows, dtype=float)

    return Played(np.arange(len(x)) * h, a(x), a(y), a(u), a(ua), player.ended)
