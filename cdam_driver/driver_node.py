"""`driver_node`: joint torques to RoboMaster C610 currents over CAN, feedback to motor states.

Subscribes `torque_command` (sensor_msgs/JointState, effort in N·m at the joint, matched by
name) and sends one command frame per period from the latest valid command, with explicit sends
from a loop thread with absolute deadlines (never the kernel's cyclic broadcast manager, which
would keep sending the last current if this process stalled). Feedback frames become
`motor_states` (position, velocity, effort in joint units; the position is zero at start-up or
after `~/home`, the rotor encoder not being absolute).

With `publish_joint_states: true` (a rig without joint encoders) it also publishes
`joint_states` from the motor feedback: position = motor-side angle + `joint_offsets` (the joint
angles at start-up or `~/home`), stamped with the oldest feedback it holds.

Zero current goes out when the command is older than `command_timeout`, non-finite or names an
unknown joint; to a motor whose feedback has been missing for `feedback_timeout` (marked
offline, ERROR diagnostic, until feedback returns); while `enabled` is false; and on shutdown,
before the bus is closed. The rules and conversions are `cdam_driver.core.DriverCore`'s; this
node is its shell on the network and the bus.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from cdam_common.node import (
    ERROR,
    LOOP_KINDS,
    OK,
    SENSOR_QOS,
    NodeClock,
    SinglePublisher,
    Writer,
    answer_every_transition,
    check_overrides,
    declare_autostart,
    declare_dataclass,
    declare_realtime,
    declare_stats,
    diagnostic,
    live_parameters,
    read_dataclass,
    run,
    start_loop,
    start_managed,
    write_stats,
)
from cdam_common.schema import check, live_names, param
from cdam_common.timing import LoopStats
from cdam_common.wire import MAX_STAMP_LEAD, JointStateReader, joint_state_template
from cdam_driver.bus import INTERFACES, open_bus, to_frame, to_message
from cdam_driver.c610 import CURRENT_LIMIT, MAX_TRANSMISSION, TORQUE_CONSTANT, Frame
from cdam_driver.core import DEFAULT_RULES, DriverCore, Motor, frame_time
from cdam_driver.currents import MAX_COMMAND_TIMEOUT, MAX_FEEDBACK_TIMEOUT, MAX_VELOCITY_RANGE


@dataclass(frozen=True)
class DriverParameters:
    """driver_node's parameters (cdam_common.schema): the bus and the joints, read at start; the
    safety rules (cdam_driver.core.LIVE) may change at run time, within their bounds."""

    interface: str = param("socketcan", "the CAN bus", choices=INTERFACES)
    channel: str = param("can0", "CAN channel")
    joints: tuple[str, ...] = param(("joint1", "joint2"), "joint names, one per ESC", any_length=True)
    esc_ids: tuple[int, ...] = param((1, 2), "C610 ESC IDs (1-8), one per joint", lo=1, hi=8, any_length=True)
    gm6020_ids: tuple[int, ...] = param((0,), "GM6020 motor IDs on the same bus (0: none)", lo=0, hi=7, any_length=True)
    torque_constant: float = param(TORQUE_CONSTANT, "M2006 P36 torque constant at the output [N m/A]", lo=0.1, hi=0.3)
    transmission_ratio: tuple[float, ...] = param(
        (1.0, 1.0),
        f"cable reduction joint/motor output per joint, {1 / MAX_TRANSMISSION:g} to {MAX_TRANSMISSION:g}",
        lo=1 / MAX_TRANSMISSION,
        hi=MAX_TRANSMISSION,
        any_length=True,
    )
    direction: tuple[int, ...] = param((1, 1), "+1 or -1 per joint", lo=-1, hi=1, any_length=True)
    current_limit: float = param(
        DEFAULT_RULES["current_limit"],
        f"|current| limit [A], at most the C610's {CURRENT_LIMIT:g} A",
        lo=0.0,
        hi=CURRENT_LIMIT,
        live=True,
    )
    command_timeout: float = param(
        DEFAULT_RULES["command_timeout"],
        f"older torque commands give zero current [s]; a safety function: at most {MAX_COMMAND_TIMEOUT:g} s",
        lo=1e-3,
        hi=MAX_COMMAND_TIMEOUT,
        live=True,
    )
    feedback_timeout: float = param(
        DEFAULT_RULES["feedback_timeout"],
        f"a motor silent this long [s] is offline: zero current; at most {MAX_FEEDBACK_TIMEOUT:g} s",
        lo=1e-3,
        hi=MAX_FEEDBACK_TIMEOUT,
        live=True,
    )
    max_stamp_lead: float = param(
        DEFAULT_RULES["max_stamp_lead"],
        f"torque commands stamped more than this [s] ahead of the clock are refused; at most {MAX_STAMP_LEAD:g} s",
        lo=0.0,
        hi=MAX_STAMP_LEAD,
        live=True,
    )
    max_velocity: float = param(
        DEFAULT_RULES["max_velocity"],
        "a motor faster than this [rad/s, joint units] trips the motor guard: zero current, latched until "
        f"deactivate/activate or ~/reset; {MAX_VELOCITY_RANGE[0]:g} to {MAX_VELOCITY_RANGE[1]:g}",
        lo=MAX_VELOCITY_RANGE[0],
        hi=MAX_VELOCITY_RANGE[1],
        live=True,
    )
    send_rate_hz: float = param(1000.0, "command frames per second", lo=1.0, hi=2000.0)
    enabled: bool = param(DEFAULT_RULES["enabled"], "false: send zero current (deactivated)", live=True)
    loop: str = param(
        "thread",
        "how frames are sent: thread (absolute deadlines), timer (an executor timer), none (call cycle())",
        choices=LOOP_KINDS,
    )
    send_on_command: bool = param(True, "send a frame as soon as a valid command arrives (lower latency)")
    publish_joint_states: bool = param(
        False, "a rig without joint encoders: also publish joint_states from the motor feedback"
    )
    joint_offsets: tuple[float, ...] = param(
        (0.0, 0.0), "with publish_joint_states: joint angle at start-up or home [rad]", any_length=True
    )

    def __post_init__(self) -> None:
        check(self)


class DriverNode(LifecycleNode):
    """The driver node (see the module's text).

    Args:
        in_process: in `control_manager`: commands come by `take_torque` calls, and
            torque_command is not subscribed (nothing on the network commands the ESCs).
    """

    def __init__(self, in_process: bool = False, **kwargs: Any) -> None:
        super().__init__("driver", **kwargs)
        answer_every_transition(self)
        declare_dataclass(self, "", DriverParameters())
        autostart = declare_autostart(self)
        declare_stats(self)
        self.realtime = declare_realtime(self)
        check_overrides(self)
        cfg = read_dataclass(self, "", DriverParameters)
        esc_ids = list(cfg.esc_ids)
        self.live = live_parameters(self, live_names(DriverParameters))
        self.core = DriverCore(
            list(cfg.joints),
            esc_ids,
            list(cfg.transmission_ratio),
            list(cfg.direction),
            list(cfg.joint_offsets),
            [v for v in cfg.gm6020_ids if v != 0],
            cfg.torque_constant,
            self.live,
            self._log,
            cfg.send_on_command,
        )
        self.joints = self.core.joints
        self.period = 1.0 / cfg.send_rate_hz
        self._interface, self._channel = cfg.interface, cfg.channel
        self._closed = False
        self.bus: Any = None  # opened by configure, closed by cleanup and shutdown
        self.transition_error = ""  # why the last lifecycle transition failed
        self.now_ns: Callable[[], int] = NodeClock(self)
        # Serialized once, rewritten in place for each message (cdam_common.wire.Template)
        self._motor_tpl = joint_state_template(self.joints, len(self.joints), len(self.joints), len(self.joints))
        # Every write off the loop's thread and without the GIL: a DDS write that blocks (a reader
        # joining) must not hold up the frames (cdam_common.node.Writer).
        self.writer = Writer(self, queued=True)
        self.pub_motor = self.writer.publisher(JointState, "motor_states", SENSOR_QOS)
        self.pub_joints = None
        if cfg.publish_joint_states:
            self._joint_tpl = joint_state_template(self.joints, len(self.joints), len(self.joints), 0)
            self.pub_joints = self.writer.publisher(JointState, "joint_states", SENSOR_QOS)
        self.pub_diag = self.writer.publisher(DiagnosticArray, "/diagnostics", 10)
        self._cmd_reader = JointStateReader("effort")
        # One commander: a second torque_command publisher (another controller, a replay, a peer
        # on the domain) is a fault, not a second voice the ESCs follow in turn.
        self.commanders: SinglePublisher | None = None
        if not in_process:
            self.commanders = SinglePublisher(self, JointState, "torque_command", self._on_torque, SENSOR_QOS)
        # control_manager's hooks, called in each period after the feedback is taken
        self.on_feedback: Callable[[int, list[str], list[float], list[float]], None] | None = None
        self.on_joint_positions: Callable[[int, list[str], list[float]], None] | None = None
        self.create_service(Trigger, "~/home", self._on_home)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diag_last: tuple[float, dict[str, int]] | None = None
        self.create_timer(1.0, self._on_diagnostics)
        self.stats = LoopStats(self.period)
        self._loop_kind = cfg.loop
        self.ticks_on_executor = self._loop_kind == "timer"  # cdam_common.node.run sets that thread up
        self._loop: Any = None
        if self._loop_kind == "timer":  # one timer for the node's life: it cycles while active
            start_loop(self, "timer", self.period, self._on_timer, "c610-loop")
        self.get_logger().info(
            f"{self._interface}:{self._channel}, ESCs {esc_ids} for {self.joints}, {1 / self.period:g} Hz"
        )
        if autostart:
            start_managed(self)

    # The core's state, as the node's (diagnostics, tests, sim_rig).
    @property
    def motors(self) -> list[Motor]:
        """The motors' states, in joint order."""
        return self.core.motors

    @property
    def counts(self) -> Counter[str]:
        """Events counted by name (commands taken, late, refused, coalesced; saturated currents)."""
        return self.core.counts

    @property
    def refused(self) -> Counter[str]:
        """Refused inputs counted by reason."""
        return self.core.refused

    @property
    def tripped(self) -> str:
        """Why the motor guard tripped ('' while it holds)."""
        return self.core.tripped

    @property
    def last_currents(self) -> dict[int, float]:
        """The last current commanded per ESC id [A]."""
        return self.core.last_currents

    def _log(self, kind: str, text: str) -> None:
        # One call site per kind: rclpy throttles per call site.
        log = self.get_logger()
        if kind == "refused":
            log.error(text, throttle_duration_sec=1.0)
        elif kind == "guard":
            log.error(text)
        else:
            log.error(text, throttle_duration_sec=1.0)

    # --- the lifecycle (ros2_control's hardware components: configure opens, activate sends) ----
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Open the bus."""
        try:
            self.bus = open_bus(self._interface, self._channel)
        except (ValueError, OSError) as exc:
            self.transition_error = str(exc)
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Start sending: commands take effect, the loop runs."""
        self.core.activate()
        if self._loop_kind == "thread":
            self._loop = start_loop(self, "thread", self.period, self.cycle, "c610-loop", self.realtime)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Zero current to every ESC, then stop sending; the bus stays open."""
        self._stop_sending()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Close the bus."""
        self._close_bus()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        """An error in any transition: zero current, the bus closed, back to unconfigured."""
        self._stop_sending()
        self._close_bus()
        return TransitionCallbackReturn.SUCCESS

    def _stop_sending(self) -> None:
        zero = self.core.deactivate()
        if self._loop is not None:
            self._loop.stop()
            self._loop = None
        if self.bus is not None:
            with self.core.send_lock:
                self._put(zero)

    def _close_bus(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _on_timer(self) -> None:
        if self.core.active:
            self.cycle()

    # --- commands ---------------------------------------------------------------------------
    def _on_torque(self, raw: bytes) -> None:
        """A serialized torque_command (read at its offsets when its layout is the last one's);
        ignored unless the driver is active."""
        now = self.now_ns()
        problem = ""
        try:
            stamp, names, effort = self._cmd_reader.read(raw)
        except ValueError as exc:
            stamp, names, effort, problem = 0, [], [], str(exc)
        if not problem and self._commanders_problem():
            problem = self._commanders_problem()
            self.counts["commands_second_publisher"] += 1
        if self.core.command(stamp, names, effort, now, problem):
            with self.core.send_lock:
                self._send_latest(now)

    def take_torque(self, stamp: int, torque: list[float]) -> None:
        """A command in-process (control_manager): the same checks as a torque_command message,
        and its frame on the bus at once."""
        now = self.now_ns()
        if self.core.command(stamp, self.joints, torque, now):
            with self.core.send_lock:
                self._send_latest(now)

    def _commanders_problem(self) -> str:
        return self.commanders.problem if self.commanders is not None else ""

    def _send_latest(self, now: int) -> None:
        """Send the current frame (the caller holds the send lock); the first time a command goes
        out, record its latency from the stamp of the joint state it was computed from to the
        frame on the bus."""
        frames, stamp = self.core.frames(now, self._commanders_problem())
        self._put(frames)
        if stamp:
            self.stats.latency((now - stamp) * 1e-9)

    def currents(self, now: int) -> dict[int, float]:
        """The current to send to each ESC now [A], with every zeroing rule applied."""
        return self.core.currents(now, self._commanders_problem())

    # --- the bus ----------------------------------------------------------------------------
    def receive(self) -> int:
        """Decode every frame waiting on the bus; returns how many feedback frames were taken."""
        now = self.now_ns()
        taken = 0
        while True:
            try:
                msg = self.bus.recv(0.0)
            except Exception as exc:  # a bus that fails must not stop the loop
                self.counts["bus_errors"] += 1
                self.get_logger().error(f"CAN receive failed: {exc}", throttle_duration_sec=1.0)
                return taken
            if msg is None:
                return taken
            taken += self.core.feedback(to_frame(msg), frame_time(msg.timestamp, now))

    def _put(self, frames: list[Frame]) -> None:
        for frame in frames:
            try:
                self.bus.send(to_message(frame), timeout=0.001)
                self.counts["frames_out"] += 1
            except Exception as exc:
                self.counts["bus_errors"] += 1
                self.get_logger().error(f"CAN send failed: {exc}", throttle_duration_sec=1.0)

    def cycle(self, sampled: int | None = None) -> None:
        """One period: take feedback, send the command frame unless a command already went out
        since the last period (and only while active), publish motor_states, stamped `sampled`
        where the caller knows when the feedback was sampled (sim_rig's lockstep: the simulated
        period's stamp, the joint encoders' too), else with the oldest feedback in them (its
        frame's receive time, `frame_time`; now until every ESC has reported). Nothing without a
        bus (unconfigured)."""
        if self.bus is None:
            return
        self.receive()
        now = self.now_ns()
        held = self.core.feedback_stamp()
        stamp = sampled if sampled is not None else held if held is not None else now
        self.stats.tick(time.monotonic())
        motors = self.core.motors
        velocity = [m.velocity for m in motors]
        if self.on_feedback is not None:
            self.on_feedback(stamp, self.joints, [m.position for m in motors], velocity)
        # The motor side through the cable, offset to the joint's angle at start-up, stamped with
        # the oldest feedback in it: a silent ESC ages the stamp, and the controller's state
        # watchdog sees it as it would silent joint encoders; a repeat is dropped there.
        joints = self.core.joint_positions() if self.pub_joints is not None else None
        if joints is not None and self.on_joint_positions is not None:
            self.on_joint_positions(joints[0], self.joints, joints[1])  # the law's tick: its frame goes out
        if self.core.on_cycle() and self.core.active:
            with self.core.send_lock:
                self._send_latest(now)
        if self.pub_motor.get_subscription_count():  # only what someone reads
            raw = self._motor_tpl.fill(stamp, [m.position for m in motors], velocity, [m.effort for m in motors])
            self.pub_motor.publish(raw)
        if joints is not None and self.pub_joints is not None and self.pub_joints.get_subscription_count():
            self.pub_joints.publish(self._joint_tpl.fill(joints[0], joints[1], velocity))

    def on_shutdown(self, state: State | None = None) -> TransitionCallbackReturn:
        """Shutdown, from any state (the lifecycle's transition, the executable's end, or
        destroy_node): zero current to every ESC, the bus closed, the statistics written. Once."""
        if self._closed:
            return TransitionCallbackReturn.SUCCESS
        self._closed = True
        self.core.stop_commanding()
        self._stop_sending()
        self._close_bus()
        write_stats(self, self.stats, {k: float(v) for k, v in self.counts.items()})
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Stop the loop thread and release the bus, then destroy the node."""
        self.on_shutdown()  # no loop thread may outlive its node, and the bus is released
        self.writer.close()
        super().destroy_node()

    # --- services and diagnostics -----------------------------------------------------------
    def _on_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = True
        response.message = self.core.home()
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """`~/reset`: clear a tripped motor guard; commands take effect again."""
        why = self.core.reset()
        if why:
            self.get_logger().warning(f"motor guard reset (was: {why})")
        response.success = True
        response.message = f"motor guard cleared (was: {why})" if why else "the motor guard has not tripped"
        return response

    def _on_diagnostics(self) -> None:
        offline = self.core.offline()
        problem = self.core.command_problem
        faults = [f"offline: {offline}"] if offline else []
        faults += [w for w in (self.tripped, self._commanders_problem()) if w]
        level = ERROR if faults else OK
        text = "; ".join(faults) if faults else (problem or "running")
        values = [(k, str(v)) for k, v in sorted(self.counts.items())] + self.stats.window()
        now = time.monotonic()
        if self._diag_last is not None:
            dt = now - self._diag_last[0]
            for key in ("frames_in", "frames_out"):
                values.append((f"{key}_per_s", f"{(self.counts[key] - self._diag_last[1][key]) / dt:.1f}"))
        # A Counter copy, not a dict: a key never counted yet (no frame in) must read as 0.
        self._diag_last = (now, self.counts.copy())
        values += [(f"refused_{k}", str(v)) for k, v in sorted(self.refused.items())]
        lifecycle = "active" if self.core.active else ("inactive" if self.bus is not None else "unconfigured")
        values += [("command", problem or "ok"), ("offline", ",".join(offline) or "none"), ("lifecycle", lifecycle)]
        commanders = "in-process" if self.commanders is None else str(self.commanders.count)
        values += [("guard", self.tripped or "ok"), ("commanders", commanders), *self.writer.values()]
        self.pub_diag.publish(diagnostic(self, "driver: C610 bus", level, text, values))


def main(args: list[str] | None = None) -> int:
    """The `driver_node` entry point."""
    return run(lambda: DriverNode(), args)


if __name__ == "__main__":
    sys.exit(main())
