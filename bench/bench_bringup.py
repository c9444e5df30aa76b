"""Benchmark: the bring-up (excitation, identification) on independent MuJoCo rigs.

Each of `--rigs` seeded rigs is drawn by `mujoco_plant.draw_rig` over the stated rig ranges
(`rig_ranges.RIG_RANGES`: cables 30–600 N m/rad damped 2–20 % of critical, slack, payload,
disturbance torques inside or outside the excitation band, torque noise). On each: the bring-up
excitation of excitation_node
with its defaults (open-loop torque multisine about the hanging pose, envelope ±0.5 rad,
5 rad/s) is played on the rig with the experiment's sensing and actuation, written to a bag as
cdam-sim writes one, and `cdam-identify`'s fit runs on it with the prior a user would give
(config/plant.yaml with the rig's measured link lengths and its payload). The truth is MuJoCo's:
its joint-space inertia and gravity at the identification's pose, its tendon stiffness.

`--closed-loop PARAMS [--controller composite]` plays the bring-up's closed-loop round instead
(the README's step 1): that controller tracks a multisine about the hanging pose (faded in over
a first period, then `--periods` periods of 10 s, ±`--amplitude` rad in `--band`, by default
0.2-1.5 Hz), and the bag is identified with `--period 10`, the periods found where its reference
repeats.

Prints per rig: how the excitation ended, the largest excursion while holding the first second,
M̄ / K_s / gravity errors against the truth, whether each error lies within twice the reported
standard error, the held-out VAF, and the wall time. `--json` writes the rows.

`--rig FILE` plays a rig geometry file instead of the drawn rigs (bench/rigs/ holds one written
by hand; on the bench: no disturbance unless `--effects`); `--rigs N` runs it N times, differing
only in the seed of its noise.

    .venv/bin/python bench/bench_bringup.py --rigs 12
    .venv/bin/python bench/bench_bringup.py --rig bench/rigs/soft_lightly_damped.yaml --rigs 2 \
        --torque 0.03 0.015 --target 0.15 0.15
    .venv/bin/python bench/bench_bringup.py --rigs 12 --closed-loop config/controller_tuned.yaml
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import bench_transfer
import numpy as np
from tqdm.auto import tqdm

from cdam_control import identify
from cdam_control.excitation import (
    Envelope,
    Levelling,
    Player,
    TorqueExcitation,
    Watch,
    check_before_moving,
    hold_torque,
    play,
)
from cdam_control.model import PlantParams, base_parameters
from cdam_control.mujoco_plant import MujocoPlant, RigFile, chosen_rig
from cdam_control.rig import Rig
from cdam_control.sim import write_bag

HANGING = (-math.pi / 2, 0.0)
AVERAGE = True
HIGH_TORQUE = (0.02, 0.02)  # excitation_node's high_torque: over the cable modes
FORCE = False  # --force: cdam-identify's, past its excitation and VAF gates
POSE = (-0.6, 0.6)  # where identify reports M̄ (model.effective_inertia)
RIG: RigFile | None = None  # --rig FILE and its --effects
DELAY: int | None = None  # --delay: the transport delay [periods] instead of the rig effects' one
# the README's step 1 (--closed-loop): the shipped set that tracks the multisine (the file's
# choice), its band, and the band of step 1 again where step 2 refuses the first
STEP1_CONTROLLER = "fntsmc"
STEP1_BAND = (0.2, 1.5)
STEP1_KICK = (0.25, 0.25)  # controller_node's kick.torque [N m] (its interval and min_velocity the defaults)
STEP1_AGAIN_BAND = (0.2, 2.0)


def truth_terms(plant: MujocoPlant) -> dict[str, float]:
    """M̄ᵢ = Jᵢ + Mᵢᵢ(q₂ of POSE), g₁, g₂ (G = g₁ cos q₁ + g₂ cos(q₁+q₂)) and K_s from MuJoCo itself."""
    m = plant.mass_matrix(POSE[1])
    eq = plant.equivalent_params()  # its rotor armature and tendon stiffness, read off the model
    j, ks = eq.j_m, eq.k_s
    g_flat = plant.gravity(0.0, 0.0)  # (g₁ + g₂, g₂)
    return {
        "m_bar1": float(m[0, 0] + j[0]),
        "m_bar2": float(m[1, 1] + j[1]),
        "g1": float(g_flat[0] - g_flat[1]),
        "g2": float(g_flat[1]),
        "k_s1": float(ks[0]),
        "k_s2": float(ks[1]),
    }


def one_rig(
    seed: int,
    tmp: Path,
    torque: tuple[float, float],
    periods: int,
    target: tuple[float, float] | None,
    rest: tuple[float, float] = HANGING,
) -> dict[str, Any]:
    drawn, plant, truth, row, prior = rig_setup(seed)
    exc = TorqueExcitation(rest, torque, periods=periods, hold=hold_torque(prior, rest), high_torque=HIGH_TORQUE)
    env = Envelope(rest, (0.5, 0.5), 5.0)
    t0 = time.perf_counter()
    try:
        check_before_moving(exc, env, prior, (1.8, 1.8))
    except ValueError as exc_err:
        row["error"] = f"refused before moving: {exc_err}"
        return row
    plant.reset(rest)  # at rest at the pose; the prior's hold torque then settles it where it balances
    rig = Rig(plant, drawn.effects, 1e-3, seed)
    lv = Levelling(target, (1.8, 1.8)) if target else None
    played = play(Player(exc, Watch(env), lv), rig, 1e-3)
    row["ended"] = played.ended[1]
    hold = played.y[: int(1.0 / 1e-3)] - played.y[0]
    row["hold_excursion_deg"] = float(np.degrees(np.abs(hold).max()))
    row["excursion_deg"] = [float(v) for v in np.degrees(np.abs(played.y - np.array(rest)).max(axis=0))]
    row["excite_s"] = time.perf_counter() - t0
    if played.ended[0] != 0:
        row["error"] = f"excitation stopped: {played.ended[1]}"
        return row
    run = played.as_run()
    return identify_row(row, run, tmp / f"rig{seed}", prior, truth, exc.period)


def closed_loop_run(
    seed: int,
    params: str,
    controller: str,
    periods: int,
    amplitude: tuple[float, float] = (0.35, 0.35),
    band: tuple[float, float] = STEP1_BAND,
    kick: tuple[float, float] = STEP1_KICK,
    offset: tuple[float, float] = HANGING,
) -> tuple[Any, dict[str, Any], PlantParams, dict[str, float], float]:
    """`controller` of `params` (gains that hold a rig not yet identified: the rig family's)
    tracks the identify scenario's multisine about the hanging pose (±`amplitude` rad per joint
    in `band` Hz, 10 s periods, `periods` after one that fades in) on rig `seed`. Returns the
    run, its row, the prior, the truth and the multisine's period."""
    import warnings
    from dataclasses import replace

    from cdam_control.controllers import make_controller
    from cdam_control.kicks import KickParams
    from cdam_control.params import load_controller_config
    from cdam_control.scenarios import SCENARIOS
    from cdam_control.sim import simulate
    from cdam_control.trajectories import Multisine

    drawn, plant, truth, row, prior = rig_setup(seed)
    # as reference_node builds it: faded in over a first period, from rest at the hanging pose
    ref = Multisine(offset=offset, amplitude=amplitude, band=band, period=10.0, fade_in=10.0)
    sc = replace(SCENARIOS["identify"], name=f"rig{seed}", reference=ref, slack=None).with_effects(drawn.effects)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_controller_config(params)
    ctrl = make_controller(controller, cfg.params_for(controller), sc.h, cfg.torque_limit)
    t0 = time.perf_counter()
    run = simulate(sc, ctrl, (periods + 1) * ref.period, seed, plant=plant, kick=KickParams(torque=kick))
    row["excite_s"] = time.perf_counter() - t0
    e = np.degrees(run.q_r - run.y)
    row["ended"] = run.stopped or f"tracked with RMSE {np.sqrt(np.mean(e**2, axis=0)).round(2).tolist()} deg"
    row["excursion_deg"] = [float(v) for v in np.degrees(np.abs(run.y - np.array(offset)).max(axis=0))]
    row["saturation"] = float(np.mean(np.abs(run.u) >= np.asarray(cfg.torque_limit) - 1e-9))
    return run, row, prior, truth, ref.period


def rig_setup(seed: int) -> tuple[Any, MujocoPlant, dict[str, float], dict[str, Any], PlantParams]:
    """Rig `seed`, its MuJoCo plant, the truth, its row, and the prior a user would give (the
    package plant with the rig's measured link lengths and payload)."""
    drawn = chosen_rig(seed, RIG, DELAY)
    geo = drawn.geometry
    plant = MujocoPlant(geo)
    prior = PlantParams.from_yaml().with_(l1=geo.l1, l2=geo.l2, payload=geo.payload)
    return drawn, plant, truth_terms(plant), rig_row(drawn), prior


def rig_row(drawn: Any) -> dict[str, Any]:
    geo = drawn.geometry
    return {
        "rig": drawn.seed,
        "k_s": list(geo.cable_stiffness),
        "k_d": list(geo.cable_damping),
        "slack_deg": [math.degrees(s) for s in geo.cable_slack],
        "payload": geo.payload,
        "disturbance": [drawn.effects.disturbance_amplitude, drawn.effects.disturbance_frequency],
        "in_band": drawn.in_band,
    }


def identify_row(
    row: dict[str, Any], run: Any, path: Path, prior: PlantParams, truth: dict[str, float], period: float
) -> dict[str, Any]:
    """`run` written as a bag, cdam-identify's checks and fit on it, compared with `truth`."""
    write_bag(run, path)
    t1 = time.perf_counter()
    try:
        rec = identify.load_recording(path, ["joint1", "joint2"])
        identify.check_excitation(rec, 1.8, math.radians(0.044))
        ident = identify.fit([rec], prior, period=period if AVERAGE else None, force=FORCE)
    except (identify.IdentifyError, ValueError) as exc_err:
        row["error"] = f"identification refused: {exc_err}"
        row["identify_s"] = time.perf_counter() - t1
        return row
    row["identify_s"] = time.perf_counter() - t1
    est = {e.name: e for e in ident.estimates}
    a, b, d, g1, g2 = base_parameters(ident.params)
    j = ident.params.j_m
    got = {
        "m_bar1": ident.m_bar[0],
        "m_bar2": ident.m_bar[1],
        "g1": g1,
        "g2": g2,
        "k_s1": ident.params.k_s[0],
        "k_s2": ident.params.k_s[1],
    }
    se = {
        "m_bar1": ident.m_bar_se[0] if math.isfinite(ident.m_bar_se[0]) else _se(est, "a", "j_m1"),
        "m_bar2": ident.m_bar_se[1] if math.isfinite(ident.m_bar_se[1]) else _se(est, "d", "j_m2"),
        "g1": est["g1"].se,
        "g2": est["g2"].se,
        "k_s1": est["k_s1"].se if est["k_s1"].identifiable else math.inf,
        "k_s2": est["k_s2"].se if est["k_s2"].identifiable else math.inf,
    }
    # the 95 % intervals: each standard error with its degrees of freedom (report.interval95;
    # M̄'s is inf wherever no jackknife gave M̄ an error, the least-squares fallback above)
    dof = {"m_bar1": ident.m_bar_dof[0], "m_bar2": ident.m_bar_dof[1]}
    dof |= {k: est[k].dof for k in ("g1", "g2", "k_s1", "k_s2")}
    ci = {k: identify.interval95(se[k], dof[k]) for k in truth}
    del a, b, d, j
    row["err_pct"] = {k: 100.0 * (got[k] - truth[k]) / truth[k] for k in truth}
    row["covered"] = {k: bool(abs(got[k] - truth[k]) <= ci[k]) for k in truth}
    row["covered_2se"] = {k: bool(abs(got[k] - truth[k]) <= 2.0 * se[k]) for k in truth}
    row["se_pct"] = {k: 100.0 * se[k] / abs(truth[k]) for k in truth}
    row["vaf"] = list(ident.vaf)
    # the cable damping: an estimate where identify made one, else the prior's (and it says so)
    row["kd_err_pct"] = [100.0 * (ident.params.k_d[i] - row["k_d"][i]) / row["k_d"][i] for i in range(2)]
    row["kd_identified"] = [bool(est[f"k_d{i + 1}"].identifiable) for i in range(2)]
    kd_est = [est[f"k_d{i + 1}"] for i in range(2)]
    row["kd_covered"] = [
        bool(abs(e.value - row["k_d"][i]) <= e.ci95) if e.identifiable else None for i, e in enumerate(kd_est)
    ]
    row["kd_se_pct"] = [100.0 * e.se / row["k_d"][i] if e.identifiable else None for i, e in enumerate(kd_est)]
    row["kd_dof"] = [e.dof if e.identifiable else None for e in kd_est]
    row["kd_source"] = [e.source for e in kd_est]
    row["notes"] = list(ident.notes)
    return row


def _se(est: dict[str, identify.Estimate], link: str, motor: str) -> float:
    """The standard error of J + M_ii as fitted (the two are anti-correlated: the sum's is smaller;
    this adds them in quadrature, a bound when the correlation is negative)."""
    return math.hypot(est[link].se, est[motor].se)


def main() -> None:
    global AVERAGE, DELAY, FORCE, HIGH_TORQUE, RIG
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigs", type=int, default=None, help="how many rigs (default 12; with --rig, 1)")
    ap.add_argument("--first", type=int, default=0, help="seed of the first rig")
    ap.add_argument("--seeds", type=int, nargs="*", default=None, help="these rigs instead of --first/--rigs")
    ap.add_argument("--torque", type=float, nargs=2, default=(0.08, 0.04), help="excitation_node's torque")
    ap.add_argument("--periods", type=int, default=6, help="excitation_node's periods (10 s each)")
    ap.add_argument(
        "--target", type=float, nargs=2, default=None, help="level each joint's amplitude to this excursion [rad]"
    )
    ap.add_argument("--no-average", action="store_true", help="fit the raw run, not its period average")
    ap.add_argument(
        "--high-torque", type=float, nargs=2, default=HIGH_TORQUE, help="excitation_node's high_torque [N m]"
    )
    ap.add_argument(
        "--rest",
        type=float,
        nargs=2,
        default=HANGING,
        help="rest pose [rad] (default hanging): held by the prior's G; with --closed-loop the multisine's "
        "offset, the rig starting at rest there",
    )
    ap.add_argument(
        "--closed-loop",
        default=None,
        metavar="PARAMS",
        help="instead of the open-loop excitation: this params file's --controller tracks a multisine about the "
        "hanging pose, and its bag is identified",
    )
    ap.add_argument("--controller", default=STEP1_CONTROLLER, help="with --closed-loop (default %(default)s)")
    ap.add_argument(
        "--amplitude", type=float, nargs=2, default=(0.35, 0.35), help="with --closed-loop: the multisine's [rad]"
    )
    ap.add_argument("--band", type=float, nargs=2, default=STEP1_BAND, help="with --closed-loop: its band [Hz]")
    ap.add_argument(
        "--kick", type=float, nargs=2, default=STEP1_KICK, help="with --closed-loop: kick.torque [N m] (0 0: none)"
    )
    ap.add_argument("--force", action="store_true", help="fit past cdam-identify's gates (what would it write?)")
    ap.add_argument("--rig", default=None, help="a RigGeometry file instead of the drawn rigs")
    ap.add_argument(
        "--effects",
        type=float,
        nargs=3,
        default=(0.0, 1.0, 0.0),
        metavar=("A", "F", "NOISE"),
        help="with --rig: its periodic disturbance [N m] at [Hz] and torque noise [N m] (default: none)",
    )
    ap.add_argument(
        "--delay",
        type=bench_transfer.delay_periods,
        default=None,
        help="the transport delay [periods] (default the rig effects' 1; sim_rig's loop over CAN applies a "
        "command from the period it was computed in: 0)",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    AVERAGE = not args.no_average
    HIGH_TORQUE = tuple(args.high_torque)
    FORCE = args.force
    RIG = None if args.rig is None else (args.rig, *args.effects)
    DELAY = args.delay
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # a --rig file is one plant: its runs differ only by the seed of its noise
        count = args.rigs if args.rigs is not None else (12 if args.rig is None else 1)
        seeds = args.seeds or list(range(args.first, args.first + count))
        for seed in tqdm(seeds, desc="rigs"):
            if args.closed_loop:  # the bring-up's second round, and the same fit on its bag
                run, row, prior, truth, period = closed_loop_run(
                    seed,
                    args.closed_loop,
                    args.controller,
                    args.periods,
                    tuple(args.amplitude),
                    tuple(args.band),
                    tuple(args.kick),
                    tuple(args.rest),
                )
                rows.append(identify_row(row, run, Path(tmp) / f"rig{seed}", prior, truth, period))
                continue
            rows.append(
                one_rig(
                    seed,
                    Path(tmp),
                    tuple(args.torque),
                    args.periods,
                    args.target and tuple(args.target),
                    tuple(args.rest),
                )
            )
    keys = ("m_bar1", "m_bar2", "k_s1", "k_s2", "g1", "g2")
    print(
        f"{'rig':>3} {'K_s':>11} {'slack°':>10} {'pay g':>5} {'dist N m@Hz':>12} | "
        + " ".join(f"{k:>7}" for k in (*keys, "k_d1", "k_d2"))
    )
    for r in rows:
        head = (
            f"{r['rig']:>3} {r['k_s'][0]:5.0f} {r['k_s'][1]:5.0f} {r['slack_deg'][0]:4.2f} {r['slack_deg'][1]:4.2f} "
            f"{1e3 * r['payload']:5.0f} {r['disturbance'][0]:5.3f}@{r['disturbance'][1]:5.2f} | "
        )
        if "error" in r:
            print(head + r["error"][:160])
            continue
        cells = [f"{r['err_pct'][k]:+6.1f}{'' if r['covered'][k] else '!'}" for k in keys]
        cells += [f"{e:+6.0f}{'' if k else 'p'}" for e, k in zip(r["kd_err_pct"], r["kd_identified"], strict=True)]
        print(head + " ".join(f"{c:>7}" for c in cells) + f"  VAF {r['vaf'][0]:.1f}/{r['vaf'][1]:.1f}")
    ok = [r for r in rows if "error" not in r]
    print(
        f"\nidentified: {len(ok)} of {len(rows)}; errors in %, '!' = outside 2 standard errors, "
        "'p' = the prior's (not identified)"
    )
    left = [r for r in rows if "outside the envelope" in r.get("ended", "")]
    print(f"excitation left its envelope on {len(left)} of {len(rows)} rigs")
    print(
        f"largest excursion while holding the first second: {max(r.get('hold_excursion_deg', 0) for r in rows):.3f} deg"
    )
    if ok:
        for name, ks, bound in (
            ("M_bar", ("m_bar1", "m_bar2"), 10),
            ("K_s", ("k_s1", "k_s2"), 20),
            ("G", ("g1", "g2"), 15),
        ):
            good = sum(all(abs(r["err_pct"][k]) <= bound for k in ks) for r in ok)
            print(f"{name} within {bound} % on both joints: {good} of {len(rows)} rigs")
        kd = [(e, k) for r in ok for e, k in zip(r["kd_err_pct"], r["kd_identified"], strict=True)]
        within = sum(k and abs(e) <= 50 for e, k in kd)
        prior_within = sum(not k and abs(e) <= 50 for e, k in kd)
        print(
            f"K_d identified on {sum(k for _, k in kd)} of {2 * len(rows)} joints, within 50 % on {within} "
            f"(the prior's within 50 % on {prior_within})"
        )
        kd_cov = [c for r in ok for c in r["kd_covered"] if c is not None]
        if kd_cov:
            print(f"K_d's 95 % intervals cover the error on {sum(kd_cov)} of the {len(kd_cov)} joints identified")
        pairs = [r["covered"][k] for r in ok for k in keys]
        two = [r["covered_2se"][k] for r in ok for k in keys]
        print(
            f"the 95 % intervals cover the error: {100 * np.mean(pairs):.0f} % of {len(pairs)} (rig, parameter) "
            f"pairs (2 s.e.: {100 * np.mean(two):.0f} %)"
        )
    walls = [r.get("excite_s", 0) + r.get("identify_s", 0) for r in rows]
    print(f"wall per rig (simulated excitation + fit): {np.mean(walls):.1f} s mean, {max(walls):.1f} s max")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
