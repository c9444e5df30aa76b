"""Benchmark: wall time of one cdam-tune study with one and with two worker processes sharing a
throw-away PostgreSQL server (test/pgserver.py), same budget. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_tune.py [--controller proposed] [--trials 60]

Each worker is a separate `cdam-tune` process, as on separate machines. One worker already
runs every trial's batch on both cores; what a second worker on the same two cores adds is the
overlap of one worker's serial part (the sampler, the trial's set-up, the database) with the
other's simulation. On two machines each worker would have its own cores.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test import pgserver


def run(url: str, study: str, workers: int, args: argparse.Namespace, tmp: Path) -> float:
    cmd = [sys.executable, "-m", "cdam_control.tune", "--controller", args.controller, "--trials", str(args.trials)]
    cmd += ["--repeats", "1", "--variants", str(args.variants), "--duration", str(args.duration)]
    cmd += ["--storage", url, "--study", study]
    t0 = time.perf_counter()
    procs = [
        subprocess.Popen([*cmd, "--out", str(tmp / f"{study}-{i}")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        for i in range(workers)
    ]
    for p in procs:
        _, err = p.communicate()
        if p.returncode:
            raise SystemExit(err.decode()[-2000:])
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--variants", type=int, default=16)
    ap.add_argument("--duration", type=float, default=8.0)
    args = ap.parse_args()
    if not pgserver.available():
        raise SystemExit(f"PostgreSQL binaries not found in {pgserver.PG_BIN}")
    with pgserver.postgres_server() as url, tempfile.TemporaryDirectory() as tmp:
        print(
            f"{args.controller}: {args.trials} trials x {args.variants} variants x 2 scenarios x {args.duration:g} s, "
            "PostgreSQL on 127.0.0.1"
        )
        for workers in (1, 2):
            wall = run(url, f"w{workers}", workers, args, Path(tmp))
            print(f"  {workers} worker(s): {wall:6.1f} s  ({args.trials / wall:.2f} trials/s)")


if __name__ == "__main__":
    main()
