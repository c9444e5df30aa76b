"""What a run must show to be identified, and the fit's settings."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
FORMATS = ("text", "markdown", "json")
ANGLES = ("joint", "motor")
MIN_SECONDS = 10.0
IDLE_END = 1.0  # s: a bag whose torque is zero for longer than this at its end is cut there
NOT_IDENTIFIABLE_RSE = 0.5
SPLIT_CORRELATION = 0.9
TAUT_SHARE = 0.2
# fit 2 on the samples above these shares of the 99th-percentile tension (`cable_ladder`)
CABLE_LADDER = (0.2, 0.3, 0.4)
CABLE_CUTOFF = 100.0  # Hz, fit 2's low-pass (at most 0.2/dt): the rotor's bandwidth
# The cable damping is fitted where the run drives the cable mode: at least MODE_TORQUE RMS of
# the joint's torque within ×/÷ MODE_BAND of its frequency, all of it below CABLE_CUTOFF.
MODE_BAND = 1.5
MODE_TORQUE = 1e-3  # N m: 5 mA at the ESC, five current steps
# The cable damping from the free decays of controller_node's kicks (`identify.decay`): a kick
# is a one-period pulse standing this far out of its neighbours' line, each window spans this
# many periods of the mode (and at least DECAY_MIN_WINDOW), with the rotor slewing faster than
# DECAY_MIN_VELOCITY one way and the cable taut all through it, else up to where either ends if
# DECAY_MIN_CYCLES periods are left; at least DECAY_WINDOWS windows are needed. Taut: beyond
# the band by DECAY_TAUT_SHARE of the 99th-percentile stretch all through (a ring is linear
# wherever the cable stays out of its band; the margin takes fit 2's error in the offset and the
# band). On the 12 drawn rigs fit 2's TAUT_SHARE (0.2) left rig 11's loose joint-2 cable 6
# windows, this 14.
KICK_DETECT = 0.08  # N m
# The cable damping's model error: a share of its value that its 95 % interval takes beyond the
# noise its standard error holds (fit 2's and the decays' alike). Both read 5-25 % off on the
# drawn MuJoCo rigs with standard errors of 1-10 %: a bias of what neither model holds (the
# rotor's friction, the loop's timing), not noise. With this share the intervals covered the
# error on 22 and 23 of the 23 joints at the two loop timings (21 and 14 without), and on 80 of
# the 82 identified on the three samples drawn after; docs/identification.md.
CABLE_DAMPING_MODEL_ERROR = 0.1
DECAY_CYCLES = 5.0
DECAY_MIN_CYCLES = 3.0
DECAY_MIN_WINDOW = 0.04  # s
DECAY_MIN_VELOCITY = 0.25  # rad/s, joint side
DECAY_WINDOWS = 10
DECAY_TAUT_SHARE = 0.1
RUNG_MINORITY = 0.05
STAIRCASE_HOLDS = 0.05  # a quantised reading repeats a value on at least this share of its samples (`dequantized`)
CABLE_HOLD = 0.005  # s either side: a sample is taut when all of this window is (`cable_columns`)
LADDER_SPREAD = 1.2  # a note when the rungs' compliances differ by more than this factor
# Acceptance: the inertial torque of the run against the fit's residual (per joint), and the
# held-out VAF. Measured on model.py plants in closed loop: one slow sine of 0.05 rad passes a
# VAF test (gravity dominates, 99 %) at 4.3x / 0.8x with M_bar 26 % / 12 % off; of 0.3 rad,
# 7.3x / 3.1x and 4 % off; the identify scenario's multisine 84x / 47x and 0.1-0.4 % off; a
# motor-angle-only fit of it (the cable deflection unmodelled) 8.5x on joint 2 and within 10 %.
MIN_INERTIAL_EXCITATION = 5.0
STICK_VELOCITY = 0.05  # rad/s, motor side: slower, a rotor may be held by its dry friction
STICK_WINDOW = 0.01  # s: a phase this close to a held rotor's is left out of fit 1
MIN_MOVING_SHARE = 0.7
REPEAT_SHARE = 0.05
MAX_PERIOD_JUMP = 0.1  # of the averaged response's range, between its end and its start
MIN_VAF = 90.0
# A periodic disturbance in fit 1 (with_disturbance): a line that explains this share of a
# joint's residual, at most this many per joint.
DISTURBANCE_SHARE = 0.2
MAX_DISTURBANCES = 2
JACKKNIFE_BLOCKS = 5  # stretches of the period, each left out once (`jackknife`)
LINE_GUARD = 0.03  # of the line spacing 1/period, in a period average
# A line of the period the excitation drives (`excited_lines`): one with this share of the power
# of its strongest line, in the averaged reference (closed loop) or torque (open loop).
EXCITED_LINE = 1e-4
MIN_WINDOW = 0.05
EXCITE_MORE = (
    "excite more: a larger amplitude or a band up to 2 Hz (the bring-up excitation, or "
    "`cdam-sim --scenario identify`), the prior's measured link lengths (--prior), the payload carried "
    "during the run in the prior, and no disturbance dominating the band"
)
