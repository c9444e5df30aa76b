"""The guard: the supervisor's last rule, which stops an arm the law has lost (docs/safety.md).

Every tick, before the law runs, the measured link angles are checked against

- the arm's range: `lower` ≤ q ≤ `upper` per joint;
- the tracking error: |q_r − q| ≤ `max_error` per joint;
- the link velocity: |q̇| ≤ `max_velocity` per joint, q̇ the measured angle's difference low-passed
  over VELOCITY_TAU (one encoder step at 1 kHz reads 0.77 rad/s raw, 0.07 rad/s filtered).

A broken bound trips the guard: zero torque from that tick on, latched (the caller restarts
nothing on the next tick); only a deliberate reset clears it. The check is one compiled
function, `guard_check`, which both the supervisor (node, `cdam-sim`'s scalar loop) and
`kernel.closed_loop` call, on the constants `GuardParams.constants` and a state array of
`GUARD_STATE` values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cdam_control.controllers.base import ParamsError
from cdam_control.law_arrays import ArrayLayout

FloatArray = NDArray[np.float64]

VELOCITY_TAU = 0.01  # s, the velocity filter's time constant
# Bounds no parameter change can cross: the guard can be narrowed, never switched off.
MAX_ERROR_RANGE = (0.01, 1.0)  # rad
MAX_VELOCITY_RANGE = (0.1, 50.0)  # rad/s
LIMIT = math.radians(170.0)  # the default range, rad (wider than the reference's ±150°)
# The constants (`GuardParams.constants`), and the state: the filtered velocity, the previous
# angle, and whether an angle has been seen (0/1).
GUARD_CONSTANTS = ArrayLayout.of("lower", "upper", ("max_error", 1), ("max_velocity", 1), ("velocity_tau", 1))
_LOWER, _UPPER, _MAX_ERROR, _MAX_VELOCITY, _TAU = GUARD_CONSTANTS.starts
GUARD_STATE_LAYOUT = ArrayLayout.of("dq", "q_prev", ("primed", 1))
_DQ, _QPREV, _PRIMED = GUARD_STATE_LAYOUT.starts
GUARD_STATE = GUARD_STATE_LAYOUT.size
KINDS = ("", "below its lower limit", "above its upper limit", "tracking error", "velocity")


@dataclass(frozen=True)
class GuardParams:
    """The guard's bounds, validated once (a params file's `guard:` section, the node's `guard.*`)."""

    SECTION: ClassVar[str] = "guard"
    lower: tuple[float, float] = field(
        default=(-LIMIT, -LIMIT), metadata={"doc": "the arm below this [rad] per joint trips the guard"}
    )
    upper: tuple[float, float] = field(
        default=(LIMIT, LIMIT), metadata={"doc": "the arm above this [rad] per joint trips the guard"}
    )
    max_error: float = field(
        default=0.35,
        metadata={
            "doc": "a tracking error |q_r - q| above this [rad] trips the guard (zero torque, latched); "
            f"{MAX_ERROR_RANGE[0]:g} to {MAX_ERROR_RANGE[1]:g}",
            "range": MAX_ERROR_RANGE,
        },
    )
    max_velocity: float = field(
        default=8.0,
        metadata={
            "doc": "a link velocity above this [rad/s] (filtered over 10 ms) trips the guard; "
            f"{MAX_VELOCITY_RANGE[0]:g} to {MAX_VELOCITY_RANGE[1]:g}",
            "range": MAX_VELOCITY_RANGE,
        },
    )

    def __post_init__(self) -> None:
        lo, up = tuple(self.lower), tuple(self.upper)
        if not (
            len(lo) == len(up) == 2
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in lo + up)
            and all(a < b for a, b in zip(lo, up, strict=True))
        ):
            raise ParamsError(f"guard.lower/guard.upper: two finite values each, lower < upper, got {lo}, {up}")
        for name, (a, b) in (("max_error", MAX_ERROR_RANGE), ("max_velocity", MAX_VELOCITY_RANGE)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not a <= v <= b:
                raise ParamsError(
                    f"guard.{name}: {a:g} to {b:g} (a safety function: it can be narrowed, not switched off), got {v!r}"
                )
        object.__setattr__(self, "lower", tuple(float(v) for v in lo))
        object.__setattr__(self, "upper", tuple(float(v) for v in up))

    def check(self, h: float) -> None:
        """The rules that depend on the sample time: none (the common parameter-set protocol)."""

    @property
    def constants(self) -> FloatArray:
        """The array `guard_check` reads."""
        values = {"lower": self.lower, "upper": self.upper, "max_error": self.max_error}
        return GUARD_CONSTANTS.pack({**values, "max_velocity": self.max_velocity, "velocity_tau": VELOCITY_TAU})


def new_state() -> FloatArray:
    """A guard state that has seen no angle yet."""
    return np.zeros(GUARD_STATE)


def filtered_velocity(gs: FloatArray) -> tuple[float, float]:
    """The link velocities [rad/s] the guard checks (its 10 ms filter), from state `gs`."""
    return float(gs[_DQ]), float(gs[_DQ + 1])


@njit(cache=True, nogil=True)
def guard_check(gc: FloatArray, gs: FloatArray, y: FloatArray, qr0: float, qr1: float, dt: float) -> int:
    """One tick's check of the measured angles `y` against the reference (qr0, qr1), `dt` [s]
    after the previous check (the velocity filter's step; ignored on the first, and when ≤ 0). Updates the
    state `gs`. Returns 0, or 2·kind + joint of the first broken bound (kind: KINDS' index)."""
    if gs[_PRIMED] == 0.0:
        gs[_DQ] = 0.0
        gs[_DQ + 1] = 0.0
        gs[_PRIMED] = 1.0
        gs[_QPREV] = y[0]
        gs[_QPREV + 1] = y[1]
    elif dt > 0.0:  # a timer tick on the same sample has no new difference
        a = dt / (gc[_TAU] + dt)
        gs[_DQ] += a * ((y[0] - gs[_QPREV]) / dt - gs[_DQ])
        gs[_DQ + 1] += a * ((y[1] - gs[_QPREV + 1]) / dt - gs[_DQ + 1])
        gs[_QPREV] = y[0]
        gs[_QPREV + 1] = y[1]
    for j in range(2):
        if not y[j] >= gc[_LOWER + j]:  # a NaN is out of range too
            return 2 * 1 + j
        if not y[j] <= gc[_UPPER + j]:
            return 2 * 2 + j
    if not abs(qr0 - y[0]) <= gc[_MAX_ERROR]:
        return 2 * 3
    if not abs(qr1 - y[1]) <= gc[_MAX_ERROR]:
        return 2 * 3 + 1
    for j in range(2):
        if not abs(gs[_DQ + j]) <= gc[_MAX_VELOCITY]:
            return 2 * 4 + j
    return 0


def trip_kind(code: int) -> str:
    """What a trip `code` of `guard_check` says: the joint and the bound ("joint 2 velocity")."""
    kind, j = divmod(code, 2)
    return f"joint {j + 1} {KINDS[kind] if 0 < kind < len(KINDS) else f'code {code}'}"


def describe_trip(code: int, gc: FloatArray, gs: FloatArray, y: FloatArray, qr: tuple[float, float]) -> str:
    """The reason a trip `code` gives, with the values that broke the bound."""
    kind, j = divmod(code, 2)
    if kind == 1:
        detail = f"{y[j]:.4g} rad < guard.lower {gc[_LOWER + j]:.4g}"
    elif kind == 2:
        detail = f"{y[j]:.4g} rad > guard.upper {gc[_UPPER + j]:.4g}"
    elif kind == 3:
        detail = f"|q_r - q| = {abs(qr[j] - y[j]):.4g} rad > guard.max_error {gc[_MAX_ERROR]:.4g}"
    else:
        detail = f"|dq| = {abs(gs[_DQ + j]):.4g} rad/s > guard.max_velocity {gc[_MAX_VELOCITY]:.4g}"
    return f"guard tripped: {trip_kind(code)} ({detail}); zero torque until a reset"
