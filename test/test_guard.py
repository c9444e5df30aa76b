"""The guard (cdam_control/guard.py): its check on analytic cases, its bounds, the supervisor's
latch and reset, and a lost arm stopped alike in the scalar loop and the compiled kernel."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from cdam_control import kernel, sim
from cdam_control.controllers import ParamsError
from cdam_control.guard import GuardParams, guard_check, new_state
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.scenarios import SCENARIOS
from cdam_control.supervisor import Supervisor, build

HANGING = (-math.pi / 2, 0.0)


def check(gs: np.ndarray, q: tuple[float, float], qr: tuple[float, float], dt: float = 1e-3) -> int:
    return int(guard_check(GuardParams().constants, gs, np.array(q), qr[0], qr[1], dt))


def test_inside_every_bound_the_guard_holds() -> None:
    gs = new_state()
    for k in range(100):  # 1 rad/s on both joints, 0.1 rad behind the reference
        q = (-1.0 + 1e-3 * k, 0.5 + 1e-3 * k)
        assert check(gs, q, (q[0] + 0.1, q[1] - 0.1)) == 0
    assert gs[0] == pytest.approx(1.0, rel=1e-3) and gs[1] == pytest.approx(1.0, rel=1e-3)


@pytest.mark.parametrize(
    ("q", "qr", "code"),
    [
        ((-3.1, 0.0), (-3.1, 0.0), 2 * 1 + 0),  # joint 1 below -170°
        ((0.0, 3.1), (0.0, 3.1), 2 * 2 + 1),  # joint 2 above 170°
        ((0.0, 0.0), (0.36, 0.0), 2 * 3 + 0),  # joint 1 0.36 rad behind
        ((0.0, 0.0), (0.0, -0.36), 2 * 3 + 1),
        ((math.nan, 0.0), (0.0, 0.0), 2 * 1 + 0),  # a NaN is out of range
    ],
)
def test_each_bound_trips_with_its_code(q: tuple[float, float], qr: tuple[float, float], code: int) -> None:
    assert check(new_state(), q, qr) == code


def test_a_fast_joint_trips_the_velocity_bound_once_the_filter_sees_it() -> None:
    gs = new_state()
    codes = [check(gs, (0.0, 12e-3 * k), (0.0, 12e-3 * k)) for k in range(40)]  # 12 rad/s on joint 2
    first = codes.index(2 * 4 + 1)
    assert all(c == 0 for c in codes[:first])
    # the first check primes; after it the filter reads 12·(1 − (10/11)^k) rad/s at check k + 1
    vmax, a = GuardParams().max_velocity, 1e-3 / (0.01 + 1e-3)
    assert first == math.ceil(math.log(1.0 - vmax / 12.0) / math.log(1.0 - a))


def test_a_timer_tick_on_the_same_sample_changes_no_velocity() -> None:
    gs = new_state()
    check(gs, (0.0, 0.0), (0.0, 0.0))
    check(gs, (0.0, 1e-3), (0.0, 1e-3))
    v = gs[1]
    assert check(gs, (0.0, 1e-3), (0.0, 1e-3), dt=0.0) == 0 and gs[1] == v


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_error": 0.0},
        {"max_error": 2.0},
        {"max_velocity": math.inf},
        {"max_velocity": 0.0},
        {"lower": (0.0, 0.0), "upper": (0.0, 1.0)},
        {"lower": (math.nan, 0.0)},
        {"max_error": True},
    ],
)
def test_the_guard_can_be_narrowed_not_switched_off(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParamsError, match="guard"):
        GuardParams(**kwargs)  # type: ignore[arg-type]


def test_a_params_file_may_give_the_guard_in_part(tmp_path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("controller:\n  ros__parameters:\n    guard:\n      max_error: 0.2\n")
    cfg = load_controller_config(f)
    assert cfg.guard.max_error == 0.2 and cfg.guard.max_velocity == GuardParams().max_velocity
    f.write_text("controller:\n  ros__parameters:\n    guard:\n      max_error: 5.0\n")
    with pytest.raises(Exception, match=r"guard\.max_error"):
        load_controller_config(f)


def supervisor() -> Supervisor:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Supervisor(replace(load_controller_config("controller_tuned.yaml"), controller="ladrc"))


def test_a_trip_latches_zero_torque_until_a_deliberate_restart() -> None:
    sup = supervisor()
    ms = 1_000_000
    cmd = sup.on_joint_state(ms, ("joint1", "joint2"), HANGING, ms)
    assert cmd is not None and not cmd.zero
    # the arm is pushed 0.5 rad away from the hold: tripped, and it stays tripped back in place
    cmd = sup.on_joint_state(2 * ms, ("joint1", "joint2"), (HANGING[0] + 0.5, 0.0), 2 * ms)
    assert cmd is not None and cmd.zero and "tracking error" in cmd.reason
    for k in range(3, 10):
        cmd = sup.on_joint_state(k * ms, ("joint1", "joint2"), HANGING, k * ms)
        assert cmd is not None and cmd.zero and "guard tripped" in cmd.reason
    assert sup.counts["guard_trips"] == 1 and sup.fault.startswith("guard tripped")
    sup.restart_from_arm()
    cmd = sup.on_joint_state(20 * ms, ("joint1", "joint2"), (HANGING[0] + 0.5, 0.0), 20 * ms)
    assert cmd is not None and not cmd.zero
    assert cmd.q_r is not None and cmd.q_r[0] == pytest.approx(HANGING[0] + 0.5)  # held where the arm is


def test_after_a_zero_the_hold_is_taken_where_the_arm_is() -> None:
    """A stale gap in which the arm fell: the law restarts holding it there, not stepping back."""
    sup = supervisor()
    ms = 1_000_000
    sup.on_joint_state(ms, ("joint1", "joint2"), (-1.0, 0.0), ms)
    stale = sup.on_joint_state(2 * ms, ("joint1", "joint2"), (-1.1, 0.0), 40 * ms)  # 38 ms old
    assert stale is not None and stale.zero
    cmd = sup.on_joint_state(41 * ms, ("joint1", "joint2"), (-1.3, 0.0), 41 * ms)
    assert cmd is not None and not cmd.zero and cmd.q_r is not None and cmd.q_r[0] == pytest.approx(-1.3)


def cfg_of(path: str, controller: str, **gains: object) -> ControllerConfig:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = replace(load_controller_config(path), controller=controller)
        if gains:
            sets = dict(cfg.gains)
            sets[controller] = replace(sets[controller], **gains)
            cfg = replace(cfg, gains=sets)
        return cfg


@pytest.mark.parametrize(
    ("path", "controller", "gains"),
    [
        ("controller.yaml", "proposed", {}),  # Table 1's proposed set loses this plant's arm
        ("controller_tuned.yaml", "ladrc", {"omega_c": (2000.0, 2000.0)}),  # an unstable LADRC
    ],
)
def test_a_lost_arm_is_stopped_alike_in_the_scalar_loop_and_the_kernel(path: str, controller: str, gains) -> None:
    """Both loops trip on the same tick, send the same (zero) torques from then on, and the arm,
    let go, ends hanging."""
    cfg = cfg_of(path, controller, **gains)
    sc = SCENARIOS["experiment"]
    a = sim.simulate(sc, build(cfg), 12.0)
    b = kernel.simulate(sc, build(cfg), 12.0)
    assert a.stopped.startswith("guard tripped") and b.stopped.startswith("guard tripped")
    np.testing.assert_array_equal(a.u, b.u)
    k = int(np.argmax(np.all(a.u == 0.0, axis=1) & (np.arange(len(a.u)) > 0)))
    assert np.all(a.u[k:] == 0.0)
    assert np.abs(a.y[-1000:, 0] - HANGING[0]).max() < math.radians(5.0)
    assert np.abs(a.y[-1000:, 1] - HANGING[1]).max() < math.radians(5.0)


def test_a_stopped_job_is_reported_as_stopped_not_ok() -> None:
    cfg = cfg_of("controller.yaml", "proposed")
    job = kernel.Job(
        "proposed", cfg.params_for("proposed"), SCENARIOS["experiment"], sim.PlantParams.from_yaml(), 0, 3.0
    )
    (r,) = kernel.run_jobs([job], workers=1, progress=False)
    assert r.status == "stopped" and not r.ok and "guard tripped" in r.reason


def test_the_shipped_sets_do_not_trip_the_guard() -> None:
    for controller in ("proposed", "ladrc", "fntsmc", "composite"):
        for sc in ("sim1", "sim2", "experiment", "identify"):
            run = kernel.simulate(SCENARIOS[sc], build(cfg_of("controller_tuned.yaml", controller)), 20.0)
            assert not run.stopped, (controller, sc, run.stopped)
