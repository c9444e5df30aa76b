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
from dataclasses import dataclass, fields, replace
from typing import Any

from cdam_control.model import PlantParams
from cdam_control.rig import CURRENT_RESOLUTION, ENCODER_RESOLUTION, RigEffects
from cdam_control.trajectories import Cycloidal, Multisine, Reference, Sine

# Arm pose around which the references move: link 1 ~34° below horizontal, elbow bent 34°.
POSE = (-0.6, 0.6)


# The rig effects a scenario sets: rig.RigEffects' fields but the actuator's own constants.
EFFECT_FIELDS = tuple(f.name for f in fields(RigEffects) if f.name not in ("current_limit", "torque_constant"))


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    reference: Reference
    payload: float = 0.0
    slack: tuple[float, float] | None = None
    disturbance_amplitude: float = 0.0  # N·m, τ_d = A·sin(2π f t)
    disturbance_frequency: float = 1.0  # Hz
    disturbance_stop: float = 0.0  # s, τ_d ends then (0: never)
    noise_std: float = 0.0  # N·m, Gaussian, new sample each period
    encoder_resolution: float = 0.0  # rad; 0 = ideal
    current_resolution: float = 0.0  # A; 0 = ideal
    delay_samples: int = 0
    h: float = 1e-3

    @property
    def effects(self) -> RigEffects:
        """The scenario's sensing, actuation and external torques, as rig.Rig plays them."""
        return RigEffects(**{name: getattr(self, name) for name in EFFECT_FIELDS})

    def with_effects(self, effects: RigEffects) -> Scenario:
        """This scenario's reference and additions on a rig of other sensing, actuation and
        external torques (a drawn rig's, say)."""
        return replace(self, **{name: getattr(effects, name) for name in EFFECT_FIELDS})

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
        disturbance_amplitude=0.1,
    ),
    "sim2": Scenario(
        name="sim2",
        description="cycloidal references, Gaussian torque noise 0.1 N m, 50 g payload",
        reference=Cycloidal(start=POSE, delta=(0.8, 0.8), period=2.0),
        payload=0.05,
        noise_std=0.1,
    ),
    "experiment": Scenario(
        name="experiment",
        description="cycloidal references on the rig: 0.044 deg encoders, 1 mA / +-10 A C610, "
        "one-sample delay, 0.25 deg cable slack",
        reference=Cycloidal(start=POSE, delta=(0.8, 0.8), period=2.0),
        slack=(math.radians(0.25), math.radians(0.25)),
        encoder_resolution=ENCODER_RESOLUTION,
        current_resolution=CURRENT_RESOLUTION,
        delay_samples=1,
    ),
    "identify": Scenario(
        name="identify",
        description="multisine excitation (0.2-2 Hz, +-0.35 rad) with the experiment's sensing and actuation",
        reference=Multisine(offset=POSE, amplitude=(0.35, 0.35), band=(0.2, 2.0), period=10.0),
        encoder_resolution=ENCODER_RESOLUTION,
        current_resolution=CURRENT_RESOLUTION,
        delay_samples=1,
    ),
}

# The cases the paper reports (Table 2), which cdam-sim runs by default.
PAPER_SCENARIOS = ("sim1", "sim2", "experiment")
