"""In-process ROS 2 test harness: a private Context per test on its own domain, one executor,
bounded spin loops, simulated time driven by the test."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from cdam_control.base_node import SENSOR_QOS, set_stamp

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
