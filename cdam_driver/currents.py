"""The driver's current rules, ROS-free: what each C610 is told, from the latest command and the
state of the motors. driver_node applies them every period and on every command."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class MotorLink:
    """How a joint reaches its ESC: current = direction · τ / (torque_constant · ratio)."""

    esc_id: int
    direction: int
    ratio: float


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
        amps = link.direction * tau / (torque_constant * link.ratio) if (enabled and online[i]) else 0.0
        if abs(amps) > limit:
            clipped += 1
            amps = math.copysign(limit, amps)
        out[link.esc_id] = amps
    return out, clipped
