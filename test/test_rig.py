"""cdam_control.rig: the one model of sensing and actuation, and plant_sim_node playing a
scenario exactly as cdam-sim does."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from cdam_common.node import set_stamp
from cdam_control.config import ConfigError
from cdam_control.controllers import make_controller
from cdam_control.model import Plant, PlantParams
from cdam_control.mujoco_plant import RigGeometry, for_scenario
from cdam_control.params import load_controller_config
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.rig import (
    CURRENT_LIMIT,
    MOTOR_RESOLUTION,
    TORQUE_CONSTANT,
    Esc,
    ExternalTorque,
    Rig,
    RigEffects,
    motor_torque,
    rig_constants,
    sense,
)
from cdam_control.scenarios import SCENARIOS
from cdam_control.sim import simulate
from test.rosutil import ros_session


def test_external_torque_is_the_same_stream_in_any_blocks() -> None:
    fx = RigEffects(disturbance_amplitude=0.1, disturbance_frequency=3.0, noise_std=0.05)
    whole = ExternalTorque(fx, 1e-3, seed=7).block(2500)
    parts = ExternalTorque(fx, 1e-3, seed=7)
    pieces = np.vstack([parts.block(1), parts.block(999), parts.block(1500)])
    assert np.array_equal(whole, pieces)
    assert whole[:, 0].std() > 0.05  # both terms are there


def test_disturbance_stops_at_its_time_in_any_blocks() -> None:
    fx = RigEffects(disturbance_amplitude=0.1, disturbance_frequency=3.0, disturbance_stop=1.2)
    whole = ExternalTorque(fx, 1e-3).block(2000)
    parts = ExternalTorque(fx, 1e-3)
    assert np.array_equal(whole, np.vstack([parts.block(700), parts.block(1300)]))
    t = np.arange(2000) * 1e-3
    assert np.allclose(whole[t < 1.2, 1], 0.1 * np.sin(2 * np.pi * 3.0 * t[t < 1.2]))
    assert not whole[t >= 1.2].any()
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="disturbance_stop"):
            RigEffects(disturbance_stop=bad)


def test_motor_torque_steps_and_limits() -> None:
    assert motor_torque(0.10004, 1e-3) == pytest.approx(round(0.10004 / TORQUE_CONSTANT / 1e-3) * 1e-3 * 0.18)
    assert motor_torque(100.0) == CURRENT_LIMIT * TORQUE_CONSTANT
    assert motor_torque(-100.0, 1e-3) == -CURRENT_LIMIT * TORQUE_CONSTANT
    assert motor_torque(0.3) == pytest.approx(0.3)


def test_encoders_and_rotor_counts_round_to_the_step() -> None:
    res = math.radians(0.044)
    x = np.array([0.1234, -0.5, 0.0, 0.0, 0.2001, -0.30004, 0.0, 0.0])
    y, th = np.zeros(2), np.zeros(2)
    sense(rig_constants(RigEffects(encoder_resolution=res)), x, y, th)
    assert y.tolist() == [round(0.1234 / res) * res, round(-0.5 / res) * res]
    assert th.tolist() == [
        round(0.2001 / MOTOR_RESOLUTION) * MOTOR_RESOLUTION,
        round(-0.30004 / MOTOR_RESOLUTION) * MOTOR_RESOLUTION,
    ]
    sense(rig_constants(RigEffects()), x, y, th)
    assert y.tolist() == [0.1234, -0.5]
    assert MOTOR_RESOLUTION == pytest.approx(2 * math.pi / (8192 * 36))


def test_delay_applies_the_command_d_periods_later() -> None:
    plant = Plant(PlantParams.from_yaml())
    plant.reset((-0.6, 0.6))
    rig = Rig(plant, RigEffects(delay_samples=2), 1e-3)
    applied = [rig.step([0.1 * k, -0.1 * k]) for k in range(1, 6)]
    assert applied[0] == [0.0, 0.0] and applied[1] == [0.0, 0.0]
    assert applied[2] == pytest.approx([0.1, -0.1]) and applied[4] == pytest.approx([0.3, -0.3])


def test_esc_lag_approaches_the_target_in_milliamp_steps() -> None:
    esc = Esc(1e-3, 5e-3)
    esc.target = 2.0
    currents = [esc.step() for _ in range(50)]
    assert all(abs(c * 1000 - round(c * 1000)) < 1e-9 for c in currents)
    assert currents[0] == pytest.approx(round(2.0 * (1 - math.exp(-0.2)) * 1000) / 1000)
    assert 1.98 < currents[-1] <= 2.0 and all(b >= a for a, b in itertools.pairwise(currents))
    esc.target = 50.0
    assert esc.step() <= CURRENT_LIMIT


def test_bad_effects_are_refused() -> None:
    with pytest.raises(ConfigError, match="encoder_resolution"):
        RigEffects(encoder_resolution=-1.0)
    with pytest.raises(ConfigError, match="delay_samples"):
        RigEffects(delay_samples=-1)
    plant = Plant(PlantParams.from_yaml())
    rig = Rig(plant, RigEffects(delay_samples=1), 1e-3)
    with pytest.raises(ConfigError, match="delay_samples"):
        rig.set_effects(RigEffects(delay_samples=2))


@pytest.mark.parametrize(("scenario", "engine"), [("experiment", "model"), ("sim2", "model"), ("sim2", "mujoco")])
def test_plant_sim_node_plays_the_scenario_cdam_sim_simulates(scenario: str, engine: str) -> None:
    """Same seed, same torques in → the same joint angles out as the offline loop, bit for bit
    (on the MuJoCo rig too, with the scenario's payload added to the model file's)."""
    sc = SCENARIOS[scenario]
    cfg = load_controller_config("controller_retuned.yaml")
    ctrl = make_controller("ladrc", cfg.params_for("ladrc"), sc.h, cfg.torque_limit)
    truth = for_scenario("rig_mujoco.yaml", sc) if engine == "mujoco" else None
    run = simulate(sc, ctrl, 0.6, seed=3, plant=truth)
    with ros_session() as (ctx, executor):
        node = PlantSimNode(
            context=ctx,
            parameter_overrides=[
                Parameter("engine", value=engine),
                Parameter("scenario", value=scenario),
                Parameter("loop", value="none"),
                Parameter("publish_clock", value=True),
                Parameter("seed", value=3),
                Parameter("initial_position", value=[float(v) for v in run.q_r[0]]),
            ],
        )
        executor.add_node(node)
        assert node.measured() == pytest.approx(list(run.y[0]), abs=0)
        got = []
        for k in range(len(run.t) - 1):
            msg = JointState()
            msg.name = ["joint1", "joint2"]
            msg.effort = [float(v) for v in run.u[k]]
            set_stamp(msg.header.stamp, node.now_ns())
            node._on_torque(msg)
            node.tick()
            got.append(node.measured())
    assert np.array_equal(np.array(got), run.y[1:])
    assert np.abs(run.u).max() > 0.05  # the torques did something


def test_plant_sim_node_refuses_an_unknown_scenario() -> None:
    with ros_session() as (ctx, _), pytest.raises(ValueError, match="scenario: 'sim3'"):
        PlantSimNode(context=ctx, parameter_overrides=[Parameter("scenario", value="sim3")])


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ([Parameter("engine", value="bullet")], "engine: 'bullet' is not one of model, mujoco"),
        ([Parameter("engine", value="mujoco"), Parameter("model_file", value="nowhere.xml")], "nowhere.xml: cannot"),
        (  # an MJCF file names its own joints (a geometry .yaml takes the node's)
            [
                Parameter("engine", value="mujoco"),
                Parameter("model_file", value="RIG_XML"),
                Parameter("joints", value=["shoulder", "joint2"]),
            ],
            "rig.xml: no joint named 'shoulder'",
        ),
        (
            [Parameter("engine", value="mujoco"), Parameter("base_acceleration", value=[1.0])],
            "base_acceleration: two finite numbers",
        ),
    ],
)
def test_plant_sim_node_refuses_an_engine_it_cannot_run(
    overrides: list[Parameter], message: str, tmp_path: Path
) -> None:
    xml = tmp_path / "rig.xml"
    xml.write_text(RigGeometry.from_yaml().mjcf())
    given = [Parameter(o.name, value=str(xml)) if o.value == "RIG_XML" else o for o in overrides]
    with ros_session() as (ctx, _), pytest.raises(ValueError, match=message):
        PlantSimNode(context=ctx, parameter_overrides=[Parameter("loop", value="none"), *given])


def test_one_refusal_for_a_choice_every_node_gives() -> None:
    """A choice is a schema's (cdam_common.schema): '' among them is shown as such."""
    from cdam_control.plant_sim_node import RigSource

    assert RigSource(engine="mujoco").engine == "mujoco"
    with pytest.raises(ValueError, match=r"^scenario: 'sim3' is not one of '', sim1, sim2, "):
        RigSource(scenario="sim3")
