"""`sim_rig`: the driver and the CAN-mode plant simulator in one process on one in-process CAN
bus (`cdam_driver.bus.InProcessBus`; python-can's virtual bus does not cross processes either),
so that

    ros2 run cdam_control sim_rig
    ros2 run cdam_control controller_node --ros-args --params-file config/controller_retuned.yaml
    ros2 run cdam_control reference_node

run the whole stack as on the rig: torque_command → driver → C610 frames → simulated ESCs and
motors → feedback frames → motor_states, and the simulated joint encoders → joint_states.
"""

from __future__ import annotations

import argparse
import sys

from rclpy.parameter import Parameter

from cdam_common.node import run
from cdam_control.plant_sim_node import PlantSimNode
from cdam_driver.driver_node import DriverNode

CHANNEL = "cdam_sim_rig"


DRIVER_LOOPS = ("lockstep", "timer", "thread")


DESCRIPTION = (
    "The simulated rig: driver_node and the CAN-mode plant simulator (plant_sim) in one process, on one "
    "in-process CAN bus. Run controller_node and reference_node beside it as on the rig."
)
EPILOG = (
    "Parameters go after --ros-args, prefixed with the node they belong to: "
    "sim_rig --ros-args -p plant_sim:plant_file:=rig.yaml -p plant_sim:encoders:=false -p driver:enabled:=true"
)


def build(driver_loop: str = "lockstep", manager: bool = False) -> list:
    """The nodes of the simulated rig: plant_sim_node in CAN mode on an in-process bus, and
    driver_node (its loop `driver_loop`) or, with `manager`, the one-process control manager."""
    bus = [Parameter("interface", value="inprocess"), Parameter("channel", value=CHANNEL)]
    plant = PlantSimNode(parameter_overrides=[Parameter("mode", value="can"), *bus])
    try:
        if manager:  # the plant keeps its own loop thread (the rig's ESCs and encoders)
            from cdam_control.control_manager import make

            return [*make(bus), plant]
        return _with_driver(plant, bus, driver_loop)
    except BaseException:
        plant.destroy_node()  # its loop thread must not outlive a start-up that failed
        raise


def _with_driver(plant: PlantSimNode, bus: list[Parameter], driver_loop: str) -> list:
    # lockstep: the plant runs on its own thread with absolute deadlines (it is the clock of the
    # simulated rig) and the driver's cycle right after each period on that thread, reading the
    # feedback just sent: one 1 kHz Python thread, not two fighting for the GIL, and one wake-up
    # a period fewer. Each command frame still goes out as the command arrives (the executor's
    # thread). On the rig, driver_node keeps its own loop; `timer`/`thread` play that here.
    loop = "none" if driver_loop == "lockstep" else driver_loop
    driver = DriverNode(parameter_overrides=[*bus, Parameter("loop", value=loop)])
    if driver_loop == "lockstep":
        plant.after_period = driver.cycle
    return [plant, driver]


def main(args: list[str] | None = None) -> int:
    """The `sim_rig` entry point: the rig's nodes in one process."""
    argv = sys.argv if args is None else args
    ros_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    ap = argparse.ArgumentParser(prog="sim_rig", description=DESCRIPTION, epilog=EPILOG)
    ap.add_argument(
        "--driver-loop",
        choices=DRIVER_LOOPS,
        default="lockstep",
        help="the driver's cycle: after each plant period (default), on an executor timer, or on its own thread",
    )
    ap.add_argument(
        "--manager",
        action="store_true",
        help="control_manager's driver and controller in this process too (give the controller's params file)",
    )
    opts = ap.parse_args(argv[1:ros_at])
    return run(lambda: build(opts.driver_loop, opts.manager), [argv[0], *argv[ros_at:]])


if __name__ == "__main__":
    sys.exit(main())
