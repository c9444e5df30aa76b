"""The driver's rules, ROS-free: which torque command holds, what each C610 is told from it and
the state of the motors, when a command frame goes out, and what the feedback means at the
joint. driver_node applies them every period and on every command."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from cdam_driver.c610 import MAX_TRANSMISSION, check_config, current_for_torque, from_milliamps, torque_of_current

# The timeouts that zero the current stay safety functions: a runtime change cannot make the
# last current outlive a dead controller (or a silent ESC) by more than this [s].
MAX_COMMAND_TIMEOUT = 0.2
MAX_FEEDBACK_TIMEOUT = 0.2
# The motor-velocity guard [rad/s at the joint]: it can be narrowed, never switched off.
MAX_VELOCITY_RANGE = (0.1, 100.0)


@dataclass(frozen=True)
class MotorLink:
    """How a joint reaches its ESC: current = direction · τ / (torque_constant · ratio)."""

    esc_id: int
    direction: int
    ratio: float


STALE = "stale stamp"


def check_joints(
    joints: Sequence[str],
    esc_ids: Sequence[int],
    ratios: Sequence[float],
    directions: Sequence[int],
    offsets: Sequence[float],
    gm6020_ids: Sequence[int] = (),
) -> None:
    """The driver's joint table: distinct names, one C610, transmission, direction and offset per
    joint, each within its rule. Raises ValueError naming the parameter (C610Error for the ids)."""
    if not (len(joints) == len(esc_ids) == len(ratios) == len(directions)):
        raise ValueError("joints, esc_ids, transmission_ratio and direction need one entry per joint")
    if len(set(joints)) != len(joints) or not all(joints):
        raise ValueError(f"joints: names must be distinct and non-empty, got {list(joints)}")
    if not all(1 / MAX_TRANSMISSION <= r <= MAX_TRANSMISSION for r in ratios):
        raise ValueError(
            f"transmission_ratio: each in [{1 / MAX_TRANSMISSION:g}, {MAX_TRANSMISSION:g}] "
            f"(joint torque per motor output torque), got {list(ratios)}"
        )
    if any(d not in (1, -1) for d in directions):
        raise ValueError(f"direction: each +1 or -1, got {list(directions)}")
    check_config(esc_ids, gm6020_ids)
    if len(offsets) != len(joints) or not all(math.isfinite(v) for v in offsets):
        raise ValueError(f"joint_offsets: one finite angle [rad] per joint, got {list(offsets)}")


def check_command(
    stamp: int,
    names: Sequence[str],
    effort: Sequence[float],
    joints: Sequence[str],
    now: int,
    timeout: float,
    max_lead: float,
) -> tuple[list[float], str]:
    """The torque per joint (in `joints` order) of a torque_command stamped `stamp` [ns] that
    arrives at `now`, or why it is refused ('' when it is not; `STALE` when it is older than
    `timeout` [s]). A stamp of 0 is unstamped: its age is not checked."""
    if len(effort) != len(names):
        return [], f"{len(names)} names but {len(effort)} efforts"
    if len(set(names)) != len(names):
        return [], f"duplicate joint names {list(names)}"
    if set(names) != set(joints):
        return [], f"joint names {list(names)} do not match {list(joints)}"
    tau = [float(effort[names.index(j)]) for j in joints]
    if not all(math.isfinite(v) for v in tau):
        return [], f"non-finite effort {tau}"
    if stamp and (now - stamp) * 1e-9 > timeout:
        return [], STALE
    if stamp and (stamp - now) * 1e-9 > max_lead:
        return [], f"stamp {(stamp - now) * 1e-9:.3f} s ahead of the clock (max_stamp_lead {max_lead:g} s)"
    return tau, ""


def command_rank(stamp: int, now: int) -> int:
    """What a command stamped `stamp` arriving at `now` counts as when commands are ordered: its
    stamp, but never later than its arrival. A stamp ahead of the clock (inside max_stamp_lead)
    must not outrank the commands after it: a publisher stamping ahead would carry the ESCs."""
    return min(stamp, now)


def overspeed(joint: str, velocity: float, limit: float) -> str:
    """Why the motors must stop: `joint`'s motor-side velocity [rad/s, joint units] is beyond
    `limit` (or not finite); '' when it is not."""
    if abs(velocity) <= limit:
        return ""
    return (
        f"motor velocity guard tripped: {joint} at {velocity:.4g} rad/s (max_velocity {limit:g}); "
        "zero current until a reset"
    )


def command_fresh(received: int | None, now: int, timeout: float) -> bool:
    """A command received at `received` [ns] still holds at `now` (within `timeout` [s])."""
    return received is not None and (now - received) * 1e-9 <= timeout


def motor_online(last_feedback: int | None, now: int, timeout: float) -> bool:
    """An ESC is online while its feedback is at most `timeout` [s] old."""
    return last_feedback is not None and (now - last_feedback) * 1e-9 <= timeout


def esc_currents(
    torques: Sequence[float] | None,
    links: Sequence[MotorLink],
    online: Sequence[bool],
    torque_constant: float,
    limit: float,
    enabled: bool,
) -> tuple[dict[int, float], int]:
    """The current [A] per ESC id, and how many were clipped to `limit`. Zero for every ESC when
    there is no valid fresh command (`torques` None) or the driver is disabled; zero for an
    offline ESC."""
    out: dict[int, float] = {}
    clipped = 0
    for i, link in enumerate(links):
        tau = torques[i] if torques is not None else 0.0
        on = enabled and online[i]
        amps = current_for_torque(tau, torque_constant, link.ratio, link.direction) if on else 0.0
        if abs(amps) > limit:
            clipped += 1
            amps = math.copysign(limit, amps)
        out[link.esc_id] = amps
    return out, clipped


def joint_effort(current_ma: int, link: MotorLink, torque_constant: float) -> float:
    """The joint torque [N·m] of a C610's measured current (its feedback frame, in mA)."""
    return torque_of_current(from_milliamps(current_ma), torque_constant, link.ratio, link.direction)


class FrameRule:
    """When a command frame goes out. The first command of a period goes out as it arrives (the
    lowest latency); a second one in the same period goes out with the period's own frame, at the
    next cycle; a cycle after which no command came sends the latest (or zero) itself. The
    coalesced frame closes its period: counting it as the next period's delayed every later
    command by a period, for good, whenever commands came once a period after the cycle."""

    __slots__ = ("pending", "sent_since_cycle")

    def __init__(self) -> None:
        self.sent_since_cycle = False
        self.pending = False

    def on_command(self) -> bool:
        """A valid command arrived: True to send it now, False if it waits for the cycle."""
        if self.sent_since_cycle:
            self.pending = True
            return False
        self.sent_since_cycle = True
        return True

    def on_cycle(self) -> bool:
        """The period's cycle: True if it sends a frame."""
        send = not self.sent_since_cycle or self.pending
        self.sent_since_cycle = False
        self.pending = False
        return send
