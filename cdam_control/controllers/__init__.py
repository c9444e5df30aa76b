"""Joint-space controllers behind one interface (`Controller`): the paper's LESO + AST-FONTSMC
and the two baselines it is compared with."""

from __future__ import annotations

from typing import Any

from cdam_control.controllers.base import SIGNALS, Controller, ParamsError, params_from_mapping
from cdam_control.controllers.fntsmc import Fntsmc, FntsmcParams
from cdam_control.controllers.ladrc import Ladrc, LadrcParams
from cdam_control.controllers.proposed import Proposed, ProposedParams
from cdam_control.model import Vector

CONTROLLERS: dict[str, tuple[type[Controller], type]] = {
    "proposed": (Proposed, ProposedParams),
    "ladrc": (Ladrc, LadrcParams),
    "fntsmc": (Fntsmc, FntsmcParams),
}


def make_controller(name: str, params: Any, h: float, torque_limit: Vector) -> Controller:
    """Build controller `name` from its parameter dataclass (or a mapping of its parameters)."""
    if name not in CONTROLLERS:
        raise ParamsError(f"unknown controller '{name}'; accepted: {', '.join(CONTROLLERS)}")
    cls, pcls = CONTROLLERS[name]
    if params is None:
        params = pcls()
    elif not isinstance(params, pcls):
        params = params_from_mapping(pcls, params, name, complete=False)
    return cls(params, h, torque_limit)


__all__ = [
    "CONTROLLERS",
    "SIGNALS",
    "Controller",
    "Fntsmc",
    "FntsmcParams",
    "Ladrc",
    "LadrcParams",
    "ParamsError",
    "Proposed",
    "ProposedParams",
    "make_controller",
]
