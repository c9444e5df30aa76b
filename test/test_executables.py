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

from test.rosutil import process_domain, start_until_running

EXECUTABLES = {
    "controller_node": "cdam_control.controller_node",
    "reference_node": "cdam_control.reference_node",
    "plant_sim_node": "cdam_control.plant_sim_node",
    "driver_node": "cdam_driver.driver_node",
    "sim_rig": "cdam_control.sim_rig",
    "control_manager": "cdam_control.control_manager",
    "bag_recorder_node": "cdam_control.bag_recorder_node",
}
ARGS = {
    "driver_node": ["--ros-args", "-p", "interface:=virtual", "-p", "channel:=exe_test"],
    "bag_recorder_node": ["--ros-args", "-p", "output_dir:=/tmp/cdam_exe_test_bags"],
    "control_manager": ["--ros-args", "-p", "driver:interface:=virtual", "-p", "driver:channel:=exe_test_cm"],
}


def command(name: str) -> list[str]:
    exe = Path(sys.executable).with_name(name)  # the console script pip installed beside python
    return [str(exe)] if exe.exists() else [sys.executable, "-m", EXECUTABLES[name]]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("name", list(EXECUTABLES))
def test_starts_and_stops_cleanly(name: str, sig: signal.Signals) -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}
    proc = subprocess.Popen(
        [*command(name), *ARGS.get(name, [])], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)  # type: ignore[union-attr]
    reader.start()
    try:
        deadline = time.monotonic() + 60
        nodes = 2 if name in ("sim_rig", "control_manager") else 1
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
    if name in ("controller_node", "control_manager"):
        assert "zero torque: shutting down" in out


def test_driver_without_a_bus_exits_2_with_one_line() -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}
    args = ["--ros-args", "-p", "channel:=no_such_can9"]
    proc = subprocess.run([*command("driver_node"), *args], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "cannot open socketcan bus 'no_such_can9'" in proc.stderr and "Traceback" not in proc.stderr


def test_sim_rig_refuses_an_unknown_driver_loop() -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}
    proc = subprocess.run(
        [*command("sim_rig"), "--driver-loop", "fast"], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert "--driver-loop: invalid choice: 'fast'" in proc.stderr and "Traceback" not in proc.stderr


def test_reference_node_refuses_an_excitation_beyond_the_torque_limit() -> None:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}
    args = ["--ros-args", "-p", "reference:=multisine", "-p", "period:=10.0", "-p", "amplitude:=[0.6, 0.6]"]
    args += ["-p", "band:=[0.2, 4.0]"]
    proc = subprocess.run([*command("reference_node"), *args], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "reference refused: joint 1 would need" in proc.stderr and "torque_limit 1.8 N m" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cdam_identify_refuses_a_bag_without_motor_states(tmp_path: Path) -> None:
    from cdam_control import bag

    path = tmp_path / "no_motor"
    with bag.BagWriter(path, {"/joint_states": bag.JOINT_STATE}) as w:
        w.write("/joint_states", 1, bag.joint_state(1, ["joint1", "joint2"], position=[0.0, 0.0]))
    exe = Path(sys.executable).with_name("cdam-identify")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cdam_control.identify"]
    proc = subprocess.run([*cmd, str(path), "--out", str(tmp_path / "p.yaml")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"cdam-identify: error: {path}: no 'motor_states' topic (has: joint_states); "
        "joint_states and motor_states are needed"
    )


def _env() -> dict[str, str]:
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}


def test_parameters_without_ros_args_are_refused_with_the_form_that_works() -> None:
    """`plant_sim_node plant_file:=x encoders:=false` ran on the defaults and exited 0."""
    proc = subprocess.run(
        [*command("plant_sim_node"), "plant_file:=x.yaml", "encoders:=false"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "parameters go after --ros-args" in proc.stderr
    assert "--ros-args -p plant_file:=x.yaml -p encoders:=false" in proc.stderr


def test_sim_rig_takes_a_plant_by_node_prefix_and_refuses_an_unprefixed_one(tmp_path: Path) -> None:
    plant = tmp_path / "rig.yaml"
    plant.write_text((Path(__file__).resolve().parents[1] / "config" / "plant.yaml").read_text())
    proc = subprocess.run(
        [*command("sim_rig"), "--ros-args", "-p", f"plant_file:={plant}"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr  # the plant loop stopped too
    assert "unknown parameter(s) for node 'driver': plant_file" in proc.stderr
    proc, out = start_until_running([*command("sim_rig"), "--ros-args", "-p", f"plant_sim:plant_file:={plant}"], _env())
    proc.send_signal(signal.SIGINT)
    out += proc.communicate(timeout=30)[0]
    assert proc.returncode == 0 and str(plant) in out and "Traceback" not in out, out
    helped = subprocess.run([*command("sim_rig"), "--help"], capture_output=True, text=True, timeout=60).stdout
    assert "plant_sim:plant_file:=" in helped and "so that" not in helped


@pytest.mark.parametrize("sigint_ignored", [False, True])
def test_ctrl_c_while_a_node_is_still_importing_ends_without_a_traceback(sigint_ignored: bool) -> None:
    # SIGINT ignored: as a script's `controller_node &` starts it (the shell ignores SIGINT in
    # background jobs); only the console script hears it then, `python -m` after its imports
    cmd = command("controller_node")
    if sigint_ignored and Path(cmd[0]).name != "controller_node":
        pytest.skip("the console scripts are not installed")
    proc = subprocess.Popen(
        cmd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sigint_ignored else None,
    )
    time.sleep(0.3)  # inside the imports (numba, rclpy: seconds)
    proc.send_signal(signal.SIGINT)
    try:
        out = proc.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the SIGINT was lost: the node ran on") from None
    assert "Traceback" not in out and proc.returncode in (0, 130), out


def test_sim_rig_on_a_mujoco_model_without_a_cable_exits_2_naming_file_and_tendon(tmp_path: Path) -> None:
    from cdam_control.mujoco_plant import RigGeometry

    xml = tmp_path / "rig.xml"
    xml.write_text(RigGeometry.from_yaml().mjcf().replace('<fixed name="joint2_cable"', '<fixed name="spare"'))
    args = ["--ros-args", "-p", "plant_sim:engine:=mujoco", "-p", f"plant_sim:model_file:={xml}"]
    proc = subprocess.run([*command("sim_rig"), *args], env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if "error" in ln.lower()]
    assert len(lines) == 1 and f"{xml}: no tendon named 'joint2_cable'" in lines[0], proc.stderr
