"""cdam-tune: the plant family, the search spaces, the objective, the embedded and the PostgreSQL
storage with several workers, interruption and resume, and the refusals."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from cdam_control import kernel, sim, tune
from cdam_control.model import PlantParams
from cdam_control.params import load_controller_config
from cdam_control.rig import CURRENT_RESOLUTION, ENCODER_RESOLUTION
from cdam_control.rig_ranges import RIG_RANGES
from test import pgserver

CONFIG = Path(__file__).resolve().parents[1] / "config"
SMALL = ["--variants", "2", "--duration", "0.5", "--repeats", "1"]


def study_trials(url: str, name: str, states: tuple[TrialState, ...] = (TrialState.COMPLETE,)) -> list:
    s = optuna.load_study(study_name=name, storage=tune.make_storage(url))
    return s.get_trials(deepcopy=False, states=states)


def test_family_is_seeded_and_within_its_ranges() -> None:
    base = PlantParams.from_yaml()
    a = tune.draw_variants(base, 30, seed=4)
    assert a == tune.draw_variants(base, 30, seed=4) and a != tune.draw_variants(base, 30, seed=5)
    for v in a:
        p = v.plant
        for j in range(2):
            assert 0.15 <= p.k_s[j] / base.k_s[j] <= 2.0
            assert 0.5 <= p.coulomb[j] / base.coulomb[j] <= 2.0
            assert 0.7 <= p.j_m[j] / base.j_m[j] <= 1.3
            assert 0.0 <= p.slack[j] <= math.radians(0.3)
        assert 0.0 <= p.payload <= 0.1 and 0.7 <= p.i1 / base.i1 <= 1.3
        # the damping factor is on the cable mode's damping ratio, not on the damping
        ratio = np.divide(tune.cable_damping_ratios(p), tune.cable_damping_ratios(base))
        assert np.all((ratio >= 0.5 - 1e-9) & (ratio <= 2.0 + 1e-9)), ratio
    assert {v.pose for v in a} == set(tune.POSES) and tune.HANGING in tune.POSES
    sc = tune.rig_scenario("sim1", tune.HANGING)
    assert sc.effects.encoder_resolution == ENCODER_RESOLUTION and sc.effects.current_resolution == CURRENT_RESOLUTION
    assert sc.effects.delay_samples == 1 and sc.payload == 0.0 and sc.slack is None
    assert sc.plant(a[0].plant).payload == a[0].plant.payload  # the variant's payload, once
    q, _, _ = sc.reference.sample(np.array([0.0]))
    np.testing.assert_allclose(q[0], tune.HANGING)
    assert sc.plant(a[0].plant).slack == a[0].plant.slack  # the variant's slack, not the scenario's


@pytest.mark.parametrize("controller", ["proposed", "ladrc", "fntsmc", "composite"])
def test_search_space_round_trip(controller: str) -> None:
    cfg = load_controller_config(CONFIG / "controller_retuned.yaml")
    p = cfg.params_for(controller)
    values = tune.space_values(controller, p)
    assert set(values) == {
        (f"{d.name}_{j}" if d.per_joint else d.name)
        for d in tune.space(controller)
        for j in ((1, 2) if d.per_joint else (1,))
    }
    back = tune.params_from_values(controller, values, p)
    for f in fields(back):
        np.testing.assert_allclose(getattr(back, f.name), getattr(p, f.name), rtol=1e-12)
    if controller == "fntsmc":  # Table 1's switching torque M̄ω = 2.0 / 4.0 N m is clipped into the space
        t1 = tune.space_values("fntsmc", load_controller_config(CONFIG / "controller.yaml").fntsmc)
        assert t1["tau_switch_1"] == 1.8 and t1["tau_switch_2"] == 1.8


def test_score_penalises_failure_saturation_and_chatter() -> None:
    ok = kernel.RunResult("ok", "", (0.5, 0.2), (1.0, 1.0), (0.0, 0.0), (10.0, 10.0), 100)
    sat = kernel.RunResult("ok", "", (0.5, 0.2), (1.0, 1.0), (0.5, 0.5), (10.0, 10.0), 100)
    chat = kernel.RunResult("ok", "", (0.5, 0.2), (1.0, 1.0), (0.0, 0.0), (3000.0, 3000.0), 100)
    bad = kernel.RunResult("diverged", "plant state non-finite", *([(math.nan, math.nan)] * 4), 3)
    obj = tune.Objective()
    base, d = tune.score([ok] * 10, obj)
    assert base == pytest.approx(0.5 + 1e-3 * 10.0) and d["not_ok"] == 0
    assert tune.score([sat] * 10, obj)[0] == pytest.approx(base + 5.0 * 0.5)
    assert tune.score([chat] * 10, obj)[0] == pytest.approx(0.5 + 3.0)
    v, d = tune.score([ok] * 8 + [bad] * 2, obj)
    assert math.isfinite(v) and v > 30.0 and d["not_ok"] == 2 and "diverged: plant state non-finite" in d["reasons"]


def test_the_hold_rule_penalises_a_run_that_moves_at_its_start_by_the_degrees_over() -> None:
    still = kernel.RunResult("ok", "", (0.5, 0.2), (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), 100, (0.3, 0.9))
    moving = replace(still, hold_deg=(0.4, 1.6))
    obj = tune.Objective(statistic="worst", hold_limit=1.0)
    assert tune.held_over(still, obj) == 0.0 and tune.held_over(moving, obj) == pytest.approx(0.6)
    v, d = tune.score([still] * 9 + [moving], obj)
    assert v == pytest.approx(0.5 + 10.0 * 0.6) and d["held_over"] == 1
    assert tune.score([still] * 9 + [moving], tune.Objective(statistic="worst"))[0] == pytest.approx(0.5)  # no rule
    assert tune.score([still] * 10, obj)[0] == pytest.approx(0.5)
    # a run that failed is scored as failed, not also for its (NaN) hold
    bad = kernel.RunResult("diverged", "plant state non-finite", *([(math.nan, math.nan)] * 4), 3)
    assert tune.held_over(bad, obj) == 0.0
    with pytest.raises(ValueError, match="hold_limit"):
        tune.Objective(hold_limit=-1.0)
    assert "hold_limit" not in tune.Objective().spec() and tune.Objective(hold_limit=1.0).spec()["hold_limit"] == 1.0


def test_a_study_with_the_hold_rule_says_so_and_counts_the_runs_over(tmp_path: Path) -> None:
    out = tmp_path / "o"
    argv = ["--controller", "fntsmc", "--trials", "2", *SMALL, "--hold", "0.3", "--hold-limit", "0.01"]
    assert tune.main([*argv, "--out", str(out)]) == 0
    header = (out / tune.PARAMS_FILE).read_text()
    assert "a run holding its start more than 0.01 deg off adds 10 deg per degree over" in header
    trials = study_trials(f"journal:{out / tune.JOURNAL}", "cdam.fntsmc.0")
    assert trials and all(isinstance(t.user_attrs["held_over"], int) for t in trials)
    side = json.loads((out / tune.SIDECAR).read_text())
    assert side["spec"]["fntsmc"]["objective"]["hold_limit"] == 0.01


def test_the_tail_statistics_and_a_study_identity_kept() -> None:
    rmse = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 5.0])
    p90 = float(np.percentile(rmse, 90))
    assert tune.tail(rmse, tune.Objective()) == pytest.approx(p90)
    assert tune.tail(rmse, tune.Objective(statistic="cvar")) == pytest.approx(5.0)  # the runs at or beyond P90
    assert tune.tail(rmse, tune.Objective(statistic="cvar", percentile=50.0)) == pytest.approx(np.mean(rmse[5:]))
    assert tune.tail(rmse, tune.Objective(statistic="worst")) == 5.0
    with pytest.raises(ValueError, match="objective statistic: one of percentile, cvar, worst"):
        tune.Objective(statistic="median")
    # the defaults leave a study's identity as it was before the choices existed
    assert "statistic" not in tune.Objective().spec() and "statistic" in tune.Objective(statistic="worst").spec()
    fam = tune.Family(PlantParams.from_yaml(), variants=2)
    assert "hold" not in fam.spec() and tune.Family(PlantParams.from_yaml(), variants=2, hold=2.0).spec()["hold"] == 2.0
    assert (
        "kind" not in fam.spec()
        and tune.Family(PlantParams.from_yaml(), variants=2, kind="rig").spec()["kind"] == "rig"
    )
    with pytest.raises(ValueError, match="family: one of around, rig"):
        tune.Family(PlantParams.from_yaml(), kind="wide")
    assert not {"identification", "margin", "model_error"} & set(fam.spec())  # only an identified family's


def _identification(base: PlantParams, rse: float, split: bool = True) -> tune.Identification:
    """A report of `base` with every value known to `rse` (J and the link inertia told apart or not)."""
    values = tune.base_values(base)
    rows = []
    for name in tune.IDENTIFIED_NAMES:
        known = not name.startswith("d_m") and (split or name not in ("a", "j_m1"))
        rows.append((name, values[name], rse * abs(values[name]) if known else math.inf))
    return tune.Identification(
        tuple(rows), ((1, 5.6, 0.07), (2, 5.6, 0.06)), ((0.02, 0.02 * rse), (0.004, 0.004 * rse))
    )


def test_an_identified_family_draws_by_the_reports_uncertainty_and_counts_what_it_clips() -> None:
    from cdam_control.model import base_parameters

    base = PlantParams.from_yaml()
    ident = _identification(base, 0.02)
    a, counts = tune.draw_identified_variants(base, ident, 200, 1, margin=3.0, model_error=0.1)
    assert a == tune.draw_identified_variants(base, ident, 200, 1, margin=3.0, model_error=0.1)[0]
    # 10 % of a value reaches no bound; the unknown viscous friction's 50 % does, and a few draws
    # of the base parameters no masses give are drawn again
    assert set(counts) <= {"d_m1", "d_m2", "redrawn (no masses give the base parameters)"}, counts
    ks = np.array([v.plant.k_s[0] for v in a]) / base.k_s[0]
    assert ks.std() == pytest.approx(0.1, rel=0.15)  # max(3 x 2 %, 10 %)
    dm = np.array([v.plant.d_m[0] for v in a]) / base.d_m[0]
    assert dm.std() == pytest.approx(tune.IDENTIFIED_UNKNOWN, rel=0.25) and dm.min() >= tune.CLIP_LOW
    for v in a:
        b = base_parameters(v.plant)
        assert v.plant.payload == base.payload and v.plant.l1 == base.l1 and v.plant.l2 == base.l2
        assert min(b) > 0 and b[0] > b[2]  # physical: a > d > 0, b, g1, g2 > 0
        fx = v.effects
        assert fx is not None and 0.0 <= fx.disturbance_amplitude <= 1.5 * 0.07
        assert 0.95 * 5.6 <= fx.disturbance_frequency <= 1.05 * 5.6
    assert sum(v.pose == tune.HANGING for v in a) == 100
    # a spread that reaches below zero: clipped at CLIP_LOW of the value, and counted
    wide, counts = tune.draw_identified_variants(base, ident, 200, 1, margin=3.0, model_error=0.6)
    assert counts["k_s1"] > 0 and min(v.plant.k_s[0] for v in wide) == pytest.approx(tune.CLIP_LOW * base.k_s[0])
    assert max(v.plant.k_s[0] for v in wide) <= tune.CLIP_HIGH * base.k_s[0]
    # a cable damping identify did not determine: its damping ratio drawn over the whole stated range
    no_damping = tune.Identification(
        tuple(r for r in ident.estimates if not r[0].startswith("k_d")), ident.disturbances, ident.m_bar
    )
    undamped, _ = tune.draw_identified_variants(base, no_damping, 100, 3, margin=3.0, model_error=0.1)
    z = np.array([tune.cable_damping_ratios(v.plant) for v in undamped])
    assert all(RIG_RANGES.cable_damping_ratio.holds(x) for x in z.ravel()) and z.min() < 0.03 and z.max() > 0.15
    known = np.array([tune.cable_damping_ratios(v.plant) for v in a])
    assert np.std(known[:, 0]) / np.mean(known[:, 0]) < 0.2  # an identified one stays about its estimate
    # J and the link inertia not told apart: they scale together by M̄'s uncertainty
    joint, _ = tune.draw_identified_variants(base, _identification(base, 0.02, split=False), 50, 2, 3.0, 0.1)
    ratio = np.array([v.plant.j_m[0] / base_parameters(v.plant)[0] for v in joint])
    assert np.std(ratio) / np.mean(ratio) < 1e-9 and np.std([v.plant.j_m[0] for v in joint]) > 0


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda r: r.pop("m_bar"), "not a cdam-identify json report (KeyError"),
        (lambda r: r.update(disturbances=[{"joint": 1, "frequency_hz": float("nan"), "amplitude_nm": 0.05}]),
         "a disturbance needs joint 1 or 2, a frequency > 0"),
        (lambda r: r.update(disturbances=[{"joint": 3, "frequency_hz": 5.0, "amplitude_nm": 0.05}]),
         "got joint 3"),
        (lambda r: r.update(m_bar=[-0.02, 0.004]), "m_bar must be positive numbers"),
        (lambda r: r["estimates"].clear(), "holds none of the estimates"),
        # hand-edited: each would otherwise tune on a plant nobody identified
        (lambda r: r["estimates"]["k_s1"].update(value=3000.0), "k_s1 = 3000 in its estimates, but the plant"),
        (lambda r: r["estimates"]["k_s1"].update(value=-300.0), "k_s1 is marked identifiable with the value -300.0"),
        (lambda r: r["estimates"]["k_s1"].update(se=float("nan")), "k_s1 has the standard error nan"),
        (lambda r: r["estimates"]["k_s1"].update(se=-5.0), "k_s1 has the standard error -5.0"),
        (lambda r: r["m_bar_se"].__setitem__(0, -1e-4), "m_bar_se must be numbers >= 0"),
        (lambda r: r["disturbances"][0].update(amplitude_nm=1e6), "above the torque limit"),
        (lambda r: r["plant"].update(m2=0.2), "its plant's m2 is 0.2, --plant's is 0.101"),
        (lambda r: r["plant"]["k_s"].__setitem__(1, 30.0), "its plant's k_s is [300.0, 30.0]"),
        (lambda r: r.pop("plant"), "holds no 'plant'"),
    ],
)  # fmt: skip
def test_a_malformed_identification_report_is_refused_with_one_line(edit, message: str, tmp_path: Path, capsys) -> None:
    plant = {k: list(v) if isinstance(v, tuple) else v for k, v in PlantParams.from_yaml().as_dict().items()}
    report = {
        "estimates": {"k_s1": {"value": 300.0, "se": 5.0, "identifiable": True}},
        "m_bar": [0.02, 0.004],
        "m_bar_se": [1e-4, None],
        "disturbances": [{"joint": 2, "frequency_hz": 5.6, "amplitude_nm": 0.05}],
        "plant": plant,
    }
    good = tune.Identification.from_report(_write_json(tmp_path / "good.json", report))
    assert good.disturbances == ((2, 5.6, 0.05),)
    edit(report)
    bad = str(_write_json(tmp_path / "r.json", report))
    rc = tune.main(["--controller", "ladrc", "--trials", "2", *SMALL, "--family", "identified", "--identified", bad,
                    "--out", str(tmp_path / "o")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("cdam-tune: error: --identified: "), err
    assert message in err[0], err
    assert not (tmp_path / "o").exists()


def test_an_identified_family_that_met_no_disturbance_says_to_run_the_other_set_too(tmp_path: Path) -> None:
    from cdam_control.tune.results import undisturbed_advice

    plant = {k: list(v) if isinstance(v, tuple) else v for k, v in PlantParams.from_yaml().as_dict().items()}
    report = {
        "estimates": {"k_s1": {"value": 300.0, "se": 5.0, "identifiable": True}},
        "m_bar": [0.02, 0.004],
        "m_bar_se": [1e-4, None],
        "disturbances": [],
        "plant": plant,
    }
    out = tmp_path / "o"
    argv = ["--controller", "ladrc,fntsmc", "--trials", "2", *SMALL, "--family", "identified"]
    assert tune.main([*argv, "--identified", str(_write_json(tmp_path / "r.json", report)), "--out", str(out)]) == 0
    header = [x for x in (out / tune.PARAMS_FILE).read_text().splitlines() if x.startswith("#")]
    chosen = next(x for x in header if x.startswith("# controller: ")).split()[2].rstrip(",")
    other = {"ladrc": "fntsmc", "fntsmc": "ladrc"}[chosen]
    assert header[-1] == (
        "# The family met no disturbance (the identification found none): where the rig meets one in use, "
        f"also run -p controller:={other} and keep the set that tracks."
    )
    base = PlantParams.from_yaml()
    quiet = tune.Identification.from_report(tmp_path / "r.json")
    fam = tune.Family(base, variants=2, kind="identified", identification=quiet)
    assert undisturbed_advice(fam, "ladrc", ["ladrc", "composite"]).endswith(
        "-p controller:=composite and keep the set that tracks."
    )
    assert undisturbed_advice(fam, "ladrc", ["ladrc"]) == ""  # nothing else tuned
    found = replace(quiet, disturbances=((1, 5.6, 0.05),))
    assert undisturbed_advice(replace(fam, identification=found), "ladrc", ["ladrc", "composite"]) == ""
    assert undisturbed_advice(tune.Family(base, variants=2, kind="rig"), "ladrc", ["ladrc", "composite"]) == ""


def _write_json(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data))
    return path


def test_the_rig_family_spans_the_stated_rig_ranges_with_its_disturbances() -> None:
    base = PlantParams.from_yaml()
    a = tune.draw_rig_variants(base, 40, seed=3)
    assert a == tune.draw_rig_variants(base, 40, seed=3) and a != tune.draw_rig_variants(base, 40, seed=4)
    for i, v in enumerate(a):
        p, fx = v.plant, v.effects
        assert fx is not None
        zeta = tune.cable_damping_ratios(p)
        for j in range(2):
            assert 30.0 <= p.k_s[j] <= 600.0 and 0.0 <= p.slack[j] <= math.radians(0.4)
            assert 0.5 <= p.coulomb[j] / base.coulomb[j] <= 2.0 and 0.7 <= p.j_m[j] / base.j_m[j] <= 1.3
            assert RIG_RANGES.cable_damping_ratio.holds(zeta[j]), zeta  # a ratio of the cable mode, whatever K_s
        a1, a2 = p.l1 / base.l1, p.l2 / base.l2
        assert 0.7 <= a1 <= 1.3 and 0.7 <= a2 <= 1.3 and p.lc1 / base.lc1 == pytest.approx(a1)
        assert 0.7 <= p.m1 / base.m1 <= 1.3 and p.i2 / base.i2 == pytest.approx(p.m2 / base.m2 * a2**2)
        assert 0.0 <= p.payload <= 0.15 and 0.0 <= fx.disturbance_amplitude <= 0.1 and fx.noise_std <= 0.02
        assert (0.5 <= fx.disturbance_frequency <= 4.0) if i % 2 == 0 else (5.0 <= fx.disturbance_frequency <= 15.0)
    ks = np.array([v.plant.k_s for v in a])
    assert ks.min() < 60.0 and ks.max() > 300.0  # soft and stiff cables both drawn
    zetas = np.array([tune.cable_damping_ratios(v.plant) for v in a])
    soft = zetas[ks < 60.0]
    assert soft.min() < 0.04 and soft.max() > 0.1  # a soft cable is drawn lightly damped as often as a stiff one
    assert sum(v.pose == tune.HANGING for v in a) == 20
    # each run gets its variant's torques on top of the scenario
    jobs = tune.Family(base, variants=2, scenarios=("experiment",), kind="rig").jobs("ladrc", None, (1.8, 1.8))
    drawn = tune.draw_rig_variants(base, 2, seed=0)
    assert [(j.scenario.effects.disturbance_frequency, j.scenario.effects.noise_std, j.plant) for j in jobs] == [
        (v.effects.disturbance_frequency, v.effects.noise_std, v.plant) for v in drawn if v.effects is not None
    ]


def test_a_held_family_starts_every_run_at_rest() -> None:
    from cdam_control.trajectories import Held

    fam = tune.Family(PlantParams.from_yaml(), variants=2, scenarios=("experiment",), duration=4.0, hold=1.5)
    jobs = fam.jobs("ladrc", None, (1.8, 1.8))
    assert jobs and all(isinstance(j.scenario.reference, Held) and j.scenario.reference.hold == 1.5 for j in jobs)
    q, dq, _ = jobs[0].scenario.reference.sample(np.array([0.0, 1.4, 2.0]))
    assert np.all(q[0] == q[1]) and np.all(dq[:2] == 0.0) and np.any(dq[2] != 0.0)


def test_a_kicked_family_scores_the_larger_settled_hold_of_each_run_and_its_kicked_hold() -> None:
    """--kick: every run is held once more, its disturbance ending KICK_STOP s into a KICK_HOLD s hold;
    the run keeps its own figures and takes the larger settled hold."""
    from cdam_control.trajectories import Held

    base = PlantParams.from_yaml()
    plain = tune.Family(base, variants=2, scenarios=("experiment",), duration=3.0, hold=1.0, kind="rig")
    kicked = replace(plain, kick=True)
    cfg = load_controller_config("controller.yaml")  # Table 1's LADRC: its kicked holds are the larger here
    n = len(plain.jobs("ladrc", cfg.ladrc, cfg.torque_limit))
    extra = kicked.jobs("ladrc", cfg.ladrc, cfg.torque_limit)[n:]
    assert len(extra) == n and all(j.duration == tune.KICK_HOLD for j in extra)
    kicks = [j.scenario.effects for j in extra]
    assert all(e.disturbance_stop == tune.KICK_STOP and e.disturbance_amplitude > 0 for e in kicks)
    assert all(isinstance(j.scenario.reference, Held) and j.scenario.reference.hold == tune.KICK_HOLD for j in extra)
    own = plain.run("ladrc", cfg.ladrc, cfg.torque_limit, 1)
    alone = kernel.run_jobs(extra, workers=1, progress=False)
    both = kicked.run("ladrc", cfg.ladrc, cfg.torque_limit, 1)
    assert len(both) == n and [r.rmse_deg for r in both] == [r.rmse_deg for r in own]
    assert [r.hold_deg for r in both] == [
        (max(a.hold_deg[0], k.hold_deg[0]), max(a.hold_deg[1], k.hold_deg[1])) for a, k in zip(own, alone, strict=True)
    ]
    assert any(max(k.hold_deg) > max(a.hold_deg) for a, k in zip(own, alone, strict=True))
    assert "kick" not in plain.spec() and kicked.spec()["kick"] is True  # a study without it keeps its identity
    with pytest.raises(ValueError, match="a kick goes with a hold"):
        tune.Family(base, kick=True)


def test_a_family_with_delays_runs_every_run_once_per_transport_delay(tmp_path: Path, capsys) -> None:
    """--delays 0,1: each (variant, scenario) run, and its kicked hold, once at each delay, the
    rest of its rig effects its own; the delays are part of the study's identity, and a delay
    the rig cannot play is refused."""
    base = PlantParams.from_yaml()
    plain = tune.Family(base, variants=2, scenarios=("experiment",), duration=3.0, hold=1.0, kind="rig", kick=True)
    both = replace(plain, delays=(0, 1))
    one, two = plain.jobs("ladrc", None, (1.8, 1.8)), both.jobs("ladrc", None, (1.8, 1.8))
    assert len(two) == 2 * len(one)
    assert [j.scenario.effects.delay_samples for j in one] == [1] * len(one)
    assert [j.scenario.effects.delay_samples for j in two] == [0, 1] * len(one)
    assert [replace(j.scenario.effects, delay_samples=1) for j in two[::2]] == [j.scenario.effects for j in one]
    assert "delays" not in plain.spec() and both.spec()["delays"] == [0, 1]
    for bad in ((1, 1), (-1,), (101,)):
        with pytest.raises(ValueError, match="delays are distinct periods"):
            replace(plain, delays=bad)
    for bad in ("0,x", "1,1", "-1"):
        assert tune.main(["--delays", bad, "--trials", "1", "--out", str(tmp_path / "t")]) == 2
        assert "--delays" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_embedded_study_writes_a_params_file_both_loaders_take_and_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "t"
    argv = ["--controller", "ladrc,fntsmc", "--trials", "4", *SMALL, "--out", str(out)]
    assert tune.main(argv) == 0
    text = capsys.readouterr().out
    assert "ladrc" in text and "fntsmc" in text and "broke a stability condition" in text
    params = out / tune.PARAMS_FILE
    cfg = load_controller_config(params)
    side = __import__("json").loads((out / tune.SIDECAR).read_text())
    assert cfg.ladrc.omega_c == tuple(side["results"]["ladrc"]["params"]["omega_c"])
    assert cfg.proposed == load_controller_config(CONFIG / "controller_retuned.yaml").proposed  # not tuned: the base
    body = params.read_text()
    assert "# Budget: 4 trials x 1 repeats" in body and "ladrc:                       # tuned" in body
    assert (out / "best_so_far.png").stat().st_size > 0 and (out / tune.SIDECAR).exists()
    url = f"journal:{out / tune.JOURNAL}"
    assert len(study_trials(url, "cdam.ladrc.0")) == 4
    starts = {t.user_attrs.get("start") for t in study_trials(url, "cdam.ladrc.0")}
    assert {"controller.yaml", "controller_retuned.yaml"} <= starts  # Table 1 and the retune enqueued
    # the same file runs in cdam-sim unchanged
    assert (
        sim.main(
            ["--params", str(params), "--duration", "0.2", "--no-bags", "--no-plots", "--out", str(tmp_path / "s")]
        )
        == 0
    )
    # a larger budget resumes the same study: 4 kept, 2 more
    assert tune.main(["--controller", "ladrc,fntsmc", "--trials", "6", *SMALL, "--out", str(out)]) == 0
    assert len(study_trials(url, "cdam.ladrc.0")) == 6
    # another family into the same directory: refused
    capsys.readouterr()
    argv = [
        "--controller",
        "ladrc",
        "--trials",
        "6",
        *SMALL[:-2],
        "--repeats",
        "1",
        "--variants",
        "3",
        "--out",
        str(out),
    ]
    assert tune.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"cdam-tune: error: --out: {out} holds a different study's files; choose a new directory"]


def test_tuned_file_loads_in_controller_node(tmp_path: Path) -> None:
    from cdam_control.controller_node import ControllerNode
    from test.rosutil import ros_session

    out = tmp_path / "t"
    assert tune.main(["--controller", "ladrc", "--trials", "2", *SMALL, "--out", str(out)]) == 0
    cfg = load_controller_config(out / tune.PARAMS_FILE)
    assert cfg.controller == "ladrc"  # the set tuned, not the base file's (untuned) proposed
    assert "controller: ladrc, the best-scoring set tuned here" in (out / tune.PARAMS_FILE).read_text()
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=["--ros-args", "--params-file", str(out / tune.PARAMS_FILE)])
        assert list(node.get_parameter("ladrc.omega_c").value) == list(cfg.ladrc.omega_c)


def bad_plant(tmp_path: Path, change: str) -> str:
    text = (CONFIG / "plant.yaml").read_text()
    f = tmp_path / "plant.yaml"
    if change == "unknown":
        text += "\nbogus: 1.0\n"
    elif change == "negative":
        text = text.replace("i1: 7.84e-4", "i1: -7.84e-4")
    elif change == "zero_stiffness":
        text = text.replace("k_s: [300.0, 300.0]", "k_s: [0.0, 300.0]")
    elif change == "missing":
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("m2:"))
    f.write_text(text)
    return str(f)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--trials", "0"], "--trials: must be a positive integer, got 0"),
        (["--controller", "pid"], "--controller: give some of proposed, ladrc, fntsmc"),
        (["--plant", "PLANT:unknown"], "unknown plant parameter(s) bogus"),
        (["--plant", "PLANT:negative"], "plant parameter 'i1' must be a positive number"),
        (["--plant", "PLANT:zero_stiffness"], "plant parameter 'k_s' must be a list of two numbers > 0"),
        (["--plant", "PLANT:missing"], "missing plant parameter(s) m2"),
        (
            ["--storage", "postgresql://cdam@127.0.0.1:1/none"],
            "--storage: cannot use 'postgresql://cdam@127.0.0.1:1/none'",
        ),
        (["--storage", "nosuchdb://x"], "--storage: cannot use 'nosuchdb://x'"),
        (["--hold", "-1"], "--hold: seconds in [0, --duration)"),
        (["--hold", "100"], "--hold: seconds in [0, --duration)"),
        (["--hold", "0.2", "--hold-limit", "-1"], "--hold-limit: degrees >= 0"),
        (["--hold", "0.2", "--hold-limit", "nan"], "--hold-limit: degrees >= 0"),
        (["--kick"], "--kick: only with --hold"),
        (["--family", "identified"], "--family identified: give --identified REPORT"),
        (["--identified", "r.json"], "--identified: only with --family identified"),
        (["--family", "identified", "--identified", "PLANT:unknown"], "not a cdam-identify json report"),
        (["--family", "identified", "--identified", "r.json", "--margin", "-1"], "--margin: a number >= 0"),
    ],
)
def test_refusals_are_one_line_exit_2(extra: list[str], message: str, tmp_path: Path, capsys) -> None:
    extra = [bad_plant(tmp_path, e.split(":")[1]) if e.startswith("PLANT:") else e for e in extra]
    rc = tune.main(["--controller", "ladrc", "--trials", "2", *SMALL, *extra, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("cdam-tune: error: ") and message in err[0], err
    assert not (tmp_path / "o").exists()  # nothing left behind


def test_out_holding_another_controllers_study_is_refused(tmp_path: Path, capsys) -> None:
    """--out of a LADRC study given to an FNTSMC run: it used to run and overwrite that study's
    tuning.json and controller_tuned.yaml."""
    out = tmp_path / "o"
    assert tune.main(["--controller", "ladrc", "--trials", "2", *SMALL, "--out", str(out)]) == 0
    before = (out / tune.PARAMS_FILE).read_text(), (out / tune.SIDECAR).read_text()
    args = tune.build_parser().parse_args(["--controller", "ladrc", "--trials", "5", *SMALL, "--out", str(out)])
    assert tune.trials_done(tune.parse_setup(args, out)) == 2  # where a resumed run's bar starts
    capsys.readouterr()
    assert tune.main(["--controller", "fntsmc", "--trials", "2", *SMALL, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a study of ladrc, not of fntsmc; resume it with --controller ladrc" in err[0]
    assert ((out / tune.PARAMS_FILE).read_text(), (out / tune.SIDECAR).read_text()) == before


def test_study_of_another_controller_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "o"
    assert tune.main(["--controller", "ladrc", "--trials", "2", *SMALL, "--out", str(out)]) == 0
    url = f"journal:{out / tune.JOURNAL}"
    # another tool (or a typo'd --study) left a study of the name this run would use
    other = optuna.create_study(study_name="mine.fntsmc.0", storage=tune.make_storage(url))
    other.set_user_attr("spec_hash", "0123456789abcdef")
    other.set_user_attr("controller", "ladrc")
    capsys.readouterr()
    rc = tune.main(
        [
            "--controller",
            "fntsmc",
            "--trials",
            "2",
            *SMALL,
            "--study",
            "mine",
            "--storage",
            url,
            "--out",
            str(tmp_path / "o2"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "'mine.fntsmc.0' holds another controller's study (controller ladrc)" in err[0]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "cdam_control.tune", *args]


def test_interrupted_study_keeps_its_trials_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "t"
    argv = cli(
        "--controller",
        "ladrc",
        "--trials",
        "4000",
        "--variants",
        "2",
        "--duration",
        "2",
        "--repeats",
        "1",
        "--out",
        str(out),
    )
    # stderr to a file: the progress bar would fill a pipe nobody reads while we poll
    log = (tmp_path / "stderr.txt").open("w")
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log, text=True)
    url = f"journal:{out / tune.JOURNAL}"
    deadline = time.monotonic() + 60
    last: Exception | None = None
    while time.monotonic() < deadline:
        try:
            if len(study_trials(url, "cdam.ladrc.0")) >= 5:
                break
        except Exception as exc:  # not there yet (no directory, no file, no study)
            last = exc
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    log.close()
    err = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 130 and "interrupted; every finished trial is kept" in err, (last, err[-3000:])
    kept = {t.number for t in study_trials(url, "cdam.ladrc.0")}
    assert 5 <= len(kept) < 4000
    # the same command with a budget it can finish quickly: resumed, nothing lost, nothing stuck
    argv[argv.index("4000")] = str(len(kept) + 3)
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    after = study_trials(url, "cdam.ladrc.0")
    assert kept <= {t.number for t in after} and len(after) == len(kept) + 3
    assert not study_trials(url, "cdam.ladrc.0", (TrialState.RUNNING,))


# --- PostgreSQL -------------------------------------------------------------------------------


@pytest.fixture
def postgres() -> Iterator[str]:
    if not pgserver.available():
        pytest.skip(f"PostgreSQL binaries not found in {pgserver.PG_BIN} (or, as root, no postgres user)")
    with pgserver.postgres_server() as url:
        yield url


def test_two_workers_on_postgresql_share_one_budget(postgres: str, tmp_path: Path) -> None:
    """Two cdam-tune processes (as on two machines) on one study: the trials add up to the budget,
    both did some, and each reports the same best."""
    args = ("--controller", "ladrc", "--trials", "24", "--variants", "2", "--duration", "1", "--repeats", "1")
    args += ("--storage", postgres, "--study", "shared")
    procs = [
        subprocess.Popen(
            cli(*args, "--out", str(tmp_path / f"w{i}")), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    done = study_trials(postgres, "shared.ladrc.0")
    assert 24 <= len(done) <= 25  # MaxTrialsCallback: at most one in flight per other worker on top
    assert len({t.user_attrs["worker"] for t in done}) == 2
    assert not study_trials(postgres, "shared.ladrc.0", (TrialState.RUNNING,))
    best = min(
        t.value
        for t in tune.completed(optuna.load_study(study_name="shared.ladrc.0", storage=tune.make_storage(postgres)), 24)
    )
    for i in range(2):  # each worker's report reads the whole study: both find the best
        side = json.loads((tmp_path / f"w{i}" / tune.SIDECAR).read_text())
        assert side["results"]["ladrc"]["best_trial_score"] == best


def test_a_dead_workers_trial_is_retried_not_stuck(postgres: str, tmp_path: Path) -> None:
    args = ("--controller", "proposed", "--trials", "30", "--variants", "3", "--duration", "6", "--repeats", "1")
    args += ("--storage", postgres, "--study", "hb", "--heartbeat", "1")
    victim = None
    for attempt in range(5):  # a kill can land as a trial ends or between two: then kill another worker
        out = tmp_path / f"a{attempt}"
        a = subprocess.Popen(cli(*args, "--out", str(out)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        running = []
        while time.monotonic() < deadline and not running:
            time.sleep(0.1)
            try:
                running = [
                    t
                    for t in study_trials(postgres, "hb.proposed.0", (TrialState.RUNNING,))
                    if t.user_attrs.get("worker", "").endswith(f":{a.pid}")
                ]
            except KeyError:
                continue
        assert running, "worker a never ran a trial"
        a.send_signal(signal.SIGKILL)
        a.wait()
        # what the dead worker left running: nothing of it can finish now
        left = [
            t.number
            for t in study_trials(postgres, "hb.proposed.0", (TrialState.RUNNING,))
            if t.user_attrs.get("worker", "").endswith(f":{a.pid}")
        ]
        if left:
            victim = left[0]
            break
    assert victim is not None, "every kill landed between two trials"
    time.sleep(3.5)  # past the grace period (3 heartbeats of 1 s): the dead worker's trial is stale
    b = subprocess.run(cli(*args, "--out", str(tmp_path / "b")), capture_output=True, text=True, timeout=300)
    assert b.returncode == 0, b.stderr[-2000:]
    trials = study_trials(postgres, "hb.proposed.0", tuple(TrialState))
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    dead = next(t for t in trials if t.number == victim)
    assert dead.state == TrialState.FAIL
    retried = [t for t in trials if t.system_attrs.get("failed_trial") == victim]
    # the retry starts from the point the dead trial had drawn (all of it, or as far as it got)
    assert retried and all(retried[0].params[k] == v for k, v in dead.params.items())


def test_a_second_ctrl_c_interrupts_only_the_running_simulation() -> None:
    """Two quick Ctrl-C ended in Optuna's UnboundLocalError traceback when the second landed in
    its bookkeeping (after the objective returned): only the objective is interrupted now."""
    tune.STOP.clear()
    try:
        tune.on_sigint(2, None)
        assert tune.STOP.is_set()
        tune.on_sigint(2, None)  # outside the objective: no exception in Optuna's code
        tune.IN_OBJECTIVE.set()
        with pytest.raises(KeyboardInterrupt):
            tune.on_sigint(2, None)
    finally:
        tune.IN_OBJECTIVE.clear()
        tune.STOP.clear()


def test_a_study_on_the_rig_family_starts_from_the_shipped_tuned_set(tmp_path: Path) -> None:
    """The rig family is wider than the one the tuned set was found on: the set is a start."""
    out = tmp_path / "rig"
    assert tune.main(["--controller", "ladrc", "--trials", "3", *SMALL, "--family", "rig", "--out", str(out)]) == 0
    starts = [t.user_attrs.get("start") for t in study_trials(f"journal:{out / tune.JOURNAL}", "cdam.ladrc.0")]
    assert starts == ["controller.yaml", "controller_retuned.yaml", "controller_tuned.yaml"]
    assert json.loads((out / tune.SIDECAR).read_text())["spec"]["ladrc"]["family"]["kind"] == "rig"
