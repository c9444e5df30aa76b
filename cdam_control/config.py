"""Locating and reading the package's YAML files, with errors that name the file and the item."""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import yaml

from cdam_common.errors import ConfigError

__all__ = ["ConfigError", "load_yaml"]

PACKAGE = "cdam_control"


class _Loader(yaml.SafeLoader):
    """YAML 1.1 as PyYAML reads it, but floats in exponent form (3.8e2, 1e-3) are floats, as the
    ROS 2 params-file parser reads them: one file, one meaning, whichever tool loads it."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def config_dir() -> Path:
    """The package's config/ directory: the source tree, a pip install's share/, or ament's share/."""
    candidates = [Path(__file__).resolve().parents[1] / "config", Path(sys.prefix) / "share" / PACKAGE / "config"]
    try:  # a colcon install: ament's share/ (needs AMENT_PREFIX_PATH)
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except (ImportError, LookupError, OSError):
        pass
    for c in candidates:
        if (c / "plant.yaml").is_file():
            return c
    raise ConfigError(f"cannot find the {PACKAGE} config directory (looked in {', '.join(map(str, candidates))})")


def resolve(path: str | Path) -> Path:
    """A bare file name refers to the package's config/ directory; anything else is a path."""
    p = Path(path)
    if p.parent == Path(".") and not p.exists():
        return config_dir() / p
    return p


def load_yaml(path: str | Path) -> tuple[Path, Any]:
    """(resolved path, contents) of a YAML file; ConfigError naming the file, and the line of a
    syntax error."""
    p = resolve(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        return p, yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: malformed YAML{where}: {getattr(exc, 'problem', exc)}") from None


# --- parameter sets from mappings (params files, the nodes' parameters) --------------------------


class ParamsError(ConfigError):
    """A controller parameter breaks a rule; the message names the parameter and the rule."""


def check_pairs(
    obj: Any, prefix: str, names: Sequence[str], rule: Callable[[float], bool], text: str, n: int = 2
) -> None:
    """Refuse (ParamsError) any of `obj`'s fields `names` that is not `n` numbers each satisfying
    `rule` (`text` says the rule)."""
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
