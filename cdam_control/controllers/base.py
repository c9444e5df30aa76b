"""What every joint-space controller shares: the interface, the logged signals, validation."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from cdam_control.config import ConfigError
from cdam_control.model import Vector

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]

# One layout for every controller so that bags and analysis are uniform; a controller that
# has no such signal reports NaN. Order per field: joint 1, joint 2.
SIGNALS: tuple[str, ...] = ("e", "de", "q_hat", "dq_hat", "n_hat", "s", "eta1", "eta2", "u")


class ParamsError(ConfigError):
    """A controller parameter breaks a rule; the message names the parameter and the rule."""


def check_pairs(
    obj: Any, prefix: str, names: Sequence[str], rule: Callable[[float], bool], text: str, n: int = 2
) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, tuple) and len(v) == n):
            raise ParamsError(f"{prefix}.{name}: expected a list of {n} numbers (one per joint), got {v!r}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or not rule(x):
                raise ParamsError(f"{prefix}.{name}: every value must be {text}, got {list(v)}")


def params_from_mapping(cls: type, data: Any, prefix: str, complete: bool = True) -> Any:
    """Build a frozen parameter dataclass from a YAML/ROS mapping, refusing unknown keys and,
    when `complete`, a section given in part (as controller_node does): half a set of gains
    never runs with the other half silently taken from Table 1."""
    if not isinstance(data, dict):
        raise ParamsError(f"{prefix}: expected a mapping of parameters, got {type(data).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ParamsError(f"{prefix}: unknown parameter(s) {', '.join(unknown)}; accepted: {', '.join(sorted(names))}")
    missing = sorted(names - set(data))
    if complete and missing:
        raise ParamsError(f"{prefix}: a section given must be complete; missing {', '.join(missing)}")
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:  # missing required fields
        raise ParamsError(f"{prefix}: {exc}") from None


NAN = math.nan


class Controller(ABC):
    """A discrete joint-space controller at sample time h for two joints.

    `reset(q)` starts from a measured position; `step(q, q_r, dq_r, ddq_r)` takes one sample and
    returns the joint torques [N·m], saturated to `torque_limit`; `signals` then holds the
    internal signals of that sample in the SIGNALS layout (shape (len(SIGNALS), 2)).

    The per-joint arithmetic is scalar Python: with two joints numpy's per-call overhead costs
    more than it saves (bench/bench_controllers.py). Inputs may be sequences or arrays.
    """

    name: ClassVar[str]

    def __init__(self, params: Any, h: float, torque_limit: Vector) -> None:
        if not (h > 0 and math.isfinite(h)):
            raise ParamsError(f"sample time must be positive, got {h!r}")
        params.check(h)  # the rules that depend on the sample time
        self.params = params
        self.h = float(h)
        lim = np.asarray(torque_limit, dtype=float)
        if lim.shape != (2,) or not np.all(lim > 0):
            raise ParamsError(f"torque_limit: expected two positive numbers, got {torque_limit!r}")
        self.torque_limit = lim
        self._lim = lim.tolist()
        self._sig: list[float] = [NAN] * (2 * len(SIGNALS))
        self.u = [0.0, 0.0]
        self.saturated = [False, False]
        self.faulted = False

    @property
    def signals(self) -> FloatArray:
        """The last step's internal signals, shape (len(SIGNALS), 2)."""
        return np.array(self._sig).reshape(len(SIGNALS), 2)

    def signal_values(self) -> list[float]:
        """The same, flat in (signal, joint) order: what controller_state carries."""
        return self._sig

    @abstractmethod
    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        """Start from a measured position; `dq`, `n_hat` warm-start the estimates (e.g. from
        the controller this one replaces), zero when not given."""

    @abstractmethod
    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        """(velocity estimate, lumped-disturbance estimate N̂), None where there is none."""

    @abstractmethod
    def step(self, q: Vector, q_r: Vector, dq_r: Vector, ddq_r: Vector) -> FloatArray: ...

    def _saturate(self, u0: float, u1: float) -> list[float]:
        """Clip to the limits; a NaN (overflowing gains, say) becomes zero and sets `faulted`."""
        l0, l1 = self._lim
        self.faulted = u0 != u0 or u1 != u1
        if self.faulted:
            u0 = 0.0 if u0 != u0 else u0
            u1 = 0.0 if u1 != u1 else u1
        self.saturated = [abs(u0) > l0, abs(u1) > l1]
        self.u = [min(max(u0, -l0), l0), min(max(u1, -l1), l1)]
        return self.u
