"""What the studies found: each controller's best set re-evaluated, the table, the params file
and the convergence plot."""

from __future__ import annotations

import math
import warnings
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdam_control import kernel
from cdam_control.controllers import CONTROLLERS
from cdam_control.params import ControllerConfig
from cdam_control.scenarios import SCENARIOS
from cdam_control.tune.family import Family, Pair, identified_words, kick_words
from cdam_control.tune.objective import Objective, held_over, params_from_values, rounded, score
from cdam_control.tune.study import Setup, base_config, make_storage

PARAMS_FILE = "controller_tuned.yaml"
SIDECAR = "tuning.json"
JOURNAL = "study.journal"


# --- results ---------------------------------------------------------------------------------


def completed(study: Any, budget: int) -> list[Any]:
    """The first `budget` completed trials in completion order (workers can overshoot by one each)."""
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return sorted(done, key=lambda t: t.datetime_complete)[:budget]


def evaluate(
    controller: str, params: Any, family: Family, torque_limit: Pair, threads: int, obj: Objective
) -> dict[str, Any]:
    """Figures of one set: the nominal plant in `experiment` (20 s) and the family, scored by `obj`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nominal = kernel.run_jobs(
            [kernel.Job(controller, params, SCENARIOS["experiment"], family.plant, 0, 20.0, torque_limit)],
            workers=1,
            progress=False,
        )[0]
        res = family.run(controller, params, torque_limit, threads)
    rmse = np.array([r.rmse_deg if r.ok else (math.inf, math.inf) for r in res])
    return {
        "score": score(res, obj)[0],
        "nominal_rmse_deg": list(nominal.rmse_deg),
        "nominal_mae_deg": list(nominal.mae_deg),
        "nominal_status": nominal.status,
        "family_rmse_median_deg": [float(np.median(rmse[:, j])) for j in range(2)],
        "family_rmse_p90_deg": [float(np.percentile(rmse[:, j], 90)) for j in range(2)],
        "family_saturation": float(np.mean([np.mean(r.saturation_share) if r.ok else 1.0 for r in res])),
        "family_torque_tv": float(np.mean([np.mean(r.torque_tv) for r in res if r.ok]))
        if any(r.ok for r in res)
        else math.nan,
        "family_not_ok": sum(not r.ok for r in res),
        "family_hold_max_deg": max((max(r.hold_deg) for r in res if r.ok), default=math.nan),
        "family_held_over": sum(held_over(r, obj) > 0 for r in res),
    }


def format_table(rows: list[tuple[str, dict[str, Any]]], fmt: str = "text") -> str:
    """The tuned sets' figures as text or markdown (`fmt`)."""
    head = [
        "controller",
        "score",
        "RMSE e1",
        "RMSE e2",
        "MAE e1",
        "MAE e2",
        "fam med e1",
        "fam med e2",
        "fam p90 e1",
        "fam p90 e2",
        "saturated",
        "TV N m/s",
        "fam hold max",
    ]
    body = []
    for name, e in rows:
        cells = [e["score"], *e["nominal_rmse_deg"], *e["nominal_mae_deg"]]
        cells += [*e["family_rmse_median_deg"], *e["family_rmse_p90_deg"]]
        body.append(
            [
                name,
                *(f"{v:.4f}" for v in cells),
                f"{100 * e['family_saturation']:.1f}%",
                f"{e['family_torque_tv']:.2f}",
                f"{e['family_hold_max_deg']:.2f}",
            ]
        )
    if fmt == "markdown":
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]

    def fmt_row(r: list[str]) -> str:
        return "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))

    return "\n".join([fmt_row(head), "-" * (sum(widths) + 2 * len(widths) - 2), *(fmt_row(r) for r in body)])


def fmt_float(x: float) -> str:
    """A YAML float that both PyYAML and the ROS parser read as a double (needs a '.')."""
    g = f"{float(x):.6g}"
    if "e" in g:
        mant, exp = g.split("e")
        return f"{mant if '.' in mant else mant + '.0'}e{exp}"
    return g if ("." in g or "inf" in g or "nan" in g) else g + ".0"


def yaml_value(v: Any) -> str:
    """A parameter value as YAML flow text (tuples as lists, floats as fmt_float writes them)."""
    if isinstance(v, tuple):
        return "[" + ", ".join(yaml_value(x) for x in v) + "]"
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return fmt_float(v)
    return str(v)


def write_params(path: Path, cfg: ControllerConfig, tuned: dict[str, Any], header: list[str]) -> None:
    """Write a params file: `cfg`'s node settings with the `tuned` gains, under the comment lines
    `header`."""
    lines = [f"# {h}" if h else "#" for h in header]
    lines += ["controller:", "  ros__parameters:"]
    lines.append(f"    joints: [{', '.join(cfg.joints)}]")
    lines.append(f"    rate_hz: {fmt_float(cfg.rate_hz)}")
    lines.append(f"    controller: {cfg.controller}            # {' | '.join(CONTROLLERS)}")
    lines.append(f"    torque_limit: {yaml_value(tuple(float(x) for x in cfg.torque_limit))}")
    lines.append(f"    state_timeout: {fmt_float(cfg.state_timeout)}")
    for name in CONTROLLERS:
        p = tuned.get(name, cfg.params_for(name))
        lines.append("")
        lines.append(
            f"    {name}:"
            + ("                       # tuned" if name in tuned else "   # not tuned: from the base file")
        )
        for f in fields(p):
            lines.append(f"      {f.name}: {yaml_value(getattr(p, f.name))}")
    path.write_text("\n".join(lines) + "\n")


def plot_curves(curves: dict[str, list[list[float]]], path: Path) -> None:
    """Plot the best score so far against the trials, every repeat of each controller, into `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for (name, runs), colour in zip(curves.items(), ("C0", "C1", "C2"), strict=False):
        for k, y in enumerate(runs):
            ax.plot(
                np.arange(1, len(y) + 1),
                y,
                color=colour,
                lw=1.6 if k == 0 else 0.8,
                alpha=1 if k == 0 else 0.6,
                label=name if k == 0 else None,
            )
    ax.set_xlabel("trials (each: the whole plant family)")
    ax.set_ylabel("best score so far [deg]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend()
    ax.set_title("best so far vs budget, every repeat")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def undisturbed_advice(family: Family, chosen: str, tuned: list[str]) -> str:
    """What to do where an identified family met no disturbance ('' otherwise): its score then does
    not rank how a set rejects one, and on the hand-written arm the set it chose missed where
    another it tuned held (docs/identification.md)."""
    ident = family.identification
    others = [c for c in tuned if c != chosen]
    if family.kind != "identified" or ident is None or not others:
        return ""
    if any(a > 0 for _, _, a in ident.disturbances):
        return ""
    return (
        "The family met no disturbance (the identification found none): where the rig meets one in use, "
        f"also run {' and '.join(f'-p controller:={c}' for c in others)} and keep the set that tracks."
    )


def report(setup: Setup, out: Path, fmt: str) -> dict[str, Any]:
    """The studies' best sets: write the tuned params file, the table and the plots into `out`, and
    return the report."""
    import optuna

    storage = make_storage(setup.storage_url, setup.heartbeat)
    cfg = base_config(setup.base_file)
    tuned: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    curves: dict[str, list[list[float]]] = {}
    rows = []
    for c in setup.controllers:
        best_val, best_trial, best_study = math.inf, None, None
        curves[c] = []
        stab = 0
        n_trials = 0
        per_repeat = []
        for r in range(setup.repeats):
            study = optuna.load_study(study_name=setup.study_name(c, r), storage=storage)
            trials = completed(study, setup.trials)
            n_trials += len(trials)
            stab += sum(bool(t.user_attrs.get("stability")) for t in trials)
            vals = [t.value for t in trials]
            curves[c].append(list(np.minimum.accumulate(vals)) if vals else [])
            if trials:
                t = min(trials, key=lambda t: t.value)
                per_repeat.append(t.value)
                if t.value < best_val:
                    best_val, best_trial, best_study = t.value, t, study
        if best_trial is None:
            continue
        with warnings.catch_warnings():  # θ₂ ≤ θ₁ is the tuner's finding to report, not a load-time slip
            warnings.simplefilter("ignore")
            params = rounded(params_from_values(c, best_trial.params, cfg.params_for(c)))
        tuned[c] = params
        e = evaluate(c, params, setup.family, cfg.torque_limit, setup.threads, setup.objective)  # best_val, rounded
        rows.append((c, e))
        assert best_study is not None
        try:
            imp = optuna.importance.get_param_importances(
                best_study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
            )
        except (RuntimeError, ValueError):
            imp = {}
        summary[c] = {
            **e,
            "best_per_repeat": per_repeat,
            "trials": n_trials,
            "stability_violations": stab,
            "best_trial": {
                "study": best_study.study_name,
                "number": best_trial.number,
                "start": best_trial.user_attrs.get("start"),
            },
            "importances": {k: float(v) for k, v in imp.items()},
            "best_trial_score": best_val,
            "params": {f.name: getattr(params, f.name) for f in fields(params)},
        }
    # The file runs the best-scoring of the sets tuned here (it would otherwise keep the base
    # file's controller, which may be one not tuned at all).
    chosen = min(summary, key=lambda c: summary[c]["score"]) if summary else cfg.controller
    print(format_table(rows, fmt))
    for c, s in summary.items():
        print(
            f"{c}: best trial scored {s['best_trial_score']:.4f}; the set written (rounded to the file's digits) "
            f"scores {s['score']:.4f}, which the table shows"
        )
    for c, s in summary.items():
        top = ", ".join(f"{k} {v:.2f}" for k, v in list(s["importances"].items())[:5])
        print(
            f"{c}: best of {len(s['best_per_repeat'])} repeats {', '.join(f'{v:.4f}' for v in s['best_per_repeat'])}; "
            f"{s['stability_violations']}/{s['trials']} tried sets broke a stability condition; importances: {top}"
        )
    header = [
        "Tuned by cdam-tune (cdam_control/tune/). Provenance in tuning.json beside this file.",
        f"Budget: {setup.trials} trials x {setup.repeats} repeats per controller; seed {setup.seed}.",
        f"Family: {setup.family.variants} plant variants (seed {setup.family.seed}"
        f"{', the stated rig ranges with their disturbances' if setup.family.kind == 'rig' else ''}"
        f"{identified_words(setup.family)}) x scenarios "
        f"{', '.join(setup.family.scenarios)}, {setup.family.duration:g} s each"
        f"{f' (the first {setup.family.hold:g} s holding the start)' if setup.family.hold else ''}"
        f"{kick_words(setup.family)}, rig effects of experiment"
        + (
            f", each run at transport delays {', '.join(map(str, setup.family.delays))} periods"
            if setup.family.delays
            else ""
        )
        + ".",
        f"Objective: {setup.objective.describe()} of per-run max(RMSE) + {setup.objective.w_saturation:g} deg x "
        f"saturation share + {setup.objective.w_tv:g} deg/(N m/s) x torque TV"
        + (
            f"; a run holding its start more than {setup.objective.hold_limit:g} deg off adds "
            f"{setup.objective.w_hold:g} deg per degree over."
            if setup.objective.hold_limit
            else "."
        ),
        *(f"{c}: score {summary[c]['score']:.4f}" for c in summary),
        f"controller: {chosen}, the best-scoring set tuned here (the base file runs {cfg.controller}).",
    ]
    if chosen != cfg.controller:
        print(f"controller: {chosen} (the best-scoring set tuned here; the base file ran {cfg.controller})")
    advice = undisturbed_advice(setup.family, chosen, list(summary))
    if advice:
        header.append(advice)
        print(advice)
    write_params(out / PARAMS_FILE, replace(cfg, controller=chosen), tuned, header)
    plot_curves(curves, out / "best_so_far.png")
    return summary
