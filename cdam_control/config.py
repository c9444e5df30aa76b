"""Locating and reading the package's YAML files, with errors that name the file and the item."""

from __future__ import annotations

import re
import sys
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
