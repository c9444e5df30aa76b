"""Benchmark: cdam-analyze on a 60 s, 1 kHz bag (5 topics, 300,000 messages). Prints figures.

.venv/bin/python bench/bench_analysis.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from cdam_control import bag
from cdam_control.analysis import analyse, load_bag
from cdam_control.controllers import SIGNALS

JOINTS = ("joint1", "joint2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    n = int(args.seconds * 1000)
    topics = {**bag.TOPICS, "/motor_states": bag.JOINT_STATE}
    layout = bag.state_layout(SIGNALS, JOINTS)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run"
        t0 = time.perf_counter()
        with bag.BagWriter(path, topics) as w:
            for k in range(n):
                ns = k * 1_000_000
                q = [math.sin(k * 1e-3), math.cos(k * 1e-3)]
                w.write("/joint_states", ns, bag.joint_state(ns, JOINTS, position=q))
                w.write("/reference_sample", ns, bag.reference_sample(ns, JOINTS, q, q, q))
                w.write("/torque_command", ns, bag.joint_state(ns, JOINTS, effort=q))
                w.write("/motor_states", ns, bag.joint_state(ns, JOINTS, position=q, velocity=q, effort=q))
                w.write("/controller_state", ns, bag.controller_state(layout, np.zeros(2 * len(SIGNALS))))
            count = w.count
        write_s = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in path.iterdir())
        t0 = time.perf_counter()
        series = load_bag(path)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        analyse(series, None, None, 50.0, 1.8)
        analyse_s = time.perf_counter() - t0
    print(f"bag: {count} messages, {args.seconds:g} s at 1 kHz, {size / 1e6:.1f} MB (writing took {write_s:.1f} s)")
    print(f"cdam-analyze: read + match {load_s:.2f} s, figures {analyse_s:.3f} s, total {load_s + analyse_s:.2f} s")


if __name__ == "__main__":
    main()
