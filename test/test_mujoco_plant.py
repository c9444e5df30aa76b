"""The MuJoCo truth plant (cdam_control/mujoco_plant.py): where it and model.py are the same
equations, where and why they are not, and the model files it refuses."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdam_control.config import ConfigError
from cdam_control.model import Plant
from cdam_control.mujoco_plant import MujocoPlant, RigGeometry, for_scenario, load_model
from cdam_control.rig import Rig, RigEffects
from cdam_control.scenarios import SCENARIOS

GEOMETRY = RigGeometry.from_yaml()
# Both exact: taut cables without slack, no dry friction (model.py's tanh and MuJoCo's
# frictionloss constraint are different laws), MuJoCo's tendon damping then equals model.py's K_d.
EXACT = replace(GEOMETRY, rotor_friction=(0.0, 0.0), cable_slack=(0.0, 0.0))
# Both plants use RK4; what is left is their step sizes' truncation error and rounding.
AGREE = 1e-7  # rad over 3 s


def excite(a: MujocoPlant, b: Plant, q0: tuple[float, float], n: int = 3000, tau: float = 0.0) -> float:
    """Largest link-angle difference over n periods of a torque multisine on both plants."""
    a.reset(q0)
    b.reset(q0)
    worst = 0.0
    for k in range(n):
        t = k * 1e-3
        u = [0.05 * math.sin(2 * math.pi * 0.7 * t), 0.03 * math.sin(2 * math.pi * 1.3 * t)]
        e = [tau * math.sin(2 * math.pi * 2.0 * t), -tau * math.cos(2 * math.pi * 3.0 * t)]
        xa, xb = a.step(u, e, 1e-3), b.step(u, e, 1e-3)
        worst = max(worst, abs(xa[0] - xb[0]), abs(xa[1] - xb[1]), abs(xa[4] - xb[4]), abs(xa[5] - xb[5]))
    return worst


def test_the_equivalent_plant_is_the_geometry() -> None:
    """The centres of mass and inertias MuJoCo computes from the shapes: by hand, bar + discs."""
    p = MujocoPlant(GEOMETRY).equivalent_params()
    (b1, b2), (w, _t) = GEOMETRY.link_mass, GEOMETRY.link_section
    assert p.m1 == pytest.approx(b1 + GEOMETRY.elbow_mass[0])
    assert p.lc1 == pytest.approx((b1 * GEOMETRY.l1 / 2 + GEOMETRY.elbow_mass[0] * GEOMETRY.l1) / p.m1)
    m2 = b2 + GEOMETRY.elbow_mass[1] + GEOMETRY.tip_mass
    assert p.m2 == pytest.approx(m2)
    lc2 = (b2 * GEOMETRY.l2 / 2 + GEOMETRY.tip_mass * GEOMETRY.l2) / m2
    assert p.lc2 == pytest.approx(lc2)
    r_disc, r_tip = 0.012, 0.008  # the shapes mujoco_plant writes
    i2 = (
        b2 * (GEOMETRY.l2**2 + w**2) / 12
        + b2 * (GEOMETRY.l2 / 2 - lc2) ** 2
        + GEOMETRY.elbow_mass[1] * (r_disc**2 / 2 + lc2**2)
        + GEOMETRY.tip_mass * (0.4 * r_tip**2 + (GEOMETRY.l2 - lc2) ** 2)
    )
    assert p.i2 == pytest.approx(i2, rel=1e-9)
    assert p.k_s == GEOMETRY.cable_stiffness and p.j_m == GEOMETRY.rotor_inertia


@pytest.mark.parametrize("q0", [(-math.pi / 2, 0.0), (-0.6, 0.6), (0.3, -1.2)])
def test_agrees_with_model_where_both_are_exact(q0: tuple[float, float]) -> None:
    mj = MujocoPlant(EXACT)
    assert excite(mj, Plant(mj.equivalent_params()), q0, tau=0.02) < AGREE


def test_a_scenario_payload_and_slack_are_added_as_model_adds_them() -> None:
    """for_scenario puts sim2's 50 g at the payload body as Scenario.plant puts it at model.py's tip."""
    mj = for_scenario(EXACT, SCENARIOS["sim2"])
    model = Plant(SCENARIOS["sim2"].plant(MujocoPlant(EXACT).equivalent_params()))
    assert excite(mj, model, (-1.2, 0.4)) < AGREE
    ex = for_scenario(replace(EXACT, cable_slack=(0.001, 0.002)), SCENARIOS["experiment"])
    band = math.radians(0.25)
    assert ex.equivalent_params().slack == pytest.approx((0.001 + band, 0.002 + band))
    with pytest.raises(ConfigError, match="no body named 'payload'"):
        MujocoPlant(_without(EXACT.mjcf(), '<body name="payload"', '<body name="load"')).add(payload=0.05)


def _without(xml: str, old: str, new: str) -> Path:
    """An MJCF file of the geometry with one edit (in a temporary directory)."""
    import tempfile

    assert old in xml
    f = Path(tempfile.mkdtemp()) / "rig.xml"
    f.write_text(xml.replace(old, new))
    return f


def test_dry_friction_sticks_where_model_creeps() -> None:
    """Where they differ, 1: a rotor torque of half the dry friction, the arm hanging. MuJoCo's
    frictionloss is a (soft) constraint: the rotor nearly sticks. model.py's tanh(θ̇/v_c) has no
    stiction: the rotor turns at v_c·artanh(1/2) less what the cable takes."""
    geometry = replace(GEOMETRY, cable_slack=(0.0, 0.0))
    mj = MujocoPlant(geometry)
    model = Plant(mj.equivalent_params())
    for p in (mj, model):
        p.reset((-math.pi / 2, 0.0))  # hanging: no gravity torque on the cables
    hold = [0.5 * geometry.rotor_friction[0], 0.0]
    for _ in range(2000):
        a, b = mj.step(hold, (0.0, 0.0), 1e-3), model.step(hold, (0.0, 0.0), 1e-3)
    assert 0.0 < a[6] < 1e-3  # rad/s
    assert b[6] > 3.0 * a[6]
    assert abs(b[4] + math.pi / 2) > 3.0 * abs(a[4] + math.pi / 2)


def test_tendon_damping_acts_inside_the_dead_band() -> None:
    """Where they differ, 2: inside the slack band model.py transmits nothing; MuJoCo's tendon
    still damps the relative motion (its damping is not part of the spring's dead band)."""
    geometry = replace(EXACT, cable_slack=(0.01, 0.01), gravity=1e-9)
    mj = MujocoPlant(geometry)
    mj.reset((0.0, 0.0), u=(0.0, 0.0))
    mj.data.qvel[mj._dof[2]] = 1.0  # rotor 1 turning inside the band
    import mujoco

    mujoco.mj_forward(mj.model, mj.data)
    on_link = mj.data.qfrc_passive[mj._dof[0]]
    assert on_link == pytest.approx(geometry.cable_damping[0] * 1.0)
    model = Plant(mj.equivalent_params())
    model.x = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    from cdam_control.model import derivative

    out = np.zeros(8)
    derivative(model.constants, np.array(model.x), 0.0, 0.0, 0.0, 0.0, out)
    assert out[2] == pytest.approx(0.0, abs=1e-6)  # no cable torque on the link: q̈₁ = 0


def test_reset_starts_at_rest_and_the_rig_runs_it() -> None:
    """reset pre-deflects the cables to carry gravity: with the gravity torque held, the arm stays."""
    mj = MujocoPlant(GEOMETRY)
    pose = (-0.6, 0.6)
    mj.reset(pose)
    hold = mj.gravity(*pose)
    rig = Rig(mj, RigEffects(), 1e-3)
    for _ in range(500):
        rig.step(hold.tolist())
    assert np.allclose(mj.x[:2], pose, atol=1e-6)
    assert np.allclose(mj.x[2:4], 0.0, atol=1e-5)


def test_base_motion_is_an_inertial_torque() -> None:
    """A base accelerating sideways swings the hanging arm; at rest it stays (equivalence principle)."""
    still, moving = MujocoPlant(EXACT), MujocoPlant(EXACT, base_acceleration=(2.0, 0.0), base_frequency=1.0)
    for p in (still, moving):
        p.reset((-math.pi / 2, 0.0))
        for _ in range(300):
            p.step((0.0, 0.0), (0.0, 0.0), 1e-3)
    assert abs(still.x[0] + math.pi / 2) < 1e-6
    assert moving.x[0] + math.pi / 2 < -1e-3  # pushed towards -x: the hanging link lags, q1 falls


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('"joint2"', '"elbow"'), "no joint named 'joint2'"),
        (('name="joint1_rotor" type="hinge"', 'name="joint1_rotor" type="slide"'), "'joint1_rotor' must be a hinge"),
        (('<fixed name="joint2_cable"', '<fixed name="spare"'), "no tendon named 'joint2_cable'"),
        (('<joint joint="joint1" coef="-1"/>', '<joint joint="joint1" coef="-2"/>'), "must couple"),
        (("</mujoco>", ""), "MuJoCo cannot load it"),
    ],
)
def test_a_model_file_it_cannot_drive_is_refused_naming_file_and_element(edit: tuple[str, str], message: str) -> None:
    f = _without(EXACT.mjcf(), *edit)
    with pytest.raises(ConfigError, match=message) as info:
        load_model(f)
    assert str(f) in str(info.value)


def test_geometry_files_are_checked(tmp_path: Path) -> None:
    import yaml

    good = GEOMETRY.as_mapping()
    for key, value, message in (
        ("l1", -0.1, "'l1' must be a positive number"),
        ("cable_stiffness", [300.0], "'cable_stiffness' must be a list of two"),
        ("payload", 1e9, "'payload' must be at most"),
        ("elbow_mass", [0.0, math.nan], "'elbow_mass'"),
    ):
        f = tmp_path / f"{key}.yaml"
        f.write_text(yaml.safe_dump({**good, key: value}))
        with pytest.raises(ConfigError, match=message):
            load_model(f)
    f = tmp_path / "extra.yaml"
    f.write_text(yaml.safe_dump({**good, "mass": 1.0}))
    with pytest.raises(ConfigError, match="unknown parameter"):
        load_model(f)
    with pytest.raises(ConfigError, match=r"an MJCF \.xml or a rig geometry \.yaml"):
        load_model(tmp_path / "rig.txt")
    with pytest.raises(ConfigError, match="cannot read"):
        load_model(tmp_path / "absent.xml")


def test_the_exported_mjcf_is_the_same_rig(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cdam_control.mujoco_plant import main

    assert main([]) == 0
    f = tmp_path / "rig.xml"
    f.write_text(capsys.readouterr().out)
    assert MujocoPlant(f).equivalent_params() == MujocoPlant().equivalent_params()


def test_cdam_sim_runs_the_mujoco_rig(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--engine mujoco: the scalar loop on the MuJoCo rig; what the scenario adds is said."""
    import json

    from cdam_control.sim import main
    from cdam_control.sim import simulate as scalar

    out = tmp_path / "o"
    args = ["--scenario", "sim2", "--controller", "ladrc", "--duration", "0.3", "--params", "controller_tuned.yaml"]
    assert main([*args, "--engine", "mujoco", "--no-plots", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "sim2: +0.05 kg on the payload body (added to rig_mujoco.yaml's own)" in err
    result = json.loads((out / "results.json").read_text())
    assert result["settings"]["engine"] == "mujoco" and result["settings"]["plant"] == "rig_mujoco.yaml"
    assert (out / "bags" / "sim2-ladrc" / "metadata.yaml").is_file()
    # the same run as simulate() on the same plant
    from cdam_control.controllers import make_controller
    from cdam_control.params import load_controller_config

    cfg = load_controller_config("controller_tuned.yaml")
    ctrl = make_controller("ladrc", cfg.params_for("ladrc"), 1e-3, cfg.torque_limit)
    run = scalar(SCENARIOS["sim2"], ctrl, 0.3, plant=for_scenario("rig_mujoco.yaml", SCENARIOS["sim2"]))
    assert result["runs"][0]["rmse_deg"] == pytest.approx(list(run.metrics.rmse_deg), rel=1e-12)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--engine", "mujoco", "--plant", "plant.yaml"], "--plant: model.py's parameters"),
        (["--model-file", "rig_mujoco.yaml"], "--model-file: the MuJoCo rig; it needs --engine mujoco"),
        (["--engine", "mujoco", "--model-file", "nowhere.xml"], "nowhere.xml: cannot read"),
    ],
)
def test_cdam_sim_refuses_a_mixed_or_missing_engine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    from cdam_control.sim import main

    assert main(["--duration", "0.05", "--out", str(tmp_path / "o"), *extra]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "o").exists()


def test_mass_matrix_and_gravity_are_the_equivalent_plants() -> None:
    """MuJoCo's own M(q) and G(q) (what the bring-up benchmark takes as the truth) against
    model.py's of the equivalent parameters, with a payload on the tip."""
    mj = MujocoPlant(replace(GEOMETRY, payload=0.04, payload_position=(GEOMETRY.l2, 0.0)))
    eq = Plant(mj.equivalent_params())
    for q in ((-0.6, 0.6), (0.2, -1.4), (-math.pi / 2, 0.0)):
        np.testing.assert_allclose(mj.mass_matrix(q[1]), eq.mass_matrix(q[1]), rtol=1e-10)
        np.testing.assert_allclose(mj.gravity(*q), eq.gravity(*q), rtol=1e-9, atol=1e-12)


def test_cdam_sim_refuses_a_model_a_later_scenario_cannot_load_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """sim2 carries 50 g on the payload body: a model without one is refused before --out exists,
    whichever place sim2 has in --scenario."""
    from cdam_control.sim import main

    xml = _without(EXACT.mjcf(), '<body name="payload"', '<body name="load"')
    args = ["--engine", "mujoco", "--model-file", str(xml), "--scenario", "sim1,sim2", "--duration", "0.05"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "no body named 'payload'" in lines[0]
    assert not (tmp_path / "o").exists()
