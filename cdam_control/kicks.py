"""Motor-side kicks for a closed-loop identification run: one-period torque pulses that ring each
cable at its mode while the rotor slews (docs/identification.md, "The cable damping from free
decays"). Free of ROS; `Supervisor` adds them to the law's torque where `KickParams.torque` is
set (controller_node's `kick.*`, off by default)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from cdam_control.config import ParamsError

Pair = tuple[float, float]

MAX_KICK = 0.5  # N m at the joint: a 1 ms pulse of this moves a 7e-4 kg m² rotor 0.7 rad/s
INTERVAL_RANGE = (0.02, 2.0)
MIN_VELOCITY_RANGE = (0.1, 5.0)


@dataclass(frozen=True)
class KickParams:
    """The kicks, validated once (a params file's `kick:` section, the node's `kick.*`)."""

    SECTION: ClassVar[str] = "kick"
    torque: Pair = field(
        default=(0.0, 0.0),
        metadata={
            "doc": "a one-period pulse of this [N m] per joint, in its direction of motion, added to the law's "
            f"torque (then clipped to torque_limit); 0 is off; 0 to {MAX_KICK:g}"
        },
    )
    interval: float = field(
        default=0.1,
        metadata={
            "doc": "at least this [s] between two kicks of one joint, and half of it after the other joint's; "
            f"{INTERVAL_RANGE[0]:g} to {INTERVAL_RANGE[1]:g}",
            "range": INTERVAL_RANGE,
        },
    )
    min_velocity: float = field(
        default=0.5,
        metadata={
            "doc": "a joint is kicked only while its link moves faster than this [rad/s] (the guard's 10 ms "
            "filter): a slewing rotor's dry friction does not damp the ring; "
            f"{MIN_VELOCITY_RANGE[0]:g} to {MIN_VELOCITY_RANGE[1]:g}",
            "range": MIN_VELOCITY_RANGE,
        },
    )

    def __post_init__(self) -> None:
        t = tuple(self.torque)
        if not (
            len(t) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= MAX_KICK for v in t)
        ):
            raise ParamsError(f"kick.torque: two values of 0 to {MAX_KICK:g} N m, got {self.torque!r}")
        object.__setattr__(self, "torque", (float(t[0]), float(t[1])))
        for name, (a, b) in (("interval", INTERVAL_RANGE), ("min_velocity", MIN_VELOCITY_RANGE)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not a <= v <= b:
                raise ParamsError(f"kick.{name}: {a:g} to {b:g}, got {v!r}")

    @property
    def on(self) -> bool:
        """Any joint is kicked."""
        return any(self.torque)


class Kicks:
    """When to kick: joint j gets `torque[j]` for one period, signed as its velocity, where it moves
    faster than `min_velocity`, `interval` after its last kick and `interval`/2 after the other
    joint's (each decay rings alone). Nothing in the first `interval` after `reset`."""

    def __init__(self, params: KickParams) -> None:
        self.params = params
        self._interval = round(params.interval * 1e9)
        self.last: list[int | None] = [None, None]
        self.count = [0, 0]
        self._since: int | None = None

    def reset(self, stamp: int | None = None) -> None:
        """A fresh start (the law restarted at `stamp`): the next kick an interval on."""
        self.last = [None, None]
        self._since = stamp

    def pulse(self, stamp: int, velocity: Pair) -> Pair:
        """The torque to add this tick [N m] per joint, given the link `velocity` [rad/s]."""
        p = self.params
        if not p.on:
            return (0.0, 0.0)
        if self._since is None:
            self._since = stamp
        since = self._since
        out = [0.0, 0.0]
        for j in (0, 1):
            v, other, last = velocity[j], self.last[1 - j], self.last[j]
            mine = last if last is not None else since
            if (
                p.torque[j] > 0.0
                and abs(v) > p.min_velocity
                and stamp - mine >= self._interval
                and (other is None or 2 * (stamp - other) >= self._interval)
            ):
                out[j] = math.copysign(p.torque[j], v)
                self.last[j] = stamp
                self.count[j] += 1
                break  # one joint per tick
        return (out[0], out[1])
