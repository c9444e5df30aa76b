"""`cdam-tune`: fair, robust tuning of the three controllers on a family of plants, with Optuna.

Each trial is one gain set of one controller, scored over the same seeded family of plant
variants drawn around the given plant (cable stiffness ×0.15–2, cable damping ×0.5–2, link and
motor inertias ±30 %, payload 0–100 g, Coulomb friction ×0.5–2, cable slack 0–0.3°, start poses
including the arm hanging straight down) and the same scenarios, every one with the rig effects
of `experiment` (0.044° encoders, 1 mA current steps, ±10 A, one-sample delay). `--family rig`
draws instead over the stated ranges of a rig not yet identified, each variant with its own
disturbance torques (`draw_rig_variants`); the shipped `controller_tuned.yaml` comes from it.

    score = P90 over runs of max(RMSE₁, RMSE₂) [deg]   (or their CVaR, or the worst run)
          + 5 °·(mean saturation share) + 0.001 °/(N·m/s)·(mean torque total variation)

A run that fails or diverges counts 180° with the reason recorded. Fairness: the same sampler
(multivariate TPE), the same budget of trials — so of plant rollouts, since every trial runs the
whole family — the same family and seeds for every controller; every gain of each controller is
searched (M̄/b₀ included); Table 1 and the retuned set are enqueued as the first trials; each
controller gets `--repeats` independent studies (sampler seeds), and the best of them is kept.
No pruning: a pruned trial would cost fewer rollouts than another.

Storage: an Optuna journal file under `--out` by default; `--storage` any URL Optuna accepts
(postgresql://…) so that workers on many machines share the studies; `--workers N` runs N local
processes. Every worker draws its own sampler seed; `MaxTrialsCallback` caps the total; with an
RDB, heartbeats let a worker's dead trial be retried by the others.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdam_control import fast
from cdam_control.cli import UsageError, run_main
from cdam_control.config import ConfigError, load_yaml
from cdam_control.controllers import CONTROLLERS, Dim
from cdam_control.model import PlantParams, effective_inertia
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.rig import RigEffects
from cdam_control.rig_ranges import RIG_RANGES, Range, RigRanges, cable_damping, cable_damping_ratio
from cdam_control.scenarios import POSE, SCENARIOS, Scenario
from cdam_control.stability import violations
from cdam_control.trajectories import Cycloidal, Held, Multisine, Sine

Pair = tuple[float, float]
HANGING: Pair = (-math.pi / 2, 0.0)  # link 1 straight down, elbow straight: no gravity torque
POSES: tuple[Pair, ...] = (POSE, HANGING, (-0.3, 1.0))
PARAMS_FILE = "controller_tuned.yaml"
SIDECAR = "tuning.json"
JOURNAL = "study.journal"


# --- plant family and scenarios --------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    plant: PlantParams
    pose: Pair
    effects: RigEffects | None = None  # external torques of its own (else the scenario's)


def draw_variants(base: PlantParams, n: int, seed: int, spread: float = 1.0) -> list[Variant]:
    """`n` plants around `base`, seeded; start poses cycle through POSES. `spread` scales every
    range (on a log scale for the factors): 1 is the family for a rig known only roughly; a
    rig identified from its own data (cdam-identify) is known better, e.g. 0.25. The cable
    damping's factor is on the cable mode's damping ratio (rig_ranges), so a softer cable drawn
    is not also a more heavily damped one."""
    rng = np.random.default_rng(seed)
    zeta = cable_damping_ratios(base)
    out = []
    for i in range(n):
        pair = lambda lo, hi: (float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)))  # noqa: E731
        ks = pair(math.log(0.15), math.log(2.0))
        kd, jm, fc, sl = pair(0.5, 2.0), pair(0.7, 1.3), pair(0.5, 2.0), pair(0.0, math.radians(0.3))
        i1, i2 = pair(0.7, 1.3)
        f = (lambda x: x) if spread == 1.0 else (lambda x: math.exp(spread * math.log(x)))
        plant = base.with_(
            k_s=(base.k_s[0] * math.exp(spread * ks[0]), base.k_s[1] * math.exp(spread * ks[1])),
            k_d=(base.k_d[0] * f(kd[0]), base.k_d[1] * f(kd[1])),
            i1=base.i1 * f(i1),
            i2=base.i2 * f(i2),
            j_m=(base.j_m[0] * f(jm[0]), base.j_m[1] * f(jm[1])),
            coulomb=(base.coulomb[0] * f(fc[0]), base.coulomb[1] * f(fc[1])),
            slack=(base.slack[0] + spread * sl[0], base.slack[1] + spread * sl[1]),
            payload=base.payload + spread * float(rng.uniform(0.0, 0.1)),  # on top of the plant's
        )
        plant = with_cable_damping_ratio(plant, (zeta[0] * f(kd[0]), zeta[1] * f(kd[1])))
        out.append(Variant(plant, POSES[i % len(POSES)]))
    return out


# The rig ranges a bring-up states for a rig it has not identified (rig_ranges.RIG_RANGES, stated
# in docs/tuning.md): the ranges the MuJoCo rigs are drawn from, here on model.py plants.
RIG_POSES: tuple[Pair, ...] = (HANGING, POSE, HANGING, (-0.3, 1.0))


def cable_damping_ratios(plant: PlantParams) -> Pair:
    """The damping ratio of each cable mode of `plant` (rig_ranges, link inertia at the default pose)."""
    m_bar = effective_inertia(plant)
    z = [cable_damping_ratio(plant.k_d[i], plant.k_s[i], plant.j_m[i], m_bar[i] - plant.j_m[i]) for i in range(2)]
    return (z[0], z[1])


def with_cable_damping_ratio(plant: PlantParams, ratio: Pair) -> PlantParams:
    """`plant` with each cable damped to the cable-mode damping ratio `ratio` (rig_ranges.cable_damping,
    with the link inertia at the default pose)."""
    m_bar = effective_inertia(plant)
    k_d = [cable_damping(ratio[i], plant.k_s[i], plant.j_m[i], m_bar[i] - plant.j_m[i]) for i in range(2)]
    return plant.with_(k_d=(k_d[0], k_d[1]))


def draw_rig_variants(base: PlantParams, n: int, seed: int, ranges: RigRanges = RIG_RANGES) -> list[Variant]:
    """`n` plants over the stated rig ranges (`ranges`, rig_ranges.RIG_RANGES) about `base`,
    seeded, each with a periodic disturbance (in the excitation's band on even variants, above it
    on odd ones) and torque noise; half the variants start hanging."""
    rng = np.random.default_rng(seed)
    r = ranges

    def pair(x: Range) -> Pair:
        return (x.draw(rng), x.draw(rng))

    out = []
    for i in range(n):
        (a1, a2), (b1, b2) = pair(r.length), pair(r.mass)
        jm, dm, fc = pair(r.rotor_inertia), pair(r.rotor_damping), pair(r.rotor_friction)
        slack = pair(r.cable_slack)
        plant = base.with_(
            l1=base.l1 * a1,
            lc1=base.lc1 * a1,
            l2=base.l2 * a2,
            lc2=base.lc2 * a2,
            m1=base.m1 * b1,
            m2=base.m2 * b2,
            i1=base.i1 * b1 * a1**2,
            i2=base.i2 * b2 * a2**2,
            k_s=pair(r.cable_stiffness),
            slack=(math.radians(slack[0]), math.radians(slack[1])),
            payload=r.payload.draw(rng),
            j_m=(base.j_m[0] * jm[0], base.j_m[1] * jm[1]),
            d_m=(base.d_m[0] * dm[0], base.d_m[1] * dm[1]),
            coulomb=(base.coulomb[0] * fc[0], base.coulomb[1] * fc[1]),
        )
        plant = with_cable_damping_ratio(plant, pair(r.cable_damping_ratio))
        band = r.disturbance_in_band if i % 2 == 0 else r.disturbance_out_of_band
        effects = RigEffects.experiment(r.disturbance_amplitude.draw(rng), band.draw(rng), r.torque_noise.draw(rng))
        out.append(Variant(plant, RIG_POSES[i % len(RIG_POSES)], effects))
    return out


# An identified rig (cdam-identify's json report): each value drawn about its estimate with a
# standard deviation of IDENTIFIED_MARGIN x its standard error, at least IDENTIFIED_MODEL_ERROR of
# the value (the standard errors hold the noise, not the model's error: on the MuJoCo rigs they
# covered the true error on 85 % of the parameters), and IDENTIFIED_UNKNOWN of it where identify
# kept the prior's. Drawn values below CLIP_LOW of the estimate (a negative inertia, a slack
# cable's negative stiffness) are clipped there and counted; K_s above CLIP_HIGH x likewise.
IDENTIFIED_MARGIN = 3.0
IDENTIFIED_MODEL_ERROR = 0.1
IDENTIFIED_UNKNOWN = 0.5
CLIP_LOW, CLIP_HIGH = 0.2, 5.0
IDENTIFIED_NAMES = (
    "a", "d", "g1", "g2", "j_m1", "j_m2", "d_m1", "d_m2", "coulomb1", "coulomb2", "k_s1", "k_s2", "k_d1", "k_d2",
    "slack1", "slack2",
)  # fmt: skip


@dataclass(frozen=True)
class Identification:
    """What cdam-identify's json report says of a rig: (name, value, standard error; inf where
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
            _same_plant(p, data, rows, plant)
        return cls(tuple(rows), dist, m_bar)


# A report and its plant file agree to the file's printed digits (plant_yaml writes 6).
SAME_PLANT_RTOL = 1e-4


def _same_plant(p: Path, data: dict[str, Any], rows: list[tuple[str, float, float]], plant: PlantParams) -> None:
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
    values = _base_values(plant)
    for name, v, se in rows:
        if math.isfinite(se) and not close(v, values[name]):
            raise UsageError(
                f"--identified: {p}: {name} = {v:g} in its estimates, but the plant it names gives {values[name]:g}: "
                "the report has been edited"
            )


def _base_values(base: PlantParams) -> dict[str, float]:
    """The plant's values under the report's names (a, d, g1, g2 are the base parameters)."""
    from cdam_control.model import base_parameters

    a, _b, d, g1, g2 = base_parameters(base)
    out = {"a": a, "d": d, "g1": g1, "g2": g2}
    for name in ("j_m", "d_m", "coulomb", "k_s", "k_d", "slack"):
        for i in range(2):
            out[f"{name}{i + 1}"] = float(getattr(base, name)[i])
    return out


def draw_identified_variants(
    base: PlantParams, ident: Identification, n: int, seed: int, margin: float, model_error: float
) -> tuple[list[Variant], dict[str, int]]:
    """`n` plants about an identified one, seeded: each parameter of `base` (the identified plant
    file) drawn normally about its value with the report's standard error × `margin`, at least
    `model_error` of the value (IDENTIFIED_UNKNOWN where identify could not determine it), and
    clipped where that would be non-physical (counted per parameter: the second value returned).
    Link masses and lengths follow from the drawn base parameters as identify makes them (with
    the plant's measured lengths); a draw no masses can give is drawn again, and counted. Each
    variant meets the disturbances identify found, at 0–1.5× their amplitude and ±5 % of their
    frequency, and torque noise of up to 0.02 N m; half of them start hanging."""
    from cdam_control.identify import IdentifyError, _physical

    rng = np.random.default_rng(seed)
    values = _base_values(base)
    sd = {}
    for name, _v, se in ident.estimates:
        v = abs(values[name])
        sd[name] = max(margin * se, model_error * v) if math.isfinite(se) else IDENTIFIED_UNKNOWN * v
    # A cable damping the run did not determine is the prior's, which says nothing of this rig:
    # drawn over the whole stated range of the cable mode's damping ratio.
    se_of = {name: se for name, _, se in ident.estimates}
    unknown_damping = [i for i in range(2) if not math.isfinite(se_of.get(f"k_d{i + 1}", math.inf))]
    for i in unknown_damping:
        sd.pop(f"k_d{i + 1}", None)
    # Where identify told only the sum J + M_ii apart (not its parts), both scale together by
    # M̄'s own uncertainty.
    together: dict[int, float] = {}
    for i, (link, motor) in enumerate((("a", "j_m1"), ("d", "j_m2"))):
        unknown = not all(math.isfinite(se) for name, _, se in ident.estimates if name in (link, motor))
        if unknown and i < len(ident.m_bar) and math.isfinite(ident.m_bar[i][1]):
            m, se_m = ident.m_bar[i]
            together[i] = max(margin * se_m / m, model_error)
            sd.pop(link, None)
            sd.pop(motor, None)
    clipped: Counter[str] = Counter()
    out = []
    for i in range(n):
        for _attempt in range(100):
            drawn = dict(values)
            for j, rel in together.items():
                f = float(1.0 + rel * rng.standard_normal())
                if f < CLIP_LOW:
                    clipped[f"m_bar{j + 1}"] += 1
                    f = CLIP_LOW
                for name in (("a", "j_m1"), ("d", "j_m2"))[j]:
                    drawn[name] = values[name] * f
            for name, s_ in sd.items():
                v = values[name]
                x = float(v + s_ * rng.standard_normal())
                lo = 0.0 if name.startswith("slack") else CLIP_LOW * v
                hi = CLIP_HIGH * v if name.startswith("k_s") else math.inf
                if not lo <= x <= hi:
                    clipped[name] += 1
                    x = min(max(x, lo), hi)
                drawn[name] = x
            try:
                physical = _physical(base, drawn["a"], drawn["d"], drawn["g1"], drawn["g2"])
                plant = base.with_(
                    **physical,
                    j_m=(drawn["j_m1"], drawn["j_m2"]),
                    d_m=(drawn["d_m1"], drawn["d_m2"]),
                    coulomb=(drawn["coulomb1"], drawn["coulomb2"]),
                    k_s=(drawn["k_s1"], drawn["k_s2"]),
                    k_d=(drawn["k_d1"], drawn["k_d2"]),
                    slack=(drawn["slack1"], drawn["slack2"]),
                )
                if unknown_damping:
                    zeta = list(cable_damping_ratios(plant))
                    for j in unknown_damping:
                        zeta[j] = RIG_RANGES.cable_damping_ratio.draw(rng)
                    plant = with_cable_damping_ratio(plant, (zeta[0], zeta[1]))
            except (IdentifyError, ConfigError):  # (masses beyond a bench-scale arm's, say)
                clipped["redrawn (no masses give the base parameters)"] += 1
                continue
            break
        else:
            raise UsageError(
                "--identified: the spread leaves no physical plant in 100 draws (inertia and gravity terms no masses "
                "and lengths give); lower --margin or --model-error"
            )
        d_amp = max((a for _, _, a in ident.disturbances), default=0.0)
        d_freq = next((f for _, f, a in ident.disturbances if a == d_amp), 1.0)
        effects = RigEffects.experiment(
            float(rng.uniform(0.0, 1.5 * d_amp)), float(d_freq * rng.uniform(0.95, 1.05)), float(rng.uniform(0.0, 0.02))
        )
        out.append(Variant(plant, RIG_POSES[i % len(RIG_POSES)], effects))
    return out, dict(clipped)


FAMILIES = ("around", "rig", "identified")

# --kick: each run held once more, KICK_HOLD s at its start with its disturbance ending KICK_STOP s
# in. The end is a step of up to the disturbance's amplitude; a forced motion has died out in the
# settled half of that hold, a limit cycle the kick reached has not (docs/tuning.md).
KICK_HOLD = 4.0
KICK_STOP = 1.0


def _identified_words(family: Any) -> str:
    """The header's words on an identified family: its spread and what was clipped."""
    if family.kind != "identified":
        return ""
    clipped = family.draws()[1]
    return (
        f", about the identified plant by {family.margin:g} standard errors (at least {100 * family.model_error:g} %)"
        + (f"; {sum(clipped.values())} drawn values clipped or redrawn" if clipped else "; none clipped")
    )


def _kick_words(family: Any) -> str:
    """The header's words on a family that kicks, or ''."""
    return f", each also held {KICK_HOLD:g} s with its disturbance ending at {KICK_STOP:g} s" if family.kick else ""


def rig_scenario(name: str, pose: Pair) -> Scenario:
    """Scenario `name` moved to start at `pose`, with the rig effects of `experiment`; the
    variant's plant carries its own payload and slack (the scenario adds none)."""
    base = SCENARIOS[name]
    ref = base.reference
    if isinstance(ref, Cycloidal):
        ref = replace(ref, start=pose)
    elif isinstance(ref, (Sine, Multisine)):
        ref = replace(ref, offset=pose)
    return replace(
        base,
        name=f"{name}@({pose[0]:.2f},{pose[1]:.2f})",
        reference=ref,
        payload=0.0,
        slack=None,
        effects=RigEffects.experiment(),
    )


@dataclass(frozen=True)
class Family:
    """The runs every trial is scored on."""

    plant: PlantParams
    variants: int = 16
    seed: int = 0
    scenarios: tuple[str, ...] = ("experiment", "sim1")
    duration: float = 8.0
    spread: float = 1.0

    hold: float = 0.0  # s at the start pose before each scenario's reference moves (in `duration`)
    # "around": `spread` about the plant (draw_variants); "rig": the stated rig ranges with their
    # disturbances (draw_rig_variants; `spread` unused); "identified": about an identified plant
    # by its report's uncertainty (draw_identified_variants)
    kind: str = "around"
    identification: Identification | None = None
    margin: float = IDENTIFIED_MARGIN
    model_error: float = IDENTIFIED_MODEL_ERROR
    # every run also held KICK_HOLD s with its disturbance ending KICK_STOP s in; the larger settled
    # hold of the two is the run's (`run`)
    kick: bool = False

    def __post_init__(self) -> None:
        if self.kick and not self.hold:
            raise ValueError("family: a kick goes with a hold (--hold)")
        if self.kind not in FAMILIES:
            raise ValueError(f"family: one of {', '.join(FAMILIES)}, got '{self.kind}'")
        if (self.kind == "identified") != (self.identification is not None):
            raise ValueError("family: an identification goes with kind 'identified', and only with it")

    def draws(self) -> tuple[list[Variant], dict[str, int]]:
        """The variants, and how many drawn values were clipped, per parameter."""
        if self.kind == "identified":
            assert self.identification is not None
            return draw_identified_variants(
                self.plant, self.identification, self.variants, self.seed, self.margin, self.model_error
            )
        if self.kind == "rig":
            return draw_rig_variants(self.plant, self.variants, self.seed), {}
        return draw_variants(self.plant, self.variants, self.seed, self.spread), {}

    def scenario(self, name: str, pose: Pair, hold: float | None = None) -> Scenario:
        """Scenario `name` at `pose`, holding it `hold` s (the family's hold if None) first."""
        sc = rig_scenario(name, pose)
        hold = self.hold if hold is None else hold
        return replace(sc, reference=Held(sc.reference, hold)) if hold > 0 else sc

    def variants_drawn(self) -> list[Variant]:
        return self.draws()[0]

    def jobs(self, controller: str, params: Any, torque_limit: Pair) -> list[fast.Job]:
        """A run per (variant, scenario); with `kick`, then each one's kicked hold in the same order."""

        def job(v: Variant, s: str, hold: float | None, duration: float, stop: float = 0.0) -> fast.Job:
            sc = self.scenario(s, v.pose, hold)
            sc = sc.with_effects(v.effects) if v.effects is not None else sc
            sc = sc.with_effect(disturbance_stop=stop) if stop else sc
            return fast.Job(controller, params, sc, v.plant, 0, duration, torque_limit)

        out, kicked = [], []
        for v in self.variants_drawn():
            for s in self.scenarios:
                out.append(job(v, s, None, self.duration))
                if self.kick:
                    kicked.append(job(v, s, KICK_HOLD, KICK_HOLD, KICK_STOP))
        return out + kicked

    def run(self, controller: str, params: Any, torque_limit: Pair, threads: int) -> list[fast.RunResult]:
        """One result per (variant, scenario): its run, with the larger settled hold of it and
        its kicked hold if the family kicks (a kicked hold that fails or diverges fails the run)."""
        res = fast.run_jobs(self.jobs(controller, params, torque_limit), workers=threads, progress=False)
        if not self.kick:
            return res
        n = len(res) // 2
        out = []
        for r, k in zip(res[:n], res[n:], strict=True):
            if not k.ok:
                out.append(k)
            elif r.ok:
                out.append(replace(r, hold_deg=(max(r.hold_deg[0], k.hold_deg[0]), max(r.hold_deg[1], k.hold_deg[1]))))
            else:
                out.append(r)
        return out

    def spec(self) -> dict[str, Any]:
        d = asdict(self)
        d["plant"] = self.plant.as_dict()
        if not self.hold:
            del d["hold"]  # studies made before there was a hold keep their identity
        if not self.kick:
            del d["kick"]  # and before there was a kick
        if self.kind == "around":
            del d["kind"]  # and before there was a choice of family
        if self.kind != "identified":
            for k in ("identification", "margin", "model_error"):
                del d[k]
        return d


STATISTICS = ("percentile", "cvar", "worst")


@dataclass(frozen=True)
class Objective:
    percentile: float = 90.0
    w_saturation: float = 5.0  # deg per unit of mean saturation share
    w_tv: float = 1e-3  # deg per N·m/s of mean torque total variation
    failed_rmse: float = 180.0  # deg, what a failed or diverged run counts
    # over the family's per-run max(RMSE): its `percentile`, its CVaR (the mean of the runs at
    # or above that percentile) or its worst run
    statistic: str = "percentile"
    # the hold rule: a run whose largest joint excursion in the second half of its hold at the start
    # pose (`fast.RunResult.hold_deg`) exceeds `hold_limit` [deg] has `w_hold` deg per degree over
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
        d = asdict(self)
        if self.statistic == "percentile":
            del d["statistic"]  # studies made before there was a choice keep their identity
        if not self.hold_limit:
            del d["hold_limit"], d["w_hold"]  # and before there was a hold rule
        return d

    def describe(self) -> str:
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


def held_over(r: fast.RunResult, obj: Objective) -> float:
    """Degrees by which an ok run's excursion while holding its start exceeds the hold rule's limit."""
    if not obj.hold_limit or not r.ok or not all(math.isfinite(v) for v in r.hold_deg):
        return 0.0
    return max(0.0, max(r.hold_deg) - obj.hold_limit)


def score(results: Sequence[fast.RunResult], obj: Objective) -> tuple[float, dict[str, Any]]:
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


# --- studies ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Setup:
    """Everything a worker needs, picklable: the study is defined by `spec()`."""

    controllers: tuple[str, ...]
    trials: int
    repeats: int
    seed: int
    family: Family
    objective: Objective
    base_file: str
    storage_url: str
    study: str
    threads: int
    heartbeat: int = 10

    def spec(self, controller: str) -> dict[str, Any]:
        return {
            "controller": controller,
            "family": self.family.spec(),
            "objective": self.objective.spec(),
            "space": [asdict(d) for d in space(controller)],
            "seed": self.seed,
        }

    def study_name(self, controller: str, repeat: int) -> str:
        return f"{self.study}.{controller}.{repeat}"


def spec_hash(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def make_storage(url: str, heartbeat: int = 10) -> Any:
    import optuna

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(url[len("journal:") :]))
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if not url.startswith("sqlite"):
        kwargs.update(pool_size=2, max_overflow=2)
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(5):
        try:
            with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna; we rely on them knowingly
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    engine_kwargs=kwargs,
                    heartbeat_interval=heartbeat,
                    grace_period=3 * heartbeat,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3),
                )
        except (IntegrityError, ProgrammingError):  # another worker creating the schema at the same moment
            if attempt == 4:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def open_study(setup: Setup, storage: Any, controller: str, repeat: int, sampler_seed: int) -> Any:
    """Create or load one study; refuse one that was made for another controller or objective."""
    import optuna

    name = setup.study_name(controller, repeat)
    sampler = optuna.samplers.TPESampler(multivariate=True, seed=sampler_seed, constant_liar=True)
    study = optuna.create_study(
        study_name=name, storage=storage, direction="minimize", sampler=sampler, load_if_exists=True
    )
    spec = setup.spec(controller)
    held = study.user_attrs.get("spec_hash")
    if held is None:
        study.set_user_attr("spec_hash", spec_hash(spec))
        study.set_user_attr("controller", controller)
    elif held != spec_hash(spec):
        other = study.user_attrs.get("controller", "?")
        what = "another controller's study" if other != controller else "a study of another plant family or objective"
        raise UsageError(f"--study: '{name}' holds {what} (controller {other}); choose another --study name")
    return study


def enqueue_starts(study: Any, controller: str, setup: Setup) -> None:
    """Table 1 and the retuned set first (as close as the search space allows). For a plant other
    than the package's (a rig brought up with cdam-identify) also the shipped tuned set, as it is
    and with M̄ scaled by the plant's effective inertias over the package plant's: the tuned
    gains were found together with their M̄, so the ratio carries over, not the value. Also for the
    rig family, which is wider than the one the tuned set was found on. (Not for the package
    plant's own family: the study that produced the tuned set does not start from it.) Each
    start also as the controller's search space varies it (`Space.variants`: FNTSMC's with its
    boundary layer and conditional integrator on, where the start has the paper's sgn)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        package = PlantParams.from_yaml()
        files = ["controller.yaml", "controller_retuned.yaml"]
        other_plant = setup.family.plant != package
        if other_plant or setup.family.kind != "around":
            files.append("controller_tuned.yaml")
        variants = CONTROLLERS[controller].space.variants
        for f in files:
            p = load_controller_config(f).params_for(controller)
            study.enqueue_trial(space_values(controller, p), user_attrs={"start": f}, skip_if_exists=True)
            for what, kw in variants(p) if variants is not None else []:
                attrs = {"start": f"{f}, {what}"}
                study.enqueue_trial(space_values(controller, replace(p, **kw)), user_attrs=attrs, skip_if_exists=True)
        if not other_plant:
            return
        tuned = load_controller_config("controller_tuned.yaml").params_for(controller)
        ratio = [a / b for a, b in zip(effective_inertia(setup.family.plant), effective_inertia(package), strict=True)]
        scaled = replace(tuned, m_bar=tuple(m * r for m, r in zip(tuned.m_bar, ratio, strict=True)))
        attrs = {"start": f"controller_tuned.yaml, m_bar x ({ratio[0]:.3g}, {ratio[1]:.3g}) for this plant"}
        study.enqueue_trial(space_values(controller, scaled), user_attrs=attrs, skip_if_exists=True)


def make_objective(setup: Setup, controller: str, base: Any, torque_limit: Pair) -> Callable[[Any], float]:
    worker = f"{socket.gethostname()}:{os.getpid()}"

    def objective(trial: Any) -> float:
        IN_OBJECTIVE.set()
        try:
            return _objective(trial)
        finally:
            IN_OBJECTIVE.clear()

    def _objective(trial: Any) -> float:
        if getattr(trial.storage, "heartbeat_interval", None):
            # Optuna's heartbeat thread may write its first beat after this trial's first write; a
            # worker killed in between would leave a trial without a beat, which is never found
            # stale. One beat now, before anything else, closes that gap.
            trial.storage.record_heartbeat(trial._trial_id)
        trial.set_user_attr("worker", worker)
        values = suggest(trial, controller)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                params = params_from_values(controller, values, base)
            except ConfigError as exc:  # a point the dataclass refuses: scored, never raised
                trial.set_user_attr("reasons", [f"failed: {exc}"])
                return setup.objective.failed_rmse * 2
            res = setup.family.run(controller, params, torque_limit, setup.threads)
        value, details = score(res, setup.objective)
        for k, v in details.items():
            trial.set_user_attr(k, v)
        trial.set_user_attr("stability", violations(controller, params, 1e-3, torque_limit, setup.family.plant))
        return value

    return objective


def worker_seed(setup: Setup, controller: str, repeat: int, index: int) -> int:
    """Distinct per worker; reproducible for the default (embedded, one worker)."""
    salt = f"{setup.seed}/{controller}/{repeat}/{index}"
    if not setup.storage_url.startswith("journal:"):  # workers elsewhere: make it unique per process
        salt += f"/{socket.gethostname()}/{os.getpid()}"
    return int(hashlib.sha256(salt.encode()).hexdigest()[:8], 16)


# Ctrl-C: the first stops the study after the running trial; a second one interrupts the running
# trial's simulation (Optuna records it as failed). Never elsewhere: an interrupt inside Optuna's
# own bookkeeping can leave a journal lock behind, and one while it tells a trial's result ends in
# its UnboundLocalError traceback (seen with --workers 2).
STOP = threading.Event()
IN_OBJECTIVE = threading.Event()


def _on_sigint(signum: int, frame: Any) -> None:
    if STOP.is_set() and IN_OBJECTIVE.is_set():
        raise KeyboardInterrupt
    STOP.set()


def _stop_if_asked(study: Any, trial: Any) -> None:
    if STOP.is_set():
        study.stop()


def run_worker(setup: Setup, index: int, on_trial: Callable[[str, int, Any], None] | None = None) -> None:
    """Optimise every (controller, repeat) study until its total budget is reached."""
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = make_storage(setup.storage_url, setup.heartbeat)
    cfg = base_config(setup.base_file)
    for c in setup.controllers:
        for r in range(setup.repeats):
            if STOP.is_set():
                return
            study = open_study(setup, storage, c, r, worker_seed(setup, c, r, index))
            done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            if done >= setup.trials:
                continue
            callbacks: list[Any] = [MaxTrialsCallback(setup.trials, states=(TrialState.COMPLETE,)), _stop_if_asked]
            if on_trial is not None:
                callbacks.append(lambda s, t, c=c, r=r: on_trial(c, r, s))
            study.optimize(
                make_objective(setup, c, cfg.params_for(c), cfg.torque_limit),
                n_trials=setup.trials,
                callbacks=callbacks,
                gc_after_trial=False,
            )


def prepare_studies(setup: Setup) -> None:
    """Create (or check) every study and enqueue its starting trials, before any worker starts."""
    storage = make_storage(setup.storage_url, setup.heartbeat)
    for c in setup.controllers:
        for r in range(setup.repeats):
            enqueue_starts(open_study(setup, storage, c, r, 0), c, setup)


def _on_sigint_worker(signum: int, frame: Any) -> None:
    STOP.set()  # a worker finishes its trial: the terminal's second Ctrl-C reaches it too


def _worker_process(setup: Setup, index: int) -> None:
    signal.signal(signal.SIGINT, _on_sigint_worker)
    try:
        run_worker(setup, index)
    except KeyboardInterrupt:
        pass


def base_config(path: str) -> ControllerConfig:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_controller_config(path)


def recover_stale(setup: Setup) -> int:
    """Embedded storage only (one command owns it): a trial left RUNNING by an interrupted or
    killed run is failed and its point enqueued again, so nothing stays stuck."""
    import optuna
    from optuna.trial import TrialState

    storage = make_storage(setup.storage_url, setup.heartbeat)
    n = 0
    for s in optuna.get_all_study_summaries(storage, include_best_trial=False):
        study = optuna.load_study(study_name=s.study_name, storage=storage)
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            if t.params:
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
            n += 1
    return n


# --- results ---------------------------------------------------------------------------------


def completed(study: Any, budget: int) -> list[Any]:
    """The first `budget` completed trials in completion order (workers can overshoot by one each)."""
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return sorted(done, key=lambda t: t.datetime_complete)[:budget]


def evaluate(
    controller: str, params: Any, family: Family, torque_limit: Pair, threads: int, obj: Objective
) -> dict[str, Any]:
    """Figures of one set: the nominal plant in `experiment` (20 s) and the family, scored by `obj`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nominal = fast.run_jobs(
            [fast.Job(controller, params, SCENARIOS["experiment"], family.plant, 0, 20.0, torque_limit)],
            workers=1,
            progress=False,
        )[0]
        res = family.run(controller, params, torque_limit, threads)
    rmse = np.array([r.rmse_deg if r.ok else (math.inf, math.inf) for r in res])
    return {
        "score": score(res, obj)[0],
        "nominal_rmse_deg": list(nominal.rmse_deg),
        "nominal_mae_deg": list(nominal.mae_deg),
        "nominal_status": nominal.status,
        "family_rmse_median_deg": [float(np.median(rmse[:, j])) for j in range(2)],
        "family_rmse_p90_deg": [float(np.percentile(rmse[:, j], 90)) for j in range(2)],
        "family_saturation": float(np.mean([np.mean(r.saturation_share) if r.ok else 1.0 for r in res])),
        "family_torque_tv": float(np.mean([np.mean(r.torque_tv) for r in res if r.ok]))
        if any(r.ok for r in res)
        else math.nan,
        "family_not_ok": sum(not r.ok for r in res),
        "family_hold_max_deg": max((max(r.hold_deg) for r in res if r.ok), default=math.nan),
        "family_held_over": sum(held_over(r, obj) > 0 for r in res),
    }


def format_table(rows: list[tuple[str, dict[str, Any]]], fmt: str = "text") -> str:
    head = [
        "controller",
        "score",
        "RMSE e1",
        "RMSE e2",
        "MAE e1",
        "MAE e2",
        "fam med e1",
        "fam med e2",
        "fam p90 e1",
        "fam p90 e2",
        "saturated",
        "TV N m/s",
        "fam hold max",
    ]
    body = []
    for name, e in rows:
        cells = [e["score"], *e["nominal_rmse_deg"], *e["nominal_mae_deg"]]
        cells += [*e["family_rmse_median_deg"], *e["family_rmse_p90_deg"]]
        body.append(
            [
                name,
                *(f"{v:.4f}" for v in cells),
                f"{100 * e['family_saturation']:.1f}%",
                f"{e['family_torque_tv']:.2f}",
                f"{e['family_hold_max_deg']:.2f}",
            ]
        )
    if fmt == "markdown":
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(head)]

    def fmt_row(r: list[str]) -> str:
        return "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))

    return "\n".join([fmt_row(head), "-" * (sum(widths) + 2 * len(widths) - 2), *(fmt_row(r) for r in body)])


def fmt_float(x: float) -> str:
    """A YAML float that both PyYAML and the ROS parser read as a double (needs a '.')."""
    g = f"{float(x):.6g}"
    if "e" in g:
        mant, exp = g.split("e")
        return f"{mant if '.' in mant else mant + '.0'}e{exp}"
    return g if ("." in g or "inf" in g or "nan" in g) else g + ".0"


def yaml_value(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(yaml_value(x) for x in v) + "]"
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return fmt_float(v)
    return str(v)


def write_params(path: Path, cfg: ControllerConfig, tuned: dict[str, Any], header: list[str]) -> None:
    lines = [f"# {h}" if h else "#" for h in header]
    lines += ["controller:", "  ros__parameters:"]
    lines.append(f"    joints: [{', '.join(cfg.joints)}]")
    lines.append(f"    rate_hz: {fmt_float(cfg.rate_hz)}")
    lines.append(f"    controller: {cfg.controller}            # {' | '.join(CONTROLLERS)}")
    lines.append(f"    torque_limit: {yaml_value(tuple(float(x) for x in cfg.torque_limit))}")
    lines.append(f"    state_timeout: {fmt_float(cfg.state_timeout)}")
    for name in CONTROLLERS:
        p = tuned.get(name, cfg.params_for(name))
        lines.append("")
        lines.append(
            f"    {name}:"
            + ("                       # tuned" if name in tuned else "   # not tuned: from the base file")
        )
        for f in fields(p):
            lines.append(f"      {f.name}: {yaml_value(getattr(p, f.name))}")
    path.write_text("\n".join(lines) + "\n")


def plot_curves(curves: dict[str, list[list[float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for (name, runs), colour in zip(curves.items(), ("C0", "C1", "C2"), strict=False):
        for k, y in enumerate(runs):
            ax.plot(
                np.arange(1, len(y) + 1),
                y,
                color=colour,
                lw=1.6 if k == 0 else 0.8,
                alpha=1 if k == 0 else 0.6,
                label=name if k == 0 else None,
            )
    ax.set_xlabel("trials (each: the whole plant family)")
    ax.set_ylabel("best score so far [deg]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend()
    ax.set_title("best so far vs budget, every repeat")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(setup: Setup, out: Path, fmt: str) -> dict[str, Any]:
    import optuna

    storage = make_storage(setup.storage_url, setup.heartbeat)
    cfg = base_config(setup.base_file)
    tuned: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    curves: dict[str, list[list[float]]] = {}
    rows = []
    for c in setup.controllers:
        best_val, best_trial, best_study = math.inf, None, None
        curves[c] = []
        stab = 0
        n_trials = 0
        per_repeat = []
        for r in range(setup.repeats):
            study = optuna.load_study(study_name=setup.study_name(c, r), storage=storage)
            trials = completed(study, setup.trials)
            n_trials += len(trials)
            stab += sum(bool(t.user_attrs.get("stability")) for t in trials)
            vals = [t.value for t in trials]
            curves[c].append(list(np.minimum.accumulate(vals)) if vals else [])
            if trials:
                t = min(trials, key=lambda t: t.value)
                per_repeat.append(t.value)
                if t.value < best_val:
                    best_val, best_trial, best_study = t.value, t, study
        if best_trial is None:
            continue
        with warnings.catch_warnings():  # θ₂ ≤ θ₁ is the tuner's finding to report, not a load-time slip
            warnings.simplefilter("ignore")
            params = rounded(params_from_values(c, best_trial.params, cfg.params_for(c)))
        tuned[c] = params
        e = evaluate(c, params, setup.family, cfg.torque_limit, setup.threads, setup.objective)  # best_val, rounded
        rows.append((c, e))
        assert best_study is not None
        try:
            imp = optuna.importance.get_param_importances(
                best_study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
            )
        except (RuntimeError, ValueError):
            imp = {}
        summary[c] = {
            **e,
            "best_per_repeat": per_repeat,
            "trials": n_trials,
            "stability_violations": stab,
            "best_trial": {
                "study": best_study.study_name,
                "number": best_trial.number,
                "start": best_trial.user_attrs.get("start"),
            },
            "importances": {k: float(v) for k, v in imp.items()},
            "best_trial_score": best_val,
            "params": {f.name: getattr(params, f.name) for f in fields(params)},
        }
    # The file runs the best-scoring of the sets tuned here (it would otherwise keep the base
    # file's controller, which may be one not tuned at all).
    chosen = min(summary, key=lambda c: summary[c]["score"]) if summary else cfg.controller
    print(format_table(rows, fmt))
    for c, s in summary.items():
        print(
            f"{c}: best trial scored {s['best_trial_score']:.4f}; the set written (rounded to the file's digits) "
            f"scores {s['score']:.4f}, which the table shows"
        )
    for c, s in summary.items():
        top = ", ".join(f"{k} {v:.2f}" for k, v in list(s["importances"].items())[:5])
        print(
            f"{c}: best of {len(s['best_per_repeat'])} repeats {', '.join(f'{v:.4f}' for v in s['best_per_repeat'])}; "
            f"{s['stability_violations']}/{s['trials']} tried sets broke a stability condition; importances: {top}"
        )
    header = [
        "Tuned by cdam-tune (cdam_control/tune.py). Provenance in tuning.json beside this file.",
        f"Budget: {setup.trials} trials x {setup.repeats} repeats per controller; seed {setup.seed}.",
        f"Family: {setup.family.variants} plant variants (seed {setup.family.seed}"
        f"{', the stated rig ranges with their disturbances' if setup.family.kind == 'rig' else ''}"
        f"{_identified_words(setup.family)}) x scenarios "
        f"{', '.join(setup.family.scenarios)}, {setup.family.duration:g} s each"
        f"{f' (the first {setup.family.hold:g} s holding the start)' if setup.family.hold else ''}"
        f"{_kick_words(setup.family)}, "
        "rig effects of experiment.",
        f"Objective: {setup.objective.describe()} of per-run max(RMSE) + {setup.objective.w_saturation:g} deg x "
        f"saturation share + {setup.objective.w_tv:g} deg/(N m/s) x torque TV"
        + (
            f"; a run holding its start more than {setup.objective.hold_limit:g} deg off adds "
            f"{setup.objective.w_hold:g} deg per degree over."
            if setup.objective.hold_limit
            else "."
        ),
        *(f"{c}: score {summary[c]['score']:.4f}" for c in summary),
        f"controller: {chosen}, the best-scoring set tuned here (the base file runs {cfg.controller}).",
    ]
    if chosen != cfg.controller:
        print(f"controller: {chosen} (the best-scoring set tuned here; the base file ran {cfg.controller})")
    write_params(out / PARAMS_FILE, replace(cfg, controller=chosen), tuned, header)
    plot_curves(curves, out / "best_so_far.png")
    return summary


# --- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cdam-tune", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default=",".join(CONTROLLERS), help="comma-separated (default: %(default)s)")
    ap.add_argument("--plant", default="plant.yaml", help="plant file (default: the package's %(default)s)")
    ap.add_argument("--trials", type=int, default=100, help="trials per controller and repeat (default %(default)s)")
    ap.add_argument("--repeats", type=int, default=3, help="independent studies per controller (default %(default)s)")
    ap.add_argument("--out", default=None, help="output directory (resumed if it holds the same study); required")
    ap.add_argument("--storage", default=None, help="Optuna storage URL (default: a journal file under --out)")
    ap.add_argument("--study", default="cdam", help="study name prefix shared by workers (default %(default)s)")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (default %(default)s)")
    ap.add_argument(
        "--heartbeat",
        type=int,
        default=10,
        help="RDB storage: heartbeat [s] of running trials; one silent for 3 heartbeats is failed and retried",
    )
    ap.add_argument("--seed", type=int, default=0, help="sampler seed (default %(default)s)")
    ap.add_argument("--variants", type=int, default=16, help="plant variants in the family (default %(default)s)")
    ap.add_argument(
        "--spread",
        type=float,
        default=1.0,
        help="scale of the family's ranges around --plant: 1 for a rig known roughly, less for an identified one",
    )
    ap.add_argument("--family-seed", type=int, default=0, help="seed of the plant family (default %(default)s)")
    ap.add_argument(
        "--family",
        choices=FAMILIES,
        default="around",
        help="around: --spread about --plant (default); rig: the stated rig ranges about --plant (lengths and "
        "masses ±30 %%, cables 30-600 N m/rad, slack <= 0.4 deg, payload <= 150 g, disturbances <= 0.1 N m), "
        "for gains that must hold on a rig not yet identified; identified: about --plant (an identified plant "
        "file) by the uncertainty and the disturbances of --identified",
    )
    ap.add_argument(
        "--identified",
        default=None,
        metavar="REPORT",
        help="with --family identified: cdam-identify's json report of that plant (--format json)",
    )
    ap.add_argument(
        "--margin",
        type=float,
        default=IDENTIFIED_MARGIN,
        help="with --family identified: each value's spread in its standard errors (default %(default)s)",
    )
    ap.add_argument(
        "--model-error",
        type=float,
        default=IDENTIFIED_MODEL_ERROR,
        help="with --family identified: the least spread, as a share of each value (default %(default)s)",
    )
    ap.add_argument("--scenarios", default="experiment,sim1", help="scenarios of the family (default %(default)s)")
    ap.add_argument("--duration", type=float, default=8.0, help="seconds per run (default %(default)s)")
    ap.add_argument(
        "--hold",
        type=float,
        default=0.0,
        help="seconds each run holds its start pose before the reference moves (part of --duration; "
        "an oscillation there costs RMSE like a tracking error)",
    )
    ap.add_argument(
        "--hold-limit",
        type=float,
        default=0.0,
        help="with --hold: degrees of joint excursion in the second half of the hold beyond which a run "
        "is penalised, 10 deg per degree over, added to its RMSE (default 0: no rule; docs/tuning.md "
        "has what a rule of 1 deg did to the shipped sets)",
    )
    ap.add_argument(
        "--kick",
        action="store_true",
        help=f"with --hold: each run is also held {KICK_HOLD:g} s at its start with its disturbance ending at "
        f"{KICK_STOP:g} s, and its settled hold there counts too (a limit cycle a kick reaches; docs/tuning.md)",
    )
    ap.add_argument(
        "--statistic",
        choices=STATISTICS,
        default="percentile",
        help="over the family's runs: the 90th percentile (default), the CVaR (the mean beyond it) or the worst run",
    )
    ap.add_argument("--base", default="controller_retuned.yaml", help="params file for everything not tuned")
    ap.add_argument("--evaluate", default=None, metavar="PARAMS", help="only evaluate this params file on the family")
    ap.add_argument("--format", choices=("text", "markdown"), default="text")
    return ap


def parse_setup(args: argparse.Namespace, out: Path) -> Setup:
    controllers = tuple(n.strip() for n in args.controller.split(",") if n.strip())
    if not controllers or any(c not in CONTROLLERS for c in controllers):
        raise UsageError(f"--controller: give some of {', '.join(CONTROLLERS)}, got '{args.controller}'")
    for name in ("trials", "repeats", "workers", "variants", "heartbeat"):
        if getattr(args, name) <= 0:
            raise UsageError(f"--{name}: must be a positive integer, got {getattr(args, name)}")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration: must be a positive number of seconds, got {args.duration}")
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    if not scenarios or any(s not in SCENARIOS for s in scenarios):
        raise UsageError(f"--scenarios: give some of {', '.join(SCENARIOS)}, got '{args.scenarios}'")
    plant_path, data = load_yaml(args.plant)
    plant = PlantParams.from_mapping(data, source=str(plant_path))
    base_config(args.base)  # refuse a bad base file before anything starts
    storage = args.storage or f"journal:{out / JOURNAL}"
    threads = max(1, fast.workers_default() // args.workers)
    if not (math.isfinite(args.spread) and 0.0 <= args.spread <= 1.0):
        raise UsageError(f"--spread: a number in [0, 1], got {args.spread}")
    if not (math.isfinite(args.hold) and 0.0 <= args.hold < args.duration):
        raise UsageError(f"--hold: seconds in [0, --duration), got {args.hold}")
    if not (math.isfinite(args.hold_limit) and args.hold_limit >= 0.0):
        raise UsageError(f"--hold-limit: degrees >= 0 (0: no rule), got {args.hold_limit}")
    if args.kick and not args.hold:
        raise UsageError("--kick: only with --hold (the kicked hold is scored by the hold's rule)")
    identification = None
    if args.family == "identified":
        if args.identified is None:
            raise UsageError("--family identified: give --identified REPORT (cdam-identify --format json)")
        for name in ("margin", "model_error"):
            v = getattr(args, name)
            if not (math.isfinite(v) and v >= 0):
                raise UsageError(f"--{name.replace('_', '-')}: a number >= 0, got {v}")
        identification = Identification.from_report(args.identified, plant, max(base_config(args.base).torque_limit))
    elif args.identified is not None:
        raise UsageError("--identified: only with --family identified")
    family = Family(
        plant,
        args.variants,
        args.family_seed,
        scenarios,
        args.duration,
        args.spread,
        args.hold,
        args.family,
        identification,
        args.margin,
        args.model_error,
        args.kick,
    )
    if identification is not None:
        _, clipped = family.draws()  # refuses a spread that leaves no physical plant
        if clipped:
            print(
                f"family: {sum(clipped.values())} drawn values clipped or redrawn over {args.variants} variants: "
                + ", ".join(f"{k} {v}" for k, v in sorted(clipped.items())),
                file=sys.stderr,
            )
    return Setup(
        controllers,
        args.trials,
        args.repeats,
        args.seed,
        family,
        Objective(statistic=args.statistic, hold_limit=args.hold_limit if args.hold > 0 else 0.0),
        args.base,
        storage,
        args.study,
        threads,
        heartbeat=args.heartbeat,
    )


def check_out(out: Path, setup: Setup) -> None:
    """--out holds nothing, or this same study (then it is resumed)."""
    side = out / SIDECAR
    ident = {c: spec_hash(setup.spec(c)) for c in setup.controllers}
    if side.exists():
        held = json.loads(side.read_text()).get("spec_hash", {})
        if any(held.get(c) not in (None, h) for c, h in ident.items()):
            raise UsageError(f"--out: {out} holds a different study's files; choose a new directory")
        if set(held) != set(ident):
            raise UsageError(
                f"--out: {out} holds a study of {', '.join(sorted(held)) or 'nothing'}, not of "
                f"{', '.join(sorted(ident))}; resume it with --controller {','.join(sorted(held))}, or choose a new "
                "directory (its results would be overwritten)"
            )
    elif out.exists() and any(out.iterdir()):
        raise UsageError(f"--out: {out} holds files that are not a cdam-tune study; choose a new directory")


def check_storage(setup: Setup) -> None:
    try:
        import optuna

        optuna.get_all_study_summaries(make_storage(setup.storage_url, setup.heartbeat), include_best_trial=False)
    except Exception as exc:  # any driver's connection error
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--storage: cannot use '{setup.storage_url}': {first}") from None


def study_progress(setup: Setup, storage: Any) -> tuple[int, dict[str, float]]:
    """Completed trials of this setup's studies (each counted up to the budget), and the best
    score so far per controller."""
    import optuna
    from optuna.trial import TrialState

    names = {setup.study_name(c, r) for c in setup.controllers for r in range(setup.repeats)}
    n = 0
    best: dict[str, float] = {}
    for s in optuna.get_all_study_summaries(storage, include_best_trial=False):
        if s.study_name not in names:
            continue
        study = optuna.load_study(study_name=s.study_name, storage=storage)
        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        n += min(len(done), setup.trials)
        c = s.study_name.split(".")[-2]
        if done:
            best[c] = min(best.get(c, math.inf), *(t.value for t in done if t.value is not None))
    return n, best


def trials_done(setup: Setup) -> int:
    """Completed trials already in the studies (a resumed study's bar starts there)."""
    return study_progress(setup, make_storage(setup.storage_url, setup.heartbeat))[0]


def progress_loop(setup: Setup, procs: list[Any]) -> None:
    """Main process of --workers N: a bar over all studies with the best score so far."""
    from tqdm.auto import tqdm

    storage = make_storage(setup.storage_url, setup.heartbeat)
    total = setup.trials * setup.repeats * len(setup.controllers)
    with tqdm(total=total, desc="cdam-tune", unit="trial", disable=None) as bar:
        while any(p.is_alive() for p in procs):
            time.sleep(1.0)
            n, best = study_progress(setup, storage)
            bar.n = n
            bar.set_postfix_str(" ".join(f"{c} {v:.3f}" for c, v in best.items()))
            bar.refresh()


def run_cli(argv: list[str] | None = None) -> int:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    args = build_parser().parse_args(argv)
    if args.out is None and not args.evaluate:
        raise UsageError("--out: required (the directory the study and its results go to)")
    out = Path(args.out or ".")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} is not a directory")
    setup = parse_setup(args, out)
    if args.evaluate:
        cfg = base_config(args.evaluate)
        rows = []
        for c in setup.controllers:
            e = evaluate(c, cfg.params_for(c), setup.family, cfg.torque_limit, fast.workers_default(), setup.objective)
            rows.append((c, e))
        print(format_table(rows, args.format))
        return 0
    check_out(out, setup)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        check_storage(setup)
    except UsageError:
        if made:  # nothing of ours is left behind for a storage that could not be used
            shutil.rmtree(out, ignore_errors=True)
        raise
    prepare_studies(setup)
    (out / SIDECAR).write_text(
        json.dumps(
            {
                "spec_hash": {c: spec_hash(setup.spec(c)) for c in setup.controllers},
                "spec": {c: setup.spec(c) for c in setup.controllers},
                "budget": {"trials": setup.trials, "repeats": setup.repeats},
                "storage": setup.storage_url,
                "study": setup.study,
            },
            indent=2,
        )
        + "\n"
    )
    if setup.storage_url.startswith("journal:"):
        stale = recover_stale(setup)
        if stale:
            print(f"cdam-tune: {stale} interrupted trial(s) failed and enqueued again", file=sys.stderr)
    t0 = time.perf_counter()
    try:
        if args.workers == 1:
            from tqdm.auto import tqdm

            total = setup.trials * setup.repeats * len(setup.controllers)
            with tqdm(total=total, initial=trials_done(setup), desc="cdam-tune", unit="trial", disable=None) as bar:
                best: dict[str, float] = {}

                def on_trial(c: str, r: int, study: Any) -> None:
                    from optuna.trial import TrialState

                    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
                    best[c] = min(best.get(c, math.inf), min(t.value for t in done))
                    bar.update(1)
                    bar.set_postfix_str(" ".join(f"{k} {v:.3f}" for k, v in best.items()))

                run_worker(setup, 0, on_trial)
        else:
            ctx = multiprocessing.get_context("spawn")
            procs = [ctx.Process(target=_worker_process, args=(setup, i)) for i in range(args.workers)]
            for p in procs:
                p.start()
            try:
                progress_loop(setup, procs)
            finally:
                for p in procs:
                    p.join()
            # A worker ending on SIGINT after a Ctrl-C: the terminal's second Ctrl-C reached it
            # while it exited (Python restores the default handler then); it stopped as asked.
            asked = STOP.is_set()
            bad = [p.exitcode for p in procs if p.exitcode not in (0, None) and not (asked and p.exitcode == -2)]
            if bad:
                raise UsageError(f"--workers: {len(bad)} worker(s) failed (exit codes {bad}); run again to resume")
    except KeyboardInterrupt:
        STOP.set()
    if STOP.is_set():
        print("cdam-tune: interrupted; every finished trial is kept, run the same command to resume", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    summary = report(setup, out, args.format)
    side = json.loads((out / SIDECAR).read_text())
    side["results"] = summary
    side["wall_s"] = wall
    (out / SIDECAR).write_text(json.dumps(side, indent=2, default=float) + "\n")
    print(f"\nwrote {out / PARAMS_FILE}, {out / SIDECAR}, {out / 'best_so_far.png'} ({wall:.0f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C ends a study cleanly (after the running trial), also when a shell started us with
    # SIGINT ignored (a background job): the finished trials are in the storage, the same
    # command resumes.
    signal.signal(signal.SIGINT, _on_sigint)
    # a Ctrl-C outside the trials (start-up, the report) has nothing to keep: exit 130
    return run_main("cdam-tune", run_cli, argv, (UsageError, ConfigError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
