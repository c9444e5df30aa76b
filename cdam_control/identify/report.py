"""What cdam-identify found, and how it is written: text, markdown, json and a plant file."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from cdam_control.identify.thresholds import FloatArray
from cdam_control.model import PlantParams

# --- the fit ---------------------------------------------------------------------------------


@dataclass
class Estimate:
    name: str
    value: float
    se: float
    unit: str
    identifiable: bool = True
    note: str = ""

    @property
    def rse(self) -> float:
        return self.se / abs(self.value) if self.value else math.inf


@dataclass
class Disturbance:
    """A periodic disturbance torque fit 1 found on one joint: e(t) = Im(A·exp(i2πft)) in each
    bag's own time (`phasors`, per bag; where its periods were averaged, fitted again on the
    bag's raw samples, `absolute`)."""

    joint: int
    frequency: float  # [Hz]
    amplitude: float  # [N m], as first found
    share: float  # of the joint's residual it explained
    columns: list[tuple[int, int]]  # (bag, column of its sin; the cos follows)
    phasors: dict[int, complex] = field(default_factory=dict)


@dataclass
class Identified:
    params: PlantParams  # what the file holds: fitted values where identifiable, the prior's elsewhere
    estimates: list[Estimate]
    m_bar: tuple[float, float]
    vaf: tuple[float, float] = (math.nan, math.nan)
    nrmse: tuple[float, float] = (math.nan, math.nan)
    samples: int = 0
    bags: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    validation: list[tuple[FloatArray, FloatArray, FloatArray]] = field(default_factory=list)  # t, y, ŷ
    m_bar_se: tuple[float, float] = (math.nan, math.nan)  # the jackknife's, where one was made
    disturbances: list[Disturbance] = field(default_factory=list)  # fitted with the model (fit 1)


# --- output ----------------------------------------------------------------------------------


def _fmt(e: Estimate) -> tuple[str, str, str]:
    if not e.identifiable:
        return e.name, "not identifiable", e.unit
    return e.name, f"{e.value:.4g} ± {e.se:.2g}", e.unit


def render(ident: Identified, fmt: str) -> str:
    if fmt == "json":
        return json.dumps(as_json(ident), indent=2, allow_nan=False)
    rows = [_fmt(e) for e in ident.estimates]
    rows += [(f"m_bar{i + 1}", f"{ident.m_bar[i]:.4g}", "kg m^2") for i in range(2)]
    rows += [(f"vaf{i + 1}", f"{ident.vaf[i]:.1f}", "%") for i in range(2)]
    rows += [(f"nrmse{i + 1}", f"{ident.nrmse[i]:.2f}", "%") for i in range(2)]
    if fmt == "markdown":
        lines = ["| parameter | estimate (± standard error) | unit |", "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    else:
        lines = [f"{'parameter':<10} {'estimate (± standard error)':<28} unit", "-" * 48]
        lines += [f"{a:<10} {b:<28} {c}" for a, b, c in rows]
    lines += [f"note: {n}" for n in ident.notes]
    return "\n".join(lines)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def as_json(ident: Identified) -> dict[str, Any]:
    return {
        "estimates": {
            e.name: {"value": _finite(e.value), "se": _finite(e.se), "unit": e.unit, "identifiable": e.identifiable}
            for e in ident.estimates
        },
        "m_bar": list(ident.m_bar),
        "m_bar_se": [_finite(v) for v in ident.m_bar_se],
        "vaf_pct": [_finite(v) for v in ident.vaf],
        "nrmse_pct": [_finite(v) for v in ident.nrmse],
        "notes": ident.notes,
        "disturbances": [
            {
                "joint": d.joint + 1,
                "frequency_hz": d.frequency,
                # in the bag's own time where known (the whole amplitude), else as the fit saw it
                "amplitude_nm": abs(d.phasors[0]) if 0 in d.phasors else d.amplitude,
                "share_of_residual": d.share,
            }
            for d in ident.disturbances
        ],
        "bags": ident.bags,
        "plant": {k: (list(v) if isinstance(v, tuple) else v) for k, v in ident.params.as_dict().items()},
    }


def plant_yaml(ident: Identified, settings: str) -> str:
    """The plant file: loads in cdam-sim --plant, plant_sim_node plant_file:= and cdam-tune --plant."""
    by = {e.name: e for e in ident.estimates}

    def comment(*names: str) -> str:
        parts = []
        for n in names:
            e = by.get(n)
            if e is None:
                parts.append(f"{n}: prior")
            elif e.identifiable:
                parts.append(f"{n} = {e.value:.4g} ± {e.se:.2g}")
            elif e.note.startswith("not identifiable apart"):
                parts.append(f"{n}: only the sum J + M_ii is identified; split with the prior's J")
            else:
                parts.append(f"{n}: not identifiable, the prior's {n} used")
        return "  # " + "; ".join(parts)

    p = ident.params
    lines = [
        "# Plant identified by cdam-identify (cdam_control/model.py, eqs (1)-(2)); SI units, joint side.",
        f"# From: {', '.join(ident.bags)} ({ident.samples} samples; {settings})",
        f"# Held-out fit: VAF {ident.vaf[0]:.1f} % / {ident.vaf[1]:.1f} %, "
        f"NRMSE {ident.nrmse[0]:.2f} % / {ident.nrmse[1]:.2f} % (joint 1 / 2).",
        f"# Effective inertias M_bar = J + M_ii(pose): {ident.m_bar[0]:.5g}, {ident.m_bar[1]:.5g} kg m^2 "
        "(the controllers' m_bar).",
        "# Link lengths, g and coulomb_velocity are the prior's; masses, centres of mass and inertias",
        "# reproduce the identified base parameters (a, b = g2 l1/g, d, g1, g2).",
        *[f"# note: {n}" for n in ident.notes],
        f"l1: {p.l1!r}",
        f"l2: {p.l2!r}",
        f"m1: {p.m1:.6g}" + comment("g1"),
        f"m2: {p.m2:.6g}" + comment("g2"),
        f"lc1: {p.lc1:.6g}",
        f"lc2: {p.lc2:.6g}",
        f"i1: {p.i1:.6g}" + comment("a"),
        f"i2: {p.i2:.6g}" + comment("d"),
        f"g: {p.g!r}",
        f"k_s: [{p.k_s[0]:.6g}, {p.k_s[1]:.6g}]" + comment("k_s1", "k_s2"),
        f"k_d: [{p.k_d[0]:.6g}, {p.k_d[1]:.6g}]" + comment("k_d1", "k_d2"),
        f"j_m: [{p.j_m[0]:.6g}, {p.j_m[1]:.6g}]" + comment("j_m1", "j_m2"),
        f"d_m: [{p.d_m[0]:.6g}, {p.d_m[1]:.6g}]" + comment("d_m1", "d_m2"),
        f"coulomb: [{p.coulomb[0]:.6g}, {p.coulomb[1]:.6g}]" + comment("coulomb1", "coulomb2"),
        f"coulomb_velocity: {p.coulomb_velocity!r}",
        f"slack: [{p.slack[0]:.6g}, {p.slack[1]:.6g}]" + comment("slack1", "slack2"),
        "payload: 0.0  # any payload carried during the run is part of m2, lc2, i2",
    ]
    return "\n".join(lines) + "\n"
