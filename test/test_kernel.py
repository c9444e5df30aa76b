"""The compiled closed loop against the scalar reference, and the batch API."""

from __future__ import annotations

import math
import warnings
from dataclasses import fields, replace

import numpy as np
import pytest

from cdam_control import kernel
from cdam_control.controllers import CONTROLLERS, Controller, make_controller
from cdam_control.model import PlantParams
from cdam_control.params import load_controller_config
from cdam_control.scenarios import SCENARIOS
from cdam_control.sim import simulate


def configs() -> dict[str, object]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {f: load_controller_config(f) for f in ("controller.yaml", "controller_retuned.yaml")}


CFG = configs()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    CFG_TUNED = load_controller_config("controller_tuned.yaml")


@pytest.mark.slow  # 18 runs of the scalar loop, 20 s each
@pytest.mark.parametrize("params_file", list(CFG))
@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_same_run_as_the_scalar_reference(controller: str, scenario: str, params_file: str) -> None:
    """Same scenario, gains, plant and seed: the same torques over a whole 20 s run, to ≤ 1e-9 N·m
    (Table 1's proposed controller diverges chaotically, so this also checks the last bit)."""
    cfg = CFG[params_file]
    sc = SCENARIOS[scenario]

    def ctrl() -> Controller:
        return make_controller(controller, cfg.params_for(controller), sc.h, cfg.torque_limit)

    ref = simulate(sc, ctrl(), 20.0, seed=3)
    run = kernel.simulate(sc, ctrl(), 20.0, seed=3)
    assert run.u.shape == ref.u.shape == (20_000, 2)
    assert np.max(np.abs(run.u - ref.u)) <= 1e-9
    np.testing.assert_array_equal(run.y, ref.y)
    np.testing.assert_allclose(run.u_applied, ref.u_applied, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.q, ref.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.signals, ref.signals, rtol=0, atol=1e-9, equal_nan=True)
    assert run.metrics == ref.metrics


def test_batch_figures_are_those_of_the_recorded_run() -> None:
    cfg = CFG["controller_retuned.yaml"]
    sc = SCENARIOS["experiment"]
    plant = PlantParams.from_yaml()
    soft = plant.with_(k_s=(plant.k_s[0] * 0.3, plant.k_s[1] * 0.3), payload=0.1)
    seeds = (0, 1)
    b = kernel.batch("ladrc", [cfg.ladrc], [plant, soft], [sc], seeds, duration=2.0, progress=False)
    assert b.rmse_deg.shape == (1, 2, 1, 2, 2) and (b.status == "ok").all()
    for m, pl in enumerate((plant, soft)):
        for k, seed in enumerate(seeds):
            ctrl = make_controller("ladrc", cfg.ladrc, sc.h, cfg.torque_limit)
            run = kernel.simulate(sc, ctrl, 2.0, seed=seed, plant_params=pl)
            np.testing.assert_allclose(b.rmse_deg[0, m, 0, k], run.metrics.rmse_deg, rtol=1e-12)
            np.testing.assert_allclose(b.mae_deg[0, m, 0, k], run.metrics.mae_deg, rtol=1e-12)
            sat = np.mean(ctrl.torque_limit <= np.abs(run.u) + 1e-12, axis=0)
            np.testing.assert_allclose(b.saturation_share[0, m, 0, k], sat, rtol=1e-12)
            tv = np.sum(np.abs(np.diff(run.u, axis=0)), axis=0) / (sc.h * (len(run.u) - 1))
            np.testing.assert_allclose(b.torque_tv[0, m, 0, k], tv, rtol=1e-9)
    # a softer cable with a payload is a different plant: different figures
    assert not np.allclose(b.rmse_deg[0, 0], b.rmse_deg[0, 1])


def test_the_hold_figure_is_the_settled_half_of_the_hold_in_the_recorded_run() -> None:
    """RunResult.hold_deg: max|q_r − y| over the second half of a `Held` reference's hold, as the
    recorded run has it; 0 without a hold."""
    from cdam_control.trajectories import Held

    cfg = CFG_TUNED
    base = SCENARIOS["experiment"]
    plant = PlantParams.from_yaml()
    held = replace(base, reference=Held(base.reference, 1.5))
    jobs = [
        kernel.Job(c, cfg.params_for(c), sc, plant, 2, 3.0, cfg.torque_limit)
        for c in ("fntsmc", "ladrc")
        for sc in (held, base)
    ]
    res = kernel.run_jobs(jobs, workers=1, progress=False)
    assert kernel.hold_ticks(held, base.h) == 1500 and kernel.hold_ticks(base, base.h) == 0
    for job, r in zip(jobs, res, strict=True):
        run = kernel.simulate(
            job.scenario, make_controller(job.controller, job.params, base.h, cfg.torque_limit), 3.0, seed=2
        )
        if job.scenario is base:
            assert r.hold_deg == (0.0, 0.0)
            continue
        settled = np.degrees(np.abs(run.q_r - run.y)[750:1500]).max(axis=0)
        np.testing.assert_allclose(r.hold_deg, settled, rtol=1e-12)
        whole = np.degrees(np.abs(run.q_r - run.y)[:1500]).max(axis=0)
        assert np.all(settled <= whole)
    # FNTSMC's switching term keeps the start pose moving; LADRC holds it (the rule's purpose)
    assert max(res[0].hold_deg) > max(res[2].hold_deg)


def test_bad_parameter_set_fails_with_its_reason_and_the_others_finish() -> None:
    cfg = CFG["controller_retuned.yaml"]
    good = cfg.proposed
    sets = [
        good,
        {**{f.name: getattr(good, f.name) for f in fields(good)}, "c1": (0.85, 1.5)},
        {**{f.name: getattr(good, f.name) for f in fields(good)}, "a1": (math.nan, 1.0)},
        {"omgea_o": (1.0, 2.0)},
    ]
    b = kernel.batch("proposed", sets, [PlantParams.from_yaml()], [SCENARIOS["sim1"]], duration=0.5, progress=False)
    assert list(b.status[:, 0, 0, 0]) == ["ok", "failed", "failed", "failed"]
    assert "proposed.c1" in b.reason[1, 0, 0, 0] and "in (0, 1)" in b.reason[1, 0, 0, 0]
    assert "proposed.a1" in b.reason[2, 0, 0, 0]
    assert "omgea_o" in b.reason[3, 0, 0, 0]
    assert np.isfinite(b.rmse_deg[0]).all() and np.isnan(b.rmse_deg[1:]).all()


def test_a_plant_that_blows_up_is_marked_diverged_not_scored() -> None:
    cfg = CFG["controller_retuned.yaml"]
    blow = replace(SCENARIOS["sim1"], name="blow").with_effect(disturbance_amplitude=1e308)
    jobs = [
        kernel.Job("fntsmc", cfg.fntsmc, blow, PlantParams.from_yaml(), duration=1.0),
        kernel.Job("fntsmc", cfg.fntsmc, SCENARIOS["sim1"], PlantParams.from_yaml(), duration=1.0),
    ]
    seen: list[int] = []
    res = kernel.run_jobs(jobs, progress=False, on_result=lambda i, _r: seen.append(i))
    assert res[0].status == "diverged" and "non-finite" in res[0].reason and 0 < res[0].ticks < 1000
    assert math.isnan(res[0].rmse_deg[0])
    assert res[1].ok and res[1].ticks == 1000 and sorted(seen) == [0, 1]


def test_the_plant_steps_as_the_unrolled_rk4_of_its_derivative() -> None:
    """model.plant_step is RK4 of model.derivative (one copy of eqs (1)-(2) for the class, the
    compiled loop and plant_sim): checked against RK4 written here over `derivative` itself."""
    from cdam_control.model import Plant, derivative

    rng = np.random.default_rng(7)
    params = PlantParams.from_yaml().with_(slack=(0.004, 0.002), payload=0.05)
    plant = Plant(params)
    plant.reset((-0.6, 0.6))
    x = np.array(plant.x)
    n, h = plant.substeps(1e-3), 1e-3
    k = [np.empty(8) for _ in range(4)]
    for _ in range(300):
        u, e = rng.uniform(-1.8, 1.8, 2), rng.normal(0.0, 0.1, 2)
        dt = h / n
        for _ in range(n):
            derivative(plant.constants, x, u[0], u[1], e[0], e[1], k[0])
            derivative(plant.constants, x + 0.5 * dt * k[0], u[0], u[1], e[0], e[1], k[1])
            derivative(plant.constants, x + 0.5 * dt * k[1], u[0], u[1], e[0], e[1], k[2])
            derivative(plant.constants, x + dt * k[2], u[0], u[1], e[0], e[1], k[3])
            x = x + dt / 6.0 * (k[0] + 2.0 * (k[1] + k[2]) + k[3])
        np.testing.assert_allclose(plant.step(u, e, h), x, rtol=1e-12, atol=1e-12)


class _NanFeedforward:
    """A reference whose acceleration is NaN for two ticks: every law's torque is NaN there."""

    def __init__(self, base: object) -> None:
        self.base = base

    def sample(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self.base.sample(t)  # type: ignore[attr-defined]
        ddq = np.array(ddq, dtype=float, copy=True)
        tt = np.asarray(t, dtype=float)
        ddq[(tt >= 1.0) & (tt < 1.0015)] = np.nan
        return q, dq, ddq


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_a_nan_torque_gives_zero_and_a_restart_in_both_paths(controller: str) -> None:
    """The supervisor's rule, in the scalar loop and the compiled one alike: a NaN torque is
    zero on that tick and the controller restarts from the measured state at the next (the
    kernel used to zero it and carry on with the state it had)."""
    cfg = CFG["controller_retuned.yaml"]
    sc = replace(SCENARIOS["sim1"], reference=_NanFeedforward(SCENARIOS["sim1"].reference))

    def ctrl() -> Controller:
        return make_controller(controller, cfg.params_for(controller), sc.h, cfg.torque_limit)

    ref = simulate(sc, ctrl(), 2.0, seed=3)
    run = kernel.simulate(sc, ctrl(), 2.0, seed=3)
    k = round(1.0 / sc.h)
    assert np.all(ref.u[k : k + 2] == 0.0) and np.all(np.isfinite(ref.u))
    assert np.max(np.abs(run.u - ref.u)) <= 1e-9
    np.testing.assert_allclose(run.q, ref.q, rtol=0, atol=1e-9)


def test_the_laws_and_the_kernel_interpreted_are_the_compiled_ones(tmp_path) -> None:
    """The plain-Python reference of the compiled code is its own source run by the interpreter
    (NUMBA_DISABLE_JIT=1, in a process of its own): the same torques, bit for bit, for every
    registered controller over 0.2 s of the experiment scenario with the tuned sets."""
    import os
    import subprocess
    import sys

    script = tmp_path / "run.py"
    script.write_text(
        "import sys, warnings\n"
        "import numpy as np\n"
        "warnings.simplefilter('ignore')\n"
        "from cdam_control import kernel\n"
        "from cdam_control.controllers import CONTROLLERS, make_controller\n"
        "from cdam_control.params import load_controller_config\n"
        "from cdam_control.scenarios import SCENARIOS\n"
        "cfg = load_controller_config('controller_tuned.yaml')\n"
        "sc = SCENARIOS['experiment']\n"
        "np.savez(sys.argv[1], **{n: kernel.simulate(sc, make_controller(n, cfg.params_for(n), sc.h, cfg.torque_limit),"
        " 0.2, seed=2).u for n in CONTROLLERS})\n"
    )
    out = tmp_path / "interpreted.npz"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    subprocess.run([sys.executable, str(script), str(out)], env=env, check=True, timeout=600)
    interpreted = np.load(out)
    cfg = CFG_TUNED
    sc = SCENARIOS["experiment"]
    assert set(interpreted.files) == set(CONTROLLERS)
    for n in CONTROLLERS:
        u = kernel.simulate(sc, make_controller(n, cfg.params_for(n), sc.h, cfg.torque_limit), 0.2, seed=2).u
        assert np.abs(u).max() > 0.0
        np.testing.assert_array_equal(interpreted[n], u)
