"""The bring-up excitation (cdam_control/excitation.py) and its node: an open-loop torque
multisine about the rest pose, ramped, periodic, inside an envelope that stops it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from cdam_common.node import set_stamp
from cdam_control.excitation import (
    Envelope,
    ExcitationError,
    Levelling,
    Player,
    TorqueExcitation,
    Watch,
    check_before_moving,
    hold_torque,
)
from cdam_control.model import Plant, PlantParams
from test.rosutil import ros_session

HANGING = (-math.pi / 2, 0.0)
PRIOR = PlantParams.from_yaml()
MS = 1_000_000


def test_the_torque_ramps_is_periodic_and_ends_at_zero() -> None:
    e = TorqueExcitation(HANGING, (0.05, 0.02), period=10.0, periods=3, ramp=5.0, hold=(0.01, 0.0))
    t = np.arange(0.0, 40.0, 1e-3)
    u = e.torque_at(t)
    assert np.allclose(u[0], (0.01, 0.0))  # the hold, nothing of the multisine yet
    ramp = (t[t < 5.0] / 5.0)[:, None] * np.array([0.05, 0.02]) * 1.01  # the grid's peak is within 1 %
    assert np.all(np.abs(u[t < 5.0] - (0.01, 0.0)) <= ramp + 1e-12)
    np.testing.assert_allclose(u[(t >= 10) & (t < 20)], u[(t >= 20) & (t < 30)], atol=1e-12)  # periodic
    assert np.all(u[t >= 30.0] == 0.0)
    assert np.abs(u[(t >= 10) & (t < 30)] - (0.01, 0.0)).max(axis=0) == pytest.approx((0.05, 0.02), rel=5e-3)
    np.testing.assert_allclose([e.at(x) for x in (2.5, 17.3)], e.torque_at([2.5, 17.3]), rtol=1e-12)


def test_the_high_band_is_periodic_bounded_by_its_peak_and_lies_in_its_band() -> None:
    e = TorqueExcitation(HANGING, (0.05, 0.02), period=2.0, periods=3, ramp=0.5, high_torque=(0.02, 0.01))
    t = np.arange(0.0, e.duration, 1e-3)
    c = np.array([e.cable_shape(x) for x in t])
    np.testing.assert_allclose(c[(t >= 2) & (t < 4)], c[(t >= 4) & (t < 6)], atol=1e-12)  # periodic
    assert np.abs(c).max(axis=0) == pytest.approx((0.02, 0.01), rel=0.02)
    spec = np.abs(np.fft.rfft(c[t >= 2.0], axis=0)) ** 2
    f = np.fft.rfftfreq(int(np.sum(t >= 2.0)), 1e-3)
    inside = (f >= 15.0) & (f <= 60.0)
    assert np.all(spec[inside].sum(axis=0) > 0.999 * spec.sum(axis=0))  # all of it in 15-60 Hz
    # the whole torque is the multisine plus the high band, one instant or many
    np.testing.assert_allclose([e.at(x) for x in (0.3, 2.5, 5.1)], e.torque_at([0.3, 2.5, 5.1]), rtol=1e-12)
    bare = TorqueExcitation(HANGING, (0.05, 0.02), period=2.0, periods=3, ramp=0.5)
    np.testing.assert_allclose(e.torque_at(t) - bare.torque_at(t), c, atol=1e-12)
    with pytest.raises(ExcitationError, match=r"high_band: .* above the band's 4 Hz and at most 100 Hz"):
        TorqueExcitation(HANGING, (0.05, 0.02), high_torque=(0.02, 0.02), high_band=(15.0, 200.0))
    with pytest.raises(ExcitationError, match="high_torque: two peak torques >= 0"):
        TorqueExcitation(HANGING, (0.05, 0.02), high_torque=(-0.02, 0.02))


def test_the_envelope_names_the_joint_and_the_bound() -> None:
    env = Envelope(HANGING, (0.2, 0.3), 2.0)
    assert env.check(HANGING, (0.0, 0.0)) == ""
    assert "joint 1 at +17.2 deg" in env.check((HANGING[0] + 0.3, 0.0), (0.0, 0.0))
    assert "joint 2 moving at 2.50 rad/s" in env.check(HANGING, (0.0, 2.5))
    w = Watch(env)
    for k in range(100):  # 0.044 deg encoder steps at rest: no false velocity
        assert w.update(k * 1e-3, (HANGING[0] + math.radians(0.044) * (k % 2), 0.0)) == ""


def test_what_the_limit_or_the_prior_plant_says_is_refused_before_anything_moves() -> None:
    env = Envelope(HANGING, (0.5, 0.5), 5.0)
    ok = TorqueExcitation(HANGING, (0.05, 0.02), hold=hold_torque(PRIOR, HANGING))
    check_before_moving(ok, env, PRIOR, (1.8, 1.8))
    with pytest.raises(ExcitationError, match=r"joint 1 would need 2\.50 N m"):
        check_before_moving(TorqueExcitation(HANGING, (2.5, 0.02)), env, PRIOR, (1.8, 1.8))
    with pytest.raises(ExcitationError, match="the prior plant leaves the envelope"):
        check_before_moving(TorqueExcitation(HANGING, (0.4, 0.1)), env, PRIOR, (1.8, 1.8))
    with pytest.raises(ExcitationError, match="band"):
        TorqueExcitation(HANGING, (0.05, 0.02), band=(0.01, 0.05))


class _Sent:
    def __init__(self) -> None:
        self.u: list[list[float]] = []

    def publish(self, msg: Any) -> None:
        self.u.append(list(msg.effort))


def _run(node: Any, plant: Plant, seconds: float) -> _Sent:
    """The node closed over a plant in this process: each period a joint state, its torque held;
    the node's clock at each state's stamp, as on the rig."""
    from rclpy.time import Time

    sent = _Sent()
    node.pub = sent
    clock = node.get_clock()
    clock._set_ros_time_is_active(True)
    m = JointState()
    m.name = ["joint1", "joint2"]
    u = [0.0, 0.0]
    n = plant.substeps(1e-3)
    for k in range(round(seconds * 1000)):
        clock.set_ros_time_override(Time(nanoseconds=(1000 + k) * MS, clock_type=clock.clock_type))
        set_stamp(m.header.stamp, (1000 + k) * MS)
        m.position = plant.x[:2]
        node._on_joint_states(m)
        if node.exit_code is not None:
            break
        u = sent.u[-1]
        plant.step(u, (0.0, 0.0), 1e-3, n)
    return sent


def test_the_node_excites_the_hanging_arm_within_its_envelope_and_ends_at_zero() -> None:
    from cdam_control.excitation_node import ExcitationNode

    with ros_session() as (ctx, _):
        node = ExcitationNode(
            context=ctx,
            parameter_overrides=[
                Parameter("period", value=2.0),
                Parameter("periods", value=2),
                Parameter("ramp", value=1.0),
                Parameter("target_excursion", value=[0.0, 0.0]),  # no levelling: the torque as given
                Parameter("high_torque", value=[0.0, 0.0]),  # the multisine alone
            ],
        )
        plant = Plant(PRIOR)
        plant.reset(HANGING)
        sent = _run(node, plant, 5.0)
        assert node.exit_code == 0 and sent.u[-1] == [0.0, 0.0]
        u = np.array(sent.u[:-1])
        assert len(u) == 4000 and np.abs(u).max(axis=0) == pytest.approx((0.03, 0.015), rel=0.05)  # the defaults


def test_leaving_the_envelope_stops_the_node_with_zero_torque() -> None:
    from cdam_control.excitation_node import ExcitationNode

    with ros_session() as (ctx, _):
        node = ExcitationNode(context=ctx, parameter_overrides=[Parameter("ramp", value=0.0)])
        plant = Plant(PRIOR)
        plant.reset((HANGING[0] + 0.6, 0.0))  # already outside the 0.5 rad envelope
        sent = _run(node, plant, 1.0)
        assert node.exit_code == 1 and sent.u == [[0.0, 0.0]]


def test_the_node_refuses_an_excitation_the_prior_says_is_too_strong() -> None:
    from cdam_control.excitation_node import ExcitationNode

    with ros_session() as (ctx, _), pytest.raises(ExcitationError, match="leaves the envelope"):
        ExcitationNode(context=ctx, parameter_overrides=[Parameter("torque", value=[0.4, 0.1])])


def test_the_node_levels_by_default_and_says_where_it_got() -> None:
    from cdam_control.excitation_node import ExcitationNode

    with ros_session() as (ctx, _):
        given = {"period": 2.0, "periods": 1, "ramp": 0.5, "levelling_periods": 3}
        node = ExcitationNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in given.items()])
        plant = Plant(PRIOR)
        plant.reset(HANGING)
        sent = _run(node, plant, 12.0)
        assert node.exit_code == 0 and sent.u[-1] == [0.0, 0.0]
        assert node.player.levelling is not None and "levelled in" in node.player.level_note
        assert np.abs(np.array(sent.u)).max(axis=0)[0] > 0.03 * 1.3  # raised above the start


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("torque", [math.nan, 0.04], "torque: two finite numbers"),
        ("rest", [0.0], "rest: two finite numbers"),
        ("periods", 0, "periods out of range. Min: 1,"),
        ("excursion", [math.inf, 0.5], "excursion: two finite numbers"),
        ("torque_limit", [1e9, 1e9], r"torque_limit: each in \(0, 18\]"),
        ("target_excursion", [0.1, -0.1], r"target_excursion: each in \[0, inf\]"),
        ("target_excursion", [math.nan, 0.1], "target_excursion: two finite numbers"),
        ("levelling_periods", 0, "levelling_periods out of range. Min: 1"),
    ],
)
def test_the_node_refuses_malformed_settings_with_the_reason(name: str, value: Any, message: str) -> None:
    from rclpy.exceptions import ParameterException

    from cdam_control.excitation_node import ExcitationNode

    # a range the descriptor states is refused by rclpy as the parameter is declared; the rest by
    # the schema's check (both end the executable with the one line, cdam_common.node.run)
    with ros_session() as (ctx, _), pytest.raises((ValueError, ParameterException), match=message):
        ExcitationNode(context=ctx, parameter_overrides=[Parameter(name, value=value)])


def _played(levelling: Levelling, prior: PlantParams, torque: tuple[float, float]) -> tuple[Player, list]:
    from cdam_control.excitation import play
    from cdam_control.rig import Rig, RigEffects

    exc = TorqueExcitation(HANGING, torque, band=(0.5, 2.0), period=2.0, periods=2, ramp=0.5)
    player = Player(exc, Watch(Envelope(HANGING, (0.5, 0.5), 5.0)), levelling)
    plant = Plant(prior)
    plant.reset(HANGING)
    played = play(player, Rig(plant, RigEffects(), 1e-3), 1e-3)
    return player, [played]


def test_levelling_raises_the_torque_of_an_arm_friction_holds_until_it_moves_its_target() -> None:
    sticky = PRIOR.with_(coulomb=(0.08, 0.04))
    lv = Levelling(target=(0.1, 0.1), torque_limit=(1.8, 1.8), periods=8)
    player, (played,) = _played(lv, sticky, (0.03, 0.015))
    assert player.ended is not None and player.ended[0] == 0 and "levelled in" in player.ended[1]
    assert player.scale[0] > 1.5 and player.scale[1] > 1.5  # friction held it: the torque went up
    assert player.levelled is not None and player.levelled > 0.0
    # the level is held over the measured periods: they repeat, at scale x the starting torque
    measured = played.u[(played.t >= player.levelled) & (played.t < player.end)]
    n_t = 2000
    np.testing.assert_allclose(measured[:n_t], measured[n_t : 2 * n_t], atol=1e-12)
    assert np.abs(measured).max(axis=0) == pytest.approx(np.array(player.scale) * (0.03, 0.015), rel=0.02)
    assert played.u[-1].tolist() == [0.0, 0.0]


def test_levelling_scales_no_joint_down_nor_past_the_limit() -> None:
    lv = Levelling(target=(0.01, 0.001), torque_limit=(1.8, 1.8), periods=3, overshoot=1e3)
    player, _ = _played(lv, PRIOR, (0.05, 0.02))  # moves more than the target at once
    assert player.scale == [1.0, 1.0] and "levelled in 1 periods" in player.level_note
    sticky = PRIOR.with_(coulomb=(1.0, 1.0))
    capped = Levelling(target=(0.2, 0.2), torque_limit=(0.1, 0.1), periods=4, step=10.0)
    player, (played,) = _played(capped, sticky, (0.03, 0.015))
    assert "not levelled in 4 periods" in player.level_note
    assert np.abs(played.u).max(axis=0) == pytest.approx((0.1, 0.1), rel=0.02)
    with pytest.raises(ExcitationError, match="target_excursion"):
        Levelling(target=(0.0, 0.1), torque_limit=(1.8, 1.8))


def test_a_joint_past_twice_its_target_halves_the_torque_before_the_envelope_must_stop_it() -> None:
    """Friction letting go: the torque that breaks an arm free moves it far more than the target.
    The guard halves the amplitudes at once and levels again; the envelope never has to stop it."""
    sticky = PRIOR.with_(coulomb=(0.08, 0.04))
    lv = Levelling(target=(0.03, 0.03), torque_limit=(1.8, 1.8), periods=8, step=3.0)
    player, (played,) = _played(lv, sticky, (0.03, 0.015))
    assert player.halved >= 1
    assert player.ended is not None and player.ended[0] == 0
    assert np.abs(played.y - np.array(HANGING)).max() < 0.5


def test_levelling_settles_below_a_level_that_overshot_instead_of_cycling_through_it() -> None:
    """An arm whose excursion leaps with the torque (friction letting go: 0.03 rad per unit of
    scale, 0.075 past a scale of 3), so only scales 3 to 3.2 move it its target without passing
    twice it. Raising by 1.4× overshoots from below every time; after a cut the raises stay
    under the lowest scale that overshot, and it levels there."""
    target = 0.12

    def excursion(scale: float) -> float:
        return (0.075 if scale >= 3.0 else 0.03) * scale

    exc = TorqueExcitation(HANGING, (0.03, 0.015), (0.5, 2.0), 1.0, 2, 0.0)
    player = Player(exc, Watch(Envelope(HANGING, (0.5, 0.5), 50.0)), Levelling((target, target), (1.8, 1.8), 20))
    k = 0
    while player.ended is None and k < 40_000:
        t = k * 1e-3
        s = math.sin(2 * math.pi * t)
        player.on_state(t, (HANGING[0] + excursion(player.scale[0]) * s, excursion(player.scale[1]) * s))
        k += 1
    assert player.ended is not None and player.ended[0] == 0, player.ended
    assert "levelled in" in player.level_note and "not levelled" not in player.level_note, player.level_note
    assert all(3.0 <= s < 3.2 for s in player.scale), player.scale
    assert 1 <= player.halved <= 3
    assert all(3.0 <= c <= 3.84 for c in player.ceiling), player.ceiling


def _drive(player: Player, excursion: Any, spike: float = 0.0, steps: int = 200_000) -> float:
    """`player` on a synthetic arm: joint j at rest + excursion(scale_j)·sin 2πt, plus `spike`
    rad for 10 ms at the top of every period's swing once a level is reached. Returns when it ended."""
    k = 0
    while player.ended is None and k < steps:
        t = k * 1e-3
        s = math.sin(2 * math.pi * t)
        kick = spike if player.levelled is not None and 0.25 <= t % 1.0 < 0.26 else 0.0
        player.on_state(t, (HANGING[0] + excursion(player.scale[0]) * s + kick, excursion(player.scale[1]) * s))
        k += 1
    return k * 1e-3


def test_a_level_that_held_is_not_cut_for_scatter_short_of_halfway_to_the_envelope() -> None:
    """Once a level has held a whole period, a joint past twice its target (the period-to-period
    scatter of a stick-slip arm) no longer cuts it: only one halfway from there to the
    envelope's edge does. While levelling, twice the target cuts, as before."""
    lv = Levelling((0.1, 0.1), (1.8, 1.8), 8)
    player = Player(
        TorqueExcitation(HANGING, (0.03, 0.015), (0.5, 2.0), 1.0, 4, 0.0),
        Watch(Envelope(HANGING, (0.5, 0.5), 50.0)),
        lv,
    )
    assert player.limit(0) == pytest.approx(0.2)
    _drive(player, lambda s: 0.1 * s, spike=0.12)  # 0.22 rad: past 2 x 0.1, short of (0.2 + 0.5) / 2
    assert player.limit(0) == pytest.approx(0.35)
    assert player.ended is not None and player.ended[0] == 0, player.ended
    assert player.relevelled == 0 and player.halved == 0
    assert any(line.startswith("period 1: ") for line in player.log), player.log


def test_a_level_cut_again_and_again_while_its_periods_play_ends_the_run_within_its_longest_plan() -> None:
    """A level reached, then cut while its periods play: levelled again (a few periods), at
    most MAX_RELEVELS times; the next cut ends the run with zero torque and the reason, inside
    the longest plan excitation_node allows (its watchdog stops a run past it)."""
    from cdam_control.excitation import MAX_RELEVELS

    lv = Levelling((0.1, 0.1), (1.8, 1.8), 8)
    player = Player(
        TorqueExcitation(HANGING, (0.03, 0.015), (0.5, 2.0), 1.0, 4, 0.0),
        Watch(Envelope(HANGING, (0.5, 0.5), 50.0)),
        lv,
    )
    ended = _drive(player, lambda s: 0.1 * s, spike=0.3)  # 0.4 rad: past halfway, inside the envelope
    assert player.ended is not None and player.ended[0] == 1, player.ended
    assert "the level does not hold" in player.ended[1], player.ended
    assert player.relevelled == MAX_RELEVELS
    assert ended < player.longest
    assert sum("every level cut" in line for line in player.log) == MAX_RELEVELS + 1, player.log
    assert player.on_state(ended, (HANGING[0], 0.0)) == (0.0, 0.0)
