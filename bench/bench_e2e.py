"""Benchmark: the whole bring-up on independent MuJoCo rigs, from a recorded run to gains.

On each of `--seeds` rigs (`mujoco_plant.draw_rig`, as bench_bringup and bench_transfer draw
them): the closed-loop excitation of the README's step 1 (bench_bringup `--closed-loop`: the
shipped file's choice, `--step1`, tracking a multisine in `--band` 0.2-1.5 Hz about the hanging
pose, 6 × 10 s after a faded-in period), written as a bag; `cdam-identify --period 10` on it
with the prior a user would give (the package plant with the rig's measured link lengths and
payload), writing the plant file and the json report; where it refuses, step 1 again in
`--again` 0.2-2 Hz and step 2 on that bag, as the README says; then `cdam-tune` on that plant
with `--controller ladrc,composite --trials N --repeats 1 --variants 12 --hold 2 --statistic
cvar --scenarios experiment`, on the `--families`: the identified family (`--family identified
--identified REPORT`) and the narrow family about the plant (`--spread 0.25`, the recipe before
it);
and the sets each wrote, and the shipped `controller_tuned.yaml`, on the rig itself
(bench_transfer's run: a 3 s hanging hold, then
0.5 / 0.4 rad cycloidal moves for 8 s).

`--delay N` plays every run (step 1 and the runs after it) with a transport delay of N periods
(bench_bringup's `--delay`; 0 is the timing of `sim_rig`'s loop over CAN).

Prints per rig the wall time of each step and, per set and controller, the hold excursion [deg],
RMSE per joint [deg] and the saturated share; then per set the counts against the targets: RMSE
≤ 0.5° on both joints, hold ≤ 1°, saturation ≤ 5 %. `--json` writes the rows.

    .venv/bin/python bench/bench_e2e.py --seeds 0 1 2 --trials 200
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_bringup
import bench_transfer
from tqdm.auto import tqdm

from cdam_control import identify, tune
from cdam_control.mujoco_plant import draw_rig

CONTROLLERS = ("ladrc", "composite")
SETS = ("identified", "around", "shipped")


def prior_file(path: Path, seed: int) -> Path:
    """The package plant file with rig `seed`'s measured link lengths and payload."""
    geo = draw_rig(seed).geometry
    lines = []
    for line in (Path(__file__).resolve().parents[1] / "config" / "plant.yaml").read_text().splitlines():
        key = line.split(":")[0]
        value = {"l1": geo.l1, "l2": geo.l2, "payload": geo.payload}.get(key)
        lines.append(f"{key}: {value!r}" if value is not None and not line.startswith("#") else line)
    path.write_text("\n".join(lines) + "\n")
    return path


def steps_1_and_2(
    seed: int, d: Path, step1: str, band: tuple[float, float], name: str, row: dict[str, Any]
) -> tuple[int, str, str]:
    """Step 1 (`step1` tracking the multisine in `band`, its bag kept under `d` as `name` for a
    rerun) and step 2 on its bag. Returns cdam-identify's exit code, its stdout and stderr."""
    t0 = time.perf_counter()
    bag = d / name
    if not bag.exists():
        run = bench_bringup.closed_loop_run(seed, "config/controller_tuned.yaml", step1, 6, band=band)[0]
        bench_bringup.write_bag(run, bag)
    row["wall_s"][f"excite_{name}"] = time.perf_counter() - t0
    prior = prior_file(d / "prior.yaml", seed)
    t1 = time.perf_counter()
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = identify.main(
            [str(bag), "--period", "10", "--prior", str(prior), "--out", str(d / "rig.yaml"), "--format", "json"]
        )
    row["wall_s"][f"identify_{name}"] = time.perf_counter() - t1
    return rc, out.getvalue(), err.getvalue()


def one_rig(
    seed: int,
    root: Path,
    trials: int,
    workers: int,
    step1: str = bench_bringup.STEP1_CONTROLLER,
    band: tuple[float, float] = bench_bringup.STEP1_BAND,
    again: tuple[float, float] | None = bench_bringup.STEP1_AGAIN_BAND,
    families: tuple[str, ...] = ("identified", "around"),
) -> dict[str, Any]:
    d = root / f"rig{seed}"
    d.mkdir(parents=True, exist_ok=True)
    row: dict[str, Any] = {"rig": seed, "wall_s": {}}
    rc, out, err = steps_1_and_2(seed, d, step1, band, f"rig{seed}", row)
    row["band"] = list(band)
    if rc != 0 and again is not None:  # the README: where step 2 refuses the run, step 1 again up to 2 Hz
        row["refused_first"] = err.strip().splitlines()[-1]
        rc, out, err = steps_1_and_2(seed, d, step1, again, f"rig{seed}_again", row)
        row["band"] = list(again)
    if rc != 0:
        row["refused"] = err.strip().splitlines()[-1]
        return row
    (d / "report.json").write_text(out)
    common = ["--plant", str(d / "rig.yaml"), "--controller", ",".join(CONTROLLERS), "--trials", str(trials)]
    common += ["--repeats", "1", "--variants", "12", "--hold", "2", "--statistic", "cvar"]
    common += ["--scenarios", "experiment", "--workers", str(workers)]
    families_argv = {
        "identified": ["--family", "identified", "--identified", str(d / "report.json")],
        "around": ["--spread", "0.25"],
    }
    params = {"shipped": "controller_tuned.yaml"}
    for name in families:
        extra = families_argv[name]
        t2 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = tune.main([*common, *extra, "--out", str(d / name)])
        row["wall_s"][f"tune_{name}"] = time.perf_counter() - t2
        if rc == 0:
            params[name] = str(d / name / tune.PARAMS_FILE)
    row["runs"] = {
        s: {c: bench_transfer.one(seed, c, params[s], 3.0, 8.0, delay=bench_bringup.DELAY) for c in CONTROLLERS}
        for s in SETS
        if s in params
    }
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(12)))
    ap.add_argument("--trials", type=int, default=200, help="per controller and family")
    ap.add_argument("--workers", type=int, default=1, help="cdam-tune's")
    ap.add_argument(
        "--step1", default=bench_bringup.STEP1_CONTROLLER, help="the shipped set that tracks step 1's multisine"
    )
    ap.add_argument(
        "--band", type=float, nargs=2, default=bench_bringup.STEP1_BAND, help="step 1's multisine band [Hz]"
    )
    ap.add_argument(
        "--again",
        type=float,
        nargs=2,
        default=bench_bringup.STEP1_AGAIN_BAND,
        help="where step 2 refuses step 1's bag, step 1 again in this band (the README's recipe)",
    )
    ap.add_argument("--no-again", action="store_true", help="no second step 1")
    ap.add_argument(
        "--families", default="identified,around", help="the tuning families of step 3 (identified, around)"
    )
    ap.add_argument(
        "--delay",
        type=bench_transfer.delay_periods,
        default=None,
        help="the rigs' transport delay [periods] (default 1; sim_rig's over CAN: 0)",
    )
    ap.add_argument("--root", default="e2e", help="where each rig's bag, plant, report and studies go (kept)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    bench_bringup.DELAY = args.delay  # step 1 and the runs after it
    again = None if args.no_again else tuple(args.again)
    families = tuple(f.strip() for f in args.families.split(","))
    if not families or not set(families) <= set(SETS[:2]):
        ap.error(f"--families: some of {', '.join(SETS[:2])}, got '{args.families}'")
    rows = []
    for seed in tqdm(args.seeds, desc="rigs"):
        r = one_rig(seed, Path(args.root), args.trials, args.workers, args.step1, tuple(args.band), again, families)
        rows.append(r)
        walls = ", ".join(f"{k} {v:.0f} s" for k, v in r["wall_s"].items())
        first = f"; first refused ({r['refused_first'][:120]})" if "refused_first" in r else ""
        print(f"rig {seed}: {walls}{first}" + (f"; {r['refused'][:150]}" if "refused" in r else ""), flush=True)
        for s, per in r.get("runs", {}).items():
            for c, x in per.items():
                rm = x["rmse_deg"]
                print(
                    f"  {s:10} {c:9} hold {x['hold_excursion_deg']:5.2f}  RMSE {rm[0]:6.3f} / {rm[1]:6.3f}  "
                    f"sat {100 * x['saturation']:4.1f} %",
                    flush=True,
                )
    print(f"\n{len(rows)} rigs; per set and controller: RMSE <= 0.5 deg on both joints / hold <= 1 deg / sat <= 5 %")
    for s in SETS:
        for c in CONTROLLERS:
            xs = [r["runs"][s][c] for r in rows if s in r.get("runs", {})]
            if not xs:
                continue
            good = sum(max(x["rmse_deg"]) <= 0.5 for x in xs)
            held = sum(x["hold_excursion_deg"] <= 1.0 for x in xs)
            sat = sum(x["saturation"] <= 0.05 for x in xs)
            worst = max(max(x["rmse_deg"]) for x in xs)
            med = sorted(max(x["rmse_deg"]) for x in xs)[len(xs) // 2]
            n = len(xs)
            print(f"{s:10} {c:9} {good}/{n} {held}/{n} {sat}/{n}  median {med:.3f}  worst {worst:.3f}")
    best = [
        min((max(r["runs"][s][c]["rmse_deg"]) for c in CONTROLLERS), default=math.inf)
        for r in rows
        for s in ("identified",)
        if s in r.get("runs", {})
    ]
    print(f"best bring-up controller within 0.5 deg on both joints: {sum(b <= 0.5 for b in best)} of {len(rows)} rigs")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
