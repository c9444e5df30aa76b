"""The driver core (cdam_driver/core.py) without ROS or python-can: frames and times in, frames
and motor states out, every rule of driver_node."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cdam_driver.c610 import Feedback, decode_command, encode_feedback
from cdam_driver.core import DEFAULT_RULES, FRAME_CLOCK_WINDOW, DriverCore, frame_time

MS = 1_000_000
JOINTS = ["joint1", "joint2"]


def core(log: Any = lambda kind, text: None, **live: Any) -> DriverCore:
    rules = DEFAULT_RULES | live
    c = DriverCore(JOINTS, [1, 2], [1.0, 2.0], [1, -1], [-1.5, 0.0], [], 0.18, rules, log)
    c.activate()
    return c


def feed(c: DriverCore, now: int, angle: int = 0, rpm: int = 0) -> None:
    for esc in (1, 2):
        assert c.feedback(encode_feedback(Feedback(esc, angle, rpm, 0)), now)


def sent_ma(c: DriverCore, now: int) -> dict[int, int]:
    frames, _ = c.frames(now)
    out: dict[int, int] = {}
    for f in frames:
        out |= decode_command(f)
    return {esc: out[esc] for esc in (1, 2)}  # (the frame's other slots are ESCs 3 and 4)


def test_a_command_becomes_the_currents_through_torque_constant_ratio_and_direction() -> None:
    c = core()
    feed(c, 0)
    assert c.command(1 * MS, JOINTS, [0.18, 0.36], 1 * MS)  # the first in the period goes out at once
    assert sent_ma(c, 1 * MS) == {1: 1000, 2: -1000}  # 0.18/(0.18*1) A; -0.36/(0.18*2) A
    assert not c.command(2 * MS, JOINTS, [0.0, 0.0], 2 * MS)  # the second waits for the cycle
    assert c.on_cycle()  # ...which sends it
    assert sent_ma(c, 2 * MS) == {1: 0, 2: 0}


@pytest.mark.parametrize(
    ("names", "effort", "why"),
    [
        (JOINTS, [math.nan, 0.1], "non-finite effort"),
        (["joint1", "elbow"], [0.1, 0.1], "do not match"),
        (JOINTS, [0.1], "2 names but 1 efforts"),
    ],
)
def test_a_bad_command_zeroes_the_current_and_says_why(names: list[str], effort: list[float], why: str) -> None:
    logged: list[str] = []
    c = core(lambda kind, text: logged.append(text))
    feed(c, 0)
    c.command(1 * MS, JOINTS, [0.18, 0.18], 1 * MS)
    c.command(2 * MS, names, effort, 2 * MS)
    assert sent_ma(c, 2 * MS) == {1: 0, 2: 0} and why in c.command_problem and why in logged[0]
    assert c.counts["commands_refused"] == 1


def test_a_stale_or_late_command_never_replaces_a_fresher_one_and_the_timeout_zeroes() -> None:
    c = core()
    feed(c, 0)
    c.command(10 * MS, JOINTS, [0.18, 0.0], 10 * MS)
    c.command(5 * MS, JOINTS, [0.9, 0.0], 11 * MS)  # older than the one in force: late
    c.command(50 * MS, JOINTS, [0.9, 0.0], 11 * MS)  # 39 ms ahead (within the lead) ranks as its arrival
    c.command(11 * MS, JOINTS, [0.36, 0.0], 11 * MS)
    assert c.counts["commands_late"] == 1
    assert sent_ma(c, 12 * MS)[1] == 2000  # the last one received at 11 ms, not the future-stamped one
    feed(c, 60 * MS)
    assert sent_ma(c, 62 * MS)[1] == 0 and c.command_problem == "command timed out"  # 51 ms without one


def test_a_silent_motor_is_offline_and_gets_zero_current_while_the_other_runs() -> None:
    c = core()
    feed(c, 0)
    c.command(150 * MS, JOINTS, [0.18, 0.36], 150 * MS)
    c.feedback(encode_feedback(Feedback(1, 0, 0, 0)), 150 * MS)  # ESC 2 last heard at 0
    assert sent_ma(c, 150 * MS) == {1: 1000, 2: 0} and c.offline() == ["joint2"]


def test_an_overspeeding_motor_trips_the_guard_until_reset_and_inactive_is_zero() -> None:
    c = core(max_velocity=1.0)
    feed(c, 0, rpm=0)
    c.command(1 * MS, JOINTS, [0.18, 0.0], 1 * MS)
    feed(c, 1 * MS, rpm=600)  # 600 rpm / 36 = 1.75 rad/s at ratio 1
    assert c.tripped.startswith("motor velocity guard tripped: joint1")
    assert sent_ma(c, 1 * MS) == {1: 0, 2: 0}
    assert c.reset().startswith("motor velocity guard") and not c.tripped
    assert all(not any(decode_command(f).values()) for f in c.deactivate())
    assert not c.command(2 * MS, JOINTS, [0.18, 0.0], 2 * MS) and sent_ma(c, 2 * MS) == {1: 0, 2: 0}


def test_feedback_turns_into_joint_units_and_the_joint_angle_without_encoders() -> None:
    c = core()
    assert c.joint_positions() is None  # not before every motor has reported
    feed(c, 2 * MS)  # the first reading is the zero (the rotor encoder is not absolute)
    feed(c, 3 * MS, angle=2048)  # a quarter rotor turn: 2π/4/36 at the output
    q = 2 * math.pi / 4 / 36
    assert c.motors[0].position == pytest.approx(q) and c.motors[1].position == pytest.approx(-q / 2)
    stamp, joints = c.joint_positions()  # type: ignore[misc]
    assert stamp == 3 * MS and joints == pytest.approx([-1.5 + q, -q / 2])
    # another host's command frame on the bus is no feedback
    assert not c.feedback(c.zero_frames()[0], 4 * MS)
    c.home()
    assert c.motors[0].position == 0.0


NOW = 1_798_000_000 * 1_000_000_000  # ns on the system clock, as ROS time reads it


@pytest.mark.parametrize(
    ("timestamp", "want"),
    [
        (NOW / 1e9 - 0.0004, NOW - 400_000),  # SocketCAN's kernel stamp, 0.4 ms before the read
        (NOW / 1e9 - 0.5, NOW - 500_000_000),  # a frame that sat in the queue is as old as it is
        (NOW / 1e9 + 0.0005, NOW),  # arrived while the read drained the bus: not after the read
        (NOW / 1e9 - 2.0, NOW),  # another clock base (or older than a second): the read's time
        (NOW / 1e9 + 0.01, NOW),
        (12.5, NOW),  # an adapter's counter since it started
        (0.0, NOW),  # no stamp
        (math.nan, NOW),
        (math.inf, NOW),
    ],
)
def test_a_frame_is_stamped_with_its_receive_time_where_that_reads_on_the_callers_clock(
    timestamp: float, want: int
) -> None:
    assert frame_time(timestamp, NOW) == pytest.approx(want, abs=1000)  # (a float's 0.24 µs at this epoch)


@given(st.floats(allow_nan=True, allow_infinity=True), st.integers(0, 2**62))
def test_a_frame_time_is_never_after_the_read_nor_more_than_the_window_before_it(timestamp: float, now: int) -> None:
    t = frame_time(timestamp, now)
    assert now - FRAME_CLOCK_WINDOW * 1e9 - 1 <= t <= now


def test_the_motor_states_stamp_is_the_oldest_feedback_in_them() -> None:
    c = core()
    assert c.feedback_stamp() is None
    c.feedback(encode_feedback(Feedback(1, 0, 0, 0)), 2 * MS)
    assert c.feedback_stamp() is None  # not before every motor has reported
    c.feedback(encode_feedback(Feedback(2, 0, 0, 0)), 3 * MS)
    assert c.feedback_stamp() == 2 * MS
    c.feedback(encode_feedback(Feedback(1, 0, 0, 0)), 9 * MS)  # ESC 2 silent since 3 ms: it ages
    assert c.feedback_stamp() == 3 * MS
