"""`reference_node`: publishes the scenario references (sine, cycloidal back and forth, step) or
an identification excitation (multisine: per-joint amplitude, `band`, period) as one
trajectory_msgs/JointTrajectory with positions, velocities and accelerations. A reference that
would leave [joint_lower, joint_upper] or need more than `torque_limit` on `plant_file`
(rigid-cable inverse dynamics) is refused before anything is published, with the reason.

The trajectory is stamped with its absolute start time and published again, unchanged, whenever
a new subscriber appears (and every `republish_period` seconds if that is set), so a controller
started later still gets it and one that has it already keeps following it where it is. (A long
trajectory is costly to deserialise in Python: republishing it every second would stall a 1 kHz
controller for tens of milliseconds each time.) The first point comes `lead_time` seconds after
the start, so the controller moves there from wherever it holds.
"""

from __future__ import annotations

import struct
import sys
from dataclasses import dataclass
from typing import Any

from builtin_interfaces.msg import Duration
from rclpy.node import Node
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cdam_common.node import TRAJECTORY_PUB_QOS, check_overrides, declare_dataclass, read_dataclass, run, set_stamp
from cdam_common.schema import check, param
from cdam_control.bag import trajectory_size
from cdam_control.model import Plant, PlantParams
from cdam_control.params import JOINT_LIMIT, MAX_JOINT_TORQUE, check_torque_limit
from cdam_control.scenarios import POSE
from cdam_control.trajectories import REFERENCE_KINDS as KINDS
from cdam_control.trajectories import build_reference, reference_points

Pair = tuple[float, float]


@dataclass(frozen=True)
class ReferenceParameters:
    """reference_node's parameters (cdam_common.schema), all read at start."""

    joints: tuple[str, str] = param(("joint1", "joint2"), "joint names")
    reference: str = param("cycloidal", "the trajectory's shape", choices=KINDS)
    start: Pair = param(POSE, "start (cycloidal, step) or offset (sine) [rad] per joint")
    amplitude: Pair = param((0.8, 0.8), "move (cycloidal, step) or amplitude (sine) [rad] per joint")
    period: float = param(2.0, "seconds per move (cycloidal) or per cycle (sine); step at period/2", lo=1e-3, hi=1e4)
    repetitions: int = param(10, "moves (cycloidal) or cycles (sine, multisine) to publish", lo=1)
    band: Pair = param((0.2, 2.0), "multisine: lowest and highest frequency [Hz]")
    joint_lower: Pair = param((-JOINT_LIMIT, -JOINT_LIMIT), "a reference below this [rad] is refused before it starts")
    joint_upper: Pair = param((JOINT_LIMIT, JOINT_LIMIT), "a reference above this [rad] is refused before it starts")
    torque_limit: Pair = param(
        (1.8, 1.8),
        f"a reference needing more [N m] on plant_file is refused; each in (0, {MAX_JOINT_TORQUE:g}] "
        "(what the actuators can give); set it to the controller's torque_limit",
    )
    plant_file: str = param("plant.yaml", "plant for the torque check (a bare name: the package's config/)")
    spacing: float = param(0.01, "time between trajectory points [s]", lo=1e-4, hi=10.0)
    lead_time: float = param(1.0, "time from the start to the first point [s]", lo=0.0, hi=60.0)
    republish_period: float = param(0.0, "also republish every ... s (0: only for new subscribers)", lo=0.0, hi=3600.0)

    def __post_init__(self) -> None:
        check(self)


class ReferenceNode(Node):
    """Publishes one stamped reference trajectory, checked against the joint range and the torque
    limit first, and again to each new subscriber."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("reference", **kwargs)
        declare_dataclass(self, "", ReferenceParameters())
        check_overrides(self)
        cfg = read_dataclass(self, "", ReferenceParameters)
        reps, period = cfg.repetitions, cfg.period
        ref = build_reference(cfg.reference, cfg.start, cfg.amplitude, period, cfg.band)
        limit = cfg.torque_limit
        check_torque_limit(limit)
        # Refused before anything moves: the size, the range, and the torque the plant model says it takes.
        plant = Plant(PlantParams.from_yaml(cfg.plant_file))
        t, (q, dq, ddq) = reference_points(
            ref, reps, period, cfg.spacing, plant.rigid_torque, cfg.joint_lower, cfg.joint_upper, limit
        )
        lead = cfg.lead_time
        msg = JointTrajectory()
        msg.joint_names = list(cfg.joints)
        for k in range(len(t)):
            sec, nsec = divmod(round((t[k] + lead) * 1e9), 1_000_000_000)
            msg.points.append(
                JointTrajectoryPoint(
                    positions=q[k].tolist(),
                    velocities=dq[k].tolist(),
                    accelerations=ddq[k].tolist(),
                    time_from_start=Duration(sec=int(sec), nanosec=int(nsec)),
                )
            )
        self.msg = msg
        # Serialised once, here: a 100,000-point message takes about a second to serialise, and
        # a stamp taken before that second would tell the controller the trajectory began a
        # second ago. Each publish patches the stamp into the bytes and sends them as they are.
        raw = serialize_message(msg)
        self._raw = bytearray(raw[: trajectory_size(raw)])  # no stray bytes past the CDR
        self.pub = self.create_publisher(JointTrajectory, "reference_trajectory", TRAJECTORY_PUB_QOS)
        self._stamp: int | None = None
        self._republish = cfg.republish_period
        self._subscribers = 0
        self._again: float | None = None
        self._last_publish = 0.0
        self.publish()
        # Watch for new subscribers (and retry until the clock runs: under simulated time it starts at 0).
        self.create_timer(0.1, self._on_watch)
        self.get_logger().info(f"{cfg.reference}: {len(t)} points over {reps * period + lead:g} s")

    def _on_watch(self) -> None:
        n = self.pub.get_subscription_count()
        now = self.get_clock().now().nanoseconds * 1e-9
        due = self._republish > 0 and now - self._last_publish >= self._republish
        if n > self._subscribers:
            # Once now and once 0.5 s later: the publisher can see a new subscription before the
            # subscriber has matched it, and a volatile subscriber gets nothing sent before that.
            self._again = now + 0.5
        again = self._again is not None and now >= self._again
        if self._stamp is None or n > self._subscribers or due or again:
            self.publish()
            if again:
                self._again = None
        self._subscribers = n

    def publish(self) -> None:
        """Publish the trajectory, stamped with its start the first time someone can receive it."""
        if self._stamp is None:
            now = self.get_clock().now().nanoseconds
            if now == 0 or self.pub.get_subscription_count() == 0:
                # the stamp is the trajectory's start: taken when someone can receive it, or the
                # controller would get a trajectory already under way and refuse it
                return
            self._stamp = now
        set_stamp(self.msg.header.stamp, self._stamp)
        sec, nsec = divmod(self._stamp, 1_000_000_000)
        # CDR: a 4-byte encapsulation header (byte 1: 1 = little endian), then header.stamp
        self._raw[4:12] = struct.pack("<iI" if self._raw[1] == 1 else ">iI", sec, nsec)
        self.pub.publish(bytes(self._raw))
        self._last_publish = self.get_clock().now().nanoseconds * 1e-9


def main(args: list[str] | None = None) -> int:
    """The `reference_node` entry point."""
    return run(lambda: ReferenceNode(), args)


if __name__ == "__main__":
    sys.exit(main())
