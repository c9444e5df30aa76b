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

from cdam_control.base_node import run
from cdam_control.plant_sim_node import PlantSimNode
from cdam_driver.driver_node import DriverNode

CHANNEL = "cdam_sim_rig"


DRIVER_LOOPS = ("lockstep", "timer", "thread")


def build(driver_loop: str = "lockstep") -> list:
    bus = [Parameter("interface", value="inprocess"), Parameter("channel", value=CHANNEL)]
    plant = PlantSimNode(parameter_overrides=[Parameter("mode", value="can"), *bus])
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
    argv = sys.argv if args is None else args
    ros_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    ap = argparse.ArgumentParser(prog="sim_rig", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--driver-loop",
        choices=DRIVER_LOOPS,
        default="lockstep",
        help="the driver's cycle: after each plant period (default), on an executor timer, or on its own thread",
    )
    opts = ap.parse_args(argv[1:ros_at])
    return run(lambda: build(opts.driver_loop), argv)


if __name__ == "__main__":
    sys.exit(main())
