"""A trial's score over the family's runs, and each controller's search space."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from cdam_control import kernel
from cdam_control.controllers import CONTROLLERS, Dim

STATISTICS = ("percentile", "cvar", "worst")


@dataclass(frozen=True)
class Objective:
    """How a set's runs score: a tail statistic of the worst joint's RMSE over the family, plus
    weights on saturation, torque variation and a hold beyond its limit."""

    percentile: float = 90.0
    w_saturation: float = 5.0  # deg per unit of mean saturation share
    w_tv: float = 1e-3  # deg per N·m/s of mean torque total variation
    failed_rmse: float = 180.0  # deg, what a failed or diverged run counts
    # over the family's per-run max(RMSE): its `percentile`, its CVaR (the mean of the runs at
    # or above that percentile) or its worst run
    statistic: str = "percentile"
    # the hold rule: a run whose largest joint excursion in the second half of its hold at the start
    # pose (`kernel.RunResult.hold_deg`) exceeds `hold_limit` [deg] has `w_hold` deg per degree over
    # it added to its max(RMSE), so a set that oscillates at the start loses to one that holds
    # still (0: no rule)
    hold_limit: float = 0.0
    w_hold: float = 10.0

    def __post_init__(self) -> None:
        if self.statistic not in STATISTICS:
            raise ValueError(f"objective statistic: one of {', '.join(STATISTICS)}, got '{self.statistic}'")
        if not (math.isfinite(self.hold_limit) and self.hold_limit >= 0.0):
            raise ValueError(f"objective hold_limit: degrees >= 0 (0: no rule), got {self.hold_limit}")
        if not (math.isfinite(self.w_hold) and self.w_hold > 0.0):
            raise ValueError(f"objective w_hold: deg per deg > 0, got {self.w_hold}")

    def spec(self) -> dict[str, Any]:
        """The objective as the study's identity (a changed objective is a new study)."""
        d = asdict(self)
        if self.statistic == "percentile":
            del d["statistic"]  # a default field is left out: a study keeps its identity as fields are added
        if not self.hold_limit:
            del d["hold_limit"], d["w_hold"]
        return d

    def describe(self) -> str:
        """The statistic in words (P90, CVaR90, the worst)."""
        what = {"percentile": f"P{self.percentile:g}", "cvar": f"CVaR{self.percentile:g}", "worst": "the worst"}
        return what[self.statistic]


def tail(rmse: np.ndarray, obj: Objective) -> float:
    """The objective's statistic of the per-run max(RMSE)."""
    p = float(np.percentile(rmse, obj.percentile))
    if obj.statistic == "cvar":
        return float(np.mean(rmse[rmse >= p]))
    if obj.statistic == "worst":
        return float(np.max(rmse))
    return p


def held_over(r: kernel.RunResult, obj: Objective) -> float:
    """Degrees by which an ok run's excursion while holding its start exceeds the hold rule's limit."""
    if not obj.hold_limit or not r.ok or not all(math.isfinite(v) for v in r.hold_deg):
        return 0.0
    return max(0.0, max(r.hold_deg) - obj.hold_limit)


def score(results: Sequence[kernel.RunResult], obj: Objective) -> tuple[float, dict[str, Any]]:
    """The score of one set's `results` under `obj` (lower is better), and its parts."""
    over = np.array([held_over(r, obj) for r in results])
    rmse = np.array([max(r.rmse_deg) if r.ok else obj.failed_rmse for r in results]) + obj.w_hold * over
    ok = [r for r in results if r.ok]
    sat = float(np.mean([np.mean(r.saturation_share) if r.ok else 1.0 for r in results]))
    tv = float(np.mean([np.mean(r.torque_tv) for r in ok])) if ok else 0.0
    p = tail(rmse, obj)
    value = p + obj.w_saturation * sat + obj.w_tv * tv
    reasons = sorted({f"{r.status}: {r.reason}" for r in results if not r.ok})
    return value, {
        "rmse_p": p,
        "saturation": sat,
        "torque_tv": tv,
        "not_ok": len(results) - len(ok),
        "held_over": int(np.count_nonzero(over)),
        "reasons": reasons,
    }


# --- search spaces ---------------------------------------------------------------------------


def space(controller: str) -> tuple[Dim, ...]:
    """The dimensions cdam-tune searches for a controller (declared in the controller's module)."""
    return CONTROLLERS[controller].space.dims


def space_values(controller: str, p: Any) -> dict[str, float]:
    """A parameter set in the search space's coordinates (for enqueueing it as a trial)."""
    return CONTROLLERS[controller].space.values(p)


def params_from_values(controller: str, values: dict[str, float], base: Any) -> Any:
    """The controller's parameter dataclass for a point of its search space."""
    return CONTROLLERS[controller].space.params(values, base)


def suggest(trial: Any, controller: str) -> dict[str, float]:
    """A trial's point of `controller`'s search space (flat `name_1`/`name_2` keys)."""
    out = {}
    for d in space(controller):
        keys = [f"{d.name}_1", f"{d.name}_2"] if d.per_joint else [d.name]
        for k in keys:
            out[k] = trial.suggest_float(k, d.low, d.high, log=d.log)
    return out


def rounded(p: Any) -> Any:
    """A parameter set with every value at 6 significant digits (what the params file holds)."""
    kw: dict[str, Any] = {}
    for f in fields(p):
        v = getattr(p, f.name)
        if isinstance(v, tuple):
            kw[f.name] = tuple(float(f"{x:.6g}") for x in v)
        elif isinstance(v, float):
            kw[f.name] = float(f"{v:.6g}")
    return replace(p, **kw)
