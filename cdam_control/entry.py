"""The console scripts' entry points: each imports its node or tool only once a Ctrl-C can end
the start-up cleanly (numba, rclpy and the rosbags type store take seconds to import, and a
SIGINT while they import would otherwise print a KeyboardInterrupt traceback)."""

from __future__ import annotations

import importlib
import signal
import sys
from collections.abc import Callable


def _launch(module: str) -> Callable[[], int]:
    def main() -> int:
        # A process started in the background by a script inherits SIGINT ignored: a Ctrl-C or
        # `kill -INT` during the imports would be lost, and the node would run on once started
        # (`cdam_common.node.run` handles SIGINT from there on). Heard from the first instant.
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            target = importlib.import_module(module)
        except KeyboardInterrupt:
            print(f"{module.rsplit('.', 1)[-1]}: interrupted while starting", file=sys.stderr)
            return 130
        return int(target.main())

    return main


cdam_sim = _launch("cdam_control.sim")
cdam_tune = _launch("cdam_control.tune")
cdam_analyze = _launch("cdam_control.analysis")
cdam_identify = _launch("cdam_control.identify")
controller_node = _launch("cdam_control.controller_node")
reference_node = _launch("cdam_control.reference_node")
plant_sim_node = _launch("cdam_control.plant_sim_node")
driver_node = _launch("cdam_driver.driver_node")
sim_rig = _launch("cdam_control.sim_rig")
control_manager = _launch("cdam_control.control_manager")
bag_recorder_node = _launch("cdam_control.bag_recorder_node")
excitation_node = _launch("cdam_control.excitation_node")
