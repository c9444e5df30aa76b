"""`controller_node`: the joint-space controller as a ROS 2 node (docs/design.md §2), a shell
around `supervisor.Supervisor` (the checks, restarts and blends below) and the laws.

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
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cdam_common.node import (
    ERROR,
    OK,
    SENSOR_QOS,
    TRAJECTORY_QOS,
    WARN,
    NodeClock,
    SinglePublisher,
    Writer,
    answer_every_transition,
    check_overrides,
    dataclass_values,
    declare_autostart,
    declare_dataclass,
    declare_realtime,
    declare_stats,
    diagnostic,
    live_parameters,
    run,
    start_managed,
    write_stats,
)
from cdam_common.schema import live_names
from cdam_common.timing import shorten_switch_interval
from cdam_common.wire import JointStateReader, joint_state_template
from cdam_control.bag import (
    parse_trajectory,
    reference_template,
    state_template,
)
from cdam_control.controllers import CONTROLLERS, SIGNALS, ParamsError
from cdam_control.controllers.proposed import ThetaOrderWarning
from cdam_control.guard import GuardParams
from cdam_control.joint_trajectory import MAX_TRAJECTORY_POINTS, JointTrajectorySampler, TrajectoryError
from cdam_control.kicks import KickParams
from cdam_control.params import CONFIG_NAMES, ControllerConfig, ControllerNodeParameters, check_joint_range
from cdam_control.stability import check_stable, violations
from cdam_control.supervisor import Command, Supervisor, law_changes

# Switches stay at most one per 20 ms, whatever a runtime change asks (a safety rule).
# Parameter set requests per second (the node's clock) the node validates (a token bucket).
PARAM_RATE = 10.0
PARAM_BURST = 20.0
# How long start-up waits to discover a motor_states publisher for a law that reads the motor side
# [s]: Fast DDS found sim_rig's driver 2.3 s after a new process started, here on two cores.
MOTOR_STATES_WAIT = 10.0


class ControllerNode(LifecycleNode):
    """The controller node (see the module's text).

    Args:
        sink: in `control_manager`, `sink(stamp, torque)` takes each command in-process (the
            driver core); torque_command is then published only for monitors, decimated.
        in_process_motor_states: the motor-side angle comes by `motor_state` calls, not from
            the `motor_states` topic.
    """

    def __init__(
        self,
        sink: Callable[[int, list[float]], None] | None = None,
        in_process_motor_states: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__("controller", **kwargs)
        answer_every_transition(self)
        self._clock_ns = NodeClock(self)
        with warnings.catch_warnings():  # Table 1's own warning is logged once the file is read
            warnings.simplefilter("ignore")
            d = ControllerConfig()
        declare_dataclass(self, "", ControllerNodeParameters())
        declare_stats(self)
        self.realtime = declare_realtime(self)  # applied by cdam_common.node.run: ticks run on its thread
        self.ticks_on_executor = True
        autostart = declare_autostart(self)
        for name in CONTROLLERS:
            declare_dataclass(self, name, d.params_for(name))
        declare_dataclass(self, GuardParams.SECTION, d.guard)
        declare_dataclass(self, KickParams.SECTION, d.kick)
        check_overrides(self, tuple(CONTROLLERS))

        cfg = self._config({})  # refuses to start on a bad params file
        self.joints = cfg.joints
        self.h = cfg.h
        self.sup = Supervisor(cfg, log=self._log)
        self._sink = sink
        self._monitor_every = int(self.get_parameter("monitor_decimation").value)
        self._emitted = 0
        self._in_process_motor = in_process_motor_states
        self._own_joint_states = False  # joint states by `joint_state` calls (control_manager, no encoders)
        self._active = False  # publishing (activate) or not
        self._loaded_at_start = True  # the gains just loaded: configure need not load them again
        self.transition_error = ""  # why the last lifecycle transition failed
        self._last_switch: int | None = None
        self._traj_jobs = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajectory")
        shorten_switch_interval()
        self._traj_job: Future[None] | None = None

        # No write holds the GIL; beside the driver (control_manager) none is on the loop's thread
        # either, since a blocked DDS write would hold up the frames (cdam_common.node.Writer).
        self.writer = Writer(self, queued=sink is not None)
        self.pub_torque = self.writer.publisher(JointState, "torque_command", SENSOR_QOS)
        self.pub_ref = self.writer.publisher(JointTrajectory, "reference_sample", SENSOR_QOS)
        self.pub_state = self.writer.publisher(Float64MultiArray, "controller_state", SENSOR_QOS)
        self.pub_diag = self.writer.publisher(DiagnosticArray, "/diagnostics", 10)
        # Serialized in and out on the 1 kHz path (cdam_common.wire): no message
        # objects to build and convert on each tick. A joint state of a layout not seen before is
        # parsed field by field; bytes that are no JointState are refused (zero torque).
        self._js_reader = JointStateReader()
        self._tpl = (
            joint_state_template(self.joints, 0, 0, len(self.joints)),
            reference_template(self.joints),
            state_template(SIGNALS, self.joints),
        )
        # One source of joint states: a second publisher (a replay, a peer on the domain) is a
        # fault, never a second arm the law is stepped on in turn.
        self.sources = SinglePublisher(self, JointState, "joint_states", self._on_joint_states, SENSOR_QOS)
        # θ for the laws that read the motor side (the C610's rotor angle, from driver_node):
        # subscribed once such a law is configured, so the link-side laws pay no second callback
        self._ms_reader = JointStateReader()
        self._ms_rate_reader = JointStateReader("velocity")  # θ̇, to carry θ to the joint state's stamp
        self._ms_sub: Any = None
        self._subscribe_motor_states(cfg.controller)
        self.create_subscription(JointTrajectory, "reference_trajectory", self._on_trajectory, TRAJECTORY_QOS, raw=True)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._param_tokens, self._param_time = PARAM_BURST, self._now() * 1e-9
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.sup.max_lead_ns = round(float(self.get_parameter("max_stamp_lead").value) * 1e9)
        # read by the trajectory thread and the tick; kept current after every accepted change
        self.live = live_parameters(self, live_names(ControllerNodeParameters))
        self.sup.max_reference_jump = float(self.live["max_reference_jump"])
        self.sup.resume_window = float(self.live["resume_window"])
        # Simulated time reset or set: the ordering of stamps starts again (a backward step of
        # the system clock has no callback; _on_joint_states catches that one itself).
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=lambda _jump: self.sup.clock_jumped(self._now()),
        )
        trigger = str(self.get_parameter("trigger").value)
        self._timer_trigger = trigger == "timer"
        if self._timer_trigger:
            self.create_timer(self.h, self._on_timer)
        self._watchdog_period = min(self.cfg.state_timeout / 4.0, 0.005)
        self.create_timer(self._watchdog_period, self._on_watchdog)
        self._diag_period = 1.0
        self.create_timer(self._diag_period, self._on_diagnostics)
        self.get_logger().info(
            f"{self.cfg.controller} at {self.cfg.rate_hz:g} Hz, joints {list(self.joints)}, trigger {trigger}"
        )
        if autostart:
            start_managed(self)

    # --- the lifecycle (ros2_control's controllers: configure loads the gains, activate runs) ---
    @property
    def counts(self) -> dict[str, int]:
        """The supervisor's counters by name (`supervisor.COUNTERS`): ticks, zero-torque and
        saturated ticks, refused inputs, restarts."""
        return self.sup.counts

    @property
    def _stats(self) -> Any:
        return self.sup.stats

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Load the gains: the parameter set as it stands, validated, in a fresh supervisor."""
        if self._loaded_at_start:
            self._loaded_at_start = False
            return TransitionCallbackReturn.SUCCESS
        try:
            cfg = self._config({})
        except (ParamsError, TypeError, ValueError) as exc:
            self.transition_error = str(exc)
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self._subscribe_motor_states(cfg.controller)
        old = self.sup
        self.sup = Supervisor(
            cfg,
            max_lead_ns=old.max_lead_ns,
            max_reference_jump=old.max_reference_jump,
            resume_window=old.resume_window,
            log=self._log,
        )
        return TransitionCallbackReturn.SUCCESS

    def _subscribe_motor_states(self, controller: str) -> None:
        if self._in_process_motor:
            return
        if CONTROLLERS[controller].cls.uses_motor_angle and self._ms_sub is None:
            self._ms_sub = self.create_subscription(
                JointState, "motor_states", self._on_motor_states, SENSOR_QOS, raw=True
            )

    def _motor_states_missing(self, controller: str, wait: float = 0.0) -> str:
        """Why `controller` cannot run here: it reads the motor-side angle and nothing publishes
        motor_states (waited for up to `wait` s of discovery); "" when it can."""
        if not CONTROLLERS[controller].cls.uses_motor_angle or self._in_process_motor:
            return ""
        deadline = time.monotonic() + wait
        while self.count_publishers("motor_states") == 0:
            if time.monotonic() >= deadline:
                return (
                    f"controller '{controller}' reads the motor-side angle, and nothing publishes motor_states "
                    "(driver_node does, from the C610 feedback); it does not run link-side instead"
                )
            time.sleep(0.02)
        return ""

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Run: each joint state is a tick again, starting afresh from the measured state."""
        missing = self._motor_states_missing(self.sup.cfg.controller, wait=MOTOR_STATES_WAIT)
        if missing:
            self.transition_error = missing
            self.get_logger().error(f"activate failed: {missing}")
            return TransitionCallbackReturn.FAILURE
        # From the arm as it is now: the guard cleared, the reference held where the arm is
        # (a trajectory from before must start there again), nothing integrated while inactive.
        self.sup.restart_from_arm()
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Zero torque, then silence (joint states are not ticks while inactive)."""
        self._zero_and_stop("deactivated")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Lifecycle cleanup: the next configure loads the gains again."""
        self._loaded_at_start = False  # the next configure loads the gains again
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        """Lifecycle error: zero torque, loop stopped."""
        self._zero_and_stop("lifecycle error")
        return TransitionCallbackReturn.SUCCESS

    def _zero_and_stop(self, why: str) -> None:
        if self._active:
            self._emit(self.sup.zero(self._now(), why, fault=False))
        self._active = False

    # --- parameters -------------------------------------------------------------------------
    def _config(self, overrides: dict[str, Any]) -> ControllerConfig:
        """The whole parameter set with `overrides` applied, validated (raises ParamsError)."""

        node = ControllerNodeParameters(**dataclass_values(self, "", ControllerNodeParameters, overrides))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sets = {n: c.params(**dataclass_values(self, n, c.params, overrides)) for n, c in CONTROLLERS.items()}
            cfg = ControllerConfig(
                **{name: getattr(node, name) for name in CONFIG_NAMES},
                gains=sets,
                guard=GuardParams(**dataclass_values(self, GuardParams.SECTION, GuardParams, overrides)),
                kick=KickParams(**dataclass_values(self, KickParams.SECTION, KickParams, overrides)),
            )
            for name in CONTROLLERS:
                cfg.params_for(name).check(cfg.h)
            check_joint_range(node.joint_lower, node.joint_upper)
        for w in caught:  # a remark on a set that does not run is no warning
            if not issubclass(w.category, ThetaOrderWarning) or str(w.message).startswith(f"{cfg.controller}."):
                self.get_logger().warning(str(w.message))
        # Stability conditions (cdam_control/stability.py) of the set that will run: a computed one
        # broken is refused, a rule of thumb warned about.
        params = cfg.params_for(cfg.controller)
        check_stable(cfg.controller, params, cfg.h)
        self.stability_warnings = violations(cfg.controller, params, cfg.h, cfg.torque_limit)
        for v in self.stability_warnings:
            self.get_logger().warning(f"stability: {v}")
        return cfg

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """`~/reset`: clear a tripped guard; the law restarts from the arm where it is now."""
        why = self.sup.tripped
        if not why:
            response.success, response.message = True, "the guard has not tripped: nothing to reset"
            return response
        self.sup.restart_from_arm()
        self.get_logger().warning(f"guard reset (was: {why}); the reference holds the arm where it is")
        response.success, response.message = True, f"guard cleared (was: {why})"
        return response

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # Requests are validated on the thread that ticks (each builds and checks the whole set,
        # 0.4-0.8 ms): a flood of them is bounded before any of that work.
        now = self._now() * 1e-9
        self._param_tokens = min(PARAM_BURST, self._param_tokens + max(now - self._param_time, 0.0) * PARAM_RATE)
        self._param_time = now
        if self._param_tokens < 1.0:
            self.counts["refused_parameter_requests"] += 1
            return SetParametersResult(
                successful=False,
                reason=f"parameter change refused: more than {PARAM_RATE:g} requests per second (bursts of "
                f"{PARAM_BURST:g}) would take the control loop's time; nothing changed, send it again",
            )
        self._param_tokens -= 1.0
        overrides = {p.name: p.value for p in params}
        try:
            cfg = self._config(overrides)
        except (ParamsError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        missing = self._motor_states_missing(cfg.controller)
        if missing:
            return SetParametersResult(successful=False, reason=missing)
        self._subscribe_motor_states(cfg.controller)  # its first ticks wait for θ with zero torque
        sup = self.sup
        if law_changes(sup.pending[0] if sup.pending else sup.cfg, cfg):
            # Bounded switch rate: each hand-over gets its blend and some time on its own. The
            # request is held to the rule in force before it (its own new interval would let it
            # lift the bound it is checked against).
            gap = float(self.get_parameter("switch_min_interval").value)
            since = (self._now() - self._last_switch) * 1e-9 if self._last_switch is not None else math.inf
            if sup.switch is not None or since < gap:
                self.counts["refused_switches"] += 1
                busy = "a blend is running" if sup.switch is not None else f"the last change was {since:.3f} s ago"
                return SetParametersResult(
                    successful=False,
                    reason=f"controller/gain change refused: {busy}; at most one per switch_min_interval ({gap:g} s)",
                )
            self._last_switch = self._now()
        if "max_stamp_lead" in overrides:
            sup.max_lead_ns = round(float(overrides["max_stamp_lead"]) * 1e9)
        if "max_reference_jump" in overrides:
            sup.max_reference_jump = float(overrides["max_reference_jump"])
        if "resume_window" in overrides:
            sup.resume_window = float(overrides["resume_window"])
        blend = float(self.get_parameter("switch_blend").value)  # likewise: the blend in force
        sup.request(cfg, round(blend / self.h))
        return SetParametersResult(successful=True)

    @property
    def cfg(self) -> ControllerConfig:
        """The configuration running (a requested change takes effect at the next tick)."""
        return self.sup.cfg

    def _log(self, kind: str, text: str) -> None:
        # One call site per kind: rclpy throttles per call site, so a refusal and a zero within
        # the same second are both logged.
        log = self.get_logger()
        if kind == "rejected":
            log.error(text, throttle_duration_sec=1.0)
        elif kind == "zero":
            log.error(text, throttle_duration_sec=1.0)
        elif kind == "warning":
            log.warning(text, throttle_duration_sec=1.0)
        else:
            log.info(text)

    def _now(self) -> int:
        return self._clock_ns()

    # --- inputs -----------------------------------------------------------------------------
    def _on_joint_states(self, raw: bytes) -> None:
        if not self._active or self._own_joint_states:
            return
        now = self._now()
        if self.sources.problem:
            self.counts["second_publisher"] += 1
            self._emit(self.sup.zero(now, self.sources.problem))
            return
        try:
            stamp, names, position = self._js_reader.read(raw)
        except ValueError as exc:
            self._emit(self.sup.undecodable(now, str(exc)))
            return
        cmd = self.sup.on_joint_state(stamp or now, names, position, now, not self._timer_trigger)
        if cmd is not None:
            self._emit(cmd)

    def joint_state(self, stamp: int, names: list[str], position: list[float]) -> None:
        """A joint state in-process (control_manager on a rig without joint encoders: the driver's
        period calls this with the motor-side joint angles); ticks the law like a message."""
        self._own_joint_states = True
        if not self._active:
            return
        cmd = self.sup.on_joint_state(stamp, names, position, self._now(), not self._timer_trigger)
        if cmd is not None:
            self._emit(cmd)

    def motor_state(self, stamp: int, names: list[str], position: list[float], velocity: list[float]) -> None:
        """The motor-side angle and speed in-process (control_manager: the driver's period calls
        this)."""
        self.sup.on_motor_state(stamp, names, position, velocity)

    def _on_motor_states(self, raw: bytes) -> None:
        try:
            stamp, names, position = self._ms_reader.read(raw)
            velocity = self._ms_rate_reader.read(raw)[2]
        except ValueError as exc:
            self.sup.reject("rejected_motor_states", f"motor_states refused: {exc}")
            return
        self.sup.on_motor_state(stamp or self._now(), names, position, velocity)

    def _on_timer(self) -> None:
        if not self._active:
            return
        cmd = self.sup.on_timer(self._now())
        if cmd is not None:
            self._emit(cmd)

    def _on_trajectory(self, raw: bytes) -> None:
        """The serialized message only: parsing and checking a long trajectory happen on the
        trajectory thread, never on the control path (a 100,000-point message takes ~10 ms)."""
        self._traj_job = self._traj_jobs.submit(self._prepare_trajectory, raw, self._now())

    def trajectory_busy(self) -> bool:
        """A received trajectory is still being prepared (tests in simulated time wait for it)."""
        return self._traj_job is not None and not self._traj_job.done()

    def _prepare_trajectory(self, raw: bytes, received: int) -> None:
        try:
            msg = parse_trajectory(raw, MAX_TRAJECTORY_POINTS)
        except ValueError as exc:
            self.sup.reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        stamp, n = msg.stamp, len(msg.times)
        if self.sup.known_trajectory(stamp, n):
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
            self.sup.reject("rejected_trajectories", f"reference_trajectory refused, keeping the current one: {exc}")
            return
        self.sup.offer(traj, stamp or received, (stamp, n))  # taken over by the next tick

    def _emit(self, cmd: Command) -> None:
        """Publish a command: the law's with its reference and signals, or zero torque."""
        torque, ref, state = self._tpl
        u = cmd.u.tolist()
        if self._sink is None:
            self.pub_torque.publish(torque.fill(cmd.stamp, u))
        else:
            self._sink(cmd.stamp, u)  # the driver core: on the bus before anything is published
            self._emitted += 1
            if (cmd.zero or self._emitted % self._monitor_every == 0) and self.pub_torque.get_subscription_count():
                self.pub_torque.publish(torque.fill(cmd.stamp, u))
        if cmd.zero or cmd.q_r is None or cmd.dq_r is None or cmd.ddq_r is None:
            return
        if self.pub_ref.get_subscription_count():
            self.pub_ref.publish(ref.fill(cmd.stamp, cmd.q_r.tolist(), cmd.dq_r.tolist(), cmd.ddq_r.tolist()))
        if self.pub_state.get_subscription_count():
            self.pub_state.publish(state.fill(0, self.sup.ctrl.signal_values()))
        self._stats.latency((self._now() - cmd.stamp) * 1e-9)  # joint_states stamp -> torque published

    def _on_watchdog(self) -> None:
        if not self._active:
            return
        cmd = self.sup.on_watchdog(self._now())
        if cmd is not None:
            self._emit(cmd)

    def destroy_node(self) -> None:
        """Wait for a trajectory being processed off the loop, then destroy the node."""
        self._traj_jobs.shutdown(wait=True, cancel_futures=True)
        self.writer.close()
        super().destroy_node()

    def on_shutdown(self, state: State | None = None) -> TransitionCallbackReturn:
        """Shutdown from any state (the lifecycle's, or the executable's end): zero torque before
        the node goes, and the loop statistics written if asked."""
        self._emit(self.sup.zero(self._now(), "shutting down", fault=False))
        self._active = False
        write_stats(self, self._stats, {k: float(v) for k, v in self.counts.items()})
        return TransitionCallbackReturn.SUCCESS

    def _on_diagnostics(self) -> None:
        fault = self.sup.fault
        level = ERROR if fault else (WARN if self._stats.misses else OK)
        values = [("controller", self.sup.cfg.controller), *self._stats.window()]
        values += [(k, str(v)) for k, v in self.counts.items()]
        values.append(("watchdog", fault or "ok"))
        values.append(("guard", self.sup.tripped or "ok"))
        kicks = self.sup.kicks
        values.append(("kicks", ",".join(str(n) for n in kicks.count) if kicks.params.on else "off"))
        values += self.writer.values()
        self.pub_diag.publish(diagnostic(self, "controller: loop", level, fault or "running", values))


def main(args: list[str] | None = None) -> int:
    """The `controller_node` entry point."""
    return run(lambda: ControllerNode(), args)


if __name__ == "__main__":
    sys.exit(main())
