"""controller_node, reference_node and plant_sim_node (topic mode), composed in one process."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cdam_common.node import TRAJECTORY_PUB_QOS, set_stamp, stamp_ns
from cdam_control.controller_node import ControllerNode
from cdam_control.controllers import CONTROLLERS, ParamsError
from test.rosutil import RETUNED, Lifecycle, Loop, Probe, ros_session, sim_time, spin_until, wait_for_subscribers

CONFIG = Path(__file__).resolve().parents[1] / "config"
TABLE1 = ["--ros-args", "--params-file", str(CONFIG / "controller.yaml")]
MS = 1_000_000


def joint_state(stamp: int, q: list[float], names: tuple[str, ...] = ("joint1", "joint2")) -> JointState:
    m = JointState()
    set_stamp(m.header.stamp, stamp)
    m.name = list(names)
    m.position = q
    return m


def test_params_file_is_table_1() -> None:
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=TABLE1)
        g = lambda n: node.get_parameter(n).value  # noqa: E731
        assert list(g("proposed.m_bar")) == [0.01, 0.04]
        assert list(g("proposed.b1")) == [0.05, 0.5] and list(g("proposed.c1")) == [0.85, 0.7]
        assert list(g("proposed.omega_o")) == [1800.0, 1300.0] and list(g("proposed.theta1")) == [60.0, 80.0]
        assert list(g("ladrc.omega_c")) == [26.0, 78.0] and list(g("ladrc.omega_o")) == [380.0, 160.0]
        assert list(g("fntsmc.alpha")) == [3.5, 4.0] and list(g("fntsmc.omega")) == [200.0, 100.0]
        assert list(g("joints")) == ["joint1", "joint2"] and g("controller") == "proposed"
        assert g("rate_hz") == 1000.0 and g("state_timeout") == 0.02
        desc = node.describe_parameter("proposed.b1")
        assert "0 < b1 < 1" in desc.description


def test_set_parameters_accepts_valid_and_refuses_invalid() -> None:
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=TABLE1)
        r = node.set_parameters([Parameter("proposed.omega_o", value=[1500.0, 1300.0])])[0]
        assert r.successful
        assert list(node.get_parameter("proposed.omega_o").value) == [1500.0, 1300.0]
        for name, value, rule in [
            ("proposed.b1", [0.05, 1.5], "proposed.b1: every value must be in (0, 1)"),
            ("proposed.eta_min", [200.0, 1.0], "eta_min must be < proposed.eta_max"),
            ("proposed.omega_o", [9000.0, 1300.0], "omega_o*h must be in"),
            ("fntsmc.beta", [2.5, 1.6], "fntsmc.beta"),
            ("controller", "pid", "'pid' is not one of"),
            ("torque_limit", [1.8, -1.0], "torque_limit"),
            ("proposed.m_bar", [0.01], "expected a list of 2 numbers"),
        ]:
            before = node.get_parameter(name).value
            r = node.set_parameters([Parameter(name, value=value)])[0]
            assert not r.successful and rule in r.reason, (name, r.reason)
            after = node.get_parameter(name).value
            assert (list(after) if isinstance(after, (list, tuple)) or hasattr(after, "tolist") else after) == (
                list(before) if hasattr(before, "__len__") and not isinstance(before, str) else before
            )
        r = node.set_parameters([Parameter("proposed.omega_o", value=[1500, 1300])])[0]  # integers: wrong type
        assert not r.successful
        r = node.set_parameters([Parameter("joints", value=["a", "b"])])[0]
        assert not r.successful  # read-only


def test_kicks_are_off_unless_asked_and_bounded_at_run_time() -> None:
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=TABLE1)
        assert not node.sup.kicks.params.on
        node = ControllerNode(context=ctx, cli_args=[*TABLE1, "-p", "kick.torque:=[0.25, 0.1]"])
        assert node.sup.kicks.params.torque == (0.25, 0.1) and node.sup.kicks.params.interval == 0.1
        r = node.set_parameters([Parameter("kick.torque", value=[0.6, 0.0])])[0]
        assert not r.successful and "kick.torque: two values of 0 to 0.5 N m" in r.reason
        assert node.sup.kicks.params.torque == (0.25, 0.1)
        assert node.set_parameters([Parameter("kick.torque", value=[0.0, 0.0])])[0].successful
        assert not node.sup.kicks.params.on


def test_set_parameters_service_as_ros2_param_set_calls_it() -> None:
    with ros_session() as (ctx, executor):
        node = ControllerNode(context=ctx, cli_args=TABLE1)
        executor.add_node(node)
        probe = Probe(ctx, executor)
        client = probe.node.create_client(SetParameters, "/controller/set_parameters")
        assert spin_until(executor, lambda: client.service_is_ready(), 500)

        def call(name: str, values: list[float]) -> object:
            req = SetParameters.Request()
            req.parameters = [
                ParameterMsg(
                    name=name,
                    value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values),
                )
            ]
            fut = client.call_async(req)
            assert spin_until(executor, fut.done, 500)
            return fut.result().results[0]

        ok = call("proposed.a1", [2.0, 1.3])
        assert ok.successful and list(node.get_parameter("proposed.a1").value) == [2.0, 1.3]
        bad = call("proposed.c1", [0.85, 0.0])
        assert not bad.successful and "proposed.c1" in bad.reason
        assert list(node.get_parameter("proposed.c1").value) == [0.85, 0.7]


def test_bad_params_file_refuses_to_start(tmp_path: Path) -> None:
    text = (CONFIG / "controller.yaml").read_text().replace("b1: [0.05, 0.5]", "b1: [0.05, 1.5]")
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with ros_session() as (ctx, _), pytest.raises(ParamsError, match=r"proposed\.b1"):
        ControllerNode(context=ctx, cli_args=["--ros-args", "--params-file", str(f)])


@pytest.mark.parametrize(("controller", "bound"), [("proposed", 1.0), ("ladrc", 0.5), ("fntsmc", 6.0)])
def test_closed_loop_tracks_cycloidal(controller: str, bound: float) -> None:
    with ros_session() as (ctx, executor):
        loop = Loop(ctx, executor, controller)
        loop.run(3.2)
        assert loop.ctrl.sup.traj is not None, "the reference trajectory did not arrive"
        e = loop.errors_deg(after_s=0.2)
        assert len(e) > 2500
        rmse = np.sqrt(np.mean(e**2, axis=0))
        assert np.all(rmse < bound), rmse
        assert loop.ctrl.counts["zero_torque"] == 0


def test_switching_controllers_mid_run_is_bumpless() -> None:
    with ros_session() as (ctx, executor):
        loop = Loop(ctx, executor, "ladrc")
        switch_at = 1500

        def on_tick(k: int) -> None:
            if k == switch_at:
                assert loop.ctrl.set_parameters([Parameter("controller", value="proposed")])[0].successful

        loop.run(2.5, on_tick)
        assert loop.ctrl.cfg.controller == "proposed"
        u = np.array([m.effort for m in loop.torque])
        stamps = np.array([stamp_ns(m.header.stamp) for m in loop.torque])
        k = int(np.searchsorted(stamps, (switch_at + 1) * MS))  # first tick that can see the change
        du = np.abs(np.diff(u, axis=0))
        before = du[k - 500 : k - 1].max(axis=0)
        # Stated bound: the blend moves 1/50 of the way per tick, so at the switch the torque changes
        # by at most 1/50 of the full ±1.8 N m range (0.072 N m) beyond what the old one did.
        jump = np.abs(u[k] - u[k - 1])
        assert np.all(jump <= before + 3.6 / 50), (before, jump)
        assert np.all(np.abs(u[k : k + 50].mean(axis=0) - u[k - 50 : k].mean(axis=0)) < 0.2)
        e = loop.errors_deg(after_s=1.7)
        assert np.all(np.sqrt(np.mean(e**2, axis=0)) < 1.0)


def controller_alone(ctx, executor) -> tuple[ControllerNode, Probe, list[JointState]]:
    """A controller in simulated time, and a probe that feeds it and records its torques."""
    ctrl = ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=sim_time())
    executor.add_node(ctrl)
    probe = Probe(ctx, executor)
    torque = probe.record(JointState, "torque_command")
    assert wait_for_subscribers(executor, probe.node, "joint_states")
    assert wait_for_subscribers(executor, ctrl, "torque_command")
    return ctrl, probe, torque


def test_stale_and_invalid_states_give_zero_torque_and_recover() -> None:
    with ros_session() as (ctx, executor):
        ctrl, probe, torque = controller_alone(ctx, executor)
        t = 1000 * MS
        q = [-0.6, 0.6]

        def send(stamp: int, pos: list[float], clock: int | None = None, names=("joint1", "joint2")) -> JointState:
            probe.clock(stamp if clock is None else clock)
            probe.publish(JointState, "joint_states", joint_state(stamp, pos, names))

            def answered() -> JointState | None:
                return next((m for m in reversed(torque) if stamp_ns(m.header.stamp) == stamp), None)

            assert spin_until(executor, lambda: answered() is not None, 300)
            return answered()

        for k in range(20):  # hold the first position, then push the arm off it
            t += MS
            cmd = send(t, [q[0] + (0.01 if k >= 10 else 0.0), q[1]])
        assert abs(cmd.effort[0]) > 1e-3  # holding against the error
        # A state 50 ms old (state_timeout is 20 ms): zero torque on that very tick.
        t += MS
        cmd = send(t, q, clock=t + 50 * MS)
        assert list(cmd.effort) == [0.0, 0.0] and stamp_ns(cmd.header.stamp) == t
        # Non-finite, missing joint, length mismatch: zero torque each time.
        for pos, names in (
            ([math.nan, 0.6], ("joint1", "joint2")),
            ([0.1], ("joint1",)),
            ([0.1, 0.2], ("joint1", "x")),
        ):
            t += 60 * MS
            assert list(send(t, pos, names=names).effort) == [0.0, 0.0]
        assert ctrl.counts["rejected_joint_states"] == 3 and ctrl.sup.fault
        # Valid data again: the controller restarts from it, holding the arm where it now is, and
        # commands torque again against the next push.
        for k in range(10):
            t += MS
            cmd = send(t, [q[0] + (0.01 if k < 5 else 0.02), q[1]])
        assert abs(cmd.effort[0]) > 1e-3 and ctrl.sup.fault == ""
        # Silence: the watchdog zeroes within state_timeout plus one watchdog period.
        n = len(torque)
        silent_from = t
        for step in range(1, 40):
            probe.clock(t + step * MS)
            spin_until(executor, lambda: len(torque) > n, 20)
            if len(torque) > n and list(torque[-1].effort) == [0.0, 0.0]:
                break
        assert list(torque[-1].effort) == [0.0, 0.0]
        assert (stamp_ns(torque[-1].header.stamp) - silent_from) <= (20 + 5 + 1) * MS


def test_malformed_trajectory_is_refused_and_the_current_one_kept() -> None:
    with ros_session() as (ctx, executor):
        ctrl = ControllerNode(context=ctx, cli_args=RETUNED)
        executor.add_node(ctrl)
        probe = Probe(ctx, executor)

        def traj(names: list[str], times: list[float], pos: list[list[float]]) -> JointTrajectory:
            m = JointTrajectory()
            m.joint_names = names
            for t, p in zip(times, pos, strict=True):
                pt = JointTrajectoryPoint(positions=p)
                pt.time_from_start.sec, pt.time_from_start.nanosec = int(t), round((t % 1) * 1e9)
                m.points.append(pt)
            return m

        good = traj(["joint2", "joint1"], [0.5, 1.0], [[0.2, 0.1], [0.4, 0.3]])
        probe.publish(JointTrajectory, "reference_trajectory", good, TRAJECTORY_PUB_QOS)
        # prepared on the trajectory thread; the next tick would start it
        assert spin_until(executor, lambda: ctrl.sup.traj_ready is not None, 500)
        kept = ctrl.sup.traj_ready
        np.testing.assert_allclose(kept[0].positions[-1], [0.3, 0.4])  # reordered by name
        bad = [
            traj(["joint1", "elbow"], [0.5], [[0.1, 0.2]]),
            traj(["joint1", "joint2"], [0.5, 0.5], [[0.1, 0.2], [0.1, 0.2]]),
            traj(["joint1", "joint2"], [0.5], [[0.1]]),
            traj(["joint1", "joint2"], [0.5], [[0.1, math.inf]]),
            traj(["joint1", "joint2"], [], []),
        ]
        for i, m in enumerate(bad, 1):
            probe.publish(JointTrajectory, "reference_trajectory", m, TRAJECTORY_PUB_QOS)
            assert spin_until(executor, lambda i=i: ctrl.counts["rejected_trajectories"] == i, 500)
            assert ctrl.sup.traj_ready is kept and ctrl.sup.traj is None


def test_stamps_backwards_bursts_gaps_and_joint_limits() -> None:
    with ros_session() as (ctx, executor):
        ctrl, probe, torque = controller_alone(ctx, executor)
        t = 1000 * MS
        probe.clock(t)
        spin_until(executor, lambda: False, 20)

        def send(stamp: int) -> None:
            probe.publish(JointState, "joint_states", joint_state(stamp, [-0.6, 0.6]))

        for _ in range(5):
            t += MS
            probe.clock(t)
            send(t)
            assert spin_until(executor, lambda t=t: any(stamp_ns(m.header.stamp) == t for m in torque), 300)
        ticks = ctrl.counts["ticks"]
        send(t - 3 * MS)  # backwards: dropped, counted, no tick
        send(t)  # duplicate stamp: dropped too
        assert spin_until(executor, lambda: ctrl.counts["rejected_joint_states"] == 2, 300)
        assert ctrl.counts["ticks"] == ticks
        for k in range(1, 6):  # a burst of five at once: each is a tick
            send(t + k * MS)
        assert spin_until(executor, lambda: ctrl.counts["ticks"] == ticks + 5, 300)
        # A 100 ms gap: the watchdog zeroes, the next state restarts the controller.
        t += 100 * MS
        for k in range(10):
            probe.clock(t - 90 * MS + k * 10 * MS)
            spin_until(executor, lambda: False, 5)
        assert ctrl.sup.need_reset and "no valid joint_states" in ctrl.sup.fault
        probe.clock(t)
        send(t)
        assert spin_until(executor, lambda: ctrl.counts["ticks"] == ticks + 6, 300)
        assert ctrl.sup.fault == ""
        assert ctrl.counts["resumed"] == 1  # 95 ms at zero: from the law's own estimates
        # With resume_window 0 (a live parameter) the same gap restarts it from rest.
        assert ctrl.set_parameters([Parameter("resume_window", value=0.0)])[0].successful
        t += 100 * MS
        for k in range(10):
            probe.clock(t - 90 * MS + k * 10 * MS)
            spin_until(executor, lambda: False, 5)
        assert ctrl.sup.need_reset
        probe.clock(t)
        send(t)
        assert spin_until(executor, lambda: ctrl.counts["ticks"] == ticks + 7, 300)
        assert ctrl.sup.fault == "" and ctrl.counts["resumed"] == 1
        too_long = ctrl.set_parameters([Parameter("resume_window", value=2.0)])[0]
        assert not too_long.successful and "resume_window" in too_long.reason
        # A reference beyond the joint limits (±150° by default) is refused.
        m = JointTrajectory()
        m.joint_names = ["joint1", "joint2"]
        m.points = [JointTrajectoryPoint(positions=[0.0, 3.0])]
        m.points[0].time_from_start.sec = 1
        probe.publish(JointTrajectory, "reference_trajectory", m, TRAJECTORY_PUB_QOS)
        assert spin_until(executor, lambda: ctrl.counts["rejected_trajectories"] == 1, 300)
        assert ctrl.sup.traj is None
        bad = ctrl.set_parameters([Parameter("joint_upper", value=[-3.0, 2.6])])[0]
        assert not bad.successful and "joint_lower/joint_upper" in bad.reason


def test_future_stamp_and_clock_step_back_do_not_lock_the_controller_out() -> None:
    """One joint_states stamped 1 h ahead is refused and counted; the correctly stamped ones
    after it are all ticks. A simulated-time reset (clock steps back) restarts the ordering, and
    the watchdog still trips on silence after the step."""
    with ros_session() as (ctx, executor):
        ctrl, probe, torque = controller_alone(ctx, executor)
        t = 1000 * MS

        def tick(stamp: int) -> None:
            probe.clock(stamp)
            probe.publish(JointState, "joint_states", joint_state(stamp, [-0.6, 0.6]))
            assert spin_until(executor, lambda: any(stamp_ns(m.header.stamp) == stamp for m in torque), 300)

        for _ in range(5):
            t += MS
            tick(t)
        ticks, zeros = ctrl.counts["ticks"], ctrl.counts["zero_torque"]
        probe.publish(JointState, "joint_states", joint_state(t + 3600 * 1000 * MS, [-0.6, 0.6]))
        assert spin_until(executor, lambda: ctrl.counts["future_joint_states"] == 1, 300)
        assert "ahead of the clock" in ctrl.sup.fault or ctrl.counts["rejected_joint_states"] == 1
        for _ in range(20):
            t += MS
            tick(t)
        assert ctrl.counts["ticks"] == ticks + 20
        assert ctrl.counts["zero_torque"] == zeros
        assert ctrl.counts["rejected_joint_states"] == 1
        # Simulated time reset: back by 900 ms. States stamped in the new time are ticks again.
        t -= 900 * MS
        probe.clock(t)
        assert spin_until(executor, lambda: ctrl.counts["clock_jumps"] >= 1, 300)
        ticks = ctrl.counts["ticks"]
        for _ in range(10):
            t += MS
            tick(t)
        assert ctrl.counts["ticks"] == ticks + 10
        assert ctrl.counts["rejected_joint_states"] == 1
        # Silence after the step is still caught by the watchdog.
        for k in range(1, 8):
            probe.clock(t + k * 10 * MS)
            spin_until(executor, lambda: False, 5)
        assert "no valid joint_states" in ctrl.sup.fault


def test_backward_step_without_a_jump_callback_restarts_the_ordering() -> None:
    """A clock that steps back without telling (NTP step of the system clock): the previous
    stamp now lies in the future, so it cannot be the reference for ordering any longer."""
    with ros_session() as (ctx, executor):
        ctrl, probe, torque = controller_alone(ctx, executor)
        t = 1000 * MS
        probe.clock(t)
        spin_until(executor, lambda: False, 20)
        ctrl.sup.last_stamp = t + 3600 * 1000 * MS  # as left by a clock that has since stepped back
        ctrl.sup.last_valid_clock = t + 3600 * 1000 * MS
        jumps = ctrl.counts["clock_jumps"]
        t += MS
        probe.clock(t)
        probe.publish(JointState, "joint_states", joint_state(t, [-0.6, 0.6]))
        assert spin_until(executor, lambda: any(stamp_ns(m.header.stamp) == t for m in torque), 300)
        assert ctrl.counts["clock_jumps"] == jumps + 1 and ctrl.counts["rejected_joint_states"] == 0


def test_wrongly_typed_params_file_exits_2(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from test.rosutil import process_domain

    text = (CONFIG / "controller.yaml").read_text().replace("a1: [1.5, 1.3]", "a1: fast")
    f = tmp_path / "typed.yaml"
    f.write_text(text)
    env = {**os.environ, "ROS_DOMAIN_ID": str(process_domain())}
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.controller_node", "--ros-args", "--params-file", str(f)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "proposed.a1" in proc.stderr and "Traceback" not in proc.stderr


def test_diagnostics_report_the_loop() -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    with ros_session() as (ctx, executor):
        loop = Loop(ctx, executor, "ladrc")
        diags = loop.probe.record(DiagnosticArray, "/diagnostics", 10)
        loop.run(0.3)
        loop.ctrl._on_diagnostics()
        assert spin_until(executor, lambda: any(d.status[0].name == "controller: loop" for d in diags), 300)
        st = next(d.status[0] for d in diags if d.status[0].name == "controller: loop")
        values = {kv.key: kv.value for kv in st.values}
        assert st.level == DiagnosticStatus.OK and values["watchdog"] == "ok" and values["controller"] == "ladrc"
        assert int(values["ticks_total"]) >= 290 and float(values["period_p50_ms"]) == pytest.approx(1.0, abs=1e-6)
        assert "deadline_misses_total" in values and "latency_p99_ms" in values
        assert values["kicks"] == "off"
        assert loop.ctrl.set_parameters([Parameter("kick.torque", value=[0.05, 0.05])])[0].successful
        loop.run(1.5)
        loop.ctrl._on_diagnostics()
        counts = list(loop.ctrl.sup.kicks.count)  # as published (the spin below may tick on)
        assert sum(counts) > 0
        said = f"{counts[0]},{counts[1]}"
        kicks = lambda: [kv.value for d in diags for kv in d.status[0].values if kv.key == "kicks"]  # noqa: E731
        assert spin_until(executor, lambda: said in kicks(), 300), kicks()


def test_a_rule_of_thumb_is_warned_about_and_a_computed_stability_condition_refused() -> None:
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=TABLE1, parameter_overrides=sim_time())
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)

        def at(seconds: float) -> None:  # the switch bound holds in the node's time
            clock.set_ros_time_override(Time(nanoseconds=round(seconds * 1e9), clock_type=clock.clock_type))

        at(10.0)
        assert node.stability_warnings == []  # the proposed controller of Table 1
        r = node.set_parameters([Parameter("controller", value="fntsmc")])[0]
        assert r.successful and len(node.stability_warnings) == 2
        assert "saturated by construction" in node.stability_warnings[0]
        at(11.0)
        r = node.set_parameters_atomically(
            [Parameter("controller", value="ladrc"), Parameter("ladrc.omega_c", value=[1500.0, 78.0])]
        )
        assert not r.successful and "spectral radius" in r.reason and "not be stable" in r.reason
        assert node.get_parameter("controller").value == "fntsmc"  # nothing changed
        # the same gains on a controller that does not run are no refusal; running them is
        assert node.set_parameters([Parameter("ladrc.omega_c", value=[1500.0, 78.0])])[0].successful
        at(12.0)
        assert not node.set_parameters([Parameter("controller", value="ladrc")])[0].successful


def test_switch_rate_is_bounded_and_a_switch_never_restarts_a_blend() -> None:
    with ros_session() as (ctx, executor):
        loop = Loop(ctx, executor, "ladrc")
        results: list[tuple[int, bool, str]] = []

        def on_tick(k: int) -> None:
            if 500 <= k < 900:  # a careless script: a new controller every tick
                name = ("proposed", "ladrc")[k % 2]
                r = loop.ctrl.set_parameters([Parameter("controller", value=name)])[0]
                results.append((k, r.successful, r.reason))

        loop.run(1.2, on_tick)
        # one change per switch_min_interval (0.25 s of simulated time), and at most 10 requests a
        # second validated after a burst of 20: to proposed at tick 500, then at most one more
        # switch in the 0.4 s; every other request refused by one rule or the other
        switches = loop.ctrl.counts["switches"]
        assert 1 <= switches <= 2 and loop.ctrl.cfg.controller == ("proposed", "ladrc")[switches - 1]
        refused = [why for _, ok, why in results if not ok]
        by_interval = [why for why in refused if "at most one per switch_min_interval" in why]
        by_rate = [why for why in refused if "more than 10 requests per second" in why]
        assert by_interval and by_rate and len(by_interval) + len(by_rate) == len(refused)
        assert loop.ctrl.counts["refused_switches"] == len(by_interval)
        e = loop.errors_deg(after_s=0.2)  # unbounded, this was 51°/7° of RMSE
        assert np.all(np.sqrt(np.mean(e**2, axis=0)) < 1.0)


def test_joint_states_faster_than_the_rate_do_not_tick_faster() -> None:
    """10 kHz of joint_states (stamps 0.1 ms apart): one tick per nominal period (after a burst
    of 3), the rest counted."""
    with ros_session() as (ctx, executor):
        ctrl, probe, _torque = controller_alone(ctx, executor)
        t = 1000 * MS
        probe.clock(t)
        spin_until(executor, lambda: False, 20)
        for k in range(200):  # 20 ms of joint states at 10 kHz
            stamp = t + k * MS // 10
            probe.clock(stamp)
            probe.publish(JointState, "joint_states", joint_state(stamp, [-0.6, 0.6]))
            if k % 10 == 9:
                spin_until(executor, lambda: False, 5)
        spin_until(executor, lambda: False, 50)
        # best effort, depth 10: some of the 200 are overwritten before the executor takes them;
        # of those that arrive, at most one per nominal period (1 ms of stamps) is a tick
        ticks, fast = ctrl.counts["ticks"], ctrl.counts["too_frequent_joint_states"]
        assert 5 <= ticks <= 21 + 3 and fast > 0, (ticks, fast)  # + the burst of 3


def test_the_node_declares_exactly_the_set_and_the_node_only_parameters(tmp_path: Path) -> None:
    """One list of what the node has beyond the parameter set: cdam-sim accepts the node's file."""
    from cdam_control.params import NODE_ONLY, load_controller_config

    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=RETUNED)
        names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}  # rclpy's own
    sets = {n for n in names if n.split(".")[0] in (*CONTROLLERS, "guard", "kick")}
    top = {"joints", "rate_hz", "controller", "torque_limit", "state_timeout"}
    assert names - sets - top == set(NODE_ONLY)
    text = (
        (CONFIG / "controller_retuned.yaml")
        .read_text()
        .replace(
            "    state_timeout: 0.02             # s",
            "    state_timeout: 0.02\n    switch_blend: 0.1\n    max_velocity: 5.0\n    trigger: timer",
        )
    )
    f = tmp_path / "node.yaml"
    f.write_text(text)
    assert load_controller_config(f).state_timeout == 0.02
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=["--ros-args", "--params-file", str(f)])
        assert node.get_parameter("max_velocity").value == 5.0


def test_every_parameter_is_documented() -> None:
    """Every node-level parameter carries a description (docs/parameters.md is generated from
    them); every gain is in config/controller.yaml and carries its description (the dataclass's
    metadata) as its descriptor."""
    table1 = (CONFIG / "controller.yaml").read_text()
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=RETUNED)
        names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}
        descriptors = {n: node.describe_parameter(n).description for n in names}
    for n in sorted(names):
        section, _, key = n.rpartition(".")
        if section in ("proposed", "ladrc", "fntsmc"):
            assert f"{key}:" in table1, f"{n} is not in config/controller.yaml"
            assert descriptors[n] and descriptors[n] != n, f"{n} has no description"
        else:
            assert descriptors[n] and descriptors[n] != n, f"{n} has no description"


def test_every_lifecycle_transition_over_its_service_and_the_torque_in_each_state() -> None:
    """controller_node as a managed node (ros2_control's controllers): configure loads the gains
    (a changed parameter set is what runs next), activate ticks, deactivate publishes zero torque
    and then nothing, shutdown publishes zero from any state."""
    from lifecycle_msgs.msg import Transition

    with ros_session() as (ctx, executor):
        node = ControllerNode(
            context=ctx, cli_args=RETUNED, parameter_overrides=[*sim_time(), Parameter("autostart", value=False)]
        )
        executor.add_node(node)
        sent: list[list[float]] = []
        node.pub_torque = type("P", (), {"publish": lambda self, raw: sent.append(_effort(raw))})()
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)
        t = [1000 * MS]
        probe = Probe(ctx, executor)
        life = Lifecycle(probe, executor, "controller")
        change, state = life.change, life.state

        def ticks(n: int) -> int:
            before = len(sent)
            for _ in range(n):
                t[0] += MS
                clock.set_ros_time_override(Time(nanoseconds=t[0], clock_type=clock.clock_type))
                node._on_joint_states(serialize_message(joint_state(t[0], [-0.5, 0.7])))
            return len(sent) - before

        assert state() == "unconfigured" and ticks(5) == 0
        assert change(Transition.TRANSITION_CONFIGURE) and state() == "inactive" and ticks(5) == 0
        assert change(Transition.TRANSITION_ACTIVATE) and state() == "active" and ticks(5) == 5
        assert change(Transition.TRANSITION_DEACTIVATE) and state() == "inactive"
        assert sent[-1] == [0.0, 0.0] and ticks(5) == 0  # zero torque on deactivation, then nothing
        assert node.set_parameters([Parameter("controller", value="ladrc")])[0].successful
        assert change(Transition.TRANSITION_CLEANUP) and state() == "unconfigured"
        assert change(Transition.TRANSITION_CONFIGURE) and node.cfg.controller == "ladrc"  # the gains reloaded
        assert change(Transition.TRANSITION_ACTIVATE) and ticks(3) == 3
        assert change(Transition.TRANSITION_ACTIVE_SHUTDOWN) and state() == "finalized"
        assert sent[-1] == [0.0, 0.0] and ticks(3) == 0


def _effort(raw: bytes) -> list[float]:
    return list(deserialize_message(raw, JointState).effort)


def test_frac_windows_descriptor_states_the_rule_its_dataclass_enforces() -> None:
    """The descriptor said 2-1,000,000 while the rule is <= 5000: a value between was refused with
    another reason than the one `ros2 param describe` gave."""
    with ros_session() as (ctx, _):
        node = ControllerNode(context=ctx, cli_args=RETUNED)
        r = node.describe_parameter("proposed.frac_window").integer_range[0]
        assert (r.from_value, r.to_value) == (2, 5000)
        assert not node.set_parameters([Parameter("proposed.frac_window", value=6000)])[0].successful


def test_an_unknown_trigger_is_refused_at_start() -> None:
    with (
        ros_session() as (ctx, _),
        pytest.raises(ValueError, match="trigger: 'clock' is not one of joint_states, timer"),
    ):
        ControllerNode(context=ctx, parameter_overrides=[Parameter("trigger", value="clock")])
