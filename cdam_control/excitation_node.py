"""`excitation_node`: the bring-up excitation (cdam_control/excitation.py) as a ROS 2 node. It
plays an open-loop torque multisine about the rest pose on `torque_command`, one command per
`joint_states` message (stamped with it), inside an envelope of excursion and velocity; it needs
no controller and no gains. Run it with `driver_node` (or `sim_rig`) and `bag_recorder_node`, then
`cdam-identify` the bag.

Before anything moves it refuses a torque above `torque_limit` and an excitation whose response on
the prior plant (`plant_file`) would leave the envelope. While it runs, a joint state outside the
envelope, or one that never came (`state_timeout`), ends it with zero torque and the reason
(exit 1); after the last period it sends zero and exits 0.

Time is the joint states' stamps, held to the node's clock as the controller holds them: a state
stamped more than `max_stamp_lead` ahead of the clock, older than `state_timeout`, or not after
the previous one is refused (counted, never a tick); stamps that drift from the clock by more than
CLOCK_SLIP end the run (exit 1), and so does a run still going past its longest plan. A run whose
periods were played in less time than they take by the clock is reported as ended early (exit 1).

Levelling (`target_excursion`, on by default): the torque starts low and each joint's is raised
after each period until the period moves the joint `target_excursion` from rest; a joint past
twice its target cuts every torque at once. Then `periods` periods are played at that level: give
`cdam-identify --period` the `period`, and it fits their average.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from cdam_common.node import SENSOR_QOS, check_overrides, declare_dataclass, read_dataclass, run, set_stamp, stamp_ns
from cdam_common.schema import check, param
from cdam_common.wire import MAX_STAMP_LEAD
from cdam_control.excitation import (
    MAX_DURATION,
    MAX_LEVELLING_PERIODS,
    Envelope,
    Levelling,
    Pair,
    Player,
    TorqueExcitation,
    Watch,
    check_before_moving,
    hold_torque,
)
from cdam_control.model import PlantParams
from cdam_control.params import check_torque_limit

HANGING = (-math.pi / 2, 0.0)
CLOCK_SLIP = 0.25  # s, stamps this far from the clock's elapsed time end the run


@dataclass(frozen=True)
class ExcitationParameters:
    """excitation_node's parameters (cdam_common.schema), all read at start."""

    joints: tuple[str, str] = param(("joint1", "joint2"), "joint names")
    rest: Pair = param(HANGING, "the rest pose the excitation plays about [rad]")
    torque: Pair = param((0.03, 0.015), "peak multisine torque per joint at the start [N m]", lo=0.0)
    target_excursion: Pair = param(
        (0.15, 0.15),
        "levelling: raise each joint's torque until a period moves it this far from rest [rad] (0: off)",
        lo=0.0,
    )
    levelling_periods: int = param(8, "levelling: at most this many periods", lo=1, hi=MAX_LEVELLING_PERIODS)
    band: Pair = param((0.5, 4.0), "multisine band [Hz]", lo=0.0)
    high_torque: Pair = param(
        (0.02, 0.02), "peak of a second multisine over the cable modes, never levelled [N m] (0: none)", lo=0.0
    )
    high_band: Pair = param((15.0, 60.0), "its band [Hz]: where the cable modes lie", lo=0.0)
    period: float = param(10.0, "multisine period [s]", lo=0.1, hi=1000.0)
    periods: int = param(6, f"whole periods played (periods x period at most {MAX_DURATION:g} s)", lo=1)
    ramp: float = param(5.0, "the torque ramps up from zero over this [s]", lo=0.0, hi=1000.0)
    excursion: Pair = param(
        (0.5, 0.5), "envelope: largest distance from the rest pose per joint [rad]", lo=0.0, hi=math.pi
    )
    max_velocity: float = param(5.0, "envelope: fastest joint speed [rad/s]", lo=1e-3, hi=100.0)
    torque_limit: Pair = param((1.8, 1.8), "largest torque per joint [N m]")
    plant_file: str = param("plant.yaml", "the prior plant the envelope check simulates")
    state_timeout: float = param(0.1, "no joint state for this long [s]: zero torque and stop", lo=1e-3, hi=1.0)
    max_stamp_lead: float = param(
        0.05,
        f"joint_states stamped more than this [s] ahead of the clock are refused; at most {MAX_STAMP_LEAD:g} s",
        lo=0.0,
        hi=MAX_STAMP_LEAD,
    )

    def __post_init__(self) -> None:
        check(self)


class ExcitationNode(Node):
    """Plays the bring-up excitation on `torque_command`, one command per joint state, inside its
    envelope; zero torque when it ends, leaves the envelope or loses the joint states (the module
    says how)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("excitation", **kwargs)
        declare_dataclass(self, "", ExcitationParameters())
        check_overrides(self)
        cfg = read_dataclass(self, "", ExcitationParameters)
        self.joints = list(cfg.joints)
        prior = PlantParams.from_yaml(cfg.plant_file)
        self.excitation = TorqueExcitation(
            cfg.rest,
            cfg.torque,
            cfg.band,
            cfg.period,
            cfg.periods,
            cfg.ramp,
            hold_torque(prior, cfg.rest),
            cfg.high_torque,
            cfg.high_band,
        )
        self.watch = Watch(Envelope(cfg.rest, cfg.excursion, cfg.max_velocity))
        limit = cfg.torque_limit
        check_torque_limit(limit)
        levelling = None
        if any(cfg.target_excursion):
            levelling = Levelling(cfg.target_excursion, limit, cfg.levelling_periods)
            levelling.check_envelope(self.watch.envelope)
        self.player = Player(self.excitation, self.watch, levelling)
        self.longest = self.player.longest  # by the clock: levelling and levelling again included
        check_before_moving(self.excitation, self.watch.envelope, prior, limit)  # refused: exit 2
        self.state_timeout = cfg.state_timeout
        self.max_lead = cfg.max_stamp_lead
        self.refused = 0  # joint states refused by the stamp rules
        self.pub = self.create_publisher(JointState, "torque_command", SENSOR_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, SENSOR_QOS)
        self.create_timer(self.state_timeout / 2.0, self._on_watchdog)
        self._msg = JointState()
        self._msg.name = self.joints
        self._start: int | None = None
        self._start_clock = 0
        self._last_stamp: int | None = None
        self._last_state: int | None = None
        self.exit_code: int | None = None  # cdam_common.node.run stops the node when set
        self.get_logger().info(
            f"excitation of {list(self.excitation.torque)} N m peak, {self.excitation.periods} x "
            f"{self.excitation.period:g} s about {[round(v, 3) for v in cfg.rest]} rad"
        )

    def _send(self, stamp: int, u: tuple[float, float]) -> None:
        set_stamp(self._msg.header.stamp, stamp)
        self._msg.effort = [float(u[0]), float(u[1])]
        self.pub.publish(self._msg)

    def _stop(self, code: int, why: str) -> None:
        self._send(self.get_clock().now().nanoseconds, (0.0, 0.0))
        if self.exit_code is None:
            (self.get_logger().error if code else self.get_logger().info)(f"zero torque, excitation ended: {why}")
            self.exit_code = code

    def _on_joint_states(self, msg: JointState) -> None:
        if self.exit_code is not None:
            return
        names = list(msg.name)
        try:
            q = tuple(float(msg.position[names.index(j)]) for j in self.joints)
        except (ValueError, IndexError):
            self._stop(1, f"joint_states without {self.joints}")
            return
        stamp = stamp_ns(msg.header.stamp)
        now = self.get_clock().now().nanoseconds
        why = self._refuse(stamp, now)
        if why:
            self.refused += 1
            self.get_logger().error(f"joint_states refused: {why}", throttle_duration_sec=1.0)
            return
        self._last_stamp = stamp
        self._last_state = now
        if self._start is None:
            self._start, self._start_clock = stamp, now
        t = (stamp - self._start) * 1e-9
        elapsed = (now - self._start_clock) * 1e-9
        if abs(t - elapsed) > CLOCK_SLIP:
            self._stop(1, f"joint_states stamps {t:.3f} s into the run, the clock {elapsed:.3f} s: they disagree")
            return
        u = self.player.on_state(t, (q[0], q[1]))
        if self.player.log:  # once a period at most: what the levelling did
            for line in self.player.log:
                self.get_logger().info(line)
            self.player.log.clear()
        if self.player.ended is not None:
            code, why = self.player.ended
            if code == 0 and elapsed < self.player.end - CLOCK_SLIP:
                code, why = 1, f"ended early, at {elapsed:.3f} s of {self.player.end:.3f} s by the clock: {why}"
            self._stop(code, why)
            return
        self._send(stamp, u)

    def _refuse(self, stamp: int, now: int) -> str:
        """Why a joint state stamped `stamp` arriving at `now` is no tick ('' when it is one)."""
        if (stamp - now) * 1e-9 > self.max_lead:
            return f"stamp {(stamp - now) * 1e-9:.3f} s ahead of the clock (max_stamp_lead {self.max_lead:g} s)"
        if (now - stamp) * 1e-9 > self.state_timeout:
            return f"stale, {(now - stamp) * 1e-9:.3f} s old (state_timeout {self.state_timeout:g} s)"
        if self._last_stamp is not None and stamp <= self._last_stamp:
            return "stamp not after the previous one"
        return ""

    def _on_watchdog(self) -> None:
        if self._last_state is None or self.exit_code is not None:
            return
        now = self.get_clock().now().nanoseconds
        silent = (now - self._last_state) * 1e-9
        if silent > self.state_timeout:
            self._stop(1, f"no valid joint_states for {1e3 * silent:.0f} ms ({self.refused} refused)")
        elif (now - self._start_clock) * 1e-9 > self.longest:
            self._stop(1, f"still running {(now - self._start_clock) * 1e-9:.1f} s in, past its longest plan")

    def on_shutdown(self) -> None:
        """Send zero torque."""
        self._send(self.get_clock().now().nanoseconds, (0.0, 0.0))


def main(args: list[str] | None = None) -> int:
    """The `excitation_node` entry point."""
    return run(lambda: ExcitationNode(), args)


if __name__ == "__main__":
    sys.exit(main())
