"""The controllers (the paper's three, and the composite in places; test_composite has the rest): the
equations as written, tracking on the plant, parameter rules."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdam_control.config import ConfigError
from cdam_control.controllers import CONTROLLERS, SIGNALS, ParamsError, make_controller
from cdam_control.controllers.fntsmc import FntsmcParams
from cdam_control.controllers.ladrc import LadrcParams
from cdam_control.controllers.proposed import Proposed, ProposedParams, ThetaOrderWarning, eta_rate
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.scenarios import POSE, Scenario
from cdam_control.sim import simulate
from cdam_control.trajectories import Sine

H = 1e-3
LIMIT = (1.8, 1.8)


def test_controller_yaml_is_table_1() -> None:
    cfg = load_controller_config("controller.yaml")
    p = cfg.proposed
    assert (p.m_bar, p.a1, p.a2, p.b1, p.b2, p.c1, p.c2) == (
        (0.01, 0.04),
        (1.5, 1.3),
        (1.5, 1.0),
        (0.05, 0.5),
        (0.99, 0.7),
        (0.85, 0.7),
        (0.99, 0.7),
    )
    assert (p.eta_max, p.eta_min, p.theta1, p.theta2, p.theta3, p.omega_o) == (
        (100.0, 80.0),
        (1.0, 1.0),
        (60.0, 80.0),
        (30.0, 30.0),
        (0.5, 0.5),
        (1800.0, 1300.0),
    )
    assert cfg.ladrc.omega_c == (26.0, 78.0) and cfg.ladrc.omega_o == (380.0, 160.0)
    f = cfg.fntsmc
    assert (f.alpha, f.beta, f.k1, f.k2, f.omega) == ((3.5, 4.0), (1.6, 1.6), (2.0, 2.0), (1.0, 1.0), (200.0, 100.0))
    assert cfg.joints == ("joint1", "joint2") and cfg.controller == "proposed" and cfg.rate_hz == 1000.0
    assert p == ProposedParams() and cfg.ladrc == LadrcParams() and f == FntsmcParams()


def test_table_1_theta_order_warns_but_loads() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ProposedParams()
    assert any(issubclass(w.category, ThetaOrderWarning) for w in caught)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ThetaOrderWarning)
        ProposedParams(theta1=(30.0, 30.0), theta2=(60.0, 80.0))  # the text's order: no warning


def test_eta_rate_is_eq_16() -> None:
    def r(eta: float, s: float) -> float:
        return eta_rate(eta, s, eta_min=1.0, eta_max=100.0, theta1=60.0, theta2=30.0, delta=0.05)

    assert r(100.0, 0.0) == -60.0 and r(120.0, 5.0) == -60.0  # at or above eta_max: -theta1
    assert r(50.0, 0.01) == -30.0 and r(50.0, -0.04) == -30.0  # in band, |s| < delta: -theta2
    assert r(50.0, 0.05) == 60.0 and r(50.0, -1.0) == 60.0  # in band, |s| >= delta: +theta1
    assert r(1.0, 0.0) == 60.0 and r(0.5, 0.0) == 60.0  # at or below eta_min: +theta1


def test_proposed_first_step_is_the_control_law() -> None:
    """One step from rest with a position error, checked term by term against eqs (10), (18)."""
    p = ProposedParams(omega_o=(300.0, 300.0), theta1=(10.0, 10.0), theta2=(20.0, 20.0))
    c = Proposed(p, H, (1e6, 1e6))
    c.reset([0.0, 0.0])
    q_r = np.array([0.01, -0.02])
    dq_r = np.array([0.1, 0.2])
    ddq_r = np.array([1.0, -1.0])
    u = c.step([0.0, 0.0], q_r, dq_r, ddq_r)
    # LESO from rest with zero measurement and zero torque stays at zero.
    e, de = q_r, dq_r
    a1, a2, b1, b2, c1, c2 = (np.array(getattr(p, k)) for k in ("a1", "a2", "b1", "b2", "c1", "c2"))
    f1, f2 = np.abs(e) ** c1 * np.sign(e), np.abs(e) ** c2 * np.sign(e)
    # First GL sample: D^α f(t₀) = h^(−α) f(t₀).
    s = de + a1 * H ** (-b1) * f1 + a2 * H ** (-(b2 - 1)) * f2
    eta1 = np.array(p.eta_init) + H * 10.0  # |s| >= delta: +theta1
    eta2 = np.array(p.theta3) * eta1
    phi = ddq_r + a1 * H ** (-(b1 + 1)) * f1 + a2 * H ** (-b2) * f2 + eta1 * np.sqrt(np.abs(s)) * np.sign(s)
    phi += eta2 * H * np.sign(s)
    np.testing.assert_allclose(c.signals[SIGNALS.index("s")], s, rtol=1e-12)
    np.testing.assert_allclose(u, np.array(p.m_bar) * phi, rtol=1e-12)


def test_fntsmc_boundary_layer_is_sat_of_s_over_phi_and_zero_is_the_papers_sgn() -> None:
    """One step from rest (ė = q̇_r, the filtered q̇ starting at 0): the law's switching term is
    M̄·ω·sgn(s) with φ = 0 and M̄·ω·sat(s/φ) with φ > 0, the rest of the law unchanged."""
    q_r, dq_r, ddq_r = np.array([0.002, -0.3]), np.array([0.0, 0.0]), np.array([0.0, 0.0])
    base = FntsmcParams(m_bar=(0.01, 0.02), omega=(100.0, 50.0))
    sgn = make_controller("fntsmc", base, H, (1e6, 1e6))
    sgn.reset([0.0, 0.0])
    u_sgn = np.array(sgn.step([0.0, 0.0], q_r, dq_r, ddq_r))
    s = np.array(sgn.signals[SIGNALS.index("s")])
    np.testing.assert_allclose(u_sgn, np.array(base.m_bar) * np.array(base.omega) * np.sign(s), rtol=1e-12)
    phi = (0.01, 0.01)  # joint 1 inside the layer (|s| ≈ 0.002), joint 2 outside (|s| > 0.3)
    lay = make_controller(
        "fntsmc", FntsmcParams(m_bar=(0.01, 0.02), omega=(100.0, 50.0), boundary_layer=phi), H, (1e6, 1e6)
    )
    lay.reset([0.0, 0.0])
    u_lay = np.array(lay.step([0.0, 0.0], q_r, dq_r, ddq_r))
    want = np.array(base.m_bar) * np.array(base.omega) * np.clip(s / np.array(phi), -1.0, 1.0)
    np.testing.assert_allclose(u_lay, want, rtol=1e-12)
    assert abs(u_lay[0]) < 0.5 * abs(u_sgn[0]) and u_lay[1] == u_sgn[1]
    with pytest.raises(ParamsError, match=r"fntsmc\.boundary_layer: every value must be >= 0"):
        FntsmcParams(boundary_layer=(-0.1, 0.0))


def _hold_against_a_load(params: FntsmcParams, load: float, seconds: float = 4.0) -> float:
    """A unit inertia at rest, held at q_r = 0 by `params` against a constant `load` torque
    (q̈ = u − load, semi-implicit Euler at H); the final error [rad]."""
    c = make_controller("fntsmc", params, H, (1e6, 1e6))
    c.reset([0.0, 0.0])
    q, dq = np.zeros(2), np.zeros(2)
    zero = [0.0, 0.0]
    for _ in range(round(seconds / H)):
        u = np.array(c.step(q.tolist(), zero, zero, zero))
        dq += H * (u - load)
        q += H * dq
    return float(-q[0])


def test_fntsmc_boundary_layer_leaves_a_load_error_that_the_conditional_integrator_removes() -> None:
    """Inside the layer the switching torque is M̄ω·s/φ, so a load G is held at s = φG/(M̄ω),
    where e + k₁ sig(e)^α = s once ė = 0 (approached from below, slowly: the terminal surface's
    sig(ė)^β); the conditional integrator (Seshagiri & Khalil 2005) takes the load on σ, e → 0."""
    base = {"m_bar": (1.0, 1.0), "omega": (20.0, 20.0), "k1": (2.0, 2.0), "k2": (0.1, 0.1)}
    phi, load = 0.05, 0.4
    plain = _hold_against_a_load(FntsmcParams(**base, boundary_layer=(phi, phi)), load, 8.0)
    s = phi * load / 20.0  # 0.001 rad
    assert 0.7 * s < plain + 2.0 * abs(plain) ** 3.5 < s
    integral = _hold_against_a_load(
        FntsmcParams(**base, boundary_layer=(phi, phi), integral_rate=(5.0, 5.0)), load, 8.0
    )
    assert abs(integral) < 0.05 * plain
    with pytest.raises(ParamsError, match=r"fntsmc\.integral_rate needs a boundary_layer > 0"):
        FntsmcParams(integral_rate=(5.0, 0.0))
    with pytest.raises(ParamsError, match=r"fntsmc\.integral_rate: every value must be >= 0"):
        FntsmcParams(boundary_layer=(phi, phi), integral_rate=(-1.0, 0.0))


def test_saturation_and_observer_sees_the_saturated_torque() -> None:
    c = make_controller("ladrc", None, H, (0.1, 0.1))
    c.reset([0.0, 0.0])
    u = c.step([0.0, 0.0], [1.0, -1.0], [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(u, [0.1, -0.1])
    assert all(c.saturated)
    np.testing.assert_allclose(c.u, u)


@pytest.mark.parametrize(("name", "rmse_bound"), [("proposed", 1.0), ("ladrc", 0.3), ("fntsmc", 5.0)])
def test_tracks_a_slow_sine_on_the_default_plant(name: str, rmse_bound: float) -> None:
    """Retuned gains (config/controller_retuned.yaml); Table 1 does not track this plant (README)."""
    cfg = load_controller_config("controller_retuned.yaml")
    sc = Scenario("slow", "slow sine", Sine(offset=POSE, amplitude=(0.3, 0.3), period=(8.0, 8.0)))
    run = simulate(sc, make_controller(name, cfg.params_for(name), H, cfg.torque_limit), 4.0)
    assert max(run.metrics.rmse_deg) < rmse_bound
    assert np.all(np.isfinite(run.signals[:, SIGNALS.index("u")]))


def test_signals_are_nan_where_a_controller_has_none() -> None:
    for name in CONTROLLERS:
        c = make_controller(name, None, H, LIMIT)
        c.reset(POSE)
        c.step(POSE, POSE, (0.0, 0.0), (0.0, 0.0), theta=POSE)
        has_eta = not np.isnan(c.signals[SIGNALS.index("eta1")]).any()
        assert has_eta == (name in ("proposed", "composite"))
        assert np.isfinite(c.signals[SIGNALS.index("u")]).all()


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (ProposedParams, {"b1": (0.05, 1.2)}, "proposed.b1: every value must be in \\(0, 1\\)"),
        (ProposedParams, {"c2": (0.0, 0.7)}, "proposed.c2"),
        (ProposedParams, {"a1": (-1.0, 1.0)}, "proposed.a1: every value must be > 0"),
        (ProposedParams, {"eta_min": (100.0, 1.0)}, "eta_min must be < proposed.eta_max"),
        (ProposedParams, {"eta_init": (0.5, 1.0)}, "eta_init must lie in"),
        (ProposedParams, {"m_bar": (0.01,)}, "expected a list of 2 numbers"),
        (ProposedParams, {"omega_o": (math.nan, 1.0)}, "proposed.omega_o"),
        (ProposedParams, {"frac_window": 1.5}, "frac_window"),
        (LadrcParams, {"omega_c": (0.0, 1.0)}, "ladrc.omega_c"),
        (FntsmcParams, {"beta": (2.5, 1.6)}, "fntsmc.beta: every value must be in \\(1, 2\\)"),
        (FntsmcParams, {"alpha": (1.5, 4.0)}, "fntsmc.alpha must be > fntsmc.beta"),
    ],
)
def test_parameter_rules(cls: type, kwargs: dict, message: str) -> None:
    with pytest.raises(ParamsError, match=message):
        cls(**kwargs)


def test_observer_bandwidth_rule_depends_on_h() -> None:
    with pytest.raises(ParamsError, match="omega_o\\*h must be in"):
        make_controller("proposed", ProposedParams(omega_o=(6000.0, 1300.0)), H, LIMIT)
    make_controller("proposed", ProposedParams(omega_o=(6000.0, 1300.0)), 1e-4, LIMIT)


def test_unknown_controller_and_keys() -> None:
    with pytest.raises(ParamsError, match="unknown controller 'pid'; accepted: proposed, ladrc, fntsmc"):
        make_controller("pid", None, H, LIMIT)
    with pytest.raises(ParamsError, match="unknown parameter\\(s\\) gain"):
        make_controller("ladrc", {"gain": 1.0}, H, LIMIT)


def test_params_file_errors(tmp_path: Path) -> None:
    base = yaml.safe_load(
        Path(load_controller_config.__code__.co_filename).parents[1].joinpath("config", "controller.yaml").read_text()
    )
    cases = [
        (
            {"controller": {"ros__parameters": {**base["controller"]["ros__parameters"], "controller": "pid"}}},
            "'pid' is not one of",
        ),
        (
            {"controller": {"ros__parameters": {**base["controller"]["ros__parameters"], "gains": 1}}},
            "unknown parameter\\(s\\) gains",
        ),
        ({"other_node": {}}, "expected 'controller: ros__parameters"),
    ]
    for i, (data, message) in enumerate(cases):
        f = tmp_path / f"c{i}.yaml"
        f.write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError, match=message):
            load_controller_config(f)
    bad = base["controller"]["ros__parameters"]
    bad["proposed"]["b2"] = [0.99, 1.7]
    f = tmp_path / "b2.yaml"
    f.write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match=f"{f}: proposed.b2"):
        load_controller_config(f)


def test_controller_config_rules() -> None:
    with pytest.raises(ParamsError, match="joints"):
        ControllerConfig(joints=("a", "a"))
    with pytest.raises(ParamsError, match="torque_limit"):
        ControllerConfig(torque_limit=(1.0, -1.0))
    # the node's descriptor range and the config's rule are one (the config took any rate > 0)
    from cdam_control.params import RATE_RANGE

    for rate in (0.5, 20000.0):
        with pytest.raises(ParamsError, match="rate_hz: 1 to 10000 Hz"):
            ControllerConfig(rate_hz=rate)
    assert ControllerConfig(rate_hz=RATE_RANGE[1]).h == pytest.approx(1e-4)


def test_every_gain_is_described_once_in_its_dataclass() -> None:
    """The parameter schema: type, default, rule (__post_init__/check) and description in one
    place; controller_node declares its descriptors from it."""
    from dataclasses import fields

    for name, spec in CONTROLLERS.items():
        for f in fields(spec.params):
            doc = f.metadata.get("doc", "")
            assert doc and len(doc) > 5, f"{name}.{f.name} has no description"
