"""Benchmark: the shipped gains on rigs the tuner never saw (independent MuJoCo rigs).

Each of `--rigs` seeded rigs is drawn by `mujoco_plant.draw_rig` over the stated rig ranges
(`rig_ranges.RIG_RANGES`: cables 30–600 N m/rad damped 2–20 % of critical, slack, payload,
periodic disturbance torques inside or outside 0.5–4 Hz, torque noise; 0.044° encoders, 1 mA current
steps, one-sample delay). `--rig FILE` runs a rig geometry file instead (bench/rigs/ holds one written
by hand).
On each, every controller of `--params` (default the shipped `controller_tuned.yaml`, no per-rig
tuning) holds the hanging start for `--hold` seconds, then tracks cycloidal moves of 0.5 / 0.4 rad
in 2 s, back and forth, in the scalar loop (`sim.simulate`, the node's supervisor included).

Prints per rig and controller: the largest excursion while holding [deg], RMSE of the moves per
joint [deg] and the saturated share; then per controller the counts against the targets
(RMSE ≤ 0.5° and ≤ 2° on both joints, hold excursion ≤ 1°, saturation ≤ 5 %).

`--disturbance-stop S` ends each rig's periodic disturbance S s into the hold and adds the
excursion over the hold's last second ("after"): a motion the disturbance forced dies out
there, a limit cycle it started goes on.

    .venv/bin/python bench/bench_transfer.py --rigs 12
    .venv/bin/python bench/bench_transfer.py --rigs 12 --disturbance-stop 1 --hold 4
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm.auto import tqdm

if TYPE_CHECKING:
    from cdam_control.mujoco_plant import RigFile

HANGING = (-math.pi / 2, 0.0)


def delay_periods(text: str) -> int:
    """`--delay`'s value (argparse type, the benches share it): a whole transport delay a rig plays."""
    from cdam_control.rig import MAX_DELAY_SAMPLES

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number of periods, got '{text}'") from None
    if not 0 <= value <= MAX_DELAY_SAMPLES:
        raise argparse.ArgumentTypeError(f"periods in [0, {MAX_DELAY_SAMPLES}], got {value}")
    return value


def one(
    seed: int,
    controller: str,
    params: str,
    hold: float,
    seconds: float,
    disturbance_stop: float = 0.0,
    rig: RigFile | None = None,
    delay: int | None = None,
) -> dict[str, Any]:
    """`controller` of the params file `params` on rig `seed` (`run_rig`)."""
    from cdam_control.params import load_controller_config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_controller_config(params)
    gains = cfg.params_for(controller)
    return run_rig(seed, controller, gains, cfg.torque_limit, hold, seconds, disturbance_stop, rig, delay)


def run_rig(
    seed: int,
    controller: str,
    gains: Any,
    torque_limit: tuple[float, float],
    hold: float,
    seconds: float,
    disturbance_stop: float = 0.0,
    rig: RigFile | None = None,
    delay: int | None = None,
) -> dict[str, Any]:
    """`controller` with its parameter set `gains` on MuJoCo rig `seed` (or on the rig file of
    `rig`, (path, disturbance amplitude [N m], its frequency [Hz], torque noise [N m]), the seed
    then only seeding its noise): the hanging hold, then the moves; the rig's periodic
    disturbance ends at `disturbance_stop` [s] if > 0; the transport delay is `delay` periods
    where given (else the rig effects' one). Returns the row the tables are made of."""
    from dataclasses import replace

    from cdam_control.controllers import make_controller
    from cdam_control.mujoco_plant import MujocoPlant, chosen_rig
    from cdam_control.scenarios import SCENARIOS
    from cdam_control.sim import simulate
    from cdam_control.trajectories import Cycloidal, Held
    from cdam_control.tune import cable_damping_ratios

    drawn = chosen_rig(seed, rig, delay)
    fx = replace(drawn.effects, disturbance_stop=disturbance_stop)
    moves = Held(Cycloidal(start=HANGING, delta=(0.5, 0.4), period=2.0), hold)
    sc = replace(SCENARIOS["experiment"], name=f"rig{seed}", reference=moves, slack=None).with_effects(fx)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = make_controller(controller, gains, sc.h, torque_limit)
    run = simulate(sc, ctrl, hold + seconds, seed, plant=MujocoPlant(drawn.geometry))
    holding = run.t < hold
    e = np.degrees(run.q_r - run.y)
    finite = bool(np.all(np.isfinite(run.y)))
    excursion = np.abs(np.degrees(run.y - np.array(HANGING))) if finite else np.full_like(run.y, math.inf)
    return {
        "rig": seed,
        "controller": controller,
        "k_s": list(drawn.geometry.cable_stiffness),
        "zeta": list(cable_damping_ratios(MujocoPlant(drawn.geometry).equivalent_params())),
        "stopped": run.stopped,  # the guard's words, or ""
        "hold_excursion_deg": float(excursion[holding].max()),
        "hold_last_second_deg": float(excursion[holding & (run.t >= hold - 1.0)].max()),
        "rmse_deg": [float(v) for v in np.sqrt(np.mean(e[~holding] ** 2, axis=0))] if finite else [math.inf] * 2,
        "saturation": float(np.mean(np.abs(run.u[~holding]) >= np.asarray(torque_limit) - 1e-9)),
    }


def targets(rs: list[dict[str, Any]]) -> str:
    """The rows' counts against the targets, and their median and worst worst-joint RMSE."""
    worst = [max(r["rmse_deg"]) for r in rs]
    return (
        f"stopped by the guard {sum(bool(r['stopped']) for r in rs)}/{len(rs)}; "
        f"RMSE <= 0.5 deg on both joints {sum(w <= 0.5 for w in worst)}/{len(rs)}, "
        f"<= 2 deg {sum(w <= 2.0 for w in worst)}/{len(rs)}; "
        f"hold excursion <= 1 deg {sum(r['hold_excursion_deg'] <= 1.0 for r in rs)}/{len(rs)}; "
        f"saturated <= 5 % {sum(r['saturation'] <= 0.05 for r in rs)}/{len(rs)}; "
        f"median worst-joint RMSE {np.median(worst):.2f} deg, worst {max(worst):.2f} deg"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigs", type=int, default=12)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--params", default="controller_tuned.yaml")
    from cdam_control.controllers import CONTROLLERS

    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--hold", type=float, default=3.0, help="seconds at the hanging start before the moves")
    ap.add_argument("--moves", type=float, default=8.0, help="seconds of moves")
    ap.add_argument(
        "--disturbance-stop", type=float, default=0.0, help="seconds into the hold the disturbance ends (0: never)"
    )
    ap.add_argument(
        "--rig",
        default=None,
        help="a RigGeometry file instead of the drawn rigs (--rigs runs then differ only in their noise's seed)",
    )
    ap.add_argument(
        "--effects",
        type=float,
        nargs=3,
        default=(0.06, 2.3, 0.01),
        metavar=("A", "F", "NOISE"),
        help="with --rig: its periodic disturbance [N m] at [Hz] and torque noise [N m] (default %(default)s)",
    )
    ap.add_argument(
        "--delay",
        type=delay_periods,
        default=None,
        help="the transport delay [periods] (default the rig effects' 1; sim_rig's loop over CAN: 0)",
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if not (math.isfinite(args.disturbance_stop) and 0.0 <= args.disturbance_stop <= args.hold - 1.0):
        ap.error(f"--disturbance-stop: 0 (never) or at least 1 s before the hold ends, got {args.disturbance_stop}")
    after = args.disturbance_stop > 0
    ctrls = [c.strip() for c in args.controllers.split(",")]
    cases = [(s, c) for s in range(args.first, args.first + args.rigs) for c in ctrls]
    with ProcessPoolExecutor(args.workers) as pool:
        rig = None if args.rig is None else (args.rig, *args.effects)
        futures = [
            pool.submit(one, s, c, args.params, args.hold, args.moves, args.disturbance_stop, rig, args.delay)
            for s, c in cases
        ]
        rows = [f.result() for f in tqdm(futures, desc="runs")]
    on = f" on {args.rig} (disturbance {args.effects[0]:g} N m at {args.effects[1]:g} Hz)" if args.rig else ""
    delay = "" if args.delay is None else f", transport delay {args.delay} periods"
    print(
        f"{args.params}{on}{delay}, hold {args.hold:g} s at the hanging pose, then 0.5 / 0.4 rad cycloidal moves in 2 s"
    )
    if after:
        print(f"the disturbance ends {args.disturbance_stop:g} s into the hold; after: the hold's last second")
    width = 34 if after else 27
    head = f"{'hold°':>6} {'after°':>6} " if after else f"{'hold°':>6} "
    print(f"{'rig':>3} {'K_s':>11} {'ζ':>8} | " + " | ".join(f"{c:^{width}}" for c in ctrls))
    print(f"{'':>3} {'':>11} {'':>8} | " + " | ".join(f"{head}{'RMSE° j1/j2':>13} {'sat':>5}" for _ in ctrls))
    by = {(r["rig"], r["controller"]): r for r in rows}
    for s in range(args.first, args.first + args.rigs):
        k = by[(s, ctrls[0])]["k_s"]
        cells = []
        for c in ctrls:
            r = by[(s, c)]
            rm = r["rmse_deg"]
            held = f"{r['hold_excursion_deg']:6.2f} " + (f"{r['hold_last_second_deg']:6.2f} " if after else "")
            stop = " STOP" if r["stopped"] else ""
            cells.append(f"{held}{rm[0]:6.2f}/{rm[1]:6.2f} {100 * r['saturation']:4.0f}%{stop}")
        z = by[(s, ctrls[0])]["zeta"]
        print(f"{s:>3} {k[0]:5.0f} {k[1]:5.0f} {100 * z[0]:3.0f}/{100 * z[1]:<3.0f}% | " + " | ".join(cells))
    print()
    for c in ctrls:
        mine = [r for r in rows if r["controller"] == c]
        still = sum(r["hold_last_second_deg"] <= 1.0 for r in mine)
        still_s = f"; within 1 deg in the hold's last second {still}/{len(mine)}"
        print(f"{c:>9}: {targets(mine)}{still_s if after else ''}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
