"""`cdam-identify BAG [BAG ...] --out plant.yaml`: the plant of model.py from a recorded run.

The data: `joint_states` (link angles q, the joint encoders), `motor_states` (motor-side angle θ
and the torque of the delivered current u, from the C610 feedback) and, where `motor_states`
carries no effort, `torque_command`. Every signal goes through the same zero-phase low-pass
(Butterworth, `--cutoff`), is differentiated, and is decimated to about four samples per cutoff
period, the usual practice of robot identification (the filter is linear, so eqs (1)–(2) hold
for the filtered signals up to the products of the Coriolis terms).

Two linear least-squares fits, both linear in the parameters (numpy):

1. Eliminating the cable torque between eqs (1) and (2) gives, per joint,
       u = J θ̈ + D θ̇ + F_c tanh(θ̇/v_c) + M(q) q̈ + C(q, q̇) q̇ + G(q),
   linear in J, D, F_c and the base parameters a, d, g₁, g₂ of M, C, G (docs/design.md §5);
   b = m₂l₁l_c2 is tied to g₂ = m₂l_c2·g through the measured link length l₁ (b = g₂l₁/g).
   The effective inertias M̄ᵢ = Jᵢ + Mᵢᵢ(pose) (the controllers' M̄ = 1/b₀) are well determined
   even where J and the link inertia are not told apart (θ̈ ≈ q̈ below the cable mode).
   On a period average (`--period`) each column is built on the raw samples and then averaged,
   as the torque is, and the phases where a rotor was held by its dry friction in some period
   are left out (`fit_columns`).
2. The cable, from the motor side at the rotor's bandwidth (100 Hz; the rotor's 8192 counts per
   turn bear two derivatives there, the joint encoder's 0.044° steps would not): with the cable
   torque τ̂ = u − J θ̈ − D θ̇ − F_c tanh(θ̇/v_c) of eq. (1) and fit 1's J, D, F_c, the deflection
       θ − q = τ̂/K_s − (K_d/K_s)(θ̇ − q̇) + β θ̈ + offset (+ slack · sgn τ̂ when the tension reverses),
   linear in the compliance 1/K_s (the deflection carries the noise, τ̂ is the regressor; β
   takes what fit 1's J misses). On each bag's raw samples, not a period average: a slack cable
   rattles through its band at tens of Hz, which does not repeat from period to period. A
   sample counts as taut only when |τ̂| stays above its level, with one sign and the rotor
   moving, for ±5 ms about it (the filter's support: near a take-up the filtered tension and
   deflection are smeared). The compliance is fitted above 20, 30 and 40 % of the peak
   tension (the ladder), the middle one kept and the spread carried in its standard error;
   the offset and slack then on every taut sample (≥ 20 % of the peak).

Standard errors come from the residuals of the decimated fit. A parameter whose relative
standard error exceeds 50 % (or that comes out non-physical) is reported as not identifiable and
keeps the prior's value in the written file. Validation on the held-out end of each bag: the
identified plant is simulated from the measured state every `--window` seconds with the
recorded torques, and VAF = 1 − var(y − ŷ)/var(y) per joint is reported.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cdam_control.cli import UsageError, run_main
from cdam_control.config import ConfigError, load_yaml
from cdam_control.identify.checks import check_excitation
from cdam_control.identify.fitting import fit
from cdam_control.identify.plots import plot
from cdam_control.identify.recording import IdentifyError, load_recording
from cdam_control.identify.report import plant_yaml, render
from cdam_control.identify.thresholds import ANGLES, EXCITE_MORE, FORMATS, MIN_INERTIAL_EXCITATION, MIN_VAF, MIN_WINDOW
from cdam_control.model import PlantParams

# --- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """cdam-identify's argument parser."""
    ap = argparse.ArgumentParser(
        prog="cdam-identify",
        description="Identify the plant of model.py (inertias, friction, gravity, cable) from recorded bags "
        "(joint_states, motor_states, torque_command) and write a plant file.",
    )
    ap.add_argument("bags", nargs="+", help="rosbag2 directories")
    ap.add_argument("--out", required=True, help="plant file to write (must not exist)")
    ap.add_argument("--prior", default="plant.yaml", help="plant whose lengths and unidentified values are kept")
    ap.add_argument("--joints", default="joint1,joint2", help="the two joint names, comma-separated")
    ap.add_argument(
        "--angle",
        choices=ANGLES,
        default="joint",
        help="joint: joint encoders in joint_states; motor: a rig without them (default %(default)s)",
    )
    ap.add_argument(
        "--joint-offsets",
        default=None,
        help="with --angle motor: the joint angles at start-up [rad], 'q1,q2' (else joint_states is used)",
    )
    ap.add_argument("--cutoff", type=float, default=15.0, help="low-pass cutoff [Hz] (default %(default)s)")
    ap.add_argument("--validate", type=float, default=0.3, help="held-out share of each bag (default %(default)s)")
    ap.add_argument(
        "--window",
        type=float,
        default=0.5,
        help="validation: simulate from the measured state every ... s (%(default)s)",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help=f"write the plant even when the run's inertial excitation is below {MIN_INERTIAL_EXCITATION:g}x the "
        f"residual or the held-out VAF below {MIN_VAF:g} %% (the file says so)",
    )
    ap.add_argument(
        "--period",
        type=float,
        default=None,
        help="the excitation's period [s] (excitation_node's `period`): fit the average of the periods the torque "
        "repeats over, which takes out disturbances and noise that do not repeat with it",
    )
    ap.add_argument("--torque-limit", type=float, default=1.8, help="the run's torque limit [N m]")
    ap.add_argument("--encoder-resolution", type=float, default=math.radians(0.044), help="[rad]")
    ap.add_argument("--format", choices=FORMATS, default="text")
    ap.add_argument("--plot", default=None, help="directory for validation and frequency-response plots")
    return ap


def run_cli(argv: list[str] | None = None) -> int:
    """cdam-identify on `argv`: fit the bags, write the plant file and the report; returns the exit
    code."""
    args = build_parser().parse_args(argv)
    joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    if len(joints) != 2:
        raise UsageError(f"--joints: give two joint names, got '{args.joints}'")
    if not (math.isfinite(args.window) and args.window >= MIN_WINDOW):
        raise UsageError(f"--window: at least {MIN_WINDOW:g} s of simulation per validation window, got {args.window}")
    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise UsageError(f"--cutoff: a positive frequency in Hz, got {args.cutoff}")
    if args.period is not None and not (math.isfinite(args.period) and args.period > 0):
        raise UsageError(f"--period: the excitation's period in seconds (> 0), got {args.period}")
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"--out: {out} exists (a plant file is never overwritten)")
    prior_path, data = load_yaml(args.prior)
    prior = PlantParams.from_mapping(data, source=str(prior_path))
    offsets = None
    if args.joint_offsets is not None:
        try:
            offsets = tuple(float(v) for v in args.joint_offsets.split(","))
        except ValueError:
            offsets = ()
        if len(offsets) != 2 or not all(math.isfinite(v) for v in offsets) or args.angle != "motor":
            raise UsageError(
                f"--joint-offsets: two angles [rad] 'q1,q2', with --angle motor; got '{args.joint_offsets}'"
            )
    recs = []
    for b in args.bags:
        rec = load_recording(b, joints, args.angle, offsets)  # type: ignore[arg-type]
        if rec.note:  # said now too: a refusal below may follow from it
            print(f"cdam-identify: note: {rec.note}", file=sys.stderr)
        if args.cutoff >= 0.25 / rec.dt:
            raise UsageError(f"--cutoff: {args.cutoff} Hz must be below a quarter of the sample rate")
        check_excitation(rec, args.torque_limit, args.encoder_resolution)
        recs.append(rec)
    ident = fit(recs, prior, args.cutoff, args.validate, args.window, args.force, args.period)
    # a VAF that is not a number: the plant's simulation of every held-out window diverged
    poor = [
        f"joint {i + 1}: {v:.1f} %" if math.isfinite(v) else f"joint {i + 1}: its simulation diverges"
        for i, v in enumerate(ident.vaf)
        if not v >= MIN_VAF
    ]
    if poor and args.validate > 0:
        if not args.force:
            raise IdentifyError(
                f"{', '.join(ident.bags)}: the identified plant does not reproduce the held-out data (VAF "
                f"{', '.join(poor)}; at least {MIN_VAF:g} % is needed); no plant file written. {EXCITE_MORE}; "
                "or --force to write it anyway"
            )
        ident.notes.append(f"held-out VAF below {MIN_VAF:g} % ({', '.join(poor)}): written with --force")
    settings = f"cutoff {args.cutoff:g} Hz, angle from {args.angle}, last {args.validate:g} of each bag held out"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(plant_yaml(ident, settings))
    PlantParams.from_yaml(out)  # what was written loads
    print(render(ident, args.format))
    if args.plot:
        for p in plot(ident, recs, Path(args.plot), args.cutoff):
            print(f"wrote {p}", file=sys.stderr)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """The `cdam-identify` entry point: a refused input ends in one line and exit code 2."""
    return run_main("cdam-identify", run_cli, argv, (UsageError, IdentifyError, ConfigError))


if __name__ == "__main__":
    sys.exit(main())
