"""Controller parameter files: the ROS params-file layout (`<node>: ros__parameters: ...`) read
without ROS, into validated frozen dataclasses. The controller node reads the same file."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from cdam_common.schema import check, param
from cdam_common.shared_parameters import ManagedParameters, StatsParameters
from cdam_common.timing import Realtime
from cdam_common.wire import MAX_STAMP_LEAD
from cdam_control.config import ConfigError, load_yaml, params_from_mapping
from cdam_control.controllers import CONTROLLERS, ParamsError
from cdam_control.guard import GuardParams
from cdam_control.kicks import KickParams
from cdam_driver.c610 import CURRENT_LIMIT, MAX_TRANSMISSION, TORQUE_CONSTANT

NODE_NAME = "controller"
# What the actuator can give at the joint: C610 10 A x M2006 P36 0.18 N m/A, through the largest
# cable reduction the driver accepts.
MAX_JOINT_TORQUE = CURRENT_LIMIT * TORQUE_CONSTANT * MAX_TRANSMISSION
# The stale-state rule stays a safety function: the law never runs on (and the watchdog never
# waits for) joint states older than this [s].
MAX_STATE_TIMEOUT = 0.2
# controller_node's sample rate [Hz]: the descriptor's range and ControllerConfig's rule.
RATE_RANGE = (1.0, 10000.0)


def check_torque_limit(limit: list[float] | tuple[float, ...]) -> None:
    """A torque limit a node takes besides the controller's (reference_node, excitation_node):
    each in (0, MAX_JOINT_TORQUE], as the controller's own."""
    if not all(isinstance(x, (int, float)) and 0 < x <= MAX_JOINT_TORQUE for x in limit):
        raise ParamsError(
            f"torque_limit: each in (0, {MAX_JOINT_TORQUE:g}] N m (the C610 through the largest cable reduction; "
            f"the controller's own limit is at most that), got {list(limit)}"
        )


def check_joint_range(lower: tuple[float, ...], upper: tuple[float, ...]) -> None:
    """controller_node's joint_lower / joint_upper: two finite values each, lower < upper."""
    if not (
        len(lower) == len(upper) == 2
        and all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in zip(lower, upper, strict=True))
    ):
        raise ParamsError(
            f"joint_lower/joint_upper: two finite values each, lower < upper, got {list(lower)}, {list(upper)}"
        )


@dataclass(frozen=True)
class ControllerConfig:
    """controller_node's set, as a params file or the node's parameters give it: joints, rate, the
    active controller, torque limits, the guard, and every registered controller's gains."""

    joints: tuple[str, ...] = ("joint1", "joint2")
    rate_hz: float = 1000.0
    controller: str = "proposed"
    torque_limit: tuple[float, float] = (1.8, 1.8)
    state_timeout: float = 0.02
    # One parameter set per registered controller (`controllers.CONTROLLERS`), by name; a name not
    # given gets its defaults. Read as `cfg.params_for(name)` or `cfg.<name>`.
    gains: Any = ()  # Mapping[str, params] given; tuple[tuple[str, params], ...] kept
    # The arm's bounds, checked before the law every tick (cdam_control/guard.py).
    guard: GuardParams = field(default_factory=GuardParams)
    # Motor-side kicks added to the law's torque for an identification run (cdam_control/kicks.py).
    kick: KickParams = field(default_factory=KickParams)

    def __post_init__(self) -> None:
        given = dict(self.gains)
        unknown = sorted(set(given) - set(CONTROLLERS))
        if unknown:
            raise ParamsError(f"unknown controller section(s) {', '.join(unknown)}; accepted: {', '.join(CONTROLLERS)}")
        sets = []
        for name, spec in CONTROLLERS.items():
            p = given.get(name)
            if p is None:
                p = spec.params()
            elif not isinstance(p, spec.params):
                raise ParamsError(f"{name}: expected {spec.params.__name__}, got {type(p).__name__}")
            sets.append((name, p))
        object.__setattr__(self, "gains", tuple(sets))  # hashable, in registry order
        if not (
            isinstance(self.joints, tuple)
            and len(self.joints) == 2
            and len(set(self.joints)) == 2
            and all(isinstance(j, str) and j for j in self.joints)
        ):
            raise ParamsError(f"joints: expected two distinct joint names, got {self.joints!r}")
        if not isinstance(self.guard, GuardParams):
            raise ParamsError(f"guard: expected GuardParams, got {type(self.guard).__name__}")
        if not isinstance(self.kick, KickParams):
            raise ParamsError(f"kick: expected KickParams, got {type(self.kick).__name__}")
        if self.controller not in CONTROLLERS:
            raise ParamsError(f"controller: '{self.controller}' is not one of {', '.join(CONTROLLERS)}")
        for name in ("rate_hz", "state_timeout"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ParamsError(f"{name}: must be a positive number, got {v!r}")
        if not RATE_RANGE[0] <= self.rate_hz <= RATE_RANGE[1]:
            raise ParamsError(f"rate_hz: {RATE_RANGE[0]:g} to {RATE_RANGE[1]:g} Hz, got {self.rate_hz!r}")
        t = self.torque_limit
        if not (
            isinstance(t, tuple)
            and len(t) == 2
            and all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in t)
        ):
            raise ParamsError(f"torque_limit: expected two positive numbers, got {t!r}")
        if self.state_timeout > MAX_STATE_TIMEOUT:
            raise ParamsError(
                f"state_timeout: at most {MAX_STATE_TIMEOUT:g} s (a safety function), got {self.state_timeout!r}"
            )
        if any(x > MAX_JOINT_TORQUE for x in t):
            raise ParamsError(
                f"torque_limit: at most {MAX_JOINT_TORQUE:g} N m per joint (the C610's 10 A x 0.18 N m/A through a "
                f"cable reduction of at most {MAX_TRANSMISSION:g}:1), got {list(t)}"
            )

    @property
    def h(self) -> float:
        """The sample time 1/rate_hz [s]."""
        return 1.0 / self.rate_hz

    def params_for(self, name: str) -> Any:
        """The gains of controller `name`; ParamsError naming the ones there are otherwise."""
        for n, p in self.gains:
            if n == name:
                return p
        raise ParamsError(f"unknown controller '{name}'; accepted: {', '.join(CONTROLLERS)}")

    def __getattr__(self, name: str) -> Any:
        # only reached for names that are no field: a controller's set, as `cfg.ladrc`
        if name.startswith("__") or name == "gains":
            raise AttributeError(name)
        try:
            return self.params_for(name)
        except ParamsError:
            raise AttributeError(f"ControllerConfig has no attribute or controller '{name}'") from None


# What the controller's supervisor asks of a request to switch controller or gains [s].
MIN_SWITCH_INTERVAL = 0.02
# The trajectory rules' defaults: the joints' range, and the speeds a trajectory may ask.
JOINT_LIMIT = math.radians(150.0)


@dataclass(frozen=True)
class ControllerNodeParameters:
    """controller_node's own parameters (cdam_common.schema; its gains and guard are declared
    from their own dataclasses, the real-time ones by cdam_common.node). The first five are the
    ControllerConfig a params file also gives cdam-sim; the rest are the node's alone."""

    joints: tuple[str, str] = param(ControllerConfig.joints, "joint names, in the order of every per-joint list")
    rate_hz: float = param(
        ControllerConfig.rate_hz, "nominal sample rate [Hz]; restart to change", lo=RATE_RANGE[0], hi=RATE_RANGE[1]
    )
    # not choices: a controller registered after this module loaded is one too (ControllerConfig checks)
    controller: str = param(ControllerConfig.controller, f"active controller: {', '.join(CONTROLLERS)}", live=True)
    torque_limit: tuple[float, float] = param(
        ControllerConfig.torque_limit, "|u| limit per joint [N m], > 0", live=True
    )
    state_timeout: float = param(
        ControllerConfig.state_timeout,
        f"joint_states older than this [s] give zero torque; a safety function: at most {MAX_STATE_TIMEOUT:g} s",
        lo=1e-4,
        hi=MAX_STATE_TIMEOUT,
        live=True,
    )
    trigger: str = param("joint_states", "tick on each message or on a timer", choices=("joint_states", "timer"))
    max_stamp_lead: float = param(
        0.05,
        f"joint_states stamped more than this [s] ahead of the node's clock are refused; at most {MAX_STAMP_LEAD:g} s",
        lo=0.0,
        hi=MAX_STAMP_LEAD,
        live=True,
    )
    switch_min_interval: float = param(
        0.25,
        "a controller or gain change is refused within this time [s] of the last one (or while a blend runs); at "
        f"least {MIN_SWITCH_INTERVAL:g} s, and a request is checked against the interval in force before it",
        lo=MIN_SWITCH_INTERVAL,
        hi=60.0,
        live=True,
    )
    switch_blend: float = param(
        0.05, "blend time [s] when the controller or its gains change", lo=0.0, hi=5.0, live=True
    )
    joint_lower: tuple[float, float] = param(
        (-JOINT_LIMIT, -JOINT_LIMIT), "lowest reference position per joint [rad]", live=True
    )
    joint_upper: tuple[float, float] = param(
        (JOINT_LIMIT, JOINT_LIMIT), "highest reference position per joint [rad]", live=True
    )
    max_velocity: float = param(10.0, "a trajectory faster than this [rad/s] is refused", lo=1e-3, hi=1e3, live=True)
    max_acceleration: float = param(
        500.0, "a trajectory accelerating more than this [rad/s^2] is refused", lo=1e-3, hi=1e6, live=True
    )
    max_reference_jump: float = param(
        0.05,
        "a trajectory starting this far [rad] from the reference in force is refused (one taken over 0.25 s "
        "after its start, while the reference rests, is joined instead)",
        lo=0.0,
        hi=10.0,
        live=True,
    )
    resume_window: float = param(
        0.1,
        "after a zero for lost input (stale or missing joint_states or motor_states) no longer than this [s], "
        "the law restarts from its own estimates (velocity, lumped disturbance) instead of from rest; 0: always "
        "from rest. A guard trip, a non-finite torque and a reset or activation always restart from rest",
        lo=0.0,
        hi=1.0,
        live=True,
    )
    monitor_decimation: int = param(
        10,
        "in control_manager: torque_command (for bags and monitors) every n-th tick, while subscribed",
        lo=1,
        hi=1000,
    )

    def __post_init__(self) -> None:
        check(self)


# The fields of a ControllerConfig among the node's parameters (a params file gives them to
# cdam-sim); its gains, guard and kicks are sections of their own.
SECTIONS = (GuardParams, KickParams)
CONFIG_NAMES = tuple(
    f.name for f in fields(ControllerConfig) if f.name not in ("gains", *(c.SECTION for c in SECTIONS))
)
# controller_node's parameters that are no part of a ControllerConfig (its trajectory rules,
# real-time settings): cdam-sim accepts a node's params file with them and leaves them to the
# node. test_controller_node checks that this is exactly what the node declares besides the set.
NODE_ONLY = (
    *(f.name for f in fields(ControllerNodeParameters) if f.name not in CONFIG_NAMES),
    *(f.name for cls in (Realtime, StatsParameters, ManagedParameters) for f in fields(cls)),
)


def load_controller_config(path: str | Path = "controller.yaml") -> ControllerConfig:
    """Read a params file; unknown keys, wrong types and broken rules raise ConfigError."""
    p, data = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected '{NODE_NAME}: ros__parameters: ...' at the top level")
    node = data.get(NODE_NAME, data.get("/**"))
    if not isinstance(node, dict) or not isinstance(node.get("ros__parameters"), dict):
        raise ConfigError(f"{p}: expected '{NODE_NAME}: ros__parameters: ...' at the top level")
    params = dict(node["ros__parameters"])
    kwargs: dict[str, Any] = {}
    try:
        sets = {}
        for name, spec in CONTROLLERS.items():
            if name in params:
                sets[name] = params_from_mapping(spec.params, params.pop(name), name)
        for cls in SECTIONS:  # may be given in part: each value has a safe default
            if cls.SECTION in params:
                kwargs[cls.SECTION] = params_from_mapping(cls, params.pop(cls.SECTION), cls.SECTION, False)
        for name in NODE_ONLY:
            params.pop(name, None)
        known = set(CONFIG_NAMES)
        unknown = sorted(set(params) - known)
        if unknown:
            accepted = ", ".join(sorted(known | set(CONTROLLERS) | set(NODE_ONLY) | {c.SECTION for c in SECTIONS}))
            raise ParamsError(f"unknown parameter(s) {', '.join(unknown)}; accepted: {accepted}")
        for k, v in params.items():
            kwargs[k] = tuple(v) if isinstance(v, list) else v
        cfg = ControllerConfig(**kwargs, gains=sets)
        for name in CONTROLLERS:
            cfg.params_for(name).check(cfg.h)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return cfg
