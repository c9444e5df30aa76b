"""`cdam-identify`: the plant of model.py from a recorded run. What it fits and how: the command
line's module, `cdam_control.identify.cli`, and docs/identification.md.

One module a job: `thresholds` (what a run must show, and the fit's settings), `recording`
(reading the bags), `signals` (filters and period averaging), `columns` (the regressor
columns), `cable` (fit 2's compliance ladder), `disturbance` (periodic disturbance lines),
`fitting` (the fits run and assembled, and their jackknife), `checks` (the held-out validation
and the excitation's check), `report` (the result as text, json and a plant file), `plots` and
`cli`.
"""

from __future__ import annotations

from cdam_control.identify.cable import band_rms, cable_columns, cable_ladder
from cdam_control.identify.checks import check_excitation, validation
from cdam_control.identify.cli import build_parser, main, run_cli
from cdam_control.identify.columns import (
    RIGID_NAMES,
    absolute,
    decimation,
    dropped,
    fit_columns,
    in_block,
    raw_keep,
    residual,
    rotor_moving,
)
from cdam_control.identify.disturbance import with_disturbance
from cdam_control.identify.fitting import fit, jackknife, physical_values
from cdam_control.identify.plots import plot
from cdam_control.identify.recording import (
    MAX_REFERENCE_LAG,
    REFERENCE_MATCH_MARGIN,
    IdentifyError,
    Recording,
    load_recording,
)
from cdam_control.identify.report import Disturbance, Estimate, Identified, as_json, plant_yaml, render
from cdam_control.identify.signals import Averaged, Filtered, NotPeriodicError, filtered, lowpass, lstsq, period_average
from cdam_control.identify.thresholds import (
    ANGLES,
    CABLE_CUTOFF,
    CABLE_HOLD,
    CABLE_LADDER,
    DISTURBANCE_SHARE,
    EXCITE_MORE,
    FORMATS,
    JACKKNIFE_BLOCKS,
    LADDER_SPREAD,
    LINE_GUARD,
    MAX_DISTURBANCES,
    MAX_PERIOD_JUMP,
    MIN_INERTIAL_EXCITATION,
    MIN_MOVING_SHARE,
    MIN_SECONDS,
    MIN_VAF,
    MIN_WINDOW,
    MODE_BAND,
    MODE_TORQUE,
    NOT_IDENTIFIABLE_RSE,
    REPEAT_SHARE,
    RUNG_MINORITY,
    SPLIT_CORRELATION,
    STICK_VELOCITY,
    STICK_WINDOW,
    TAUT_SHARE,
    FloatArray,
)

__all__ = [
    "ANGLES",
    "CABLE_CUTOFF",
    "CABLE_HOLD",
    "CABLE_LADDER",
    "DISTURBANCE_SHARE",
    "EXCITE_MORE",
    "FORMATS",
    "JACKKNIFE_BLOCKS",
    "LADDER_SPREAD",
    "LINE_GUARD",
    "MAX_DISTURBANCES",
    "MAX_PERIOD_JUMP",
    "MAX_REFERENCE_LAG",
    "MIN_INERTIAL_EXCITATION",
    "MIN_MOVING_SHARE",
    "MIN_SECONDS",
    "MIN_VAF",
    "MIN_WINDOW",
    "MODE_BAND",
    "MODE_TORQUE",
    "NOT_IDENTIFIABLE_RSE",
    "REFERENCE_MATCH_MARGIN",
    "REPEAT_SHARE",
    "RIGID_NAMES",
    "RUNG_MINORITY",
    "SPLIT_CORRELATION",
    "STICK_VELOCITY",
    "STICK_WINDOW",
    "TAUT_SHARE",
    "Averaged",
    "Disturbance",
    "Estimate",
    "Filtered",
    "FloatArray",
    "Identified",
    "IdentifyError",
    "NotPeriodicError",
    "Recording",
    "absolute",
    "as_json",
    "band_rms",
    "build_parser",
    "cable_columns",
    "cable_ladder",
    "check_excitation",
    "decimation",
    "dropped",
    "filtered",
    "fit",
    "fit_columns",
    "in_block",
    "jackknife",
    "load_recording",
    "lowpass",
    "lstsq",
    "main",
    "period_average",
    "physical_values",
    "plant_yaml",
    "plot",
    "raw_keep",
    "render",
    "residual",
    "rotor_moving",
    "run_cli",
    "validation",
    "with_disturbance",
]
