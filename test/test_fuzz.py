"""Hypothesis over the trajectory sampler and parameter validation: no exception other than the
documented error types, and whatever is accepted is safe to use."""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cdam_control.controllers import ParamsError, make_controller
from cdam_control.controllers.fntsmc import FntsmcParams
from cdam_control.controllers.ladrc import LadrcParams
from cdam_control.controllers.proposed import ProposedParams
from cdam_control.joint_trajectory import JointTrajectorySampler, TrajectoryError

JOINTS = ("joint1", "joint2")
anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
names = st.lists(st.sampled_from(["joint1", "joint2", "elbow", ""]), min_size=0, max_size=3)


@settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", "300")), deadline=None)
@given(
    names,
    st.lists(st.floats(-1e3, 1e3) | anyfloat, max_size=6),
    st.lists(st.lists(anyfloat, max_size=3), max_size=6),
    st.lists(st.lists(anyfloat, max_size=3), max_size=6),
    st.lists(st.lists(anyfloat, max_size=3), max_size=6),
    st.lists(anyfloat, min_size=1, max_size=8),
)
def test_sampler_refuses_or_samples_finite(joint_names, times, pos, vel, acc, ts) -> None:
    n = len(times)
    pos, vel, acc = (p[:n] + [[]] * (n - len(p[:n])) for p in (pos, vel, acc))
    try:
        s = JointTrajectorySampler.from_points(
            joint_names, JOINTS, times, pos, vel, acc, (0.0, 0.0), (np.full(2, -3.0), np.full(2, 3.0))
        )
    except TrajectoryError:
        return
    for t in ts:
        if not math.isfinite(t):
            continue
        q, dq, ddq = s.sample(t)
        assert q.shape == dq.shape == ddq.shape == (2,)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))


pair = st.tuples(anyfloat, anyfloat) | st.tuples(st.floats(0.001, 10.0), st.floats(0.001, 10.0))


@settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", "300")), deadline=None)
@given(st.sampled_from(["proposed", "ladrc", "fntsmc"]), st.data())
def test_parameter_validation_only_raises_params_error(name: str, data: st.DataObject) -> None:
    cls = {"proposed": ProposedParams, "ladrc": LadrcParams, "fntsmc": FntsmcParams}[name]
    fields = [f for f in cls.__dataclass_fields__.values() if f.type in ("Pair",)]
    kwargs = {f.name: data.draw(pair) for f in fields if data.draw(st.booleans())}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            params = cls(**kwargs)
            ctrl = make_controller(name, params, 1e-3, (1.8, 1.8))
        except ParamsError:
            return
    # Accepted: steps from rest give finite, limited torques (a NaN becomes 0 and is flagged).
    ctrl.reset((0.0, 0.0))
    for _ in range(3):
        u = ctrl.step((0.0, 0.0), (0.01, -0.01), (0.0, 0.0), (0.0, 0.0))
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.8)
