"""The stated rig ranges: one table that every family of rigs is drawn from.

A bring-up states what it knows of a rig it has not identified as ranges about the package's
plant: the link lengths and masses to ±30 %, cables anywhere from a soft Dyneema run to a stiff
steel rope, a little slack, a payload, rotors and gearboxes like the M2006's, and the
disturbances of a rig on a flying base. `tune.draw_rig_variants` (model.py plants) and
`mujoco_plant.draw_rig` (MuJoCo rigs) both draw from `RIG_RANGES`; docs/tuning.md states the table
as `python -m cdam_control.rig_ranges` prints it.

Every range means the same thing whatever else is drawn. The cable's damping is therefore drawn
as the damping ratio ζ of the cable mode, the rotor against the link through the cable
(`cable_damping`): an absolute damping would be 60 % of critical on a soft cable and 8 % on a
stiff one. Scale factors (×) multiply the package plant's value; the others are absolute.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from cdam_control.model import PlantParams, effective_inertia

Law = Literal["uniform", "log-uniform"]
Pair = tuple[float, float]


@dataclass(frozen=True)
class Range:
    """A drawn quantity: `lo`–`hi` in `unit` ("×" for a factor on the package plant's value)."""

    lo: float
    hi: float
    unit: str
    law: Law
    what: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            raise ValueError(f"range {self.what!r}: expected finite lo <= hi, got {self.lo}, {self.hi}")
        if self.law == "log-uniform" and not self.lo > 0:
            raise ValueError(f"range {self.what!r}: a log-uniform range needs lo > 0, got {self.lo}")

    def draw(self, rng: np.random.Generator) -> float:
        """One value, seeded by `rng` (one uniform draw either way, so a draw order is kept)."""
        if self.law == "log-uniform":
            return float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))
        return float(rng.uniform(self.lo, self.hi))

    def holds(self, v: float, rel: float = 1e-9) -> bool:
        """`v` within the range (to `rel` of its ends)."""
        return self.lo * (1 - rel) - rel <= v <= self.hi * (1 + rel) + rel


@dataclass(frozen=True)
class RigRanges:
    """What a rig not yet identified may be (per joint unless said)."""

    length: Range
    mass: Range
    payload: Range
    cable_stiffness: Range
    cable_damping_ratio: Range
    cable_slack: Range
    rotor_inertia: Range
    rotor_damping: Range
    rotor_friction: Range
    disturbance_amplitude: Range
    disturbance_in_band: Range
    disturbance_out_of_band: Range
    torque_noise: Range

    def markdown(self) -> str:
        """The table as docs/tuning.md states it."""
        rows = ["| quantity | range | drawn |", "|---|---|---|"]
        for f in fields(self):
            r: Range = getattr(self, f.name)
            span = f"×{r.lo:g}–{r.hi:g}" if r.unit == "×" else f"{r.lo:g}–{r.hi:g} {r.unit}".rstrip()
            rows.append(f"| {r.what} | {span} | {r.law} |")
        return "\n".join(rows) + "\n"


RIG_RANGES = RigRanges(
    length=Range(0.7, 1.3, "×", "uniform", "link lengths (centres of mass follow)"),
    mass=Range(0.7, 1.3, "×", "uniform", "link masses (inertias follow, m·l²)"),
    payload=Range(0.0, 0.15, "kg", "uniform", "payload at the tip (one per rig)"),
    cable_stiffness=Range(30.0, 600.0, "N·m/rad", "log-uniform", "cable stiffness K_s"),
    cable_damping_ratio=Range(0.02, 0.20, "", "log-uniform", "cable damping, as the cable mode's damping ratio ζ"),
    cable_slack=Range(0.0, 0.4, "deg", "uniform", "cable slack (half-width of the dead band)"),
    rotor_inertia=Range(0.7, 1.3, "×", "uniform", "rotor inertia J at the joint"),
    rotor_damping=Range(0.5, 2.0, "×", "uniform", "rotor (gearbox) viscous damping"),
    rotor_friction=Range(0.5, 2.0, "×", "uniform", "rotor (gearbox) dry friction"),
    disturbance_amplitude=Range(0.0, 0.1, "N·m", "uniform", "periodic disturbance torque (one per rig)"),
    disturbance_in_band=Range(0.5, 4.0, "Hz", "uniform", "its frequency, on even rigs (inside the excitation's band)"),
    disturbance_out_of_band=Range(5.0, 15.0, "Hz", "uniform", "its frequency, on odd rigs"),
    torque_noise=Range(0.0, 0.02, "N·m", "uniform", "random torque noise, standard deviation (one per rig)"),
)


def cable_mode_inertia(rotor_inertia: float, link_inertia: float) -> float:
    """The reduced inertia J·M/(J + M) of the cable mode: the rotor and the link swinging
    against each other through the cable."""
    return rotor_inertia * link_inertia / (rotor_inertia + link_inertia)


def cable_damping(ratio: float, stiffness: float, rotor_inertia: float, link_inertia: float) -> float:
    """The cable damping K_d [N·m·s/rad] that gives the cable mode the damping ratio `ratio`:
    2ζ·√(K_s·J·M/(J + M))."""
    return 2.0 * ratio * math.sqrt(stiffness * cable_mode_inertia(rotor_inertia, link_inertia))


def cable_damping_ratio(damping: float, stiffness: float, rotor_inertia: float, link_inertia: float) -> float:
    """The cable mode's damping ratio ζ of a cable damping K_d (the inverse of `cable_damping`)."""
    return damping / (2.0 * math.sqrt(stiffness * cable_mode_inertia(rotor_inertia, link_inertia)))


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


def main() -> int:
    """Print the rig-ranges table as markdown (the table the docs state)."""
    sys.stdout.write(RIG_RANGES.markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
