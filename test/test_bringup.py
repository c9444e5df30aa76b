"""Bringing up a new rig, end to end, over the virtual CAN bus in simulated time: record an
excitation with bag_recorder_node, identify the plant from the bag, tune on what was identified,
run the tuned gains on the same rig; and the rig without joint encoders."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter

from cdam_control import identify, tune
from cdam_control.bag_recorder_node import BagRecorderNode
from cdam_control.model import PlantParams, effective_inertia
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.scenarios import POSE
from test.rosutil import CONFIG, CanLoop, ros_session

SHIPPED = CONFIG / "controller_tuned.yaml"


def drawn_plant(seed: int) -> PlantParams:
    """A rig built differently from the package's: cable stiffness and slack, inertias, motor,
    friction, payload drawn within physical ranges (heavier than cdam-tune's family)."""
    rng = np.random.default_rng(seed)
    base = PlantParams.from_yaml()
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    return base.with_(
        k_s=(base.k_s[0] * u(0.3, 2.0), base.k_s[1] * u(0.3, 2.0)),
        i1=base.i1 * u(1.5, 3.0),
        i2=base.i2 * u(1.5, 3.0),
        m2=base.m2 * u(1.2, 1.6),
        j_m=(base.j_m[0] * u(0.7, 1.3), base.j_m[1] * u(0.7, 1.3)),
        coulomb=(base.coulomb[0] * u(0.5, 2.0), base.coulomb[1] * u(0.5, 2.0)),
        payload=u(0.10, 0.15),
        slack=(math.radians(u(0.15, 0.3)), math.radians(u(0.15, 0.3))),
    )


def write_plant(p: PlantParams, path: Path) -> Path:
    path.write_text(yaml.safe_dump({k: list(v) if isinstance(v, tuple) else v for k, v in p.as_dict().items()}))
    return path


def excitation_recorder(ctx, out: Path) -> BagRecorderNode:
    """bag_recorder_node as the README's bring-up runs it: what cdam-identify reads."""
    topics = ["joint_states", "torque_command", "motor_states"]
    values = {"output_dir": str(out), "prefix": "excite", "topics": topics}
    return BagRecorderNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


CYCLOIDAL = {"start": list(POSE), "amplitude": [0.8, 0.8], "period": 2.0, "repetitions": 4, "spacing": 0.05}


def tracking(params_file: Path, plant_file: Path, seconds: float = 5.0) -> np.ndarray:
    with ros_session() as (ctx, executor):
        loop = CanLoop(ctx, executor, params_file, "ladrc", CYCLOIDAL, {"plant_file": str(plant_file)})
        loop.run(seconds)
        q_r = np.array([m.points[0].positions for m in loop.refs])
        moved = np.ptp(q_r, axis=0)
        assert np.all(moved > 0.7), f"the reference did not run: {moved}, {loop.ctrl.counts}"
        return loop.rmse_deg(after_s=1.0)


@pytest.mark.slow
def test_bring_up_a_new_rig(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = drawn_plant(1)
    rig = write_plant(truth, tmp_path / "truth.yaml")
    # 1. the excitation, recorded as on the rig: the shipped file's choice (FNTSMC) on a
    #    multisine up to 1.5 Hz
    excitation = {"reference": "multisine", "start": list(POSE), "amplitude": [0.3, 0.3], "period": 10.0}
    excitation |= {"band": [0.2, 1.5], "repetitions": 3, "lead_time": 1.0}
    with ros_session() as (ctx, executor):
        rec = excitation_recorder(ctx, tmp_path)
        executor.add_node(rec)
        loop = CanLoop(ctx, executor, SHIPPED, "fntsmc", excitation, {"plant_file": str(rig)})
        n = rec.per_topic

        def recorded() -> bool:
            steps, ticks = loop.plant.steps, loop.ctrl.counts["ticks"]
            return n["/joint_states"] >= steps and n["/motor_states"] >= steps and n["/torque_command"] >= ticks

        loop.run(24.0, settle=recorded)
        assert rec.dropped == 0
        rec.close()
        bag = rec.path
    # 2. identification from the bag
    plant_file = tmp_path / "identified.yaml"
    assert identify.main([str(bag), "--out", str(plant_file)]) == 0
    print(capsys.readouterr().out)
    got = effective_inertia(PlantParams.from_yaml(plant_file))
    want = effective_inertia(truth)
    assert got == pytest.approx(want, rel=0.10), (got, want)
    # 3. tuning on the identified plant, a small budget
    out = tmp_path / "tuned"
    argv = ["--plant", str(plant_file), "--controller", "ladrc", "--trials", "40", "--repeats", "1"]
    # (8 variants: on 4 the tuner found a set fitted to them, m_bar2 at 0.12x the identified,
    # that gave 2.3 deg on the rig)
    argv += ["--variants", "8", "--spread", "0.25", "--scenarios", "experiment", "--duration", "4", "--out", str(out)]
    assert tune.main(argv) == 0
    capsys.readouterr()
    # 4. the tuned gains on the same rig track better than the shipped ones
    shipped, tuned = tracking(SHIPPED, rig), tracking(out / "controller_tuned.yaml", rig)
    print(f"RMSE [deg] on the new rig: shipped {shipped.round(3)}, after bring-up {tuned.round(3)}")
    assert tuned.max() < shipped.max()


def test_rig_without_joint_encoders_closes_the_loop_over_can() -> None:
    """joint_states from the C610 feedback (driver_node publish_joint_states), no encoders."""
    with ros_session() as (ctx, executor):
        loop = CanLoop(
            ctx,
            executor,
            SHIPPED,
            "ladrc",
            CYCLOIDAL,
            {"encoders": False, "initial_position": list(POSE)},
            {"publish_joint_states": True, "joint_offsets": list(POSE)},
        )
        assert loop.plant.pub_js is None and loop.driver.pub_joints is not None
        loop.run(3.0)
        rmse = loop.rmse_deg(after_s=1.0)
        assert loop.ctrl.counts["ticks"] > 2900
    assert rmse.max() < 1.0, rmse


@pytest.mark.slow
def test_bring_up_the_mujoco_rig_over_can(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Steps 1 and 2 of the README on a rig the package did not write: plant_sim on the MuJoCo
    engine behind the C610 emulation over a virtual CAN bus, driver_node, excitation_node
    (levelling on, no gains anywhere) and bag_recorder_node in simulated time; then
    cdam-identify on the bag: M̄ within 10 % of what MuJoCo itself says (measured +2.2 % on
    both joints). The excitation gate, set on model.py's plants, reads joint 2's inertial torque
    at 3.1x the residual here (MuJoCo's stiction is in the residual): --force. Three averaged
    periods of 2 s (--period 2) give a non-physical fit: the long default periods are for that."""
    import os

    from cdam_control.excitation_node import ExcitationNode
    from cdam_control.mujoco_plant import MujocoPlant
    from cdam_driver.driver_node import DriverNode
    from test.rosutil import sim_time, spin_until

    hanging = [-math.pi / 2, 0.0]
    with ros_session() as (ctx, executor):
        bus = [Parameter("interface", value="virtual"), Parameter("channel", value=f"mjbringup_{os.getpid()}")]
        plant_over = {"mode": "can", "loop": "none", "publish_clock": True, "engine": "mujoco"}
        plant_over |= {"initial_position": hanging}
        plant = PlantSimNode(
            context=ctx, parameter_overrides=[*bus, *(Parameter(k, value=v) for k, v in plant_over.items())]
        )
        driver = DriverNode(context=ctx, parameter_overrides=[*bus, Parameter("loop", value="none")])
        driver.now_ns = plant.now_ns
        given = {"period": 2.0, "periods": 4, "ramp": 0.5, "levelling_periods": 12, "rest": hanging}
        given |= {"target_excursion": [0.2, 0.2]}
        exc = ExcitationNode(
            context=ctx, parameter_overrides=[*sim_time(), *(Parameter(k, value=v) for k, v in given.items())]
        )
        rec = excitation_recorder(ctx, tmp_path)
        for node in (plant, driver, exc, rec):
            executor.add_node(node)
        assert spin_until(executor, lambda: exc.count_subscribers("torque_command") >= 2, 500)
        assert spin_until(executor, lambda: exc.count_publishers("joint_states") >= 1, 500)
        n = rec.per_topic
        sent = 0
        for _ in range(40_000):
            plant.tick()
            driver.cycle()
            now = plant.now_ns()
            sent += 1
            spin_until(
                executor,
                lambda now=now, sent=sent: (
                    (exc.exit_code is not None or (driver.core.command_received or 0) >= now)
                    and n["/joint_states"] >= sent
                    and n["/motor_states"] >= sent - 1
                ),
                200,
            )
            if exc.exit_code is not None:
                break
        assert exc.exit_code == 0, exc.player.ended
        assert rec.dropped == 0
        rec.close()
        bag = rec.path
        print(exc.player.ended)
    plant_file = tmp_path / "identified.yaml"
    assert identify.main([str(bag), "--out", str(plant_file), "--force"]) == 0
    capsys.readouterr()
    got = effective_inertia(PlantParams.from_yaml(plant_file))
    want = effective_inertia(MujocoPlant().equivalent_params())
    assert got == pytest.approx(want, rel=0.10), (got, want)
