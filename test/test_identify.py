"""cdam_control.identify: the excitation, the fit against a known plant, and every refusal."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdam_control import bag, identify
from cdam_control.controllers import make_controller
from cdam_control.joint_trajectory import TrajectoryError, check_motion
from cdam_control.kernel import simulate
from cdam_control.model import Plant, PlantParams, effective_inertia
from cdam_control.params import load_controller_config
from cdam_control.rig_ranges import cable_damping_ratios
from cdam_control.scenarios import SCENARIOS, Scenario
from cdam_control.sim import motor_states, write_bag
from cdam_control.trajectories import Multisine
from cdam_control.tune import draw_variants, rig_scenario

JOINTS = ["joint1", "joint2"]


def test_multisine_is_periodic_bounded_and_its_derivatives_are_exact() -> None:
    ref = Multisine(offset=(-0.6, 0.6), amplitude=(0.3, 0.2), band=(0.2, 2.0), period=10.0)
    t = np.arange(0.0, 20.0, 1e-3)
    q, dq, ddq = ref.sample(t)
    assert np.allclose(np.abs(q - (-0.6, 0.6)).max(axis=0), (0.3, 0.2), rtol=1e-3)
    assert np.allclose(q[:10000], q[10000:20000], atol=1e-12)  # periodic
    assert np.allclose(np.gradient(q, 1e-3, axis=0)[5:-5], dq[5:-5], atol=1e-4)
    assert np.allclose(np.gradient(dq, 1e-3, axis=0)[5:-5], ddq[5:-5], atol=1e-3)
    even, odd = ref.harmonics()
    assert set(even.tolist()).isdisjoint(odd.tolist())
    assert abs(np.corrcoef(q[:10000, 0], q[:10000, 1])[0, 1]) < 1e-9  # uncorrelated inputs
    with pytest.raises(ValueError, match="band"):
        Multisine(offset=(0, 0), amplitude=(0.1, 0.1), band=(0.01, 0.05), period=10.0)
    with pytest.raises(ValueError, match=r"amplitude: expected two finite numbers >= 0, got \(-0.3, 0.3\)"):
        Multisine(offset=(0, 0), amplitude=(-0.3, 0.3), band=(0.2, 2.0), period=10.0)


def test_a_faded_multisine_starts_at_rest_and_then_is_the_multisine() -> None:
    from dataclasses import replace

    ref = Multisine(offset=(-1.5708, 0.0), amplitude=(0.35, 0.35), period=10.0)
    faded = replace(ref, fade_in=10.0)
    t = np.arange(0.0, 30.0, 1e-3)
    q, dq, ddq = faded.sample(t)
    np.testing.assert_array_equal(q[0], (-1.5708, 0.0))
    assert np.all(dq[0] == 0.0) and np.all(ddq[0] == 0.0)
    assert np.abs(ref.sample(t)[1][0]).max() > 1.0  # the unfaded one starts at speed
    for a, b in zip(faded.sample(t[10000:]), ref.sample(t[10000:]), strict=True):
        np.testing.assert_array_equal(a, b)  # after the fade: the multisine itself
    assert np.allclose(np.gradient(q, 1e-3, axis=0)[5:-5], dq[5:-5], atol=1e-4)
    assert np.allclose(np.gradient(dq, 1e-3, axis=0)[5:-5], ddq[5:-5], atol=1e-3)
    assert np.all(np.abs(q - (-1.5708, 0.0)).max(axis=0) <= np.array((0.35, 0.35)) * (1 + 1e-3))
    with pytest.raises(ValueError, match="fade_in"):
        replace(ref, fade_in=-1.0)


def test_rigid_torque_is_the_plant_at_rest_and_in_motion() -> None:
    plant = Plant(PlantParams.from_yaml())
    q = np.array([[-0.6, 0.6], [0.1, -0.4]])
    zero = np.zeros_like(q)
    assert np.allclose(plant.rigid_torque(q, zero, zero), [plant.gravity(*row) for row in q])
    # with the torque it names, the arm (stiff cable) accelerates as asked
    stiff = Plant(PlantParams.from_yaml().with_(k_s=(2e5, 2e5), k_d=(5.0, 5.0), coulomb=(0.0, 0.0)))
    ddq = np.array([[3.0, -2.0]])
    u = stiff.rigid_torque(q[:1], zero[:1], ddq)[0]
    stiff.reset(q[0], u=u - np.array(stiff._j) * ddq[0])  # the cables carry what the links need
    x0 = list(stiff.x)
    stiff.step(u, (0.0, 0.0), 1e-4)
    acc = (np.array(stiff.x[2:4]) - np.array(x0[2:4])) / 1e-4
    assert np.allclose(acc, ddq[0], rtol=0.05)


def test_check_motion_refuses_range_and_torque() -> None:
    t = np.arange(3) * 0.1
    q = np.array([[0.0, 0.0], [0.5, 0.0], [1.2, 0.0]])
    torque = np.array([[0.1, 0.1], [2.5, 0.1], [0.1, 0.1]])
    with pytest.raises(TrajectoryError, match="joint 1 would go above joint_upper"):
        check_motion(t, q, torque * 0, [-1, -1], [1, 1], [1.8, 1.8])
    with pytest.raises(TrajectoryError, match=r"joint 1 would need 2.50 N m at t = 0.10 s"):
        check_motion(t, q, torque, [-2, -2], [2, 2], [1.8, 1.8])
    check_motion(t, q, torque, [-2, -2], [2, 2], [3.0, 3.0])


def _excitation_bag(
    tmp: Path, plant: PlantParams, pose: tuple[float, float], duration: float, seed: int
) -> Path | None:
    """The shipped LADRC's identify excitation on `plant`, as a bag; None where its guard stopped
    the arm (the bag would be a few seconds of run and then the arm at rest)."""
    sc = rig_scenario("identify", pose)
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), duration, seed, plant)
    if run.stopped:
        return None
    path = tmp / f"excite-{seed}"
    write_bag(run, path)
    return path


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[PlantParams, tuple[float, float], Path]]:
    """Three plants drawn like cdam-tune's family, each with a 30 s excitation bag: the first
    three of the draw whose excitation ran to its end (a run the guard stopped is
    `test_a_stopped_excitation_is_refused_for_it`'s)."""
    tmp = tmp_path_factory.mktemp("identify")
    out = []
    for i, v in enumerate(draw_variants(PlantParams.from_yaml(), 6, seed=11)):
        truth = rig_scenario("identify", v.pose).plant(v.plant)
        path = _excitation_bag(tmp, v.plant, v.pose, 30.0, i)
        if path is not None:
            out.append((truth, v.pose, path))
        if len(out) == 3:
            break
    assert len(out) == 3
    return out


def test_a_stopped_excitation_is_refused_for_it(tmp_path: Path) -> None:
    """The third plant of the draw under the LADRC set shipped before the cables were drawn by
    their damping ratio: it loses the plant 4.2 s into the excitation and the guard stops it; the
    bag (zero torque from then on) is refused for being too short a run, not fitted on the arm at
    rest."""
    v = draw_variants(PlantParams.from_yaml(), 3, seed=11)[2]
    sc = rig_scenario("identify", v.pose)
    cfg = load_controller_config("controller_tuned.yaml")
    before = replace(
        cfg.params_for("ladrc"), omega_c=(31.2696, 62.6647), omega_o=(29.7118, 352.499), m_bar=(0.0430056, 0.00105682)
    )
    run = simulate(sc, make_controller("ladrc", before, sc.h, cfg.torque_limit), 30.0, 2, v.plant)
    assert run.stopped.startswith("guard tripped at t = 4.2")
    write_bag(run, tmp_path / "stopped")
    with pytest.raises(identify.IdentifyError, match=r"the torque is zero from t = 4\.2\d s on"):
        identify.load_recording(tmp_path / "stopped", JOINTS)


def test_identifies_drawn_plants_within_the_targets(drawn: list) -> None:
    prior = PlantParams.from_yaml()
    for truth, pose, path in drawn:
        rec = identify.load_recording(path, JOINTS)
        ident = identify.fit([rec], prior)
        got, want = effective_inertia(ident.params, pose), effective_inertia(truth, pose)
        for j in range(2):
            assert got[j] == pytest.approx(want[j], rel=0.10), f"M_bar{j + 1} of {path.name}"
            assert ident.params.coulomb[j] == pytest.approx(truth.coulomb[j], rel=0.30)
            assert ident.vaf[j] >= 90.0
        est = {e.name: e for e in ident.estimates}
        assert est["k_s1"].identifiable and est["k_s1"].value == pytest.approx(truth.k_s[0], rel=0.2)
        for j, name in enumerate(("k_d1", "k_d2")):
            if est[name].identifiable:  # the closed loop's own torque drives the cable mode
                assert est[name].value == pytest.approx(truth.k_d[j], rel=0.5), name
            else:
                words = "the prior's damping ratio is written"
                assert any(f"joint {j + 1}: the cable mode" in n and words in n for n in ident.notes)
                # the prior's ratio, not its K_d: that belongs to the prior's own K_s
                assert cable_damping_ratios(ident.params)[j] == pytest.approx(cable_damping_ratios(prior)[j])
        assert sum(est[n].identifiable for n in ("k_d1", "k_d2")) >= 1


def test_cli_writes_a_plant_file_the_simulator_loads(drawn: list, tmp_path: Path, capsys) -> None:
    _, _, path = drawn[0]
    out = tmp_path / "rig.yaml"
    assert identify.main([str(path), "--out", str(out), "--format", "json", "--plot", str(tmp_path / "plots")]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report["vaf_pct"][0] >= 90 and report["estimates"]["k_d2"]["identifiable"] is False
    assert report["estimates"]["k_d2"]["source"] == "the prior's damping ratio"
    plant = PlantParams.from_yaml(out)
    # cdam-tune takes the report with the plant file it goes with, and no other
    from cdam_control import tune
    from cdam_control.cli import UsageError

    (tmp_path / "report.json").write_text(json.dumps(report))
    got = tune.Identification.from_report(tmp_path / "report.json", plant, 1.8)
    assert {n for n, _, se in got.estimates if math.isfinite(se)} >= {"g1", "g2", "k_s1", "k_s2"}
    with pytest.raises(UsageError, match="give the plant file identify wrote with this report"):
        tune.Identification.from_report(tmp_path / "report.json", PlantParams.from_yaml(), 1.8)
    assert effective_inertia(plant) == pytest.approx(report["m_bar"], rel=1e-4)
    text = out.read_text()
    assert "k_d2: not identifiable, the prior's damping ratio used (0.11 of critical)" in text and "VAF" in text
    assert "prior kept" not in text  # (it said so of values it had changed)
    assert (tmp_path / "plots" / "validation.png").stat().st_size > 0
    assert (tmp_path / "plots" / "cable_frequency_response.png").stat().st_size > 0
    # the file runs in the simulator unchanged
    from cdam_control import sim

    assert (
        sim.main(
            [
                "--scenario",
                "sim1",
                "--controller",
                "ladrc",
                "--duration",
                "0.5",
                "--plant",
                str(out),
                "--params",
                "controller_tuned.yaml",
                "--out",
                str(tmp_path / "sim"),
                "--no-bags",
                "--no-plots",
            ]
        )
        == 0
    )


def test_motor_angle_only_identifies_the_inertias_and_says_the_cable_is_not(tmp_path: Path) -> None:
    """Without joint encoders the motor angle stands for the link's: close for a stiff, taut
    cable (a soft or slack one makes the two differ, and the held-out VAF shows it)."""
    pose = (-0.6, 0.6)
    truth = PlantParams.from_yaml().with_(k_s=(600.0, 600.0), payload=0.05)
    path = _excitation_bag(tmp_path, truth, pose, 30.0, 5)
    rec = identify.load_recording(path, JOINTS, angle="motor", joint_offsets=pose)  # the rig starts at the pose
    ident = identify.fit([rec], PlantParams.from_yaml())
    assert rec.theta is None
    est = {e.name: e for e in ident.estimates}
    assert "k_s1" not in est and any("no joint encoders" in n for n in ident.notes)
    got, want = effective_inertia(ident.params, pose), effective_inertia(truth, pose)
    assert got == pytest.approx(want, rel=0.10)
    assert all(math.isfinite(v) for v in ident.vaf)  # reported; the prior cable (300, truth 600) costs joint 2


# --- refusals: one line, exit 2 --------------------------------------------------------------


def _write(path: Path, n: int, q_fn, u_fn, topics: dict[str, str] | None = None, names=JOINTS) -> Path:
    topics = topics or {"/joint_states": bag.JOINT_STATE, "/motor_states": bag.JOINT_STATE}
    with bag.BagWriter(path, topics) as w:
        for k in range(n):
            ns = 1_000_000_000 + k * 1_000_000
            q = q_fn(k * 1e-3)
            if "/joint_states" in topics:
                w.write("/joint_states", ns, bag.joint_state(ns, names, position=q))
            if "/motor_states" in topics:
                w.write("/motor_states", ns, bag.joint_state(ns, names, q, [0.0, 0.0], u_fn(k * 1e-3)))
    return path


def _refused(capsys, argv: list[str]) -> str:
    assert identify.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cdam-identify: error: ")
    return err[0]


def test_refusals(tmp_path: Path, capsys) -> None:
    moving = lambda t: [0.3 * math.sin(3 * t), 0.3 * math.cos(2 * t)]  # noqa: E731
    torque = lambda t: [0.1 * math.sin(3 * t), 0.1]  # noqa: E731
    out = str(tmp_path / "p.yaml")
    no_motor = _write(tmp_path / "a", 12000, moving, torque, {"/joint_states": bag.JOINT_STATE})
    assert "no 'motor_states' topic" in _refused(capsys, [str(no_motor), "--out", out])
    short = _write(tmp_path / "b", 3000, moving, torque)
    assert "too short: 3.0 s" in _refused(capsys, [str(short), "--out", out])
    rest = _write(tmp_path / "c", 12000, lambda t: [-0.6, 0.6], torque)
    assert "no excitation" in _refused(capsys, [str(rest), "--out", out])
    sat = _write(tmp_path / "d", 12000, moving, lambda t: [1.8, -1.8])
    assert "at the limit" in _refused(capsys, [str(sat), "--out", out])
    other = _write(tmp_path / "e", 12000, moving, torque, names=["shoulder", "elbow"])
    assert "names joints shoulder, elbow; asked for joint1, joint2" in _refused(capsys, [str(other), "--out", out])
    assert "not a rosbag2 directory" in _refused(capsys, [str(tmp_path / "none"), "--out", out])
    (tmp_path / "p.yaml").write_text("x: 1\n")
    assert "exists" in _refused(capsys, [str(short), "--out", out])
    assert "--joints" in _refused(capsys, [str(short), "--out", str(tmp_path / "q.yaml"), "--joints", "a"])
    assert not (tmp_path / "q.yaml").exists()


def test_a_run_that_does_not_excite_the_inertias_is_refused_unless_forced(tmp_path: Path, capsys) -> None:
    """A closed-loop run of one slow, small sine: gravity dominates, the held-out VAF reads
    99 %, but M_bar came out 26 % / 12 % off (written, exit 0). Now refused, no file, unless
    --force, which writes it and says so; --window 0 (VAF 100 % by construction) is refused."""
    from dataclasses import replace

    from cdam_control.trajectories import Sine

    plant = PlantParams.from_yaml()
    sc = rig_scenario("identify", (-0.6, 0.6))
    sc = replace(sc, reference=Sine(offset=(-0.6, 0.6), amplitude=(0.05, 0.05), period=(4.0, 4.0)))
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 30.0, 1, plant)
    path = tmp_path / "slow-sine"
    write_bag(run, path)
    out = tmp_path / "p.yaml"
    why = _refused(capsys, [str(path), "--out", str(out)])
    assert "does not excite the inertias" in why and "excite more" in why and not out.exists()
    assert "--window" in _refused(capsys, [str(path), "--out", str(out), "--window", "0"])
    assert "--window" in _refused(capsys, [str(path), "--out", str(out), "--window", "-1"])
    assert identify.main([str(path), "--out", str(out), "--force"]) == 0
    assert "written with --force" in out.read_text()


def _periodic_recording(n_periods: int, dt: float = 1e-3, period: float = 2.0) -> identify.Recording:
    """Two periods of levelling (half the torque), then n_periods repeating; the angle carries a
    disturbance at 1.37 Hz, which does not repeat with the 2 s period."""
    n_t = round(period / dt)
    t = np.arange((2 + n_periods) * n_t) * dt
    shape = np.column_stack([np.sin(2 * math.pi * t / period), np.cos(4 * math.pi * t / period)])
    level = np.where(t < 2 * period, 0.5, 1.0)[:, None]
    u = 0.1 * level * shape
    disturbance = 0.01 * np.sin(2 * math.pi * 1.37 * t)[:, None]
    q = 0.2 * level * shape + disturbance
    return identify.Recording(Path("rec"), dt, q, q + 0.001, u, "joint", u)


def test_the_period_average_takes_the_repeating_periods_and_averages_a_disturbance_out() -> None:
    rec = _periodic_recording(8)
    avg = identify.period_average(rec, 2.0)
    assert avg.periods == 8 and "averaged over 8 periods of 2 s from t = 4.0 s (0 held out)" in avg.note
    held = identify.period_average(rec, 2.0, validate=0.3)
    assert held.periods == 6 and held.held_out == 4000 + 6 * 2000  # the last 2 periods are held out
    n_t = 2000
    one = avg.rec.q[n_t : 2 * n_t]
    t = np.arange(n_t) * 1e-3
    clean = 0.2 * np.column_stack([np.sin(2 * math.pi * t / 2.0), np.cos(4 * math.pi * t / 2.0)])
    # 0.01 rad of disturbance before; after 8 periods what is left is bounded by |sin(πfPT)/(P sin(πfT))|
    f, big_p, big_t = 1.37, 8, 2.0
    left = 0.01 * abs(math.sin(math.pi * f * big_p * big_t) / (big_p * math.sin(math.pi * f * big_t)))
    assert np.abs(one - clean).max() <= left + 1e-9 and left < 0.002
    np.testing.assert_array_equal(avg.rec.q[:n_t], one)  # tiled: a periodic signal for the filters
    assert avg.rec.theta is not None and avg.rec.u_held is not None


def test_a_closed_loop_run_is_averaged_where_its_reference_repeats() -> None:
    """In closed loop the torque carries what the controller rejects (noise, a disturbance), so
    it never repeats; the recorded reference does, and the periods are found from it."""
    from dataclasses import replace

    rec = _periodic_recording(8)
    rng = np.random.default_rng(0)
    noisy = replace(rec, u=rec.u + rng.normal(0.0, 0.05, rec.u.shape))
    with pytest.raises(identify.IdentifyError, match="the torque does not repeat"):
        identify.period_average(noisy, 2.0)
    closed = replace(noisy, q_r=rec.q - 0.01 * np.sin(2 * math.pi * 1.37 * np.arange(len(rec.q)) * 1e-3)[:, None])
    avg = identify.period_average(closed, 2.0)
    assert avg.periods == 8 and "of the reference: a closed-loop run" in avg.note
    assert avg.rec.q_r is not None and np.std(avg.rec.u - np.vstack([avg.rec.u[:2000]] * 3)) == 0.0
    # a reference that never moves (an open-loop run written as cdam-sim writes one) is no excitation
    still = replace(rec, q_r=np.zeros_like(rec.q))
    assert "closed-loop" not in identify.period_average(still, 2.0).note
    with pytest.raises(identify.IdentifyError, match=r"the reference does not repeat with --period 1\.3 s"):
        identify.period_average(closed, 1.3)


def test_the_period_average_refuses_what_does_not_repeat(tmp_path: Path, capsys) -> None:
    rec = _periodic_recording(8)
    with pytest.raises(identify.IdentifyError, match=r"does not repeat with --period 1\.3 s"):
        identify.period_average(rec, 1.3)
    with pytest.raises(identify.IdentifyError, match="at least two whole periods"):
        identify.period_average(rec, 15.0)
    with pytest.raises(identify.IdentifyError, match="at least 3 are needed to hold one out"):
        identify.period_average(_periodic_recording(2), 2.0, validate=0.3)
    assert "--period: the excitation's period" in _refused(capsys, [str(tmp_path), "--out", "x.yaml", "--period", "-1"])


def test_the_95_percent_interval_is_students_t_on_the_errors_degrees_of_freedom() -> None:
    """Least squares (many degrees of freedom): 1.96 s.e.; a jackknife over 4 periods (3): 3.18
    s.e., where ±2 s.e. would be an 86 % interval; a non-finite error gives no interval."""
    assert identify.interval95(1.0, math.inf) == pytest.approx(1.95996, abs=1e-5)
    assert identify.interval95(2.0, 3) == pytest.approx(2.0 * 3.18245, abs=1e-4)
    assert identify.interval95(1.0, 4) == pytest.approx(2.77645, abs=1e-4)
    assert identify.interval95(math.inf, 3) == math.inf
    e = identify.Estimate("k_s1", 30.0, 0.5, "N m/rad", dof=3)
    assert e.ci95 == pytest.approx(1.591, abs=1e-3)


def test_a_model_error_widens_the_interval_not_the_standard_error() -> None:
    """The cable damping's interval takes CABLE_DAMPING_MODEL_ERROR of its value in quadrature
    with its standard error (t with the error's dof); the standard error, which cdam-tune's
    family reads, is the noise's alone, and the report says the interval holds the model."""
    share = identify.CABLE_DAMPING_MODEL_ERROR
    e = identify.Estimate("k_d1", 0.02, 0.0015, "N m s/rad", dof=4, model_error=share)
    assert e.se == 0.0015
    assert e.ci95 == pytest.approx(2.77645 * math.hypot(0.0015, share * 0.02), rel=1e-5)
    assert e.ci95 > 2.77645 * e.se
    assert identify.Estimate("k_d1", 0.02, 0.0015, "N m s/rad", dof=4).ci95 == pytest.approx(2.77645 * 0.0015, rel=1e-5)
    ident = identify.Identified(PlantParams.from_yaml(), [e], (0.01, 0.005))
    text = identify.render(ident, "text")
    assert f"with {100 * share:.0f} % for the model" in text
    assert identify.as_json(ident)["estimates"]["k_d1"]["model_error"] == share


def test_a_cable_damping_not_determined_is_the_priors_damping_ratio_on_the_cable_found() -> None:
    """The prior's K_d (plant.yaml's 0.08, about 10 % of critical on its 300 N m/rad cable) means
    nothing on another cable: the damping written where the run does not determine it keeps the
    prior's cable-mode damping ratio, with the identified stiffness and inertias."""
    from cdam_control.identify.fitting import prior_damping
    from cdam_control.rig_ranges import cable_damping, cable_mode_inertia

    prior = PlantParams.from_yaml()
    soft = prior.with_(k_s=(35.0, 300.0), j_m=(5e-4, prior.j_m[1]))
    kd = prior_damping(soft, prior)
    assert kd[1] == pytest.approx(prior.k_d[1], rel=1e-9)  # the same cable: the prior's own K_d
    assert cable_damping_ratios(soft.with_(k_d=kd)) == pytest.approx(cable_damping_ratios(prior))
    m = effective_inertia(soft)[0] - 5e-4
    zeta = cable_damping_ratios(prior)[0]
    assert kd[0] == pytest.approx(2.0 * zeta * math.sqrt(35.0 * cable_mode_inertia(5e-4, m)))
    assert kd[0] == pytest.approx(cable_damping(zeta, 35.0, 5e-4, m))
    assert kd[0] < 0.4 * prior.k_d[0]  # about 10 % of critical, where 0.08 would be over 30 %


@pytest.mark.slow
def test_the_periods_jackknife_widens_the_errors_a_disturbance_leaves(tmp_path: Path) -> None:
    """The bring-up on an independent MuJoCo rig (draw_rig(2): a soft joint-2 cable with 0.33° of
    slack, a 0.035 N m disturbance at 2.3 Hz and torque noise): fitted on the average of the periods,
    every standard error is at least the least-squares one, M̄ gets the jackknife's over the
    periods, and the output says so."""
    from cdam_control.excitation import Envelope, Levelling, Player, TorqueExcitation, Watch, play
    from cdam_control.mujoco_plant import MujocoPlant, draw_rig
    from cdam_control.rig import Rig

    hanging = (-math.pi / 2, 0.0)
    drawn = draw_rig(2)
    plant = MujocoPlant(drawn.geometry)
    plant.reset(hanging)
    exc = TorqueExcitation(hanging, (0.03, 0.015), periods=6)
    player = Player(exc, Watch(Envelope(hanging, (0.5, 0.5), 5.0)), Levelling((0.15, 0.15), (1.8, 1.8)))
    played = play(player, Rig(plant, drawn.effects, 1e-3, 1), 1e-3)
    assert played.ended[0] == 0, played.ended
    write_bag(played.as_run(), tmp_path / "b")
    rec = identify.load_recording(tmp_path / "b", ["joint1", "joint2"])
    prior = PlantParams.from_yaml().with_(l1=drawn.geometry.l1, l2=drawn.geometry.l2, payload=drawn.geometry.payload)
    plain = identify.fit([rec], prior, force=True, period=10.0, jackknife_periods=False)
    ident = identify.fit([rec], prior, force=True, period=10.0)
    assert any("jackknife over" in n for n in ident.notes), ident.notes
    assert all(math.isfinite(v) and v > 0 for v in ident.m_bar_se)
    assert not any(math.isfinite(v) for v in plain.m_bar_se)
    ls = {e.name: e.se for e in plain.estimates}
    assert all(e.se >= ls[e.name] for e in ident.estimates)
    assert any(e.se > ls[e.name] for e in ident.estimates)  # the periods vary more than least squares says
    # where a jackknife set the error, its few fits set the interval: t with P − 1 degrees of freedom
    widened = [e for e in ident.estimates if e.se > ls[e.name]]
    assert all(e.dof in (3, 4) and e.ci95 > 2.7 * e.se for e in widened), [(e.name, e.dof) for e in widened]
    assert all(d in (3, 4) for d in ident.m_bar_dof)
    report = json.loads(identify.render(ident, "json"))
    assert all(v > 0 for v in report["m_bar_ci95"])
    assert report["estimates"][widened[0].name]["ci95"] == pytest.approx(widened[0].ci95)


def _disturbed_run(
    tmp_path: Path, amplitude: float, frequency: float, plant: PlantParams | None = None, controller: str = "ladrc"
) -> tuple[Scenario, identify.Recording]:
    """The identify multisine from hanging, tracked by the shipped `controller` on the package
    plant (or `plant`) for 60 s with a periodic disturbance torque on both joints; its scenario
    and recording."""
    from dataclasses import replace

    sc = SCENARIOS["identify"]
    assert isinstance(sc.reference, Multisine)
    sc = replace(sc, reference=replace(sc.reference, offset=(-math.pi / 2, 0.0), fade_in=10.0))
    sc = sc.with_effects(replace(sc.effects, disturbance_amplitude=amplitude, disturbance_frequency=frequency))
    cfg = load_controller_config("controller_tuned.yaml")
    ctrl = make_controller(controller, cfg.params_for(controller), sc.h, cfg.torque_limit)
    run = simulate(sc, ctrl, 60.0, 0, plant)
    write_bag(run, tmp_path / "b")
    return sc, identify.load_recording(tmp_path / "b", JOINTS)


def test_a_periodic_disturbance_is_fitted_with_the_plant_and_continued_in_the_validation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The identify multisine tracked by the shipped LADRC on the package plant, with a
    periodic disturbance torque of 0.08 N m at 5.61 Hz on both joints: the period average keeps
    77 % of it (its phase turns 36° a period), which the fit finds, at its frequency, and the
    held-out simulation continues. Without the term the same bag is refused."""
    sc, rec = _disturbed_run(tmp_path, 0.08, 5.61)
    prior = PlantParams.from_yaml()
    ident = identify.fit([rec], prior, period=10.0, jackknife_periods=False)
    assert {d.joint for d in ident.disturbances} == {0, 1}
    for d in ident.disturbances:
        assert d.frequency == pytest.approx(5.61, abs=0.002)
        assert abs(abs(d.phasors[0]) - 0.08) < 0.01  # in the bag's own time: the whole amplitude
    assert any("a periodic disturbance of" in n and "5.610 Hz" in n for n in ident.notes), ident.notes
    report = identify.as_json(ident)["disturbances"]
    assert [(d["joint"], round(d["frequency_hz"], 2)) for d in report] == [(1, 5.61), (2, 5.61)]
    got, truth = effective_inertia(ident.params), effective_inertia(sc.plant(prior))
    for j in range(2):
        assert got[j] == pytest.approx(truth[j], rel=0.02)
        assert ident.vaf[j] >= 95.0
    monkeypatch.setattr(identify.disturbance, "MAX_DISTURBANCES", 0)
    with pytest.raises(identify.IdentifyError, match="does not excite the inertias"):
        identify.fit([rec], prior, period=10.0, jackknife_periods=False)


def test_a_disturbance_on_a_line_of_the_period_outside_the_excitation_is_fitted(tmp_path: Path) -> None:
    """0.07 N m at 5.6 Hz on both joints, a multiple of the 10 s period (it does not average out)
    but outside the multisine's 0.2–2 Hz: not one of the lines the reference drives, so fitted as
    a disturbance; before, every multiple of 1/period counted as the excitation's and the bag was
    refused (the inertial torque under 5x the residual)."""
    sc, rec = _disturbed_run(tmp_path, 0.07, 5.6)
    assert rec.q_r is not None
    lines = identify.excited_lines(rec.q_r[20_000:30_000])  # one period of the reference
    assert 2 in lines and 20 in lines and 56 not in lines  # 0.2 and 2 Hz driven, 5.6 Hz not
    prior = PlantParams.from_yaml()
    ident = identify.fit([rec], prior, period=10.0, jackknife_periods=False)
    assert sorted(d.joint for d in ident.disturbances) == [0, 1], ident.notes
    for d in ident.disturbances:
        assert d.frequency == pytest.approx(5.6, abs=0.002)
        assert abs(abs(d.phasors[0]) - 0.07) < 0.01
    got, truth = effective_inertia(ident.params), effective_inertia(sc.plant(prior))
    for j in range(2):
        assert got[j] == pytest.approx(truth[j], rel=0.02)
        assert ident.vaf[j] >= 95.0


def test_a_line_found_on_one_joint_is_fitted_on_the_other_where_its_raw_samples_hold_it() -> None:
    """`absolute`: a disturbance the average showed on joint 2 only is fitted on joint 1's raw
    samples too, where it explains a fifth of the residual or more; on a joint that holds only
    noise it is not added."""
    from cdam_control.identify.columns import RIGID_NAMES, absolute

    rng = np.random.default_rng(3)
    t = np.arange(0.0, 40.0, 0.01)
    n, n_p = len(t), len(RIGID_NAMES)
    f = 1.0257
    line = np.sin(2 * math.pi * f * t + 0.4)
    found = [identify.Disturbance(1, f, 0.003, 0.5, [(0, n_p)])]

    def cols(u1: np.ndarray) -> dict[str, np.ndarray]:
        u = np.column_stack([u1, 0.09 * line + 0.001 * rng.standard_normal(n)])
        return {"X1": np.zeros((n, n_p)), "X2": np.zeros((n, n_p)), "u": u, "t": t}

    both = absolute([replace(found[0], phasors={})], np.zeros(2), [cols(0.05 * line)], np.zeros(n_p))
    assert [d.joint for d in both] == [1, 0]
    assert abs(both[1].phasors[0]) == pytest.approx(0.05, rel=0.01) and both[1].share > 0.99
    assert abs(both[0].phasors[0]) == pytest.approx(0.09, rel=0.01)
    noise = absolute([replace(found[0], phasors={})], np.zeros(2), [cols(0.01 * rng.standard_normal(n))], np.zeros(n_p))
    assert [d.joint for d in noise] == [1]


@pytest.mark.slow
def test_a_rotor_inertia_the_jackknifes_do_not_determine_is_the_priors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A J₂ least squares tells from the link inertia, that the periods and blocks spread by twice
    its value (as over CAN on the hand-written arm: J₂ 2.2e-4 ± 4.3e-4): the fit is made again
    with the prior's J₂, the file says so, J₁ and the sum M̄₂ stay."""
    import cdam_control.identify.fitting as fitting

    prior = PlantParams.from_yaml()
    soft = prior.with_(k_s=(40.0, 35.0), k_d=(0.01, 0.006))  # a cable that deflects
    _, rec = _disturbed_run(tmp_path, 0.0, 1.0, soft, "fntsmc")
    # J and the link inertia are told apart here by least squares alone (J₂'s error 3 % of it),
    # whatever their correlation: the rule under test is the jackknifes'
    monkeypatch.setattr(fitting, "SPLIT_CORRELATION", 1.0)
    plain = identify.fit([rec], prior, period=10.0)
    assert {e.name: e for e in plain.estimates}["j_m2"].identifiable
    real = fitting.jackknife

    def spread(ident: identify.Identified, *args, **kwargs) -> None:
        real(ident, *args, **kwargs)
        for e in ident.estimates:
            if e.name == "j_m2" and e.identifiable:
                e.se = 2.0 * abs(e.value)

    monkeypatch.setattr(fitting, "jackknife", spread)
    ident = identify.fit([rec], prior, period=10.0)
    est = {e.name: e for e in ident.estimates}
    assert not est["j_m2"].identifiable and ident.params.j_m[1] == prior.j_m[1]
    assert est["j_m1"].identifiable and ident.params.j_m[0] == pytest.approx(plain.params.j_m[0], rel=1e-6)
    assert any("j_m2: its standard error over the periods and blocks is 200 % of it" in n for n in ident.notes)
    assert "j_m2: only the sum J + M_ii is identified" in identify.plant_yaml(ident, "")
    assert ident.m_bar[1] == pytest.approx(plain.m_bar[1], rel=0.01)


def test_non_finite_reference_samples_are_left_out_with_a_warning(tmp_path: Path, capsys) -> None:
    """A closed-loop bag in which some reference_sample messages carry NaN: they are left out
    (with a warning on stderr), and the reference the fit keys its periods on stays finite."""
    sc = rig_scenario("identify", (-0.6, 0.6))
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 12.0, 0)
    run.q_r = run.q_r.copy()
    run.q_r[1000:1010] = np.nan
    write_bag(run, tmp_path / "b")
    rec = identify.load_recording(tmp_path / "b", JOINTS)
    assert "10 of 12000 reference_sample messages are not finite and are left out" in capsys.readouterr().err
    assert rec.q_r is not None and np.all(np.isfinite(rec.q_r))
    assert np.ptp(rec.q_r[:, 0]) > 0.1  # the reference is still the run's


def _closed_loop_bag(
    path: Path, run, js_shift: tuple[int, float] = (0, 0.0), ref_ns=None, points: bool = True, reference: bool = True
) -> Path:
    """A closed-loop run as write_bag writes it, damaged: joint_states stamps from index
    js_shift[0] on moved by js_shift[1] s, the reference's stamps replaced, its points dropped,
    or (`reference` false) its topic recorded with no message on it."""
    from dataclasses import replace

    stamps = np.round(run.t * 1e9).astype(np.int64)
    js = stamps.copy()
    js[js_shift[0] :] += round(js_shift[1] * 1e9)
    ref = stamps if ref_ns is None else ref_ns
    m_pos, m_vel, m_eff = motor_states(run.motor, run.u_applied)
    topics = {k: bag.TOPICS[k] for k in ("/joint_states", "/motor_states", "/reference_sample", "/torque_command")}
    with bag.BagWriter(path, topics) as w:
        for k, ns in enumerate(stamps.tolist()):
            w.write("/joint_states", ns, bag.joint_state(int(js[k]), JOINTS, position=run.y[k]))
            w.write("/motor_states", ns, bag.joint_state(ns, JOINTS, m_pos[k], m_vel[k], m_eff[k]))
            if reference:
                r = bag.reference_sample(int(ref[k]), JOINTS, run.q_r[k], run.dq_r[k], run.ddq_r[k])
                w.write("/reference_sample", ns, r if points else replace(r, points=[]))
            w.write("/torque_command", ns, bag.joint_state(ns, JOINTS, effort=run.u[k]))
    return path


def test_a_reference_topic_recorded_with_no_message_is_an_open_loop_bag(tmp_path: Path) -> None:
    """excitation_node's run recorded with the closed loop's topic list (reference_sample among
    them, which nothing publishes): the bag holds the topic with no message, and is read as the
    open-loop run it is, keyed on its torque, not refused as a reference of fewer than two samples."""
    sc = rig_scenario("identify", (-0.6, 0.6))
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 12.0, 0)
    path = _closed_loop_bag(tmp_path / "open", run, reference=False)
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections}["/reference_sample"] == 0
    rec = identify.load_recording(path, JOINTS)
    assert rec.q_r is None
    np.testing.assert_allclose(rec.q, run.y)  # the whole run, read from its joint_states


def test_an_open_loop_bag_is_averaged_on_its_command_through_sensor_noise_and_stamp_jitter(tmp_path: Path) -> None:
    """excitation_node's run over CAN: the measured torque (motor_states' effort) carries the
    current sensor's noise, and the stamps are the loop's wake-ups, 150 ns early a tick until a
    late one catches up (a median interval of 0.99985 ms). The periods are found on the
    command as sent (torque_command), on a grid of 1 ms: a grid of the median interval would put
    a 2 s period 0.3 ms off a whole number of samples, which the high band does not forgive."""
    from cdam_control.excitation import Envelope, Player, TorqueExcitation, Watch, play
    from cdam_control.rig import Rig, RigEffects

    hanging = (-math.pi / 2, 0.0)
    prior = PlantParams.from_yaml()
    plant = Plant(prior)
    plant.reset(hanging)
    exc = TorqueExcitation(hanging, (0.05, 0.03), (0.5, 4.0), 2.0, 6, 1.0, high_torque=(0.02, 0.02))
    played = play(Player(exc, Watch(Envelope(hanging, (0.5, 0.5), 5.0))), Rig(plant, RigEffects(), 1e-3), 1e-3)
    assert played.ended[0] == 0, played.ended
    run = played.as_run()
    k = np.arange(len(run.t))
    stamps = np.round(run.t * 1e9).astype(np.int64) - 150 * (k % 1000)
    assert np.median(np.diff(stamps)) == 999_850
    m_pos, m_vel, m_eff = motor_states(run.motor, run.u_applied)
    m_eff = m_eff + np.random.default_rng(1).normal(0.0, 0.004, m_eff.shape)  # 4 mN m of sensor noise
    topics = {t: bag.TOPICS[t] for t in ("/joint_states", "/motor_states", "/reference_sample", "/torque_command")}
    path = tmp_path / "open"
    with bag.BagWriter(path, topics) as w:
        for i, ns in enumerate(stamps.tolist()):
            w.write("/joint_states", ns, bag.joint_state(ns, JOINTS, position=run.y[i]))
            w.write("/motor_states", ns, bag.joint_state(ns, JOINTS, m_pos[i], m_vel[i], m_eff[i]))
            w.write("/torque_command", ns, bag.joint_state(ns, JOINTS, effort=run.u[i]))
    rec = identify.load_recording(path, JOINTS)
    assert rec.dt == 0.001 and rec.u_command is not None
    assert np.std(rec.u - rec.u_command) > 0.002  # the fit's torque is the measured one
    avg = identify.period_average(rec, 2.0)
    assert avg.periods >= 5 and "closed-loop" not in avg.note, avg.note


def test_a_damaged_bag_is_refused_for_what_is_wrong_with_it(tmp_path: Path, capsys) -> None:
    """A clock step, a NaN burst, reference samples without a point, a reference on another
    clock or with reversed stamps: each refused naming that, not as a run that excites too little."""
    sc = rig_scenario("identify", (-0.6, 0.6))
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 12.0, 0)
    stamps = np.round(run.t * 1e9).astype(np.int64)
    good = identify.load_recording(_closed_loop_bag(tmp_path / "good", run), JOINTS)
    assert good.q_r is not None and np.ptp(good.q_r[:, 0]) > 0.1
    out = ["--out", str(tmp_path / "p.yaml")]
    back = _closed_loop_bag(tmp_path / "back", run, js_shift=(6000, -5.0))
    assert "'joint/motor states' stamps go back 5 s at message 6000" in _refused(capsys, [str(back), *out])
    no_point = _closed_loop_bag(tmp_path / "empty", run, points=False)
    assert "12000 of 12000 'reference_sample' messages carry no point" in _refused(capsys, [str(no_point), *out])
    late = _closed_loop_bag(tmp_path / "late", run, ref_ns=stamps + 3_000_000_000)
    assert "follows 'reference_sample' -3.00 s off (correlation 1.00 there" in _refused(capsys, [str(late), *out])
    reversed_ = _closed_loop_bag(tmp_path / "reversed", run, ref_ns=stamps[::-1].copy())
    assert "'reference_sample' stamps go back" in _refused(capsys, [str(reversed_), *out])
    burst = replace_y(run, slice(3000, 3050))
    msg = _refused(capsys, [str(_closed_loop_bag(tmp_path / "nan", burst)), *out])
    assert "'joint/motor states' holds 50 non-finite samples (the first at t = 3.000 s" in msg
    assert not (tmp_path / "p.yaml").exists()


def replace_y(run, cut: slice):
    """The run with its joint readings NaN over `cut`."""
    from dataclasses import replace

    y = run.y.copy()
    y[cut] = np.nan
    return replace(run, y=y)


def _cable_columns(
    tau: np.ndarray, k_s: float, offset: float, slack: float, noise: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit 2's columns (τ̂, θ̇ − q̇, θ̈, one offset, sgn τ̂), the deflection of a cable of
    stiffness `k_s` with a band of ±`slack` about `offset`, read through `noise` [rad], and the
    tension level (|τ̂|: every sample's window taut)."""
    rng = np.random.default_rng(seed)
    relv = rng.normal(0.0, 0.1, len(tau))
    ddth = rng.normal(0.0, 50.0, len(tau))
    defl = offset + slack * np.sign(tau) + tau / k_s + rng.normal(0.0, noise, len(tau))
    return np.column_stack([tau, relv, ddth, np.ones_like(tau), np.sign(tau)]), defl, np.abs(tau)


def test_the_cable_ladder_finds_the_stiffness_band_and_offset_of_a_two_sided_cable() -> None:
    tau = np.sin(np.linspace(0.0, 40.0 * math.pi, 4000)) * 0.3
    C, defl, level = _cable_columns(tau, 150.0, 0.01, math.radians(0.2), math.radians(0.002), 1)
    b, se, rungs, slack = identify.cable_ladder(C, defl, level)
    assert slack
    assert 1.0 / b[0] == pytest.approx(150.0, rel=0.02) and len(rungs) == len(identify.CABLE_LADDER)
    assert b[3] == pytest.approx(0.01, abs=1e-5) and b[4] == pytest.approx(math.radians(0.2), rel=0.02)
    assert abs(b[1]) < 5 * se[1] and abs(b[2]) < 5 * se[2]  # no damping or inertia term in the data


def test_the_cable_ladder_widens_the_error_where_low_tensions_read_soft() -> None:
    """A take-up smeared over the lower tensions, which the tension level's window did not
    catch (their deflection up to 3x the cable's): the rungs disagree, and the middle rung's
    compliance carries that spread as its standard error."""
    tau = np.sin(np.linspace(0.0, 40.0 * math.pi, 4000)) * 0.3
    C, defl, level = _cable_columns(tau, 500.0, 0.0, math.radians(0.1), math.radians(0.002), 2)
    edge = 0.5 * (identify.CABLE_LADDER[1] + identify.CABLE_LADDER[2]) * 0.3  # past the middle rung
    low = np.abs(tau) < edge
    defl[low] += 2.0 * tau[low] / 500.0 * (1.0 - np.abs(tau[low]) / edge)
    b, se, rungs, slack = identify.cable_ladder(C, defl, level)
    assert slack
    assert max(rungs) > 1.05 * min(rungs)
    assert se[0] >= (max(rungs) - min(rungs)) / 4.0  # half the farthest rung's distance, at least
    assert abs(1.0 / b[0] - 500.0) <= 2.0 * se[0] / b[0] ** 2  # the truth within two


def test_the_cable_ladder_keeps_the_offset_where_the_upper_tensions_are_one_sided() -> None:
    """A loaded pose: the tension reverses only at its low end. The upper rungs see the other
    side on fewer than RUNG_MINORITY of their samples (and fit their majority side, no band);
    the offset and band come from every taut sample, where both sides are seen (a band fitted
    on one side was an offset split at random: held-out VAF down to −1160 % on model.py
    plants)."""
    tau = 0.15 + 0.25 * np.sin(np.linspace(0.0, 40.0 * math.pi, 4000))
    top = np.percentile(np.abs(tau), 99)
    taut = np.abs(tau) >= identify.TAUT_SHARE * top
    assert np.mean(tau[taut] < 0) > 0.01
    for share in identify.CABLE_LADDER[1:]:
        assert np.mean(tau[np.abs(tau) >= share * top] < 0) < identify.RUNG_MINORITY
    C, defl, level = _cable_columns(tau, 200.0, -0.02, math.radians(0.15), math.radians(0.005), 3)
    # the few samples of the other sign read wrong (a take-up): a rung that fitted them would
    # set the band, and with it the slope, from them
    defl[tau < 0] += math.radians(0.05)
    b, _, _, slack = identify.cable_ladder(C, defl, level)
    assert slack
    assert 1.0 / b[0] == pytest.approx(200.0, rel=0.05)
    assert b[3] == pytest.approx(-0.02, abs=5e-4) and b[4] == pytest.approx(math.radians(0.15), rel=0.3)


def _rattling_cable(k_s: float, slack: float, seconds: float = 12.0) -> identify.Recording:
    """A recording of one joint whose cable rattles through its band at 25 Hz on a slow swing,
    written from the cable law with the rotor's torque balance (eq. (1)) exact: u = J θ̈ + D θ̇
    + F_c tanh(θ̇/v_c) + τ_c, τ_c = K_s(z − slack·sgn z) outside the band, 0 inside."""
    dt = 1e-3
    t = np.arange(round(seconds / dt)) * dt
    q = 0.3 * np.sin(2 * math.pi * 0.5 * t)
    # taut for most of each half-cycle, through the band in ~4 ms
    rattle = np.tanh(3.0 * np.sin(2 * math.pi * 25.0 * t)) / math.tanh(3.0)
    z = (slack + 0.3 / k_s * (1.0 + 0.5 * np.sin(2 * math.pi * 0.7 * t))) * rattle
    theta = q + z
    dth = np.gradient(theta, dt)
    tau_c = np.where(np.abs(z) > slack, k_s * (z - slack * np.sign(z)), 0.0)
    u = 6e-4 * np.gradient(dth, dt) + 5e-4 * dth + 0.03 * np.tanh(dth / 0.01) + tau_c
    return _both_joints("rattle", dt, q, theta, u)


def _both_joints(name: str, dt: float, q: np.ndarray, theta: np.ndarray, u: np.ndarray) -> identify.Recording:
    """A recording whose two joints both carry one joint's link angle, rotor angle and torque."""
    two = lambda x: np.column_stack([x, x])  # noqa: E731
    return identify.Recording(Path(name), dt, two(q), two(theta), two(u), "joint")


def test_the_cable_columns_trust_only_samples_whose_whole_window_is_taut() -> None:
    """The tension level is 0 wherever τ̂ changes sign within CABLE_HOLD, and the least |τ̂| in
    the window elsewhere; and fit 2 on the rattle finds K_s and the band, where the same
    columns filtered at fit 1's 15 Hz smear the take-up over the taut samples."""
    rec = _rattling_cable(500.0, math.radians(0.1))
    n = len(rec.q)
    C, defl, level = identify.cable_columns(rec, 0, n, 6e-4, 5e-4, 0.03, 0.01)
    sign = C[:, -1]  # (decimated by 2: CABLE_HOLD is 5 raw samples, 2.5 of these)
    flips = np.flatnonzero(np.diff(sign) != 0)
    assert len(flips) > 100  # it rattles
    for k in flips[5:50]:
        assert np.all(level[k - 1 : k + 3] == 0.0)
    assert np.all(level <= np.abs(C[:, 0]) + 1e-12)
    offs = np.ones((len(defl), 1))
    b, _, _, slack = identify.cable_ladder(np.column_stack([C[:, :3], offs, C[:, 3]]), defl, level)
    assert slack
    assert 1.0 / b[0] == pytest.approx(500.0, rel=0.05)
    assert b[4] == pytest.approx(math.radians(0.1), rel=0.05)
    C15, defl15, level15 = identify.cable_columns(rec, 0, n, 6e-4, 5e-4, 0.03, 0.01, cutoff=15.0)
    b15, _, _, _ = identify.cable_ladder(np.column_stack([C15[:, :3], offs[: len(defl15)], C15[:, 3]]), defl15, level15)
    assert abs(1.0 / b15[0] / 500.0 - 1.0) > 0.1  # (−18 %)


def test_fit_2_filters_the_dry_friction_as_it_filters_the_torque() -> None:
    """A taut cable ringing at 40 Hz on a slow swing, the rotor reversing at each ring, with a dry
    friction that steps at every reversal (u = J θ̈ + D θ̇ + F_c sgn θ̇ + τ_c exactly): fit 2
    finds K_s and the band. With the friction column left unfiltered (tanh of the filtered
    velocity: the steps the torque's low-pass smooths kept sharp) K_s came out +6 % and the
    band +10 %; the hand-written arm's sticky rotors gave +8 / +13 %."""
    dt, k_s, slack, coulomb = 1e-3, 40.0, math.radians(0.2), 0.045
    t = np.arange(round(12.0 / dt)) * dt
    q = 0.3 * np.sin(2 * math.pi * 0.5 * t)
    tension = 0.3 * np.sin(2 * math.pi * 0.35 * t + 0.4) * (1.0 + 0.5 * np.sin(2 * math.pi * 40.0 * t))
    theta = q + tension / k_s + slack * np.sign(tension)
    dth = np.gradient(theta, dt)
    assert np.sum(np.diff(np.sign(dth)) != 0) > 400  # the rotor reverses at the rings
    u = 6e-4 * np.gradient(dth, dt) + 5e-4 * dth + coulomb * np.sign(dth) + tension
    rec = _both_joints("ring", dt, q, theta, u)
    C, defl, level = identify.cable_columns(rec, 0, len(t), 6e-4, 5e-4, coulomb, 0.01)
    offs = np.ones((len(defl), 1))
    b, _, _, with_slack = identify.cable_ladder(np.column_stack([C[:, :3], offs, C[:, 3]]), defl, level)
    assert with_slack
    assert 1.0 / b[0] == pytest.approx(k_s, rel=0.01)
    assert b[-1] == pytest.approx(slack, rel=0.02)


def _rattling_rigid_arm() -> tuple[PlantParams, identify.Recording, float]:
    """The package plant as a rigid arm whose rotors rattle (1 mrad at 31.7 Hz) about a periodic
    motion (2 s), the bag starting half a second before it: its parameters, the recording (the
    rotor angle is the joint angle) and the period."""
    params = PlantParams.from_yaml()
    plant = Plant(params)
    dt, period, periods = 1e-3, 2.0, 8
    t = np.arange(round((periods + 0.25) * period / dt)) * dt - 0.25 * period
    w, wr = 2.0 * math.pi / period, 2.0 * math.pi * 31.7
    amp, rattle = np.array([0.3, 0.4]), 1e-3
    phase = np.array([0.0, 1.0])
    q_r = np.array([-0.6, 0.6]) + amp * (np.sin(w * t[:, None] + phase) + 0.3 * np.sin(3.0 * w * t[:, None]))
    q = q_r + rattle * np.sin(wr * t[:, None] + phase)
    dq = amp * w * (np.cos(w * t[:, None] + phase) + 0.9 * np.cos(3.0 * w * t[:, None]))
    dq = dq + rattle * wr * np.cos(wr * t[:, None] + phase)
    ddq = -amp * w**2 * (np.sin(w * t[:, None] + phase) + 2.7 * np.sin(3.0 * w * t[:, None]))
    ddq = ddq - rattle * wr**2 * np.sin(wr * t[:, None] + phase)
    u = plant.rigid_torque(q, dq, ddq)
    # (the reference repeats, as in a closed-loop run; the torque, with the rattle's, does not)
    return params, identify.Recording(Path("rattle"), dt, q, q.copy(), u, "joint", u, q_r), period


def test_an_average_is_fitted_on_the_average_of_the_raw_columns_not_on_the_averaged_angles() -> None:
    """A rigid arm whose rotors rattle (1 mrad at 31.7 Hz, which does not repeat with the 2 s
    period) about a periodic motion, the bag starting half a second before it: the rattle's
    velocity, ±0.2 rad/s, flips tanh(θ̇/v_c) wherever the motion is slow, so the period
    average of the dry friction is not tanh of the averaged velocity. Fitted on the average of
    the raw columns, F_c comes out within 1 % and M̄ within 0.2 % (measured: 0.1 % and 0.03 %);
    on the columns of the averaged angles they were 13-15 % and up to 2.8 % off."""
    params, rec, period = _rattling_rigid_arm()
    ident = identify.fit([rec], params, period=period, validate=0.25, force=True, jackknife_periods=False)
    est = {e.name: e.value for e in ident.estimates}
    want = effective_inertia(params, (-0.6, 0.6))
    for j in range(2):
        assert est[f"coulomb{j + 1}"] == pytest.approx(params.coulomb[j], rel=0.01)
        assert ident.m_bar[j] == pytest.approx(want[j], rel=0.002)


def test_the_blocks_jackknife_sees_a_model_error_that_repeats_with_the_period(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A torque the model lacks and that repeats with the motion (a ripple of 5 mN m in the
    measured torque, sin 7q: cogging-like) biases M̄; the jackknife over periods cannot see it,
    every period carrying the same. Leaving out stretches of the period can: the standard error
    of M̄ grows several-fold with it."""
    from dataclasses import replace

    sc = rig_scenario("identify", (-0.6, 0.6))
    ref = Multisine(offset=(-0.6, 0.6), amplitude=(0.35, 0.35), band=(0.2, 2.0), period=10.0, fade_in=10.0)
    sc = replace(sc, reference=ref)
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 60.0, 0)
    run = replace(run, u_applied=run.u_applied + 0.005 * np.sin(7.0 * run.q))
    write_bag(run, tmp_path / "ripple")
    rec = identify.load_recording(tmp_path / "ripple", JOINTS)
    both = identify.fit([rec], PlantParams.from_yaml(), period=10.0)
    assert any("and over 5 blocks" in n for n in both.notes)
    monkeypatch.setattr(identify.fitting, "JACKKNIFE_BLOCKS", 0)
    periods_only = identify.fit([rec], PlantParams.from_yaml(), period=10.0)
    assert any("only 0 of 0" in n for n in periods_only.notes)
    want = effective_inertia(sc.plant(PlantParams.from_yaml()), (-0.6, 0.6))
    for j in range(2):
        assert both.m_bar[j] == periods_only.m_bar[j]  # the same fit; only its errors differ
        assert abs(both.m_bar[j] - want[j]) > 2.0 * periods_only.m_bar_se[j]  # the bias, unseen
        assert both.m_bar_se[j] > 3.0 * periods_only.m_bar_se[j]


def test_a_cable_damping_the_model_cannot_hold_on_held_out_data_is_not_taken(drawn: list, tmp_path: Path) -> None:
    """K_d is a small term beside K_s: fit 2 puts what the model misses on it. A torque the model
    lacks (10 mN m·sin 7q in the measured torque) takes joint 1's held-out VAF below MIN_VAF; the
    damping fitted there is then not taken, the prior's damping ratio is written, and the notes say why."""
    from dataclasses import replace

    _, pose, path = drawn[0]
    prior = PlantParams.from_yaml()
    clean = identify.fit([identify.load_recording(path, JOINTS)], prior)
    assert {e.name: e for e in clean.estimates}["k_d1"].identifiable  # the run drives joint 1's mode
    # the cable damping's interval holds its model's error; the other estimates' hold none
    assert {e.name for e in clean.estimates if e.model_error} == {"k_d1", "k_d2"}
    sc = rig_scenario("identify", pose)
    cfg = load_controller_config("controller_tuned.yaml")
    plant = draw_variants(prior, 3, seed=11)[0].plant
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 30.0, 0, plant)
    write_bag(replace(run, u_applied=run.u_applied + 0.1 * np.sin(7.0 * run.q)), tmp_path / "ripple")
    ident = identify.fit([identify.load_recording(tmp_path / "ripple", JOINTS)], prior, force=True)
    est = {e.name: e for e in ident.estimates}
    assert not est["k_d1"].identifiable and "held-out VAF" in est["k_d1"].note
    assert est["k_d1"].source == identify.FROM_PRIOR_RATIO
    assert {e.name: e for e in clean.estimates}["k_d1"].source == identify.FROM_FIT_2
    assert cable_damping_ratios(ident.params)[0] == pytest.approx(cable_damping_ratios(prior)[0])
    assert any(n.startswith("joint 1: the model holds the held-out data to") for n in ident.notes)
    words = "k_d1: not identifiable, the prior's damping ratio used (0.0959 of critical)"
    assert words in identify.plant_yaml(ident, "")


@pytest.mark.slow
def test_the_hand_written_arm_levels_identifies_and_refuses_a_damping_its_periods_do_not_agree_on(
    tmp_path: Path,
) -> None:
    """bench/rigs/soft_lightly_damped.yaml (soft cables at 2-3 % of critical, sticky rotors),
    hanging, excitation_node's defaults offline: joint 2's excursion leaps with the torque
    (friction letting go), and the levelling settles below the level that overshot. Its plant
    is then identified; joint 1's cable damping, 5x the truth with a jackknife error as large as
    itself, is the prior's, and the plant file says why."""
    from cdam_control.excitation import Envelope, Levelling, Player, TorqueExcitation, Watch, hold_torque, play
    from cdam_control.mujoco_plant import MujocoPlant, RigGeometry
    from cdam_control.rig import Rig, RigEffects

    hanging = (-math.pi / 2, 0.0)
    geo = RigGeometry.from_yaml(Path(__file__).parents[1] / "bench" / "rigs" / "soft_lightly_damped.yaml")
    plant = MujocoPlant(geo)
    plant.reset(hanging)
    prior = PlantParams.from_yaml().with_(l1=geo.l1, l2=geo.l2, payload=geo.payload)
    exc = TorqueExcitation(
        hanging, (0.03, 0.015), periods=6, hold=hold_torque(prior, hanging), high_torque=(0.02, 0.02)
    )
    player = Player(exc, Watch(Envelope(hanging, (0.5, 0.5), 5.0)), Levelling((0.15, 0.15), (1.8, 1.8)))
    played = play(player, Rig(plant, RigEffects.experiment(), 1e-3, 0), 1e-3)
    assert played.ended[0] == 0 and "not levelled" not in played.ended[1], played.ended
    assert player.halved >= 1 and player.ceiling[1] < math.inf  # joint 2 overshot once, and was held below
    write_bag(played.as_run(), tmp_path / "b")
    ident = identify.fit([identify.load_recording(tmp_path / "b", JOINTS)], prior, period=10.0)
    est = {e.name: e for e in ident.estimates}
    got, truth = effective_inertia(ident.params), plant.mass_matrix(0.6)
    for j in range(2):
        assert got[j] == pytest.approx(truth[j, j] + geo.rotor_inertia[j], rel=0.10)
    assert not est["k_d1"].identifiable and "over the periods and blocks" in est["k_d1"].note
    assert est["k_d1"].source == identify.FROM_PRIOR_RATIO
    # the prior's damping ratio on this soft cable: well below the prior's own K_d (its 300 N m/rad cable's)
    assert cable_damping_ratios(ident.params)[0] == pytest.approx(cable_damping_ratios(prior)[0])
    assert ident.params.k_d[0] < 0.6 * prior.k_d[0]
    assert "its standard error over the periods and blocks is" in identify.plant_yaml(ident, "")


def test_a_plant_whose_held_out_simulation_diverges_is_refused_saying_so(
    drawn: list, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A held-out VAF that is no number means the identified plant's simulation diverged on
    every held-out window: the refusal says that, not 'VAF nan %'."""
    real = identify.cli.fit

    def diverging(*args, **kwargs):  # the fit as it is, its simulation of joint 1 diverged
        ident = real(*args, **kwargs)
        ident.vaf = (math.nan, ident.vaf[1])
        return ident

    monkeypatch.setattr(identify.cli, "fit", diverging)
    msg = _refused(capsys, [str(drawn[0][2]), "--out", str(tmp_path / "p.yaml")])
    assert "(VAF joint 1: its simulation diverges; at least 90 % is needed)" in msg
    assert not (tmp_path / "p.yaml").exists()


def test_a_bag_whose_torque_ends_in_zero_is_cut_there_and_a_run_too_short_then_is_refused() -> None:
    """What follows the last commanded torque (a stopped controller, an excitation that ended
    before the recorder did) is not the run: the recording ends at it and says so; a zero tail
    under a second is left, and a run cut below MIN_SECONDS is refused saying why."""
    from cdam_control.identify.recording import without_idle_end

    dt, n = 1e-3, 30_000
    t = np.arange(n) * dt
    u = np.column_stack([0.1 * np.sin(t), 0.05 * np.cos(t)])
    q = np.column_stack([np.sin(t), np.cos(t)])
    stopped = u.copy()
    stopped[20_000:] = 0.0
    cut = without_idle_end(identify.Recording(Path("stopped"), dt, q, q + 0.001, stopped, "joint", stopped.copy()))
    assert len(cut.q) == len(cut.u) == len(cut.u_held) == len(cut.theta) == 20_000
    assert "the torque is zero from t = 20.00 s to the end (10.0 s)" in cut.note
    short = u.copy()
    short[n - 500 :] = 0.0  # half a second: the end of a run, not a stop
    kept = without_idle_end(identify.Recording(Path("ended"), dt, q, q, short, "joint"))
    assert len(kept.q) == n and kept.note == ""
    early = u.copy()
    early[5_000:] = 0.0
    with pytest.raises(identify.IdentifyError, match=r"zero from t = 5.00 s on .*at least 10 s are needed"):
        without_idle_end(identify.Recording(Path("early"), dt, q, q, early, "joint"))


def test_a_closed_loop_bag_recorded_past_its_trajectory_is_cut_where_the_reference_stopped() -> None:
    """A recorder left running after reference_node's trajectory ended records the arm held at
    its last point: the recording ends where the reference last moved and says so; a still tail
    under a second, an open-loop bag and a reference that never moves are left; a run cut below
    MIN_SECONDS is refused saying why."""
    from cdam_control.identify.recording import without_still_reference_end

    dt, n = 1e-3, 30_000
    t = np.arange(n) * dt
    u = np.column_stack([0.1 * np.sin(t), 0.05 * np.cos(t)])
    q = np.column_stack([np.sin(t), np.cos(t)])
    held = q.copy()
    held[20_000:] = held[19_999]  # the trajectory's last point, held for 10 s
    rec = identify.Recording(Path("held"), dt, q, q + 0.001, u, "joint", u.copy(), held, u.copy())
    cut = without_still_reference_end(rec)
    assert len(cut.q) == len(cut.u) == len(cut.q_r) == len(cut.u_command) == len(cut.theta) == 20_000
    assert np.array_equal(cut.q_r, held[:20_000])
    assert "the reference stays still from t = 20.00 s to the end (10.0 s" in cut.note
    short = q.copy()
    short[n - 500 :] = short[n - 501]
    assert without_still_reference_end(identify.Recording(Path("s"), dt, q, q, u, "joint", q_r=short)).note == ""
    assert without_still_reference_end(identify.Recording(Path("open"), dt, q, q, u, "joint")).note == ""
    still = np.tile(q[0], (n, 1))
    kept = without_still_reference_end(identify.Recording(Path("hold"), dt, q, q, u, "joint", q_r=still))
    assert len(kept.q) == n and kept.note == ""
    early = q.copy()
    early[5_000:] = early[4_999]
    with pytest.raises(identify.IdentifyError, match=r"still from t = 5.00 s on .*at least 10 s are needed"):
        without_still_reference_end(identify.Recording(Path("early"), dt, q, q, u, "joint", q_r=early))


def test_a_rotor_inertia_the_run_does_not_determine_is_the_priors() -> None:
    """Fit 1's J is used (by fit 2's cable torque and the cable mode's frequency) only where it is
    told apart from the link inertia and is a positive value the run determines: a J of −5e-5
    kg m² with a standard error of 2.6e-4 (a closed-loop run over CAN on a soft-cable arm) made
    the mode 28 kHz and the cable damping not identifiable."""
    from cdam_control.identify.fitting import motor_inertias

    prior = PlantParams.from_yaml()
    beta = np.array([5.2e-4, 1e-3, 0.05, -5.4e-5, 2e-4, 0.04, 0.025, 0.0047, 0.3, 0.1])
    se = np.array([1.0e-4, 1e-4, 1e-3, 2.6e-4, 1e-5, 1e-3, 2e-3, 1e-4, 1e-3, 1e-3])
    corr = np.eye(10)
    split, j_used = motor_inertias(beta, se, corr, prior)
    assert split == [True, False]
    assert j_used == [5.2e-4, prior.j_m[1]]
    corr[0, 6] = corr[6, 0] = 0.95  # J₁ and the link inertia too alike to tell apart
    split, j_used = motor_inertias(beta, se, corr, prior)
    assert split == [False, False] and j_used == [prior.j_m[0], prior.j_m[1]]
    se[0] = 0.6 * beta[0]  # positive, but the run does not determine it
    corr[0, 6] = corr[6, 0] = 0.0
    assert motor_inertias(beta, se, corr, prior)[0] == [False, False]


def test_a_run_stopped_by_its_guard_is_cut_before_its_reference_clock_is_checked(tmp_path: Path) -> None:
    """After a guard's stop the arm hangs still while the reference goes on: over the whole bag
    the angle matches the reference best at another lag, which read as a reference on another
    clock. The run is cut at its last torque first, and the clock is checked on the run."""
    from dataclasses import replace

    from cdam_control.identify.recording import _check_reference_clock

    sc = rig_scenario("identify", (-0.6, 0.6))
    cfg = load_controller_config("controller_tuned.yaml")
    run = simulate(sc, make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit), 40.0, 0)
    stop = 12_000  # 12 s in: zero torque from there, the arm still where it was
    u, applied, y, motor = run.u.copy(), run.u_applied.copy(), run.y.copy(), run.motor.copy()
    u[stop:] = applied[stop:] = 0.0
    y[stop:], motor[stop:] = y[stop], motor[stop]
    stopped = replace(run, u=u, u_applied=applied, y=y, motor=motor)
    with pytest.raises(identify.IdentifyError, match="stamped on another clock"):
        _check_reference_clock(Path("whole"), y, run.q_r, 0.001)  # what the whole bag shows
    rec = identify.load_recording(_closed_loop_bag(tmp_path / "stopped", stopped), JOINTS)
    assert "the torque is zero from t = 12.00 s" in rec.note
    assert abs(len(rec.q) - stop) <= 1  # the torque about each instant: the mean either side


def test_an_encoders_steps_are_read_as_the_line_through_their_transitions() -> None:
    """`dequantized`: a slow ramp read in 0.044° steps comes back within a hundredth of a step
    between its first and last transitions (the staircase is off by up to half of one, 0.29 of
    a step RMS); a sine, whose turnarounds stay inside one step, closer than the staircase; a
    reading that is not a staircase (a continuous one), or never changes, is returned as it is."""
    from cdam_control.identify.signals import dequantized

    dt, step = 0.001, math.radians(0.044)
    t = np.arange(0.0, 10.0, dt)
    ramp = 0.0123 * step / dt * t + 0.3 * step  # 0.0123 steps per sample
    read = step * np.round(ramp / step)
    change = np.flatnonzero(np.diff(read)) + 1
    inside = slice(int(change[0]), int(change[-1]))
    assert np.sqrt(np.mean((read - ramp)[inside] ** 2)) > 0.25 * step
    assert np.max(np.abs(dequantized(read, dt) - ramp)[inside]) < 0.01 * step
    q = 0.3 * np.sin(2 * math.pi * 0.3 * t) + 0.05 * np.sin(2 * math.pi * 1.1 * t)
    read = step * np.round(q / step)
    staircase = float(np.sqrt(np.mean((read - q)[100:-100] ** 2)))
    assert float(np.sqrt(np.mean((dequantized(read, dt) - q)[100:-100] ** 2))) < 0.8 * staircase
    smooth = np.random.default_rng(0).normal(size=50)
    assert np.array_equal(dequantized(smooth, dt), smooth)
    still = np.full(20, 0.1)
    assert np.array_equal(dequantized(still, dt), still)


def test_a_cable_too_stiff_to_resolve_is_not_identifiable_rather_than_a_plant_refused() -> None:
    """A rotor angle a hair off the joint angle (θ − q = 1e-9 rad per N m: K_s 1e9 N m/rad, above
    what an arm of this package can be) is fitted as a cable too stiff for the run to resolve,
    with a note; it made the plant raise before."""
    from dataclasses import replace

    params, rec, period = _rattling_rigid_arm()
    assert rec.theta is not None
    rec = replace(rec, theta=rec.theta + 1e-9 * rec.u)
    ident = identify.fit([rec], params, period=period, validate=0.25, force=True, jackknife_periods=False)
    est = {e.name: e for e in ident.estimates}
    for j in range(2):
        assert not est[f"k_s{j + 1}"].identifiable and not est[f"k_d{j + 1}"].identifiable
        assert ident.params.k_s[j] == params.k_s[j]  # the prior's
        assert any(
            n.startswith(f"joint {j + 1}: the cable deflects too little for this run to resolve") for n in ident.notes
        )


def _kicked_step_1(truth: PlantParams, path: Path) -> tuple[identify.Recording, PlantParams]:
    """The README's step 1 on `truth` (model.py): the shipped FNTSMC on the multisine about the
    hanging pose with kicks of 0.25 N m, 50 s, as a bag read back; and the plant it ran."""
    from cdam_control.kicks import KickParams
    from cdam_control.sim import simulate as simulate_kicked

    hanging = (-math.pi / 2, 0.0)
    ref = Multisine(offset=hanging, amplitude=(0.35, 0.35), band=(0.2, 1.5), period=10.0, fade_in=10.0)
    sc = replace(SCENARIOS["identify"], reference=ref, slack=None)
    cfg = load_controller_config("controller_tuned.yaml")
    ctrl = make_controller("fntsmc", cfg.params_for("fntsmc"), sc.h, cfg.torque_limit)
    run = simulate_kicked(sc, ctrl, 50.0, 0, truth, kick=KickParams(torque=(0.25, 0.25)))
    assert not run.stopped
    write_bag(run, path)
    return identify.load_recording(path, JOINTS), sc.plant(truth)


@pytest.mark.slow
def test_a_stiff_cables_damping_is_taken_from_the_kicks_free_decays(tmp_path: Path) -> None:
    """model.py's plant (300 N m/rad cables: modes near 110 Hz, above what fit 2 sees): each
    joint's K_d comes from the decays, within 50 %, said so in the notes, with the degrees of
    freedom of the decays' jackknife (or of a wider one over the periods) for its interval."""
    truth = PlantParams.from_yaml()
    rec, plant = _kicked_step_1(truth, tmp_path / "b")
    ident = identify.fit([rec], truth, period=10.0)
    est = {e.name: e for e in ident.estimates}
    for j in range(2):
        kd = est[f"k_d{j + 1}"]
        assert kd.identifiable
        assert any(n.startswith(f"joint {j + 1}: the cable damping from ") and "free decays" in n for n in ident.notes)
        assert abs(kd.value - plant.k_d[j]) <= 0.5 * plant.k_d[j]
        assert kd.dof < math.inf  # a jackknife's, not least squares'
        assert kd.source == identify.FROM_DECAYS
    assert identify.as_json(ident)["estimates"]["k_d1"]["source"] == "free decays"
    assert "source" not in identify.as_json(ident)["estimates"]["k_s1"]  # one way only


@pytest.mark.slow
def test_a_soft_cables_damping_fit_2_sets_aside_is_taken_from_the_decays(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A soft joint-1 cable (40 N m/rad, ζ ≈ 3 %: fit 2 sees its 42 Hz mode) whose fit-2 damping
    the held-out VAF rule sets aside (a gate at 99.99 % here, above what the exact model holds):
    the decays of its kicks stand by, and theirs is written, not the prior's, within 15 %."""
    from cdam_control.identify import fitting

    truth = PlantParams.from_yaml().with_(k_s=(40.0, 300.0), k_d=(0.01, 0.05))
    rec, plant = _kicked_step_1(truth, tmp_path / "b")
    prior = truth.with_(k_d=(0.08, 0.08))
    plain = identify.fit([rec], prior, period=10.0)
    fit_2 = {e.name: e for e in plain.estimates}["k_d1"]
    assert fit_2.identifiable and not any(n.startswith("joint 1: the cable damping from") for n in plain.notes)
    assert fit_2.source == identify.FROM_FIT_2
    assert not any("instead of the prior's" in n for n in plain.notes)  # fit 2's is taken: nothing stood in
    monkeypatch.setattr(fitting, "MIN_VAF", 99.99)
    ident = identify.fit([rec], prior, period=10.0, force=True)
    kd = {e.name: e for e in ident.estimates}["k_d1"]
    assert any("so the cable damping fitted" in n and n.startswith("joint 1: the model holds") for n in ident.notes)
    assert any(n.startswith("joint 1: instead of the prior's, the cable damping from ") for n in ident.notes)
    assert kd.identifiable and kd.dof == fitting.JACKKNIFE_BLOCKS - 1.0 and kd.source == identify.FROM_DECAYS
    assert kd.model_error == fitting.CABLE_DAMPING_MODEL_ERROR  # the decays' standing in keeps it
    assert ident.params.k_d[0] == kd.value and abs(kd.value - plant.k_d[0]) <= 0.15 * plant.k_d[0]
