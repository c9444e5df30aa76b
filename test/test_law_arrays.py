"""The law arrays' layouts (cdam_control.law_arrays): offsets, packing, views, and that every
shipped controller's arrays are exactly as long as its layouts say."""

from __future__ import annotations

import numpy as np
import pytest

from cdam_control.controllers import make_controller
from cdam_control.controllers.composite import COMPOSITE_C, COMPOSITE_S
from cdam_control.controllers.fntsmc import FNTSMC_C, FNTSMC_S
from cdam_control.controllers.ladrc import LADRC_C
from cdam_control.controllers.proposed import PROPOSED_C, PROPOSED_S
from cdam_control.law_arrays import ArrayLayout
from cdam_control.observers import LESO_S


def test_offsets_follow_the_widths_and_an_extension_starts_where_its_base_ends() -> None:
    base = ArrayLayout.of("a", ("b", 1), "c")
    assert base.starts == (0, 2, 3) and base.size == 5
    more = base.then(("d", 3), "e")
    assert more.starts == (5, 8) and more.size == 10 and more.start("e") == 8


def test_pack_builds_in_block_order_and_a_view_writes_through() -> None:
    base = ArrayLayout.of("a", ("b", 1))
    more = base.then("c")
    head = base.pack({"b": 3.0, "a": (1.0, 2.0)})
    a = more.pack({"c": [4.0, 5.0]}, head)
    np.testing.assert_array_equal(a, [1.0, 2.0, 3.0, 4.0, 5.0])
    more.view(a, "c")[:] = (7.0, 8.0)
    np.testing.assert_array_equal(a[3:], [7.0, 8.0])


@pytest.mark.parametrize(
    ("values", "before", "match"),
    [
        ({"a": (1.0, 2.0)}, None, r"missing \['b'\]"),
        ({"a": (1.0, 2.0), "b": 1.0, "z": 0.0}, None, r"unknown \['z'\]"),
        ({"a": (1.0, 2.0, 3.0), "b": 1.0}, None, "block 'a' takes 2 values, got 3"),
        ({"a": (1.0, 2.0), "b": 1.0}, np.zeros(2), r"expected 0 values before"),
    ],
)
def test_pack_refuses_a_missing_unknown_or_missized_block(values: dict, before: np.ndarray | None, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ArrayLayout.of("a", ("b", 1)).pack(values, before)


def test_names_may_not_repeat_and_a_view_by_an_unknown_name_says_which() -> None:
    with pytest.raises(ValueError, match="repeats"):
        ArrayLayout.of("a", "a")
    with pytest.raises(ValueError, match=r"\['a'\] already named"):
        ArrayLayout.of("a").then("a")
    with pytest.raises(KeyError, match="no block 'z'"):
        ArrayLayout.of("a").view(np.zeros(2), "z")


@pytest.mark.parametrize(
    ("name", "c_layout", "s_layout"),
    [
        ("ladrc", LADRC_C, LESO_S),
        ("proposed", PROPOSED_C, PROPOSED_S),
        ("composite", COMPOSITE_C, COMPOSITE_S),
        ("fntsmc", FNTSMC_C, FNTSMC_S),
    ],
)
def test_each_controller_s_arrays_are_its_layouts(name: str, c_layout: ArrayLayout, s_layout: ArrayLayout) -> None:
    c = make_controller(name, None, 1e-3, (1.8, 1.8))
    assert c.C.shape == (c_layout.size,) and c.S.shape == (s_layout.size,)


def test_the_plant_guard_and_run_arrays_are_their_layouts() -> None:
    from cdam_control import kernel
    from cdam_control.guard import GUARD_CONSTANTS, GUARD_STATE_LAYOUT, GuardParams, new_state
    from cdam_control.model import PLANT_CONSTANTS, Plant, PlantParams
    from cdam_control.scenarios import SCENARIOS

    plant = Plant(PlantParams.from_yaml())
    assert plant.constants.shape == (PLANT_CONSTANTS.size,)
    assert GuardParams().constants.shape == (GUARD_CONSTANTS.size,) and new_state().shape == (GUARD_STATE_LAYOUT.size,)
    sc = SCENARIOS["sim1"]
    pk = kernel.pack(sc, make_controller("ladrc", None, sc.h, (1.8, 1.2)), plant, plant.x)
    np.testing.assert_array_equal(kernel.RUN_CONSTANTS.view(pk.run, "torque_limit"), [1.8, 1.2])
    np.testing.assert_array_equal(kernel.RUN_CONSTANTS.view(pk.run, "guard"), GuardParams().constants)
