"""The arm never runs away, one commander at a time, and no lifecycle request crashes a node:
the guard over the virtual CAN bus, lifecycle ids, second publishers, stamps ahead of the clock,
and excitation_node's stamp rules."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from lifecycle_msgs.msg import Transition
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from cdam_common.node import SENSOR_QOS, set_stamp
from cdam_control.controller_node import ControllerNode
from cdam_control.excitation_node import ExcitationNode
from test.rosutil import RETUNED, CanLoop, Lifecycle, Probe, process_domain, ros_session, sim_time, spin_until
from test.test_driver import MS, Rig

CONFIG = Path(__file__).resolve().parents[1] / "config"
HANGING = [-math.pi / 2, 0.0]


def joint_state(stamp: int, q: list[float]) -> JointState:
    m = JointState()
    set_stamp(m.header.stamp, stamp)
    m.name = ["joint1", "joint2"]
    m.position = q
    return m


def test_a_reversed_motor_trips_the_guard_and_the_arm_ends_hanging() -> None:
    """`driver:direction:=[-1, 1]`: joint 1's torque pushes it away from its reference. The
    guard stops it within max_error and latches zero; the arm, let go, swings back towards
    hanging, its swing dying out; zero current is what the driver sends at the end. A reset
    clears the guard."""
    ref = {"start": HANGING, "amplitude": [0.1, 0.1], "period": 2.0, "repetitions": 2, "spacing": 0.05}
    with ros_session() as (ctx, executor):
        loop = CanLoop(
            ctx,
            executor,
            CONFIG / "controller_tuned.yaml",
            "ladrc",
            ref,
            plant={"initial_position": HANGING},
            driver={"direction": [-1, 1]},
        )
        loop.run(8.0)
        sup = loop.ctrl.sup
        assert sup.tripped.startswith("guard tripped: joint 1") and sup.counts["guard_trips"] == 1
        q = np.degrees(np.array(list(loop.measured.values())) - np.array(HANGING))
        first, last = np.abs(q[1000:3000]).max(axis=0), np.abs(q[-2000:]).max(axis=0)
        print(f"swing after the trip, joints 1/2: {first.round(1)} deg, in the last 2 s {last.round(1)} deg")
        assert np.all(last < first) and last.max() < 60.0
        assert all(v == 0.0 for v in loop.driver.last_currents.values())
        assert loop.ctrl.sup.fault == sup.tripped  # ERROR in /diagnostics
        probe = Probe(ctx, executor, "resetter")
        client = probe.node.create_client(Trigger, "/controller/reset")
        assert spin_until(executor, client.service_is_ready, 500)
        fut = client.call_async(Trigger.Request())
        assert spin_until(executor, fut.done, 500) and fut.result().success
        assert sup.tripped == "" and "was: guard tripped" in fut.result().message


def test_a_transition_id_the_state_has_not_is_refused_and_both_nodes_live() -> None:
    """A lifecycle manager sends ids: configure (1) or activate (3) while active is answered
    success=false, and the node runs on; a valid id still works."""
    with ros_session() as (ctx, executor):
        rig = Rig(ctx, executor)
        ctrl = ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=sim_time())
        executor.add_node(ctrl)
        for name in ("driver", "controller"):
            life = Lifecycle(rig.probe, executor, name)
            assert life.state() == "active"
            for bad in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE, 99):
                assert not life.change(bad) and life.state() == "active"
            assert life.change(Transition.TRANSITION_DEACTIVATE) and life.state() == "inactive"
            assert not life.change(Transition.TRANSITION_DEACTIVATE) and life.state() == "inactive"
            assert life.change(Transition.TRANSITION_ACTIVATE) and life.state() == "active"
        rig.close()


def test_a_second_torque_command_publisher_is_a_fault_and_a_future_stamp_outranks_nothing() -> None:
    with ros_session() as (ctx, executor):
        rig = Rig(ctx, executor)
        rig.cycle()
        # a command stamped 45 ms ahead (inside max_stamp_lead) is taken, and does not make the
        # correctly stamped commands after it late
        rig.command([0.18, 0.18], stamp=rig.t + 45 * MS)
        rig.t += MS
        rig.command([0.36, 0.36])
        assert rig.cycle()[1] == 2000 and rig.driver.counts["commands_late"] == 0
        rogue = Node("rogue", context=ctx)
        executor.add_node(rogue)
        pub = rogue.create_publisher(JointState, "torque_command", SENSOR_QOS)
        assert spin_until(executor, lambda: rig.driver.commanders.count == 2, 500)
        assert "2 publishers on torque_command" in rig.driver.commanders.problem
        assert "/rogue" in rig.driver.commanders.problem
        rig.command([0.36, 0.36])
        assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}
        assert rig.driver.counts["commands_second_publisher"] == 1
        rogue.destroy_publisher(pub)
        assert spin_until(executor, lambda: rig.driver.commanders.count == 1, 500)
        rig.command([0.36, 0.36])
        assert rig.cycle()[1] == 2000
        rig.close()


def test_the_motor_velocity_guard_zeroes_the_current_until_a_reset() -> None:
    from test.test_driver import drain, feedback

    with ros_session() as (ctx, executor):
        rig = Rig(ctx, executor, max_velocity=5.0)
        rig.cycle()
        rig.command([0.18, 0.18])
        assert rig.cycle()[1] == 1000
        rig.bus.send(feedback(1, rpm=6000))  # 6000 rpm at the rotor: 17.5 rad/s at a 1:1 joint
        rig.bus.send(feedback(2))
        rig.t += MS
        rig.driver.cycle()
        drain(rig.bus)
        assert rig.driver.tripped.startswith("motor velocity guard tripped: joint1")
        rig.command([0.18, 0.18])
        assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}  # latched, with the motor slow again
        rig.driver._on_reset(Trigger.Request(), Trigger.Response())
        rig.command([0.18, 0.18])
        assert rig.cycle()[1] == 1000 and rig.driver.counts["guard_trips"] == 1
        rig.close()


def test_a_second_joint_states_publisher_gives_zero_torque() -> None:
    with ros_session() as (ctx, executor):
        node = ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=sim_time())
        executor.add_node(node)
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)
        sent: list[bytes] = []
        node.pub_torque = type("P", (), {"publish": lambda self, raw: sent.append(raw)})()
        t = 1000 * MS

        def tick() -> bytes:
            nonlocal t
            t += MS
            clock.set_ros_time_override(Time(nanoseconds=t, clock_type=clock.clock_type))
            node._on_joint_states(serialize_message(joint_state(t, HANGING)))
            return sent[-1]

        encoders = Node("encoders", context=ctx)
        executor.add_node(encoders)
        pub = encoders.create_publisher(JointState, "joint_states", SENSOR_QOS)
        assert spin_until(executor, lambda: node.sources.count == 1, 500)
        tick()
        assert node.sup.fault == ""
        replay = Node("replay", context=ctx)
        executor.add_node(replay)
        replay.create_publisher(JointState, "joint_states", SENSOR_QOS)
        assert spin_until(executor, lambda: node.sources.count == 2, 500)
        assert deserialize_message(tick(), JointState).effort.tolist() == [0.0, 0.0]
        assert node.sup.fault.startswith("2 publishers on joint_states (/encoders, /replay)")
        assert node.counts["second_publisher"] == 1
        replay.destroy_node()
        executor.remove_node(replay)
        assert spin_until(executor, lambda: node.sources.count == 1, 500)
        tick()
        assert node.sup.fault == "" and pub is not None


def test_excitation_refuses_a_state_stamped_ahead_and_ends_on_time() -> None:
    """One joint state stamped +1 h: refused and counted, never the run's clock; the run goes on
    by the correctly stamped states after it."""
    with ros_session() as (ctx, _):
        node = ExcitationNode(
            context=ctx,
            parameter_overrides=[
                *sim_time(),
                Parameter("period", value=1.0),
                Parameter("periods", value=2),
                Parameter("target_excursion", value=[0.0, 0.0]),
                Parameter("ramp", value=0.0),
            ],
        )
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)
        t = 1000 * MS
        sent: list[JointState] = []
        node.pub = type("P", (), {"publish": lambda self, m: sent.append((m.header.stamp.sec, list(m.effort)))})()
        for k in range(1500):
            t += MS
            clock.set_ros_time_override(Time(nanoseconds=t, clock_type=clock.clock_type))
            stamp = t + 3600 * 10**9 if k == 100 else t
            node._on_joint_states(joint_state(stamp, HANGING))
        assert node.refused == 1 and node.exit_code is None  # 1.5 s of a 2 s plan: still playing
        for _ in range(600):
            t += MS
            clock.set_ros_time_override(Time(nanoseconds=t, clock_type=clock.clock_type))
            node._on_joint_states(joint_state(t, HANGING))
        assert node.exit_code == 0 and sent[-1][1] == [0.0, 0.0]


def test_excitation_refuses_a_plan_it_cannot_hold() -> None:
    import pytest

    from cdam_control.excitation import ExcitationError

    with ros_session() as (ctx, _):
        with pytest.raises(ExcitationError, match="periods x period"):
            ExcitationNode(context=ctx, parameter_overrides=[Parameter("periods", value=1_000_000_000)])
        with pytest.raises(ExcitationError, match="target_excursion"):
            ExcitationNode(context=ctx, parameter_overrides=[Parameter("target_excursion", value=[2.0, 0.15])])


def test_plant_sim_refuses_a_base_acceleration_it_cannot_play() -> None:
    import pytest

    from cdam_common.errors import ConfigError
    from cdam_control.plant_sim_node import PlantSimNode

    cases = [("mujoco", [1e300, 0.0], "at most"), ("mujoco", [0.0, -60.0], "at most"), ("model", [1.0, 0.0], "only")]
    with ros_session() as (ctx, _):
        for engine, a, why in cases:
            with pytest.raises(ConfigError, match=why):
                PlantSimNode(
                    context=ctx,
                    parameter_overrides=[
                        Parameter("engine", value=engine),
                        Parameter("base_acceleration", value=a),
                        Parameter("loop", value="none"),
                    ],
                )


def test_every_executable_enables_faulthandler() -> None:
    """A crash in native code leaves its stack: the tools' `run_main` and the nodes' `run` both
    turn faulthandler on (seen from a process of their own, whose stderr is a file)."""
    import subprocess
    import sys

    code = (
        "import faulthandler, sys\n"
        "from cdam_control.cli import run_main\n"
        "from cdam_common import node\n"
        "run_main('x', lambda a: print(faulthandler.is_enabled()) or 0, [], ())\n"
        "faulthandler.disable()\n"
        "def factory():\n"
        "    print(faulthandler.is_enabled())\n"
        "    sys.exit(0)\n"
        "node.run(factory, ['n'])\n"
    )
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(process_domain())}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert out.stdout.split() == ["True", "True"], out.stdout + out.stderr
