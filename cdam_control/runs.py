"""One closed-loop run: what it starts from (`prepare`, `RunStart`) and what it produced (`Run`),
shared by the scalar reference loop (`sim.simulate`) and the compiled one (`kernel.simulate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cdam_control.metrics import TrackingMetrics, tracking_metrics
from cdam_control.model import Plant, PlantParams
from cdam_control.rig import ExternalTorque, PlantLike
from cdam_control.scenarios import Scenario

FloatArray = NDArray[np.float64]


@dataclass
class Run:
    """Everything one closed-loop run produced, sampled at the controller ticks."""

    scenario: str
    controller: str
    t: FloatArray  # (n,) tick times [s]
    q: FloatArray  # (n, 2) true link angle at the tick
    y: FloatArray  # (n, 2) measured link angle (what joint_states carries)
    q_r: FloatArray
    dq_r: FloatArray
    ddq_r: FloatArray
    u: FloatArray  # (n, 2) commanded torque (torque_command)
    u_applied: FloatArray  # (n, 2) torque the motors produced over the following period
    signals: FloatArray  # (n, len(SIGNALS), 2)
    motor: FloatArray  # (n, 4) true motor side θ₁, θ₂, θ̇₁, θ̇₂ at the tick (what the C610s sense)
    wall_time: float
    stopped: str = ""  # why the guard stopped the arm (zero torque from then on), "" if it did not
    metrics: TrackingMetrics = field(init=False)

    def __post_init__(self) -> None:
        self.metrics = tracking_metrics(self.q_r, self.y)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return float(self.t[-1] + (self.t[1] - self.t[0])) / self.wall_time if self.wall_time > 0 else math.inf


@dataclass(frozen=True)
class RunStart:
    """What a run starts from: tick times, the sampled reference, the external torque of every
    period and the plant at its initial state. One place for both loops (this one and kernel.py)."""

    t: FloatArray
    q_r: FloatArray
    dq_r: FloatArray
    ddq_r: FloatArray
    tau: FloatArray
    plant: PlantLike  # model.Plant unless a truth plant was given


def prepare(
    scenario: Scenario,
    duration: float,
    seed: int = 0,
    plant_params: PlantParams | None = None,
    plant: PlantLike | None = None,
) -> RunStart:
    """`plant`: a plant to run instead of model.py's of `plant_params` (a MuJoCo truth plant,
    with the scenario's additions already made: mujoco_plant.for_scenario)."""
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    h = scenario.h
    n = max(1, round(duration / h))
    t = np.arange(n, dtype=np.float64) * h
    q_r, dq_r, ddq_r = scenario.reference.sample(t)
    if plant is None:
        plant = Plant(scenario.plant(plant_params or PlantParams.from_yaml()))
    tau = ExternalTorque(scenario.effects, h, seed).block(n)
    plant.reset(q_r[0])
    return RunStart(t, q_r, dq_r, ddq_r, tau, plant)
