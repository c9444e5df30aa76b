"""The 1 kHz path's serialized messages (cdam_control.bag): the joint-state reader against rclpy's
deserialisation, whatever the layout and in any order of layouts; the templates against rclpy."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from cdam_common.wire import JointStateReader, joint_state_template
from cdam_control.bag import (
    reference_template,
    state_template,
)
from cdam_control.controllers import SIGNALS

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
text = st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12)


@st.composite
def joint_states(draw: st.DrawFn) -> JointState:
    m = JointState()
    m.header.stamp.sec = draw(st.integers(-(2**31), 2**31 - 1))
    m.header.stamp.nanosec = draw(st.integers(0, 999_999_999))
    m.header.frame_id = draw(text)
    m.name = draw(st.lists(text, max_size=4))
    m.position = draw(st.lists(floats, max_size=4))
    m.velocity = draw(st.lists(floats, max_size=4))
    m.effort = draw(st.lists(floats, max_size=4))
    return m


def same(a: tuple[float, ...] | list[float], b: list[float]) -> bool:
    return len(a) == len(b) and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


# one reader for the whole run: a layout seen before is taken by the offsets path, a new one parsed
READER = JointStateReader()


@given(st.lists(joint_states(), min_size=1, max_size=6))
@settings(max_examples=300, deadline=None)
def test_joint_state_reader_matches_rclpy(msgs: list[JointState]) -> None:
    for m in msgs:
        raw = serialize_message(m)
        want = deserialize_message(raw, JointState)
        for reader in (READER, JointStateReader()):
            stamp, names, position = reader.read(raw)
            assert stamp == want.header.stamp.sec * 1_000_000_000 + want.header.stamp.nanosec
            assert names == list(want.name)
            assert same(position, list(want.position))


def test_joint_state_reader_takes_the_same_layout_by_its_offsets() -> None:
    reader = JointStateReader()
    m = JointState(name=["joint1", "joint2"], position=[0.1, 0.2], velocity=[1.0, 2.0])
    reader.read(serialize_message(m))
    fixed = reader._fixed
    m.position, m.header.stamp.sec = [0.3, 0.4], 7
    assert reader.read(serialize_message(m)) == (7_000_000_000, ["joint1", "joint2"], (0.3, 0.4))
    assert reader._fixed is fixed  # not parsed again
    m.name = ["joint1", "jointX"]  # same length, other bytes: parsed, not read at the old offsets
    assert reader.read(serialize_message(m))[1] == ["joint1", "jointX"]


def test_the_reader_takes_the_array_it_is_asked_for() -> None:
    m = JointState(name=["joint1", "joint2"], position=[0.1, 0.2], velocity=[1.0, 2.0], effort=[3.0, 4.0])
    raw = serialize_message(m)
    for field, want in (("position", (0.1, 0.2)), ("velocity", (1.0, 2.0)), ("effort", (3.0, 4.0))):
        reader = JointStateReader(field)
        assert reader.read(raw)[2] == want
        assert reader.read(raw)[2] == want  # the second time at the offsets
    with pytest.raises(ValueError, match="field: 'torque' is not one of position, velocity, effort"):
        JointStateReader("torque")


@given(st.binary(max_size=200))
@settings(max_examples=300, deadline=None)
def test_joint_state_reader_refuses_garbage_with_value_error(raw: bytes) -> None:
    try:
        JointStateReader().read(raw)
    except ValueError as exc:
        assert "not a serialized sensor_msgs/JointState" in str(exc)


def test_a_truncated_joint_state_is_refused() -> None:
    raw = serialize_message(JointState(name=["joint1", "joint2"], position=[0.1, 0.2]))
    with pytest.raises(ValueError, match="not a serialized sensor_msgs/JointState"):
        JointStateReader().read(raw[:-9])


@given(st.integers(0, (2**31 - 1) * 1_000_000_000), st.lists(floats, min_size=2, max_size=2))
@settings(max_examples=100, deadline=None)
def test_templates_are_what_rclpy_reads(stamp: int, u: list[float]) -> None:
    names = ["joint1", "joint2"]
    cmd = deserialize_message(joint_state_template(names, 0, 0, 2).fill(stamp, u), JointState)
    assert cmd.header.stamp.sec * 1_000_000_000 + cmd.header.stamp.nanosec == stamp
    assert list(cmd.name) == names and not len(cmd.position) and not len(cmd.velocity) and same(u, list(cmd.effort))
    ref = deserialize_message(reference_template(names).fill(stamp, u, u[::-1], [0.5, -0.5]), JointTrajectory)
    (p,) = ref.points
    assert list(ref.joint_names) == names and same(list(p.positions), u) and same(list(p.velocities), u[::-1])
    assert list(p.accelerations) == [0.5, -0.5] and not len(p.effort)
    values = [float(i) for i in range(2 * len(SIGNALS))]
    st_msg = deserialize_message(state_template(SIGNALS, names).fill(0, values), Float64MultiArray)
    assert list(st_msg.data) == values
    assert [d.label for d in st_msg.layout.dim] == [",".join(SIGNALS), ",".join(names)]
    assert [(d.size, d.stride) for d in st_msg.layout.dim] == [(len(SIGNALS), 2 * len(SIGNALS)), (2, 2)]


def test_a_template_refuses_an_array_of_another_length() -> None:
    with pytest.raises(ValueError, match="3 values for 2"):
        joint_state_template(["joint1", "joint2"], 0, 0, 2).fill(0, [0.0, 0.0, 0.0])
