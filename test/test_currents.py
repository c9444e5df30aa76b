"""cdam_driver.currents: the driver's zeroing and conversion rules without a bus or DDS."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cdam_driver.currents import (
    STALE,
    FrameRule,
    MotorLink,
    check_command,
    command_fresh,
    esc_currents,
    joint_effort,
    motor_online,
)

MS = 1_000_000
LINKS = [MotorLink(1, 1, 1.0), MotorLink(2, -1, 2.0)]


def test_conversion_direction_ratio_and_clipping() -> None:
    out, clipped = esc_currents([0.18, 0.72], LINKS, [True, True], 0.18, 10.0, True)
    assert out == {1: pytest.approx(1.0), 2: pytest.approx(-2.0)} and clipped == 0
    out, clipped = esc_currents([5.0, -5.0], LINKS, [True, True], 0.18, 10.0, True)
    assert out == {1: 10.0, 2: 10.0} and clipped == 2


def test_every_zeroing_rule() -> None:
    assert esc_currents(None, LINKS, [True, True], 0.18, 10.0, True)[0] == {1: 0.0, 2: 0.0}  # no valid command
    assert esc_currents([1.0, 1.0], LINKS, [True, True], 0.18, 10.0, False)[0] == {1: 0.0, 2: 0.0}  # disabled
    out, _ = esc_currents([0.18, 0.36], LINKS, [True, False], 0.18, 10.0, True)  # ESC 2 offline
    assert out[1] == pytest.approx(1.0) and out[2] == 0.0


def test_freshness_and_online() -> None:
    assert command_fresh(0, 50 * MS, 0.05) and not command_fresh(0, 51 * MS, 0.05)
    assert not command_fresh(None, 0, 0.05)
    assert motor_online(10 * MS, 110 * MS, 0.1) and not motor_online(10 * MS, 111 * MS, 0.1)
    assert not motor_online(None, 0, 0.1)


JOINTS = ["joint1", "joint2"]


def test_command_checks_name_each_refusal() -> None:
    now = 1000 * MS
    ok = check_command(now, ["joint2", "joint1"], [0.2, 0.1], JOINTS, now, 0.05, 0.05)
    assert ok == ([0.1, 0.2], "")  # matched by name, in the driver's order
    assert check_command(0, JOINTS, [0.1, 0.2], JOINTS, now, 0.05, 0.05)[1] == ""  # unstamped: age unchecked
    refusals = {
        "2 names but 1 efforts": check_command(now, JOINTS, [0.1], JOINTS, now, 0.05, 0.05),
        "duplicate joint names": check_command(now, ["joint1", "joint1", "joint2"], [1, 2, 3], JOINTS, now, 0.05, 0.05),
        "do not match": check_command(now, ["joint1", "elbow"], [0.1, 0.2], JOINTS, now, 0.05, 0.05),
        "non-finite effort": check_command(now, JOINTS, [math.nan, 0.2], JOINTS, now, 0.05, 0.05),
        STALE: check_command(now - 51 * MS, JOINTS, [0.1, 0.2], JOINTS, now, 0.05, 0.05),
        "ahead of the clock": check_command(now + 3_600_000 * MS, JOINTS, [0.1, 0.2], JOINTS, now, 0.05, 0.05),
    }
    for why, (tau, problem) in refusals.items():
        assert tau == [] and why in problem, (why, problem)


def test_feedback_current_becomes_joint_torque() -> None:
    assert joint_effort(1500, LINKS[0], 0.18) == pytest.approx(0.27)
    assert joint_effort(1000, LINKS[1], 0.18) == pytest.approx(-0.36)  # direction -1, ratio 2


@given(st.lists(st.sampled_from(["command", "cycle"]), max_size=200))
def test_frame_rule_at_most_two_frames_a_period_and_every_command_out_by_the_next_cycle(events: list[str]) -> None:
    """Whatever the order of commands and cycles: at most one frame goes out between two cycles
    besides the cycle's own, and a command not sent at once goes out at the next cycle."""
    rule = FrameRule()
    since_cycle = 0
    waiting = False
    for e in events:
        if e == "command":
            sent = rule.on_command()
            since_cycle += sent
            assert since_cycle <= 1
            waiting = waiting or not sent
        else:
            sent = rule.on_cycle()
            assert sent or not waiting  # a coalesced command goes out now
            waiting = False
            since_cycle = 0


def test_importing_the_driver_loads_nothing_of_the_controller() -> None:
    """cdam_driver stands alone: no cdam_control module, no numba, no rosbags behind driver_node."""
    code = (
        "import sys, cdam_driver.driver_node\n"
        "top = {m.split('.')[0] for m in sys.modules}\n"
        "bad = sorted(top & {'cdam_control', 'numba', 'rosbags'})\n"
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"esc_ids": [1]}, "need one entry per joint"),
        ({"joints": ["a", "a"]}, "joints: names must be distinct and non-empty"),
        ({"joints": ["a", ""]}, "joints: names must be distinct and non-empty"),
        ({"ratios": [1.0, 1e3]}, "transmission_ratio: each in"),
        ({"directions": [1, 0]}, r"direction: each \+1 or -1"),
        ({"esc_ids": [1, 9]}, r"esc_ids: 9 is not a C610 ID \(1-8\)"),
        ({"esc_ids": [2, 2]}, r"esc_ids: duplicate IDs in \[2, 2\]"),
        ({"offsets": [0.0]}, "joint_offsets: one finite angle"),
        ({"offsets": [0.0, math.inf]}, "joint_offsets: one finite angle"),
    ],
)
def test_the_joint_table_is_checked_naming_the_parameter(change: dict, message: str) -> None:
    from cdam_driver.currents import check_joints

    table = {
        "joints": ["a", "b"],
        "esc_ids": [1, 2],
        "ratios": [1.0, 2.0],
        "directions": [1, -1],
        "offsets": [0.0, 0.1],
    }
    check_joints(**table)  # the good one passes
    with pytest.raises(ValueError, match=message):
        check_joints(**{**table, **change})
