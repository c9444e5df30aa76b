"""cdam_control.supervisor without DDS: hold, refusals, stale and silent input, restarts, the
switch blend, non-finite output, the trajectory hand-over. Times in integer nanoseconds."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cdam_control.controllers import make_controller
from cdam_control.joint_trajectory import JointTrajectorySampler
from cdam_control.params import load_controller_config
from cdam_control.supervisor import TICK_BURST, Supervisor

MS = 1_000_000
J = ["joint1", "joint2"]
HOLD = [-0.6, 0.6]


@pytest.fixture
def sup() -> Supervisor:
    cfg = replace(load_controller_config("controller_retuned.yaml"), controller="ladrc")
    return Supervisor(cfg)


def feed(sup: Supervisor, n: int, t0: int = 0, q=HOLD, age: int = 0):
    """n joint states 1 ms apart, each received `age` ns after its stamp."""
    out = []
    for k in range(n):
        st = t0 + (k + 1) * MS
        out.append(sup.on_joint_state(st, J, list(q), st + age))
    return out


def test_holds_the_first_position_until_a_trajectory(sup: Supervisor) -> None:
    cmds = feed(sup, 50)
    assert all(c is not None and not c.zero for c in cmds)
    assert all(np.allclose(c.q_r, HOLD) and np.allclose(c.dq_r, 0) for c in cmds)
    assert sup.counts["ticks"] == 50 and sup.fault == ""
    # the law as it runs on its own, from the same start: the supervisor adds nothing
    ctrl = make_controller("ladrc", sup.cfg.params_for("ladrc"), sup.cfg.h, sup.cfg.torque_limit)
    ctrl.reset(HOLD)
    u = [ctrl.step(HOLD, np.array(HOLD), np.zeros(2), np.zeros(2)) for _ in range(50)]
    np.testing.assert_array_equal(np.array([c.u for c in cmds]), np.array(u))


def test_bad_states_give_zero_and_a_restart(sup: Supervisor) -> None:
    feed(sup, 5)
    for names, pos, why in (
        (J, [0.1], "2 names but 1 positions"),
        (["joint1", "joint1"], [0.1, 0.2], "duplicate joint names"),
        (["joint1", "elbow"], [0.1, 0.2], "missing"),
        (J, [math.nan, 0.2], "non-finite position"),
    ):
        cmd = sup.on_joint_state(10 * MS, names, pos, 10 * MS)
        assert cmd is not None and cmd.zero and why in cmd.reason and not np.any(cmd.u)
        assert sup.need_reset
    assert sup.counts["rejected_joint_states"] == 4 and sup.counts["zero_torque"] == 4


def test_ordering_future_stamps_and_the_rate_bound(sup: Supervisor) -> None:
    feed(sup, 3)
    assert sup.on_joint_state(2 * MS, J, HOLD, 4 * MS) is None  # not after the previous one
    assert sup.on_joint_state(900 * MS, J, HOLD, 4 * MS) is None  # 0.9 s ahead of the clock
    assert sup.counts["future_joint_states"] == 1 and sup.counts["rejected_joint_states"] == 2
    # a flood: stamps 1 µs apart get at most the burst, then one per nominal period
    ticks = sup.counts["ticks"]
    for k in range(200):
        sup.on_joint_state(10 * MS + k * 1000, J, HOLD, 10 * MS + k * 1000)
    assert sup.counts["ticks"] - ticks <= TICK_BURST + 1
    assert sup.counts["too_frequent_joint_states"] >= 195


def test_stale_state_and_silence_give_zero_then_a_fresh_start(sup: Supervisor) -> None:
    feed(sup, 5)
    cmd = sup.on_joint_state(6 * MS, J, HOLD, 6 * MS + 30 * MS)  # 30 ms old, timeout 20 ms
    assert cmd is not None and cmd.zero and "stale" in cmd.reason and sup.counts["stale"] == 1
    assert sup.on_watchdog(6 * MS + 10 * MS) is None  # the last valid one is 10 ms old
    z = sup.on_watchdog(5 * MS + 25 * MS)
    assert z is not None and z.zero and "no valid joint_states for 25 ms" in z.reason
    restarted = sup.on_joint_state(40 * MS, J, [-0.5, 0.5], 40 * MS)
    assert restarted is not None and not restarted.zero and not sup.need_reset and sup.fault == ""
    # after a zero the hold is taken where the arm is, not where it was
    assert np.allclose(restarted.q_r, [-0.5, 0.5]) and not np.allclose(restarted.q_r, HOLD)


def test_a_gain_change_blends_from_the_old_law(sup: Supervisor) -> None:
    feed(sup, 20)
    new = replace(sup.cfg, controller="proposed")
    sup.request(new, 10)
    cmds = feed(sup, 15, t0=20 * MS)
    assert sup.cfg.controller == "proposed" and sup.counts["switches"] == 1
    assert sup.switch is None  # the blend is over after 10 ticks
    assert all(not c.zero for c in cmds)


def test_non_finite_output_gives_zero_and_a_restart(sup: Supervisor) -> None:
    feed(sup, 3)
    sup.ctrl.step = lambda *a: np.array([math.nan, 0.0])  # type: ignore[method-assign]
    cmd = sup.on_joint_state(4 * MS, J, HOLD, 4 * MS)
    assert cmd is not None and cmd.zero and "non-finite" in cmd.reason
    assert sup.counts["non_finite_output"] == 1 and sup.need_reset


def test_a_trajectory_starts_only_where_the_reference_is(sup: Supervisor) -> None:
    feed(sup, 3)
    t = np.array([0.0, 1.0, 2.0])
    far = np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2]])
    traj = JointTrajectorySampler.from_points(J, tuple(J), t, far, np.zeros((3, 2)), np.zeros((3, 2)), None)
    sup.offer(traj, 0, (1, 3))  # started at t = 0: now it is 4 ms in, 0.6 rad from the hold
    feed(sup, 1, t0=3 * MS)
    assert sup.traj is None and sup.counts["rejected_trajectories"] == 1
    near = np.array(HOLD) + np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2]])
    traj = JointTrajectorySampler.from_points(J, tuple(J), t, near, np.zeros((3, 2)), np.zeros((3, 2)), None)
    sup.offer(traj, 5 * MS, (5 * MS, 3))
    cmd = feed(sup, 1, t0=4 * MS)[0]
    assert sup.traj is not None and cmd is not None and np.allclose(cmd.q_r, HOLD)
    assert sup.known_trajectory(5 * MS, 3)  # a republished copy is recognised


def test_a_trajectory_taken_late_in_its_lead_in_is_joined_not_refused(sup: Supervisor) -> None:
    """A stall between a trajectory's stamp and the tick that takes it (here 0.9 s, inside its 1 s
    lead-in): the lead-in, run from its stamp, is by then most of the way to a first point the
    sender set 0.3 rad from the hold. That is lateness, not a jump asked for: joined from the hold
    without a step, then followed in its own time."""
    feed(sup, 3)
    t = np.linspace(1.0, 5.0, 41)
    first = np.array(HOLD) + np.array([0.3, -0.2])
    w = np.pi / 4.0
    q = first + 0.1 * np.sin(w * (t - 1.0))[:, None] * np.ones(2)
    v = 0.1 * w * np.cos(w * (t - 1.0))[:, None] * np.ones(2)
    a = -0.1 * w * w * np.sin(w * (t - 1.0))[:, None] * np.ones(2)
    traj = JointTrajectorySampler.from_points(J, tuple(J), t, q, v, a, None, None, 10.0, 100.0)
    sup.offer(traj, 3 * MS, (3 * MS, 41))
    arm, refs = HOLD, []
    for k in range(2000):  # the first tick 0.9 s after its stamp; the arm on its reference
        cmd = feed(sup, 1, t0=(900 + k) * MS, q=arm)[0]
        assert cmd is not None and not cmd.zero
        arm = cmd.q_r.tolist()
        refs.append(cmd.q_r)
    refs = np.array(refs)
    assert sup.counts["rejected_trajectories"] == 0 and sup.counts["joined_trajectories"] == 1
    assert refs[0].tolist() == pytest.approx(HOLD, abs=1e-9)  # from the hold
    assert np.max(np.abs(np.diff(refs, axis=0))) < 2e-3  # no step
    own = traj.sample(2.9 - 0.003)[0]  # 2 s later, past the join
    assert refs[-1].tolist() == pytest.approx(own.tolist(), abs=1e-9)


def test_a_timer_tick_is_stamped_with_the_joint_state_it_used(sup: Supervisor) -> None:
    assert sup.on_joint_state(1 * MS, J, HOLD, 1 * MS, tick=False) is None  # kept for the timer
    cmd = sup.on_timer(3 * MS)
    assert cmd is not None and cmd.stamp == 1 * MS  # how old its data are, not when it ran
    assert sup.stats.summary()["ticks"] == 1
    assert sup.on_timer(30 * MS) is None  # 29 ms old: the watchdog's to zero
    event = sup.on_joint_state(31 * MS, J, HOLD, 31 * MS)
    assert event is not None and event.stamp == 31 * MS


@pytest.mark.parametrize("order", ["linear", "cubic", "quintic"])
def test_the_sampler_meets_its_points_and_its_rates_are_the_derivatives(order: str) -> None:
    t = np.array([0.5, 1.0, 1.7])
    p = np.array([[0.0, 0.0], [1.0, 2.0], [0.5, -1.0]])
    v = np.array([[0.0, 0.0], [1.0, -1.0], [0.0, 0.0]]) if order != "linear" else None
    a = np.array([[0.0, 0.0], [2.0, 1.0], [0.0, 0.0]]) if order == "quintic" else None
    s = JointTrajectorySampler(times=t, positions=p, velocities=v, accelerations=a, lead_in=np.array([0.1, -0.2]))
    assert np.allclose(s.sample(0.0)[0], [0.1, -0.2])  # the lead-in starts where it is told
    for k in range(3):
        q, dq, ddq = s.sample(float(t[k]))
        assert np.allclose(q, p[k])
        if v is not None:
            assert np.allclose(dq, v[k])
        if a is not None:
            assert np.allclose(ddq, a[k])
    for x in (0.2, 0.8, 1.3):  # within the lead-in and the segments, both ways through the cache
        e = 1e-6
        _, dq, ddq = s.sample(x)
        qm, dqm, _ = s.sample(x - e)
        qp, dqp, _ = s.sample(x + e)
        assert np.allclose((qp - qm) / (2 * e), dq, atol=1e-5)
        assert np.allclose((dqp - dqm) / (2 * e), ddq, atol=1e-4)
    assert np.allclose(s.sample(5.0)[0], p[-1]) and not np.any(s.sample(5.0)[1])


def test_after_a_zero_the_trajectory_is_joined_again_from_where_the_arm_is(sup: Supervisor) -> None:
    """While the torque is zero (here: no joint states for 1.5 s; the composite waiting for
    motor_states likewise) the trajectory's time runs on and the arm drifts; the law restarts
    from the arm, on a join to the trajectory, not with a step towards where it has got to."""
    feed(sup, 3)
    t = np.linspace(0.0, 10.0, 101)
    w = np.pi / 10.0
    q = np.array(HOLD) + 0.15 * np.sin(w * t)[:, None] * np.ones(2)
    v = 0.15 * w * np.cos(w * t)[:, None] * np.ones(2)
    a = -0.15 * w * w * np.sin(w * t)[:, None] * np.ones(2)
    traj = JointTrajectorySampler.from_points(J, tuple(J), t, q, v, a, None, None, 10.0, 100.0)
    sup.offer(traj, 4 * MS, (4 * MS, 101))
    feed(sup, 500, t0=3 * MS)  # following it, the arm where the test says (at HOLD)
    assert sup.traj is not None
    drifted = [HOLD[0] - 0.1, HOLD[1] + 0.1]
    silent = sup.on_watchdog(2000 * MS)  # 1.5 s without a joint state: zero torque
    assert silent is not None and silent.zero
    back = feed(sup, 1100, t0=2000 * MS, q=drifted)
    assert sup.counts["joined_trajectories"] == 1 and sup.traj is not None
    assert all(c is not None and not c.zero for c in back)
    refs = np.array([c.q_r for c in back])
    assert refs[0].tolist() == pytest.approx(drifted, abs=1e-9)  # from the arm
    assert np.max(np.abs(np.diff(refs, axis=0))) < 1e-3  # no step
    own = traj.sample(3.1 - 0.004)[0]  # past the 1 s join: on it, in its own time
    assert refs[-1].tolist() == pytest.approx(own.tolist(), abs=1e-9)


def _fresh(sup: Supervisor, q: list[float], dq=None, n_hat=None) -> np.ndarray:
    """The first torque of the running controller started afresh at q (holding q)."""
    ctrl = make_controller(sup.cfg.controller, sup.cfg.params_for(sup.cfg.controller), sup.cfg.h, sup.cfg.torque_limit)
    ctrl.reset(q, dq, n_hat)
    return ctrl.step(q, np.array(q), np.zeros(2), np.zeros(2))


MOVED = [-0.58, 0.61]
OFF = [HOLD[0] + 0.02, HOLD[1] - 0.02]


def loaded(sup: Supervisor) -> None:
    """300 ticks holding HOLD with the arm held off it (a load): the law's N̂ builds up."""
    feed(sup, 1)
    feed(sup, 299, t0=MS, q=OFF)


def test_a_short_loss_of_input_restarts_the_law_from_its_own_estimates(sup: Supervisor) -> None:
    """A feedback gap of a few periods (a DDS stall) zeroes the torque; the law then restarts
    from the velocity and lumped-disturbance estimates it had, not from rest: a cold LESO would
    learn the arm's gravity again from zero."""
    loaded(sup)
    dq, n_hat = sup.ctrl.estimates()
    assert n_hat is not None and max(abs(v) for v in n_hat) > 1e-3  # something to keep
    z = sup.on_watchdog(300 * MS + 25 * MS)
    assert z is not None and z.zero
    back = sup.on_joint_state(340 * MS, J, MOVED, 340 * MS)  # 40 ms after the last torque
    assert back is not None and not back.zero and sup.counts["resumed"] == 1
    np.testing.assert_allclose(back.u, _fresh(sup, MOVED, dq, n_hat), rtol=0, atol=1e-12)
    assert not np.allclose(back.u, _fresh(sup, MOVED), atol=1e-6)  # not what a cold start gives


@pytest.mark.parametrize("case", ["past the window", "window 0", "guard trip", "non-finite"])
def test_other_zeros_restart_the_law_from_rest(sup: Supervisor, case: str) -> None:
    """A gap longer than resume_window (the arm may have fallen to another pose), a window of 0,
    a guard trip and reset, a non-finite torque: the law starts from rest as before."""
    if case == "window 0":
        sup.resume_window = 0.0
    loaded(sup)
    t = 300 * MS
    if case == "guard trip":
        far = [HOLD[0] + 1.0, HOLD[1]]  # a rad from the hold: beyond guard.max_error
        tripped = sup.on_joint_state(t + MS, J, far, t + MS)
        assert tripped is not None and tripped.zero and sup.tripped
        sup.restart_from_arm()
        t += MS
    elif case == "non-finite":
        step = sup.ctrl.step
        sup.ctrl.step = lambda *a: np.array([math.nan, 0.0])  # type: ignore[method-assign]
        bad = sup.on_joint_state(t + MS, J, HOLD, t + MS)
        assert bad is not None and bad.zero and "non-finite" in bad.reason
        sup.ctrl.step = step  # type: ignore[method-assign]
        t += MS
    else:
        assert sup.on_watchdog(t + 25 * MS) is not None
    gap = 150 * MS if case == "past the window" else 40 * MS
    back = sup.on_joint_state(t + gap, J, MOVED, t + gap)
    assert back is not None and not back.zero and sup.counts["resumed"] == 0
    np.testing.assert_allclose(back.u, _fresh(sup, MOVED), rtol=0, atol=1e-12)


def test_a_wait_for_motor_states_resumes_once() -> None:
    """The composite zeroed for stale motor_states waits tick by tick; its restart is counted and
    logged once, at its first torque, not at each tick it waited."""
    cfg = replace(load_controller_config("controller_retuned.yaml"), controller="composite")
    logs: list[tuple[str, str]] = []
    sup = Supervisor(cfg, log=lambda kind, text: logs.append((kind, text)))
    for k in range(300):
        st = (k + 1) * MS
        sup.on_motor_state(st, J, HOLD if k == 0 else OFF)
        assert not sup.on_joint_state(st, J, HOLD if k == 0 else OFF, st).zero
    waited = [sup.on_joint_state(st, J, OFF, st) for st in range(301 * MS, 331 * MS, MS)]  # θ from 300 ms
    assert [c.zero for c in waited] == [False] * 20 + [True] * 10
    sup.on_motor_state(331 * MS, J, OFF)
    back = [sup.on_joint_state(st, J, OFF, st) for st in range(331 * MS, 336 * MS, MS)]
    assert not any(c.zero for c in back)
    assert sup.counts["resumed"] == 1
    assert sum("resumed from its estimates after 11 ms" in text for _, text in logs) == 1
