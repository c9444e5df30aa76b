"""`control_manager`: the driver and the controller in one process, the ros2_control way: one
real-time thread reads the C610 feedback and the latest joint sample, runs the supervisor and
the law, and writes the CAN frame, with no message in the loop.

    ros2 run cdam_control control_manager --ros-args \\
        --params-file config/driver.yaml --params-file config/controller_tuned.yaml

The process holds the two lifecycle nodes `driver` and `controller` of `driver_node` and
`controller_node`, so the same params files apply, and `-p driver:interface:=virtual` or
`-p controller:controller:=ladrc` reach one of them. Both run on the executor's thread, which
gets the real-time profile (SCHED_FIFO, memory locked): a `joint_states` message ticks the law,
whose torque goes to the driver core as a call and out on the bus at once; the driver's period
(an executor timer) takes the feedback, hands the motor angle to the law (the composite reads
it), and sends the period's frame if no command has. On a rig without joint encoders
(`-p driver:publish_joint_states:=true`) the period also ticks the law on the motor-side joint
angle, then writes: read, update, write on one timer.

`torque_command` is not taken from the network here: it is published for bags and monitors
only, every `controller:monitor_decimation`-th tick, and only while something subscribes (as are
`motor_states`, `reference_sample` and `controller_state`). `reference_trajectory`, parameters,
lifecycle, `/diagnostics`, `~/reset` and `~/home` work as in the two nodes, and so does every
safety rule (the supervisor's and the driver core's: stale or lost feedback, the watchdogs,
non-finite values, shutdown). docs/realtime.md says when to run this and when the pair.
"""

from __future__ import annotations

import sys

from rclpy.parameter import Parameter

from cdam_common.node import run
from cdam_control.controller_node import ControllerNode
from cdam_driver.driver_node import DriverNode


def connect(driver: DriverNode, controller: ControllerNode) -> None:
    """Wire the two in-process: the driver's motor angles (and, on a rig without encoders, its
    joint angles) into the supervisor each period. (The controller's torque goes to
    `driver.take_torque`, its `sink`, given when it is made.)"""
    driver.on_feedback = controller.motor_state
    if driver.pub_joints is not None:
        driver.on_joint_positions = controller.joint_state


def make(driver_overrides: list[Parameter] | None = None) -> list:
    """The two nodes, wired in-process, the controller first: at shutdown its zero goes through
    the driver, then the driver zeroes the bus and closes it. `driver_overrides` go to the driver
    (sim_rig's in-process bus)."""
    # The driver's period on the executor's thread (the thread the law ticks on): one thread.
    over = [*(driver_overrides or []), Parameter("loop", value="timer")]
    driver = DriverNode(parameter_overrides=over, in_process=True)
    try:
        controller = ControllerNode(sink=driver.take_torque, in_process_motor_states=True)
    except BaseException:
        driver.destroy_node()
        raise
    connect(driver, controller)
    return [controller, driver]


def main(args: list[str] | None = None) -> int:
    """The `control_manager` entry point."""
    return run(make, args)


if __name__ == "__main__":
    sys.exit(main())
