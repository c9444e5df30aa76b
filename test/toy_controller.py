"""A controller that is not the package's: a PD law on the measurement, written the way a new
controller is added (this one module, and one `register` line or one entry point naming `SPEC`),
for test_registry."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cdam_control.config import check_pairs
from cdam_control.controllers import ControllerSpec, register
from cdam_control.controllers.base import (
    DQ_R,
    Q_R,
    SIG_DE,
    SIG_E,
    SIG_Q_HAT,
    SIG_U,
    Controller,
    Dim,
    FloatArray,
    Memory,
    Pair,
    Space,
    law,
    no_signals,
    reset_law,
    saturate,
)
from cdam_control.law_arrays import ArrayLayout
from cdam_control.model import Vector


@dataclass(frozen=True)
class ToyParams:
    kp: Pair = field(default=(8.0, 6.0), metadata={"doc": "proportional gain [N m/rad], > 0"})
    kd: Pair = field(default=(0.15, 0.08), metadata={"doc": "derivative gain [N m s/rad], > 0"})

    def __post_init__(self) -> None:
        check_pairs(self, "toy", ("kp", "kd"), lambda x: x > 0, "> 0")

    def check(self, h: float) -> None:
        pass


SPACE = Space((Dim("kp", 0.5, 50.0), Dim("kd", 0.01, 1.0)))

# C: the gains, named as the parameters; S: the previous measurement.
TOY_C = ArrayLayout.of("kp", "kd")
TOY_S = ArrayLayout.of("q_prev")
KP, KD = TOY_C.starts
(Q_PREV,) = TOY_S.starts


@law
def toy_law(
    C: FloatArray,
    S: FloatArray,
    mem: Memory,
    y: FloatArray,
    th: FloatArray,
    ref: FloatArray,
    lim: FloatArray,
    h: float,
    sig: FloatArray,
) -> int:
    v = np.empty(2)
    for i in range(2):
        dq = (y[i] - S[Q_PREV + i]) / h
        S[Q_PREV + i] = y[i]
        e = ref[Q_R, i] - y[i]
        de = ref[DQ_R, i] - dq
        v[i] = C[KP + i] * e + C[KD + i] * de
        sig[SIG_E + i] = e
        sig[SIG_DE + i] = de
    no_signals(sig, SIG_Q_HAT, SIG_U)  # no estimates, surface or adaptive gains
    return saturate(v[0], v[1], lim, sig)


@reset_law
def toy_reset(C: FloatArray, S: FloatArray, mem: Memory, q: FloatArray, dq: FloatArray, n_hat: FloatArray) -> None:
    S[Q_PREV] = q[0]
    S[Q_PREV + 1] = q[1]


class Toy(Controller):
    name = "toy"
    LAW = toy_law
    RESET = toy_reset

    def __init__(self, params: ToyParams, h: float, torque_limit: Vector) -> None:
        super().__init__(params, h, torque_limit)
        self.C = TOY_C.pack({"kp": params.kp, "kd": params.kd})
        self.S = np.zeros(TOY_S.size)

    def estimates(self) -> tuple[list[float] | None, list[float] | None]:
        return None, None


SPEC = ControllerSpec(Toy, ToyParams, SPACE)  # what an entry point names (test_registry)


def install() -> None:
    register("toy", SPEC)
