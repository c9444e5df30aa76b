"""cdam_common.schema: a node's parameters declared once, checked, declared to ROS and read back."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from cdam_common.node import declare_dataclass, read_dataclass
from cdam_common.schema import check, description, live_names, param
from test.rosutil import ros_session


@dataclass(frozen=True)
class Example:
    joints: tuple[str, str] = param(("a", "b"), "joint names")
    ids: tuple[int, int] = param((1, 2), "ESC ids", lo=1, hi=8)
    gain: tuple[float, float] = param((0.5, 0.5), "a gain per joint", lo=0.0, hi=1.0, live=True)
    period: float = param(10.0, "a period [s]", lo=0.1, hi=100.0)
    count: int = param(3, "a count", lo=1)
    mode: str = param("thread", "how it runs", choices=("thread", "timer"))

    def __post_init__(self) -> None:
        check(self)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"gain": (0.5,)}, r"gain: two finite numbers, got \[0.5\]"),
        ({"joints": ("a",)}, r"joints: two distinct names, none empty, got \['a'\]"),
        ({"joints": ("a", "a")}, "joints: two distinct names"),
        ({"gain": (math.nan, 0.5)}, "gain: two finite numbers"),
        ({"period": math.inf}, "period: finite"),
        ({"gain": (0.5, 1.5)}, r"gain: each in \[0, 1\]"),
        ({"ids": (0, 2)}, r"ids: each in \[1, 8\]"),
        ({"count": 0}, r"count: each in \[1, inf\]"),
        ({"mode": "fast"}, "mode: 'fast' is not one of thread, timer"),
    ],
)
def test_a_value_against_its_declaration_is_refused_naming_the_parameter(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Example(**changes)


def test_the_declaration_says_what_may_change_and_the_choices() -> None:
    Example()  # the defaults hold
    assert live_names(Example) == ["gain"]
    assert live_names(Example, "x") == ["x.gain"]
    from dataclasses import fields

    mode = next(f for f in fields(Example) if f.name == "mode")
    assert description(mode) == "thread | timer: how it runs"


def test_declared_to_a_node_and_read_back_with_the_types_of_the_schema() -> None:
    """Each field becomes a parameter with its descriptor (read-only unless live, the range of a
    number), and what is given (here: names, ids and a period) reads back typed as the schema
    has it: names stay strings, ids integers, a period given as an integer a float."""
    with ros_session() as (ctx, _):
        given = [Parameter("joints", value=["x", "y"]), Parameter("ids", value=[3, 4]), Parameter("period", value=2.5)]
        node = Node("schema_test", context=ctx, parameter_overrides=given)
        try:
            declare_dataclass(node, "", Example())
            got = read_dataclass(node, "", Example)
            assert got == Example(joints=("x", "y"), ids=(3, 4), period=2.5)
            assert isinstance(got.ids[0], int) and isinstance(got.joints[0], str)
            desc = node.describe_parameter("period")
            assert desc.read_only and desc.floating_point_range[0].to_value == 100.0
            assert not node.describe_parameter("gain").read_only
            assert node.describe_parameter("count").integer_range[0].from_value == 1
            assert node.describe_parameter("mode").description.startswith("thread | timer: ")
        finally:
            node.destroy_node()


@dataclass(frozen=True)
class OpenList:
    cpus: tuple[int, ...] = param((), "CPUs (empty: all)", any_length=True, element=int)


def test_an_empty_list_is_declared_by_its_element_type_and_reads_back_typed() -> None:
    """An empty default has no ROS type of its own: it is declared by the element type it names,
    reads back as () while nothing is given, and a given list reads back as that type."""
    with pytest.raises(TypeError, match="element=int, float or str"):
        param((), "no element type")
    with ros_session() as (ctx, _):
        unset = Node("schema_unset", context=ctx)
        given = Node("schema_given", context=ctx, parameter_overrides=[Parameter("cpus", value=[1, 0])])
        try:
            for node in (unset, given):
                declare_dataclass(node, "", OpenList())
            assert read_dataclass(unset, "", OpenList) == OpenList()
            got = read_dataclass(given, "", OpenList)
            assert got == OpenList((1, 0)) and isinstance(got.cpus[0], int)
        finally:
            unset.destroy_node()
            given.destroy_node()
