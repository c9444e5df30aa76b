"""control_manager: the driver and the controller wired in-process (cdam_control/control_manager.py),
over the virtual CAN plant in simulated time: it tracks as the pair does, nothing on the network
commands the ESCs, and every safety rule of the pair ends in zero current on the bus."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from cdam_common.node import set_stamp
from cdam_control.scenarios import POSE
from cdam_driver.bus import to_frame
from cdam_driver.c610 import decode_command
from test.rosutil import CONFIG, CanLoop, Probe, ros_session, spin_until

CYCLOID = {"start": list(POSE), "amplitude": [0.5, 0.4], "period": 2.0, "repetitions": 2, "spacing": 0.05}
SHIPPED = CONFIG / "controller_tuned.yaml"


def _rmse(controller: str, manager: bool) -> np.ndarray:
    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, SHIPPED, controller, CYCLOID, manager=manager)
        loop.run(3.0)
        counts = loop.ctrl.counts
        assert counts["ticks"] > 2500 and counts["non_finite_output"] == 0, counts
        if manager:  # every tick's torque reached the driver as a call
            assert loop.driver.counts["commands"] >= counts["ticks"] - 5, (loop.driver.counts, counts)
        q_r = np.array([m.points[0].positions for m in loop.refs])
        assert np.all(np.ptp(q_r, axis=0) > 0.3), "the reference did not run"
        return loop.rmse_deg(after_s=1.0)


@pytest.mark.parametrize("controller", ["ladrc", "composite"])
def test_it_tracks_as_the_pair_does(controller: str) -> None:
    """The composite reads the motor angle from the driver in the same period: no DDS crossing."""
    pair, manager = _rmse(controller, False), _rmse(controller, True)
    print(f"{controller} RMSE [deg]: pair {pair.round(3)}, manager {manager.round(3)}")
    assert np.all(manager <= 1.25 * pair + 0.01), (pair, manager)


def test_no_torque_command_from_the_network_reaches_the_escs_and_the_monitor_copy_is_decimated() -> None:
    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, SHIPPED, "ladrc", CYCLOID, manager=True)
        assert loop.driver.commanders is None and loop.driver.count_subscribers("torque_command") == 0
        monitor = loop.probe.record(JointState, "torque_command")
        assert spin_until(executor, lambda: loop.ctrl.pub_torque.get_subscription_count() >= 1, 500)
        rogue = Probe(ctx, executor, "rogue")
        for _ in range(500):  # a peer commanding 1.5 N m, stamped now, every period
            msg = JointState()
            msg.name, msg.effort = ["joint1", "joint2"], [1.5, 1.5]
            set_stamp(msg.header.stamp, loop.plant.now_ns())
            rogue.publish(JointState, "torque_command", msg)
            loop.run(0.001)
        ticks = loop.ctrl.counts["ticks"]
        # the driver took the law's commands, one a tick, and none of the peer's 500
        assert ticks - 2 <= loop.driver.counts["commands"] <= ticks + 1, (loop.driver.counts, ticks)
        assert loop.driver.counts["commands_refused"] == 0
        ours = [m for m in monitor if list(m.effort) != [1.5, 1.5]]
        assert 0.05 * ticks <= len(ours) <= 0.15 * ticks  # every 10th tick (monitor_decimation)


def _bus_currents(bus) -> list[tuple[int, int]]:
    """(mA ESC 1, mA ESC 2) of every command frame waiting on `bus`."""
    out = []
    while (m := bus.recv(0.0)) is not None:
        if m.arbitration_id == 0x200:
            ma = decode_command(to_frame(m))
            out.append((ma[1], ma[2]))
    return out


def test_silent_encoders_and_shutdown_end_in_zero_current_on_the_bus() -> None:
    import can

    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, SHIPPED, "ladrc", CYCLOID, manager=True)
        bus = can.Bus(interface="virtual", channel=loop.channel, receive_own_messages=False)
        try:
            loop.run(1.0)
            assert any(a or b for a, b in _bus_currents(bus))
            # the encoders fall silent, the driver's period goes on: the controller's watchdog
            # zeroes the torque, which reaches the bus through the driver core
            loop.plant.publish_state = lambda stamp: None  # type: ignore[method-assign]
            for _ in range(40):
                loop.plant.tick()
                loop.driver.cycle()
                for _ in range(3):
                    executor.spin_once(timeout_sec=0.001)
            assert loop.ctrl.sup.fault and _bus_currents(bus)[-10:] == [(0, 0)] * 10, loop.ctrl.sup.fault
            # shutdown in control_manager's order: the controller's zero, then the driver's
            loop.ctrl.on_shutdown()
            loop.driver.on_shutdown()
            last = _bus_currents(bus)
            assert last and set(last) == {(0, 0)} and loop.driver.bus is None
        finally:
            bus.shutdown()


def test_a_non_finite_joint_state_gives_zero_current() -> None:
    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, SHIPPED, "ladrc", CYCLOID, manager=True)
        loop.run(0.5)
        assert any(v != 0.0 for v in loop.driver.last_currents.values())
        loop.ctrl.joint_state(loop.plant.now_ns() + 500_000, ["joint1", "joint2"], [math.nan, 0.0])
        loop.driver.cycle()  # (the period's frame had gone out: the zero goes with the next)
        assert all(v == 0.0 for v in loop.driver.last_currents.values())
        assert "non-finite" in loop.ctrl.sup.fault, loop.ctrl.sup.fault
