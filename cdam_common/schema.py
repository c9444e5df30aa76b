"""A node's parameters declared once, as a frozen dataclass whose fields say what each one is: its
default, description, range or choices, and whether it may change at run time (the
generate_parameter_library idea, in plain Python). `cdam_common.node.declare_dataclass` declares
them from it with their descriptors, `read_dataclass` reads them back into an instance (whose
`__post_init__` calls `check`), `live_names` is the run-time set, and `cdam_control.paramdoc`
writes docs/parameters.md from the declarations. ROS-free: a schema imports nothing of rclpy.

    @dataclass(frozen=True)
    class ExcitationParameters:
        period: float = param(10.0, "multisine period [s]", lo=0.1, hi=1000.0)
        def __post_init__(self) -> None:
            check(self)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import field, fields
from typing import Any, cast


def param(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    live: bool = False,
    choices: Sequence[str] = (),
    any_length: bool = False,
    element: type | None = None,
) -> Any:
    """A dataclass field that is a node parameter. `lo`/`hi`: its range (an integer's, or each
    number of a list's, inclusive); `choices`: the strings it may be; `live`: it may change at
    run time (read-only otherwise). A tuple default is a ROS array of its element's type, as
    long as the default unless `any_length`; an array of strings holds distinct names. An empty
    tuple default names its `element` type (int, float or str): it is declared by that type,
    with no value, and reads back as the empty tuple while none is given."""
    if default == () and element not in (int, float, str):
        raise TypeError(f"param: an empty tuple default needs element=int, float or str, got {element!r}")
    md: dict[str, Any] = {"doc": doc, "live": live, "any_length": any_length, "element": element}
    if lo is not None or hi is not None:
        md["range"] = (-math.inf if lo is None else lo, math.inf if hi is None else hi)
    if choices:
        md["choices"] = tuple(choices)
    return field(default=default, metadata=md)


def _shown(choices: Sequence[str], sep: str) -> str:
    return sep.join(c or "''" for c in choices)


def description(f: Any) -> str:
    """A field's parameter description: its choices first, where it has them."""
    doc = str(f.metadata.get("doc", f.name))
    choices = f.metadata.get("choices")
    return f"{_shown(choices, ' | ')}: {doc}" if choices else doc


def live_names(cls: type, prefix: str = "") -> list[str]:
    """The parameters of `cls` that may change at run time, as declared (`prefix.field`)."""
    return [f"{prefix}.{f.name}" if prefix else f.name for f in fields(cls) if f.metadata.get("live", True)]


def check(obj: Any) -> None:
    """Hold every field of `obj` to its declaration: finite numbers, a list as long as its default,
    within its range, one of its choices; a ValueError names the parameter and the rule."""
    for f in fields(obj):
        v, d = getattr(obj, f.name), cast(Any, f.default)
        values = list(v) if isinstance(v, tuple) else [v]
        numbers = [x for x in values if isinstance(x, (int, float)) and not isinstance(x, bool)]
        names = isinstance(d, tuple) and bool(d) and isinstance(d[0], str)
        sized = isinstance(d, tuple) and bool(d) and not f.metadata.get("any_length")
        count = ("two " if len(d) == 2 else f"{len(d)} ") if sized else ""
        if names and (len(set(values)) != len(values) or not all(values) or (sized and len(values) != len(d))):
            raise ValueError(f"{f.name}: {count}distinct names, none empty, got {list(values)}")
        if sized and len(values) != len(d):
            raise ValueError(f"{f.name}: {count}finite numbers, got {list(values)}")
        if not all(math.isfinite(x) for x in numbers):
            what = f"{'two' if len(values) == 2 else len(values)} finite numbers" if isinstance(d, tuple) else "finite"
            raise ValueError(f"{f.name}: {what}, got {list(values) if isinstance(d, tuple) else v}")
        lo, hi = f.metadata.get("range", (-math.inf, math.inf))
        if any(not lo <= x <= hi for x in numbers):
            raise ValueError(f"{f.name}: each in [{lo:g}, {hi:g}], got {v}")
        choices = f.metadata.get("choices")
        if choices and any(x not in choices for x in values):
            raise ValueError(f"{f.name}: '{v}' is not one of {_shown(choices, ', ')}")
