"""Benchmark: tuning on the independent truth plant itself (MuJoCo rigs), scored on held-out rigs.

cdam-tune draws its families from model.py, the equations the controllers are built on. This
tunes on MuJoCo rigs instead: Optuna's multivariate TPE over the same search space as cdam-tune
(`tune.suggest`, `tune.params_from_values`), the first trial the shipped set of
`controller_tuned.yaml`, every trial scored on `--tune-rigs` seeded rigs (`mujoco_plant.draw_rig`
seeds from 100 on; the held-out rigs are seeds 0–11) with the run of bench_transfer (a hanging
hold of `--hold` s, then 0.5 / 0.4 rad cycloidal moves), by cdam-tune's objective: the CVaR90 of
the rigs' worst-joint RMSE + 5° × the mean saturated share (a non-finite run counts 180°).
The best set is then run on the 12 held-out rigs beside the shipped one.

The budget is far below the shipped study's (it ran 150 trials × 2 repeats × 48 runs per
controller on the compiled model.py loop): a MuJoCo run is the scalar loop, ~1.1 s of a core per 8 s run.

    .venv/bin/python bench/bench_tune_mujoco.py --controller ladrc --trials 60 --tune-rigs 8
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_transfer

from cdam_control import tune
from cdam_control.params import load_controller_config

TUNE_SEED0 = 100  # the tuning rigs' seeds start here; bench_transfer's held-out rigs are 0–11
FAILED = 180.0


def rig_score(rows: list[dict[str, Any]], obj: tune.Objective) -> float:
    """cdam-tune's objective over the rigs' runs (`tune.score`'s terms, without the torque TV)."""
    worst = np.array([max(r["rmse_deg"]) if math.isfinite(max(r["rmse_deg"])) else FAILED for r in rows])
    return tune.tail(worst, obj) + obj.w_saturation * float(np.mean([r["saturation"] for r in rows]))


def main() -> None:
    import optuna

    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="ladrc")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--tune-rigs", type=int, default=8)
    ap.add_argument("--hold", type=float, default=2.0)
    ap.add_argument("--moves", type=float, default=6.0, help="seconds of moves per tuning run")
    ap.add_argument("--params", default="controller_tuned.yaml", help="the set the study starts from")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    c = args.controller
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_controller_config(args.params)
    base, lim = cfg.params_for(c), cfg.torque_limit
    obj = tune.Objective(statistic="cvar")
    seeds = list(range(TUNE_SEED0, TUNE_SEED0 + args.tune_rigs))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=args.seed, multivariate=True)
    study = optuna.create_study(sampler=sampler)
    study.enqueue_trial(tune.space_values(c, base), user_attrs={"start": args.params})
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        for _ in tqdm(range(args.trials), desc=f"{c} trials"):
            trial = study.ask()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    gains = tune.params_from_values(c, tune.suggest(trial, c), base)
            except Exception:  # a point the dataclass refuses: scored as cdam-tune scores it
                study.tell(trial, 2 * FAILED)
                continue
            futures = [pool.submit(bench_transfer.run_rig, s, c, gains, lim, args.hold, args.moves) for s in seeds]
            study.tell(trial, rig_score([f.result() for f in futures], obj))
        wall = time.perf_counter() - t0
        best = tune.rounded(tune.params_from_values(c, study.best_params, base))
        held = {
            name: [pool.submit(bench_transfer.run_rig, s, c, g, lim, 3.0, 8.0) for s in range(12)]
            for name, g in (("shipped", base), ("tuned on MuJoCo", best))
        }
        rows = {name: [f.result() for f in fs] for name, fs in held.items()}
    start = study.trials[0].value
    print(
        f"{c}: {args.trials} trials on {len(seeds)} MuJoCo rigs in {wall:.0f} s; "
        f"score {start:.3f} (shipped) -> {study.best_value:.3f}"
    )
    print("on the 12 held-out rigs (hold 3 s, moves 8 s):")
    for name, rs in rows.items():
        print(f"  {name:>16}: {bench_transfer.targets(rs)}; score {rig_score(rs, obj):.3f}")
    if args.json:
        out = {
            "controller": c,
            "trials": args.trials,
            "wall_s": wall,
            "best": tune.space_values(c, best),
            "held_out": rows,
        }
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
