"""The installed node executables start, and end cleanly on SIGINT and SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from test.rosutil import next_domain

EXECUTABLES = {
    "controller_node": "cdam_control.controller_node",
    "reference_node": "cdam_control.reference_node",
    "plant_sim_node": "cdam_control.plant_sim_node",
    "driver_node": "cdam_driver.driver_node",
    "sim_rig": "cdam_control.sim_rig",
    "bag_recorder_node": "cdam_control.bag_recorder_node",
}
ARGS = {
    "driver_node": ["--ros-args", "-p", "interface:=virtual", "-p", "channel:=exe_test"],
    "bag_recorder_node": ["--ros-args", "-p", "output_dir:=/tmp/cdam_exe_test_bags"],
}


def command(name: str) -> list[str]:
    exe = Path(sys.executable).with_name(name)  # the console script pip installed beside python
    return [str(exe)] if exe.exists() else [sys.executable, "-m", EXECUTABLES[name]]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("name", list(EXECUTABLES))
def test_starts_and_stops_cleanly(name: str, sig: signal.Signals) -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(next_domain())}
    proc = subprocess.Popen(
        [*command(name), *ARGS.get(name, [])], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)  # type: ignore[union-attr]
    reader.start()
    try:
        deadline = time.monotonic() + 60
        nodes = 2 if name == "sim_rig" else 1
        while sum("running" in line for line in lines) < nodes and time.monotonic() < deadline:
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.05)
        assert sum("running" in line for line in lines) == nodes, "".join(lines)
        time.sleep(0.3)  # spin a little
        proc.send_signal(sig)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(timeout=5)
    out = "".join(lines)
    assert proc.returncode == 0, out
    assert "shut down" in out and "Traceback" not in out and "shutdown:" not in out
    if name == "controller_node":
        assert "zero torque: shutting down" in out


def test_driver_without_a_bus_exits_2_with_one_line() -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(next_domain())}
    args = ["--ros-args", "-p", "channel:=no_such_can9"]
    proc = subprocess.run([*command("driver_node"), *args], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "cannot open socketcan bus 'no_such_can9'" in proc.stderr and "Traceback" not in proc.stderr
