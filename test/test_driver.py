"""driver_node against a test-owned virtual CAN bus, plant_sim in CAN mode, and the full stack."""

from __future__ import annotations

import itertools
import math
import os
import struct
import time
from pathlib import Path

import can
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from cdam_common.node import SENSOR_QOS, set_stamp, stamp_ns
from cdam_control.controller_node import ControllerNode
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.reference_node import ReferenceNode
from cdam_driver.c610 import Feedback, encode_feedback
from cdam_driver.driver_node import DriverNode
from test.rosutil import Lifecycle, Probe, ros_session, sim_time, spin_until, wait_for_subscribers

MS = 1_000_000
_CHANNELS = itertools.count()
CONFIG = Path(__file__).resolve().parents[1] / "config"


def channel() -> str:
    return f"test_{os.getpid()}_{next(_CHANNELS)}"


def feedback(esc: int, angle: int = 0, rpm: int = 0, ma: int = 0) -> can.Message:
    f = encode_feedback(Feedback(esc, angle, rpm, ma))
    return can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


def currents(frames: list[can.Message]) -> dict[int, int]:
    """mA per ESC from the last command frames seen."""
    out: dict[int, int] = {}
    for m in frames:
        if m.arbitration_id == 0x200:
            out.update(zip(range(1, 5), struct.unpack(">4h", bytes(m.data)), strict=True))
        elif m.arbitration_id == 0x1FF:
            out.update(zip(range(5, 9), struct.unpack(">4h", bytes(m.data)), strict=True))
    return out


class Rig:
    """A driver (no loop thread, explicit time) and a bus the test owns."""

    def __init__(self, ctx, executor, **params: object) -> None:
        self.channel = channel()
        self.bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        overrides = [
            Parameter("interface", value="virtual"),
            Parameter("channel", value=self.channel),
            Parameter("loop", value="none"),
        ]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.driver = DriverNode(context=ctx, parameter_overrides=overrides)
        self.t = 10_000 * MS
        self.driver.now_ns = lambda: self.t
        self.executor = executor
        executor.add_node(self.driver)
        self.probe = Probe(ctx, executor)
        self.motor_states = self.probe.record(JointState, "motor_states")
        assert wait_for_subscribers(executor, self.probe.node, "torque_command")

    def command(
        self, effort: list[float], names: tuple[str, ...] = ("joint1", "joint2"), stamp: int | None = None
    ) -> None:
        m = JointState()
        set_stamp(m.header.stamp, self.t if stamp is None else stamp)
        m.name = list(names)
        m.effort = effort
        before = self.handled()
        self.probe.publish(JointState, "torque_command", m)
        assert spin_until(self.executor, lambda: self.handled() > before, 300)

    def handled(self) -> int:
        """Commands the driver has taken, refused, found late or ignored while inactive."""
        c = self.driver.counts
        return c["commands"] + c["commands_refused"] + c["commands_late"] + c["commands_while_inactive"]

    def cycle(self, fb: tuple[int, ...] = (1, 2), dt: int = MS) -> dict[int, int]:
        """Feedback from the ESCs in `fb`, one driver period, the currents it sent."""
        for esc in fb:
            self.bus.send(feedback(esc))
        self.t += dt
        self.driver.cycle()
        return currents(drain(self.bus))

    def close(self) -> None:
        self.driver.on_shutdown()
        self.bus.shutdown()


@pytest.fixture
def rig():
    with ros_session() as (ctx, executor):
        r = Rig(ctx, executor)
        yield r
        r.close()


def test_torque_command_becomes_the_expected_frame(rig: Rig) -> None:
    rig.cycle()  # the ESCs report: online
    rig.command([0.18, -0.36])  # 1 A and -2 A at 0.18 N m/A
    for esc in (1, 2):
        rig.bus.send(feedback(esc))
    rig.t += MS
    rig.driver.cycle()
    msgs = drain(rig.bus)
    assert len(msgs) == 1 and msgs[0].arbitration_id == 0x200 and not msgs[0].is_extended_id and msgs[0].dlc == 8
    assert bytes(msgs[0].data) == bytes.fromhex("03E8F83000000000")


def test_direction_ratio_and_saturation(rig: Rig) -> None:
    with ros_session() as (ctx, executor):
        r = Rig(ctx, executor, direction=[-1, 1], transmission_ratio=[2.0, 1.0], esc_ids=[3, 6])
        r.cycle(fb=(3, 6))
        r.command([0.36, 5.0])
        sent = r.cycle(fb=(3, 6))
        assert sent[3] == -1000  # -1 * 0.36 / (0.18 * 2)
        assert sent[6] == 10000 and r.driver.counts["saturated"] >= 1
        r.close()


def test_feedback_becomes_motor_states(rig: Rig) -> None:
    angles = [100, 3000, 6000, 8100, 1000, 4000]  # < half a turn per sample; crosses 8191 -> 0 once
    for a in angles:
        rig.bus.send(feedback(1, a, rpm=360, ma=1500))
        rig.bus.send(feedback(2, 50, rpm=-36, ma=-200))
        rig.t += MS
        rig.driver.cycle()
    assert spin_until(rig.executor, lambda: len(rig.motor_states) >= len(angles), 300)
    m = rig.motor_states[-1]
    counts = 4000 + 8192 - 100
    assert m.position[0] == pytest.approx(counts * 2 * math.pi / (8192 * 36))
    assert m.position[1] == pytest.approx(0.0)
    assert m.velocity[0] == pytest.approx(360 * 2 * math.pi / 60 / 36)
    assert m.effort[0] == pytest.approx(1.5 * 0.18) and m.effort[1] == pytest.approx(-0.2 * 0.18)


def test_stopped_commands_give_zero_within_timeout_plus_two_periods(rig: Rig) -> None:
    rig.cycle()
    rig.command([0.18, 0.18])
    t0 = rig.t
    first_zero = None
    for _ in range(100):
        sent = rig.cycle()
        if sent == {1: 0, 2: 0, 3: 0, 4: 0}:
            first_zero = rig.t
            break
        assert sent[1] == 1000
    assert first_zero is not None
    assert first_zero - t0 <= 50 * MS + 2 * MS
    assert rig.driver.core.command_problem == "command timed out"


@pytest.mark.parametrize(
    ("effort", "names", "age"),
    [
        ([math.nan, 0.1], ("joint1", "joint2"), 0),
        ([0.1, math.inf], ("joint1", "joint2"), 0),
        ([0.1, 0.1], ("joint1", "elbow"), 0),
        ([0.1], ("joint1", "joint2"), 0),
        ([0.1, 0.1, 0.1], ("joint1", "joint1", "joint2"), 0),  # duplicate names: not "the first wins"
        ([0.1, 0.1], ("joint1", "joint2"), -3_600_000),  # stamped an hour ahead
    ],
)
def test_bad_commands_give_zero(rig: Rig, effort: list[float], names: tuple[str, ...], age: int) -> None:
    rig.cycle()
    rig.command([0.18, 0.18])
    assert rig.cycle()[1] == 1000
    rig.command(effort, names, stamp=rig.t - age * MS)
    assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}
    assert rig.driver.counts["commands_refused"] == 1
    rig.command([0.18, 0.18])  # a valid command again: current again
    assert rig.cycle()[1] == 1000


def test_missing_feedback_marks_offline_and_zeroes_that_motor(rig: Rig) -> None:
    rig.cycle()
    for _ in range(105):  # ESC 2 goes silent for 105 ms (feedback_timeout 0.1 s)
        rig.command([0.18, 0.18])
        sent = rig.cycle(fb=(1,))
    assert sent[1] == 1000 and sent[2] == 0
    assert not rig.driver.motors[1].online and rig.driver.motors[0].online
    rig.cycle()  # feedback from ESC 2 again
    assert rig.driver.motors[1].online
    rig.command([0.18, 0.18])
    assert rig.cycle()[2] == 1000  # and current to it again


def test_refused_frames_are_counted_by_reason(rig: Rig) -> None:
    rig.bus.send(can.Message(arbitration_id=0x201, data=bytes(6), is_extended_id=False))
    rig.bus.send(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=True))
    rig.bus.send(can.Message(arbitration_id=0x201, is_remote_frame=True, dlc=8, is_extended_id=False))
    rig.bus.send(can.Message(arbitration_id=0x203, data=bytes(8), is_extended_id=False))
    rig.bus.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
    rig.bus.send(can.Message(is_error_frame=True, is_extended_id=False))
    for _ in range(500):  # a flood of unknown frames
        rig.bus.send(can.Message(arbitration_id=0x333, data=bytes(8), is_extended_id=False))
    rig.t += MS
    rig.driver.cycle()
    r = rig.driver.refused
    assert (r["dlc"], r["extended"], r["remote"], r["error_frame"], r["unknown_id"]) == (1, 1, 1, 1, 502)
    assert rig.cycle()[1] == 0  # still alive, still zero (no command)


def test_bus_that_raises_on_send_is_counted_and_survived(rig: Rig) -> None:
    real = rig.driver.bus

    class Broken:
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            raise can.CanOperationError("Transmit buffer full")

        def recv(self, timeout: float | None = None) -> can.Message | None:
            return real.recv(timeout)

        def shutdown(self) -> None:
            real.shutdown()

    rig.driver.bus = Broken()
    rig.t += MS
    rig.driver.cycle()
    assert rig.driver.counts["bus_errors"] >= 1
    rig.driver.bus = real
    assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}


def test_shutdown_and_disable_send_zero() -> None:
    with ros_session() as (ctx, executor):
        r = Rig(ctx, executor)
        r.cycle()
        r.command([0.18, 0.18])
        assert r.cycle()[1] == 1000
        r.driver.set_parameters([Parameter("enabled", value=False)])
        assert r.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}
        r.driver.set_parameters([Parameter("enabled", value=True)])
        r.command([0.18, 0.18])
        assert r.cycle()[1] == 1000
        r.driver.on_shutdown()
        frames = drain(r.bus)
        assert frames and currents(frames) == {1: 0, 2: 0, 3: 0, 4: 0}
        r.bus.shutdown()


def test_gm6020_collision_is_refused() -> None:
    with ros_session() as (ctx, _), pytest.raises(ValueError, match="collide with the GM6020"):
        DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("interface", value="virtual"),
                Parameter("channel", value=channel()),
                Parameter("loop", value="none"),
                Parameter("esc_ids", value=[1, 5]),
                Parameter("gm6020_ids", value=[2]),
            ],
        )


@pytest.mark.skipif(
    not os.environ.get("TEST_SOCKETCAN"), reason="set TEST_SOCKETCAN=<channel> (a vcan or can device) to run"
)
def test_socketcan_round_trip() -> None:
    ch = os.environ["TEST_SOCKETCAN"]
    with ros_session() as (ctx, _executor):
        bus = can.Bus(interface="socketcan", channel=ch)
        drv = DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("interface", value="socketcan"),
                Parameter("channel", value=ch),
                Parameter("loop", value="none"),
            ],
        )
        bus.send(feedback(1))
        bus.send(feedback(2))
        drv.cycle()
        drv.cycle()
        msgs = [m for m in drain(bus) if m.arbitration_id == 0x200]
        assert msgs and bytes(msgs[-1].data) == bytes(8)
        drv.on_shutdown()
        bus.shutdown()


def test_plant_sim_can_mode_plays_the_escs() -> None:
    with ros_session() as (ctx, executor):
        ch = channel()
        bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        plant = PlantSimNode(
            context=ctx,
            parameter_overrides=[
                Parameter("mode", value="can"),
                Parameter("interface", value="virtual"),
                Parameter("channel", value=ch),
                Parameter("loop", value="none"),
                Parameter("publish_clock", value=True),
            ],
        )
        executor.add_node(plant)
        plant.tick()
        fb = drain(bus)
        assert sorted(m.arbitration_id for m in fb) == [0x201, 0x202]
        cmd = can.Message(arbitration_id=0x200, data=struct.pack(">4h", 12000, -500, 0, 0), is_extended_id=False)
        bus.send(cmd)
        for _ in range(20):
            plant.tick()
        assert plant.current == pytest.approx([10.0, -0.5], abs=1e-9)  # clipped at 10 A; 1 mA steps
        fb = [m for m in drain(bus) if m.arbitration_id == 0x201][-1]
        angle, rpm, ma = struct.unpack(">Hhh", bytes(fb.data)[:6])
        assert ma == 10000 and rpm > 0 and 0 <= angle < 8192
        plant.on_shutdown()
        bus.shutdown()


def test_motor_states_carry_the_oldest_feedback_frames_receive_time(rig: Rig) -> None:
    """Off the lockstep, motor_states are stamped when their feedback arrived (the frame's own
    stamp, on the system clock as the node's), not when the cycle ran; a silent ESC ages them."""
    sent = time.time_ns()
    for esc in (2, 1):
        rig.bus.send(feedback(esc))  # the virtual bus stamps each frame as it is sent: ESC 2's older
    after = time.time_ns()
    rig.t = after + 5 * MS  # the cycle runs 5 ms later
    rig.driver.cycle()
    assert spin_until(rig.executor, lambda: len(rig.motor_states) >= 1, 300)
    first = stamp_ns(rig.motor_states[-1].header.stamp)
    assert sent - 1000 <= first <= after + 1000  # (a float's 0.24 µs at this epoch)
    rig.bus.send(feedback(1))  # ESC 2 silent from here
    rig.t += MS
    rig.driver.cycle()
    assert spin_until(rig.executor, lambda: len(rig.motor_states) >= 2, 300)
    assert stamp_ns(rig.motor_states[-1].header.stamp) == first  # ESC 2's, the older
    # a clock the frames' stamps do not read on (the fixture's 10 s epoch): the cycle's time
    rig.t = 10_000 * MS
    rig.cycle()
    assert spin_until(rig.executor, lambda: len(rig.motor_states) >= 3, 300)
    assert stamp_ns(rig.motor_states[-1].header.stamp) == 10_001 * MS  # (rig.cycle runs a period on)


def test_lockstep_motor_states_carry_the_periods_own_stamp() -> None:
    """sim_rig's lockstep: the driver's cycle after each plant period stamps motor_states with
    that period's stamp, the joint encoders' (in real time, not the driver's later clock), so a
    controller can tell a θ of this period from one of the period before."""
    with ros_session() as (ctx, executor):
        ch = channel()
        bus = [Parameter("interface", value="virtual"), Parameter("channel", value=ch)]
        plant = PlantSimNode(
            context=ctx, parameter_overrides=[Parameter("mode", value="can"), *bus, Parameter("loop", value="none")]
        )
        driver = DriverNode(context=ctx, parameter_overrides=[*bus, Parameter("loop", value="none")])
        plant.after_period = driver.cycle  # as sim_rig wires its lockstep
        for n in (plant, driver):
            executor.add_node(n)
        probe = Probe(ctx, executor)
        joints, motors = probe.record(JointState, "joint_states"), probe.record(JointState, "motor_states")
        assert wait_for_subscribers(executor, plant, "joint_states") and wait_for_subscribers(
            executor, driver, "motor_states"
        )
        for k in range(1, 31):
            plant._on_period()
            assert spin_until(executor, lambda k=k: len(joints) >= k and len(motors) >= k, 500)
        j = [stamp_ns(m.header.stamp) for m in joints]
        m = [stamp_ns(m.header.stamp) for m in motors]
        assert m == j and len(set(j)) == 30
        plant.on_shutdown()
        driver.on_shutdown()


def test_plant_sim_says_when_it_does_not_keep_real_time() -> None:
    """Its loop's periods at explicit start times: a second of 1 ms periods reads OK; a second
    with one 60 ms stall (a throttled real-time thread) reads WARN, with how many came late and
    the longest; as the clock of simulated time it is never behind."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    with ros_session() as (ctx, executor):
        plant = PlantSimNode(context=ctx, parameter_overrides=[Parameter("loop", value="none")])
        executor.add_node(plant)
        diags = Probe(ctx, executor).record(DiagnosticArray, "/diagnostics", 10)
        t = 100.0

        def second(stall: float = 0.0) -> None:
            nonlocal t
            for k in range(1000):
                plant.stats.tick(t)
                t += 1e-3 + (stall if k == 500 else 0.0)
            plant._on_diagnostics()

        second()
        assert plant.behind == ""
        second(stall=0.06)
        assert plant.behind == "1 of the last 1000 periods came late, the longest after 61 ms"
        assert spin_until(executor, lambda: len(diags) >= 2, 300)
        ok, late = diags[0].status[0], diags[1].status[0]
        assert ok.name == late.name == "plant_sim: loop"
        assert ok.level == DiagnosticStatus.OK and ok.message == "running"
        assert late.level == DiagnosticStatus.WARN and late.message == f"behind real time: {plant.behind}"
        assert {kv.key: kv.value for kv in late.values}["deadline_misses"] == "1"
        plant.on_shutdown()
        clock = PlantSimNode(
            context=ctx, parameter_overrides=[Parameter("loop", value="none"), Parameter("publish_clock", value=True)]
        )
        for k in range(100):
            clock.stats.tick(1.0 + 0.1 * k)  # its wall periods are whatever the computer gives
        clock._on_diagnostics()
        assert clock.behind == ""
        clock.on_shutdown()


def test_plant_sim_stamps_periods_made_up_late_a_period_apart() -> None:
    """In real time each period's joint state is stamped a period after the last: periods the loop
    makes up back to back keep the plant's spacing (the guard differentiates the stamps), and
    beyond MAX_CATCH_UP periods behind, or a period run early, the stamp is the clock's now."""
    with ros_session() as (ctx, executor):
        plant = PlantSimNode(context=ctx, parameter_overrides=[Parameter("loop", value="none")])
        executor.add_node(plant)
        states = Probe(ctx, executor).record(JointState, "joint_states")
        assert wait_for_subscribers(executor, plant, "joint_states")
        ms = 1_000_000
        base = 1_800_000_000 * 10**9
        now = [base]
        plant.now_ns = lambda: now[0]  # type: ignore[method-assign]
        runs = [0, 1, 2, 8, 8, 8, 8, 8, 100, 100.5]  # [ms]: on time, 6 ms late and made up, a restart, early
        for t in runs:
            now[0] = base + round(t * ms)
            plant.tick()
        assert spin_until(executor, lambda: len(states) >= len(runs), 500)
        got = [(stamp_ns(m.header.stamp) - base) / ms for m in states]
        assert got == [0, 1, 2, 3, 4, 5, 6, 7, 100, 100.5]
        plant.on_shutdown()


def test_the_late_share_and_the_longest_period_tell_a_loop_behind_real_time() -> None:
    from cdam_common.timing import behind_real_time

    assert behind_real_time(1000, 10, 5.0, 1e-3) == ""  # 1 %: a loaded computer's jitter
    assert behind_real_time(1000, 11, 5.0, 1e-3).startswith("11 of the last 1000 periods came late")
    assert behind_real_time(1000, 0, 20.0, 1e-3) == ""
    assert behind_real_time(1000, 1, 21.0, 1e-3).endswith("the longest after 21 ms")
    assert behind_real_time(0, 0, 0.0, 1e-3) == ""


def test_a_diagnostics_window_counts_its_own_ticks_and_misses() -> None:
    from cdam_common.timing import LoopStats

    stats = LoopStats(1e-3)
    for k in range(10):
        stats.tick(k * 1e-3)
    first = dict(stats.window())
    assert stats.window_ticks == 10 and first["ticks_total"] == "10" and first["deadline_misses"] == "0"
    for t in (0.0125, 0.0135, 0.0145):  # the first of them 3.5 ms after the last: one miss
        stats.tick(t)
    second = dict(stats.window())
    assert stats.window_ticks == 3 and second["ticks_total"] == "13" and second["deadline_misses"] == "1"
    assert dict(stats.window())["deadline_misses"] == "0" and stats.window_ticks == 0


@pytest.mark.parametrize(("controller", "bound"), [("proposed", 1.5), ("ladrc", 1.0), ("fntsmc", 6.0)])
def test_full_stack_over_can_tracks_cycloidal(controller: str, bound: float) -> None:
    with ros_session() as (ctx, executor):
        ch = channel()
        bus = [Parameter("interface", value="virtual"), Parameter("channel", value=ch)]
        plant = PlantSimNode(
            context=ctx,
            parameter_overrides=[
                Parameter("mode", value="can"),
                *bus,
                Parameter("loop", value="none"),
                Parameter("publish_clock", value=True),
            ],
        )
        driver = DriverNode(context=ctx, parameter_overrides=[*bus, Parameter("loop", value="none")])
        driver.now_ns = plant.now_ns
        ctrl = ControllerNode(
            context=ctx,
            cli_args=["--ros-args", "--params-file", str(CONFIG / "controller_retuned.yaml")],
            parameter_overrides=[*sim_time(), Parameter("controller", value=controller)],
        )
        ref = ReferenceNode(context=ctx, parameter_overrides=[*sim_time(), Parameter("lead_time", value=0.0)])
        for n in (plant, driver, ctrl, ref):
            executor.add_node(n)
        probe = Probe(ctx, executor)
        refs = probe.record(JointTrajectory, "reference_sample")
        states = probe.record(JointState, "joint_states")
        assert wait_for_subscribers(executor, ctrl, "torque_command", 1)
        assert wait_for_subscribers(executor, plant, "joint_states", 2)
        for _ in range(5000):
            plant.tick()
            stamp = plant.now_ns()

            def commanded(stamp: int = stamp) -> bool:
                return driver.core.command_received == stamp

            spin_until(executor, commanded, 50)
            driver.cycle()
        assert driver.counts["bus_errors"] == 0 and sum(driver.refused.values()) == 0
        q = {stamp_ns(m.header.stamp): list(m.position) for m in states}
        e = np.degrees(
            np.array(
                [
                    np.array(m.points[0].positions) - q[stamp_ns(m.header.stamp)]
                    for m in refs
                    if stamp_ns(m.header.stamp) in q and stamp_ns(m.header.stamp) > 300 * MS
                ]
            )
        )
        assert len(e) > 4000
        rmse = np.sqrt(np.mean(e**2, axis=0))
        assert np.all(rmse < bound), rmse
        plant.on_shutdown()
        driver.on_shutdown()


def test_driver_yaml_loads() -> None:
    with ros_session() as (ctx, _):
        drv = DriverNode(
            context=ctx,
            cli_args=[
                "--ros-args",
                "--params-file",
                str(CONFIG / "driver.yaml"),
                "-p",
                "interface:=virtual",
                "-p",
                f"channel:={channel()}",
                "-p",
                "loop:=none",
            ],
        )
        g = lambda n: drv.get_parameter(n).value  # noqa: E731
        assert list(g("esc_ids")) == [1, 2] and g("torque_constant") == 0.18
        assert g("command_timeout") == 0.05 and g("feedback_timeout") == 0.1 and g("send_rate_hz") == 1000.0
        drv.on_shutdown()


def test_diagnostics_report_rates_refusals_and_offline(rig: Rig) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    diags = rig.probe.record(DiagnosticArray, "/diagnostics", 10)
    rig.cycle()
    rig.driver._on_diagnostics()
    rig.bus.send(can.Message(arbitration_id=0x201, data=bytes(6), is_extended_id=False))
    for _ in range(120):  # ESC 2 silent past feedback_timeout
        rig.cycle(fb=(1,))
    rig.driver._on_diagnostics()
    assert spin_until(rig.executor, lambda: len(diags) >= 2, 300)
    st = diags[-1].status[0]
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == DiagnosticStatus.ERROR and "joint2" in st.message  # offline
    assert values["offline"] == "joint2" and values["refused_dlc"] == "1"
    assert float(values["frames_out_per_s"]) > 0 and "frames_in_per_s" in values


def test_diagnostics_survive_a_bus_that_never_answered(rig: Rig) -> None:
    """No feedback frame in the first seconds (ESCs powered after the driver): the per-second
    rates read 0, the node keeps running and reports both ESCs offline."""
    from diagnostic_msgs.msg import DiagnosticArray

    diags = rig.probe.record(DiagnosticArray, "/diagnostics", 10)
    for _ in range(3):
        for _ in range(5):
            rig.cycle(fb=())
        rig.driver._on_diagnostics()
    assert spin_until(rig.executor, lambda: len(diags) >= 3, 300)
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert float(values["frames_in_per_s"]) == 0.0 and float(values["frames_out_per_s"]) > 0
    assert values["offline"] == "joint1,joint2"


def test_bytes_that_are_no_joint_state_give_zero_current(rig: Rig) -> None:
    rig.cycle()
    rig.command([0.18, 0.0])
    assert rig.cycle()[1] == 1000
    refused = rig.driver.counts["commands_refused"]
    rig.driver._on_torque(b"\x00\x01\x00\x00not a joint state")
    assert rig.driver.counts["commands_refused"] == refused + 1
    assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0}
    rig.command([0.18, 0.0])  # a valid command again: current again
    assert rig.cycle()[1] == 1000


def test_a_command_flood_gives_at_most_two_frames_per_period(rig: Rig) -> None:
    """10 torque commands per period (10 kHz): the first goes out as it arrives, the rest are
    coalesced into the period's own frame, which carries the latest."""
    rig.cycle()
    drain(rig.bus)
    frames = 0
    for _k in range(20):
        for j in range(10):
            rig.command([0.1 + 0.01 * j, -0.1])
        frames += len([f for f in drain(rig.bus) if f.arbitration_id == 0x200])
        sent = rig.cycle()
        frames += 1 if sent else 0
    assert frames <= 2 * 20 + 1, frames
    assert rig.driver.counts["commands_coalesced"] >= 20 * 9 - 1
    # the last frame carries the latest command: 0.19 N m -> 1.0556 A -> 1056 mA
    rig.command([0.19, -0.1])
    rig.cycle()
    rig.command([0.19, -0.1])
    assert rig.cycle()[1] == 1056


def test_after_a_coalesced_command_the_next_goes_out_as_it_arrives(rig: Rig) -> None:
    """Two commands in one period, then one a period arriving after each cycle (a driver whose
    cycle runs in step with the encoders): each of those goes out at once, none a period late."""
    rig.cycle()
    drain(rig.bus)
    rig.command([0.1, 0.0])
    rig.command([0.2, 0.0])  # coalesced
    assert rig.cycle()[1] == round(0.2 / 0.18 * 1000)  # the period's frame carries it
    for k in range(5):
        rig.command([0.3 + 0.01 * k, 0.0])
        sent = currents(drain(rig.bus))
        assert sent.get(1) == round((0.3 + 0.01 * k) / 0.18 * 1000), (k, sent)
        assert rig.cycle() == {}  # nothing more this period
    assert rig.driver.counts["commands_coalesced"] == 1


def test_destroy_node_stops_the_loop_and_releases_the_bus() -> None:
    """Nodes composed in one process (no executable's shutdown path): destroy_node() leaves no
    loop thread running and the bus closed, after zero current went out."""
    import threading

    with ros_session() as (ctx, _executor):
        ch = channel()
        bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        drv = DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("interface", value="virtual"),
                Parameter("channel", value=ch),
                Parameter("loop", value="thread"),
            ],
        )
        assert any(t.name == "c610-loop" for t in threading.enumerate())
        drv.destroy_node()
        assert not any(t.name == "c610-loop" and t.is_alive() for t in threading.enumerate())
        frames = drain(bus)
        last = currents(frames[-1:])
        assert last[1] == 0 and last[2] == 0
        drv.destroy_node()  # twice is harmless
        bus.shutdown()


def test_a_late_command_is_ignored_while_a_fresher_one_holds(rig: Rig) -> None:
    """A command stamped older than the one in force (or than command_timeout) while that one
    still holds: ignored and counted, the current goes on; the timeout still zeroes."""
    rig.cycle()
    rig.command([0.18, 0.18])
    assert rig.cycle()[1] == 1000
    rig.command([0.36, 0.36], stamp=rig.t - 80 * MS)  # older than command_timeout
    rig.command([0.36, 0.36], stamp=rig.t - 5 * MS)  # older than the command in force
    assert rig.cycle()[1] == 1000
    assert rig.driver.counts["commands_late"] == 2 and rig.driver.counts["commands_refused"] == 0
    for _ in range(60):  # no newer command: the timeout zeroes as before
        sent = rig.cycle()
    assert sent == {1: 0, 2: 0, 3: 0, 4: 0}
    rig.command([0.36, 0.36], stamp=rig.t - 80 * MS)  # stale, and nothing holds: refused
    assert rig.cycle() == {1: 0, 2: 0, 3: 0, 4: 0} and rig.driver.counts["commands_refused"] == 1


@pytest.mark.parametrize("name", ["command_timeout", "feedback_timeout"])
def test_the_safety_timeouts_cannot_be_raised_past_their_bound(rig: Rig, name: str) -> None:
    """A timeout raised to 10 s would keep the last current on for 10 s after the controller died."""
    r = rig.driver.set_parameters([Parameter(name, value=10.0)])[0]
    assert not r.successful
    assert rig.driver.get_parameter(name).value <= 0.2
    assert rig.driver.set_parameters([Parameter(name, value=0.2)])[0].successful
    with ros_session() as (ctx, _), pytest.raises(Exception, match=name):
        DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("interface", value="virtual"),
                Parameter("channel", value=channel()),
                Parameter("loop", value="none"),
                Parameter(name, value=1.0),
            ],
        )


def test_every_lifecycle_transition_over_its_service_and_the_current_in_each_state() -> None:
    """driver_node as a managed node (ros2_control's hardware components): unconfigured sends
    nothing and holds no bus; configure opens it, inactive sends no command frame; activate
    sends; deactivate sends zero and stops, keeping the bus; cleanup closes it; shutdown sends
    zero from any state. Driven through /driver/change_state as `ros2 lifecycle set` would."""
    from lifecycle_msgs.msg import Transition

    with ros_session() as (ctx, executor):
        rig = Rig(ctx, executor, autostart=False)
        driver, bus = rig.driver, rig.bus
        life = Lifecycle(rig.probe, executor, "driver")
        change, state = life.change, life.state

        def command(u: float) -> None:
            rig.command([u, u])

        period = rig.cycle
        zero = {1: 0, 2: 0, 3: 0, 4: 0}
        assert state() == "unconfigured" and driver.bus is None and period() == {}
        assert change(Transition.TRANSITION_CONFIGURE) and state() == "inactive" and driver.bus is not None
        command(0.18)  # inactive: not acted on
        assert driver.counts["commands_while_inactive"] == 1 and period() == {}
        assert change(Transition.TRANSITION_ACTIVATE) and state() == "active"
        period()  # the ESCs report: online
        command(0.18)
        assert period() == {1: 1000, 2: 1000, 3: 0, 4: 0}
        assert change(Transition.TRANSITION_DEACTIVATE) and state() == "inactive"
        assert currents(drain(bus)) == zero  # zero current went out on deactivation
        command(0.18)
        assert period() == {} and driver.bus is not None  # no frame while inactive; the bus kept
        assert change(Transition.TRANSITION_ACTIVATE)
        period()
        command(0.36)
        assert period()[1] == 2000
        assert change(Transition.TRANSITION_DEACTIVATE) and change(Transition.TRANSITION_CLEANUP)
        assert state() == "unconfigured" and driver.bus is None
        assert change(Transition.TRANSITION_CONFIGURE) and change(Transition.TRANSITION_ACTIVATE)
        period()
        command(0.18)
        assert period()[1] == 1000
        assert change(Transition.TRANSITION_ACTIVE_SHUTDOWN) and state() == "finalized"
        assert currents(drain(bus)) == zero and driver.bus is None
        rig.close()


def test_a_driver_that_cannot_open_its_bus_refuses_configure_and_stays_unconfigured() -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    with ros_session() as (ctx, _):
        driver = DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("channel", value="no_such_can9"),
                Parameter("loop", value="none"),
                Parameter("autostart", value=False),
            ],
        )
        assert driver.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert driver._state_machine.current_state[1] == "unconfigured"
        assert "cannot open socketcan bus 'no_such_can9'" in driver.transition_error and driver.bus is None


def test_the_rules_that_may_change_at_run_time_are_the_ones_the_core_reads_live() -> None:
    """driver_node's schema says which parameters are live; the core reads exactly those on
    every use (cdam_driver.core.LIVE): a rule declared read-only there, or live here only, would
    be a change that never takes effect, or one refused although the core would follow it."""
    from cdam_common.schema import live_names
    from cdam_driver.core import DEFAULT_RULES, LIVE
    from cdam_driver.driver_node import DriverParameters

    assert sorted(live_names(DriverParameters)) == sorted(LIVE)
    d = DriverParameters()
    assert {k: getattr(d, k) for k in LIVE} == DEFAULT_RULES


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("esc_ids", [0, 2], r"esc_ids: each in \[1, 8\]"),
        ("direction", [1, -2], r"direction: each in \[-1, 1\]"),
        ("transmission_ratio", [1.0, math.nan], "transmission_ratio: two finite numbers"),
        ("joints", ["a", "a"], "joints: distinct names"),
        ("interface", "usb", "interface: 'usb' is not one of socketcan, virtual, inprocess"),
        ("loop", "fast", "loop: 'fast' is not one of thread, timer, none"),
    ],
)
def test_driver_node_refuses_a_malformed_setting_naming_it(name: str, value: object, message: str) -> None:
    with ros_session() as (ctx, _), pytest.raises(ValueError, match=message):
        DriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("interface", value="virtual"),
                Parameter("channel", value="schema"),
                Parameter("loop", value="none"),
                Parameter(name, value=value),
            ],
        )


def test_a_dds_write_that_blocks_holds_up_no_frame_and_a_stale_command_still_ends_in_zero(rig: Rig) -> None:
    """FastDDS can block a write for ~335 ms while a new reader joins (docs/realtime.md): the
    driver's periods go on meanwhile, their frames on the bus, zero once the command is stale,
    and the motor states held up go out after, in order."""
    import threading

    entered, release = threading.Event(), threading.Event()
    real = rig.driver.writer.write

    def blocking(publisher: object, raw: bytes, message: object) -> str:
        entered.set()
        assert release.wait(10.0)
        return real(publisher, raw, message)

    from cdam_control.bag_recorder_node import RECORD_QOS

    recorded = rig.probe.record(JointState, "motor_states", RECORD_QOS)  # deep, as a recorder's
    assert spin_until(rig.executor, lambda: rig.driver.pub_motor.get_subscription_count() == 2, 500)
    rig.cycle()
    rig.command([0.18, 0.18])
    rig.driver.writer.write = blocking
    assert rig.cycle()[1] == 1000  # its motor_states write blocks on the writer's thread
    assert entered.wait(5.0)
    t0, first_zero = rig.t, None
    for _ in range(60):
        sent = rig.cycle()  # a frame every period, the write still blocked
        assert sent, "no frame in a period"
        if first_zero is None and sent == {1: 0, 2: 0, 3: 0, 4: 0}:
            first_zero = rig.t
    assert first_zero is not None and first_zero - t0 <= 50 * MS + 2 * MS
    assert not release.is_set() and rig.driver.writer.pending >= 59
    n = len(recorded)
    release.set()
    assert spin_until(rig.executor, lambda: len(recorded) >= n + 61, 500)
    stamps = [stamp_ns(m.header.stamp) for m in recorded[n:]]
    assert stamps == sorted(stamps) and rig.driver.writer.dropped == 0


def test_joint_states_from_the_motor_side_are_exact_cdr_that_a_strict_reader_takes(rig: Rig) -> None:
    """rclpy's serialize_message pads a JointState with an empty array past its CDR; the
    driver's template (position and velocity, no effort) must not carry those bytes into bags."""
    from rosbags.typesys import Stores, get_typestore

    with ros_session() as (ctx, executor):
        r = Rig(ctx, executor, publish_joint_states=True)
        raws: list[bytes] = []
        r.probe.node.create_subscription(JointState, "joint_states", raws.append, SENSOR_QOS, raw=True)
        assert spin_until(executor, lambda: r.driver.pub_joints.get_subscription_count() == 1, 500)
        for _ in range(3):
            r.cycle()
        assert spin_until(executor, lambda: len(raws) >= 1, 500)
        msg = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(raws[-1], "sensor_msgs/msg/JointState")
        assert list(msg.name) == ["joint1", "joint2"] and len(msg.position) == 2 and len(msg.effort) == 0
        r.close()
