"""Benchmark: controller step cost, fractional-operator cost against memory length, and the
real-time factor of one 20 s cdam-sim run. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_controllers.py [--steps 20000] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

import numpy as np

from cdam_control.controllers import CONTROLLERS, make_controller
from cdam_control.fractional import FractionalBank, FractionalMemory
from cdam_control.params import load_controller_config
from cdam_control.scenarios import POSE, SCENARIOS
from cdam_control.sim import simulate, write_bag

H = 1e-3


def percentiles(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_step(name: str, steps: int) -> tuple[float, float]:
    cfg = load_controller_config("controller_retuned.yaml")
    c = make_controller(name, cfg.params_for(name), H, cfg.torque_limit)
    c.reset(POSE)
    t = np.arange(steps) * H
    q_r, dq_r, ddq_r = SCENARIOS["sim1"].reference.sample(t)
    rng = np.random.default_rng(0)
    y = q_r + rng.normal(0, 1e-3, size=q_r.shape)
    clock = time.perf_counter_ns
    samples = []
    step = c.step
    theta = y if c.uses_motor_angle else [None] * steps  # the motor side read as the link side here
    for k in range(steps):
        t0 = clock()
        step(y[k], q_r[k], dq_r[k], ddq_r[k], theta[k])
        samples.append(clock() - t0)
    return percentiles(samples[100:])


def bench_fractional(window: int, steps: int) -> tuple[float, float, int]:
    bank = FractionalBank([[0.05, 1.05], [0.5, 1.5], [-0.01, 0.99], [-0.3, 0.7]], H, FractionalMemory(window=window))
    f = np.ones(4)
    clock = time.perf_counter_ns
    samples = []
    for _ in range(steps):
        t0 = clock()
        bank.push(f)
        samples.append(clock() - t0)
    med, p99 = percentiles(samples[100:])
    return med, p99, bank.n_nodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )
    print(f"\ncontroller step, both joints ({args.steps} steps, retuned gains)")
    print(f"{'controller':<10} {'median us':>10} {'p99 us':>8}")
    for name in CONTROLLERS:
        med, p99 = bench_step(name, args.steps)
        print(f"{name:<10} {med:10.1f} {p99:8.1f}")
    print("\nfractional bank: 4 signals x 2 operators (the proposed controller's load)")
    print(f"{'window':>7} {'nodes':>6} {'median us':>10} {'p99 us':>8}")
    for window in (250, 500, 1000, 2000, 4000):
        med, p99, nodes = bench_fractional(window, min(args.steps, 10000))
        print(f"{window:7d} {nodes:6d} {med:10.1f} {p99:8.1f}")
    print(f"\ncdam-sim, one {args.duration:g} s run per case (simulation loop; bag writing separately)")
    print(f"{'scenario':<11} {'controller':<10} {'loop s':>7} {'RTF':>6} {'bag s':>6}")
    cfg = load_controller_config("controller.yaml")
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        for sc in ("sim1", "experiment"):
            for name in CONTROLLERS:
                c = make_controller(name, cfg.params_for(name), H, cfg.torque_limit)
                run = simulate(SCENARIOS[sc], c, args.duration)
                t0 = time.perf_counter()
                write_bag(run, Path(tmp) / f"{sc}-{name}")
                bag_s = time.perf_counter() - t0
                print(f"{sc:<11} {name:<10} {run.wall_time:7.2f} {run.real_time_factor:6.1f} {bag_s:6.2f}")


if __name__ == "__main__":
    main()
