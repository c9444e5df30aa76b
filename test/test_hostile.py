"""Hostile and careless input to the controller, driven in-process in simulated time (the node's
callbacks called directly, its torque publisher recorded): references that jump or run too fast,
very long trajectories, and hypothesis over sequences of joint states, clock steps and
trajectories. The serialized-trajectory reader against rclpy's own deserialisation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cdam_common.node import set_stamp
from cdam_control.bag import parse_trajectory, trajectory_size
from cdam_control.controller_node import ControllerNode
from cdam_control.supervisor import Supervisor
from test.rosutil import RETUNED, ros_session

MS = 1_000_000
HOLD = [-0.6, 0.6]


class Recorder:
    def __init__(self) -> None:
        self.msgs: list[tuple[int, list[float]]] = []

    def publish(self, raw: bytes) -> None:  # the controller publishes serialized messages
        msg = deserialize_message(raw, JointState)
        self.msgs.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, list(msg.effort)))


class Driven:
    """A controller whose time, joint states and trajectories the test hands it directly."""

    def __init__(self, ctx: Any, **params: Any) -> None:
        overrides = [Parameter("use_sim_time", value=True), *(Parameter(k, value=v) for k, v in params.items())]
        self.node = ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=overrides)
        self.torque = Recorder()
        self.node.pub_torque = self.torque  # type: ignore[assignment]
        self.clock = self.node.get_clock()
        self.clock._set_ros_time_is_active(True)
        self.now = 1000 * MS
        self.set_clock(self.now)

    def set_clock(self, ns: int) -> None:
        self.now = ns
        self.clock.set_ros_time_override(Time(nanoseconds=ns, clock_type=self.clock.clock_type))

    def state(self, stamp: int, q: list[float] = HOLD, advance: bool = True) -> None:
        if advance:
            self.set_clock(stamp)
        m = JointState()
        set_stamp(m.header.stamp, stamp)
        m.name = ["joint1", "joint2"]
        m.position = list(q)
        self.node._on_joint_states(serialize_message(m))  # as the raw subscription hands it

    def ticks(self, n: int, q: list[float] = HOLD) -> None:
        for _ in range(n):
            self.state(self.now + MS, q)

    def trajectory(self, msg: JointTrajectory) -> None:
        self.node._on_trajectory(serialize_message(msg))
        self.node._traj_job.result(timeout=30)


def trajectory(
    times: list[float], pos: list[list[float]], stamp: int = 0, vel: list[list[float]] | None = None
) -> JointTrajectory:
    m = JointTrajectory()
    set_stamp(m.header.stamp, stamp)
    m.joint_names = ["joint1", "joint2"]
    for k, (t, p) in enumerate(zip(times, pos, strict=True)):
        pt = JointTrajectoryPoint(positions=[float(v) for v in p])
        if vel is not None:
            pt.velocities = [float(v) for v in vel[k]]
        sec = math.floor(t)
        pt.time_from_start.sec, pt.time_from_start.nanosec = sec, round((t - sec) * 1e9)
        m.points.append(pt)
    return m


def cycloid(n: int, spacing: float = 0.01) -> tuple[list[float], np.ndarray]:
    t = np.arange(n) * spacing
    x = t / t[-1]
    q = np.array(HOLD) + 0.5 * (x - np.sin(2 * np.pi * x) / (2 * np.pi))[:, None]
    return t.tolist(), q


@pytest.fixture
def driven():
    with ros_session() as (ctx, _):
        d = Driven(ctx)
        d.ticks(5)
        yield d


def test_the_node_publishes_the_supervisors_torques_bit_for_bit() -> None:
    """What the node sends through its serialized path is exactly what the supervisor computes
    for the same joint states (the wire adds and loses nothing)."""
    with ros_session() as (ctx, _):
        d = Driven(ctx)
        ref = Supervisor(d.node.cfg, max_lead_ns=d.node.sup.max_lead_ns)
        want = []
        for k in range(300):
            stamp = d.now + MS
            q = [HOLD[0] + 0.05 * math.sin(0.01 * k), HOLD[1] - 0.03 * math.cos(0.02 * k) + 1e-17 * k]
            d.state(stamp, q)
            cmd = ref.on_joint_state(stamp, ["joint1", "joint2"], q, stamp)
            assert cmd is not None
            want.append((cmd.stamp, cmd.u.tolist()))
        assert d.torque.msgs == want
        assert any(u != [0.0, 0.0] for _, u in want)


def test_a_joint_state_that_cannot_be_read_gives_zero_torque(driven: Driven) -> None:
    """Bytes on joint_states that are no JointState (a raw publisher): refused, zero torque, and
    the next good state is ticked."""
    before = driven.node.counts["rejected_joint_states"]
    driven.node._on_joint_states(b"\x00\x01\x00\x00garbage")
    assert driven.node.counts["rejected_joint_states"] == before + 1
    assert driven.torque.msgs[-1][1] == [0.0, 0.0]
    ticks = driven.node.counts["ticks"]
    driven.ticks(3)
    assert driven.node.counts["ticks"] > ticks


@pytest.mark.parametrize(
    ("case", "reason"),
    [
        ("first point at 0, stamped a year ahead, elsewhere", "away from the reference in force"),
        ("points 1 ns and 1 rad apart", "above max_velocity"),
        ("one point 1 ms ahead and 3.1 rad away", "above max_velocity"),
        ("velocities of 50 rad/s", "above max_velocity"),
    ],
)
def test_references_that_would_jump_are_refused(driven: Driven, case: str, reason: str) -> None:
    if case == "first point at 0, stamped a year ahead, elsewhere":
        msg = trajectory([0.0, 1.0], [[0.0, 0.0], [0.1, 0.1]], stamp=driven.now + 365 * 86400 * 10**9)
    elif case == "points 1 ns and 1 rad apart":
        msg = trajectory([0.0, 1e-9], [HOLD, [HOLD[0] + 1.0, HOLD[1]]])
    elif case == "one point 1 ms ahead and 3.1 rad away":
        msg = trajectory([1e-3], [[2.5, 0.6]])
    else:
        msg = trajectory([0.0, 1.0], [HOLD, HOLD], vel=[[0.0, 0.0], [50.0, 0.0]])
    before = driven.node.counts["rejected_trajectories"]
    driven.trajectory(msg)
    driven.ticks(3)
    assert driven.node.counts["rejected_trajectories"] == before + 1
    assert driven.node.sup.traj is None  # the hold is kept
    u = np.array([e for _, e in driven.torque.msgs[-3:]])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.8)
    assert driven.node.sup.last_ref.tolist() == pytest.approx(HOLD, abs=1e-3)


def test_a_trajectory_already_under_way_is_joined_from_the_hold(driven: Driven) -> None:
    """A trajectory stamped 10 s before the tick that takes it (a controller started, or
    activated, after reference_node published it): joined from the hold without a jump, over
    JOIN_TIMES' first segment its rate limits allow, then followed in its own time."""
    driven.set_clock(30_000 * MS)
    driven.ticks(5)
    t, q = cycloid(2001)  # 20 s from HOLD to HOLD + 0.5 rad
    stamp = driven.now - 10_000 * MS
    driven.trajectory(trajectory(t, q.tolist(), stamp=stamp))
    rejected, joined = driven.node.counts["rejected_trajectories"], driven.node.counts["joined_trajectories"]
    refs = []
    for _ in range(1500):
        driven.ticks(1)
        refs.append(driven.node.sup.last_ref.copy())
    assert driven.node.counts["rejected_trajectories"] == rejected
    assert driven.node.counts["joined_trajectories"] == joined + 1
    r = np.array(refs)
    assert r[0].tolist() == pytest.approx(HOLD, abs=1e-3)  # from the hold
    assert np.max(np.abs(np.diff(r, axis=0))) < 2e-3  # no jump: under 2 rad/s at 1 kHz
    own = [np.interp((driven.now - stamp) * 1e-9, t, q[:, j]) for j in range(2)]
    assert r[-1].tolist() == pytest.approx(own, abs=1e-6)  # on the trajectory, in its own time
    u = np.array([e for _, e in driven.torque.msgs[-1500:]])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.8)


def test_a_trajectory_that_starts_at_the_reference_is_followed(driven: Driven) -> None:
    t, q = cycloid(201)
    driven.trajectory(trajectory(t, q.tolist()))  # stamp 0: start now; 2 s long
    driven.ticks(2100)
    assert driven.node.sup.traj is not None and driven.node.counts["rejected_trajectories"] == 0
    np.testing.assert_allclose(driven.node.sup.last_ref, q[-1], atol=1e-9)  # held at the last point


def test_a_100000_point_trajectory_is_taken_off_the_control_path(driven: Driven) -> None:
    """1000 s at 100 Hz: parsed on the trajectory thread (not in the executor's callback),
    then sampled like any other."""
    t, q = cycloid(100_000)
    msg = trajectory(t, q.tolist())
    raw = serialize_message(msg)
    driven.node._on_trajectory(raw)  # returns at once: the work is queued
    driven.node._traj_job.result(timeout=60)
    driven.ticks(2)
    traj = driven.node.sup.traj
    assert traj is not None and len(traj.times) == 100_000
    np.testing.assert_allclose(traj.positions, q, atol=0)
    np.testing.assert_allclose(traj.times, t, atol=1e-9)


# --- the serialized-trajectory reader -------------------------------------------------------

point = st.builds(
    lambda pos, vel, acc, t: (pos, vel, acc, t),
    st.lists(st.floats(allow_nan=False, width=64), min_size=0, max_size=4),
    st.lists(st.floats(allow_nan=False), min_size=0, max_size=3),
    st.lists(st.floats(allow_nan=False), min_size=0, max_size=3),
    st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999)),
)


@st.composite
def trajectories(draw: Any) -> JointTrajectory:
    m = JointTrajectory()
    m.header.stamp.sec = draw(st.integers(0, 2**31 - 1))
    m.header.stamp.nanosec = draw(st.integers(0, 999_999_999))
    m.joint_names = draw(st.lists(st.text(min_size=0, max_size=5), max_size=3))
    if draw(st.booleans()):  # uniform points: the byte-matrix path
        pos_n, vel_n, acc_n = draw(st.integers(0, 4)), draw(st.integers(0, 3)), draw(st.integers(0, 3))
        n = draw(st.integers(0, 40))
        rows = [
            (
                [float(draw(st.floats(allow_nan=False))) for _ in range(pos_n)],
                [1.5 * i] * vel_n,
                [-2.0 * i] * acc_n,
                (i, i * 1000),
            )
            for i in range(n)
        ]
    else:
        rows = draw(st.lists(point, max_size=12))
    for pos, vel, acc, (sec, nsec) in rows:
        p = JointTrajectoryPoint(positions=pos, velocities=vel, accelerations=acc)
        p.time_from_start.sec, p.time_from_start.nanosec = sec, nsec
        m.points.append(p)
    return m


@given(trajectories())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_trajectory_reader_matches_rclpy(msg: JointTrajectory) -> None:
    raw = serialize_message(msg)
    msg = deserialize_message(raw, JointTrajectory)  # what is on the wire (C strings end at a NUL)
    c = parse_trajectory(raw)
    assert c.stamp == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    assert c.joint_names == list(msg.joint_names)
    assert len(c.times) == len(msg.points)
    for k, p in enumerate(msg.points):
        assert list(map(float, c.positions[k])) == list(p.positions)
        assert list(map(float, c.velocities[k])) == list(p.velocities)
        assert list(map(float, c.accelerations[k])) == list(p.accelerations)
        assert c.times[k] == pytest.approx(p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec, abs=1e-9)


_STRICT = get_typestore(Stores.ROS2_JAZZY)


@given(trajectories())
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_a_trajectory_cut_at_its_size_is_the_whole_message_and_a_strict_reader_takes_it(msg: JointTrajectory) -> None:
    raw = serialize_message(msg)  # may run past the CDR (rmw_fastrtps's estimate)
    exact = raw[: trajectory_size(raw)]
    msg = deserialize_message(raw, JointTrajectory)  # what is on the wire (C strings end at a NUL)
    strict = _STRICT.deserialize_cdr(exact, "trajectory_msgs/msg/JointTrajectory")
    assert list(strict.joint_names) == list(msg.joint_names) and len(strict.points) == len(msg.points)
    for p, q in zip(strict.points, msg.points, strict=True):
        assert [list(p.positions), list(p.velocities), list(p.accelerations), list(p.effort)] == [
            list(q.positions),
            list(q.velocities),
            list(q.accelerations),
            list(q.effort),
        ]
        assert (p.time_from_start.sec, p.time_from_start.nanosec) == (q.time_from_start.sec, q.time_from_start.nanosec)


@given(
    st.lists(
        st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=9), max_size=4
    ),  # rcl's strings end at a NUL
    st.tuples(*(st.integers(0, 4) for _ in range(3))),
    st.integers(0, (2**31 - 1) * 1_000_000_000),
)
@settings(max_examples=200, deadline=None)
def test_a_joint_state_template_is_the_exact_cdr_a_strict_reader_writes_back(
    names: list[str], sizes: tuple[int, int, int], stamp: int
) -> None:
    from cdam_common.wire import joint_state_template

    arrays = [[0.25 * k - i for k in range(n)] for i, n in enumerate(sizes)]
    raw = joint_state_template(names, *sizes).fill(stamp, *(a for a in arrays if a))
    strict = _STRICT.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    assert bytes(_STRICT.serialize_cdr(strict, "sensor_msgs/msg/JointState")) == raw  # not a byte more or less
    assert list(strict.name) == names and strict.header.frame_id == ""
    assert strict.header.stamp.sec * 1_000_000_000 + strict.header.stamp.nanosec == stamp
    assert [list(strict.position), list(strict.velocity), list(strict.effort)] == arrays
    rclpy_msg = deserialize_message(raw, JointState)
    assert list(rclpy_msg.name) == names and list(rclpy_msg.effort) == arrays[2]


@given(st.binary(max_size=200))
@settings(max_examples=300, deadline=None)
def test_trajectory_reader_refuses_garbage_with_value_error(raw: bytes) -> None:
    try:
        parse_trajectory(raw)
    except ValueError:
        pass


# --- sequences ------------------------------------------------------------------------------


class ControllerUnderFire(RuleBasedStateMachine):
    """Whatever the sequence of joint states (good, future, past, NaN), clock steps and
    trajectories (good, jumping, malformed), every torque is finite and within the limit, and a
    run of correctly stamped states after it is ticked: one bad input never locks the arm out."""

    def __init__(self) -> None:
        super().__init__()
        self.session = ros_session()
        ctx, _ = self.session.__enter__()
        self.d = Driven(ctx)

    def teardown(self) -> None:
        self.session.__exit__(None, None, None)

    @initialize()
    def start(self) -> None:
        self.d.ticks(3)

    @rule(n=st.integers(1, 20))
    def good_states(self, n: int) -> None:
        self.d.ticks(n)

    @rule(lead_s=st.floats(0.06, 1e7))
    def future_state(self, lead_s: float) -> None:
        self.d.state(self.d.now + round(lead_s * 1e9), advance=False)

    @rule(back_ms=st.integers(0, 5000))
    def old_state(self, back_ms: int) -> None:
        self.d.state(self.d.now - back_ms * MS, advance=False)

    @rule(value=st.sampled_from([math.nan, math.inf, -math.inf]))
    def non_finite_state(self, value: float) -> None:
        self.d.state(self.d.now + MS, [value, 0.6])

    @rule(back_ms=st.integers(1, 10_000))
    def clock_steps_back(self, back_ms: int) -> None:
        self.d.set_clock(max(self.d.now - back_ms * MS, MS))

    @rule(
        offset=st.floats(-0.5, 0.5),
        duration=st.floats(1e-9, 5.0),
        stamp_shift_s=st.floats(-20.0, 20.0),
        n=st.integers(1, 50),
    )
    def trajectory(self, offset: float, duration: float, stamp_shift_s: float, n: int) -> None:
        t = np.linspace(0.0, duration, n).tolist() if n > 1 else [duration]
        q = [[HOLD[0] + offset * k / n, HOLD[1]] for k in range(n)]
        stamp = max(0, self.d.now + round(stamp_shift_s * 1e9))
        self.d.trajectory(trajectory(t, q, stamp=stamp))

    @rule(raw=st.binary(max_size=64))
    def malformed_trajectory(self, raw: bytes) -> None:
        self.d.node._on_trajectory(raw)
        self.d.node._traj_job.result(timeout=30)

    @invariant()
    def torques_finite_and_limited(self) -> None:
        for _, e in self.d.torque.msgs[-50:]:
            assert all(math.isfinite(v) and abs(v) <= 1.8 for v in e)

    @invariant()
    def not_locked_out(self) -> None:
        before = self.d.node.counts["ticks"]
        self.d.ticks(3)
        assert self.d.node.counts["ticks"] == before + 3, self.d.node.counts


ControllerUnderFire.TestCase.settings = settings(
    max_examples=15, stateful_step_count=12, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
test_controller_under_fire = ControllerUnderFire.TestCase


# --- round two: stamps, parameters, safety rules ---------------------------------------------


def _raw_state(sec: int, nanosec: int, names: list[str], q: list[float]) -> bytes:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.name, m.position = names, q
    return serialize_message(m)


@pytest.mark.parametrize(
    ("names", "q"),
    [
        (["joint1", "joint2"], [math.nan, 0.6]),
        (["joint1"], [0.1]),
        (["joint1", "joint2"], [0.1]),
        (["joint1", "joint2"], [-0.6, 0.6]),  # valid, but the stamp is not
    ],
)
def test_a_non_normalised_stamp_is_refused_and_the_zero_is_stamped_by_the_clock(
    driven: Driven, names: list[str], q: list[float]
) -> None:
    """sec = 2^31-1, nanosec = 2^32-1 on an invalid (or valid) joint state: the node replies zero
    torque stamped with its own clock, and keeps running (it used to raise struct.error)."""
    before = driven.node.counts["rejected_joint_states"]
    driven.node._on_joint_states(_raw_state(2**31 - 1, 2**32 - 1, names, q))
    assert driven.node.counts["rejected_joint_states"] == before + 1
    stamp, u = driven.torque.msgs[-1]
    assert u == [0.0, 0.0] and stamp == driven.now
    ticks = driven.node.counts["ticks"]
    driven.ticks(3)
    assert driven.node.counts["ticks"] == ticks + 3


def test_a_state_timeout_fix_holds_though_every_state_was_stale(driven: Driven) -> None:
    """state_timeout set below the delivery latency makes every state stale; setting it back must
    hold at once (it used to wait for a tick that stale states never give)."""
    assert driven.node.set_parameters([Parameter("state_timeout", value=1e-4)])[0].successful
    for _ in range(20):
        driven.set_clock(driven.now + MS)
        driven.state(driven.now - 2 * MS, advance=False)  # 2 ms old: stale at 0.1 ms
    assert driven.torque.msgs[-1][1] == [0.0, 0.0] and driven.node.counts["stale"] >= 15
    assert driven.node.set_parameters([Parameter("state_timeout", value=0.02)])[0].successful
    assert driven.node.cfg.state_timeout == 0.02
    ticks = driven.node.counts["ticks"]
    for _ in range(20):
        driven.set_clock(driven.now + MS)
        driven.state(driven.now - 2 * MS, advance=False)
    assert driven.node.counts["ticks"] == ticks + 20
    assert driven.node.sup.fault == ""  # the law runs: no zero command


def test_a_switch_request_is_held_to_the_interval_in_force_before_it(driven: Driven) -> None:
    """Setting switch_min_interval (and switch_blend) in the same request as a switch must not
    lift the bound that request is checked against."""
    assert driven.node.set_parameters([Parameter("controller", value="ladrc")])[0].successful
    driven.ticks(30)  # 30 ms later: inside the 0.25 s in force
    r = driven.node.set_parameters_atomically(
        [
            Parameter("controller", value="fntsmc"),
            Parameter("switch_min_interval", value=0.02),
            Parameter("switch_blend", value=0.0),
        ]
    )
    assert not r.successful and "switch_min_interval (0.25 s)" in r.reason
    assert driven.node.get_parameter("switch_min_interval").value == 0.25
    r = driven.node.set_parameters([Parameter("switch_min_interval", value=0.0)])[0]
    assert not r.successful  # no interval below 20 ms
    driven.ticks(250)
    assert driven.node.set_parameters([Parameter("controller", value="fntsmc")])[0].successful


def test_one_early_stamp_does_not_lock_out_the_states_after_it(driven: Driven) -> None:
    """A state stamped 45 ms ahead (within the default max_stamp_lead) is taken; the correctly
    stamped states after it are taken too (they used to be refused for 45 ms, past the 20 ms
    watchdog); a repeat of it is refused."""
    driven.state(driven.now + 45 * MS, advance=False)
    driven.state(driven.now + 45 * MS, advance=False)
    rejected = driven.node.counts["rejected_joint_states"]
    zeros = driven.node.counts["zero_torque"]
    ticks = driven.node.counts["ticks"]
    driven.ticks(60)
    assert driven.node.counts["ticks"] == ticks + 60
    assert driven.node.counts["rejected_joint_states"] == rejected and driven.node.counts["zero_torque"] == zeros
    assert rejected >= 1  # the repeat
    r = driven.node.set_parameters([Parameter("max_stamp_lead", value=10.0)])[0]
    assert not r.successful and driven.node.get_parameter("max_stamp_lead").value == 0.05


def test_state_timeout_is_bounded_as_a_safety_function(driven: Driven) -> None:
    assert not driven.node.set_parameters([Parameter("state_timeout", value=10.0)])[0].successful
    assert driven.node.cfg.state_timeout == 0.02


PARAMETER_VALUES: dict[str, list[Any]] = {  # inside and outside every bound
    "state_timeout": [1e-4, 0.005, 0.02, 0.1, 0.2, 0.5, 10.0, -1.0],
    "max_stamp_lead": [0.0, 0.01, 0.05, 0.2, 1.0, 10.0],
    "switch_min_interval": [0.0, 0.01, 0.02, 0.1, 0.25, 5.0],
    "switch_blend": [0.0, 0.01, 0.05, 1.0, 10.0],
    "controller": ["proposed", "ladrc", "fntsmc", "pid"],
}


class ParametersUnderFire(RuleBasedStateMachine):
    """Whatever sequence of parameter requests (single or atomic, valid or not) and joint states:
    the safety rules stay in force. Every value in force is within its bound, a change that was
    accepted is in force at once, and no two switches are closer than the interval in force
    before the second."""

    def __init__(self) -> None:
        super().__init__()
        self.session = ros_session()
        ctx, _ = self.session.__enter__()
        self.d = Driven(ctx)
        self.switch_times: list[tuple[int, float]] = []

    def teardown(self) -> None:
        self.session.__exit__(None, None, None)

    @initialize()
    def start(self) -> None:
        self.d.ticks(3)

    @rule(n=st.integers(1, 120))
    def good_states(self, n: int) -> None:
        self.d.ticks(n)

    @rule(changes=st.dictionaries(st.sampled_from(sorted(PARAMETER_VALUES)), st.integers(0, 100), min_size=1))
    def request(self, changes: dict[str, int]) -> None:
        node = self.d.node
        params = [Parameter(n, value=PARAMETER_VALUES[n][k % len(PARAMETER_VALUES[n])]) for n, k in changes.items()]
        gap_before = node.get_parameter("switch_min_interval").value
        law_before = (node.sup.pending[0] if node.sup.pending else node.cfg).controller
        r = node.set_parameters_atomically(params)
        if r.successful:
            for p in params:
                assert node.get_parameter(p.name).value == p.value
            if "state_timeout" in changes:
                assert node.cfg.state_timeout == node.get_parameter("state_timeout").value  # in force now
            now_law = (node.sup.pending[0] if node.sup.pending else node.cfg).controller
            if now_law != law_before:
                self.switch_times.append((self.d.now, gap_before))

    @invariant()
    def bounds_hold(self) -> None:
        g = self.d.node.get_parameter
        assert 0 < g("state_timeout").value <= 0.2 and self.d.node.cfg.state_timeout <= 0.2
        assert 0 <= g("max_stamp_lead").value <= 0.2 and self.d.node.sup.max_lead_ns <= 200 * MS
        assert g("switch_min_interval").value >= 0.02

    @invariant()
    def switches_are_spaced(self) -> None:
        for (t0, _), (t1, gap) in zip(self.switch_times, self.switch_times[1:], strict=False):
            assert (t1 - t0) * 1e-9 >= gap

    @invariant()
    def torques_finite_and_limited(self) -> None:
        for _, e in self.d.torque.msgs[-50:]:
            assert all(math.isfinite(v) and abs(v) <= 1.8 for v in e)


ParametersUnderFire.TestCase.settings = settings(
    max_examples=15, stateful_step_count=15, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
test_parameters_under_fire = ParametersUnderFire.TestCase


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"torque_limit": [1e9, 1e9], "reference": "multisine"}, r"torque_limit: each in \(0, 18\]"),
        ({"torque_limit": [0.0, 1.8]}, "torque_limit: each in"),
        ({"repetitions": 1_000_000_000}, "at most 200,000 in one trajectory"),
    ],
)
def test_reference_node_refuses_what_no_controller_could_follow(params: dict[str, Any], message: str) -> None:
    from cdam_control.reference_node import ReferenceNode

    with ros_session() as (ctx, _), pytest.raises(ValueError, match=message):
        ReferenceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_a_joint_state_naming_thousands_of_joints_is_refused_before_its_names_are_read(driven: Driven) -> None:
    before = driven.node.counts["rejected_joint_states"]
    driven.node._on_joint_states(_raw_state(1, 0, [""] * 60_000, [0.0] * 60_000))
    assert driven.node.counts["rejected_joint_states"] == before + 1
    assert driven.torque.msgs[-1][1] == [0.0, 0.0] and "joint names; at most 64" in driven.node.sup.fault


def test_a_trajectory_of_too_many_points_is_refused_before_it_is_parsed(driven: Driven) -> None:
    t, q = cycloid(200_001)
    before = driven.node.counts["rejected_trajectories"]
    driven.trajectory(trajectory(t, q.tolist()))
    assert driven.node.counts["rejected_trajectories"] == before + 1 and driven.node.sup.traj is None


def test_a_flood_of_parameter_requests_is_bounded_before_it_is_validated(driven: Driven) -> None:
    """500 requests took the control thread's time (the loop fell to 732-846 ticks/s): past a
    burst of 20, at most 10 a second are validated; the rest are refused at once, nothing changed."""
    results = []
    for k in range(500):  # one a tick: 1000 per second
        results.append(driven.node.set_parameters([Parameter("max_velocity", value=5.0 + k * 1e-3)])[0])
        driven.ticks(1)
    ok = [k for k, r in enumerate(results) if r.successful]
    assert ok[:20] == list(range(20)) and len(ok) == 20 + 4  # the burst, then 10 per second
    refused = [r.reason for r in results if not r.successful]
    assert all("more than 10 requests per second" in why for why in refused)
    assert driven.node.counts["refused_parameter_requests"] == len(refused)
    assert driven.node.get_parameter("max_velocity").value == pytest.approx(5.0 + ok[-1] * 1e-3)


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("repetitions", 0, "repetitions"),
        ("start", [0.1], "start: two finite numbers"),
        ("amplitude", [0.1, math.nan], "amplitude: two finite numbers"),
        ("joints", ["only"], "joints: two distinct names, none empty"),
        ("joint_lower", [-1.0], "joint_lower: two finite numbers"),
        ("band", [0.2], "band: two finite numbers"),
    ],
)
def test_reference_node_refuses_a_malformed_setting_naming_it(name: str, value: object, message: str) -> None:
    from rclpy.exceptions import ParameterException

    from cdam_control.reference_node import ReferenceNode

    with ros_session() as (ctx, _), pytest.raises((ValueError, ParameterException), match=message):
        ReferenceNode(context=ctx, parameter_overrides=[Parameter(name, value=value)])


def test_motor_states_that_cannot_be_read_are_refused_and_the_law_never_runs_without_them() -> None:
    """A motor-side law (the composite) fed bytes on motor_states that are no JointState: each is
    refused and counted; the last good reading serves while it is within state_timeout, then the
    ticks give zero torque (never the link-side law), and a good reading resumes the law."""
    import rclpy

    with ros_session() as (ctx, _):
        helper = rclpy.create_node("motor_states_source", context=ctx)
        helper.create_publisher(JointState, "motor_states", 10)  # activate looks for a publisher
        d = Driven(ctx, controller="composite")
        node = d.node

        def motor(stamp: int, theta: list[float] = HOLD) -> None:
            m = JointState()
            set_stamp(m.header.stamp, stamp)
            m.name, m.position = ["joint1", "joint2"], list(theta)
            node._on_motor_states(serialize_message(m))

        off = [HOLD[0] + 0.02, HOLD[1] - 0.02]  # away from the reference (the first state): an error
        for k in range(10):
            motor(d.now + MS)
            d.ticks(1, HOLD if k == 0 else off)
        assert node.sup.ctrl.name == "composite" and node.counts["stale_motor_states"] == 0
        assert d.torque.msgs[-1][1] != [0.0, 0.0]
        for k in range(30):  # only garbage from here on: 30 ms > state_timeout (20 ms)
            node._on_motor_states(b"\x00\x01\x00\x00garbage" if k % 2 else b"")
            d.ticks(1, off)
        assert node.counts["rejected_motor_states"] == 30
        stale = node.counts["stale_motor_states"]
        assert 5 <= stale <= 12, stale  # the last good reading served for state_timeout, not longer
        assert d.torque.msgs[-1][1] == [0.0, 0.0]
        motor(d.now + MS)
        d.ticks(1, off)  # the law restarts, holding the arm where it is now (off)
        assert node.counts["stale_motor_states"] == stale and node.sup.fault == ""
        motor(d.now + MS)
        d.ticks(1, [off[0] + 0.02, off[1] - 0.02])  # and acts on the next error
        assert d.torque.msgs[-1][1] != [0.0, 0.0]
        helper.destroy_node()


def test_motor_states_velocities_are_read_and_a_malformed_array_refused() -> None:
    """The node hands the supervisor each motor_states' velocities (to carry θ to the joint
    state's stamp); one whose velocity array does not match its names is refused, named."""
    import rclpy

    with ros_session() as (ctx, _):
        helper = rclpy.create_node("motor_states_source", context=ctx)
        helper.create_publisher(JointState, "motor_states", 10)
        d = Driven(ctx, controller="composite")
        node = d.node

        def motor(stamp: int, velocity: list[float]) -> None:
            m = JointState()
            set_stamp(m.header.stamp, stamp)
            m.name, m.position, m.velocity = ["joint2", "joint1"], [HOLD[1], HOLD[0]], velocity
            node._on_motor_states(serialize_message(m))

        motor(d.now, [-0.5, 1.5])
        assert node.sup.last_motor == (d.now, HOLD, [1.5, -0.5])
        np.testing.assert_allclose(node.sup.motor_angle(d.now + MS), [HOLD[0] + 1.5e-3, HOLD[1] - 0.5e-3])
        seen: list[str] = []
        node.sup.log = lambda kind, text: seen.append(text)
        motor(d.now + MS, [1.0])
        assert node.counts["rejected_motor_states"] == 1 and node.sup.last_motor[0] == d.now
        assert seen == ["motor_states refused: 2 names but 1 velocities"]
        motor(d.now + 2 * MS, [])
        assert node.sup.last_motor == (d.now + 2 * MS, HOLD, None)
        helper.destroy_node()
