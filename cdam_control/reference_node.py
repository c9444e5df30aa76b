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

import math
import struct
import sys
from typing import Any

from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import IntegerRange
from rclpy.node import Node
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cdam_common.node import (
    TRAJECTORY_PUB_QOS,
    check_overrides,
    declare_choice,
    describe,
    pair_names,
    pair_value,
    run,
    set_stamp,
)
from cdam_control.model import Plant, PlantParams
from cdam_control.params import MAX_JOINT_TORQUE, check_torque_limit
from cdam_control.scenarios import POSE
from cdam_control.trajectories import REFERENCE_KINDS as KINDS
from cdam_control.trajectories import build_reference, reference_points


class ReferenceNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("reference", **kwargs)
        p = self.declare_parameter
        p("joints", ["joint1", "joint2"], describe("joint names", True))
        kind = declare_choice(self, "reference", "cycloidal", KINDS, "the trajectory's shape")
        p("start", list(POSE), describe("start (cycloidal, step) or offset (sine) [rad] per joint", True))
        p("amplitude", [0.8, 0.8], describe("move (cycloidal, step) or amplitude (sine) [rad] per joint", True))
        p(
            "period",
            2.0,
            describe("seconds per move (cycloidal) or per cycle (sine); step at period/2", True, 1e-3, 1e4),
        )
        reps = describe("moves (cycloidal) or cycles (sine, multisine) to publish", True)
        reps.integer_range = [IntegerRange(from_value=1, to_value=2**31 - 1, step=1)]  # the points: below
        p("repetitions", 10, reps)
        p("band", [0.2, 2.0], describe("multisine: lowest and highest frequency [Hz]", True))
        lim = math.radians(150.0)
        p("joint_lower", [-lim, -lim], describe("a reference below this [rad] is refused before it starts", True))
        p("joint_upper", [lim, lim], describe("a reference above this [rad] is refused before it starts", True))
        p(
            "torque_limit",
            [1.8, 1.8],
            describe(
                f"a reference needing more [N m] on plant_file is refused; each in (0, {MAX_JOINT_TORQUE:g}] "
                "(what the actuators can give); set it to the controller's torque_limit",
                True,
            ),
        )
        p("plant_file", "plant.yaml", describe("plant for the torque check (a bare name: the package's config/)", True))
        p("spacing", 0.01, describe("time between trajectory points [s]", True, 1e-4, 10.0))
        p("lead_time", 1.0, describe("time from the start to the first point [s]", True, 0.0, 60.0))
        p(
            "republish_period",
            0.0,
            describe("also republish every ... s (0: only for new subscribers)", True, 0.0, 3600.0),
        )
        check_overrides(self)
        g = self.get_parameter
        joints = list(pair_names(self, "joints"))
        start, amplitude = pair_value(self, "start"), pair_value(self, "amplitude")
        reps = int(g("repetitions").value)
        period = float(g("period").value)
        ref = build_reference(kind, start, amplitude, period, pair_value(self, "band"))
        limit = pair_value(self, "torque_limit")
        check_torque_limit(limit)
        # Refused before anything moves: the size, the range, and the torque the plant model says it takes.
        plant = Plant(PlantParams.from_yaml(str(g("plant_file").value)))
        t, (q, dq, ddq) = reference_points(
            ref,
            reps,
            period,
            float(g("spacing").value),
            plant.rigid_torque,
            pair_value(self, "joint_lower"),
            pair_value(self, "joint_upper"),
            limit,
        )
        lead = float(g("lead_time").value)
        msg = JointTrajectory()
        msg.joint_names = joints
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
        self._raw = bytearray(serialize_message(msg))
        self.pub = self.create_publisher(JointTrajectory, "reference_trajectory", TRAJECTORY_PUB_QOS)
        self._stamp: int | None = None
        self._republish = float(g("republish_period").value)
        self._subscribers = 0
        self._again: float | None = None
        self._last_publish = 0.0
        self.publish()
        # Watch for new subscribers (and retry until the clock runs: under simulated time it starts at 0).
        self.create_timer(0.1, self._on_watch)
        self.get_logger().info(f"{g('reference').value}: {len(t)} points over {reps * period + lead:g} s")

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
    return run(lambda: ReferenceNode(), args)


if __name__ == "__main__":
    sys.exit(main())
