"""The rig-ranges table: draws within it, the cable damping as a damping ratio, the docs from it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cdam_control.rig_ranges import RIG_RANGES, Range, cable_damping, cable_damping_ratio

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_a_range_draws_within_itself_by_its_law() -> None:
    rng = np.random.default_rng(0)
    log = Range(30.0, 600.0, "N·m/rad", "log-uniform", "k")
    x = np.array([log.draw(rng) for _ in range(4000)])
    assert x.min() >= 30.0 and x.max() <= 600.0 and all(log.holds(v) for v in x)
    # log-uniform: the geometric midpoint is the median
    assert np.median(x) == pytest.approx(math.sqrt(30.0 * 600.0), rel=0.05)
    lin = Range(0.0, 0.1, "N·m", "uniform", "d")
    y = np.array([lin.draw(rng) for _ in range(4000)])
    assert np.median(y) == pytest.approx(0.05, rel=0.05) and not lin.holds(0.2)
    with pytest.raises(ValueError, match="log-uniform range needs lo > 0"):
        Range(0.0, 1.0, "", "log-uniform", "bad")
    with pytest.raises(ValueError, match="finite lo <= hi"):
        Range(2.0, 1.0, "", "uniform", "bad")


def test_the_cable_damping_is_its_damping_ratio_with_the_reduced_inertia() -> None:
    # plant.yaml's cable: 300 N m/rad, J 6e-4, a link of 5e-3 kg m^2 about 10 % of critical at 0.08
    k, j, m = 300.0, 6e-4, 5e-3
    c = cable_damping(0.1, k, j, m)
    assert c == pytest.approx(2 * 0.1 * math.sqrt(k * j * m / (j + m)))
    assert cable_damping_ratio(c, k, j, m) == pytest.approx(0.1)
    # the same damping is several times the ratio on a soft cable: what the range no longer draws
    assert cable_damping_ratio(0.08, 35.0, j, m) > 2.5 * cable_damping_ratio(0.08, k, j, m)


def test_the_docs_state_the_table() -> None:
    text = (DOCS / "tuning.md").read_text()
    assert RIG_RANGES.markdown() in text, "docs/tuning.md: paste `python -m cdam_control.rig_ranges`"
