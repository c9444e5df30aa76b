"""Benchmark: accuracy against cost of the fractional operators' exact window (the exponential tail
kept), over the orders the controller uses. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_fractional.py [--windows 25,50,100,200,500,1000]

For each window length L it reports the error measures that `test/test_fractional.py` bounds:
  full    max |D^α f − full-memory GL sum| / scale on a random walk + sine, 12 s, k ∈ {600, 5000, 11999}
          (bound 1e-5; scale = h^(−α)·Σ|wₖ|·max|f|)
  rl      max relative error against analytic Riemann–Liouville D^α t^p, p ∈ {0, 1, 2}, t ≥ 2 s
          (bound 5e-3: the GL discretisation itself, O(h/t), dominates it)
  rl0.5   the same at t = 0.5 s (bound 1.5e-2)
  drift   relative error of I^0.3 1 at 60 s (bound 1e-4)
and the cost of one push of the proposed controller's bank (4 signals × 2 operators).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cdam_control.fractional import FractionalBank, FractionalMemory, gl_weights, rl_power

H = 1e-3
ORDERS = [-0.5, -0.3, -0.01, 0.05, 0.5, 0.7, 1.05, 1.5]
BOUNDS = {"full": 1e-5, "rl": 5e-3, "rl0.5": 1.5e-2, "drift": 1e-4}


def run_bank(orders: list[float], f: np.ndarray, memory: FractionalMemory) -> np.ndarray:
    bank = FractionalBank([orders], H, memory)
    return np.array([bank.push([v])[0] for v in f])


def full_sum_error(mem: FractionalMemory) -> float:
    rng = np.random.default_rng(1)
    n = 12_000
    f = np.cumsum(rng.normal(size=n)) * 1e-2 + np.sin(np.arange(n) * H * 3.0)
    out = run_bank(ORDERS, f, mem)
    worst = 0.0
    for i, a in enumerate(ORDERS):
        for k in (600, 5_000, n - 1):
            w = gl_weights(a, k + 1)
            full = H ** (-a) * np.dot(w, f[k::-1])
            scale = H ** (-a) * np.sum(np.abs(w)) * np.max(np.abs(f[: k + 1]))
            worst = max(worst, abs(out[k, i] - full) / scale)
    return worst


def analytic_errors(mem: FractionalMemory) -> tuple[float, float]:
    n = 20_000
    t = np.arange(n) * H
    late, early = 0.0, 0.0
    for p in (0.0, 1.0, 2.0):
        out = run_bank(ORDERS, t**p, mem)
        for i, a in enumerate(ORDERS):
            for t_check in (0.5, 2.0, 10.0, 19.999):
                k = round(t_check / H)
                exact = rl_power(a, p, t[k])
                rel = abs(out[k, i] - exact) / abs(exact)
                if t_check < 1:
                    early = max(early, rel)
                else:
                    late = max(late, rel)
    return late, early


def drift_error(mem: FractionalMemory) -> float:
    n = 60_000
    out = run_bank([-0.3], np.ones(n), mem)
    exact = rl_power(-0.3, 0.0, (n - 1) * H)
    return abs(out[-1, 0] - exact) / exact


def push_cost(mem: FractionalMemory, steps: int = 20_000) -> tuple[float, int]:
    bank = FractionalBank([[0.05, 1.05], [0.5, 1.5], [-0.01, 0.99], [-0.3, 0.7]], H, mem)
    f = np.ones(4)
    bank.push(f)
    t0 = time.perf_counter()
    for _ in range(steps):
        bank.push(f)
    return (time.perf_counter() - t0) / steps * 1e6, bank.n_nodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--windows", default="25,50,100,200,500,1000")
    args = ap.parse_args()
    windows = [int(w) for w in args.windows.split(",")]
    print("bounds (test/test_fractional.py): " + ", ".join(f"{k} <= {v:g}" for k, v in BOUNDS.items()))
    head = f"{'window':>6} {'nodes':>5} {'full':>9} {'rl':>9} {'rl0.5':>9} {'drift':>9} {'push us':>8}  within"
    print(head)
    print("-" * len(head))
    for L in windows:
        mem = FractionalMemory(window=L)
        figs = {"full": full_sum_error(mem)}
        figs["rl"], figs["rl0.5"] = analytic_errors(mem)
        figs["drift"] = drift_error(mem)
        cost, nodes = push_cost(mem)
        ok = all(figs[k] <= BOUNDS[k] for k in BOUNDS)
        cells = " ".join(f"{figs[k]:9.2e}" for k in ("full", "rl", "rl0.5", "drift"))
        print(f"{L:6d} {nodes:5d} {cells} {cost:8.2f}  {'yes' if ok else 'no'}")


if __name__ == "__main__":
    main()
