"""`cdam-tune`: fair, robust tuning of the controllers on a family of plants, with Optuna.

Each trial is one gain set of one controller, scored over the same seeded family of plant
variants drawn around the given plant (cable stiffness ×0.15–2, cable damping ratio ×0.5–2, link and
motor inertias ±30 %, payload 0–100 g, Coulomb friction ×0.5–2, cable slack 0–0.3°, start poses
including the arm hanging straight down) and the same scenarios, every one with the rig effects
of `experiment` (0.044° encoders, 1 mA current steps, ±10 A, one-sample delay). `--family rig`
draws instead over the stated ranges of a rig not yet identified, each variant with its own
disturbance torques (`draw_rig_variants`); the shipped `controller_tuned.yaml` comes from it.

    score = P90 over runs of max(RMSE₁, RMSE₂) [deg]   (or their CVaR, or the worst run)
          + 5 °·(mean saturation share) + 0.001 °/(N·m/s)·(mean torque total variation)

A run that fails or diverges counts 180° with the reason recorded. Fairness: the same sampler
(multivariate TPE), the same budget of trials — so of plant rollouts, since every trial runs the
whole family — the same family and seeds for every controller; every gain of each controller is
searched (M̄/b₀ included); Table 1 and the retuned set are enqueued as the first trials; each
controller gets `--repeats` independent studies (sampler seeds), and the best of them is kept.
No pruning: a pruned trial would cost fewer rollouts than another.

Storage: an Optuna journal file under `--out` by default; `--storage` any URL Optuna accepts
(postgresql://…) so that workers on many machines share the studies; `--workers N` runs N local
processes. Every worker draws its own sampler seed; `MaxTrialsCallback` caps the total; with an
RDB, heartbeats let a worker's dead trial be retried by the others.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

from cdam_control import kernel
from cdam_control.cli import UsageError, run_main
from cdam_control.config import ConfigError, load_yaml
from cdam_control.controllers import CONTROLLERS
from cdam_control.model import PlantParams
from cdam_control.scenarios import SCENARIOS
from cdam_control.tune.family import (
    DELAYS_RULE,
    FAMILIES,
    IDENTIFIED_MARGIN,
    IDENTIFIED_MODEL_ERROR,
    KICK_HOLD,
    KICK_STOP,
    Family,
    Identification,
    delays_ok,
)
from cdam_control.tune.objective import STATISTICS, Objective
from cdam_control.tune.results import JOURNAL, PARAMS_FILE, SIDECAR, evaluate, format_table, report
from cdam_control.tune.study import (
    STOP,
    Setup,
    base_config,
    make_storage,
    on_sigint,
    prepare_studies,
    recover_stale,
    run_worker,
    spec_hash,
    worker_process,
)

# --- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """cdam-tune's argument parser."""
    ap = argparse.ArgumentParser(prog="cdam-tune", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default=",".join(CONTROLLERS), help="comma-separated (default: %(default)s)")
    ap.add_argument("--plant", default="plant.yaml", help="plant file (default: the package's %(default)s)")
    ap.add_argument("--trials", type=int, default=100, help="trials per controller and repeat (default %(default)s)")
    ap.add_argument("--repeats", type=int, default=3, help="independent studies per controller (default %(default)s)")
    ap.add_argument("--out", default=None, help="output directory (resumed if it holds the same study); required")
    ap.add_argument("--storage", default=None, help="Optuna storage URL (default: a journal file under --out)")
    ap.add_argument("--study", default="cdam", help="study name prefix shared by workers (default %(default)s)")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (default %(default)s)")
    ap.add_argument(
        "--heartbeat",
        type=int,
        default=10,
        help="RDB storage: heartbeat [s] of running trials; one silent for 3 heartbeats is failed and retried",
    )
    ap.add_argument("--seed", type=int, default=0, help="sampler seed (default %(default)s)")
    ap.add_argument("--variants", type=int, default=16, help="plant variants in the family (default %(default)s)")
    ap.add_argument(
        "--spread",
        type=float,
        default=1.0,
        help="scale of the family's ranges around --plant: 1 for a rig known roughly, less for an identified one",
    )
    ap.add_argument("--family-seed", type=int, default=0, help="seed of the plant family (default %(default)s)")
    ap.add_argument(
        "--family",
        choices=FAMILIES,
        default="around",
        help="around: --spread about --plant (default); rig: the stated rig ranges about --plant (lengths and "
        "masses ±30 %%, cables 30-600 N m/rad, slack <= 0.4 deg, payload <= 150 g, disturbances <= 0.1 N m), "
        "for gains that must hold on a rig not yet identified; identified: about --plant (an identified plant "
        "file) by the uncertainty and the disturbances of --identified",
    )
    ap.add_argument(
        "--identified",
        default=None,
        metavar="REPORT",
        help="with --family identified: cdam-identify's json report of that plant (--format json)",
    )
    ap.add_argument(
        "--margin",
        type=float,
        default=IDENTIFIED_MARGIN,
        help="with --family identified: each value's spread in its standard errors (default %(default)s)",
    )
    ap.add_argument(
        "--model-error",
        type=float,
        default=IDENTIFIED_MODEL_ERROR,
        help="with --family identified: the least spread, as a share of each value (default %(default)s)",
    )
    ap.add_argument("--scenarios", default="experiment,sim1", help="scenarios of the family (default %(default)s)")
    ap.add_argument("--duration", type=float, default=8.0, help="seconds per run (default %(default)s)")
    ap.add_argument(
        "--hold",
        type=float,
        default=0.0,
        help="seconds each run holds its start pose before the reference moves (part of --duration; "
        "an oscillation there costs RMSE like a tracking error)",
    )
    ap.add_argument(
        "--hold-limit",
        type=float,
        default=0.0,
        help="with --hold: degrees of joint excursion in the second half of the hold beyond which a run "
        "is penalised, 10 deg per degree over, added to its RMSE (default 0: no rule; docs/tuning.md "
        "has what a rule of 1 deg did to the shipped sets)",
    )
    ap.add_argument(
        "--kick",
        action="store_true",
        help=f"with --hold: each run is also held {KICK_HOLD:g} s at its start with its disturbance ending at "
        f"{KICK_STOP:g} s, and its settled hold there counts too (a limit cycle a kick reaches; docs/tuning.md)",
    )
    ap.add_argument(
        "--delays",
        default="",
        help="comma-separated transport delays [periods]: every run once at each (default: the scenario's, 1; "
        "0 is the loop over CAN, docs/simulation.md)",
    )
    ap.add_argument(
        "--statistic",
        choices=STATISTICS,
        default="percentile",
        help="over the family's runs: the 90th percentile (default), the CVaR (the mean beyond it) or the worst run",
    )
    ap.add_argument("--base", default="controller_retuned.yaml", help="params file for everything not tuned")
    ap.add_argument("--evaluate", default=None, metavar="PARAMS", help="only evaluate this params file on the family")
    ap.add_argument("--format", choices=("text", "markdown"), default="text")
    return ap


def parse_setup(args: argparse.Namespace, out: Path) -> Setup:
    """The study's Setup from the parsed arguments (results into `out`); UsageError naming the
    argument that is wrong."""
    controllers = tuple(n.strip() for n in args.controller.split(",") if n.strip())
    if not controllers or any(c not in CONTROLLERS for c in controllers):
        raise UsageError(f"--controller: give some of {', '.join(CONTROLLERS)}, got '{args.controller}'")
    for name in ("trials", "repeats", "workers", "variants", "heartbeat"):
        if getattr(args, name) <= 0:
            raise UsageError(f"--{name}: must be a positive integer, got {getattr(args, name)}")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration: must be a positive number of seconds, got {args.duration}")
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    if not scenarios or any(s not in SCENARIOS for s in scenarios):
        raise UsageError(f"--scenarios: give some of {', '.join(SCENARIOS)}, got '{args.scenarios}'")
    plant_path, data = load_yaml(args.plant)
    plant = PlantParams.from_mapping(data, source=str(plant_path))
    base_config(args.base)  # refuse a bad base file before anything starts
    storage = args.storage or f"journal:{out / JOURNAL}"
    threads = max(1, kernel.workers_default() // args.workers)
    if not (math.isfinite(args.spread) and 0.0 <= args.spread <= 1.0):
        raise UsageError(f"--spread: a number in [0, 1], got {args.spread}")
    if not (math.isfinite(args.hold) and 0.0 <= args.hold < args.duration):
        raise UsageError(f"--hold: seconds in [0, --duration), got {args.hold}")
    if not (math.isfinite(args.hold_limit) and args.hold_limit >= 0.0):
        raise UsageError(f"--hold-limit: degrees >= 0 (0: no rule), got {args.hold_limit}")
    if args.kick and not args.hold:
        raise UsageError("--kick: only with --hold (the kicked hold is scored by the hold's rule)")
    try:
        delays = tuple(int(x) for x in args.delays.split(",") if x.strip())
    except ValueError:
        raise UsageError(f"--delays: comma-separated whole periods, got '{args.delays}'") from None
    if not delays_ok(delays):
        raise UsageError(f"--delays: {DELAYS_RULE}, got '{args.delays}'")
    identification = None
    if args.family == "identified":
        if args.identified is None:
            raise UsageError("--family identified: give --identified REPORT (cdam-identify --format json)")
        for name in ("margin", "model_error"):
            v = getattr(args, name)
            if not (math.isfinite(v) and v >= 0):
                raise UsageError(f"--{name.replace('_', '-')}: a number >= 0, got {v}")
        identification = Identification.from_report(args.identified, plant, max(base_config(args.base).torque_limit))
    elif args.identified is not None:
        raise UsageError("--identified: only with --family identified")
    family = Family(
        plant,
        args.variants,
        args.family_seed,
        scenarios,
        args.duration,
        args.spread,
        args.hold,
        args.family,
        identification,
        args.margin,
        args.model_error,
        args.kick,
        delays,
    )
    if identification is not None:
        _, clipped = family.draws()  # refuses a spread that leaves no physical plant
        if clipped:
            print(
                f"family: {sum(clipped.values())} drawn values clipped or redrawn over {args.variants} variants: "
                + ", ".join(f"{k} {v}" for k, v in sorted(clipped.items())),
                file=sys.stderr,
            )
    return Setup(
        controllers,
        args.trials,
        args.repeats,
        args.seed,
        family,
        Objective(statistic=args.statistic, hold_limit=args.hold_limit if args.hold > 0 else 0.0),
        args.base,
        storage,
        args.study,
        threads,
        heartbeat=args.heartbeat,
    )


def check_out(out: Path, setup: Setup) -> None:
    """--out holds nothing, or this same study (then it is resumed)."""
    side = out / SIDECAR
    ident = {c: spec_hash(setup.spec(c)) for c in setup.controllers}
    if side.exists():
        held = json.loads(side.read_text()).get("spec_hash", {})
        if any(held.get(c) not in (None, h) for c, h in ident.items()):
            raise UsageError(f"--out: {out} holds a different study's files; choose a new directory")
        if set(held) != set(ident):
            raise UsageError(
                f"--out: {out} holds a study of {', '.join(sorted(held)) or 'nothing'}, not of "
                f"{', '.join(sorted(ident))}; resume it with --controller {','.join(sorted(held))}, or choose a new "
                "directory (its results would be overwritten)"
            )
    elif out.exists() and any(out.iterdir()):
        raise UsageError(f"--out: {out} holds files that are not a cdam-tune study; choose a new directory")


def check_storage(setup: Setup) -> None:
    """Refuse (UsageError) a study storage that cannot be opened, before any worker starts."""
    try:
        import optuna

        optuna.get_all_study_summaries(make_storage(setup.storage_url, setup.heartbeat), include_best_trial=False)
    except Exception as exc:  # any driver's connection error
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--storage: cannot use '{setup.storage_url}': {first}") from None


def study_progress(setup: Setup, storage: Any) -> tuple[int, dict[str, float]]:
    """Completed trials of this setup's studies (each counted up to the budget), and the best
    score so far per controller."""
    import optuna
    from optuna.trial import TrialState

    names = {setup.study_name(c, r) for c in setup.controllers for r in range(setup.repeats)}
    n = 0
    best: dict[str, float] = {}
    for s in optuna.get_all_study_summaries(storage, include_best_trial=False):
        if s.study_name not in names:
            continue
        study = optuna.load_study(study_name=s.study_name, storage=storage)
        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        n += min(len(done), setup.trials)
        c = s.study_name.split(".")[-2]
        if done:
            best[c] = min(best.get(c, math.inf), *(t.value for t in done if t.value is not None))
    return n, best


def trials_done(setup: Setup) -> int:
    """Completed trials already in the studies (a resumed study's bar starts there)."""
    return study_progress(setup, make_storage(setup.storage_url, setup.heartbeat))[0]


def progress_loop(setup: Setup, procs: list[Any]) -> None:
    """Main process of --workers N: a bar over all studies with the best score so far."""
    from tqdm.auto import tqdm

    storage = make_storage(setup.storage_url, setup.heartbeat)
    total = setup.trials * setup.repeats * len(setup.controllers)
    with tqdm(total=total, desc="cdam-tune", unit="trial", disable=None) as bar:
        while any(p.is_alive() for p in procs):
            time.sleep(1.0)
            n, best = study_progress(setup, storage)
            bar.n = n
            bar.set_postfix_str(" ".join(f"{c} {v:.3f}" for c, v in best.items()))
            bar.refresh()


def run_cli(argv: list[str] | None = None) -> int:
    """cdam-tune on `argv`: run or resume the studies, then write the tuned file, the table and the
    plots; returns the exit code."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    args = build_parser().parse_args(argv)
    if args.out is None and not args.evaluate:
        raise UsageError("--out: required (the directory the study and its results go to)")
    out = Path(args.out or ".")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is not a directory")
    setup = parse_setup(args, out)
    if args.evaluate:
        cfg = base_config(args.evaluate)
        rows = []
        for c in setup.controllers:
            e = evaluate(
                c, cfg.params_for(c), setup.family, cfg.torque_limit, kernel.workers_default(), setup.objective
            )
            rows.append((c, e))
        print(format_table(rows, args.format))
        return 0
    check_out(out, setup)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        check_storage(setup)
    except UsageError:
        if made:  # nothing of ours is left behind for a storage that could not be used
            shutil.rmtree(out, ignore_errors=True)
        raise
    prepare_studies(setup)
    (out / SIDECAR).write_text(
        json.dumps(
            {
                "spec_hash": {c: spec_hash(setup.spec(c)) for c in setup.controllers},
                "spec": {c: setup.spec(c) for c in setup.controllers},
                "budget": {"trials": setup.trials, "repeats": setup.repeats},
                "storage": setup.storage_url,
                "study": setup.study,
            },
            indent=2,
        )
        + "\n"
    )
    if setup.storage_url.startswith("journal:"):
        stale = recover_stale(setup)
        if stale:
            print(f"cdam-tune: {stale} interrupted trial(s) failed and enqueued again", file=sys.stderr)
    t0 = time.perf_counter()
    try:
        if args.workers == 1:
            from tqdm.auto import tqdm

            total = setup.trials * setup.repeats * len(setup.controllers)
            with tqdm(total=total, initial=trials_done(setup), desc="cdam-tune", unit="trial", disable=None) as bar:
                best: dict[str, float] = {}

                def on_trial(c: str, r: int, study: Any) -> None:
                    from optuna.trial import TrialState

                    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                    best[c] = min(best.get(c, math.inf), min(t.value for t in done))
                    bar.update(1)
                    bar.set_postfix_str(" ".join(f"{k} {v:.3f}" for k, v in best.items()))

                run_worker(setup, 0, on_trial)
        else:
            ctx = multiprocessing.get_context("spawn")
            procs = [ctx.Process(target=worker_process, args=(setup, i)) for i in range(args.workers)]
            for p in procs:
                p.start()
            try:
                progress_loop(setup, procs)
            finally:
                for p in procs:
                    p.join()
            # A worker ending on SIGINT after a Ctrl-C: the terminal's second Ctrl-C reached it
            # while it exited (Python restores the default handler then); it stopped as asked.
            asked = STOP.is_set()
            bad = [p.exitcode for p in procs if p.exitcode not in (0, None) and not (asked and p.exitcode == -2)]
            if bad:
                raise UsageError(f"--workers: {len(bad)} worker(s) failed (exit codes {bad}); run again to resume")
    except KeyboardInterrupt:
        STOP.set()
    if STOP.is_set():
        print("cdam-tune: interrupted; every finished trial is kept, run the same command to resume", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    summary = report(setup, out, args.format)
    side = json.loads((out / SIDECAR).read_text())
    side["results"] = summary
    side["wall_s"] = wall
    (out / SIDECAR).write_text(json.dumps(side, indent=2, default=float) + "\n")
    print(f"\nwrote {out / PARAMS_FILE}, {out / SIDECAR}, {out / 'best_so_far.png'} ({wall:.0f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C ends a study cleanly (after the running trial), also when a shell started us with
    # SIGINT ignored (a background job): the finished trials are in the storage, the same
    # command resumes.
    """The `cdam-tune` entry point: a refused input ends in one line and exit code 2."""
    signal.signal(signal.SIGINT, on_sigint)
    # a Ctrl-C outside the trials (start-up, the report) has nothing to keep: exit 130
    return run_main("cdam-tune", run_cli, argv, (UsageError, ConfigError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
