"""Benchmark: what a long trajectory does to the control loop. `sim_rig` and `controller_node` run
as two processes; after a warm-up this process publishes one trajectory of `--points` points
(10 ms apart, starting where the arm holds; built and serialised before the measured window).
Prints the controller's period over the window around its arrival; asserts nothing.

    .venv/bin/python bench/bench_trajectory.py [--points 100000] [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def trajectory_bytes(points: int, start: tuple[float, float]) -> bytearray:
    """Cycloidal moves from `start`, 10 ms apart, the first point 1 s ahead, serialised."""
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from cdam_control.trajectories import Cycloidal, sample_reference

    reps = max(1, points // 200)
    t, (q, dq, ddq) = sample_reference(Cycloidal(start=start, delta=(0.3, 0.3), period=2.0), reps * 2.0, 0.01)
    m = JointTrajectory()
    m.joint_names = ["joint1", "joint2"]
    for k in range(len(t)):
        p = JointTrajectoryPoint(positions=q[k].tolist(), velocities=dq[k].tolist(), accelerations=ddq[k].tolist())
        sec, nsec = divmod(round((t[k] + 1.0) * 1e9), 1_000_000_000)
        p.time_from_start.sec, p.time_from_start.nanosec = int(sec), int(nsec)
        m.points.append(p)
    return bytearray(serialize_message(m))


def main() -> None:
    import struct

    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from cdam_common.node import SENSOR_QOS, TRAJECTORY_PUB_QOS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    args = ap.parse_args()
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "161"}
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "controller.json"
        ctrl_cmd = [py, "-m", "cdam_control.controller_node", "--ros-args", "--params-file"]
        ctrl_cmd += [str(ROOT / "config" / "controller_tuned.yaml"), "-p", f"stats_file:={stats}"]
        ctrl_cmd += ["-p", f"stats_seconds:={args.seconds}"]
        procs = [
            subprocess.Popen([py, "-m", "cdam_control.sim_rig"], env=env, stderr=subprocess.DEVNULL),
            subprocess.Popen(ctrl_cmd, env=env, stderr=subprocess.PIPE, text=True),
        ]
        # The trajectory is built and serialised here, before the window, and published as bytes
        # at its start: the window sees the controller's work only, not a publisher's.
        os.environ.update(env)
        rclpy.init()
        node = Node("bench_trajectory")
        held: list[list[float]] = []
        node.create_subscription(JointState, "joint_states", lambda m: held.append(list(m.position)), SENSOR_QOS)
        pub = node.create_publisher(JointTrajectory, "reference_trajectory", TRAJECTORY_PUB_QOS)
        deadline = time.monotonic() + args.warmup
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        raw = trajectory_bytes(args.points, tuple(held[-1]) if held else (-0.6, 0.6))
        time.sleep(args.seconds / 3)
        stamp = node.get_clock().now().nanoseconds
        raw[4:12] = struct.pack("<iI", *divmod(stamp, 1_000_000_000))
        pub.publish(bytes(raw))
        deadline = time.monotonic() + args.seconds * 2 / 3
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        node.destroy_node()
        rclpy.shutdown()
        for p in procs[::-1]:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(timeout=30)
        err = procs[1].stderr.read() if procs[1].stderr else ""
        s = json.loads(stats.read_text()) if stats.exists() else {}
    refused = [ln for ln in err.splitlines() if "reference_trajectory refused" in ln]
    print(
        f"controller over {args.seconds:g} s: {s.get('rate_hz', 0):.1f} ticks/s, period p99 "
        f"{s.get('period_p99_ms', float('nan')):.3f} ms, max {s.get('period_max_ms', float('nan')):.2f} ms, "
        f"misses (>2 ms) {s.get('misses_per_10k', float('nan')):.1f}/10k; trajectory "
        f"{'refused: ' + refused[0] if refused else 'accepted'}"
    )


if __name__ == "__main__":
    main()
