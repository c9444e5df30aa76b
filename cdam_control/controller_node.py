"""`controller_node`: the joint-space controller as a ROS 2 node (docs/design.md §2).

Subscribes `joint_states` and `reference_trajectory`; publishes `torque_command`,
`reference_sample`, `controller_state` and `/diagnostics`. One tick per `joint_states` message
(default) or per period of a fixed-rate timer (`trigger: timer`). The discrete law always uses
the nominal sample time 1/rate_hz; the measured period is reported.

Safety: joint states that are stale (older than `state_timeout`), non-finite or missing a joint
give zero torque and an ERROR diagnostic, and the controller is not stepped with them; when
valid data returns, the controller restarts from the measured state. A silent `joint_states`
topic is caught by a watchdog that publishes zero torque. A malformed trajectory is refused and
the current one kept. Parameter changes are validated as a whole; a rejected change returns
successful=false with the rule it broke and changes nothing. Changing `controller` or any gain
of the running controller blends from the old to the new controller over `switch_blend` seconds,
the new one warm-started from the old one's estimates.
"""

from __future__ import annotations

import math
import sys
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cdam_control.bag import parse_trajectory
from cdam_control.base_node import (
    ERROR,
    OK,
    SENSOR_QOS,
    TRAJECTORY_QOS,
    WARN,
    apply_realtime,
    check_overrides,
    dataclass_values,
    declare_dataclass,
    declare_realtime,
    declare_stats,
    describe,
    diagnostic,
    finite,
    is_sequence,
    live_parameters,
    run,
    set_stamp,
    stamp_ns,
    write_stats,
)
from cdam_control.controllers import CONTROLLERS, SIGNALS, Controller, ParamsError, make_controller
from cdam_control.controllers.fntsmc import FntsmcParams
from cdam_control.controllers.ladrc import LadrcParams
from cdam_control.controllers.proposed import ProposedParams
from cdam_control.params import ControllerConfig
from cdam_control.stability import violations
from cdam_control.timing import LoopStats, shorten_switch_interval
from cdam_control.trajectories import JointTrajectorySampler, TrajectoryError

PARAM_SETS: dict[str, type] = {"proposed": ProposedParams, "ladrc": LadrcParams, "fntsmc": FntsmcParams}
DOCS: dict[str, dict[str, str]] = {
    "proposed": {
        "m_bar": "M̄, diagonal inertia estimate [kg m^2] per joint (eq 4), > 0",
        "a1": "a₁ of the FONTSM surface (eq 10), > 0",
        "a2": "a₂ of the FONTSM surface (eq 10), > 0",
        "b1": "b₁, fractional order of the derivative term (eq 10), 0 < b1 < 1",
        "b2": "b₂, order of the D^(b2-1) integral term (eq 10), 0 < b2 < 1",
        "c1": "c₁, exponent of sig(e) (eq 10), 0 < c1 < 1",
        "c2": "c₂, exponent of sig(e) (eq 10), 0 < c2 < 1",
        "eta_max": "η₁max of the adaptive law (eq 16), > eta_min",
        "eta_min": "η₁min of the adaptive law (eq 16), >= 0",
        "theta1": "θ₁, adaptation rate (eq 16) [1/s], > 0",
        "theta2": "θ₂, decrease rate inside the band (eq 16) [1/s], > 0 (the text wants > theta1)",
        "theta3": "θ₃, η̂₂ = θ₃ η̂₁ (eq 17), > 0",
        "omega_o": "LESO bandwidth ω_o [rad/s] (eq 9), 0 < omega_o*h <= 5",
        "delta": "Δ, |s| band of eq 16 [rad/s], > 0 (not in the paper)",
        "eta_init": "initial η̂₁, in [eta_min, eta_max] (not in the paper)",
        "frac_window": "exact Grünwald–Letnikov window [samples], >= 2 (not in the paper)",
        "frac_horizon": "lag up to which the fractional tail is accurate [s], > 0 (not in the paper)",
    },
    "ladrc": {
        "omega_c": "controller bandwidth ω_c [rad/s]: k_p = ω_c², k_d = 2ω_c, > 0",
        "omega_o": "LESO bandwidth ω_o [rad/s], 0 < omega_o*h <= 5",
        "m_bar": "b₀ = 1/m_bar [kg m^2], > 0 (not in the paper)",
    },
    "fntsmc": {
        "alpha": "α of s = e + k1 sig(e)^α + k2 sig(ė)^β, > beta",
        "beta": "β, 1 < beta < 2",
        "k1": "k₁, > 0",
        "k2": "k₂, > 0",
        "omega": "switching gain ω [rad/s^2] (torque m_bar*omega), > 0",
        "m_bar": "inertia estimate [kg m^2], > 0 (not in the paper)",
        "velocity_cutoff_hz": "cut-off of the filtered difference for ė [Hz], below Nyquist",
    },
}
TOP = ("joints", "rate_hz", "controller", "torque_limit", "state_timeout")
TICK_BURST = 3.0  # ticks a run of closely stamped joint_states may have before the rate bound


def law_changes(old: ControllerConfig, new: ControllerConfig) -> bool:
    """Does running `new` replace the law of `old` (another controller, its gains, the limit)?"""
    return (
        new.controller != old.controller
        or new.torque_limit != old.torque_limit
        or new.params_for(new.controller) != old.params_for(old.controller)
    )


@dataclass
class _Switch:
    old: Controller
    ticks_total: int
    ticks_done: int = 0


class ControllerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        with warnings.catch_warnings():  # Table 1's own warning is logged once the file is read
            warnings.simplefilter("ignore")
            d = ControllerConfig()
        self.declare_parameter(
            "joints", list(d.joints), describe("joint names, in the order of every per-joint list", True)
        )
        self.declare_parameter(
            "rate_hz", d.rate_hz, describe("nominal sample rate [Hz]; restart to change", True, 1.0, 10000.0)
        )
        self.declare_parameter("controller", d.controller, describe(f"active controller: {', '.join(CONTROLLERS)}"))
        self.declare_parameter("torque_limit", list(d.torque_limit), describe("|u| limit per joint [N m], > 0"))
        self.declare_parameter(
            "state_timeout",
            d.state_timeout,
            describe("joint_states older than this [s] give zero torque", False, 1e-4, 10.0),
        )
        self.declare_parameter(
            "trigger",
            "joint_states",
            describe("tick on each joint_states message or on a timer: joint_states | timer", True),
        )
        self.declare_parameter(
            "max_stamp_lead",
            0.05,
            describe("joint_states stamped more than this [s] ahead of the node's clock are refused", False, 0.0, 10.0),
        )
        self.declare_parameter(
            "switch_min_interval",
            0.25,
            describe(
                "a controller or gain change is refused within this time [s] of the last one (or while a blend runs)",
                False,
                0.0,
                60.0,
            ),
        )
        self.declare_parameter(
            "switch_blend", 0.05, describe("blend time [s] when the controller or its gains change", False, 0.0, 5.0)
        )
        declare_stats(self)
        realtime = declare_realtime(self)
        lim = math.radians(150.0)
        self.declare_parameter("joint_lower", [-lim, -lim], describe("lowest reference position per joint [rad]"))
        self.declare_parameter("joint_upper", [lim, lim], describe("highest reference position per joint [rad]"))
        self.declare_parameter(
            "max_velocity", 10.0, describe("a trajectory faster than this [rad/s] is refused", False, 1e-3, 1e3)
        )
        self.declare_parameter(
            "max_acceleration",
            500.0,
            describe("a trajectory accelerating more than this [rad/s^2] is refused", False, 1e-3, 1e6),
        )
        self.declare_parameter(
            "max_reference_jump",
            0.05,
            describe("a trajectory starting this far [rad] from the reference in force is refused", False, 0.0, 10.0),
        )
        for name, params in (("proposed", d.proposed), ("ladrc", d.ladrc), ("fntsmc", d.fntsmc)):
            declare_dataclass(self, name, params, DOCS[name])
        check_overrides(self, tuple(PARAM_SETS))

        self.cfg = self._config({})  # refuses to start on a bad params file
        trigger = self.get_parameter("trigger").value
        if trigger not in ("joint_states", "timer"):
            raise ParamsError(f"trigger: '{trigger}' is not one of joint_states, timer")
        self.joints = self.cfg.joints
        self.h = self.cfg.h
        self._ctrl = self._build(self.cfg)
        self._switch: _Switch | None = None
        self._pending: ControllerConfig | None = None
        self._last_switch: int | None = None
        self._need_reset = True
        self._traj: JointTrajectorySampler | None = None
        self._traj_start = 0
        self._traj_key: tuple[int, int] = (0, 0)
        self._ready_key: tuple[int, int] = (0, 0)
        self._traj_ready: tuple[JointTrajectorySampler, int, tuple[int, int]] | None = None
        self._traj_jobs = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajectory")
        shorten_switch_interval()
        self._traj_job: Future[None] | None = None
        self._hold: np.ndarray | None = None
        self._last_ref = np.zeros(2)
        self._last_state: tuple[int, list[float]] | None = None
        self._last_valid_clock: int | None = None
        self._last_stamp: int | None = None
        self._fault = "waiting for joint_states"
        self.counts = {
            "ticks": 0,
            "zero_torque": 0,
            "saturated": 0,
            "rejected_joint_states": 0,
            "rejected_trajectories": 0,
            "non_finite_output": 0,
            "stale": 0,
            "future_joint_states": 0,
            "too_frequent_joint_states": 0,
            "switches": 0,
            "refused_switches": 0,
            "clock_jumps": 0,
        }
        self._stats = LoopStats(self.h)
        self._layout = [
            MultiArrayDimension(label=",".join(SIGNALS), size=len(SIGNALS), stride=2 * len(SIGNALS)),
            MultiArrayDimension(label=",".join(self.joints), size=2, stride=2),
        ]

        cmd, ref, point, st = JointState(), JointTrajectory(), JointTrajectoryPoint(), Float64MultiArray()
        cmd.name = list(self.joints)
        ref.joint_names = list(self.joints)
        ref.points = [point]
        st.layout.dim = self._layout
        self._msgs = (cmd, ref, point, st)
        self.pub_torque = self.create_publisher(JointState, "torque_command", SENSOR_QOS)
        self.pub_ref = self.create_publisher(JointTrajectory, "reference_sample", SENSOR_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, "controller_state", SENSOR_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, SENSOR_QOS)
        self.create_subscription(JointTrajectory, "reference_trajectory", self._on_trajectory, TRAJECTORY_QOS, raw=True)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._max_lead_ns = round(float(self.get_parameter("max_stamp_lead").value) * 1e9)
        # read by the trajectory thread and the tick; kept current after every accepted change
        self.live = live_parameters(
            self, ["joint_lower", "joint_upper", "max_velocity", "max_acceleration", "max_reference_jump"]
        )
        self._h_ns = self.h * 1e9
        self._tokens = TICK_BURST
        self._bucket_stamp = 0  # the last stamp the rate bound counted
        # Simulated time reset or set: the ordering of stamps starts again (a backward step of
        # the system clock has no callback; _on_joint_states catches that one itself).
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=lambda _jump: self._clock_jumped(),
        )
        self._timer_trigger = trigger == "timer"
        if self._timer_trigger:
            self.create_timer(self.h, self._on_timer)
        self._watchdog_period = min(self.cfg.state_timeout / 4.0, 0.005)
        self.create_timer(self._watchdog_period, self._on_watchdog)
        apply_realtime(self, realtime)  # this thread spins the executor, so it runs the ticks
        self._diag_period = 1.0
        self.create_timer(self._diag_period, self._on_diagnostics)
        self.get_logger().info(
            f"{self.cfg.controller} at {self.cfg.rate_hz:g} Hz, joints {list(self.joints)}, trigger {trigger}"
        )

    # --- parameters -------------------------------------------------------------------------
    def _config(self, overrides: dict[str, Any]) -> ControllerConfig:
        """The whole parameter set with `overrides` applied, validated (raises ParamsError)."""

        def top(name: str) -> Any:
            v = overrides[name] if name in overrides else self.get_parameter(name).value
            return tuple(v) if is_sequence(v) else v

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sets = {n: cls(**dataclass_values(self, n, cls, overrides)) for n, cls in PARAM_SETS.items()}
            cfg = ControllerConfig(
                joints=tuple(str(j) for j in top("joints")),
                rate_hz=float(top("rate_hz")),
                controller=str(top("controller")),
                torque_limit=tuple(float(x) for x in top("torque_limit")),  # type: ignore[arg-type]
                state_timeout=float(top("state_timeout")),
                **sets,
            )
            for name in CONTROLLERS:
                cfg.params_for(name).check(cfg.h)
            lo, hi = top("joint_lower"), top("joint_upper")
            if not (
                len(lo) == len(hi) == 2
                and all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in zip(lo, hi, strict=True))
            ):
                raise ParamsError(
                    f"joint_lower/joint_upper: two finite values each, lower < upper, got {list(lo)}, {list(hi)}"
                )
        for w in caught:
            self.get_logger().warning(str(w.message))
        # Stability conditions (cdam_control/stability.py) of the set that will run: warned, not refused.
        self.stability_warnings = violations(cfg.controller, cfg.params_for(cfg.controller), cfg.h, cfg.torque_limit)
        for v in self.stability_warnings:
            self.get_logger().warning(f"stability: {v}")
        return cfg

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        overrides = {p.name: p.value for p in params}
        try:
            cfg = self._config(overrides)
        except (ParamsError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if law_changes(self._pending or self.cfg, cfg):
            # Bounded switch rate: each hand-over gets its blend and some time on its own.
            gap = float(overrides.get("switch_min_interval", self.get_parameter("switch_min_interval").value))
            since = (self._now() - self._last_switch) * 1e-9 if self._last_switch is not None else math.inf
            if self._switch is not None or since < gap:
                self.counts["refused_switches"] += 1
                busy = "a blend is running" if self._switch is not None else f"the last change was {since:.3f} s ago"
                return SetParametersResult(
                    successful=False,
                    reason=f"controller/gain change refused: {busy}; at most one per switch_min_interval ({gap:g} s)",
                )
            self._last_switch = self._now()
        if "max_stamp_lead" in overrides:
            self._max_lead_ns = round(float(overrides["max_stamp_lead"]) * 1e9)
        self._pending = cfg
        return SetParametersResult(successful=True)

    def _build(self, cfg: ControllerConfig) -> Controller:
        return make_controller(cfg.controller, cfg.params_for(cfg.controller), cfg.h, cfg.torque_limit)

    def _apply_pending(self, q: list[float]) -> None:
        new, old = self._pending, self.cfg
        self._pending = None
        assert new is not None
        self.cfg = new
        if not law_changes(old, new):
            return
        self.counts["switches"] += 1
        ctrl = self._build(new)
        ctrl.reset(q, *self._ctrl.estimates())
        blend = round(float(self.get_parameter("switch_blend").value) / self.h)
        if not self._need_reset and blend > 0:
            self._switch = _Switch(self._ctrl, blend)
        self._ctrl = ctrl
        self.get_logger().info(f"now running {new.controller} (blend over {blend} ticks)")

    # --- inputs -----------------------------------------------------------------------------
    def _parse_state(self, msg: JointState) -> list[float] | str:
        names = list(msg.name)
        if len(msg.position) != len(names):
            return f"{len(names)} names but {len(msg.position)} positions"
        if len(set(names)) != len(names):
            return f"duplicate joint names {names}"
        missing = [j for j in self.joints if j not in names]
        if missing:
            return f"joint(s) {missing} missing"
        q = [float(msg.position[names.index(j)]) for j in self.joints]
        if not finite(q):
            return f"non-finite position {q}"
        return q

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _clock_jumped(self, now: int | None = None) -> None:
        """The clock stepped back (or its source changed): stamps and silence are measured afresh."""
        self.counts["clock_jumps"] += 1
        self._last_stamp = None
        self._tokens = TICK_BURST
        self._bucket_stamp = 0
        if self._last_valid_clock is not None:
            self._last_valid_clock = self._now() if now is None else now
        self.get_logger().warning("clock jumped: joint_states ordering restarted", throttle_duration_sec=1.0)

    def _on_joint_states(self, msg: JointState) -> None:
        now = self._now()
        stamp = stamp_ns(msg.header.stamp) or now
        parsed = self._parse_state(msg)
        if isinstance(parsed, str):
            self._reject("rejected_joint_states", f"joint_states refused: {parsed}")
            self._zero(stamp, f"invalid joint_states: {parsed}")
            return
        lead = stamp - now
        if lead > self._max_lead_ns:
            # Refused before the ordering check sees it: a stamp from the future must not make
            # every correctly stamped message after it look "older than the previous one".
            self.counts["future_joint_states"] += 1
            self._reject(
                "rejected_joint_states",
                f"joint_states refused: stamp {lead * 1e-9:.3f} s ahead of the clock (max_stamp_lead "
                f"{self._max_lead_ns * 1e-9:g} s)",
            )
            return
        if self._last_stamp is not None and self._last_stamp - now > self._max_lead_ns:
            self._clock_jumped(now)  # the previous stamp is now in the future: the clock went back
        if self._last_stamp is not None and stamp <= self._last_stamp:
            self._reject("rejected_joint_states", "joint_states refused: stamp not after the previous one")
            return
        if self._last_stamp is not None:
            # A token bucket over stamp time: a tick per nominal period on average, a burst of a
            # few for jitter (a late encoder read followed by an on-time one is normal); a flood
            # would run the law, whose h is nominal, many times faster than it is tuned for.
            since = stamp - max(self._last_stamp, self._bucket_stamp)
            self._tokens = min(TICK_BURST, self._tokens + since / self._h_ns)
        self._bucket_stamp = stamp
        if self._tokens < 1.0:
            self.counts["too_frequent_joint_states"] += 1
            return
        self._tokens -= 1.0
        self._last_stamp = stamp
        age = (now - stamp) * 1e-9
        if age > self.cfg.state_timeout:
            self.counts["stale"] += 1
            self._zero(stamp, f"stale joint_states ({1e3 * age:.1f} ms old)")
            return
        self._last_state = (stamp, parsed)
        self._last_valid_clock = now
        if not self._timer_trigger:
            self._tick(stamp, parsed, now)

    def _on_timer(self) -> None:
        if self._last_state is None or self._last_valid_clock is None:
            return
        now = self._now()
        if (now - self._last_valid_clock) * 1e-9 > self.cfg.state_timeout:
            return  # the watchdog zeroes
        self._tick(now, self._last_state[1], now)

    def _on_trajectory(self, raw: bytes) -> None:
        """The serialized message only: parsing and checking a long trajectory happen on the
        trajectory thread, never on the control path (a 100,000-point message takes ~10 ms)."""
        self._traj_job = self._traj_jobs.submit(self._prepare_trajectory, raw, self._now())

    def trajectory_busy(self) -> bool:
        """A received trajectory is still being prepared (tests in simulated time wait for it)."""
        return self._traj_job is not None and not self._traj_job.done()

    def _prepare_trajectory(self, raw: bytes, received: int) -> None:
        try:
            msg = parse_trajectory(raw)
        except ValueError as exc:
            self._reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        stamp, n = msg.stamp, len(msg.times)
        if stamp and (stamp, n) in (self._traj_key, self._ready_key):
            return  # the same trajectory republished (reference_node does): nothing to replace
        lim = self.live
        try:
            traj = JointTrajectorySampler.from_points(
                msg.joint_names,
                self.joints,
                msg.times,
                msg.positions,
                msg.velocities,
                msg.accelerations,
                None,  # the lead-in starts from the reference in force when the tick takes it
                (lim["joint_lower"], lim["joint_upper"]),
                float(lim["max_velocity"]),
                float(lim["max_acceleration"]),
            )
        except TrajectoryError as exc:
            self._reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        self._ready_key = (stamp, n)
        self._traj_ready = (traj, stamp or received, (stamp, n))  # taken over by the next tick

    def _take_trajectory(self, stamp: int, current: np.ndarray) -> None:
        """At a tick: start the trajectory the thread prepared, unless it begins away from the
        reference now in force (a stale or future stamp, another start pose): a jump in the
        reference is a step in the torque."""
        ready, self._traj_ready = self._traj_ready, None
        if ready is None:
            return
        traj, start, key = ready
        try:
            traj = traj.starting_from(current)
        except TrajectoryError as exc:
            self._ready_key = (0, 0)
            self._reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        q0 = traj.sample((stamp - start) * 1e-9)[0]
        jump = float(np.max(np.abs(q0 - current)))
        limit = float(self.live["max_reference_jump"])
        if jump > limit:
            self._ready_key = (0, 0)
            self._reject(
                "rejected_trajectories",
                f"reference_trajectory refused, keeping the current one: at this tick it is {jump:.4g} rad "
                f"away from the reference in force (max_reference_jump {limit:g} rad); stamp it now (or 0) and "
                "start it where the reference is",
            )
            return
        self._traj, self._traj_start, self._traj_key = traj, start, key

    def _reject(self, counter: str, text: str) -> None:
        self.counts[counter] += 1
        self.get_logger().error(text, throttle_duration_sec=1.0)

    # --- the tick ---------------------------------------------------------------------------
    def _reference(self, stamp: int, q: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._hold is None:
            self._hold = np.array(q)
        if self._traj_ready is not None:
            self._take_trajectory(stamp, self._last_ref if self._traj is not None else self._hold)
        if self._traj is not None:
            return self._traj.sample((stamp - self._traj_start) * 1e-9)
        z = np.zeros(2)
        return self._hold.copy(), z, z.copy()

    def _tick(self, stamp: int, q: list[float], now: int) -> None:
        self._stats.tick(now * 1e-9)
        self.counts["ticks"] += 1
        if self._pending is not None:
            self._apply_pending(q)
        if self._need_reset:
            self._ctrl.reset(q)
            self._switch = None
            self._need_reset = False
        q_r, dq_r, ddq_r = self._reference(stamp, q)
        self._last_ref = q_r
        u = self._ctrl.step(q, q_r, dq_r, ddq_r)
        sw = self._switch
        if sw is not None:
            u_old = sw.old.step(q, q_r, dq_r, ddq_r)
            sw.ticks_done += 1
            lam = sw.ticks_done / sw.ticks_total
            u = (1.0 - lam) * u_old + lam * u
            if sw.ticks_done >= sw.ticks_total:
                self._switch = None
        if self._ctrl.faulted or (sw is not None and sw.old.faulted) or not np.all(np.isfinite(u)):
            self.counts["non_finite_output"] += 1
            self._need_reset = True
            self._zero(stamp, f"{self.cfg.controller} produced a non-finite torque; restarting it")
            return
        if any(self._ctrl.saturated):
            self.counts["saturated"] += 1
        self._fault = ""
        self._publish(stamp, u, q_r, dq_r, ddq_r)
        self._stats.latency((self._now() - stamp) * 1e-9)  # joint_states stamp -> torque published

    def _publish(self, stamp: int, u: np.ndarray, q_r: np.ndarray, dq_r: np.ndarray, ddq_r: np.ndarray) -> None:
        # The messages are built once and reused: publish serialises them at once.
        cmd, ref, point, st = self._msgs
        set_stamp(cmd.header.stamp, stamp)
        cmd.effort = u.tolist()
        self.pub_torque.publish(cmd)
        set_stamp(ref.header.stamp, stamp)
        point.positions, point.velocities, point.accelerations = q_r.tolist(), dq_r.tolist(), ddq_r.tolist()
        self.pub_ref.publish(ref)
        st.data = self._ctrl.signal_values()
        self.pub_state.publish(st)

    def _zero(self, stamp: int, reason: str, fault: bool = True) -> None:
        """Zero torque now, and a fresh start of the controller when valid data returns."""
        self.counts["zero_torque"] += 1
        self._need_reset = True
        if reason != self._fault:
            if fault:
                self.get_logger().error(f"zero torque: {reason}", throttle_duration_sec=1.0)
            else:
                self.get_logger().info(f"zero torque: {reason}")
        self._fault = reason
        cmd = JointState()
        set_stamp(cmd.header.stamp, stamp)
        cmd.name = list(self.joints)
        cmd.effort = [0.0] * len(self.joints)
        self.pub_torque.publish(cmd)

    def _on_watchdog(self) -> None:
        if self._last_valid_clock is None:
            return  # nothing received yet: nothing was ever commanded
        now = self._now()
        if self._last_valid_clock - now > self._max_lead_ns:
            self._clock_jumped(now)  # clock stepped back: count the silence from now, not never
        silent = (now - self._last_valid_clock) * 1e-9
        if silent > self.cfg.state_timeout:
            self._zero(now, f"no valid joint_states for {1e3 * silent:.0f} ms")

    def destroy_node(self) -> None:
        self._traj_jobs.shutdown(wait=True, cancel_futures=True)
        super().destroy_node()

    def on_shutdown(self) -> None:
        """Publish zero torque before the node goes; write the loop statistics if asked."""
        self._zero(self._now(), "shutting down", fault=False)
        write_stats(self, self._stats, {k: float(v) for k, v in self.counts.items()})

    def _on_diagnostics(self) -> None:
        level = ERROR if self._fault else (WARN if self._stats.misses else OK)
        values = [("controller", self.cfg.controller), *self._stats.window()]
        values += [(k, str(v)) for k, v in self.counts.items()]
        values.append(("watchdog", self._fault or "ok"))
        self.pub_diag.publish(diagnostic(self, "controller: loop", level, self._fault or "running", values))


def main(args: list[str] | None = None) -> int:
    return run(lambda: ControllerNode(), args)


if __name__ == "__main__":
    sys.exit(main())
