"""What cdam-identify found, and how it is written: text, markdown, json and a plant file."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdam_control.cli import UsageError
from cdam_control.identify.thresholds import FloatArray
from cdam_control.model import PlantParams
from cdam_control.rig_ranges import cable_damping_ratios

# --- the fit ---------------------------------------------------------------------------------


def interval95(se: float, dof: float) -> float:
    """The half-width of the 95 % interval of an estimate whose standard error `se` has `dof`
    degrees of freedom: Student's t quantile times `se` (1.96·se for least squares, dof = inf).
    A jackknife over P leave-one-out fits has P − 1: over 4 periods, ±2 s.e. is an 86 % interval
    even where the standard error is right, ±3.18 s.e. the 95 % one."""
    if not math.isfinite(se):
        return math.inf
    from scipy.stats import t

    return float(t.ppf(0.975, dof)) * se if math.isfinite(dof) else 1.959963984540054 * se


# Where a cable damping comes from (Estimate.source).
FROM_FIT_2 = "fit 2"
FROM_DECAYS = "free decays"
FROM_PRIOR_RATIO = "the prior's damping ratio"


@dataclass
class Estimate:
    """One fitted quantity: its value and standard error in `unit`, and whether the run determined
    it (`identifiable`); `dof`, the degrees of freedom of the standard error (inf: least
    squares'; P − 1: a jackknife's over P fits, where that decided it). `model_error`: a share
    of |value| the model's own errors reach, which the standard error (the noise's, and what
    cdam-tune's family reads) does not hold; the 95 % interval adds it in quadrature. `source`:
    where more than one way can give the value (the cable damping: FROM_FIT_2, FROM_DECAYS or
    FROM_PRIOR_RATIO), the one that did."""

    name: str
    value: float
    se: float
    unit: str
    identifiable: bool = True
    note: str = ""
    dof: float = math.inf
    model_error: float = 0.0
    source: str = ""

    @property
    def rse(self) -> float:
        """The relative standard error se/|value| (inf at zero)."""
        return self.se / abs(self.value) if self.value else math.inf

    @property
    def ci95(self) -> float:
        """The half-width of its 95 % interval (`interval95`), the model's error included."""
        return interval95(math.hypot(self.se, self.model_error * abs(self.value)), self.dof)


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
    """What cdam-identify found: the plant it writes (fitted where identifiable, the prior's
    elsewhere), the estimates, M̄ and the held-out VAF; cdam-tune reads it back."""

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
    m_bar_dof: tuple[float, float] = (math.inf, math.inf)  # of m_bar_se (`Estimate.dof`)
    disturbances: list[Disturbance] = field(default_factory=list)  # fitted with the model (fit 1)

    @property
    def m_bar_ci95(self) -> tuple[float, float]:
        """The half-widths of M̄'s 95 % intervals (`interval95`; inf without a jackknife's error)."""
        (s1, s2), (d1, d2) = self.m_bar_se, self.m_bar_dof
        return interval95(s1, d1), interval95(s2, d2)


# --- output ----------------------------------------------------------------------------------


def _fmt(e: Estimate) -> tuple[str, str, str]:
    if not e.identifiable:
        return e.name, "not identifiable", e.unit
    return e.name, f"{e.value:.4g} ± {e.se:.2g} (95 %{_with_model(e)}: ± {e.ci95:.2g})", e.unit


def _with_model(e: Estimate) -> str:
    return f", with {100 * e.model_error:.0f} % for the model" if e.model_error else ""


def render(ident: Identified, fmt: str) -> str:
    """The report of `ident` as text, markdown or json (`fmt`)."""
    if fmt == "json":
        return json.dumps(as_json(ident), indent=2, allow_nan=False)
    rows = [_fmt(e) for e in ident.estimates]
    rows += [(f"m_bar{i + 1}", _m_bar(ident, i), "kg m^2") for i in range(2)]
    rows += [(f"vaf{i + 1}", f"{ident.vaf[i]:.1f}", "%") for i in range(2)]
    rows += [(f"nrmse{i + 1}", f"{ident.nrmse[i]:.2f}", "%") for i in range(2)]
    if fmt == "markdown":
        lines = ["| parameter | estimate (± standard error, 95 % interval) | unit |", "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    else:
        lines = [f"{'parameter':<10} {'estimate (± standard error, 95 % interval)':<44} unit", "-" * 64]
        lines += [f"{a:<10} {b:<44} {c}" for a, b, c in rows]
    lines += [f"note: {n}" for n in ident.notes]
    return "\n".join(lines)


def _m_bar(ident: Identified, i: int) -> str:
    se = ident.m_bar_se[i]
    if not math.isfinite(se):
        return f"{ident.m_bar[i]:.4g}"
    return f"{ident.m_bar[i]:.4g} ± {se:.2g} (95 %: ± {ident.m_bar_ci95[i]:.2g})"


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def as_json(ident: Identified) -> dict[str, Any]:
    """The report of `ident` as a JSON-ready mapping (non-finite numbers as null)."""
    return {
        "estimates": {
            e.name: {
                "value": _finite(e.value),
                "se": _finite(e.se),
                "ci95": _finite(e.ci95),
                "model_error": e.model_error,
                "unit": e.unit,
                "identifiable": e.identifiable,
                **({"source": e.source} if e.source else {}),
            }
            for e in ident.estimates
        },
        "m_bar": list(ident.m_bar),
        "m_bar_se": [_finite(v) for v in ident.m_bar_se],
        "m_bar_ci95": [_finite(v) for v in ident.m_bar_ci95],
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
    p = ident.params

    def comment(*names: str) -> str:
        parts = []
        for n in names:
            e = by.get(n)
            if e is None:
                parts.append(f"{n}: prior")
            elif e.identifiable:
                parts.append(f"{n} = {e.value:.4g} ± {e.se:.2g} (95 %{_with_model(e)}: ± {e.ci95:.2g})")
            elif e.note.startswith("not identifiable apart"):
                parts.append(f"{n}: only the sum J + M_ii is identified; split with the prior's J")
            elif n.startswith("k_d"):
                zeta = cable_damping_ratios(p)[int(n[-1]) - 1]
                parts.append(f"{n}: not identifiable, the prior's damping ratio used ({zeta:.3g} of critical)")
            else:
                parts.append(f"{n}: not identifiable, the prior's {n} used")
        return "  # " + "; ".join(parts)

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


# --- the json report read back (cdam-tune --identified) ----------------------------------------

IDENTIFIED_NAMES = (
    "a", "d", "g1", "g2", "j_m1", "j_m2", "d_m1", "d_m2", "coulomb1", "coulomb2", "k_s1", "k_s2", "k_d1", "k_d2",
    "slack1", "slack2",
)  # fmt: skip


@dataclass(frozen=True)
class Identification:
    """What cdam-identify's json report (`as_json`, written by `cdam-identify --format json`) says
    of a rig, as cdam-tune --identified reads it back: (name, value, standard error; inf where
    not identifiable) per parameter, and the periodic disturbances it found, (frequency [Hz],
    amplitude [N m]) per joint."""

    estimates: tuple[tuple[str, float, float], ...]
    disturbances: tuple[tuple[int, float, float], ...] = ()
    m_bar: tuple[tuple[float, float], ...] = ()  # (M̄, its standard error) per joint, where reported

    @classmethod
    def from_report(
        cls, path: str | Path, plant: PlantParams | None = None, torque_limit: float = math.inf
    ) -> Identification:
        """Read cdam-identify's json report, refusing one it cannot have written: an identified
        value that is not a positive number (slack >= 0), a standard error that is not a number
        >= 0, a disturbance above `torque_limit` (identify finds them in the applied torque), or,
        given the plant file the report goes with, a report of another plant."""
        p = Path(path)
        try:
            data = json.loads(p.read_text())
            est = data["estimates"]
            rows = []
            for name in IDENTIFIED_NAMES:
                if name not in est:
                    continue
                e = est[name]
                v, se = e["value"], e["se"]
                number = isinstance(v, (int, float))
                ok = bool(e["identifiable"]) and number and isinstance(se, (int, float))
                if bool(e["identifiable"]):
                    least = 0.0 if name.startswith("slack") else math.nextafter(0.0, 1.0)
                    if not (number and math.isfinite(v) and v >= least):
                        raise UsageError(
                            f"--identified: {p}: {name} is marked identifiable with the value {v!r}: identify "
                            f"writes only {'non-negative' if least == 0.0 else 'positive'} numbers there"
                        )
                    if not (isinstance(se, (int, float)) and math.isfinite(se) and se >= 0):
                        raise UsageError(
                            f"--identified: {p}: {name} has the standard error {se!r}: a number >= 0 is needed"
                        )
                rows.append((name, float(v) if number else math.nan, float(se) if ok else math.inf))
            dist = tuple(
                (int(d["joint"]), float(d["frequency_hz"]), float(d["amplitude_nm"]))
                for d in data.get("disturbances", [])
            )
            se_m = data.get("m_bar_se") or [None, None]
            m_bar = tuple(
                (float(v), float(e) if isinstance(e, (int, float)) else math.inf)
                for v, e in zip(data["m_bar"], se_m, strict=True)
            )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UsageError(
                f"--identified: {p}: not a cdam-identify json report ({type(exc).__name__}: {exc}); write one with "
                "`cdam-identify BAG ... --format json > report.json`"
            ) from None
        if not rows:
            raise UsageError(f"--identified: {p}: holds none of the estimates {', '.join(IDENTIFIED_NAMES)}")
        for joint, f, a in dist:
            if not (joint in (1, 2) and math.isfinite(f) and f > 0 and math.isfinite(a) and a >= 0):
                raise UsageError(
                    f"--identified: {p}: a disturbance needs joint 1 or 2, a frequency > 0 and an amplitude >= 0, "
                    f"got joint {joint}, {f} Hz, {a} N m"
                )
        if not all(math.isfinite(m) and m > 0 for m, _ in m_bar):
            raise UsageError(f"--identified: {p}: m_bar must be positive numbers, got {[m for m, _ in m_bar]}")
        if not all((math.isfinite(s) and s >= 0) or s == math.inf for _, s in m_bar):
            raise UsageError(f"--identified: {p}: m_bar_se must be numbers >= 0, got {[s for _, s in m_bar]}")
        for joint, _f, a in dist:
            if a > torque_limit:
                raise UsageError(
                    f"--identified: {p}: a disturbance of {a:g} N m on joint {joint} is above the torque limit "
                    f"{torque_limit:g} N m; identify finds disturbances in the applied torque, so none can be larger"
                )
        if plant is not None:
            same_plant(p, data, rows, plant)
        return cls(tuple(rows), dist, m_bar)


# A report and its plant file agree to the file's printed digits (plant_yaml writes 6).
SAME_PLANT_RTOL = 1e-4


def same_plant(p: Path, data: dict[str, Any], rows: list[tuple[str, float, float]], plant: PlantParams) -> None:
    """Refuse a report whose plant, or whose identified values, are not those of --plant."""
    written = data.get("plant")
    if not isinstance(written, dict):
        raise UsageError(
            f"--identified: {p}: holds no 'plant' (identify writes the plant it identified into the report), "
            "so it cannot be checked against --plant"
        )
    ours = plant.as_dict()

    def close(x: Any, y: float) -> bool:
        return isinstance(x, (int, float)) and math.isclose(float(x), y, rel_tol=SAME_PLANT_RTOL, abs_tol=1e-12)

    def same(w: Any, v: Any) -> bool:
        if isinstance(v, tuple):
            return isinstance(w, list) and len(w) == len(v) and all(map(close, w, v))
        return close(w, v)

    for key, v in ours.items():
        w = written.get(key)
        if not same(w, v):
            theirs = list(v) if isinstance(v, tuple) else v
            raise UsageError(
                f"--identified: {p}: its plant's {key} is {w!r}, --plant's is {theirs!r}: "
                "give the plant file identify wrote with this report"
            )
    values = base_values(plant)
    for name, v, se in rows:
        if math.isfinite(se) and not close(v, values[name]):
            raise UsageError(
                f"--identified: {p}: {name} = {v:g} in its estimates, but the plant it names gives {values[name]:g}: "
                "the report has been edited"
            )


def base_values(base: PlantParams) -> dict[str, float]:
    """The plant's values under the report's names (a, d, g1, g2 are the base parameters)."""
    from cdam_control.model import base_parameters

    a, _b, d, g1, g2 = base_parameters(base)
    out = {"a": a, "d": d, "g1": g1, "g2": g2}
    for name in ("j_m", "d_m", "coulomb", "k_s", "k_d", "slack"):
        for i in range(2):
            out[f"{name}{i + 1}"] = float(getattr(base, name)[i])
    return out
