"""`sim_rig`: the driver and the CAN-mode plant simulator in one process on one virtual CAN bus
(python-can's virtual bus does not cross processes), so that

    ros2 run cdam_control sim_rig
    ros2 run cdam_control controller_node --ros-args --params-file config/controller_retuned.yaml
    ros2 run cdam_control reference_node

run the whole stack as on the rig: torque_command → driver → C610 frames → simulated ESCs and
motors → feedback frames → motor_states, and the simulated joint encoders → joint_states.
"""

from __future__ import annotations

import sys

from rclpy.parameter import Parameter

from cdam_control.base_node import run
from cdam_control.plant_sim_node import PlantSimNode
from cdam_driver.driver_node import DriverNode

CHANNEL = "cdam_sim_rig"


def build() -> list:
    bus = [Parameter("interface", value="virtual"), Parameter("channel", value=CHANNEL)]
    plant = PlantSimNode(parameter_overrides=[Parameter("mode", value="can"), *bus])
    # The plant runs on its own thread with absolute deadlines (it is the clock of the simulated
    # rig); the driver here on an executor timer, sending each command frame as it arrives: two
    # 1 kHz Python threads in one process fight for the GIL and double the latency
    # (bench/bench_loop.py). On the rig, driver_node keeps its own thread.
    driver = DriverNode(parameter_overrides=[*bus, Parameter("loop", value="timer")])
    return [plant, driver]


def main(args: list[str] | None = None) -> int:
    return run(build, args)


if __name__ == "__main__":
    sys.exit(main())
