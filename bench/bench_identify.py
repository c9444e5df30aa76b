"""Benchmark: cdam-identify on randomly drawn simulated rigs.

For each of `--plants` plants drawn like cdam-tune's family (cable stiffness ×0.15–2, damping,
inertias ±30 %, Coulomb ×0.5–2, slack 0–0.3°, payload 0–100 g, poses incl. hanging), the
`identify` excitation is tracked by the shipped tuned LADRC with the `experiment` rig effects
(0.044° encoders, 1 mA current steps, one-sample delay, rpm-quantised motor speed), written to a
bag as cdam-sim writes it, and identified from the bag. Prints the errors against the truth and
the held-out VAF, and the identification time per bag.

    .venv/bin/python bench/bench_identify.py --plants 20 --duration 60
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from cdam_control import identify, kernel
from cdam_control.controllers import make_controller
from cdam_control.model import PlantParams
from cdam_control.params import load_controller_config
from cdam_control.sim import write_bag
from cdam_control.tune import draw_variants, rig_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", default=None, help="write the per-plant figures here")
    args = ap.parse_args()
    base = PlantParams.from_yaml()
    cfg = load_controller_config("controller_tuned.yaml")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, v in enumerate(tqdm(draw_variants(base, args.plants, args.seed), desc="plants")):
            sc = rig_scenario("identify", v.pose)
            ctrl = make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit)
            run = kernel.simulate(sc, ctrl, args.duration, seed=i, plant_params=v.plant)
            truth = sc.plant(v.plant)
            row: dict = {"plant": i, "pose": v.pose, "k_s": truth.k_s, "payload": truth.payload}
            if len(run.t) < round(args.duration / sc.h) or not np.all(np.isfinite(run.y)):
                row["error"] = "the excitation run diverged"
                rows.append(row)
                continue
            path = Path(tmp) / f"p{i}"
            write_bag(run, path)
            t0 = time.perf_counter()
            try:
                rec = identify.load_recording(path, ["joint1", "joint2"])
                identify.check_excitation(rec, 1.8, math.radians(0.044))
                ident = identify.fit([rec], base)
            except (identify.IdentifyError, ValueError) as exc:
                row["error"] = str(exc)
                rows.append(row)
                continue
            row["seconds"] = time.perf_counter() - t0
            est = {e.name: e for e in ident.estimates}
            true_mbar = identify.effective_inertia(truth, v.pose)
            got_mbar = identify.effective_inertia(ident.params, v.pose)
            rel = lambda got, want: 100.0 * (got - want) / want  # noqa: E731
            row["m_bar_err_pct"] = [rel(got_mbar[j], true_mbar[j]) for j in range(2)]
            for key, name, truth_v in (
                ("k_s", "k_s", truth.k_s),
                ("d_m", "d_m", truth.d_m),
                ("coulomb", "coulomb", truth.coulomb),
            ):
                row[f"{key}_err_pct"] = [
                    rel(est[f"{name}{j + 1}"].value, truth_v[j]) if est[f"{name}{j + 1}"].identifiable else None
                    for j in range(2)
                ]
            row["vaf"] = list(ident.vaf)
            row["saturation"] = float(np.mean(np.abs(run.u) >= 1.8 - 1e-9))
            rows.append(row)
    print(
        f"{'#':>2} {'pose':>13} {'K_s':>15} {'M̄ err %':>13} {'K_s err %':>13} {'D err %':>13} "
        f"{'F_c err %':>13} {'VAF %':>12} {'s':>5}"
    )

    def f2(v: list | None) -> str:
        return " ".join("  n/i " if x is None else f"{x:+6.1f}" for x in v) if v else ""

    for r in rows:
        head = f"{r['plant']:>2} {tuple(round(p, 2) for p in r['pose'])!s:>13} "
        head += f"{tuple(round(k) for k in r['k_s'])!s:>15} "
        if "error" in r:
            print(head + "error: " + r["error"])
            continue
        print(
            head + f"{f2(r['m_bar_err_pct']):>13} {f2(r['k_s_err_pct']):>13} {f2(r['d_m_err_pct']):>13} "
            f"{f2(r['coulomb_err_pct']):>13} {r['vaf'][0]:5.1f} {r['vaf'][1]:5.1f} {r['seconds']:5.1f}"
        )
    ok = [r for r in rows if "error" not in r]

    def share(key: str, bound: float) -> str:
        vals = [x for r in ok for x in r[key] if x is not None]
        n_i = sum(x is None for r in ok for x in r[key])
        within = sum(abs(x) <= bound for x in vals)
        return f"{within}/{len(vals)} within ±{bound:g} % ({n_i} not identifiable)"

    print(f"\n{len(ok)}/{len(rows)} plants identified")
    print("effective inertia:", share("m_bar_err_pct", 10))
    print("cable stiffness:  ", share("k_s_err_pct", 20))
    print("viscous friction: ", share("d_m_err_pct", 30))
    print("Coulomb friction: ", share("coulomb_err_pct", 30))
    vafs = [v for r in ok for v in r["vaf"]]
    if vafs:
        print(f"held-out VAF: min {min(vafs):.1f} %, {sum(v >= 90 for v in vafs)}/{len(vafs)} joints >= 90 %")
        secs = [r["seconds"] for r in ok]
        print(f"identification time per {args.duration:g} s bag: median {np.median(secs):.1f} s, max {max(secs):.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
