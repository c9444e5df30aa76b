"""Fits 1 and 2 run and assembled into the identified plant (what they are: cli's docstring), and
the standard errors left a block out at a time."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from cdam_control.identify.cable import band_rms, cable_columns, cable_ladder
from cdam_control.identify.checks import validation
from cdam_control.identify.columns import RIGID_NAMES, absolute, decimation, dropped, fit_columns, in_block, raw_keep
from cdam_control.identify.decay import Decays, cable_decays
from cdam_control.identify.disturbance import excited_lines, with_disturbance
from cdam_control.identify.recording import IdentifyError, Recording
from cdam_control.identify.report import FROM_DECAYS, FROM_FIT_2, FROM_PRIOR_RATIO, Disturbance, Estimate, Identified
from cdam_control.identify.signals import Averaged, NotPeriodicError, lstsq, period_average
from cdam_control.identify.thresholds import (
    CABLE_CUTOFF,
    CABLE_DAMPING_MODEL_ERROR,
    CABLE_LADDER,
    EXCITE_MORE,
    JACKKNIFE_BLOCKS,
    LADDER_SPREAD,
    MIN_INERTIAL_EXCITATION,
    MIN_MOVING_SHARE,
    MIN_VAF,
    MODE_BAND,
    MODE_TORQUE,
    NOT_IDENTIFIABLE_RSE,
    SPLIT_CORRELATION,
    STICK_VELOCITY,
    FloatArray,
)
from cdam_control.model import PLANT_UPPER_BOUNDS, PlantParams, base_parameters, effective_inertia
from cdam_control.rig_ranges import cable_damping_ratios, with_cable_damping_ratio


def fit(
    recs: list[Recording],
    prior: PlantParams,
    cutoff: float = 15.0,
    validate: float = 0.3,
    window: float = 0.5,
    force: bool = False,
    period: float | None = None,
    jackknife_periods: bool = True,
    _leave_out: int | None = None,
    _leave_block: int | None = None,
    _prior_j: tuple[bool, bool] = (False, False),
) -> Identified:
    """Fit the plant to `recs`. Raises IdentifyError for a run that cannot determine it (too
    little inertial excitation, a non-physical fit), unless `force`. With the excitation's
    `period` [s], the fit is made on the average of the periods the torque repeats over
    (`period_average`), which takes out what does not repeat with it: disturbances, noise; and
    (one bag, `jackknife_periods`) the standard errors are widened to the jackknife's over the
    periods where that is larger (`jackknife`)."""
    if not 0.0 <= validate < 0.9:
        raise IdentifyError(f"--validate: a share of each bag in [0, 0.9), got {validate}")
    l1_over_g = prior.l1 / prior.g
    vc = prior.coulomb_velocity
    parts: list[dict[str, FloatArray]] = []  # per bag, its `fit_columns`
    notes: list[str] = []
    shares: list[float] = []  # held out per bag (with --period: its last periods)
    averaged = 0  # periods averaged (one bag)
    averages: list[Averaged | None] = []  # per bag, where its periods were averaged
    notes += [rec.note for rec in recs if rec.note]
    for rec in recs:
        n = len(rec.q)
        n_fit = round(n * (1.0 - validate))
        step = decimation(rec.dt, cutoff)
        keep: slice | NDArray[np.intp]
        span, keep = slice(0, n_fit), raw_keep(n_fit, rec.dt, cutoff)
        shares.append(validate)
        avg = None
        if period is not None:
            try:
                avg = period_average(rec, period, validate, _leave_out)
            except NotPeriodicError as exc:
                notes.append(str(exc))
        if avg is not None:
            averaged = avg.periods
            notes.append(avg.note)
            shares[-1] = 1.0 - avg.held_out / n
            # one averaged period, three times over: the filters see a periodic signal; the
            # middle copy is fitted
            m = 3 * avg.samples
            span, keep = slice(0, m), slice(m // 3, 2 * m // 3, step)
            if _leave_block is not None:
                idx = np.arange(m // 3, 2 * m // 3, step)
                keep = idx[~in_block((idx - m // 3) / (m // 3), _leave_block)]
        parts.append(fit_columns(rec, span.stop, keep, cutoff, vc, l1_over_g, avg))
        averages.append(avg)
    # Fit 1: inertia, friction, gravity (two-step weighted least squares, one weight per joint).
    # A rotor slower than STICK_VELOCITY may be held by dry friction (stiction): any torque
    # within ±F_c, which no friction law of θ̇ gives. Those samples are left out of fit 1.
    # (Unless that leaves too little of a slow run: then all of it.)
    moving = np.concatenate(
        [np.r_[np.abs(pt["X1"][:, 1]) >= STICK_VELOCITY, np.abs(pt["X2"][:, 4]) >= STICK_VELOCITY] for pt in parts]
    )
    # an average's phases where, in some period, a rotor was held (at the rotor's bandwidth) or
    # the filters were at the run's edge
    free = np.concatenate(
        [
            np.r_[pt["excluded"][:, 0], pt["excluded"][:, 1]] == 0
            if "excluded" in pt
            else np.ones(2 * len(pt["u"]), dtype=bool)
            for pt in parts
        ]
    )
    if (moving & free).mean() >= MIN_MOVING_SHARE:
        moving &= free
    elif moving.mean() < MIN_MOVING_SHARE:
        moving[:] = True
    X_all = np.vstack([np.vstack([pt["X1"], pt["X2"]]) for pt in parts])
    y_all = np.concatenate([np.concatenate([pt["u"][:, 0], pt["u"][:, 1]]) for pt in parts])
    halves_all = np.concatenate([np.r_[np.zeros(len(pt["u"])), np.ones(len(pt["u"]))] for pt in parts]).astype(bool)
    t_all = np.concatenate([np.r_[pt["t"], pt["t"]] for pt in parts])
    bag_rows = np.concatenate([np.full(2 * len(pt["u"]), k) for k, pt in enumerate(parts)])
    lines = period if any(a is not None for a in averages) else None
    # the raw samples an average came from, before its held-out periods (where a disturbance's
    # frequency and phase are set)
    raw = [
        None if a is None else fit_columns(r, a.held_out, raw_keep(a.held_out, r.dt, cutoff), cutoff, vc, l1_over_g)
        for r, a in zip(recs, averages, strict=True)
    ]
    first = next((x for x in raw if x is not None), None)
    # the lines the excitation drives: the reference's in a closed-loop run, else the torque's
    drives = [
        excited_lines(a.mean(r.q_r if r.q_r is not None else r.u)[: a.samples])
        for r, a in zip(recs, averages, strict=True)
        if a is not None
    ]
    excited = frozenset().union(*drives) if drives else None
    X_all, found = with_disturbance(X_all, y_all, halves_all, t_all, bag_rows, moving, cutoff, lines, first, excited)
    X, y, halves = X_all[moving], y_all[moving], halves_all[moving]
    notes += [
        f"joint {d.joint + 1}: a periodic disturbance of {d.amplitude * 1e3:.1f} mN m at {d.frequency:.3f} Hz is "
        f"fitted with the model ({100 * d.share:.0f} % of the residual)"
        for d in found
    ]
    beta, se, r, _ = lstsq(X, y)
    w = np.where(halves, 1.0 / max(r[halves].std(), 1e-12), 1.0 / max(r[~halves].std(), 1e-12))
    beta, se, r, corr = lstsq(X * w[:, None], y * w)
    n_p = len(RIGID_NAMES)  # the columns after them: the disturbance's amplitudes, not the plant's
    d_all = X_all[:, n_p:] @ beta[n_p:]  # the fitted disturbance torque at every sample
    disturbances = absolute(found, beta[n_p:], raw, beta[:n_p])
    notes += [
        f"joint {d.joint + 1}: the line at {d.frequency:.3f} Hz found on joint {2 - d.joint} is also on this joint's "
        f"raw samples: {d.amplitude * 1e3:.1f} mN m ({100 * d.share:.0f} % of the residual), fitted there"
        for d in disturbances[len(found) :]
    ]
    beta, se, X, corr = beta[:n_p], se[:n_p], X[:, :n_p], corr[:n_p, :n_p]
    est = dict(zip(RIGID_NAMES, zip(beta, se, strict=True), strict=True))
    # The effective inertias J + M_ii are the sums the controllers use; their standard errors
    # (from the estimates' covariance: J and the link inertia are strongly anti-correlated).
    for name, (i, j) in (("m_sum1", (0, 6)), ("m_sum2", (3, 7))):
        var = se[i] ** 2 + se[j] ** 2 + 2.0 * corr[i, j] * se[i] * se[j]
        est[name] = (float(beta[i] + beta[j]), float(math.sqrt(max(var, 0.0))))
    # A term whose torque stays below the fit's residual is swamped by what the model misses
    # (its standard error, which assumes the model exact, would not say so).
    resid = y - X @ beta - d_all[moving]
    rms_r = [float(np.sqrt(np.mean(resid[~halves] ** 2))), float(np.sqrt(np.mean(resid[halves] ** 2)))]
    small = {
        name: float(np.sqrt(np.mean((beta[c] * X[(~halves) if c < 3 else halves, c]) ** 2))) < rms_r[c >= 3]
        for c, name in enumerate(RIGID_NAMES[:6])
        if name.startswith("d_m")
    }
    # The inertial torque the run shows against what the model leaves unexplained: below a
    # few times the residual, the inertias are set by the model's errors, not by the data.
    qdd = np.concatenate([np.concatenate([pt["X1"][:, 6], pt["X1"][:, 7]]) for pt in parts])[moving]
    inertial = [
        float(np.sqrt(np.mean((est["m_sum1"][0] * qdd[~halves]) ** 2))),
        float(np.sqrt(np.mean((est["m_sum2"][0] * qdd[halves]) ** 2))),
    ]
    excitation = [inertial[0] / max(rms_r[0], 1e-12), inertial[1] / max(rms_r[1], 1e-12)]
    notes_pre = [
        f"joint {i + 1}: the run's inertial torque is {excitation[i]:.1f}x the fit's residual"
        for i in range(2)
        if excitation[i] < MIN_INERTIAL_EXCITATION
    ]
    # J and the link inertia are told apart only by the cable's deflection (θ̈ − q̈): where their
    # estimates are this correlated, or the J fitted is not a positive one the run determines,
    # only the sum is identified, and the prior's J is kept (fit 2's cable torque and the cable
    # mode's frequency are then made with it, not with a J of −5e-5 kg m², a mode at 28 kHz).
    split, j_used = motor_inertias(beta, se, corr, prior, _prior_j)
    link_side = [beta[0] + beta[6] - j_used[0], beta[3] + beta[7] - j_used[1]]  # each sum less the J used
    prior_base = base_parameters(prior)
    # Fit 2: the cable, per joint.
    cable: dict[str, tuple[float, float]] = {}
    decayed: list[str] = []  # the K_d taken from the kicks' decays (their jackknife's dof)
    standby: dict[int, Decays] = {}  # the decays of a joint whose K_d is fit 2's (below)
    top = _leave_out is None and _leave_block is None  # not one of the jackknife's fits
    if recs[0].theta is None:
        notes.append("no joint encoders (--angle motor): the cable's stiffness, damping and slack are not identifiable")
    else:
        for i in range(2):
            # the cable at the rotor's bandwidth, on each bag's raw samples (a slack cable that
            # rattles through its band does not repeat from period to period)
            n_raw = [
                a.held_out if a is not None else round(len(r.q) * (1.0 - validate))
                for r, a in zip(recs, averages, strict=True)
            ]
            drops = [dropped(len(r.q), a, _leave_block) for r, a in zip(recs, averages, strict=True)]
            cc = [
                cable_columns(r, i, n_raw[k], j_used[i], beta[3 * i + 1], beta[3 * i + 2], vc, CABLE_CUTOFF, drops[k])
                for k, r in enumerate(recs)
            ]
            C = np.vstack([c[0] for c in cc])
            defl, level = np.concatenate([c[1] for c in cc]), np.concatenate([c[2] for c in cc])
            bag_of = np.concatenate([np.full(len(c[1]), k) for k, c in enumerate(cc)])
            # one offset per bag: the motor angle's zero is wherever the rig started
            offs = np.column_stack([(bag_of == k).astype(float) for k in range(len(parts))])
            b, s, rungs, with_slack = cable_ladder(np.column_stack([C[:, :3], offs, C[:, 3]]), defl, level)
            comp, comp_se = b[0], s[0]
            if PLANT_UPPER_BOUNDS["k_s"] * comp >= 1.0:
                ks = 1.0 / comp
                cable[f"k_s{i + 1}"] = (ks, comp_se / comp**2)
                if len(rungs) > 1 and max(rungs) > LADDER_SPREAD * min(rungs) > 0:
                    notes.append(
                        f"joint {i + 1}: the cable's stiffness depends on the tension it is fitted above "
                        f"({', '.join(f'{1.0 / c:.0f}' for c in rungs)} N m/rad at "
                        f"{', '.join(f'{100 * sh:.0f}' for sh in CABLE_LADDER[: len(rungs)])} % of the peak): "
                        "this run does not resolve it better than that; its standard error spans them"
                    )
                # A mode's damping shows only in data around the mode: the run must drive the
                # cable there (excitation_node's high band, controller_node's kicks).
                link = link_side[i]
                f_mode = math.sqrt(ks * (1.0 / max(j_used[i], 1e-9) + 1.0 / max(link, 1e-9))) / (2 * math.pi)
                drive = min(band_rms(r.u[:, i], r.dt, f_mode / MODE_BAND, f_mode * MODE_BAND) for r in recs)
                # The damping: fit 2's where it sees the mode driven; above that, from the free
                # decays of the run's kicks, whose pole no timing moves. Where fit 2 sees it, the
                # decays stand by: fit 2's may yet be set aside (the held-out VAF, the jackknifes).
                sees = f_mode * MODE_BAND <= CABLE_CUTOFF and drive >= MODE_TORQUE
                decays: Decays | str = (
                    cable_decays(
                        recs,
                        i,
                        n_raw,
                        ks,
                        f_mode,
                        [float(b[3 + k]) for k in range(len(parts))],
                        float(b[-1]) if with_slack else 0.0,
                        drops,
                        spread=top,
                    )
                    if top or not sees
                    else ""
                )
                if sees:
                    cable[f"k_d{i + 1}"] = (-b[1] * ks, s[1] * ks)
                    if isinstance(decays, Decays):
                        standby[i] = decays
                elif isinstance(decays, Decays):
                    cable[f"k_d{i + 1}"] = (decays.k_d, decays.se)
                    decayed.append(f"k_d{i + 1}")
                    notes.append(
                        f"joint {i + 1}: the cable damping from {decays.windows} free decays of the kicks "
                        f"(mode {decays.f_mode:.0f} Hz, damping ratio {decays.zeta:.3f})"
                    )
                else:
                    cable[f"k_d{i + 1}"] = (math.nan, math.inf)
                    why = (
                        f"lies above what fit 2 sees ({CABLE_CUTOFF:g} Hz)"
                        if f_mode * MODE_BAND > CABLE_CUTOFF
                        else f"is driven with {1e3 * drive:.2f} mN m RMS (at least {1e3 * MODE_TORQUE:g}: "
                        "excitation_node's high_torque)"
                    )
                    notes.append(
                        f"joint {i + 1}: the cable mode (~{f_mode:.0f} Hz) {why}, and {decays}, so the cable "
                        "damping is not identifiable: the prior's damping ratio is written"
                    )
            else:
                if comp > 0:  # a positive compliance, but stiffer than an arm of this package can be
                    notes.append(
                        f"joint {i + 1}: the cable deflects too little for this run to resolve "
                        f"({1.0 / comp:.3g} N m/rad, above {PLANT_UPPER_BOUNDS['k_s']:g}): its stiffness and "
                        "damping are not identifiable"
                    )
                cable[f"k_s{i + 1}"] = (math.nan, math.inf)
                cable[f"k_d{i + 1}"] = (math.nan, math.inf)
            if with_slack:
                cable[f"slack{i + 1}"] = (b[-1], s[-1])
            else:
                cable[f"slack{i + 1}"] = (math.nan, math.inf)
                notes.append(f"joint {i + 1}: the cable tension never reverses, so its slack is not identifiable")
            for k in range(len(parts)):  # θ_rel − q at zero cable torque, per bag
                cable[f"offset{i + 1}.{k}"] = (float(b[3 + k]), float(s[3 + k]))
    for name, swamped in small.items():
        if swamped:
            est[name] = (est[name][0], math.inf)  # reported as not identifiable
            notes.append(f"{name}: its torque is below the fit's residual, so it is not identifiable from this run")
    if notes_pre and not force:
        raise IdentifyError(
            f"{', '.join(str(r.path) for r in recs)}: the run does not excite the inertias: "
            + "; ".join(notes_pre)
            + f" (at least {MIN_INERTIAL_EXCITATION:g}x is needed, else the model's errors set M_bar); "
            + EXCITE_MORE
        )
    notes += [n + " (below the threshold; written with --force)" for n in notes_pre]
    if _leave_out is not None or _leave_block is not None:
        shares = [0.0] * len(recs)  # a jackknife fit: only its estimates are used, not the validation
    ident = _assemble(est, cable, split, prior, prior_base, recs, notes, cutoff, shares, window, disturbances)
    for fitted_kd in ident.estimates:
        if fitted_kd.name in decayed:
            fitted_kd.dof = JACKKNIFE_BLOCKS - 1.0
        if fitted_kd.name.startswith("k_d"):
            way = FROM_DECAYS if fitted_kd.name in decayed else FROM_FIT_2
            fitted_kd.source = way if fitted_kd.identifiable else FROM_PRIOR_RATIO

    def write(kd: list[float]) -> None:  # a cable damping set aside, or stood in for
        _revalidated(ident, kd, recs, shares, window, cutoff, cable)

    if period is not None and jackknife_periods and _leave_out is None and _leave_block is None and len(recs) == 1:
        jackknife(ident, recs, prior, cutoff, validate, window, period, averaged, _prior_j)
        # The rest was chosen on the least-squares errors. A rotor inertia the periods and blocks
        # do not agree on the run has not told apart from the link's: the fit is made again with
        # the prior's J (fit 2's cable torque and mode are made with it), as where least squares
        # said so. (The hand-written arm over CAN: J₂ 2.2e-4 ± 4.3e-4 was written, and cdam-tune's
        # family drew J₂ down to its clip, 4e-5, where no composite set holds.)
        by_name = {e.name: e for e in ident.estimates}
        loose = [
            i
            for i in range(2)
            if split[i] and (e := by_name.get(f"j_m{i + 1}")) is not None and e.rse > NOT_IDENTIFIABLE_RSE
        ]
        if loose:
            forced = (_prior_j[0] or 0 in loose, _prior_j[1] or 1 in loose)
            again = fit(recs, prior, cutoff, validate, window, force, period, jackknife_periods, _prior_j=forced)
            rse = {i: 100 * by_name[f"j_m{i + 1}"].rse for i in loose}
            again.notes += [
                f"j_m{i + 1}: its standard error over the periods and blocks is {rse[i]:.0f} % of it, so it is "
                "not told apart from the link inertia: the fit is made with the prior's J"
                for i in loose
            ]
            return again

        # A cable damping the periods and blocks do not agree on (as large a spread as its value)
        # the run has not determined.
        undetermined = {
            i: (
                f"standard error {100 * e.rse:.0f} % of it over the periods and blocks",
                f"its standard error over the periods and blocks is {100 * e.rse:.0f} % of it",
            )
            for i in range(2)
            if (e := by_name.get(f"k_d{i + 1}")) is not None and e.identifiable and e.rse > NOT_IDENTIFIABLE_RSE
        }
        prior_cable_damping(ident, prior, undetermined, write)
    decays_for_fit_2(ident, standby, write)
    return ident


def motor_inertias(
    beta: FloatArray, se: FloatArray, corr: FloatArray, prior: PlantParams, forced: tuple[bool, bool] = (False, False)
) -> tuple[list[bool], list[float]]:
    """Fit 1's rotor inertias: per joint, whether J is told apart from the link inertia (their
    estimates correlated below SPLIT_CORRELATION, and J positive with a standard error within
    NOT_IDENTIFIABLE_RSE of it; not where `forced`: the jackknifes' error was over that), and
    the J used after (the fitted one, else the prior's)."""
    split = []
    for j, link in ((0, 6), (3, 7)):
        value, error = float(beta[j]), float(se[j])
        determined = math.isfinite(value) and value > 0 and error <= NOT_IDENTIFIABLE_RSE * value
        split.append(bool(abs(corr[j, link]) < SPLIT_CORRELATION and determined and not forced[j // 3]))
    return split, [float(beta[0]) if split[0] else prior.j_m[0], float(beta[3]) if split[1] else prior.j_m[1]]


def jackknife(
    ident: Identified,
    recs: list[Recording],
    prior: PlantParams,
    cutoff: float,
    validate: float,
    window: float,
    period: float,
    periods: int,
    prior_j: tuple[bool, bool] = (False, False),
) -> None:
    """The uncertainty of every estimate, from two jackknifes (se² = (P−1)/P·Σ(θₖ − θ̄)² over
    P leave-one-out fits). Over periods: the fit repeated on the average of all periods but one,
    for each; what varies from period to period (a disturbance that does not repeat, noise, the
    arm wandering) shows in it. Over the period's blocks: the fit repeated without one of
    JACKKNIFE_BLOCKS stretches of the period (in every period), for each; each stretch moves the
    arm through other poses and speeds, so what the model gets wrong there (the friction law,
    the cable's take-up, a centre of mass off the link's axis) moves the estimates, where it
    repeats from period to period and the first jackknife cannot see it. The least-squares
    standard error assumes the model exact and the residuals white, and reads far smaller.
    Each estimate's standard error becomes the largest of the three. `periods`: how many the
    fit averaged (the same `validate` holds the same ones out); `prior_j`, the rotor inertias
    the fit takes from the prior (`fit`'s `_prior_j`)."""
    if periods < 3:
        return

    def leave_one_out(**kw: int) -> dict[str, float] | None:
        try:
            sub = fit(recs, prior, cutoff, validate, window, True, period, **kw, _prior_j=prior_j)  # type: ignore[arg-type]
        except IdentifyError:
            return None
        return {e.name: e.value for e in sub.estimates} | {"m_bar1": sub.m_bar[0], "m_bar2": sub.m_bar[1]}

    spreads: list[tuple[dict[str, float], int]] = []  # (each estimate's spread, its dof)
    over: list[str] = []
    for what, count, key in (("periods", periods, "_leave_out"), ("blocks", JACKKNIFE_BLOCKS, "_leave_block")):
        runs = [r for r in (leave_one_out(**{key: k}) for k in range(count)) if r is not None]
        if len(runs) < 3:
            ident.notes.append(f"jackknife over {what}: only {len(runs)} of {count} leave-one-out fits held")
            continue
        n = len(runs)

        def spread(name: str, runs: list[dict[str, float]] = runs, n: int = n) -> float:
            v = np.array([r[name] for r in runs if name in r and math.isfinite(r[name])])
            return float(math.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2))) if len(v) == n else math.inf

        spreads.append(
            ({name: spread(name) for name in [e.name for e in ident.estimates] + ["m_bar1", "m_bar2"]}, n - 1)
        )
        over.append(f"{n} {what}")
    if not spreads:
        return
    ident.notes.append(
        f"standard errors: the largest of least squares and the jackknife over {' and over '.join(over)}"
    )

    def largest(name: str) -> tuple[float, float]:
        """The larger jackknife's standard error of `name`, and its degrees of freedom."""
        return max(((sp[name], dof) for sp, dof in spreads if math.isfinite(sp[name])), default=(math.inf, math.inf))

    for e in ident.estimates:
        jk, dof = largest(e.name)
        if math.isfinite(jk) and jk > e.se:
            e.se, e.dof = jk, dof  # (what is written was chosen on the least-squares errors)
    (se1, dof1), (se2, dof2) = largest("m_bar1"), largest("m_bar2")
    ident.m_bar_se, ident.m_bar_dof = (se1, se2), (dof1, dof2)


def _assemble(
    est: dict[str, tuple[float, float]],
    cable: dict[str, tuple[float, float]],
    split: list[bool],
    prior: PlantParams,
    prior_base: tuple[float, float, float, float, float],
    recs: list[Recording],
    notes: list[str],
    cutoff: float,
    validate: list[float],
    window: float,
    disturbances: list[Disturbance] | None = None,
) -> Identified:
    units = {
        "j_m": "kg m^2",
        "d_m": "N m s/rad",
        "coulomb": "N m",
        "a": "kg m^2",
        "d": "kg m^2",
        "g1": "N m",
        "g2": "N m",
        "k_s": "N m/rad",
        "k_d": "N m s/rad",
        "slack": "rad",
    }
    estimates: list[Estimate] = []

    def add(name: str, v: float, s: float, positive: bool = True) -> Estimate:
        e = Estimate(name, float(v), float(s), units[name if name in units else name[:-1]])
        if name.startswith("k_d"):
            e.model_error = CABLE_DAMPING_MODEL_ERROR
        x = e.value  # a Python float: a numpy bool here would not go into the json report
        e.identifiable = math.isfinite(x) and (x > 0 if positive else x >= 0) and e.rse <= NOT_IDENTIFIABLE_RSE
        if not e.identifiable:
            e.note = "not identifiable" + ("" if math.isfinite(x) and x > 0 else " (non-physical estimate)")
        estimates.append(e)
        return e

    fitted = {n: add(n, *est[n]) for n in RIGID_NAMES}
    for n, (v, s) in cable.items():
        if not n.startswith("offset"):
            fitted[n] = add(n, v, s)
    # The effective inertias: a sum whose parts may not be told apart.
    a_t = fitted["a"].value + fitted["j_m1"].value
    d_t = fitted["d"].value + fitted["j_m2"].value
    pair_ok = [math.isfinite(a_t) and a_t > 0, math.isfinite(d_t) and d_t > 0]
    if not all(pair_ok):
        raise IdentifyError(f"{recs[0].path}: the fitted inertias are not positive; the run does not excite the arm")

    def pick(name: str, prior_v: float) -> float:
        e = fitted.get(name)
        return e.value if e is not None and e.identifiable else prior_v

    # J and the link inertia: where the split is not identified, the prior's J and the rest to the link.
    j1 = pick("j_m1", prior.j_m[0])
    j2 = pick("j_m2", prior.j_m[1])
    for i, (name, link) in enumerate((("j_m1", "a"), ("j_m2", "d"))):
        if split[i] and fitted[name].identifiable and fitted[link].identifiable:
            continue
        for n in (name, link):
            fitted[n].identifiable = False
            fitted[n].note = "not identifiable apart (only J + M_ii is)"
        notes.append(f"joint {i + 1}: motor and link inertia are not told apart; their sum is (the prior's J kept)")
        if i == 0:
            j1 = min(prior.j_m[0], 0.5 * a_t)
        else:
            j2 = min(prior.j_m[1], 0.5 * d_t)
    a_v, d_v = a_t - j1, d_t - j2
    g1 = pick("g1", prior_base[3])
    g2 = pick("g2", prior_base[4])
    try:
        physical = physical_values(prior, a_v, d_v, g1, g2)
    except IdentifyError as exc:
        raise IdentifyError(f"{', '.join(str(r.path) for r in recs)}: {exc}") from None
    ks = (pick("k_s1", prior.k_s[0]), pick("k_s2", prior.k_s[1]))
    slack = tuple(max(0.0, pick(f"slack{i + 1}", prior.slack[i])) for i in range(2))
    params = prior.with_(
        **physical,
        j_m=(j1, j2),
        d_m=(pick("d_m1", prior.d_m[0]), pick("d_m2", prior.d_m[1])),
        coulomb=(pick("coulomb1", prior.coulomb[0]), pick("coulomb2", prior.coulomb[1])),
        k_s=ks,
        k_d=prior.k_d,  # for the cable damping's fallback, which needs the rest of the plant
        slack=slack,
        payload=0.0,
    )
    at_prior = prior_damping(params, prior)
    params = params.with_(k_d=(pick("k_d1", at_prior[0]), pick("k_d2", at_prior[1])))
    ident = Identified(params, estimates, effective_inertia(params), notes=notes, disturbances=disturbances or [])
    ident.samples = sum(len(r.q) for r in recs)
    ident.bags = [str(r.path) for r in recs]
    if any(v > 0 for v in validate):
        ident.vaf, ident.nrmse, ident.validation = validation(
            params, recs, validate, window, cutoff, _offsets(cable, len(recs)), ident.disturbances
        )
        # The cable damping is a small term beside the stiffness: where the model misses the
        # held-out data, fit 2 puts the miss on it (open loop on soft, lightly damped cables: 7x
        # and 14x the truth at 84 and 80 % VAF), and its standard error does not say so.
        weak = {
            i: (
                f"joint {i + 1}'s held-out VAF {ident.vaf[i]:.1f} % < {MIN_VAF:g} %",
                f"the model holds the held-out data to {ident.vaf[i]:.1f} % VAF only "
                f"(at least {MIN_VAF:g} % is needed)",
            )
            for i in range(2)
            if f"k_d{i + 1}" in fitted and fitted[f"k_d{i + 1}"].identifiable and ident.vaf[i] < MIN_VAF
        }
        prior_cable_damping(
            ident, prior, weak, lambda kd: _revalidated(ident, kd, recs, validate, window, cutoff, cable)
        )
    return ident


def _offsets(cable: dict[str, tuple[float, float]], bags: int) -> list[tuple[float, float]]:
    """Fit 2's θ_rel − q at zero cable torque, per bag and joint (0 where not fitted)."""
    return [(cable.get(f"offset1.{k}", (0.0, 0.0))[0], cable.get(f"offset2.{k}", (0.0, 0.0))[0]) for k in range(bags)]


def prior_damping(params: PlantParams, prior: PlantParams) -> tuple[float, float]:
    """The cable damping `params` gets where the run does not determine it: the prior's cable-mode
    damping ratio, with `params`' own stiffness and inertias (rig_ranges.cable_damping). The
    prior's K_d itself belongs to the prior's K_s: 10 % of critical on its 300 N m/rad cable is
    35 % on a 35 N m/rad one, and a rope's ratio is what varies little."""
    return with_cable_damping_ratio(params, cable_damping_ratios(prior)).k_d


def prior_cable_damping(
    ident: Identified, prior: PlantParams, why: dict[int, tuple[str, str]], write: Callable[[list[float]], None]
) -> None:
    """The prior's cable damping (`prior_damping`) written for the joints of `why` (joint index →
    why the fitted one is not taken, briefly for the estimate and in full for the notes and so the
    plant file) by `write` (the cable damping written and the plant validated again: `_revalidated`)."""
    if not why:
        return
    by_name = {e.name: e for e in ident.estimates}
    kd = list(ident.params.k_d)
    at_prior = prior_damping(ident.params, prior)
    for i, (brief, reason) in why.items():
        e = by_name[f"k_d{i + 1}"]
        e.identifiable, e.source = False, FROM_PRIOR_RATIO
        e.note = f"not identifiable ({brief})"
        ident.notes.append(
            f"joint {i + 1}: {reason}, so the cable damping fitted ({e.value:.3g} N m s/rad) is not taken: "
            "the prior's damping ratio is written"
        )
        kd[i] = at_prior[i]
    write(kd)


def _revalidated(
    ident: Identified,
    kd: list[float],
    recs: list[Recording],
    shares: list[float],
    window: float,
    cutoff: float,
    cable: dict[str, tuple[float, float]],
) -> None:
    """`kd` written as the plant's cable damping, and the plant validated again with it."""
    ident.params = ident.params.with_(k_d=(kd[0], kd[1]))
    if any(v > 0 for v in shares):
        ident.vaf, ident.nrmse, ident.validation = validation(
            ident.params, recs, shares, window, cutoff, _offsets(cable, len(recs)), ident.disturbances
        )


def decays_for_fit_2(ident: Identified, standby: dict[int, Decays], write: Callable[[list[float]], None]) -> None:
    """Where fit 2's K_d of a joint was set aside (the prior's written) and the kicks' free decays
    of that joint give one within NOT_IDENTIFIABLE_RSE of its standard error, theirs is written
    instead (`write`: the cable damping written and the plant validated again): the ring's pole is
    the cable's whatever the model misses elsewhere."""
    by_name = {e.name: e for e in ident.estimates}
    taken = {
        i: d
        for i, d in standby.items()
        if not by_name[f"k_d{i + 1}"].identifiable and d.k_d > 0 and d.se <= NOT_IDENTIFIABLE_RSE * d.k_d
    }
    if not taken:
        return
    kd = list(ident.params.k_d)
    for i, d in taken.items():
        e = by_name[f"k_d{i + 1}"]
        e.value, e.se, e.dof, e.identifiable, e.note = float(d.k_d), float(d.se), JACKKNIFE_BLOCKS - 1.0, True, ""
        e.source = FROM_DECAYS
        kd[i] = float(d.k_d)
        ident.notes.append(
            f"joint {i + 1}: instead of the prior's, the cable damping from {d.windows} free decays of the kicks "
            f"(mode {d.f_mode:.0f} Hz, damping ratio {d.zeta:.3f})"
        )
    write(kd)


def physical_values(prior: PlantParams, a: float, d: float, g1: float, g2: float) -> dict[str, float]:
    """Masses, centres of mass and inertias that give the base parameters (a, b = g₂l₁/g, d, g₁,
    g₂) with the prior's link lengths; the centres of mass move inwards where the prior's would
    need a negative inertia. The dynamics depend on the base parameters only."""
    g, l1 = prior.g, prior.l1
    if not (g2 > 0 and d > 0 and g1 > 0 and a > d):
        raise IdentifyError(
            f"the fitted inertia and gravity terms are not physical (a = {a:.3g}, d = {d:.3g}, g1 = {g1:.3g}, "
            f"g2 = {g2:.3g}); {EXCITE_MORE}"
        )
    s2 = g2 / g  # m₂·l_c2
    # m₂ enters a and g₁ through l₁: the prior's l_c2 where that leaves room for link 1.
    m2 = min(s2 / prior.lc2, 0.9 * g1 / (g * l1), 0.9 * (a - d) / l1**2)
    lc2 = s2 / m2
    if lc2 > min(prior.l2, 0.95 * d / s2):
        raise IdentifyError(
            f"the fitted link-2 terms are not physical for l1 = {l1:g} m, l2 = {prior.l2:g} m of the prior "
            f"(d = {d:.3g}, g2 = {g2:.3g}, g1 = {g1:.3g}); {EXCITE_MORE}"
        )
    i2 = d - s2 * lc2
    s1 = g1 / g - m2 * l1  # m₁·l_c1
    rest = a - d - m2 * l1**2  # I₁ + m₁·l_c1²
    lc1 = min(prior.lc1, 0.95 * rest / s1)
    m1 = s1 / lc1
    i1 = rest - s1 * lc1
    return {"m1": m1, "m2": m2, "lc1": lc1, "lc2": lc2, "i1": i1, "i2": i2}
