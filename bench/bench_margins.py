"""Benchmark: robustness margins of the shipped gain sets (prints figures; asserts nothing).

Per params file and joint:
* LADRC: gain and phase margin of its discrete loop with the rig's one-sample delay on its
  nominal plant (b₀ = 1/M̄; `stability.ladrc_margins`), beside the plant gain M̄/M_eff that the
  default plant (config/plant.yaml, at the scenario pose) puts on that loop: a set whose
  M̄/M_eff exceeds its gain margin is unstable on that plant.
* Every LESO set (proposed, ladrc, composite): ω_o against the cable mode √(K_s(1/J_m + 1/M_eff))
  of the default plant and the smallest one over the 12 MuJoCo rigs of bench_transfer.
* The composite: the spectral radius of its rotor damping loop (`stability.rotor_loop_radius`,
  k_v through the filtered θ̇ and the one-sample delay) on the default plant's J_m and on the
  lightest rotor of the rigs (≥ 1: unstable), and the k_v at which each reaches 1.

    .venv/bin/python bench/bench_margins.py [--rigs 12]
"""

from __future__ import annotations

import argparse
import warnings

from cdam_control.model import PlantParams, effective_inertia
from cdam_control.params import load_controller_config
from cdam_control.stability import cable_modes, ladrc_margins, rotor_k_v_limit, rotor_loop_radius

FILES = ("controller.yaml", "controller_retuned.yaml", "controller_nominal.yaml", "controller_tuned.yaml")
HANGING = (-1.5707963267948966, 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rigs", type=int, default=12)
    ap.add_argument("--params", nargs="*", default=list(FILES))
    args = ap.parse_args()
    plant = PlantParams.from_yaml()
    m_eff = effective_inertia(plant)
    nominal = cable_modes(plant)
    from cdam_control.mujoco_plant import MujocoPlant, draw_rig

    rigs = [MujocoPlant(draw_rig(s).geometry).equivalent_params() for s in range(args.rigs)]
    softest = [min(cable_modes(p, HANGING)[j] for p in rigs) for j in range(2)]
    print(
        f"default plant: M_eff {m_eff[0]:.4g} / {m_eff[1]:.4g} kg m^2, "
        f"cable modes {nominal[0]:.0f} / {nominal[1]:.0f} rad/s"
    )
    print(f"{args.rigs} MuJoCo rigs, hanging pose: softest cable modes {softest[0]:.0f} / {softest[1]:.0f} rad/s\n")
    print(
        f"{'file':<24} {'joint':>5} | {'LADRC GM':>8} {'PM deg':>7} {'Mbar/Meff':>9} | "
        + " ".join(f"{c + ' wo/wc':>16}" for c in ("proposed", "ladrc", "composite"))
    )
    for f in args.params:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cfg = load_controller_config(f)
        lad = cfg.params_for("ladrc")
        for j in range(2):
            gm, pm = ladrc_margins(lad.omega_c[j], lad.omega_o[j], lad.m_bar[j], cfg.h)
            ratios = []
            for c in ("proposed", "ladrc", "composite"):
                w = cfg.params_for(c).omega_o[j]
                ratios.append(f"{w / nominal[j]:7.3f} {w / softest[j]:7.3f}")
            print(
                f"{f:<24} {j + 1:>5} | {gm:8.2f} {pm:7.1f} {lad.m_bar[j] / m_eff[j]:9.2f} | "
                + " ".join(f"{r:>16}" for r in ratios)
            )
    print("\nwo/wc: the set's observer bandwidth over the default plant's cable mode, then over the softest rig's")
    lightest = [min(rigs, key=lambda p: p.j_m[j]) for j in range(2)]
    print(
        f"\ncomposite rotor loop: J_m default {plant.j_m[0]:.3g} / {plant.j_m[1]:.3g}, lightest rig rotor "
        f"{lightest[0].j_m[0]:.3g} / {lightest[1].j_m[1]:.3g} kg m^2"
    )
    print(
        f"{'file':<24} {'joint':>5} {'k_v':>6} | {'radius default':>14} {'radius lightest':>15} | "
        f"{'k_v limit default':>17} {'lightest':>9}"
    )
    for f in args.params:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cfg = load_controller_config(f)
        c = cfg.params_for("composite")
        fc = c.motor_velocity_cutoff_hz
        for j in range(2):
            cases = [(plant.j_m[j], plant.d_m[j]), (lightest[j].j_m[j], lightest[j].d_m[j])]
            radii = [rotor_loop_radius(c.k_v[j], jm, cfg.h, fc, dm) for jm, dm in cases]
            limits = [rotor_k_v_limit(jm, cfg.h, fc, dm) for jm, dm in cases]
            print(
                f"{f:<24} {j + 1:>5} {c.k_v[j]:6.3g} | {radii[0]:14.4f} {radii[1]:15.4f} | "
                f"{limits[0]:17.3f} {limits[1]:9.3f}"
            )


if __name__ == "__main__":
    main()
