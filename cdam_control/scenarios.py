"""The paper's cases (sections 5.2 and 6), as plant + reference + disturbance + sensing/actuation.

* `sim1`: sinusoidal references, τ_d = 0.1·sin(2πt) N·m on both joints, no payload.
* `sim2`: cycloidal references (back and forth), Gaussian torque noise σ = 0.1 N·m, 50 g payload.
* `identify` (not one of the paper's): a multisine excitation about the pose for system
  identification (cdam-identify), with the experiment's sensing and actuation; the cable slack
  is the plant file's.
* `experiment`: the ground rig: cycloidal references, joint-encoder quantisation (AMT102-V,
  0.044°), C610 current resolution (1 mA) and saturation (±10 A), one-sample transport delay,
  cable slack at reversal; Coulomb friction as in every case.

All run at 1 kHz with the torque held over each sample. The paper does not give its reference
amplitudes; ours are stated here and in docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from cdam_control.model import PlantParams
from cdam_control.rig import RigEffects
from cdam_control.trajectories import Cycloidal, Multisine, Reference, Sine

# Arm pose around which the references move: link 1 ~34° below horizontal, elbow bent 34°.
POSE = (-0.6, 0.6)


@dataclass(frozen=True)
class Scenario:
    """One of the paper's scenarios: its reference, the payload, and the rig effects it plays
    (`effects`)."""

    name: str
    description: str
    reference: Reference
    payload: float = 0.0  # kg, added to the plant's
    slack: tuple[float, float] | None = None  # rad, added to the plant's
    # Sensing, actuation and external torques, as rig.Rig plays them.
    effects: RigEffects = field(default_factory=RigEffects)
    h: float = 1e-3

    def with_effects(self, effects: RigEffects) -> Scenario:
        """This scenario's reference and additions on a rig of other sensing, actuation and
        external torques (a drawn rig's, say)."""
        return replace(self, effects=effects)

    def with_effect(self, **changes: Any) -> Scenario:
        """This scenario with some of its rig effects changed (`disturbance_stop=2.0`, say)."""
        return replace(self, effects=replace(self.effects, **changes))

    def plant(self, base: PlantParams) -> PlantParams:
        """`base` with this scenario's rig on top: its payload and slack are added to the plant's
        (a plant file's 30 g payload stays in every scenario; sim2 carries 50 g more), never
        put in their place."""
        changes: dict[str, Any] = {"payload": base.payload + self.payload}
        if self.slack is not None:
            changes["slack"] = (base.slack[0] + self.slack[0], base.slack[1] + self.slack[1])
        return replace(base, **changes)

    def adds(self, base: PlantParams) -> str:
        """What this scenario adds to `base` where `base` has its own (for the output), or ''."""
        parts = []
        if self.payload and base.payload:
            parts.append(f"payload {base.payload:g} kg (plant) + {self.payload:g} kg (scenario)")
        if self.slack is not None and any(base.slack):
            s = [f"{math.degrees(b):.3g}+{math.degrees(x):.3g}" for b, x in zip(base.slack, self.slack, strict=True)]
            parts.append(f"slack {', '.join(s)} deg (plant + scenario)")
        return f"{self.name}: " + "; ".join(parts) if parts else ""

    def adds_to_model(self, model_file: str) -> str:
        """What this scenario adds to a MuJoCo rig's own payload and slack (for the output), or ''."""
        parts = []
        if self.payload:
            parts.append(f"+{self.payload:g} kg on the payload body")
        if self.slack is not None and any(self.slack):
            parts.append(f"cable dead bands +{', '.join(f'{math.degrees(s):.3g}' for s in self.slack)} deg")
        return f"{self.name}: {'; '.join(parts)} (added to {model_file}'s own)" if parts else ""


SCENARIOS: dict[str, Scenario] = {
    "sim1": Scenario(
        name="sim1",
        description="sinusoidal references, tau_d = 0.1 sin(2 pi t) N m, no payload",
        reference=Sine(offset=POSE, amplitude=(0.5, 0.5), period=(4.0, 4.0)),
        effects=RigEffects(disturbance_amplitude=0.1),
    ),
    "sim2": Scenario(
        name="sim2",
        description="cycloidal references, Gaussian torque noise 0.1 N m, 50 g payload",
        reference=Cycloidal(start=POSE, delta=(0.8, 0.8), period=2.0),
        payload=0.05,
        effects=RigEffects(noise_std=0.1),
    ),
    "experiment": Scenario(
        name="experiment",
        description="cycloidal references on the rig: 0.044 deg encoders, 1 mA / +-10 A C610, "
        "one-sample delay, 0.25 deg cable slack",
        reference=Cycloidal(start=POSE, delta=(0.8, 0.8), period=2.0),
        slack=(math.radians(0.25), math.radians(0.25)),
        effects=RigEffects.experiment(),
    ),
    "identify": Scenario(
        name="identify",
        description="multisine excitation (0.2-2 Hz, +-0.35 rad) with the experiment's sensing and actuation",
        reference=Multisine(offset=POSE, amplitude=(0.35, 0.35), band=(0.2, 2.0), period=10.0),
        effects=RigEffects.experiment(),
    ),
}

# The cases the paper reports (Table 2), which cdam-sim runs by default.
PAPER_SCENARIOS = ("sim1", "sim2", "experiment")
