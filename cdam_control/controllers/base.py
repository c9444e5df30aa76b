"""What every joint-space controller shares: the interface, the logged signals, validation, the
compiled law's calling convention, saturation and the tuner's search-space description.

Arithmetic once: every controller's per-tick arithmetic is one compiled function, `law`, in its
own module, with the signature `LAW` below, and its restart is one compiled `reset` (`RESET`).
The class (`Controller`) validates, builds the law's constant and state arrays, and calls the law
on them; `kernel.closed_loop` calls the very same functions on the same arrays (it receives them as
first-class functions, so the kernel is compiled once and cached for every controller). This is
python-control's `NonlinearIOSystem(updfcn, ...)` pattern: the dynamics are functions, the class
wraps them.

The law's arguments (float64, C-contiguous):
    C    constants (1-d), laid out by the controller's module (a `law_arrays.ArrayLayout`)
    S    state (1-d), laid out likewise
    mem  a fractional bank (`fractional.gl_push`), the tuple (window weights, tail weights,
         node decays, window ring, tail filters); a law without one gets `NO_MEMORY`, ignored
    y    the link-side measurement q (2)
    th   the motor-side measurement θ (2), NaN where the driver gives none
    ref  the reference sample (3, 2): rows Q_R, DQ_R, DDQ_R = q_r, q̇_r, q̈_r
    lim  the torque limits (2)
    h    the sample time
    sig  out: the signals of this sample in the SIGNALS layout (len(SIGNALS)·2, joint fastest);
         the saturated torque is sig[-2:]
and it returns `saturate`'s flags: bit 0 a non-finite torque came in (it went out as zero),
bits 1 and 2 joint 1 and joint 2 saturated. The restart takes (C, S, mem, q, dq, n_hat): the
measured position and the warm starts of q̂̇ and N̂ (2 each).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np
from numba import njit, types
from numpy.typing import NDArray

from cdam_control.config import ParamsError
from cdam_control.model import Vector
from cdam_control.observers import DQ_HAT, HELD, Q_HAT

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]

# One layout for every controller so that bags and analysis are uniform; a controller that
# has no such signal reports NaN. Order per field: joint 1, joint 2.
SIGNALS: tuple[str, ...] = ("e", "de", "q_hat", "dq_hat", "n_hat", "s", "eta1", "eta2", "u")
N_SIG = 2 * len(SIGNALS)
# sig[SLOT[name] + joint]; the constants the compiled laws index with, in SIGNALS' order (a
# change to SIGNALS that they do not follow fails here, at import).
SLOT: dict[str, int] = {name: 2 * k for k, name in enumerate(SIGNALS)}
SIG_E, SIG_DE, SIG_Q_HAT, SIG_DQ_HAT, SIG_N_HAT, SIG_S, SIG_ETA1, SIG_ETA2, SIG_U = (SLOT[n] for n in SIGNALS)
U_SLOT = SIG_U  # sig[U_SLOT], sig[U_SLOT + 1]: the torque that goes out

# numba's types of the C-contiguous float64 arrays the laws (and the kernel) take
ARRAY1D = types.float64[::1]
ARRAY2D = types.float64[:, ::1]
ARRAY3D = types.float64[:, :, ::1]
# the fractional bank: window weights, tail weights, node decays, window ring, tail filters
MEMORY = types.Tuple((ARRAY3D, ARRAY3D, ARRAY1D, ARRAY2D, ARRAY2D))
Memory = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
LAW_SIGNATURE = types.int64(
    ARRAY1D, ARRAY1D, MEMORY, ARRAY1D, ARRAY1D, ARRAY2D, ARRAY1D, types.float64, ARRAY1D
)  # C, S, mem, y, th, ref, lim, h, sig
RESET_SIGNATURE = types.void(ARRAY1D, ARRAY1D, MEMORY, ARRAY1D, ARRAY1D, ARRAY1D)  # C, S, mem, q, dq, n_hat
Q_R, DQ_R, DDQ_R = 0, 1, 2  # the rows of a law's reference sample `ref`
LAW = types.FunctionType(LAW_SIGNATURE)
RESET = types.FunctionType(RESET_SIGNATURE)

FAULTED, SATURATED_1, SATURATED_2 = 1, 2, 4


def law(fn: Callable[..., int]) -> Any:
    """Compile a controller's law with the common signature (the kernel takes it as LAW)."""
    return njit(LAW_SIGNATURE, cache=True, nogil=True)(fn)


def reset_law(fn: Callable[..., None]) -> Any:
    """Compile a controller's restart with the common signature (RESET)."""
    return njit(RESET_SIGNATURE, cache=True, nogil=True)(fn)


@njit(cache=True, nogil=True)
def saturate(u0: float, u1: float, lim: FloatArray, sig: FloatArray) -> int:
    """Clip to the limits into sig's torque slots; a NaN (overflowing gains, say) becomes zero.
    Returns the flags (FAULTED, SATURATED_1, SATURATED_2)."""
    flags = 0
    if u0 != u0:
        u0 = 0.0
        flags |= FAULTED
    if u1 != u1:
        u1 = 0.0
        flags |= FAULTED
    if abs(u0) > lim[0]:
        flags |= SATURATED_1
    if abs(u1) > lim[1]:
        flags |= SATURATED_2
    n = sig.shape[0]
    sig[n - 2] = min(max(u0, -lim[0]), lim[0])
    sig[n - 1] = min(max(u1, -lim[1]), lim[1])
    return flags


@njit(cache=True, nogil=True, inline="always")
def no_signals(sig: FloatArray, first: int, stop: int) -> None:
    """NaN in the signal slots [first, stop) (SLOT offsets): the signals a law does not have."""
    for j in range(first, stop):
        sig[j] = math.nan


@njit(cache=True, nogil=True, inline="always")
def sig_pow(x: float, p: float) -> float:
    """sig(x)^p = |x|^p·sgn(x)."""
    return math.copysign(abs(x) ** p, x)


# --- the tuner's search space, declared beside each law ---------------------------------------


@dataclass(frozen=True)
class Dim:
    """One searched quantity; `per_joint` ones are searched for each joint (`name_1`, `name_2`)."""

    name: str
    low: float
    high: float
    log: bool = True
    per_joint: bool = True


@dataclass(frozen=True)
class Space:
    """What cdam-tune searches for one controller. By default every dimension is a parameter of
    the set; `to_params` / `from_params` map derived coordinates (a ratio that keeps an order, say)
    to and from the parameter set: to_params(values by dimension name, base set) -> keyword
    arguments of `replace(base, ...)`, from_params(set) -> values by dimension name."""

    dims: tuple[Dim, ...]
    to_params: Callable[[Mapping[str, Any], Any], dict[str, Any]] | None = None
    from_params: Callable[[Any], dict[str, Any]] | None = None
    # more starting points from a start set: (what it is, the keyword arguments of replace(set, ...))
    variants: Callable[[Any], list[tuple[str, dict[str, Any]]]] | None = None

    def values(self, p: Any) -> dict[str, float]:
        """A parameter set in the space's coordinates, clipped into it (for enqueueing a trial)."""
        v: dict[str, Any] = {f.name: getattr(p, f.name) for f in fields(p)}
        if self.from_params is not None:
            v.update(self.from_params(p))
        out: dict[str, float] = {}
        for d in self.dims:
            vals = v[d.name] if d.per_joint else (v[d.name],)
            for j, x in enumerate(vals):
                key = f"{d.name}_{j + 1}" if d.per_joint else d.name
                out[key] = float(min(max(x, d.low), d.high))  # as close as the space allows
        return out

    def params(self, values: Mapping[str, float], base: Any) -> Any:
        """The parameter set at a point of the space (flat `name_1`/`name_2` keys)."""
        by_name: dict[str, Any] = {}
        for d in self.dims:
            if d.per_joint:
                by_name[d.name] = (float(values[f"{d.name}_1"]), float(values[f"{d.name}_2"]))
            else:
                by_name[d.name] = float(values[d.name])
        kw = self.to_params(by_name, base) if self.to_params is not None else by_name
        return replace(base, **kw)


# --- the controller --------------------------------------------------------------------------

NAN = math.nan
# The fractional-bank placeholders of a law that has none (shapes gl_push would accept).
NO_MEMORY: Memory = (
    np.zeros((1, 1, 1)),
    np.zeros((1, 1, 1)),
    np.zeros(1),
    np.zeros((1, 2)),
    np.zeros((1, 1)),
)
_NO_THETA = np.full(2, NAN)


def _f64(x: Vector) -> FloatArray:
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(x, dtype=np.float64)


@dataclass(frozen=True)
class Compiled:
    """A controller as the compiled loop runs it: its law, its restart, and the arrays they work
    on (the controller's own, not copies: the kernel copies what it changes)."""

    law: Any
    reset: Any
    C: FloatArray
    S: FloatArray
    memory: Memory


class Controller(ABC):
    """A discrete joint-space controller at sample time h for two joints.

    `reset(q)` starts from a measured position; `step(q, q_r, dq_r, ddq_r)` takes one sample and
    returns the joint torques [N·m], saturated to `torque_limit`; `signals` then holds the
    internal signals of that sample in the SIGNALS layout (shape (len(SIGNALS), 2)).

    A subclass names its compiled `law` and `reset` (module functions made with `law()` and
    `reset_law()`), and builds `self.C`, `self.S` (and `self.memory` if it keeps a fractional
    bank) in its constructor; everything per tick is the law.
    """

    name: ClassVar[str]
    LAW: ClassVar[Any]
    RESET: ClassVar[Any]
    # The law reads the motor-side angle θ (`motor_states`): without it, it cannot run.
    uses_motor_angle: ClassVar[bool] = False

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
        self._lim = np.ascontiguousarray(lim)
        self._sig = np.full(N_SIG, NAN)
        self._sig[U_SLOT:] = 0.0
        self.C: FloatArray = np.zeros(1)
        self.S: FloatArray = np.zeros(1)
        self.memory = NO_MEMORY
        self._flags = 0
        self._law = type(self).LAW
        # the law's inputs, filled element by element (cheaper than an array per call)
        self._y, self._theta = np.zeros(2), np.zeros(2)
        self._ref = np.zeros((3, 2))
        self._ref_flat = self._ref.reshape(-1)

    @property
    def faulted(self) -> bool:
        """The last step's torque was non-finite (it went out as zero)."""
        return bool(self._flags & FAULTED)

    @property
    def saturated(self) -> list[bool]:
        """Per joint: the last step's torque was beyond the limit (it went out clipped)."""
        return [bool(self._flags & SATURATED_1), bool(self._flags & SATURATED_2)]

    @property
    def u(self) -> list[float]:
        """The last torque that went out (zero before the first step)."""
        return self._sig[U_SLOT:].tolist()

    @property
    def signals(self) -> FloatArray:
        """The last step's internal signals, shape (len(SIGNALS), 2)."""
        return self._sig.reshape(len(SIGNALS), 2).copy()

    def signal_values(self) -> list[float]:
        """The same, flat in (signal, joint) order: what controller_state carries."""
        return self._sig.tolist()

    def compiled(self) -> Compiled:
        """The law, restart and arrays the compiled loop runs this controller on (`kernel.pack`)."""
        return Compiled(type(self).LAW, type(self).RESET, self.C, self.S, self.memory)

    def reset(self, q: Vector, dq: Vector | None = None, n_hat: Vector | None = None) -> None:
        """Start from a measured position; `dq`, `n_hat` warm-start the estimates (e.g. from
        the controller this one replaces), zero when not given."""
        zero = np.zeros(2)
        type(self).RESET(
            self.C,
            self.S,
            self.memory,
            _f64(q),
            zero if dq is None else _f64(dq),
            zero if n_hat is None else _f64(n_hat),
        )
        self._sig[U_SLOT:] = 0.0

    @abstractmethod
    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        """(velocity estimate, lumped-disturbance estimate N̂), None where there is none."""

    def step(self, q: Vector, q_r: Vector, dq_r: Vector, ddq_r: Vector, theta: Vector | None = None) -> FloatArray:
        """One sample: the law on this controller's arrays. `theta`: the motor-side angles."""
        y, r = self._y, self._ref_flat  # a flat view: scalar stores are cheaper than 2-d ones
        y[0] = q[0]
        y[1] = q[1]
        r[2 * Q_R] = q_r[0]
        r[2 * Q_R + 1] = q_r[1]
        r[2 * DQ_R] = dq_r[0]
        r[2 * DQ_R + 1] = dq_r[1]
        r[2 * DDQ_R] = ddq_r[0]
        r[2 * DDQ_R + 1] = ddq_r[1]
        if theta is None:
            th = _NO_THETA
        else:
            th = self._theta
            th[0] = theta[0]
            th[1] = theta[1]
        self._flags = self._law(self.C, self.S, self.memory, y, th, self._ref, self._lim, self.h, self._sig)
        return self._sig[U_SLOT:].copy()


@njit(cache=True, nogil=True)
def leso_epilogue(
    S: FloatArray, sig: FloatArray, e0: float, e1: float, de0: float, de1: float, nh0: float, nh1: float
) -> None:
    """After a LESO law has saturated its torque into `sig`: the torque held in the LESO's state
    for its next prediction, and the signals every LESO law reports (e, ė, q̂, q̂̇, N̂)."""
    S[HELD] = sig[SIG_U]
    S[HELD + 1] = sig[SIG_U + 1]
    sig[SIG_E] = e0
    sig[SIG_E + 1] = e1
    sig[SIG_DE] = de0
    sig[SIG_DE + 1] = de1
    sig[SIG_Q_HAT] = S[Q_HAT]
    sig[SIG_Q_HAT + 1] = S[Q_HAT + 1]
    sig[SIG_DQ_HAT] = S[DQ_HAT]
    sig[SIG_DQ_HAT + 1] = S[DQ_HAT + 1]
    sig[SIG_N_HAT] = nh0
    sig[SIG_N_HAT + 1] = nh1
