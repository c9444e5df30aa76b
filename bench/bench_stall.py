"""Benchmark: how often a participant joining the domain stalls the DDS writes of running nodes,
and what a recorder loses then (docs/realtime.md). Each start: `sim_rig` on the hand-written arm
(MuJoCo), a recorder of joint_states, motor_states, torque_command and /diagnostics, then
`controller_node` and a second recorder joining; the first recorder's bag is read after. Prints
figures; asserts nothing.

    .venv/bin/python bench/bench_stall.py [--starts 10] [--domain 61]

Per start: the longest single write of the driver's and the controller's writers (their
diagnostics' `writes_longest_ms`), the longest gap in the recorded motor_states' receive times
and in their stamps (a stamp gap the loop did not make is messages lost), and when the receive
gap began after the controller's start.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "bench" / "rigs" / "soft_lightly_damped.yaml"
STALL_MS = 300.0  # a write this long is FastDDS's shared-memory health check (333 ms by default)


def start(module: str, args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", module, "--ros-args", *args],
        env=env,
        cwd=ROOT,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )


def stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        print(f"pid {proc.pid} did not stop on SIGTERM within 20 s: killed", file=sys.stderr)


def one_start(tmp: Path, domain: int, settle: float, after: float) -> dict[str, float]:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
    rig = start(
        "cdam_control.sim_rig",
        [
            "-p",
            "plant_sim:engine:=mujoco",
            "-p",
            f"plant_sim:model_file:={RIG}",
            "-p",
            "plant_sim:initial_position:=[-1.5708, 0.0]",
        ],
        env,
        tmp / "sim_rig.log",
    )
    time.sleep(settle)
    topics = "topics:=[joint_states, motor_states, torque_command, /diagnostics]"
    rec = start(
        "cdam_control.bag_recorder_node",
        ["-p", "prefix:=a", "-p", f"output_dir:={tmp / 'a'}", "-p", topics],
        env,
        tmp / "rec_a.log",
    )
    time.sleep(settle)
    t0 = time.time()
    ctrl = start(
        "cdam_control.controller_node",
        ["--params-file", str(ROOT / "config" / "controller_tuned.yaml"), "-p", "controller:=ladrc"],
        env,
        tmp / "controller.log",
    )
    rec_b = start(
        "cdam_control.bag_recorder_node",
        ["-p", "prefix:=b", "-p", f"output_dir:={tmp / 'b'}", "-p", "topics:=[joint_states, torque_command]"],
        env,
        tmp / "rec_b.log",
    )
    time.sleep(after)
    for p in (rec_b, ctrl, rec, rig):
        stop(p)
    return read_bag(tmp / "a", t0)


def read_bag(folder: Path, t0: float) -> dict[str, float]:
    from cdam_control.bag import open_bag

    bags = sorted(folder.glob("a_*"))
    out = {
        "driver_ms": float("nan"),
        "controller_ms": float("nan"),
        "recv_gap_ms": float("nan"),
        "stamp_gap_ms": float("nan"),
        "at_s": float("nan"),
    }
    if not bags:
        return out
    with open_bag(bags[-1], print) as reader:
        for c in reader.connections:
            if c.topic == "/diagnostics":
                for con, _, raw in reader.messages(connections=[c]):
                    for s in reader.deserialize(raw, con.msgtype).status:
                        for kv in s.values:
                            if kv.key == "writes_longest_ms":
                                key = (
                                    "driver_ms"
                                    if s.name.startswith("driver")
                                    else "controller_ms"
                                    if s.name.startswith("controller")
                                    else ""
                                )
                                if key:
                                    out[key] = np.nanmax([out[key], float(kv.value)])
            elif c.topic == "/motor_states":
                recv, stamp = [], []
                for con, t, raw in reader.messages(connections=[c]):
                    m = reader.deserialize(raw, con.msgtype)
                    recv.append(t * 1e-9)
                    stamp.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
                if len(recv) > 1:
                    gaps = np.diff(recv)
                    k = int(np.argmax(gaps))
                    out["recv_gap_ms"] = 1e3 * float(gaps[k])
                    out["at_s"] = recv[k] - t0
                    out["stamp_gap_ms"] = 1e3 * float(np.max(np.diff(stamp)))
    return out


def main() -> None:
    from tqdm.auto import tqdm

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--domain", type=int, default=61, help="a ROS_DOMAIN_ID of its own (0-232)")
    ap.add_argument("--settle", type=float, default=3.0, help="s before the recorder, and again before the controller")
    ap.add_argument("--after", type=float, default=6.0, help="s the run goes on after the controller's start")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as root:
        for i in tqdm(range(args.starts), desc="bench_stall", unit="start", disable=None):
            tmp = Path(root) / f"s{i}"
            tmp.mkdir()
            rows.append(one_start(tmp, args.domain, args.settle, args.after))
    print(f"{'start':>5} {'driver ms':>10} {'ctrl ms':>8} {'recv gap':>9} {'stamp gap':>10} {'at s':>6}")
    for i, r in enumerate(rows):
        cells = (r["driver_ms"], r["controller_ms"], r["recv_gap_ms"], r["stamp_gap_ms"], r["at_s"])
        print(f"{i:5d} {cells[0]:10.1f} {cells[1]:8.1f} {cells[2]:9.0f} {cells[3]:10.0f} {cells[4]:6.2f}")
    stalled = [r for r in rows if r["driver_ms"] >= STALL_MS or r["controller_ms"] >= STALL_MS]
    driver = [r["stamp_gap_ms"] for r in rows if r["driver_ms"] >= STALL_MS]
    print(f"a write of {STALL_MS:g} ms or more in {len(stalled)} of {len(rows)} starts (driver's: {len(driver)})")
    if driver:
        print(
            f"recorded motor_states stamps jumped {min(driver):.0f}-{max(driver):.0f} ms "
            "where the driver's writer stalled"
        )


if __name__ == "__main__":
    main()
