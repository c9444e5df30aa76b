"""The family every trial is scored on: plant variants drawn around a plant, over the rig ranges, or
over an identified plant's error bars, and the scenarios they run."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from cdam_control import kernel
from cdam_control.cli import UsageError
from cdam_control.config import ConfigError
from cdam_control.identify.report import Identification, base_values
from cdam_control.model import PlantParams
from cdam_control.rig import MAX_DELAY_SAMPLES, RigEffects
from cdam_control.rig_ranges import RIG_RANGES, Range, RigRanges, cable_damping_ratios, with_cable_damping_ratio
from cdam_control.scenarios import POSE, SCENARIOS, Scenario
from cdam_control.trajectories import Cycloidal, Held, Multisine, Sine

Pair = tuple[float, float]
HANGING: Pair = (-math.pi / 2, 0.0)  # link 1 straight down, elbow straight: no gravity torque
POSES: tuple[Pair, ...] = (POSE, HANGING, (-0.3, 1.0))


# --- plant family and scenarios --------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One plant of a family: its parameters, the pose it starts from, and its own external torques
    if it has any."""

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
    from cdam_control.identify import IdentifyError, physical_values

    rng = np.random.default_rng(seed)
    values = base_values(base)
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
                physical = physical_values(base, drawn["a"], drawn["d"], drawn["g1"], drawn["g2"])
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


def identified_words(family: Any) -> str:
    """The header's words on an identified family: its spread and what was clipped."""
    if family.kind != "identified":
        return ""
    clipped = family.draws()[1]
    return (
        f", about the identified plant by {family.margin:g} standard errors (at least {100 * family.model_error:g} %)"
        + (f"; {sum(clipped.values())} drawn values clipped or redrawn" if clipped else "; none clipped")
    )


def kick_words(family: Any) -> str:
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


DELAYS_RULE = f"distinct periods in [0, {MAX_DELAY_SAMPLES}]"  # what a family's `delays` must be


def delays_ok(delays: tuple[int, ...]) -> bool:
    """`delays` are DELAYS_RULE: each a transport delay a rig plays, none twice."""
    return len(set(delays)) == len(delays) and all(0 <= d <= MAX_DELAY_SAMPLES for d in delays)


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
    # each run once per transport delay [periods] here (empty: the scenario's own, one period):
    # offline a command flows one period after the state it answers, over CAN from the next
    # period on (docs/simulation.md), and a rig lies between
    delays: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.kick and not self.hold:
            raise ValueError("family: a kick goes with a hold (--hold)")
        if not delays_ok(self.delays):
            raise ValueError(f"family: delays are {DELAYS_RULE}, got {list(self.delays)}")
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
        """The family's variants (`draws` without the clip counts)."""
        return self.draws()[0]

    def jobs(self, controller: str, params: Any, torque_limit: Pair) -> list[kernel.Job]:
        """A run per (variant, scenario, delay); with `kick`, then each one's kicked hold in the
        same order."""

        def job(
            v: Variant, s: str, hold: float | None, duration: float, delay: int | None, stop: float = 0.0
        ) -> kernel.Job:
            sc = self.scenario(s, v.pose, hold)
            sc = sc.with_effects(v.effects) if v.effects is not None else sc
            sc = sc.with_effect(disturbance_stop=stop) if stop else sc
            sc = sc.with_effect(delay_samples=delay) if delay is not None else sc
            return kernel.Job(controller, params, sc, v.plant, 0, duration, torque_limit)

        out, kicked = [], []
        for v in self.variants_drawn():
            for s in self.scenarios:
                for d in self.delays or (None,):
                    out.append(job(v, s, None, self.duration, d))
                    if self.kick:
                        kicked.append(job(v, s, KICK_HOLD, KICK_HOLD, d, KICK_STOP))
        return out + kicked

    def run(self, controller: str, params: Any, torque_limit: Pair, threads: int) -> list[kernel.RunResult]:
        """One result per (variant, scenario): its run, with the larger settled hold of it and
        its kicked hold if the family kicks (a kicked hold that fails or diverges fails the run)."""
        res = kernel.run_jobs(self.jobs(controller, params, torque_limit), workers=threads, progress=False)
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
        """The family as the study's identity (a changed family is a new study)."""
        d = asdict(self)
        d["plant"] = self.plant.as_dict()
        if not self.hold:
            del d["hold"]  # a default field is left out: a study keeps its identity as fields are added
        if not self.kick:
            del d["kick"]
        if not self.delays:
            del d["delays"]
        else:
            d["delays"] = list(self.delays)
        if self.kind == "around":
            del d["kind"]
        if self.kind != "identified":
            for k in ("identification", "margin", "model_error"):
                del d[k]
        return d
