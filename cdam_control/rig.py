"""The rig around the plant: what the joint encoders read, what the C610 + M2006 deliver, the
transport delay and the external torques. ROS-free, and the one model of them: `cdam-sim`
(`sim.simulate`, whose compiled twin `kernel.closed_loop` is held to it bit for bit) and
`plant_sim_node` in both modes run this code.

One period of the rig, as the controller sees it (docs/design.md §3):

    y_k = Q_enc(q_k)                                encoders (AMT102-V: 0.044°)
    u_k = controller(y_k, ...)                      the controller's command
    i   = clamp(Q_1mA(u_{k-d} / K_t), ±10 A)        ESC current (d = delay_samples)
    x_{k+1} = RK4(x_k, K_t·i, τ_ext,k)              plant, eqs (1)–(2), input held over h
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cdam_control.config import ConfigError
from cdam_driver.c610 import (
    COUNTS_PER_TURN,
    CURRENT_LIMIT,
    CURRENT_STEP,
    GEAR_RATIO,
    OUTPUT_RAD_PER_COUNT,
    OUTPUT_RAD_S_PER_RPM,
    TORQUE_CONSTANT,
    from_milliamps,
    to_milliamps,
)

FloatArray = NDArray[np.float64]

# M2006 P36 through the C610 (docs/design.md §6).
CURRENT_RESOLUTION = CURRENT_STEP  # A
ENCODER_RESOLUTION = math.radians(0.044)  # AMT102-V at the joint
# The C610's rotor angle at the joint: 8192 counts per rotor turn through the 36:1 gearbox.
MOTOR_RESOLUTION = OUTPUT_RAD_PER_COUNT
MAX_DELAY_SAMPLES = 100  # the longest transport delay a rig plays [periods]
# What integrates the plant: model.py's equations (model.Plant) or MuJoCo (mujoco_plant.MujocoPlant).
ENGINES = ("model", "mujoco")


def _fx(doc: str, lo: float, hi: float, live: bool) -> dict[str, Any]:
    # plant_sim_node declares each field as a parameter from this (cdam_common.node.declare_dataclass)
    return {"doc": doc, "range": (lo, hi), "live": live}


@dataclass(frozen=True)
class RigEffects:
    """Sensing, actuation and external torques of a rig (a scenario's, or plant_sim_node's
    parameters, declared from these fields). Zero resolutions mean ideal sensors/actuators.

    A new effect is a field here (with its metadata and rule) and its arithmetic in `sense`,
    `actuate` or `ExternalTorque` below: a `scenarios.Scenario` holds these whole, and the
    scalar loop, the compiled kernel and plant_sim_node all run them."""

    encoder_resolution: float = field(default=0.0, metadata=_fx("joint encoder step [rad] (0: ideal)", 0.0, 1.0, True))
    current_resolution: float = field(
        default=0.0, metadata=_fx("ESC current step [A] (0: ideal; topic mode)", 0.0, 1.0, False)
    )
    delay_samples: int = field(
        default=0,
        metadata=_fx("periods from a command to the current it sets (topic mode)", 0, MAX_DELAY_SAMPLES, False),
    )
    disturbance_amplitude: float = field(
        default=0.0, metadata=_fx("tau_d = A sin(2 pi f t) on both joints [N m]", 0.0, 10.0, True)
    )
    disturbance_frequency: float = field(default=1.0, metadata=_fx("f of tau_d [Hz]", 0.0, 1000.0, True))
    disturbance_stop: float = field(default=0.0, metadata=_fx("tau_d ends at this time [s] (0: never)", 0.0, 1e6, True))
    noise_std: float = field(default=0.0, metadata=_fx("Gaussian torque noise per period [N m]", 0.0, 10.0, True))
    current_limit: float = field(
        default=CURRENT_LIMIT, metadata=_fx("the ESC's current limit [A] (topic mode)", 1e-3, 100.0, False)
    )
    torque_constant: float = field(
        default=TORQUE_CONSTANT, metadata=_fx("M2006 P36 torque constant [N m/A]", 1e-3, 10.0, False)
    )

    @classmethod
    def experiment(
        cls, disturbance_amplitude: float = 0.0, disturbance_frequency: float = 1.0, noise_std: float = 0.0
    ) -> RigEffects:
        """The experiment's sensing and actuation (0.044° encoders, 1 mA current steps, one-sample
        delay) with these external torques: what a drawn rig meets."""
        return cls(
            encoder_resolution=ENCODER_RESOLUTION,
            current_resolution=CURRENT_RESOLUTION,
            delay_samples=1,
            disturbance_amplitude=disturbance_amplitude,
            disturbance_frequency=disturbance_frequency,
            noise_std=noise_std,
        )

    def __post_init__(self) -> None:
        for name in ("encoder_resolution", "current_resolution", "disturbance_amplitude", "noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"rig: '{name}' must be a number >= 0, got {v!r}")
        for name in ("disturbance_frequency", "disturbance_stop"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"rig: '{name}' must be a number >= 0, got {v!r}")
        for name in ("current_limit", "torque_constant"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"rig: '{name}' must be a positive number, got {v!r}")
        if not (isinstance(self.delay_samples, int) and 0 <= self.delay_samples <= MAX_DELAY_SAMPLES):
            raise ConfigError(
                f"rig: 'delay_samples' must be an integer in [0, {MAX_DELAY_SAMPLES}], got {self.delay_samples!r}"
            )


def rig_constants(effects: RigEffects) -> FloatArray:
    """The array `sense` and `actuate` read for `effects`."""
    e = effects
    return np.array(
        [
            e.encoder_resolution,
            MOTOR_RESOLUTION,
            e.current_resolution,
            e.current_limit,
            e.torque_constant,
            float(e.delay_samples),
        ]
    )


def delay_line(effects: RigEffects) -> FloatArray:
    """The ring `actuate` keeps the commands in flight in (zeros: nothing sent before the start)."""
    return np.zeros((max(effects.delay_samples, 1), 2))


@njit(cache=True, nogil=True)
def quantise(x: float, resolution: float) -> float:
    """A reading in steps of `resolution` (0: exact); half to even, as Python's round()."""
    return np.rint(x / resolution) * resolution if resolution > 0.0 else x


@njit(cache=True, nogil=True)
def motor_torque(
    u: float,
    current_resolution: float = 0.0,
    current_limit: float = CURRENT_LIMIT,
    torque_constant: float = TORQUE_CONSTANT,
) -> float:
    """Torque the C610 + M2006 deliver for a commanded torque: current steps, ±limit."""
    current = u / torque_constant
    if current_resolution > 0.0:
        current = np.rint(current / current_resolution) * current_resolution
    return min(max(current, -current_limit), current_limit) * torque_constant


# The slots of `rig_constants(effects)`, the array `sense` and `actuate` read.
_ENC, _MOT, _CUR, _LIM, _KT, _DELAY = range(6)


@njit(cache=True, nogil=True)
def sense(rc: FloatArray, x: FloatArray, y: FloatArray, theta: FloatArray) -> None:
    """What the controller reads of the plant state x: the joint encoders' link angles y and the
    C610s' rotor angles θ (motor side, joint units)."""
    y[0] = quantise(x[0], rc[_ENC])
    y[1] = quantise(x[1], rc[_ENC])
    theta[0] = quantise(x[4], rc[_MOT])
    theta[1] = quantise(x[5], rc[_MOT])


@njit(cache=True, nogil=True)
def actuate(rc: FloatArray, ring: FloatArray, i: int, u0: float, u1: float, out: FloatArray) -> int:
    """The joint torque the ESCs deliver (into `out`) for the command (u0, u1): the transport delay
    (a ring of `delay_samples` commands in flight, next slot i), then the current steps and limit.
    Returns the next slot."""
    if rc[_DELAY] > 0:
        w0 = ring[i, 0]
        w1 = ring[i, 1]
        ring[i, 0] = u0
        ring[i, 1] = u1
        i = (i + 1) % ring.shape[0]
    else:
        w0 = u0
        w1 = u1
    out[0] = motor_torque(w0, rc[_CUR], rc[_LIM], rc[_KT])
    out[1] = motor_torque(w1, rc[_CUR], rc[_LIM], rc[_KT])
    return i


def rotor_counts(theta: FloatArray, ratio: float = 1.0, direction: int = 1) -> NDArray[np.int64]:
    """The C610's rotor angle reading for motor-side joint angles θ, not wrapped (the frame
    carries it modulo 8192): θ · transmission · 36 gearbox, in 8192 counts per rotor turn."""
    rotor = direction * np.asarray(theta, dtype=float) * ratio * GEAR_RATIO
    return np.floor(rotor / (2 * math.pi) * COUNTS_PER_TURN).astype(np.int64)


def rotor_rpm(dtheta: FloatArray, ratio: float = 1.0, direction: int = 1) -> NDArray[np.int64]:
    """The C610's rotor speed reading [rpm, int16] for motor-side joint velocities θ̇."""
    rpm = direction * np.asarray(dtheta, dtype=float) * ratio * GEAR_RATIO * 60.0 / (2 * math.pi)
    return np.clip(np.round(rpm), -32768, 32767).astype(np.int64)


def motor_states(motor: FloatArray, applied: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """What driver_node publishes on `motor_states` for a recorded run (transmission 1,
    direction +1): position from the rotor counts, zero at the first sample; velocity from the
    rpm; effort = the torque of the current the ESC reports, the one that flowed over the period
    before (`applied[k]` flows over period k). `motor` is (n, 4) θ₁, θ₂, θ̇₁, θ̇₂."""
    counts = rotor_counts(motor[:, :2])
    position = (counts - counts[0]).astype(np.float64) * OUTPUT_RAD_PER_COUNT
    velocity = rotor_rpm(motor[:, 2:]).astype(np.float64) * OUTPUT_RAD_S_PER_RPM
    flowed = np.asarray(applied, dtype=np.float64)
    effort: FloatArray = np.vstack([np.zeros((1, flowed.shape[1])), flowed[:-1]])
    return position, velocity, effort


class Esc:
    """The C610's current loop as the CAN-mode simulator plays it: a first-order lag of time
    constant `lag` towards the commanded current, delivered in 1 mA steps within ±limit."""

    def __init__(self, h: float, lag: float, current_limit: float = CURRENT_LIMIT) -> None:
        if not (math.isfinite(lag) and lag >= 0):
            raise ConfigError(f"rig: current-loop lag must be >= 0 s, got {lag!r}")
        self.alpha = 1.0 if lag == 0 else 1.0 - math.exp(-h / lag)
        self.limit = current_limit
        self.target = 0.0  # A, what the last command frame asked
        self.current = 0.0  # A, what the loop delivers

    def step(self) -> float:
        """One period of the current loop: the current delivered [A], in 1 mA steps within the
        limit."""
        c = self.current + self.alpha * (self.target - self.current)
        self.current = min(max(from_milliamps(to_milliamps(c)), -self.limit), self.limit)
        return self.current


class ExternalTorque:
    """τ_ext of every period, drawn in blocks: the same numbers for one block of n as for n
    blocks of one (sin of k·h, then the Gaussian draws in period order)."""

    def __init__(self, effects: RigEffects, h: float, seed: int = 0) -> None:
        self.effects = effects
        self.h = h
        self.k = 0
        self.rng = np.random.default_rng(seed)

    def block(self, n: int) -> FloatArray:
        """τ_ext [N m] of the next `n` periods, shape (n, 2)."""
        e = self.effects
        tau = np.zeros((n, 2))
        if e.disturbance_amplitude:
            t = (self.k + np.arange(n)) * self.h
            d = e.disturbance_amplitude * np.sin(2.0 * math.pi * e.disturbance_frequency * t)
            if e.disturbance_stop:
                d[t >= e.disturbance_stop] = 0.0
            tau += d[:, None]
        if e.noise_std:
            tau += self.rng.normal(0.0, e.noise_std, size=(n, 2))
        self.k += n
        return tau


class PlantLike(Protocol):
    """What a rig drives: model.Plant, or mujoco_plant.MujocoPlant (the independent truth)."""

    x: list[float]

    def reset(self, q: Any, dq: Any = ..., u: Any = ...) -> None:
        """Start at the link angles `q` (with `dq` and the torque `u` where given)."""

    def step(self, u: list[float], tau_ext: list[float], h: float, n_sub: int | None = None) -> list[float]:
        """Advance one period `h` under the rotor torques `u` and the external torques `tau_ext`
        (in `n_sub` substeps, or the plant's own number); returns the new state."""

    def substeps(self, h: float) -> int:
        """Integration substeps per period `h`."""


class Rig:
    """A plant (model.Plant) behind the rig's sensors and actuators,
    stepped one period at a time. `measured()` is y_k; `step(u_k)` applies the delayed,
    quantised, limited command and the period's external torque, and returns the joint torque
    the motors produced."""

    BLOCK = 1000

    def __init__(self, plant: PlantLike, effects: RigEffects, h: float, seed: int = 0) -> None:
        self.plant = plant
        self.effects = effects
        self.h = h
        self.n_sub = plant.substeps(h)
        self.external = ExternalTorque(effects, h, seed)
        self._tau: list[list[float]] = []
        self._rc = rig_constants(effects)
        self._ring = delay_line(effects)
        self._slot = 0
        self._y, self._theta, self._out = np.zeros(2), np.zeros(2), np.zeros(2)

    def set_effects(self, effects: RigEffects) -> None:
        """New sensing/disturbance settings from the next period on (a live parameter change);
        the transport delay keeps its length."""
        if effects == self.effects:
            return  # another parameter changed: the stream goes on as drawn
        if effects.delay_samples != self.effects.delay_samples:
            raise ConfigError("rig: delay_samples cannot change while the rig runs")
        self.external.k -= len(self._tau)  # the periods drawn ahead are drawn again, with the new settings
        self._tau = []
        self.effects = self.external.effects = effects
        self._rc = rig_constants(effects)

    def _sense(self) -> None:
        sense(self._rc, np.asarray(self.plant.x, dtype=np.float64), self._y, self._theta)

    def measured(self) -> list[float]:
        """The link angles as the encoders read them now [rad]."""
        self._sense()
        return self._y.tolist()

    def read(self) -> tuple[list[float], list[float]]:
        """Both readings of one sense: the link angles y (encoders) and the motor-side angles θ
        as the C610 reads them (rotor counts at the joint)."""
        self._sense()
        return self._y.tolist(), self._theta.tolist()

    def next_external(self) -> list[float]:
        """τ_ext [N m] of the next period, per joint."""
        if not self._tau:
            self._tau = self.external.block(self.BLOCK).tolist()[::-1]
        return self._tau.pop()

    def actuate(self, u: list[float]) -> list[float]:
        """The joint torque the ESCs deliver for command u (after the transport delay)."""
        self._slot = actuate(self._rc, self._ring, self._slot, float(u[0]), float(u[1]), self._out)
        return self._out.tolist()

    def advance(self, torque: list[float]) -> None:
        """Integrate one period with the joint torque held and this period's τ_ext."""
        self.plant.step(torque, self.next_external(), self.h, self.n_sub)

    def step(self, u: list[float]) -> list[float]:
        """One period: the commands through the delay and the ESC onto the plant; returns the
        torque applied."""
        applied = self.actuate(u)
        self.advance(applied)
        return applied


# The base's acceleration amplitude the simulated arm takes [m/s^2]: a flying base's few g.
MAX_BASE_ACCELERATION = 50.0


def check_base_acceleration(a: tuple[float, float], engine: str) -> None:
    """`base_acceleration`: finite, at most MAX_BASE_ACCELERATION per axis, and only where the
    engine plays it (MuJoCo's moving base; model.py's equations have no base)."""
    if not all(math.isfinite(v) and abs(v) <= MAX_BASE_ACCELERATION for v in a):
        raise ConfigError(
            f"base_acceleration: two finite amplitudes of at most {MAX_BASE_ACCELERATION:g} m/s^2, got {list(a)}"
        )
    if engine != "mujoco" and any(a):
        raise ConfigError(f"base_acceleration: only engine mujoco moves the base; engine {engine} would ignore it")
