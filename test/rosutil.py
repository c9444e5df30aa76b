"""In-process ROS 2 test harness: a private Context per test on its own domain, one executor,
bounded spin loops, simulated time driven by the test."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from cdam_control.base_node import SENSOR_QOS, set_stamp, stamp_ns
from cdam_control.controller_node import ControllerNode
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.reference_node import ReferenceNode

_DOMAINS = itertools.count()


def next_domain() -> int:
    base = int(os.environ.get("ROS_DOMAIN_ID", "100"))
    return 100 + (base + next(_DOMAINS) * 7) % 100


@contextmanager
def ros_session() -> Iterator[tuple[Context, SingleThreadedExecutor]]:
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain())
    executor = SingleThreadedExecutor(context=ctx)
    try:
        yield ctx, executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], max_spins: int = 200) -> bool:
    """spin_once until `done()` or `max_spins`; True if done."""
    for _ in range(max_spins):
        if done():
            return True
        executor.spin_once(timeout_sec=0.01)
    return done()


def sim_time() -> list[Parameter]:
    return [Parameter("use_sim_time", value=True)]


class Probe:
    """A test node: records messages of given topics, publishes what the test asks."""

    def __init__(self, ctx: Context, executor: SingleThreadedExecutor, name: str = "probe") -> None:
        self.node = Node(name, context=ctx)
        executor.add_node(self.node)
        self.received: dict[str, list[Any]] = {}
        self._pubs: dict[str, Any] = {}
        self._clock = self.node.create_publisher(Clock, "/clock", 10)

    def record(self, msg_type: type, topic: str, qos: Any = SENSOR_QOS) -> list[Any]:
        box: list[Any] = []
        self.received[topic] = box
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def publish(self, msg_type: type, topic: str, msg: Any, qos: Any = SENSOR_QOS) -> None:
        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(msg_type, topic, qos)
        self._pubs[topic].publish(msg)

    def clock(self, ns: int) -> None:
        c = Clock()
        set_stamp(c.clock, ns)
        self._clock.publish(c)


def wait_for_subscribers(executor: SingleThreadedExecutor, node: Node, topic: str, n: int = 1) -> bool:
    return spin_until(executor, lambda: node.count_subscribers(topic) >= n, 500)


CONFIG = Path(__file__).resolve().parents[1] / "config"
RETUNED = ["--ros-args", "--params-file", str(CONFIG / "controller_retuned.yaml")]


class Loop:
    """plant_sim (time source, ticked by the test) + controller + reference in one executor."""

    def __init__(self, ctx, executor, controller: str, lead: float = 0.0, **plant: object) -> None:
        overrides = [Parameter("loop", value="none"), Parameter("publish_clock", value=True)]
        overrides += [Parameter(k, value=v) for k, v in plant.items()]
        self.plant = PlantSimNode(context=ctx, parameter_overrides=overrides)
        self.ctrl = ControllerNode(
            context=ctx, cli_args=RETUNED, parameter_overrides=[*sim_time(), Parameter("controller", value=controller)]
        )
        self.ref = ReferenceNode(
            context=ctx,
            parameter_overrides=[
                *sim_time(),
                Parameter("lead_time", value=lead),
                Parameter("republish_period", value=0.0),
            ],
        )
        self.executor = executor
        for n in (self.plant, self.ctrl, self.ref):
            executor.add_node(n)
        self.probe = Probe(ctx, executor)
        self.torque = self.probe.record(JointState, "torque_command")
        self.refs = self.probe.record(JointTrajectory, "reference_sample")
        self.states = self.probe.record(JointState, "joint_states")
        assert wait_for_subscribers(executor, self.plant, "joint_states", 2)
        assert wait_for_subscribers(executor, self.ctrl, "torque_command", 2)

    def run(self, seconds: float, on_tick=None) -> None:
        for k in range(round(seconds * 1000)):
            self.plant.tick()
            stamp = self.plant.now_ns()

            def answered(stamp: int = stamp, k: int = k) -> bool:
                return self.plant._u_stamp == stamp or (self.ctrl.counts["ticks"] == 0 and k < 5)

            spin_until(self.executor, answered, 50)
            # The controller prepares a trajectory on its own thread, in wall time: simulated time
            # waits for it (real time hardly notices it).
            if self.ctrl.trajectory_busy():
                spin_until(self.executor, lambda: not self.ctrl.trajectory_busy(), 1000)
            if on_tick is not None:
                on_tick(k)

    def errors_deg(self, after_s: float) -> np.ndarray:
        """e = q_r − q per tick, from reference_sample and joint_states with equal stamps."""
        q = {stamp_ns(m.header.stamp): list(m.position) for m in self.states}
        rows = [
            np.array(m.points[0].positions) - np.array(q[stamp_ns(m.header.stamp)])
            for m in self.refs
            if stamp_ns(m.header.stamp) in q and stamp_ns(m.header.stamp) >= after_s * 1e9
        ]
        return np.degrees(np.array(rows))
