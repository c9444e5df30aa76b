"""Plant of eqs (1)–(2): energy conservation, equilibrium, parameters from YAML."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cdam_control.config import ConfigError
from cdam_control.model import Plant, PlantParams


@pytest.fixture
def params() -> PlantParams:
    return PlantParams.from_yaml()


def test_default_file_matches_the_paper_totals(params: PlantParams) -> None:
    assert params.l1 + params.l2 == pytest.approx(0.515)  # fully extended, section 2.1
    assert params.m1 + params.m2 == pytest.approx(0.221)  # moving mass, section 2.1


@pytest.mark.parametrize("slack", [0.0, 0.004])
def test_energy_is_conserved_without_damping_or_input(params: PlantParams, slack: float) -> None:
    p = params.with_(k_d=(0.0, 0.0), d_m=(0.0, 0.0), coulomb=(0.0, 0.0), slack=(slack, slack), payload=0.05)
    plant = Plant(p)
    plant.reset([0.3, -0.4])
    plant.x[2], plant.x[3], plant.x[6] = 2.0, -1.0, 3.0  # swinging, cables stretched
    e0 = plant.energy(plant.x)
    energies = []
    for _ in range(3000):
        plant.step([0.0, 0.0], [0.0, 0.0], 1e-3)
        energies.append(plant.energy(plant.x))
    drift = np.max(np.abs(np.array(energies) - e0))
    # RK4 at omega*h_sub <= 0.2: tiny; the slack's kink costs a little more.
    assert drift < (1e-4 if slack == 0 else 2e-3) * abs(e0)


def test_energy_decays_with_damping(params: PlantParams) -> None:
    plant = Plant(params.with_(coulomb=(0.0, 0.0)))
    plant.reset([0.0, 0.0])
    plant.x[2] = 2.0
    e0 = plant.energy(plant.x)
    for _ in range(2000):
        plant.step([0.0, 0.0])
    assert plant.energy(plant.x) < e0


@pytest.mark.parametrize("q", [(0.0, 0.0), (-0.6, 0.6), (0.9, -1.2)])
def test_holds_gravity_equilibrium(params: PlantParams, q: tuple[float, float]) -> None:
    plant = Plant(params.with_(slack=(0.003, 0.003), payload=0.05))
    plant.reset(q)
    u = plant.gravity(*q)
    for _ in range(1000):
        plant.step(u)
    np.testing.assert_allclose(plant.x[:2], q, atol=1e-9)
    np.testing.assert_allclose(plant.x[2:4], [0, 0], atol=1e-8)


def test_falls_without_torque(params: PlantParams) -> None:
    plant = Plant(params)
    plant.reset([0.0, 0.0], u=[0.0, 0.0])
    for _ in range(200):
        plant.step([0.0, 0.0])
    assert plant.x[0] < -0.05  # horizontal arm drops under gravity


def test_mass_matrix_is_symmetric_positive_definite(params: PlantParams) -> None:
    plant = Plant(params.with_(payload=0.05))
    for q2 in np.linspace(-math.pi, math.pi, 13):
        m = plant.mass_matrix(q2)
        assert m[0, 1] == m[1, 0]
        assert np.all(np.linalg.eigvalsh(m) > 0)


def test_substeps_resolve_the_cable_mode(params: PlantParams) -> None:
    plant = Plant(params)
    n = plant.substeps(1e-3)
    assert plant.flex_frequency() * 1e-3 / n <= 0.2


def test_payload_moves_link2_centre_of_mass(params: PlantParams) -> None:
    m, lc, _ = params.with_(payload=0.05).link2()
    assert m == pytest.approx(params.m2 + 0.05)
    assert params.lc2 < lc < params.l2


def test_bad_files_are_refused(tmp_path: Path) -> None:
    good = PlantParams.from_yaml().as_dict()
    cases = {
        "missing": ({k: v for k, v in good.items() if k != "k_s"}, "missing plant parameter\\(s\\) k_s"),
        "unknown": ({**good, "stiffness": 3}, "unknown plant parameter\\(s\\) stiffness"),
        "negative": ({**good, "m1": -1.0}, "'m1' must be a positive number"),
        "short": ({**good, "k_s": [1.0]}, "'k_s' must be a list of two numbers"),
        "text": ({**good, "j_m": ["a", "b"]}, "'j_m' must be a list of two numbers"),
    }
    import yaml

    for name, (data, message) in cases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump({k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}))
        with pytest.raises(ConfigError, match=message):
            PlantParams.from_yaml(path)
    bad = tmp_path / "malformed.yaml"
    bad.write_text("m1: [1, 2\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        PlantParams.from_yaml(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        PlantParams.from_yaml(tmp_path / "nope" / "plant.yaml")
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        PlantParams.from_yaml(lst)
