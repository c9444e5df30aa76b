"""The controller's supervisor, ROS-free: everything between a joint state and a torque besides
the law itself. controller_node is its shell (messages in, commands out, parameters, logs).

- joint states: refused when malformed (length mismatch, duplicate or missing joints,
  non-finite), stamped in the future (beyond `max_lead_ns`), not after the previous one, or
  faster than the rate (a token bucket over stamp time, bursts of TICK_BURST); zero torque when
  stale (older than `state_timeout`) or when none came for `state_timeout` (the watchdog);
- the reference: hold the first measured position until a trajectory is taken; a prepared
  trajectory starts at a tick only if it begins where the reference in force is
  (`max_reference_jump`);
- the law: a fresh start from the measured state after any zero; after a short loss of its
  input (stale or missing states, up to `resume_window`) the fresh start takes the law's own
  estimates from before it (velocity, lumped disturbance), so that a feedback gap of a few
  periods does not make the observer learn the arm's gravity again from zero; a change of
  controller or gains blends from the old law to the new over `blend_ticks`, the new one
  warm-started from the old one's estimates; a non-finite output gives zero and a restart;
- the guard (`guard.py`): an arm out of its range, too far from its reference or too fast trips
  it before the law runs: zero torque, latched until `restart_from_arm` (a deliberate reset).

Times are integer nanoseconds; every decision is a `Command` the caller publishes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from cdam_common.timing import LoopStats
from cdam_control.controllers import Controller, make_controller
from cdam_control.guard import describe_trip, filtered_velocity, guard_check, new_state
from cdam_control.joint_trajectory import JointTrajectorySampler, TrajectoryError
from cdam_control.kicks import Kicks
from cdam_control.params import ControllerConfig

FloatArray = NDArray[np.float64]
TICK_BURST = 3.0  # ticks a run of closely stamped joint_states may have before the rate bound
# How long the join of a trajectory already under way may take [s], tried in turn (the shortest
# its rate limits allow): reference_node's own lead time, then longer for a faraway hold.
JOIN_TIMES = (1.0, 2.0, 4.0, 8.0)
# A trajectory taken more than this after its start [s] was delivered or taken late (a controller
# started after it, a stall), and where that puts it away from the reference it is joined; one
# taken sooner that starts away from the reference asks for a jump, and is refused.
LATE = 0.25
COUNTERS = (
    "ticks",
    "zero_torque",
    "saturated",
    "rejected_joint_states",
    "rejected_trajectories",
    "joined_trajectories",
    "non_finite_output",
    "stale",
    "future_joint_states",
    "too_frequent_joint_states",
    "switches",
    "refused_switches",
    "refused_parameter_requests",
    "clock_jumps",
    "rejected_motor_states",
    "stale_motor_states",
    "guard_trips",
    "second_publisher",
    "resumed",
)


def law_changes(old: ControllerConfig, new: ControllerConfig) -> bool:
    """Does running `new` replace the law of `old` (another controller, its gains, the limit)?"""
    return (
        new.controller != old.controller
        or new.torque_limit != old.torque_limit
        or new.params_for(new.controller) != old.params_for(old.controller)
    )


@dataclass
class Command:
    """One torque command: the law's (with the reference it tracked) or zero (with why)."""

    stamp: int
    u: FloatArray
    q_r: FloatArray | None = None
    dq_r: FloatArray | None = None
    ddq_r: FloatArray | None = None
    reason: str = ""  # non-empty: zero torque, and why

    @property
    def zero(self) -> bool:
        """The command is zero torque (`reason` says why)."""
        return bool(self.reason)


@dataclass
class _Switch:
    old: Controller
    ticks_total: int
    ticks_done: int = 0


def build(cfg: ControllerConfig) -> Controller:
    """The active controller of `cfg`, built from its gains."""
    return make_controller(cfg.controller, cfg.params_for(cfg.controller), cfg.h, cfg.torque_limit)


@dataclass
class Supervisor:
    """What stands between the law and the wire, free of ROS: it checks each joint state and
    reference, holds or follows the reference in force, runs the law under the guard, and turns
    every doubt into zero torque with the reason (docs/safety.md)."""

    cfg: ControllerConfig
    max_lead_ns: int = 50_000_000
    max_reference_jump: float = 0.05
    # A zero for lost input no longer than this [s] restarts the law from its own estimates (0: never)
    resume_window: float = 0.1
    # (kind, text): kind "rejected" and "zero" are errors, "zero_info", "warning", "info"
    log: Callable[[str, str], None] = lambda kind, text: None
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    fault: str = "waiting for joint_states"

    law: Controller | None = None  # the controller to supervise (default: built from cfg)

    def __post_init__(self) -> None:
        self.ctrl = self.law if self.law is not None else build(self.cfg)
        self.stats = LoopStats(self.cfg.h)
        self.switch: _Switch | None = None
        self.pending: tuple[ControllerConfig, int] | None = None
        self.need_reset = True
        self.traj: JointTrajectorySampler | None = None
        self.traj_start = 0
        self.traj_key: tuple[int, int] = (0, 0)
        self.ready_key: tuple[int, int] = (0, 0)
        self.traj_ready: tuple[JointTrajectorySampler, int, tuple[int, int]] | None = None
        self.hold: FloatArray | None = None
        self.last_ref = np.zeros(2)
        self.last_state: tuple[int, list[float]] | None = None
        # (stamp, θ, θ̇ or None where the message had no velocities)
        self.last_motor: tuple[int, list[float], list[float] | None] | None = None
        self.last_valid_clock: int | None = None
        self.last_stamp: int | None = None
        self.last_arrival = 0  # the clock when the last state was taken
        self.tokens = TICK_BURST
        self.bucket_stamp = 0  # the last stamp the rate bound counted
        self.tripped = ""  # why the guard tripped; "" while it holds
        self._gc = self.cfg.guard.constants
        self._gs = new_state()
        self._gy = np.zeros(2)
        self._guard_stamp = 0
        self._restarted = False  # this tick starts the law afresh (after a zero)
        self._law_stamp: int | None = None  # the stamp of the law's last torque
        # (stamp of the law's last torque, q̂̇, N̂) when a loss of input zeroed a running law
        self._resume: tuple[int, list[float], list[float]] | None = None
        self._resumed_after: float | None = None  # [s] at zero before a warm restart, told at its first torque
        self.kicks = Kicks(self.cfg.kick)

    @property
    def joints(self) -> tuple[str, ...]:
        """The joint names, in the law's order."""
        return self.cfg.joints

    # --- configuration ----------------------------------------------------------------------
    def request(self, cfg: ControllerConfig, blend_ticks: int) -> None:
        """Run `cfg`. What is no law (the state timeout, the gains of a controller not running)
        holds at once, so that a change is in force even while no state is valid; a new law
        takes over at the next tick (blending over `blend_ticks`), which needs a measured state."""
        base = self.pending[0] if self.pending is not None else self.cfg
        if law_changes(base, cfg):
            self.cfg = replace(self.cfg, state_timeout=cfg.state_timeout, guard=cfg.guard, kick=cfg.kick)
            self.pending = (cfg, blend_ticks)
        elif self.pending is not None:
            self.pending = (cfg, self.pending[1])
            self.cfg = replace(self.cfg, state_timeout=cfg.state_timeout, guard=cfg.guard, kick=cfg.kick)
        else:
            self.cfg = cfg
        self._gc = cfg.guard.constants
        if cfg.kick != self.kicks.params:
            self.kicks = Kicks(cfg.kick)

    def _apply_pending(self, q: list[float]) -> None:
        assert self.pending is not None
        (new, blend), old = self.pending, self.cfg
        self.pending = None
        self.cfg = new
        if not law_changes(old, new):
            return
        self.counts["switches"] += 1
        ctrl = build(new)
        ctrl.reset(q, *self.ctrl.estimates())
        if not self.need_reset and blend > 0:
            self.switch = _Switch(self.ctrl, blend)
        self.ctrl = ctrl
        self.log("info", f"now running {new.controller} (blend over {blend} ticks)")

    # --- joint states -----------------------------------------------------------------------
    def parse_state(
        self, names: Sequence[str], positions: Sequence[float], what: tuple[str, str] = ("position", "positions")
    ) -> list[float] | str:
        """The positions (or the array `what` names, singular and plural) in `joints` order, or
        why they are refused."""
        if len(positions) != len(names):
            return f"{len(names)} names but {len(positions)} {what[1]}"
        if len(set(names)) != len(names):
            return f"duplicate joint names {names}"
        missing = [j for j in self.joints if j not in names]
        if missing:
            return f"joint(s) {missing} missing"
        q = [float(positions[names.index(j)]) for j in self.joints]
        if not all(math.isfinite(v) for v in q):  # per tick: cheaper than numpy for two values
            return f"non-finite {what[0]} {q}"
        return q

    def on_motor_state(
        self, stamp: int, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float] = ()
    ) -> None:
        """A motor_states message (driver_node: θ through the transmission, joint units, and the
        C610's rotor speed θ̇): kept for the laws that read the motor-side angle. A malformed one
        (positions, or velocities where it has any) is refused and counted; one without
        velocities gives θ as it is, not carried to the joint state's stamp."""
        parsed = self.parse_state(names, positions)
        if isinstance(parsed, str):
            self.reject("rejected_motor_states", f"motor_states refused: {parsed}")
            return
        rate = self.parse_state(names, velocities, ("velocity", "velocities")) if len(velocities) else None
        if isinstance(rate, str):
            self.reject("rejected_motor_states", f"motor_states refused: {rate}")
            return
        self.last_motor = (stamp, parsed, rate)

    def motor_angle(self, stamp: int) -> list[float] | None:
        """θ for a joint state stamped `stamp`: the latest motor_states within state_timeout of it,
        carried forward to that stamp with its velocity, θ + θ̇·(stamp − its stamp). The C610s
        and the joint encoders are sampled apart, so the latest θ is of the same period on some
        ticks and of the one before on others; the composite's θ̇ (a difference over the period)
        would read each such step as a whole period's motion, a torque step of K_v·θ̇. A θ
        stamped after the joint state is taken as it is: two sources' stamps a fraction of a
        period apart tell their clocks apart more than their samples (a driver stamps when its
        cycle reads the frame, not when the C610 sent it)."""
        m = self.last_motor
        if m is None or abs(stamp - m[0]) * 1e-9 > self.cfg.state_timeout:
            return None
        theta, rate = m[1], m[2]
        if rate is None or stamp <= m[0]:
            return theta
        dt = (stamp - m[0]) * 1e-9
        return [theta[0] + rate[0] * dt, theta[1] + rate[1] * dt]

    def clock_jumped(self, now: int) -> None:
        """The clock stepped back (or its source changed): stamps and silence are measured afresh."""
        self.counts["clock_jumps"] += 1
        self.last_stamp = None
        self.tokens = TICK_BURST
        self.bucket_stamp = 0
        if self.last_valid_clock is not None:
            self.last_valid_clock = now
        self.log("warning", "clock jumped: joint_states ordering restarted")

    def reject(self, counter: str, text: str) -> None:
        """Count a refused input under `counter` and log why."""
        self.counts[counter] += 1
        self.log("rejected", text)

    def undecodable(self, now: int, reason: str) -> Command:
        """A joint_states message that could not be read at all: refused, zero torque."""
        self.reject("rejected_joint_states", f"joint_states refused: {reason}")
        return self.zero(now, f"invalid joint_states: {reason}")

    def on_joint_state(
        self, stamp: int, names: Sequence[str], positions: Sequence[float], now: int, tick: bool = True
    ) -> Command | None:
        """A joint state at `now` (clock) stamped `stamp`: a command to publish, or None (dropped,
        or kept for the timer when `tick` is false)."""
        parsed = self.parse_state(names, positions)
        if isinstance(parsed, str):
            self.reject("rejected_joint_states", f"joint_states refused: {parsed}")
            # Stamped with the clock: a refused message's stamp is not evidence of anything.
            return self.zero(now, f"invalid joint_states: {parsed}")
        lead = stamp - now
        if lead > self.max_lead_ns:
            # Refused before the ordering check sees it: a stamp from the future must not make
            # every correctly stamped message after it look "older than the previous one".
            self.counts["future_joint_states"] += 1
            self.reject(
                "rejected_joint_states",
                f"joint_states refused: stamp {lead * 1e-9:.3f} s ahead of the clock (max_stamp_lead "
                f"{self.max_lead_ns * 1e-9:g} s)",
            )
            return None
        if self.last_stamp is not None and self.last_stamp - now > self.max_lead_ns:
            self.clock_jumped(now)  # the previous stamp is now in the future: the clock went back
        if self.last_stamp is not None:
            # After a state stamped ahead of the clock (within max_lead_ns), the ones after it
            # are ordered by arrival until the clock passes it: one early stamp must not refuse
            # the correctly stamped states after it for as long as it leads (past the watchdog).
            floor = self.last_arrival if self.last_stamp > now else self.last_stamp
            if stamp <= floor or stamp == self.last_stamp:
                self.reject("rejected_joint_states", "joint_states refused: stamp not after the previous one")
                return None
            # A token bucket over stamp time: a tick per nominal period on average, a burst of a
            # few for jitter (a late encoder read followed by an on-time one is normal); a flood
            # would run the law, whose h is nominal, many times faster than it is tuned for.
            since = max(0, stamp - max(self.last_stamp, self.bucket_stamp))
            self.tokens = min(TICK_BURST, self.tokens + since / (self.cfg.h * 1e9))
        self.bucket_stamp = stamp
        if self.tokens < 1.0:
            self.counts["too_frequent_joint_states"] += 1
            return None
        self.tokens -= 1.0
        self.last_stamp = stamp
        self.last_arrival = now
        age = (now - stamp) * 1e-9
        if age > self.cfg.state_timeout:
            self.counts["stale"] += 1
            return self.zero(stamp, f"stale joint_states ({1e3 * age:.1f} ms old)")
        self.last_state = (stamp, parsed)
        self.last_valid_clock = now
        return self.tick(stamp, parsed, now) if tick else None

    def on_timer(self, now: int) -> Command | None:
        """A tick of the fixed-rate trigger: the law on the latest valid state."""
        if self.last_state is None or self.last_valid_clock is None:
            return None
        if (now - self.last_valid_clock) * 1e-9 > self.cfg.state_timeout:
            return None  # the watchdog zeroes
        # Stamped, and its reference sampled, at the joint state it uses, as every command is
        # (docs/design.md §2): cdam-analyze pairs it with that state, the driver and any other
        # reader see how old the data are. The tick's own time goes to the period statistics.
        return self.tick(self.last_state[0], self.last_state[1], now)

    def on_watchdog(self, now: int) -> Command | None:
        """At `now` [ns]: zero torque when no valid joint state came within `state_timeout`, else
        None (also None before the first one)."""
        if self.last_valid_clock is None:
            return None  # nothing received yet: nothing was ever commanded
        if self.last_valid_clock - now > self.max_lead_ns:
            self.clock_jumped(now)  # clock stepped back: count the silence from now, not never
        silent = (now - self.last_valid_clock) * 1e-9
        if silent > self.cfg.state_timeout:
            return self.zero(now, f"no valid joint_states for {1e3 * silent:.0f} ms")
        return None

    # --- the reference ----------------------------------------------------------------------
    def known_trajectory(self, stamp: int, n: int) -> bool:
        """The trajectory is the one followed or ready (a republished copy)."""
        return bool(stamp) and (stamp, n) in (self.traj_key, self.ready_key)

    def offer(self, traj: JointTrajectorySampler, start: int, key: tuple[int, int]) -> None:
        """A prepared trajectory, taken over by the next tick (from any thread)."""
        self.ready_key = key
        self.traj_ready = (traj, start, key)

    def _take_trajectory(self, stamp: int, current: FloatArray) -> None:
        """At a tick: start the prepared trajectory, unless it begins away from the reference now
        in force (a stale or future stamp, another start pose): a jump in the reference is a
        step in the torque."""
        ready, self.traj_ready = self.traj_ready, None
        if ready is None:
            return
        traj, start, key = ready
        try:
            traj = traj.starting_from(current)
        except TrajectoryError as exc:
            self.ready_key = (0, 0)
            self.reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        t_in = (stamp - start) * 1e-9
        q0 = traj.sample(t_in)[0]
        jump = float(np.max(np.abs(q0 - current)))
        limit = float(self.max_reference_jump)
        resting = self.traj is None or (stamp - self.traj_start) * 1e-9 >= self.traj.duration
        if jump > limit and resting and t_in > LATE:
            # Late, not a jump asked for: its start is past by more than delivery takes (a
            # controller started after it or restarted by its activation, a stall in the lead-in,
            # which then runs from a hold the restart has moved). Joined from the hold without a
            # jump, and followed in its own time from there.
            joined = self._join(traj, current, t_in, f"reference_trajectory started {t_in:.3g} s before this tick")
            if joined is not None:
                traj, jump = joined, 0.0
        if jump > limit:
            self.ready_key = (0, 0)
            self.reject(
                "rejected_trajectories",
                f"reference_trajectory refused, keeping the current one: at this tick it is {jump:.4g} rad "
                f"away from the reference in force (max_reference_jump {limit:g} rad); stamp it now (or 0) and "
                "start it where the reference is",
            )
            return
        self.traj, self.traj_start, self.traj_key = traj, start, key

    def _join(
        self, traj: JointTrajectorySampler, current: FloatArray, t_in: float, why: str
    ) -> JointTrajectorySampler | None:
        """`traj`, `t_in` s under way, joined from rest at `current` over the first of
        JOIN_TIMES its rate limits allow; None when none does. `why` starts the log line."""
        for duration in JOIN_TIMES:
            try:
                joined = traj.joining(current, t_in, duration)
            except TrajectoryError:
                continue
            self.counts["joined_trajectories"] += 1
            self.log(
                "warning", f"{why}: joined from {np.round(current, 3).tolist()} over {duration:g} s, then followed"
            )
            return joined
        return None

    def _rejoin(self, stamp: int, q: FloatArray) -> None:
        """The law restarts (after a zero) with a trajectory in force: where the arm is now away
        from it (it fell, swung or was pushed while the torque was zero, or the law waited for its
        inputs while the trajectory's time ran), the trajectory is joined again from the arm, or,
        where no join keeps its rate limits, dropped for a hold where the arm is."""
        assert self.traj is not None
        t_in = (stamp - self.traj_start) * 1e-9
        off = float(np.max(np.abs(self.traj.sample(t_in)[0] - q)))
        if off <= float(self.max_reference_jump):
            return
        joined = self._join(self.traj, q, t_in, f"the law restarts {off:.3g} rad from the trajectory in force")
        if joined is not None:
            self.traj = joined
            return
        self.log("warning", f"the law restarts {off:.3g} rad from the trajectory in force, beyond a join: held")
        self.traj = None
        self.traj_key = (0, 0)
        self.hold = q.copy()

    def restart_from_arm(self) -> None:
        """A deliberate restart (activation, `~/reset`): the guard cleared, the trajectory in
        force dropped and the reference held where the arm is at the next tick; a trajectory
        offered again must then start there (`max_reference_jump`)."""
        self.tripped = ""
        self._gs = new_state()
        self.need_reset = True
        self.hold = None
        self.traj = None
        self.traj_ready = None
        self.traj_key = self.ready_key = (0, 0)
        self._resume = None

    def reference(self, stamp: int, q: list[float]) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(q_r, q̇_r, q̈_r) at `stamp` [ns]: the trajectory in force, or a hold where the arm is
        (at the start, and after a zero with no trajectory to rejoin)."""
        if self.hold is None or (self._restarted and self.traj is None):
            # After a zero the arm may have moved (fallen, been pushed): hold it where it is
            # rather than step the torque towards where it was.
            self.hold = np.array(q)
        elif self._restarted and self.traj_ready is None and not self.tripped:  # (a trip ends in a reset)
            self._rejoin(stamp, np.array(q))
        if self.traj_ready is not None:
            self._take_trajectory(stamp, self.last_ref if self.traj is not None else self.hold)
        if self.traj is not None:
            return self.traj.sample((stamp - self.traj_start) * 1e-9)
        z = np.zeros(2)
        return self.hold.copy(), z, z.copy()

    # --- the tick ---------------------------------------------------------------------------
    def tick(self, stamp: int, q: list[float], now: int) -> Command:
        """The law on a valid state, tracking the reference in force (hold or trajectory)."""
        self.stats.tick(now * 1e-9)
        self._start_tick(stamp, q)
        q_r, dq_r, ddq_r = self.reference(stamp, q)
        self.last_ref = q_r
        return self._law(stamp, q, q_r, dq_r, ddq_r, self.motor_angle(stamp))

    def track(
        self,
        stamp: int,
        q: list[float],
        q_r: FloatArray,
        dq_r: FloatArray,
        ddq_r: FloatArray,
        theta: list[float] | None = None,
    ) -> Command:
        """The law on a valid state with the reference given (cdam-sim: the scenario's), and the
        motor-side angles where the law reads them."""
        self._start_tick(stamp, q)
        self.last_ref = q_r
        return self._law(stamp, q, q_r, dq_r, ddq_r, theta)

    def _start_tick(self, stamp: int, q: list[float]) -> None:
        """A requested configuration takes over; after a zero the law starts afresh at q, from
        its own estimates where the zero was a short loss of input."""
        self.counts["ticks"] += 1
        if self.pending is not None:
            self._apply_pending(q)
        self._restarted = self.need_reset
        if self.need_reset:
            resume, self._resume = self._resume, None
            gap = (stamp - resume[0]) * 1e-9 if resume is not None else math.inf
            if resume is not None and 0.0 < gap <= self.resume_window:
                self.ctrl.reset(q, resume[1], resume[2])
                self._resumed_after = gap
            else:
                self.ctrl.reset(q)
                self._resumed_after = None
            self.switch = None
            self.need_reset = False

    def _law(
        self,
        stamp: int,
        q: list[float],
        q_r: FloatArray,
        dq_r: FloatArray,
        ddq_r: FloatArray,
        theta: list[float] | None = None,
    ) -> Command:
        if self.tripped:
            return self.zero(stamp, self.tripped)
        y = self._gy
        y[0] = q[0]
        y[1] = q[1]
        dt = (stamp - self._guard_stamp) * 1e-9
        self._guard_stamp = stamp
        code = guard_check(self._gc, self._gs, y, q_r[0], q_r[1], dt)
        if code:
            self.tripped = describe_trip(code, self._gc, self._gs, y, (q_r[0], q_r[1]))
            self.counts["guard_trips"] += 1
            return self.zero(stamp, self.tripped)
        sw = self.switch
        if theta is None and (self.ctrl.uses_motor_angle or (sw is not None and sw.old.uses_motor_angle)):
            self.counts["stale_motor_states"] += 1
            if self.last_motor is None:  # at the start, joint_states first: nothing lost yet
                return self.zero(stamp, f"{self.cfg.controller} waiting for its first motor_states", fault=False)
            return self.zero(stamp, f"{self.cfg.controller} needs motor_states within state_timeout of joint_states")
        u = self.ctrl.step(q, q_r, dq_r, ddq_r, theta)
        if sw is not None:
            u_old = sw.old.step(q, q_r, dq_r, ddq_r, theta)
            sw.ticks_done += 1
            lam = sw.ticks_done / sw.ticks_total
            u = (1.0 - lam) * u_old + lam * u
            if sw.ticks_done >= sw.ticks_total:
                self.switch = None
        if self.ctrl.faulted or (sw is not None and sw.old.faulted) or not np.all(np.isfinite(u)):
            self.counts["non_finite_output"] += 1
            self.need_reset = True
            self._resume = None
            return self.zero(stamp, f"{self.cfg.controller} produced a non-finite torque; restarting it")
        if any(self.ctrl.saturated):
            self.counts["saturated"] += 1
        if self.kicks.params.on:  # after the law: its observers take a kick as a disturbance
            kick = self.kicks.pulse(stamp, filtered_velocity(self._gs))
            if kick[0] or kick[1]:
                limit = np.asarray(self.cfg.torque_limit)
                u = np.clip(u + np.asarray(kick), -limit, limit)
        self.fault = ""
        self._law_stamp = stamp
        if self._resumed_after is not None:  # once per restart, not per tick of a longer wait
            self.counts["resumed"] += 1
            self.log(
                "info",
                f"{self.cfg.controller} resumed from its estimates after {1e3 * self._resumed_after:.0f} ms at zero",
            )
            self._resumed_after = None
        return Command(stamp, u, q_r, dq_r, ddq_r)

    def zero(self, stamp: int, reason: str, fault: bool = True) -> Command:
        """Zero torque now, and a fresh start of the controller when valid data returns."""
        self.counts["zero_torque"] += 1
        if not self.need_reset and not self.tripped and self._law_stamp is not None:
            # a running law zeroed by a loss of input (a trip or a non-finite torque never
            # resumes): its estimates are kept for the restart
            dq, n = self.ctrl.estimates()
            if dq is not None and n is not None and all(math.isfinite(v) for v in (*dq, *n)):
                self._resume = (self._law_stamp, dq, n)
        self.need_reset = True
        self.kicks.reset(stamp)
        if reason != self.fault:
            self.log("zero" if fault else "zero_info", f"zero torque: {reason}")
        self.fault = reason
        return Command(stamp, np.zeros(len(self.joints)), reason=reason)
