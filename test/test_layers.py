"""The house's layer rules, read from the source (docs/layout.md): what cdam_common, cdam_driver
and the ROS-free modules may import, and no module reaching into another's private names.
(rclpy and python-can outside their shells are ruff's TID251 rules, in pyproject.toml.)"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cdam_common", "cdam_driver", "cdam_control")
# The node shells: the only modules that hold rclpy nodes (docs/layout.md).
SHELLS = ("cdam_common.node", "cdam_control.sim_rig", "cdam_control.control_manager", "cdam_control.paramdoc")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def is_shell(module: str) -> bool:
    return module in SHELLS or module.endswith("_node")


def imported(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, module) of every import, `from a.b import c` as both a.b and a.b.c (c may be a module)."""
    out: list[tuple[int, str]] = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out += [(n.lineno, a.name) for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            out.append((n.lineno, n.module))
            out += [(n.lineno, f"{n.module}.{a.name}") for a in n.names]
    return out


def private_reaches(tree: ast.AST) -> list[tuple[int, str]]:
    """Where a module takes a private name of another: `from m import _x`, or `m._x` on a name it
    imported."""
    bound: set[str] = set()
    out: list[tuple[int, str]] = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            bound |= {a.asname or a.name.split(".")[0] for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            for a in n.names:
                bound.add(a.asname or a.name)
                if a.name.startswith("_") and not a.name.startswith("__"):
                    out.append((n.lineno, f"from {n.module} import {a.name}"))
    for n in ast.walk(tree):
        if (
            isinstance(n, ast.Attribute)
            and n.attr.startswith("_")
            and not n.attr.startswith("__")
            and isinstance(n.value, ast.Name)
            and n.value.id in bound
        ):
            out.append((n.lineno, f"{n.value.id}.{n.attr}"))
    return out


def ros_free() -> set[str]:
    """The modules pyproject.toml type-checks as ROS-free (files and package directories)."""
    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]["files"]
    out: set[str] = set()
    for f in files:
        p = ROOT / f
        out |= {module_name(q) for q in (sorted(p.rglob("*.py")) if p.is_dir() else [p])}
    return out


def violations(module: str, source: str, free: set[str]) -> list[str]:
    """What `module` (its source) does against the layer rules."""
    tree = ast.parse(source)
    found = []
    for line, name in imported(tree):
        top = name.split(".")[0]
        if module.startswith("cdam_common") and top in ("cdam_control", "cdam_driver"):
            found.append(f"{module}:{line}: cdam_common imports {name} (it is beneath both packages)")
        if module.startswith("cdam_driver") and top == "cdam_control":
            found.append(f"{module}:{line}: cdam_driver imports {name} (the driver runs without the controller)")
        if module in free and (top == "rclpy" or is_shell(name)):
            found.append(f"{module}:{line}: a ROS-free module imports {name}")
    found += [f"{module}:{line}: {what} (a private name of another module)" for line, what in private_reaches(tree)]
    return found


def sources() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


def test_the_checker_finds_each_kind_of_violation() -> None:
    bad = (
        "import rclpy\n"
        "from cdam_control import tune\n"
        "from cdam_control.identify import _physical\n"
        "from cdam_common.node import run\n"
        "x = tune._same_plant\n"
    )
    common = violations("cdam_common.wire", bad, {"cdam_common.wire"})
    assert sum("cdam_common imports" in v for v in common) == 4  # tune, identify and their names
    assert sum("ROS-free module imports" in v for v in common) == 2  # rclpy and the node shell
    assert sum("private name" in v for v in common) == 2
    assert any("cdam_driver imports" in v for v in violations("cdam_driver.core", bad, set()))
    assert (
        violations("cdam_control.sim", "from cdam_control import kernel\nkernel.simulate\n", {"cdam_control.sim"}) == []
    )


def test_the_ros_free_list_names_modules_that_exist() -> None:
    free = ros_free()
    assert "cdam_control.model" in free and "cdam_control.tune.family" in free
    assert not any(is_shell(m) for m in free)


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_layer_rules(path: Path) -> None:
    assert violations(module_name(path), path.read_text(), ros_free()) == []
