"""Benchmark: the compiled closed loop (cdam_control.kernel) beside the scalar reference loop, in the
same run, and the kernels' compile time on a cold and a warm cache. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_fast.py [--runs 64] [--duration 20] [--workers N]

Batch: `--runs` plant variants drawn around config/plant.yaml (cable stiffness ×0.15–2, inertias
±30 %, payload 0–100 g, Coulomb ×0.5–2), experiment scenario, retuned gains, one controller at a
time. Scalar: one run of the same length with `sim.simulate`. Figures are simulated seconds per
wall-clock second; "us/tick" is wall time per simulated tick per core.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

from cdam_control import kernel
from cdam_control.controllers import CONTROLLERS, make_controller
from cdam_control.model import PlantParams
from cdam_control.params import load_controller_config
from cdam_control.scenarios import SCENARIOS
from cdam_control.sim import simulate


def variants(n: int, seed: int = 0) -> list[PlantParams]:
    base = PlantParams.from_yaml()
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k = rng.uniform(0.15, 2.0)
        s = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
        out.append(
            base.with_(
                k_s=(base.k_s[0] * k, base.k_s[1] * k),
                i1=base.i1 * s(0.7, 1.3),
                i2=base.i2 * s(0.7, 1.3),
                j_m=(base.j_m[0] * s(0.7, 1.3), base.j_m[1] * s(0.7, 1.3)),
                payload=s(0.0, 0.1),
                coulomb=(base.coulomb[0] * s(0.5, 2.0), base.coulomb[1] * s(0.5, 2.0)),
            )
        )
    return out


COMPILE = (
    "import time, warnings; warnings.simplefilter('ignore'); t0 = time.perf_counter();"
    "from cdam_control import kernel; from cdam_control.controllers import make_controller;"
    "from cdam_control.scenarios import SCENARIOS; t1 = time.perf_counter();"
    "c = make_controller('proposed', None, 1e-3, (1.8, 1.8));"
    "kernel.simulate(SCENARIOS['experiment'], c, 0.01); t2 = time.perf_counter();"
    "print(f'{t1 - t0:.2f} {t2 - t1:.2f}')"
)


def compile_times() -> list[tuple[str, float, float]]:
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold (empty cache)", "warm (cache filled)"):
            r = subprocess.run([sys.executable, "-c", COMPILE], env=env, capture_output=True, text=True, check=True)
            imp, first = (float(v) for v in r.stdout.split())
            out.append((label, imp, first))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    workers = args.workers or kernel.workers_default()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"({workers} workers), Python {platform.python_version()}, numpy {np.__version__}"
    )
    print("\ncompile: import, then the first call (compiles or loads every kernel)")
    for label, imp, first in compile_times():
        print(f"  {label:<20} import {imp:5.2f} s   first call {first:6.2f} s")

    cfg = load_controller_config("controller_retuned.yaml")
    sc = SCENARIOS["experiment"]
    plants = variants(args.runs)
    kernel.run_jobs([kernel.Job("ladrc", cfg.ladrc, sc, plants[0], duration=0.01)], progress=False)  # warm
    print(f"\nexperiment scenario, {args.duration:g} s runs: batch of {args.runs} plant variants vs one scalar run")
    head = (
        f"{'controller':<10} {'scalar sim-s/s':>14} {'batch sim-s/s':>14} {'speed-up':>9} "
        f"{'us/tick/core':>13} {'diverged':>9}"
    )
    print(head)
    print("-" * len(head))
    for name in CONTROLLERS:
        ctrl = make_controller(name, cfg.params_for(name), sc.h, cfg.torque_limit)
        t0 = time.perf_counter()
        simulate(sc, ctrl, args.duration, plant_params=plants[0])
        scalar = args.duration / (time.perf_counter() - t0)
        jobs = [kernel.Job(name, cfg.params_for(name), sc, p, duration=args.duration) for p in plants]
        t0 = time.perf_counter()
        res = kernel.run_jobs(jobs, workers=workers, progress=False)
        wall = time.perf_counter() - t0
        batch = args.runs * args.duration / wall
        per_tick = wall * workers / (args.runs * args.duration / sc.h) * 1e6
        bad = sum(not r.ok for r in res)
        print(f"{name:<10} {scalar:14.1f} {batch:14.1f} {batch / scalar:8.1f}x {per_tick:13.2f} {bad:9d}")


if __name__ == "__main__":
    main()
