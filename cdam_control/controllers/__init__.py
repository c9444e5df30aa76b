"""Joint-space controllers behind one interface (`Controller`): the paper's LESO + AST-FONTSMC
and the two baselines it is compared with.

The registry: a controller is its module (parameter dataclass, compiled law and restart, the
class, the tuner's search space, its stability conditions) plus one line below, or, from another
installed package, one entry point in the group `cdam_control.controllers` naming its
`ControllerSpec` (`toy = my_package.toy:SPEC`). Everything else (the params file, the node's
parameters, cdam-sim, the compiled batch, cdam-tune) reads this table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cdam_control import stability
from cdam_control.config import params_from_mapping
from cdam_control.controllers import composite, fntsmc, ladrc, proposed
from cdam_control.controllers.base import SIGNALS, Controller, Dim, ParamsError, Space
from cdam_control.controllers.fntsmc import Fntsmc, FntsmcParams
from cdam_control.controllers.ladrc import Ladrc, LadrcParams
from cdam_control.controllers.proposed import Proposed, ProposedParams
from cdam_control.model import Vector
from cdam_control.stability import Conditions


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: its class, its parameter dataclass, its search space, and the
    stability conditions a gain set of it can be checked against (`stability.Conditions`; None:
    it declares none, and `stability.violations` says so)."""

    cls: type[Controller]
    params: type
    space: Space
    conditions: Conditions | None = None


CONTROLLERS: dict[str, ControllerSpec] = {
    "proposed": ControllerSpec(Proposed, ProposedParams, proposed.SPACE, stability.PROPOSED),
    "ladrc": ControllerSpec(Ladrc, LadrcParams, ladrc.SPACE, stability.LADRC),
    "fntsmc": ControllerSpec(Fntsmc, FntsmcParams, fntsmc.SPACE, stability.FNTSMC),
    "composite": ControllerSpec(composite.Composite, composite.CompositeParams, composite.SPACE, stability.COMPOSITE),
}


def register(name: str, spec: ControllerSpec) -> None:
    """Add a controller at run time (a plug-in, or a test's toy law)."""
    if not name.isidentifier():
        raise ParamsError(f"controller name '{name}': must be an identifier (it names a parameter section)")
    if spec.cls.name != name:
        raise ParamsError(f"controller '{name}': its class is named '{spec.cls.name}'")
    CONTROLLERS[name] = spec


def spec_of(name: str) -> ControllerSpec:
    """The registered controller `name`; ParamsError naming the ones there are otherwise."""
    if name not in CONTROLLERS:
        raise ParamsError(f"unknown controller '{name}'; accepted: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]


def make_controller(name: str, params: Any, h: float, torque_limit: Vector) -> Controller:
    """Build controller `name` from its parameter dataclass (or a mapping of its parameters)."""
    spec = spec_of(name)
    if params is None:
        params = spec.params()
    elif not isinstance(params, spec.params):
        params = params_from_mapping(spec.params, params, name, complete=False)
    return spec.cls(params, h, torque_limit)


ENTRY_POINT_GROUP = "cdam_control.controllers"


def discover() -> list[str]:
    """Register the controllers installed packages declare in the entry-point group
    `cdam_control.controllers` (each names a `ControllerSpec`, or a function returning one, under
    the controller's name). Returns the names added. A plug-in that fails to load, or that would
    replace a controller already registered, is skipped with a warning saying why: the shipped
    laws keep running."""
    import warnings
    from importlib.metadata import entry_points

    added = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _SHIPPED:
            warnings.warn(
                f"controller plug-in '{ep.name}' ({ep.value}): a shipped controller has that name; skipped",
                stacklevel=2,
            )
            continue
        if ep.name in CONTROLLERS:  # registered already (an earlier discover, or register)
            continue
        try:
            spec = ep.load()
            if not isinstance(spec, ControllerSpec) and callable(spec):
                spec = spec()
            if not isinstance(spec, ControllerSpec):
                raise ParamsError(f"it names a {type(spec).__name__}, not a ControllerSpec")
            register(ep.name, spec)
        except Exception as exc:  # a broken plug-in must not take the shipped laws down with it
            warnings.warn(f"controller plug-in '{ep.name}' ({ep.value}) not registered: {exc}", stacklevel=2)
            continue
        added.append(ep.name)
    return added


_SHIPPED = frozenset(CONTROLLERS)
discover()


__all__ = [
    "CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "SIGNALS",
    "Controller",
    "ControllerSpec",
    "Dim",
    "Fntsmc",
    "FntsmcParams",
    "Ladrc",
    "LadrcParams",
    "ParamsError",
    "Proposed",
    "ProposedParams",
    "Space",
    "discover",
    "make_controller",
    "register",
    "spec_of",
]
