"""Motor-side kicks (cdam_control/kicks.py): when they come, their bounds, and the supervisor
adding them to the law's torque only while the law runs."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from cdam_control.controllers import ParamsError
from cdam_control.kicks import MAX_KICK, KickParams, Kicks
from cdam_control.params import ControllerConfig
from cdam_control.supervisor import Supervisor

MS = 1_000_000


def test_off_by_default_and_never_a_pulse() -> None:
    k = Kicks(KickParams())
    assert not k.params.on
    assert all(k.pulse(i * MS, (3.0, -3.0)) == (0.0, 0.0) for i in range(1000))


def test_a_joint_is_kicked_in_its_direction_of_motion_an_interval_apart_and_the_joints_take_turns() -> None:
    k = Kicks(KickParams(torque=(0.2, 0.1), interval=0.1, min_velocity=0.5))
    pulses = [(i, k.pulse(i * MS, (1.0, -2.0))) for i in range(1000)]
    hits = [(i, p) for i, p in pulses if p != (0.0, 0.0)]
    one = [i for i, p in hits if p[0]]
    two = [i for i, p in hits if p[1]]
    assert all(p[0] == 0.2 for i, p in hits if p[0]) and all(p[1] == -0.1 for i, p in hits if p[1])
    assert all(not (p[0] and p[1]) for _, p in hits)  # one joint per tick
    assert one[0] == 100  # nothing in the first interval
    assert np.all(np.diff(one) == 100) and np.all(np.diff(two) == 100)
    assert all(b - a == 50 for a, b in zip(one, two, strict=False))  # half an interval after the other's
    assert k.count == [len(one), len(two)] and len(one) == 9


def test_a_slow_joint_is_not_kicked_and_reset_waits_an_interval_again() -> None:
    k = Kicks(KickParams(torque=(0.2, 0.2), interval=0.05, min_velocity=0.5))
    assert all(k.pulse(i * MS, (0.49, -0.3)) == (0.0, 0.0) for i in range(200))
    assert k.pulse(200 * MS, (0.6, 0.0)) == (0.2, 0.0)  # fast now, an interval since the start
    k.reset(300 * MS)
    assert all(k.pulse(i * MS, (0.6, 0.0)) == (0.0, 0.0) for i in range(300, 350))
    assert k.pulse(350 * MS, (0.6, 0.0)) == (0.2, 0.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"torque": (MAX_KICK + 0.01, 0.0)},
        {"torque": (-0.1, 0.0)},
        {"torque": (math.nan, 0.0)},
        {"torque": (0.1,)},
        {"interval": 0.01},
        {"interval": True},
        {"min_velocity": 0.05},
        {"min_velocity": math.inf},
    ],
)
def test_out_of_range_kicks_are_refused_with_the_rule(kwargs: dict) -> None:
    with pytest.raises(ParamsError, match="kick\\."):
        KickParams(**kwargs)


class _Law:
    """A law whose torque is `u` whatever the arm does (the supervisor's view of a law)."""

    name = "fntsmc"
    uses_motor_angle = False
    faulted = False
    saturated = (False, False)

    def __init__(self, u: tuple[float, float]) -> None:
        self.u = np.array(u)

    def reset(self, q: object, *estimates: object) -> None:
        pass

    def step(self, *args: object) -> np.ndarray:
        return self.u.copy()


def _supervisor(kick: KickParams, u: tuple[float, float] = (0.4, -0.3)) -> Supervisor:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = ControllerConfig(controller="fntsmc", kick=kick)
    return Supervisor(cfg, law=_Law(u))  # type: ignore[arg-type]


def _sweep(sup: Supervisor, ticks: int, rate: float = 1.0) -> list[np.ndarray]:
    """The arm moving at `rate` rad/s on both joints, tracking itself."""
    out = []
    for i in range(ticks):
        q = [-1.0 + rate * 1e-3 * i, 0.2 + rate * 1e-3 * i]
        r = np.array(q)
        out.append(sup.track(i * MS, q, r, np.full(2, rate), np.zeros(2)).u.copy())
    return out


def test_the_supervisor_adds_the_kicks_to_the_laws_torque_within_the_limit() -> None:
    diff = np.array(_sweep(_supervisor(KickParams(torque=(0.3, 0.2), interval=0.1)), 400)) - [0.4, -0.3]
    ticks = np.nonzero(np.any(diff != 0.0, axis=1))[0]
    assert list(ticks) == [100, 150, 200, 250, 300, 350]
    assert np.allclose(diff[ticks], [[0.3, 0.0], [0.0, 0.2]] * 3)  # both joints move forward
    # a law at the limit: the sum is clipped to it
    at_limit = _sweep(_supervisor(KickParams(torque=(0.5, 0.5), interval=0.02), u=(1.7, 1.8)), 300)
    assert np.max(np.array(at_limit), axis=0).tolist() == [1.8, 1.8]


def test_no_kick_once_the_guard_has_tripped() -> None:
    sup = _supervisor(KickParams(torque=(0.3, 0.3), interval=0.02))
    _sweep(sup, 100)
    q = [-1.0, 0.2]
    cmd = sup.track(100 * MS, q, np.array([q[0] + 1.0, q[1]]), np.zeros(2), np.zeros(2))  # 1 rad off: trips
    assert cmd.zero and sup.tripped
    for i in range(101, 300):
        assert not np.any(sup.track(i * MS, q, np.array(q), np.zeros(2), np.zeros(2)).u)
