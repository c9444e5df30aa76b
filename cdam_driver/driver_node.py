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
before the bus is closed.

Conversions (joint side ↔ C610): current = direction · τ / (torque_constant · transmission_ratio);
q = direction · rotor counts / 8192 · 2π / (36 · transmission_ratio).
"""

from __future__ import annotations

import sys
import threading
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
    OK,
    SENSOR_QOS,
    SinglePublisher,
    answer_every_transition,
    check_loop_kind,
    check_overrides,
    declare_autostart,
    declare_realtime,
    declare_stats,
    describe,
    diagnostic,
    live_parameters,
    run,
    set_stamp,
    start_loop,
    start_managed,
    write_stats,
)
from cdam_common.timing import LoopStats
from cdam_common.wire import JointStateReader
from cdam_driver.bus import open_bus, to_frame, to_message
from cdam_driver.c610 import (
    COMMAND_IDS,
    CURRENT_LIMIT,
    MAX_TRANSMISSION,
    TORQUE_CONSTANT,
    C610Error,
    MultiTurn,
    decode_feedback,
    encode_currents,
)
from cdam_driver.currents import (
    MAX_COMMAND_TIMEOUT,
    MAX_FEEDBACK_TIMEOUT,
    MAX_STAMP_LEAD,
    MAX_VELOCITY_RANGE,
    STALE,
    FrameRule,
    MotorLink,
    check_command,
    check_joints,
    command_fresh,
    command_rank,
    esc_currents,
    joint_effort,
    motor_online,
    overspeed,
)


@dataclass
class Motor:
    joint: str
    esc_id: int
    ratio: float
    direction: int
    counter: MultiTurn
    position: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0
    last_feedback: int | None = None  # ns, driver clock
    online: bool = False


class DriverNode(LifecycleNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("driver", **kwargs)
        answer_every_transition(self)
        p = self.declare_parameter
        p("interface", "socketcan", describe("socketcan | virtual | inprocess", True))
        p("channel", "can0", describe("CAN channel", True))
        p("joints", ["joint1", "joint2"], describe("joint names, one per ESC", True))
        p("esc_ids", [1, 2], describe("C610 ESC IDs (1-8), one per joint", True))
        p("gm6020_ids", [0], describe("GM6020 motor IDs on the same bus (0: none)", True))
        p(
            "torque_constant",
            TORQUE_CONSTANT,
            describe("M2006 P36 torque constant at the output [N m/A]", True, 0.1, 0.3),
        )
        p(
            "transmission_ratio",
            [1.0, 1.0],
            describe(
                f"cable reduction joint/motor output per joint, {1 / MAX_TRANSMISSION:g} to {MAX_TRANSMISSION:g}",
                True,
            ),
        )
        p("direction", [1, 1], describe("+1 or -1 per joint", True))
        p(
            "current_limit",
            CURRENT_LIMIT,
            describe(f"|current| limit [A], at most the C610's {CURRENT_LIMIT:g} A", False, 0.0, CURRENT_LIMIT),
        )
        p(
            "command_timeout",
            0.05,
            describe(
                f"older torque commands give zero current [s]; a safety function: at most {MAX_COMMAND_TIMEOUT:g} s",
                False,
                1e-3,
                MAX_COMMAND_TIMEOUT,
            ),
        )
        p(
            "feedback_timeout",
            0.1,
            describe(
                f"a motor silent this long [s] is offline: zero current; at most {MAX_FEEDBACK_TIMEOUT:g} s",
                False,
                1e-3,
                MAX_FEEDBACK_TIMEOUT,
            ),
        )
        p(
            "max_stamp_lead",
            0.05,
            describe(
                "torque commands stamped more than this [s] ahead of the clock are refused; "
                f"at most {MAX_STAMP_LEAD:g} s",
                False,
                0.0,
                MAX_STAMP_LEAD,
            ),
        )
        p(
            "max_velocity",
            40.0,
            describe(
                "a motor faster than this [rad/s, joint units] trips the motor guard: zero current, latched until "
                f"deactivate/activate or ~/reset; {MAX_VELOCITY_RANGE[0]:g} to {MAX_VELOCITY_RANGE[1]:g}",
                False,
                *MAX_VELOCITY_RANGE,
            ),
        )
        p("send_rate_hz", 1000.0, describe("command frames per second", True, 1.0, 2000.0))
        p("enabled", True, describe("false: send zero current (deactivated)"))
        p(
            "loop",
            "thread",
            describe("thread (absolute deadlines) | timer (an executor timer) | none (call cycle())", True),
        )
        p("send_on_command", True, describe("send a frame as soon as a valid command arrives (lower latency)", True))
        p(
            "publish_joint_states",
            False,
            describe("a rig without joint encoders: also publish joint_states from the motor feedback", True),
        )
        p(
            "joint_offsets",
            [0.0, 0.0],
            describe("with publish_joint_states: joint angle at start-up or home [rad]", True),
        )
        autostart = declare_autostart(self)
        declare_stats(self)
        self.realtime = declare_realtime(self)
        check_overrides(self)
        g = self.get_parameter
        self.joints = [str(j) for j in g("joints").value]
        esc_ids = [int(v) for v in g("esc_ids").value]
        gm = [int(v) for v in g("gm6020_ids").value if int(v) != 0]
        ratios = [float(v) for v in g("transmission_ratio").value]
        directions = [int(v) for v in g("direction").value]
        self.joint_offsets = [float(v) for v in g("joint_offsets").value]
        check_joints(self.joints, esc_ids, ratios, directions, self.joint_offsets, gm)
        rows = zip(self.joints, esc_ids, ratios, directions, strict=True)
        self.motors = [Motor(j, e, r, d, MultiTurn(r, d)) for j, e, r, d in rows]
        self._by_esc = {m.esc_id: m for m in self.motors}
        self._links = [MotorLink(m.esc_id, m.direction, m.ratio) for m in self.motors]
        self._index = {m.esc_id: i for i, m in enumerate(self.motors)}
        self.kt = float(g("torque_constant").value)
        self.period = 1.0 / float(g("send_rate_hz").value)
        self._interface, self._channel = str(g("interface").value), str(g("channel").value)
        self._closed = False
        self.bus: Any = None  # opened by configure, closed by cleanup and shutdown
        self._active = False  # sending (activate) or not
        self.transition_error = ""  # why the last lifecycle transition failed
        self.now_ns: Callable[[], int] = lambda: self.get_clock().now().nanoseconds
        self._lock = threading.Lock()
        self._torque = [0.0] * len(self.motors)
        self._cmd_received: int | None = None
        self._cmd_stamp = 0  # of the command not yet sent (its latency is measured once)
        self._cmd_in_force = 0  # rank (command_rank) of the command in force
        self._cmd_problem = "no command yet"
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.last_currents: dict[int, float] = {}
        self.live = live_parameters(
            self, ["command_timeout", "enabled", "current_limit", "feedback_timeout", "max_stamp_lead", "max_velocity"]
        )
        self.tripped = ""  # why the motor guard tripped; "" while it holds
        self._motor_msg = JointState()
        self._motor_msg.name = self.joints
        self.pub_motor = self.create_publisher(JointState, "motor_states", SENSOR_QOS)
        self.pub_joints = None
        if bool(g("publish_joint_states").value):
            self._joint_msg = JointState()
            self._joint_msg.name = self.joints
            self.pub_joints = self.create_publisher(JointState, "joint_states", SENSOR_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._cmd_reader = JointStateReader("effort")
        # One commander: a second torque_command publisher (another controller, a replay, a peer
        # on the domain) is a fault, not a second voice the ESCs follow in turn.
        self.commanders = SinglePublisher(self, JointState, "torque_command", self._on_torque, SENSOR_QOS)
        self.create_service(Trigger, "~/home", self._on_home)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._diag_last: tuple[float, dict[str, int]] | None = None
        self.create_timer(1.0, self._on_diagnostics)
        self._send_lock = threading.Lock()
        self._frames = FrameRule()
        self._send_on_command = bool(g("send_on_command").value)
        self.stats = LoopStats(self.period)
        self._loop_kind = str(g("loop").value)
        check_loop_kind(self._loop_kind)
        self.ticks_on_executor = self._loop_kind == "timer"  # cdam_common.node.run sets that thread up
        self._loop: Any = None
        if self._loop_kind == "timer":  # one timer for the node's life: it cycles while active
            start_loop(self, "timer", self.period, self._on_timer, "c610-loop")
        self.get_logger().info(
            f"{self._interface}:{self._channel}, ESCs {esc_ids} for {self.joints}, {1 / self.period:g} Hz"
        )
        if autostart:
            start_managed(self)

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
        with self._lock:  # a command from before activation is not one to act on
            self._cmd_received, self._cmd_problem = None, "no command since activation"
            self._torque = [0.0] * len(self.motors)
            self._cmd_in_force = 0
        self.tripped = ""
        self._active = True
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
        self._active = False
        if self._loop is not None:
            self._loop.stop()
            self._loop = None
        if self.bus is not None:
            with self._send_lock:
                for _ in range(3):
                    self.send(dict.fromkeys(self._by_esc, 0.0))

    def _close_bus(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _on_timer(self) -> None:
        if self._active:
            self.cycle()

    # --- commands ---------------------------------------------------------------------------
    def _on_torque(self, raw: bytes) -> None:
        """A serialized torque_command (read at its offsets when its layout is the last one's);
        ignored unless the driver is active."""
        if not self._active:
            self.counts["commands_while_inactive"] += 1
            return
        now = self.now_ns()
        try:
            stamp, names, effort = self._cmd_reader.read(raw)
        except ValueError as exc:
            stamp, tau, problem = 0, [], str(exc)
        else:
            tau, problem = check_command(
                stamp, names, effort, self.joints, now, self._timeout(), float(self.live["max_stamp_lead"])
            )
        if not problem and self.commanders.problem:
            problem = self.commanders.problem
            self.counts["commands_second_publisher"] += 1
        rank = command_rank(stamp, now)
        with self._lock:
            holds = not self._cmd_problem and command_fresh(self._cmd_received, now, self._timeout())
            if holds and stamp and (problem == STALE or (not problem and rank < self._cmd_in_force)):
                # Late: the command in force is fresher and still holds; the timeout zeroes it.
                self.counts["commands_late"] += 1
                return
            if problem:
                self._torque = [0.0] * len(self.motors)  # in doubt: zero until a valid command
                self._cmd_problem = problem
                self.counts["commands_refused"] += 1
            else:
                self._torque = tau
                self._cmd_received = now
                self._cmd_stamp = stamp
                self._cmd_in_force = rank
                self._cmd_problem = ""
                self.counts["commands"] += 1
        if problem:
            self.get_logger().error(f"torque_command refused, zero current: {problem}", throttle_duration_sec=1.0)
        if self._send_on_command:
            with self._send_lock:
                if self._frames.on_command():
                    self._send_latest(now)
                else:
                    self.counts["commands_coalesced"] += 1

    def _send_latest(self, now: int) -> None:
        """Send the current frame; the first time a command goes out, record its latency from the
        stamp of the joint state it was computed from to the frame on the bus."""
        self.send(self.currents(now))
        stamp = self._cmd_stamp
        if stamp:
            self.stats.latency((now - stamp) * 1e-9)
            self._cmd_stamp = 0

    def _timeout(self) -> float:
        return float(self.live["command_timeout"])

    def currents(self, now: int) -> dict[int, float]:
        """The current to send to each ESC now [A], with every zeroing rule applied."""
        live = self.live
        enabled, limit, fb_timeout = (
            bool(live["enabled"]),
            float(live["current_limit"]),
            float(live["feedback_timeout"]),
        )
        with self._lock:
            fresh = command_fresh(self._cmd_received, now, self._timeout())
            if not fresh and not self._cmd_problem:
                self._cmd_problem = "command timed out"
            if self.commanders.problem and not self._cmd_problem:
                self._cmd_problem = self.commanders.problem
            torque = list(self._torque) if fresh and not self._cmd_problem and not self.tripped else None
        for m in self.motors:
            m.online = motor_online(m.last_feedback, now, fb_timeout)
        out, clipped = esc_currents(torque, self._links, [m.online for m in self.motors], self.kt, limit, enabled)
        self.counts["saturated"] += clipped
        return out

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
            self.counts["frames_in"] += 1
            frame = to_frame(msg)
            if not frame.is_error_frame and frame.arbitration_id in COMMAND_IDS and not frame.is_extended_id:
                continue  # another host's command frames (or our own echo): not feedback
            try:
                fb = decode_feedback(frame, self._by_esc)
            except C610Error as exc:
                self.refused[exc.reason] += 1
                continue
            m = self._by_esc[fb.esc_id]
            m.position = m.counter.update(fb.angle)
            m.velocity = m.counter.velocity(fb.rpm)
            m.effort = joint_effort(fb.current_ma, self._links[self._index[fb.esc_id]], self.kt)
            m.last_feedback = now
            taken += 1
            if not self.tripped:
                why = overspeed(m.joint, m.velocity, float(self.live["max_velocity"]))
                if why:
                    self.tripped = why
                    self.counts["guard_trips"] += 1
                    self.get_logger().error(why)

    def send(self, currents: dict[int, float]) -> None:
        try:
            cmd = encode_currents(currents)
        except C610Error as exc:  # cannot happen with finite, limited currents; zero if it does
            self.get_logger().error(f"encode failed, sending zero: {exc}")
            cmd = encode_currents(dict.fromkeys(currents, 0.0))
        if cmd.saturated:
            self.counts["saturated"] += len(cmd.saturated)
        for frame in cmd.frames:
            try:
                self.bus.send(to_message(frame), timeout=0.001)
                self.counts["frames_out"] += 1
            except Exception as exc:
                self.counts["bus_errors"] += 1
                self.get_logger().error(f"CAN send failed: {exc}", throttle_duration_sec=1.0)
        self.last_currents = currents

    def cycle(self) -> None:
        """One period: take feedback, send the command frame unless a command already went out
        since the last period (and only while active), publish motor_states. Nothing without a
        bus (unconfigured)."""
        if self.bus is None:
            return
        self.receive()
        now = self.now_ns()
        self.stats.tick(time.monotonic())
        with self._send_lock:
            if self._frames.on_cycle() and self._active:
                self._send_latest(now)
        msg = self._motor_msg  # reused: publish serialises it at once
        set_stamp(msg.header.stamp, now)
        msg.position = [m.position for m in self.motors]
        msg.velocity = [m.velocity for m in self.motors]
        msg.effort = [m.effort for m in self.motors]
        self.pub_motor.publish(msg)
        if self.pub_joints is not None and all(m.last_feedback is not None for m in self.motors):
            # The motor side through the cable, offset to the joint's angle at start-up, stamped
            # with the oldest feedback in it: a silent ESC ages the stamp, and the controller's
            # state watchdog sees it as it would silent joint encoders; a repeat is dropped there.
            js = self._joint_msg
            set_stamp(js.header.stamp, min(int(m.last_feedback or 0) for m in self.motors))
            js.position = [m.position + off for m, off in zip(self.motors, self.joint_offsets, strict=True)]
            js.velocity = msg.velocity
            self.pub_joints.publish(js)

    def on_shutdown(self, state: State | None = None) -> TransitionCallbackReturn:
        """Shutdown, from any state (the lifecycle's transition, the executable's end, or
        destroy_node): zero current to every ESC, the bus closed, the statistics written. Once."""
        if self._closed:
            return TransitionCallbackReturn.SUCCESS
        self._closed = True
        with self._send_lock:
            self._send_on_command = False
        self._stop_sending()
        self._close_bus()
        write_stats(self, self.stats, {k: float(v) for k, v in self.counts.items()})
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self.on_shutdown()  # no loop thread may outlive its node, and the bus is released
        super().destroy_node()

    # --- services and diagnostics -----------------------------------------------------------
    def _on_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        for m in self.motors:
            m.counter.home()
            m.position = 0.0
        response.success = True
        response.message = f"position of {self.joints} is now zero"
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """`~/reset`: clear a tripped motor guard; commands take effect again."""
        why = self.tripped
        self.tripped = ""
        if why:
            self.get_logger().warning(f"motor guard reset (was: {why})")
        response.success = True
        response.message = f"motor guard cleared (was: {why})" if why else "the motor guard has not tripped"
        return response

    def _on_diagnostics(self) -> None:
        offline = [m.joint for m in self.motors if not m.online]
        with self._lock:
            problem = self._cmd_problem
        faults = [f"offline: {offline}"] if offline else []
        faults += [w for w in (self.tripped, self.commanders.problem) if w]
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
        lifecycle = "active" if self._active else ("inactive" if self.bus is not None else "unconfigured")
        values += [("command", problem or "ok"), ("offline", ",".join(offline) or "none"), ("lifecycle", lifecycle)]
        values += [("guard", self.tripped or "ok"), ("commanders", str(self.commanders.count))]
        self.pub_diag.publish(diagnostic(self, "driver: C610 bus", level, text, values))


def main(args: list[str] | None = None) -> int:
    return run(lambda: DriverNode(), args)


if __name__ == "__main__":
    sys.exit(main())
