"""A controller the package does not ship, added as a new controller is (its module, one registry
line, optionally a params-file section: test/toy_controller.py), runs everywhere a shipped one
runs: the scalar loop, the compiled kernel and its batches, cdam-sim, cdam-tune and
controller_node."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from cdam_control import kernel, sim, tune
from cdam_control.config import ConfigError
from cdam_control.controllers import CONTROLLERS, ParamsError, make_controller
from cdam_control.model import PlantParams
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.scenarios import SCENARIOS

SMALL = ["--variants", "2", "--duration", "0.5", "--repeats", "1"]


@pytest.fixture
def toy() -> Iterator[ModuleType]:
    from test import toy_controller

    toy_controller.install()
    try:
        yield toy_controller
    finally:
        CONTROLLERS.pop("toy", None)


def test_the_toy_runs_in_the_scalar_loop_and_the_kernel_alike(toy: ModuleType) -> None:
    sc = SCENARIOS["sim1"]
    ref = sim.simulate(sc, make_controller("toy", None, sc.h, (1.8, 1.8)), 2.0, seed=1)
    run = kernel.simulate(sc, make_controller("toy", None, sc.h, (1.8, 1.8)), 2.0, seed=1)
    np.testing.assert_array_equal(run.u, ref.u)
    np.testing.assert_array_equal(run.y, ref.y)
    np.testing.assert_array_equal(run.signals, ref.signals)  # NaN where the toy has no such signal
    # a PD law with these gains tracks, loosely: a law, not zeros
    assert 0.1 < max(ref.metrics.rmse_deg) < 6.0 and np.abs(ref.u).max() > 0.1
    b = kernel.batch("toy", [toy.ToyParams()], [PlantParams.from_yaml()], [sc], (1,), duration=2.0, progress=False)
    assert (b.status == "ok").all()
    np.testing.assert_allclose(b.rmse_deg[0, 0, 0, 0], run.metrics.rmse_deg, rtol=1e-12)


def test_the_toy_in_cdam_sim_and_a_params_file(toy: ModuleType, tmp_path: Path) -> None:
    argv = ["--controller", "toy", "--scenario", "sim1", "--duration", "0.3", "--no-bags", "--no-plots"]
    assert sim.main([*argv, "--out", str(tmp_path / "s")]) == 0
    f = tmp_path / "c.yaml"
    f.write_text(
        "controller:\n  ros__parameters:\n    controller: toy\n    toy:\n      kp: [5.0, 4.0]\n      kd: [0.1, 0.1]\n"
    )
    cfg = load_controller_config(f)
    assert cfg.controller == "toy" and cfg.params_for("toy") == toy.ToyParams((5.0, 4.0), (0.1, 0.1))
    f.write_text("controller:\n  ros__parameters:\n    toy:\n      kp: [5.0, -4.0]\n      kd: [0.1, 0.1]\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: toy\.kp: every value must be > 0"):
        load_controller_config(f)


def test_the_toy_is_tuned(toy: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "t"
    assert tune.main(["--controller", "toy", "--trials", "2", *SMALL, "--out", str(out)]) == 0
    cfg = load_controller_config(out / tune.PARAMS_FILE)
    assert cfg.controller == "toy"
    kp = cfg.params_for("toy").kp
    assert all(0.5 <= k <= 50.0 for k in kp)  # a point of the toy's own space


def test_the_toy_runs_in_controller_node(toy: ModuleType) -> None:
    from test.rosutil import Loop, ros_session

    with ros_session() as (ctx, executor):
        loop = Loop(ctx, executor, "toy")
        assert list(loop.ctrl.get_parameter("toy.kp").value) == [8.0, 6.0]
        loop.run(1.5)
        assert isinstance(loop.ctrl.sup.ctrl, toy.Toy)
        efforts = np.array([m.effort for m in loop.torque])
        assert len(efforts) > 1000 and np.abs(efforts).max() > 0.05
        err = loop.errors_deg(after_s=1.0)
        assert len(err) > 100 and np.abs(err).max() < 10.0


def test_without_registration_the_toy_is_unknown() -> None:
    assert "toy" not in CONTROLLERS
    with pytest.raises(ParamsError, match="unknown controller 'toy'"):
        make_controller("toy", None, 1e-3, (1.8, 1.8))
    with pytest.raises(ParamsError, match="unknown controller section"):
        ControllerConfig(gains={"toy": object()})


def test_a_controller_without_stability_conditions_says_so(toy: ModuleType) -> None:
    from cdam_control.stability import check_stable, unstable, violations

    assert CONTROLLERS["toy"].conditions is None
    said = violations("toy", toy.ToyParams(), 1e-3, (1.8, 1.8))
    assert len(said) == 1 and "declares no stability conditions" in said[0]
    assert unstable("toy", toy.ToyParams(), 1e-3) == []  # nothing computed, so nothing refused
    check_stable("toy", toy.ToyParams(), 1e-3)
    assert all(CONTROLLERS[n].conditions is not None for n in ("proposed", "ladrc", "fntsmc", "composite"))
    with pytest.raises(ParamsError, match="unknown controller 'nope'"):
        violations("nope", None, 1e-3, (1.8, 1.8))


def installed_plugin(where: Path, value: str = "test.toy_controller:SPEC", name: str = "toy") -> Path:
    """A distribution that declares a controller entry point, as pip would install one."""
    dist = where / "cdam_toy-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: cdam-toy\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[cdam_control.controllers]\n{name} = {value}\n")
    return where


def test_an_installed_controller_is_discovered(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cdam_control import controllers

    monkeypatch.syspath_prepend(str(installed_plugin(tmp_path)))
    try:
        assert "toy" not in CONTROLLERS
        assert controllers.discover() == ["toy"]
        from test import toy_controller

        assert CONTROLLERS["toy"] is toy_controller.SPEC
        assert controllers.discover() == []  # once
    finally:
        CONTROLLERS.pop("toy", None)


@pytest.mark.parametrize(
    ("value", "name", "why"),
    [
        ("test.toy_controller:nothing_here", "toy", "not registered"),
        ("test.toy_controller:ToyParams", "toy", "not registered"),  # a class: called, not a spec
        ("test.toy_controller:SPEC", "ladrc", "a shipped controller has that name"),
    ],
)
def test_a_broken_plugin_is_skipped_with_a_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, value: str, name: str, why: str
) -> None:
    from cdam_control import controllers

    shipped = CONTROLLERS["ladrc"]
    monkeypatch.syspath_prepend(str(installed_plugin(tmp_path, value, name)))
    try:
        with pytest.warns(UserWarning, match=why):
            assert controllers.discover() == []
        assert CONTROLLERS["ladrc"] is shipped and "toy" not in CONTROLLERS
    finally:
        CONTROLLERS.pop("toy", None)


def test_cdam_sim_runs_an_installed_controller(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed_plugin(tmp_path / "site")), str(root)])}
    argv = ["--controller", "toy", "--scenario", "sim1", "--duration", "0.3", "--no-bags", "--no-plots"]
    run = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", *argv, "--out", str(tmp_path / "out")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "toy" in run.stdout
