"""The driver without ROS: C610 feedback frames in, command frames out, with every rule of
`driver_node` (docs/driver.md): torque commands checked and ranked, the command timeout, the
offline rule, the current limit, the motor guard, zero on any doubt. It takes frames and times
(ns on the caller's clock) and returns frames and motor states; it knows nothing of rclpy or
python-can. `driver_node` is its shell on the network; `control_manager` calls it from its loop.

Conversions (joint side ↔ C610): current = direction · τ / (torque_constant · transmission_ratio);
q = direction · rotor counts / 8192 · 2π / (36 · transmission_ratio).
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from cdam_driver.c610 import (
    COMMAND_IDS,
    CURRENT_LIMIT,
    C610Error,
    Frame,
    MultiTurn,
    decode_feedback,
    encode_currents,
)
from cdam_driver.currents import (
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

# The rules a user may change at run time, with their defaults (driver_node's live parameters).
DEFAULT_RULES: dict[str, Any] = {
    "command_timeout": 0.05,  # s
    "enabled": True,
    "current_limit": CURRENT_LIMIT,  # A
    "feedback_timeout": 0.1,  # s
    "max_stamp_lead": 0.05,  # s
    "max_velocity": 40.0,  # rad/s, joint units
}
LIVE = tuple(DEFAULT_RULES)

# A frame's own receive time is its feedback's where it reads on the caller's clock (SocketCAN's
# kernel stamp and python-can's virtual bus read the system clock, as ROS time does); another
# base (an adapter's hardware counter, simulated time) lies far from it and gives way to the time
# the frame was read. Within the window a frame is as old as its stamp says.
FRAME_CLOCK_WINDOW = 1.0  # s before the read
FRAME_CLOCK_LEAD = 0.001  # s after it: frames that arrived while a read was draining the bus


def frame_time(timestamp: float, now: int) -> int:
    """When a frame its interface stamped `timestamp` [s] arrived, read at `now` [ns on the
    caller's clock]: its stamp where that lies from FRAME_CLOCK_WINDOW before `now` to
    FRAME_CLOCK_LEAD after it (never later than `now`), else `now`."""
    if not (math.isfinite(timestamp) and abs(timestamp) < 1e12):  # (a garbled stamp, or none)
        return now
    t = round(timestamp * 1e9)
    if now - round(FRAME_CLOCK_WINDOW * 1e9) <= t <= now + round(FRAME_CLOCK_LEAD * 1e9):
        return min(t, now)
    return now


@dataclass
class Motor:
    """One ESC and its motor, in joint units: the position is zero at start-up or `home()`."""

    joint: str
    esc_id: int
    ratio: float
    direction: int
    counter: MultiTurn
    position: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0
    last_feedback: int | None = None  # ns
    online: bool = False


class DriverCore:
    """The C610 bus's rules for `joints`, one ESC each.

    Args:
        joints, esc_ids, ratios, directions: one per motor (`check_joints` checks them).
        joint_offsets: the joint angle at start-up or home [rad], for `joint_positions`.
        gm6020_ids: GM6020 motors on the same bus (their IDs must not collide).
        torque_constant: at the M2006 P36's output [N m/A].
        live: the rules of `LIVE`, read on every use (the node keeps the mapping current).
        log: `log(kind, text)`, kind one of "refused", "guard", "encode"; errors, to be throttled.
        send_on_command: a valid command's frame goes out as it arrives (`FrameRule`), not
            only with the period's cycle.

    Thread safety: commands may arrive on one thread while another receives and sends; the
    command state is behind a lock and the frame rule behind another.
    """

    def __init__(
        self,
        joints: Sequence[str],
        esc_ids: Sequence[int],
        ratios: Sequence[float],
        directions: Sequence[int],
        joint_offsets: Sequence[float],
        gm6020_ids: Sequence[int],
        torque_constant: float,
        live: Mapping[str, Any],
        log: Callable[[str, str], None] = lambda kind, text: None,
        send_on_command: bool = True,
    ) -> None:
        self.joints = [str(j) for j in joints]
        self.joint_offsets = [float(v) for v in joint_offsets]
        check_joints(self.joints, list(esc_ids), list(ratios), list(directions), self.joint_offsets, list(gm6020_ids))
        rows = zip(self.joints, esc_ids, ratios, directions, strict=True)
        self.motors = [Motor(j, int(e), float(r), int(d), MultiTurn(float(r), int(d))) for j, e, r, d in rows]
        self._by_esc = {m.esc_id: m for m in self.motors}
        self._links = [MotorLink(m.esc_id, m.direction, m.ratio) for m in self.motors]
        self._index = {m.esc_id: i for i, m in enumerate(self.motors)}
        self.kt = float(torque_constant)
        self.live = live
        self._log = log
        self._lock = threading.Lock()
        self.send_lock = threading.Lock()  # the frame rule, and one frame on the bus at a time
        self._frames = FrameRule()
        self.send_on_command = send_on_command
        self._torque = [0.0] * len(self.motors)
        self._cmd_received: int | None = None
        self._cmd_stamp = 0  # of the command not yet sent (its latency is measured once)
        self._cmd_in_force = 0  # rank (command_rank) of the command in force
        self._cmd_problem = "no command yet"
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.last_currents: dict[int, float] = {}
        self.tripped = ""  # why the motor guard tripped; "" while it holds
        self.active = False  # commands take effect (activate) or not

    # --- the lifecycle ----------------------------------------------------------------------
    def activate(self) -> None:
        """Commands take effect from now; one from before is not one to act on; the guard cleared."""
        with self._lock:
            self._cmd_received, self._cmd_problem = None, "no command since activation"
            self._torque = [0.0] * len(self.motors)
            self._cmd_in_force = 0
        self.tripped = ""
        self.active = True

    def deactivate(self) -> list[Frame]:
        """Commands no longer take effect; the zero-current frames to send (three times over)."""
        self.active = False
        return self.zero_frames() * 3

    def zero_frames(self) -> list[Frame]:
        """Frames that set every ESC to zero current."""
        return list(encode_currents(dict.fromkeys(self._by_esc, 0.0)).frames)

    # --- commands ---------------------------------------------------------------------------
    def command(self, stamp: int, names: Sequence[str], effort: Sequence[float], now: int, problem: str = "") -> bool:
        """A torque command [N m at the joints] stamped `stamp` (ns), received at `now`; `problem`
        refuses it from outside (undecodable, a second publisher). A late one (older than the
        command in force, which still holds) is dropped; a refused one zeroes the current until
        the next valid one. Returns True when its frame is to go out now (`frames`)."""
        if not self.active:
            self.counts["commands_while_inactive"] += 1
            return False
        tau: list[float] = []
        if not problem:
            tau, problem = check_command(
                stamp, names, effort, self.joints, now, self._timeout(), float(self.live["max_stamp_lead"])
            )
        rank = command_rank(stamp, now)
        with self._lock:
            holds = not self._cmd_problem and command_fresh(self._cmd_received, now, self._timeout())
            if holds and stamp and (problem == STALE or (not problem and rank < self._cmd_in_force)):
                # Late: the command in force is fresher and still holds; the timeout zeroes it.
                self.counts["commands_late"] += 1
                return False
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
            self._log("refused", f"torque_command refused, zero current: {problem}")
        if not self.send_on_command:
            return False
        with self.send_lock:
            if self._frames.on_command():
                return True
        self.counts["commands_coalesced"] += 1
        return False

    @property
    def command_problem(self) -> str:
        """Why no command is in force ("" while one is)."""
        with self._lock:
            return self._cmd_problem

    def _timeout(self) -> float:
        return float(self.live["command_timeout"])

    @property
    def command_received(self) -> int | None:
        """When the command in force was received (ns), None before the first."""
        return self._cmd_received

    def currents(self, now: int, problem: str = "") -> dict[int, float]:
        """The current to send to each ESC now [A], with every zeroing rule applied; `problem`
        (a second commander) zeroes it from outside."""
        live = self.live
        with self._lock:
            fresh = command_fresh(self._cmd_received, now, self._timeout())
            if not fresh and not self._cmd_problem:
                self._cmd_problem = "command timed out"
            if problem and not self._cmd_problem:
                self._cmd_problem = problem
            torque = list(self._torque) if fresh and not self._cmd_problem and not self.tripped else None
        fb_timeout = float(live["feedback_timeout"])
        for m in self.motors:
            m.online = motor_online(m.last_feedback, now, fb_timeout)
        online = [m.online for m in self.motors]
        out, clipped = esc_currents(
            torque, self._links, online, self.kt, float(live["current_limit"]), bool(live["enabled"])
        )
        self.counts["saturated"] += clipped
        return out

    def frames(self, now: int, problem: str = "") -> tuple[list[Frame], int]:
        """The command frames for now, and the stamp of the command they carry for the first
        time (0 if none: its latency is measured once). Zero current while inactive."""
        currents = self.currents(now, problem) if self.active else dict.fromkeys(self._by_esc, 0.0)
        try:
            cmd = encode_currents(currents)
        except C610Error as exc:  # cannot happen with finite, limited currents; zero if it does
            self._log("encode", f"encode failed, sending zero: {exc}")
            currents = dict.fromkeys(currents, 0.0)
            cmd = encode_currents(currents)
        if cmd.saturated:
            self.counts["saturated"] += len(cmd.saturated)
        self.last_currents = currents
        stamp, self._cmd_stamp = self._cmd_stamp, 0
        return list(cmd.frames), stamp

    def on_cycle(self) -> bool:
        """The period's cycle: True when it sends a frame itself (no command went out since)."""
        with self.send_lock:
            return self._frames.on_cycle()

    def stop_commanding(self) -> None:
        """No frame goes out on a command any more (shutdown)."""
        with self.send_lock:
            self.send_on_command = False
        self.active = False

    # --- feedback ---------------------------------------------------------------------------
    def feedback(self, frame: Frame, now: int) -> bool:
        """One frame off the bus at `now`: a C610's feedback updates its motor (and may trip
        the motor guard); command frames (ours echoed, another host's) and refused frames
        (counted by reason) change nothing. True when it was a motor's feedback."""
        self.counts["frames_in"] += 1
        if not frame.is_error_frame and frame.arbitration_id in COMMAND_IDS and not frame.is_extended_id:
            return False
        try:
            fb = decode_feedback(frame, self._by_esc)
        except C610Error as exc:
            self.refused[exc.reason] += 1
            return False
        m = self._by_esc[fb.esc_id]
        m.position = m.counter.update(fb.angle)
        m.velocity = m.counter.velocity(fb.rpm)
        m.effort = joint_effort(fb.current_ma, self._links[self._index[fb.esc_id]], self.kt)
        m.last_feedback = now
        if not self.tripped:
            why = overspeed(m.joint, m.velocity, float(self.live["max_velocity"]))
            if why:
                self.tripped = why
                self.counts["guard_trips"] += 1
                self._log("guard", why)
        return True

    def offline(self) -> list[str]:
        """The joints whose motor is offline (as of the last `currents`)."""
        return [m.joint for m in self.motors if not m.online]

    def feedback_stamp(self) -> int | None:
        """The stamp of the oldest feedback the motor states hold (a silent ESC ages it); None
        until every motor has reported."""
        if any(m.last_feedback is None for m in self.motors):
            return None
        return min(int(m.last_feedback or 0) for m in self.motors)

    def joint_positions(self) -> tuple[int, list[float]] | None:
        """The joint angles from the motor side (a rig without joint encoders): the stamp of the
        oldest feedback in them (a silent ESC ages it) and motor angle + joint offset; None
        until every motor has reported."""
        stamp = self.feedback_stamp()
        if stamp is None:
            return None
        return stamp, [m.position + off for m, off in zip(self.motors, self.joint_offsets, strict=True)]

    # --- services ---------------------------------------------------------------------------
    def home(self) -> str:
        """Every motor's position is zero from here (the rotor encoder is not absolute)."""
        for m in self.motors:
            m.counter.home()
            m.position = 0.0
        return f"position of {self.joints} is now zero"

    def reset(self) -> str:
        """Clear a tripped motor guard; returns why it had tripped ("" if it had not)."""
        why, self.tripped = self.tripped, ""
        return why
