"""First-order filters on a sampled signal, shared by the laws (the composite's motor velocity)
and the excitation (its levelled torque): the step of a low-pass and a filtered difference."""

from __future__ import annotations

import math

from numba import njit


def lowpass_coefficient(cutoff_hz: float, dt: float) -> float:
    """λ = 1 − e^(−2π f_c dt): the step of a first-order low-pass of cut-off f_c sampled every dt."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


@njit(cache=True, nogil=True, inline="always")
def filtered_rate(rate: float, x: float, x_prev: float, lam: float, dt: float) -> float:
    """One step of a filtered difference: the rate estimate moved by λ towards (x − x_prev)/dt."""
    return rate + lam * ((x - x_prev) / dt - rate)
