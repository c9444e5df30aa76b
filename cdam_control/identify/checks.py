"""The identified plant checked on the held-out end of each bag, and the excitation checked before."""

from __future__ import annotations

import math

import numpy as np

from cdam_control.identify.recording import IdentifyError, Recording
from cdam_control.identify.report import Disturbance
from cdam_control.identify.signals import filtered
from cdam_control.identify.thresholds import FloatArray
from cdam_control.model import Plant, PlantParams

# --- validation ------------------------------------------------------------------------------


def validation(
    params: PlantParams,
    recs: list[Recording],
    share: float | list[float],
    window: float,
    cutoff: float,
    offsets: list[tuple[float, float]],
    disturbances: list[Disturbance] | None = None,
) -> tuple[tuple[float, float], tuple[float, float], list[tuple[FloatArray, FloatArray, FloatArray]]]:
    """Simulate `params` from the measured state every `window` s of each bag's held-out end
    (`share` of it, one for all or one per bag) with the recorded torques and the `disturbances`
    fit 1 found (continued into the held-out time); VAF [%] and NRMSE [% of the range] per
    joint of the angle y."""
    ys, yhats, traces = [], [], []
    shares = share if isinstance(share, list) else [share] * len(recs)
    for bag, (rec, off, share) in enumerate(zip(recs, offsets, shares, strict=True)):
        n = len(rec.q)
        start = round(n * (1.0 - share))
        tau_ext = np.zeros((n, 2))
        for dist in disturbances or []:
            if bag in dist.phasors:
                w = 2.0 * math.pi * dist.frequency
                tau_ext[:, dist.joint] += np.imag(dist.phasors[bag] * np.exp(1j * w * np.arange(n) * rec.dt))
        fl = filtered(rec, cutoff, slice(0, n))
        plant = Plant(params)
        n_sub = plant.substeps(rec.dt)
        per = max(2, round(window / rec.dt))
        u_sim = rec.u if rec.u_held is None else rec.u_held
        y_all, yh_all = [], []
        for k0 in range(start, n - 1, per):
            k1 = min(k0 + per, n)
            q0 = fl.q[k0]
            if fl.th is not None and fl.dth is not None:
                th0 = [fl.th[k0, 0] - off[0], fl.th[k0, 1] - off[1]]
                dth0 = list(fl.dth[k0])
            else:
                plant.reset(q0, fl.dq[k0], rec.u[k0])
                th0, dth0 = plant.x[4:6], plant.x[6:8]
            plant.x = [float(q0[0]), float(q0[1]), float(fl.dq[k0, 0]), float(fl.dq[k0, 1]), *th0, *dth0]
            sim = np.empty((k1 - k0, 2))
            for k in range(k0, k1):
                sim[k - k0] = plant.x[0:2] if rec.theta is not None else plant.x[4:6]
                plant.step(u_sim[k], tau_ext[k], rec.dt, n_sub)
                if not all(math.isfinite(v) for v in plant.x):
                    sim[k - k0 :] = np.nan
                    break
            y_all.append(rec.q[k0:k1])
            yh_all.append(sim)
        y, yh = np.vstack(y_all), np.vstack(yh_all)
        ys.append(y)
        yhats.append(yh)
        traces.append((np.arange(start, start + len(y)) * rec.dt, y, yh))
    y, yh = np.vstack(ys), np.vstack(yhats)
    err = y - yh
    vaf = tuple(float(100.0 * (1.0 - np.nanvar(err[:, j]) / np.var(y[:, j]))) for j in range(2))
    span = np.ptp(y, axis=0)
    nrmse = tuple(float(100.0 * np.sqrt(np.nanmean(err[:, j] ** 2)) / span[j]) for j in range(2))
    return vaf, nrmse, traces  # type: ignore[return-value]


# --- checks on the data ----------------------------------------------------------------------


def check_excitation(rec: Recording, torque_limit: float, resolution: float) -> None:
    """Refuse (IdentifyError) a run that cannot be fitted: joints that moved less than 20 encoder
    steps of `resolution` [rad], or a torque at `torque_limit` most of the time."""
    span = np.ptp(rec.q, axis=0)
    if np.any(span < 20 * resolution):
        raise IdentifyError(
            f"{rec.path}: no excitation: the joints move {np.degrees(span).round(3).tolist()} deg "
            f"(at least 20 encoder steps, {math.degrees(20 * resolution):.2f} deg, are needed)"
        )
    saturated = np.mean(np.abs(rec.u) >= torque_limit * 0.999, axis=0)
    if np.any(saturated > 0.5):
        raise IdentifyError(
            f"{rec.path}: the torque is at the limit {torque_limit:g} N m most of the time "
            f"({(100 * saturated).round(0).tolist()} % of samples); the fit needs the torque the rig produced"
        )
