"""cdam_driver.currents: the driver's zeroing and conversion rules without a bus or DDS."""

from __future__ import annotations

import pytest

from cdam_driver.currents import MotorLink, command_fresh, esc_currents, motor_online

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
