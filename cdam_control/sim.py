"""Offline closed loop: a controller at 1 kHz (zero-order hold) against the plant of model.py.

`simulate()` is the library entry; `main()` is `cdam-sim`, which runs scenarios × controllers,
prints a Table-2 style comparison and writes plots, results.json and one rosbag per run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cdam_control import kernel
from cdam_control.cli import UsageError, run_main
from cdam_control.config import ConfigError, load_yaml
from cdam_control.controllers import CONTROLLERS, SIGNALS, Controller, make_controller
from cdam_control.guard import GuardParams
from cdam_control.kicks import KickParams
from cdam_control.metrics import reduction
from cdam_control.model import PlantParams
from cdam_control.params import ControllerConfig
from cdam_control.rig import ENGINES, PlantLike, Rig, motor_states
from cdam_control.runs import Run, prepare
from cdam_control.scenarios import PAPER_SCENARIOS, SCENARIOS, Scenario
from cdam_control.stability import violations
from cdam_control.supervisor import Supervisor

FloatArray = NDArray[np.float64]
JOINTS = ("joint1", "joint2")


def simulate(
    scenario: Scenario,
    controller: Controller,
    duration: float,
    seed: int = 0,
    plant_params: PlantParams | None = None,
    plant: PlantLike | None = None,
    guard: GuardParams | None = None,
    kick: KickParams | None = None,
) -> Run:
    """Run `controller` on `scenario` for `duration` seconds. Deterministic for a given seed.
    `kick`: motor-side kicks added to the law's torque, as controller_node's `kick.*` adds them.

    The scalar reference loop; `kernel.simulate` is the same loop compiled (and is what cdam-sim
    runs on model.py). `plant` runs another plant instead (the MuJoCo truth: runs.prepare)."""
    setup = prepare(scenario, duration, seed, plant_params, plant)
    h = scenario.h
    t, q_r, dq_r, ddq_r, plant = setup.t, setup.q_r, setup.dq_r, setup.ddq_r, setup.plant
    n = len(t)
    rig = Rig(plant, scenario.effects, h, seed)  # draws the τ_ext stream that prepare() drew for kernel.py

    # The loop runs on Python floats and lists; arrays are built once at the end.
    x_true: list[list[float]] = []
    y_meas: list[list[float]] = []
    u_cmd: list[list[float]] = []
    u_app: list[list[float]] = []
    signals: list[list[float]] = []
    controller.reset(rig.measured())
    # The node's supervisor with the scenario's reference: restarts, blends and non-finite
    # handling as on the rig (a valid run never trips them: the law's torques unchanged).
    with warnings.catch_warnings():  # the unused default gain sets' own remarks
        warnings.simplefilter("ignore")
        limit = (float(controller.torque_limit[0]), float(controller.torque_limit[1]))
        cfg = ControllerConfig(
            controller=controller.name,
            rate_hz=1.0 / h,
            torque_limit=limit,
            guard=guard or GuardParams(),
            kick=kick or KickParams(),
        )
    sup = Supervisor(cfg, law=controller)
    track = sup.track
    stamps = np.round(t * 1e9).astype(np.int64).tolist()
    qr_a, dqr_a, ddqr_a = list(q_r), list(dq_r), list(ddq_r)
    start = time.perf_counter()
    motor = controller.uses_motor_angle
    for k in range(n):
        x = plant.x
        y, theta = rig.read() if motor else (rig.measured(), None)
        u = track(stamps[k], y, qr_a[k], dqr_a[k], ddqr_a[k], theta).u.tolist()
        ua = rig.step(u)
        x_true.append(x)
        y_meas.append(y)
        u_cmd.append(u)
        u_app.append(ua)
        signals.append(controller.signal_values())
    wall = time.perf_counter() - start
    sig = np.array(signals).reshape(n, len(SIGNALS), 2)
    xs = np.array(x_true)
    return Run(
        scenario.name,
        controller.name,
        t,
        xs[:, :2],
        np.array(y_meas),
        q_r,
        dq_r,
        ddq_r,
        np.array(u_cmd),
        np.array(u_app),
        sig,
        xs[:, 4:],
        wall,
        sup.tripped,
    )


# --- outputs ---------------------------------------------------------------------------------


def write_bag(run: Run, path: Path, joints: tuple[str, ...] = JOINTS) -> int:
    """One rosbag2 (MCAP) per run, with the topics and stamps the ROS nodes would produce:
    every message of tick k is stamped with the tick time."""
    from cdam_control import bag

    layout = bag.state_layout(SIGNALS, joints)
    stamps = np.round(run.t * 1e9).astype(np.int64)
    m_pos, m_vel, m_eff = motor_states(run.motor, run.u_applied)
    with bag.BagWriter(path, bag.TOPICS) as w:
        for k, ns in enumerate(stamps.tolist()):
            w.write("/joint_states", ns, bag.joint_state(ns, joints, position=run.y[k]))
            w.write("/motor_states", ns, bag.joint_state(ns, joints, m_pos[k], m_vel[k], m_eff[k]))
            w.write("/reference_sample", ns, bag.reference_sample(ns, joints, run.q_r[k], run.dq_r[k], run.ddq_r[k]))
            w.write("/torque_command", ns, bag.joint_state(ns, joints, effort=run.u[k]))
            w.write("/controller_state", ns, bag.controller_state(layout, run.signals[k]))
        return w.count


def plot_scenario(runs: list[Run], path: Path, torque_limit: tuple[float, float] | None = None) -> None:
    """Tracking, errors and torques per joint for every controller of one scenario (Figs 6/7/9)."""
    from cdam_control.plots import Series, plot_comparison

    series = [Series(r.controller, r.t, r.q_r, r.y, r.u) for r in runs]
    plot_comparison(series, f"{runs[0].scenario}: tracking, errors, control efforts", path, torque_limit)


def format_table(runs: list[Run]) -> str:
    """Table 2 layout: RMSE and MAE [deg] per joint, and the proposed controller's reductions."""
    lines = []
    head = f"{'scenario':<11} {'controller':<10} {'RMSE e1':>9} {'RMSE e2':>9} {'MAE e1':>9} {'MAE e2':>9}"
    lines.append(head)
    lines.append("-" * len(head))
    by_scenario: dict[str, list[Run]] = {}
    for r in runs:
        by_scenario.setdefault(r.scenario, []).append(r)
    for sc, rs in by_scenario.items():
        for r in rs:
            m = r.metrics
            figures = " ".join(f"{v:9.4f}" for v in (*m.rmse_deg, *m.mae_deg))
            lines.append(f"{sc:<11} {r.controller:<10} {figures}")
        for line in reductions(rs):
            lines.append(f"{'':<11} {line}")
    for r in runs:  # a set that lost the arm: its figures are of the arm hanging after the stop
        if r.stopped:
            lines.append(f"note: {r.scenario} x {r.controller}: {r.stopped}")
    return "\n".join(lines)


def reduction_figures(rs: list[Run]) -> dict[str, dict[str, list[float]]]:
    """Per baseline, how much the proposed controller reduces its RMSE and MAE [%] (the paper's
    Table 2 reductions); empty without a proposed run."""
    prop = next((r for r in rs if r.controller == "proposed"), None)
    out: dict[str, dict[str, list[float]]] = {}
    if prop is None:
        return out
    for r in rs:
        if r is prop:
            continue
        out[r.controller] = {
            "rmse_pct": [reduction(prop.metrics.rmse_deg[j], r.metrics.rmse_deg[j]) for j in range(2)],
            "mae_pct": [reduction(prop.metrics.mae_deg[j], r.metrics.mae_deg[j]) for j in range(2)],
        }
    return out


def reductions(rs: list[Run]) -> list[str]:
    """The reduction figures as lines of the printed table."""
    return [
        f"{'proposed vs ' + name:<20} " + " ".join(f"{v:+8.1f}%" for v in (*f["rmse_pct"], *f["mae_pct"]))
        for name, f in reduction_figures(rs).items()
    ]


# --- command line ----------------------------------------------------------------------------


def _names(text: str, accepted: dict[str, Any], what: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"--{what}: give at least one of {', '.join(accepted)}")
    for n in names:
        if n not in accepted:
            raise UsageError(f"--{what}: unknown {what} '{n}'; accepted: {', '.join(accepted)}")
    return names


# What one tick of a recorded run holds: t, q, y, q_r, q̇_r, q̈_r, u, u_applied and the signals.
TRACE_BYTES_PER_TICK = 8 * (1 + 7 * 2 + 2 * len(SIGNALS))


def check_trace_memory(duration: float, runs: int, h: float = 1e-3) -> None:
    """Refuse a run whose traces could not be held in memory (half the machine's RAM at most)."""
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    need = duration / h * TRACE_BYTES_PER_TICK * runs
    if need > ram / 2:
        most = ram / 2 / (TRACE_BYTES_PER_TICK * runs) * h
        raise UsageError(
            f"--duration: {duration:g} s x {runs} run(s) needs {need / 1e9:.3g} GB for the traces; "
            f"this machine allows at most {most:.0f} s"
        )


def _simulate(
    scenario: Scenario,
    controller: Controller,
    duration: float,
    seed: int,
    plant: PlantParams,
    model_file: str | None,
    guard: GuardParams,
) -> Run:
    """model.py's plant on the compiled loop, or the MuJoCo rig of `model_file` on the scalar one."""
    if model_file is None:
        return kernel.simulate(scenario, controller, duration, seed, plant, guard)
    from cdam_control.mujoco_plant import for_scenario

    return simulate(scenario, controller, duration, seed, plant=for_scenario(model_file, scenario), guard=guard)


def build_parser() -> argparse.ArgumentParser:
    """cdam-sim's argument parser."""
    ap = argparse.ArgumentParser(
        prog="cdam-sim",
        description="Simulate the paper's scenarios with the proposed controller and its baselines; "
        "print a Table-2 style comparison and write plots, results.json and one rosbag per run.",
    )
    ap.add_argument(
        "--scenario",
        default=",".join(PAPER_SCENARIOS),
        help=f"comma-separated, of {', '.join(SCENARIOS)} (default: %(default)s)",
    )
    ap.add_argument("--controller", default=",".join(CONTROLLERS), help="comma-separated: %(default)s")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per run (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (default %(default)s)")
    ap.add_argument(
        "--out", default=None, help="output directory (default: out/sim-<date>-<time>); must not hold a previous run"
    )
    ap.add_argument(
        "--params",
        default="controller.yaml",
        help="controller params file (default: the package's Table 1 %(default)s)",
    )
    ap.add_argument("--plant", default=None, help="model.py's plant parameters (default: the package's plant.yaml)")
    ap.add_argument(
        "--engine",
        choices=ENGINES,
        default="model",
        help="the plant: model.py's equations, compiled (default), or the independent MuJoCo rig of --model-file",
    )
    ap.add_argument(
        "--model-file",
        default=None,
        help="--engine mujoco: a rig geometry .yaml or an MJCF .xml (default: the package's rig_mujoco.yaml)",
    )
    ap.add_argument("--no-bags", action="store_true", help="do not write rosbags")
    ap.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    return ap


def run_cli(argv: list[str] | None = None) -> int:
    """cdam-sim on `argv`: run the scenarios × controllers, print the table, write results.json,
    plots and bags; returns the exit code."""
    from cdam_control.controllers.proposed import ThetaOrderWarning
    from cdam_control.params import load_controller_config

    args = build_parser().parse_args(argv)
    scenarios = _names(args.scenario, SCENARIOS, "scenario")
    controllers = _names(args.controller, CONTROLLERS, "controller")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration: must be a positive number of seconds, got {args.duration}")
    mujoco = args.engine == "mujoco"
    if mujoco and args.plant is not None:
        raise UsageError("--plant: model.py's parameters; --engine mujoco takes its rig from --model-file")
    if not mujoco and args.model_file is not None:
        raise UsageError("--model-file: the MuJoCo rig; it needs --engine mujoco")
    plant_path, plant_data = load_yaml(args.plant or "plant.yaml")
    plant = PlantParams.from_mapping(plant_data, source=str(plant_path))
    model_file = args.model_file or "rig_mujoco.yaml"
    if mujoco:
        from cdam_control.mujoco_plant import for_scenario

        for sc_name in scenarios:  # a file that does not load, or cannot take a scenario's payload: refused now
            for_scenario(model_file, SCENARIOS[sc_name])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = load_controller_config(args.params)
    check_trace_memory(args.duration, len(scenarios) * len(controllers))
    out = Path(args.out) if args.out else Path("out") / time.strftime("sim-%Y%m%d-%H%M%S")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is not a directory")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out: {out} already holds files; choose a new directory (runs are never overwritten)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write-test").touch()
        (out / ".write-test").unlink()
    except OSError as exc:
        raise UsageError(f"--out: cannot write to {out} ({exc.strerror or exc})") from None
    for w in caught:  # only once every input has been accepted, and of the controllers that run
        section = str(w.message).split(".", 1)[0]
        if not issubclass(w.category, ThetaOrderWarning) or section in controllers:
            print(f"warning: {w.message}", file=sys.stderr)
    if mujoco:
        from cdam_control.mujoco_plant import MujocoPlant

        plant = MujocoPlant(model_file).equivalent_params()  # for the conditions that need J_m
    h = min(SCENARIOS[sc_name].h for sc_name in scenarios)
    for c_name in controllers:  # stability.py's conditions, with those that need the plant
        for line in violations(c_name, cfg.params_for(c_name), h, cfg.torque_limit, plant):
            print(f"warning: {line}", file=sys.stderr)
    for sc_name in scenarios:  # a scenario adds to the plant file's payload and slack: say so
        note = SCENARIOS[sc_name].adds_to_model(model_file) if mujoco else SCENARIOS[sc_name].adds(plant)
        if note:
            print(f"note: {note}", file=sys.stderr)

    from concurrent.futures import ThreadPoolExecutor

    from tqdm.auto import tqdm

    cases = [(sc_name, c_name) for sc_name in scenarios for c_name in controllers]
    ctrls = [make_controller(c, cfg.params_for(c), SCENARIOS[sc].h, cfg.torque_limit) for sc, c in cases]
    runs: list[Run] = []
    records: list[dict[str, Any]] = []
    steps = len(cases) * (1 if args.no_bags else 2)
    with (
        ThreadPoolExecutor(max_workers=kernel.workers_default()) as pool,
        tqdm(total=steps, desc="cdam-sim", unit="step", delay=1.0, disable=None) as bar,
    ):
        # The compiled loop releases the GIL: the runs go on on every core while bags are written.
        futures = [
            pool.submit(
                _simulate,
                SCENARIOS[sc],
                ctrl,
                args.duration,
                args.seed,
                plant,
                model_file if mujoco else None,
                cfg.guard,
            )
            for (sc, _), ctrl in zip(cases, ctrls, strict=True)
        ]
        for (sc_name, c_name), ctrl, fut in zip(cases, ctrls, futures, strict=True):
            bar.set_postfix_str(f"{sc_name} x {c_name}")
            run = fut.result()
            bar.update()
            runs.append(run)
            rec: dict[str, Any] = {
                "scenario": sc_name,
                "controller": c_name,
                "rmse_deg": list(run.metrics.rmse_deg),
                "mae_deg": list(run.metrics.mae_deg),
                "saturation_share": [float(v) for v in np.mean(ctrl.torque_limit <= np.abs(run.u) + 1e-12, axis=0)],
                "duration_s": float(run.t[-1] + SCENARIOS[sc_name].h),
                "real_time_factor": run.real_time_factor,
                "stopped": run.stopped or None,
                "bag": None,
            }
            if not args.no_bags:
                bag_path = out / "bags" / f"{sc_name}-{c_name}"
                write_bag(run, bag_path, cfg.joints)
                rec["bag"] = str(bag_path)
                bar.update()
            records.append(rec)
    reductions_json = {}
    for sc_name in scenarios:
        rs = [r for r in runs if r.scenario == sc_name]
        reductions_json[sc_name] = reduction_figures(rs)
        if not args.no_plots:
            plot_scenario(rs, out / f"{sc_name}.png", cfg.torque_limit)
    result = {
        "runs": records,
        "reductions": reductions_json,
        "settings": {
            "duration": args.duration,
            "seed": args.seed,
            "params": str(args.params),
            "engine": args.engine,
            "plant": model_file if mujoco else str(args.plant or "plant.yaml"),
        },
    }
    (out / "results.json").write_text(json.dumps(result, indent=2, allow_nan=True) + "\n")
    print(format_table(runs))
    print(
        f"\nwrote {out}/results.json"
        + ("" if args.no_plots else f", {len(scenarios)} plot(s)")
        + ("" if args.no_bags else f", {len(runs)} bag(s) under {out}/bags")
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """The `cdam-sim` entry point: a refused input ends in one line and exit code 2."""
    return run_main("cdam-sim", run_cli, argv, (UsageError, ConfigError, ValueError, FileExistsError))


if __name__ == "__main__":
    sys.exit(main())
