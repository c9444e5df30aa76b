"""Fault injection in the closed loop over the virtual CAN bus, in simulated time: dropped and
delayed commands, a stalled controller, a controller gone, a silent encoder, a bus flood. The
driver must reach zero current within command_timeout + 2 periods whenever the command is lost,
and the loop must recover when the fault ends. The measured times are printed (pytest -s)."""

from __future__ import annotations

import itertools
import os
import random
from pathlib import Path

import can
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from cdam_common.node import SENSOR_QOS
from cdam_control.controller_node import ControllerNode
from cdam_control.guard import VELOCITY_TAU
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.reference_node import ReferenceNode
from cdam_driver.driver_node import DriverNode
from test.rosutil import ros_session, sim_time, spin_until, wait_for_subscribers

MS = 1_000_000
CONFIG = Path(__file__).resolve().parents[1] / "config"
_CH = itertools.count()
TIMEOUT_MS = 50  # driver command_timeout


class Stack:
    """plant (CAN, time source) + driver + controller, with a relay in between that the test
    uses to drop, delay or stop torque commands."""

    def __init__(self, ctx, executor) -> None:
        ch = f"fault_{os.getpid()}_{next(_CH)}"
        bus = [Parameter("interface", value="virtual"), Parameter("channel", value=ch)]
        self.plant = PlantSimNode(
            context=ctx,
            parameter_overrides=[
                Parameter("mode", value="can"),
                *bus,
                Parameter("loop", value="none"),
                Parameter("publish_clock", value=True),
            ],
        )
        self.driver = DriverNode(
            context=ctx,
            parameter_overrides=[*bus, Parameter("loop", value="none"), Parameter("max_velocity", value=100.0)],
        )
        self.driver.now_ns = self.plant.now_ns
        self.ctrl = ControllerNode(
            context=ctx,
            cli_args=[
                "--ros-args",
                "--params-file",
                str(CONFIG / "controller_retuned.yaml"),
                "-r",
                "torque_command:=torque_raw",
            ],
            parameter_overrides=[*sim_time(), Parameter("controller", value="ladrc")],
        )
        # These tests measure the transport rules (timeouts, late and dropped commands) on a loop
        # that some of those faults destabilise: 20 ms and 80 ms delays, 90 % dropped commands and
        # a stall let joint 2 spin (55 rad/s seen), which the guard rightly stops, and every rule
        # after that would read zero. The guard is held open here, in the test only (no parameter
        # can do that); test_guard.py and test_runaway.py test it.
        self.ctrl.sup._gc = np.array([-np.inf, -np.inf, np.inf, np.inf, np.inf, np.inf, VELOCITY_TAU])
        self.ref = ReferenceNode(context=ctx, parameter_overrides=[*sim_time(), Parameter("lead_time", value=0.0)])
        self.relay_node = ControllerNode.__mro__[1]("relay", context=ctx)  # a plain rclpy Node
        self.pub = self.relay_node.create_publisher(JointState, "torque_command", SENSOR_QOS)
        self.relay_node.create_subscription(JointState, "torque_raw", self._relay, SENSOR_QOS)
        self.mode = "pass"
        self.drop_share = 0.0
        self.delay: list[tuple[int, JointState]] = []
        self.delay_ms = 0
        self.rng = random.Random(0)
        self.bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.executor = executor
        for n in (self.plant, self.driver, self.ctrl, self.ref, self.relay_node):
            executor.add_node(n)
        assert wait_for_subscribers(executor, self.relay_node, "torque_command", 1)
        assert wait_for_subscribers(executor, self.ctrl, "torque_raw", 1)
        self.currents: list[tuple[int, int, int]] = []  # (t, mA ESC1, mA ESC2) of every frame

    def _relay(self, msg: JointState) -> None:
        if self.mode == "pass" and (self.drop_share == 0 or self.rng.random() >= self.drop_share):
            if self.delay_ms:
                self.delay.append((self.plant.now_ns() + self.delay_ms * MS, msg))
            else:
                self.pub.publish(msg)

    def step(self, spin_controller: bool = True) -> None:
        self.plant.tick()
        now = self.plant.now_ns()
        while self.delay and self.delay[0][0] <= now:
            self.pub.publish(self.delay.pop(0)[1])
        if spin_controller:
            before = self.ctrl.counts["ticks"] + self.ctrl.counts["zero_torque"]
            spin_until(self.executor, lambda: self.ctrl.counts["ticks"] + self.ctrl.counts["zero_torque"] > before, 50)
        for _ in range(3):
            self.executor.spin_once(timeout_sec=0.001)
        self.driver.cycle()
        while (m := self.bus.recv(0.0)) is not None:
            if m.arbitration_id == 0x200:
                a = int.from_bytes(bytes(m.data[0:2]), "big", signed=True)
                b = int.from_bytes(bytes(m.data[2:4]), "big", signed=True)
                self.currents.append((now, a, b))

    def run(self, ms: int, **kw: bool) -> None:
        for _ in range(ms):
            self.step(**kw)

    def first_zero_after(self, t0: int) -> int | None:
        return next((t for t, a, b in self.currents if t >= t0 and a == 0 and b == 0), None)

    def zero_delay(self, t0: int) -> float:
        """ms from the last command the driver accepted to the first zero-current frame after t0."""
        tz = self.first_zero_after(t0)
        assert tz is not None, "never zeroed"
        last = self.driver.core.command_received
        assert last is not None
        return (tz - min(last, tz)) / MS

    def nonzero_after(self, t0: int) -> bool:
        return any(a or b for t, a, b in self.currents if t >= t0)


@pytest.fixture
def stack():
    with ros_session() as (ctx, executor):
        s = Stack(ctx, executor)
        s.run(400)  # tracking, torque on the motors
        assert s.nonzero_after(300 * MS)
        yield s
        s.driver.on_shutdown()
        s.plant.on_shutdown()
        s.bus.shutdown()


def report(name: str, ms: float, since: str = "the last command", bound: int = TIMEOUT_MS + 2) -> None:
    print(f"\n[fault] {name}: zero current {ms:.0f} ms after {since} (bound {bound} ms)")


def test_commands_stop(stack: Stack) -> None:
    stack.mode = "stop"
    t0 = stack.plant.now_ns()
    stack.run(80)
    d = stack.zero_delay(t0)
    assert d <= TIMEOUT_MS + 2
    report("command stream stopped", d)
    stack.mode = "pass"
    stack.run(50)
    assert stack.nonzero_after(stack.plant.now_ns() - 20 * MS)  # recovered


def test_controller_stalls_200_ms(stack: Stack) -> None:
    t0 = stack.plant.now_ns()
    stack.executor.remove_node(stack.ctrl)  # the controller gets no CPU for 200 ms
    stack.run(200, spin_controller=False)
    stack.executor.add_node(stack.ctrl)
    d = stack.zero_delay(t0)
    assert d <= TIMEOUT_MS + 2
    report("controller stalled 200 ms", d)
    stack.run(100)
    assert stack.nonzero_after(stack.plant.now_ns() - 50 * MS)


def test_controller_killed(stack: Stack) -> None:
    stack.executor.remove_node(stack.ctrl)
    stack.ctrl.destroy_node()
    t0 = stack.plant.now_ns()
    for _ in range(80):
        stack.step(spin_controller=False)
    d = stack.zero_delay(t0)
    assert d <= TIMEOUT_MS + 2
    report("controller killed", d)
    tz = stack.first_zero_after(t0)
    stack.run(200, spin_controller=False)
    assert not stack.nonzero_after(tz)  # and it stays zero


@pytest.mark.parametrize("share", [0.3, 0.9])
def test_dropped_commands_keep_the_loop_alive(stack: Stack, share: float) -> None:
    stack.drop_share = share
    t0 = stack.plant.now_ns()
    stack.run(300)
    # Gaps of dropped commands are far shorter than command_timeout: never zeroed, still tracking.
    assert stack.first_zero_after(t0) is None
    assert stack.driver.counts["commands"] > 0 and stack.ctrl.sup.fault == ""


def test_delayed_commands(stack: Stack) -> None:
    stack.delay_ms = 20  # late, but within command_timeout: accepted
    t0 = stack.plant.now_ns()
    stack.run(100)
    assert stack.first_zero_after(t0 + 30 * MS) is None
    stack.delay_ms = 80  # older than command_timeout when they arrive: refused, zero current
    t1 = stack.plant.now_ns()
    stack.run(150)
    d = stack.zero_delay(t1)
    assert d <= TIMEOUT_MS + 2
    report("commands delayed 80 ms", d)
    assert stack.driver.counts["commands_refused"] > 0
    stack.delay_ms = 0
    stack.delay.clear()
    stack.run(50)
    assert stack.nonzero_after(stack.plant.now_ns() - 20 * MS)


def test_encoder_silent_then_back(stack: Stack) -> None:
    # joint_states stop (the plant keeps running, the controller hears nothing): the controller's
    # watchdog zeroes its torque, and the driver passes zeros on.
    real = stack.plant.publish_state
    stack.plant.publish_state = lambda stamp: None  # type: ignore[method-assign]
    t0 = stack.plant.now_ns()
    stack.run(60, spin_controller=False)
    for _ in range(20):
        stack.executor.spin_once(timeout_sec=0.001)
    stack.run(20, spin_controller=False)
    tz = stack.first_zero_after(t0)
    assert tz is not None and tz - t0 <= (20 + 5 + 2 + 2) * MS  # state_timeout + watchdog + 2 periods
    report("encoders silent (controller watchdog)", (tz - t0) / MS, "the last joint state", 29)
    stack.plant.publish_state = real  # type: ignore[method-assign]
    stack.run(100)
    assert stack.nonzero_after(stack.plant.now_ns() - 50 * MS)


def test_can_flood(stack: Stack) -> None:
    noise = can.Bus(
        interface="virtual", channel=stack.driver.get_parameter("channel").value, receive_own_messages=False
    )
    for _ in range(100):
        for k in range(50):
            noise.send(can.Message(arbitration_id=0x300 + k % 8, data=bytes(8), is_extended_id=False))
        stack.step()
    noise.shutdown()
    assert stack.driver.refused["unknown_id"] >= 5000
    assert stack.nonzero_after(stack.plant.now_ns() - 50 * MS)  # still commanding torque
    assert stack.first_zero_after(stack.plant.now_ns() - 100 * MS) is None
