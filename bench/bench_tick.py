"""Benchmark: what one control period costs in this process's Python, piece by piece, with no
DDS: the supervisor and the law on a joint state (with a trajectory in force), the driver core
taking the command and encoding its frame, and feedback decoding. What control_manager's loop
spends beyond these is rclpy's and Fast DDS's (docs/realtime.md). Prints figures; asserts nothing.

    .venv/bin/python bench/bench_tick.py [--ticks 20000] [--controller ladrc]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from cdam_control.joint_trajectory import JointTrajectorySampler
from cdam_control.params import load_controller_config
from cdam_control.supervisor import Supervisor
from cdam_driver.c610 import Feedback, encode_feedback
from cdam_driver.core import DEFAULT_RULES, DriverCore

MS = 1_000_000
J = ["joint1", "joint2"]


def us(samples: list[int]) -> str:
    a = np.asarray(samples[len(samples) // 10 :], dtype=float) / 1e3  # after a warm-up
    return f"p50 {np.median(a):7.2f}  p99 {np.percentile(a, 99):7.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--controller", default="ladrc")
    args = ap.parse_args()
    cfg = replace(load_controller_config("controller_tuned.yaml"), controller=args.controller)
    sup = Supervisor(cfg)
    t = np.arange(0.0, 30.0, 0.05)
    q0 = np.array([-0.6, 0.6])
    one = np.ones((1, 2))
    pos = q0 + 0.3 * (1 - np.cos(np.pi * t[:, None])) * one
    vel = 0.3 * np.pi * np.sin(np.pi * t[:, None]) * one
    acc = 0.3 * np.pi**2 * np.cos(np.pi * t[:, None]) * one
    traj = JointTrajectorySampler.from_points(J, tuple(J), t, pos, vel, acc, None)
    core = DriverCore(J, [1, 2], [1.0, 1.0], [1, 1], [0.0, 0.0], [], 0.18, DEFAULT_RULES)
    core.activate()
    frames = [encode_feedback(Feedback(e, 100, 0, 0)) for e in (1, 2)]
    law, cmd_frame, fb = [], [], []
    q, dq = list(q0), [0.0, 0.0]
    sup.on_joint_state(MS, J, q, MS)
    sup.offer(traj, 2 * MS, (1, len(t)))
    clock = time.perf_counter_ns
    for k in range(args.ticks):
        now = (k + 2) * MS
        a = clock()
        for f in frames:
            core.feedback(f, now)
        b = clock()
        sup.on_motor_state(now - MS // 2, J, q, dq)  # a C610 reading half a period old, carried to `now`
        cmd = sup.on_joint_state(now, J, q, now)
        c = clock()
        assert cmd is not None
        if cmd.q_r is not None:  # the arm where the reference was (a perfect tracker: no guard trip)
            q = cmd.q_r.tolist()
            assert cmd.dq_r is not None
            dq = cmd.dq_r.tolist()
        core.on_cycle()
        if core.command(now, J, cmd.u.tolist(), now):
            core.frames(now)
        d = clock()
        fb.append(b - a)
        law.append(c - b)
        cmd_frame.append(d - c)
    print(f"{args.controller}, {args.ticks} periods, µs per period (after the first 10 %):")
    print(f"  feedback: two C610 frames decoded ........ {us(fb)}")
    print(f"  supervisor + law + reference sample ...... {us(law)}")
    print(f"  driver core: command checked, frame ...... {us(cmd_frame)}")
    print(f"  ticks {sup.counts['ticks']}, zero {sup.counts['zero_torque']}")


if __name__ == "__main__":
    main()
