"""The composite controller: the proposed law plus motor-side damping of the cable
(controllers/composite.py, Spong 1987), in the law, the loops, the supervisor and the node."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from cdam_common.errors import ConfigError
from cdam_control import kernel
from cdam_control.controllers import ParamsError, make_controller
from cdam_control.controllers.composite import CompositeParams
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.scenarios import POSE, SCENARIOS
from cdam_control.sim import simulate
from cdam_control.supervisor import Supervisor

H = 1e-3
MS = 1_000_000
LIMIT = (1.8, 1.8)
CONFIG = Path(__file__).resolve().parents[1] / "config"


def tuned() -> tuple[object, CompositeParams]:
    """controller_nominal.yaml's sets: there the composite is the proposed set plus k_v = 0.2
    (in controller_tuned.yaml each was tuned on its own)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_controller_config(CONFIG / "controller_nominal.yaml")
    return cfg.proposed, cfg.composite


def test_the_nominal_composite_is_the_nominal_proposed_plus_damping() -> None:
    proposed, composite = tuned()
    same = {k: v for k, v in asdict(composite).items() if k not in ("k_v", "motor_velocity_cutoff_hz")}
    assert same == asdict(proposed) and composite.k_v == (0.2, 0.2)


def test_every_shipped_composite_keeps_its_rotor_loop_stable() -> None:
    from cdam_control.model import PlantParams
    from cdam_control.stability import violations

    for name in ("controller.yaml", "controller_retuned.yaml", "controller_nominal.yaml", "controller_tuned.yaml"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cfg = load_controller_config(CONFIG / name)
        lines = violations("composite", cfg.composite, H, LIMIT, PlantParams.from_yaml())
        assert not [line for line in lines if "rotor" in line], (name, lines)


def test_without_damping_it_is_the_proposed_law_bit_for_bit() -> None:
    proposed, composite = tuned()
    sc = SCENARIOS["sim1"]
    ref = kernel.simulate(sc, make_controller("proposed", proposed, H, LIMIT), 3.0)
    run = kernel.simulate(sc, make_controller("composite", replace(composite, k_v=(0.0, 0.0)), H, LIMIT), 3.0)
    np.testing.assert_array_equal(run.u, ref.u)
    # and the scalar loop, which reads θ through rig.Rig, is the kernel
    scalar = simulate(sc, make_controller("composite", composite, H, LIMIT), 3.0)
    compiled = kernel.simulate(sc, make_controller("composite", composite, H, LIMIT), 3.0)
    np.testing.assert_array_equal(scalar.u, compiled.u)
    assert not np.array_equal(compiled.u, ref.u)  # the damping acts


def test_the_damping_term_is_k_v_times_the_deflection_rate() -> None:
    """Second sample after a restart (the first primes the θ difference): the two laws see the
    same LESO, so u − u_s = K_v (q̂̇ − θ̇), θ̇ the filtered difference of the rotor angle."""
    _, composite = tuned()
    kv = (0.15, 0.1)
    c = make_controller("composite", replace(composite, k_v=kv), H, LIMIT)
    s = make_controller("composite", replace(composite, k_v=(0.0, 0.0)), H, LIMIT)
    q, th0, th1 = [-1.5, 0.1], [-1.5, 0.1], [-1.49998, 0.10003]
    zero = [0.0, 0.0]
    for ctrl in (c, s):
        ctrl.reset(q)
    np.testing.assert_array_equal(c.step(q, q, zero, zero, th0), s.step(q, q, zero, zero, th0))
    dq_hat_1 = np.array(c.estimates()[0])
    u, u_s = c.step(q, q, zero, zero, th1), s.step(q, q, zero, zero, th1)
    lam = 1.0 - math.exp(-2.0 * math.pi * composite.motor_velocity_cutoff_hz * H)
    dth = dq_hat_1 + lam * ((np.array(th1) - np.array(th0)) / H - dq_hat_1)
    expected = np.array(kv) * (np.array(c.estimates()[0]) - dth)
    assert np.all(np.abs(u) < 1.8) and np.all(np.abs(expected) > 1e-4)
    np.testing.assert_allclose(u - u_s, expected, rtol=1e-12, atol=1e-15)


def test_it_damps_the_cable_on_the_nominal_plant() -> None:
    """The measured effect, as a regression: 20 s of sim1 and experiment, tuned gains."""
    proposed, composite = tuned()
    for name in ("sim1", "experiment"):
        sc = SCENARIOS[name]
        a = kernel.simulate(sc, make_controller("proposed", proposed, H, LIMIT), 20.0).metrics.rmse_deg
        b = kernel.simulate(sc, make_controller("composite", composite, H, LIMIT), 20.0).metrics.rmse_deg
        assert b[0] < a[0] and b[1] < a[1], (name, a, b)


def test_without_the_motor_angle_it_gives_zero_never_the_link_side_law() -> None:
    _, composite = tuned()
    c = make_controller("composite", composite, H, LIMIT)
    c.reset(POSE)
    u = c.step(POSE, [POSE[0] + 0.1, POSE[1]], (0.0, 0.0), (0.0, 0.0))  # no theta
    assert c.faulted and np.array_equal(u, [0.0, 0.0])
    cfg = ControllerConfig(controller="composite", gains={"composite": composite})
    logged: list[tuple[str, str]] = []
    sup = Supervisor(cfg, log=lambda kind, text: logged.append((kind, text)))
    cmd = sup.on_joint_state(1_000_000, ["joint1", "joint2"], list(POSE), 1_000_000)
    # none yet (joint_states came first): waited for, not an error
    assert cmd is not None and cmd.zero and "waiting for its first motor_states" in cmd.reason
    assert sup.counts["stale_motor_states"] == 1 and logged[-1][0] == "zero_info"
    sup.on_motor_state(2_000_000, ["joint1", "joint2"], list(POSE))
    cmd = sup.on_joint_state(2_000_000, ["joint1", "joint2"], list(POSE), 2_000_000)
    assert cmd is not None and not cmd.zero
    # θ older than state_timeout (20 ms) is no θ
    cmd = sup.on_joint_state(30_000_000, ["joint1", "joint2"], list(POSE), 30_000_000)
    assert cmd is not None and cmd.zero and sup.counts["stale_motor_states"] == 2
    assert "needs motor_states within state_timeout" in cmd.reason and logged[-1][0] == "zero"
    # a malformed motor state is refused and counted, the last good one kept
    sup.on_motor_state(31_000_000, ["joint1"], [0.0])
    sup.on_motor_state(32_000_000, ["joint1", "joint2"], [math.nan, 0.0])
    sup.on_motor_state(33_000_000, ["joint1", "joint1"], [0.0, 0.0])
    assert sup.counts["rejected_motor_states"] == 3 and sup.last_motor is not None
    assert sup.last_motor[0] == 2_000_000


def test_theta_is_carried_to_the_joint_state_stamp_with_its_velocity() -> None:
    """θ stamped before the joint state reaches the law as θ + θ̇·Δt; stamped after it, or
    without velocities in the message, as it is; a malformed velocity array is refused, naming
    it."""
    _, composite = tuned()
    sup = Supervisor(ControllerConfig(controller="composite", gains={"composite": composite}))
    J = ["joint1", "joint2"]
    sup.on_motor_state(9_000_000, J, [0.3, -0.2], [2.0, -1.0])
    np.testing.assert_allclose(sup.motor_angle(10_000_000), [0.302, -0.201], rtol=0, atol=1e-15)
    assert sup.motor_angle(8_500_000) == [0.3, -0.2]  # stamped after the joint state: as it is
    assert sup.motor_angle(9_000_000) == [0.3, -0.2]
    sup.on_motor_state(9_000_000, J[::-1], [-0.2, 0.3], [-1.0, 2.0])  # by name, not by position
    np.testing.assert_allclose(sup.motor_angle(10_000_000), [0.302, -0.201], rtol=0, atol=1e-15)
    sup.on_motor_state(9_000_000, J, [0.3, -0.2])
    assert sup.motor_angle(10_000_000) == [0.3, -0.2]
    logged: list[str] = []
    sup.log = lambda kind, text: logged.append(text)
    sup.on_motor_state(11_000_000, J, [0.3, -0.2], [1.0])
    sup.on_motor_state(12_000_000, J, [0.3, -0.2], [math.inf, 0.0])
    assert sup.counts["rejected_motor_states"] == 2 and sup.last_motor is not None
    assert sup.last_motor[0] == 9_000_000
    assert "2 names but 1 velocities" in logged[0] and "non-finite velocity" in logged[1]


@pytest.mark.parametrize("with_velocity", [True, False])
def test_a_theta_a_period_late_on_some_ticks_does_not_step_the_torque(with_velocity: bool) -> None:
    """The latest motor_states is of the joint state's period on some ticks and of the one before
    on others (the C610s and the encoders sampled apart). Carried to the joint state's stamp
    with its velocity, θ gives the torques of always-fresh θ to within what θ̈ makes of a period;
    as it is, the θ̇ difference reads each late θ as no motion and the next as two periods'."""
    _, composite = tuned()
    cfg = ControllerConfig(controller="composite", gains={"composite": replace(composite, k_v=(0.6, 0.6))})
    J = ["joint1", "joint2"]
    rng = np.random.default_rng(3)
    late = rng.random(400) < 0.5

    def motion(k: int) -> tuple[list[float], list[float]]:
        t = k * 1e-3
        w = 2 * math.pi * 2.0
        return [POSE[0] + 0.03 * math.sin(w * t), POSE[1] - 0.03 * math.sin(w * t)], [
            0.03 * w * math.cos(w * t),
            -0.03 * w * math.cos(w * t),
        ]

    def run(jitter: bool) -> np.ndarray:
        sup = Supervisor(cfg)
        out = []
        for k in range(1, 400):
            stamp = k * MS
            m = k - 1 if jitter and late[k] else k  # the motor_states of this period, or the one before
            q_m, v_m = motion(m)
            sup.on_motor_state(m * MS, J, q_m, v_m if with_velocity else ())
            cmd = sup.on_joint_state(stamp, J, motion(k)[0], stamp)
            assert cmd is not None and not cmd.zero, cmd.reason
            out.append(cmd.u.copy())
        return np.array(out)

    step = np.abs(run(True) - run(False)).max()
    if with_velocity:
        assert step < 0.02, step
    else:
        assert step > 0.1, step  # what the carrying removes


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"k_v": (-0.1, 0.2)}, r"composite\.k_v: every value must be >= 0"),
        ({"motor_velocity_cutoff_hz": 0.0}, r"composite\.motor_velocity_cutoff_hz"),
        ({"b1": (0.05, 1.2)}, r"composite\.b1: every value must be in \(0, 1\)"),
        ({"eta_min": (100.0, 1.0)}, r"composite\.eta_min must be < composite\.eta_max"),
    ],
)
def test_parameter_rules_name_the_composite_section(kwargs: dict, message: str) -> None:
    with pytest.raises(ParamsError, match=message):
        CompositeParams(**kwargs)


def test_cutoff_below_nyquist() -> None:
    with pytest.raises(ParamsError, match=r"composite\.motor_velocity_cutoff_hz must be below Nyquist"):
        make_controller("composite", CompositeParams(motor_velocity_cutoff_hz=600.0), H, LIMIT)


def test_the_node_refuses_to_start_it_without_motor_states() -> None:
    from rclpy.parameter import Parameter

    from cdam_control.controller_node import ControllerNode
    from test.rosutil import ros_session

    with ros_session() as (ctx, _), pytest.raises(ConfigError, match="nothing publishes motor_states"):
        ControllerNode(
            context=ctx,
            cli_args=["--ros-args", "--params-file", str(CONFIG / "controller_tuned.yaml")],
            parameter_overrides=[Parameter("controller", value="composite")],
        )


def test_over_can_it_reads_the_drivers_motor_states_and_tracks() -> None:
    from test.rosutil import CanLoop, ros_session

    cyc = {"start": list(POSE), "amplitude": [0.5, 0.4], "period": 2.0, "repetitions": 2, "spacing": 0.05}
    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, CONFIG / "controller_tuned.yaml", "composite", cyc)
        loop.run(3.0)
        counts = loop.ctrl.counts
        assert loop.ctrl.sup.ctrl.name == "composite" and counts["non_finite_output"] == 0
        assert counts["ticks"] > 2500 and counts["stale_motor_states"] <= 5, counts  # at most the first ticks
        q_r = np.array([m.points[0].positions for m in loop.refs])
        assert np.all(np.ptp(q_r, axis=0) > 0.3), "the reference did not run"
        assert max(loop.rmse_deg(after_s=1.0)) < 1.0
