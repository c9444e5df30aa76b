"""Compiled closed loop: plant (eqs 1–2) + rig effects + LESO + each controller, in one numba
kernel that releases the GIL, and a batch API that runs many of them on every core.

This is a fast path, not a second definition. The reference stays the scalar Python code —
`model.Plant`, `observers.Leso`, `fractional.FractionalBank`, `controllers.*` and the rig effects
of `sim.py` — and every constant the kernel uses (inertia terms, LESO gains, fractional weights
and exponential nodes, filter coefficients) is read off those reference objects by `pack()`, so
the two cannot drift in their numbers. The arithmetic is written in the same order as the
reference; `test/test_fast.py` checks that the same inputs give the same torques to ≤ 1e-9 N·m
over whole runs for every controller and scenario.

Why numba and threads rather than numpy over a batch: a run is a long chain of 1 kHz steps with
branches (cable slack, adaptive-gain band, saturation), two joints wide; a batch axis in numpy
would pay the per-call overhead at every one of ~30 operations per step, while the compiled
kernel costs about as much as its arithmetic (bench/bench_fast.py measures both). The kernel is
`nogil`, so a thread pool runs one run per core.

Kernel layout (float64 arrays unless noted):
    P  plant: a, b, d, g1, g2, ks1, ks2, kd1, kd2, slack1, slack2, j1, j2, dm1, dm2, fc1, fc2, vc
    R  rig:   h, encoder resolution, current resolution, torque limit 1, 2, torque constant,
              current limit
    C  controller constants, laid out per kind by `pack()` (see the `_C_*` offsets)
    W, G, DEC  fractional window weights (4, 2, L), tail weights (4, 2, J), node decays (J,)
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cdam_control.config import ConfigError
from cdam_control.controllers import SIGNALS, Controller, Fntsmc, Ladrc, Proposed, make_controller
from cdam_control.fractional import gl_push
from cdam_control.model import Plant, PlantParams, plant_step
from cdam_control.rig import motor_torque, quantise
from cdam_control.runs import Run, Setup, prepare
from cdam_control.scenarios import Scenario
from cdam_driver.c610 import CURRENT_LIMIT, TORQUE_CONSTANT

FloatArray = NDArray[np.float64]

KINDS: dict[type[Controller], int] = {Proposed: 0, Ladrc: 1, Fntsmc: 2}
# Offsets into C. LESO block (proposed, ladrc): m̄, b₀ = 1/m̄, L_c columns, two joints each.
_C_M, _C_B0, _C_L1, _C_L2, _C_L3 = 0, 2, 4, 6, 8
# proposed, after the LESO block
_C_A1, _C_A2, _C_C1, _C_C2, _C_EMIN, _C_EMAX, _C_TH1, _C_TH2, _C_TH3, _C_DELTA, _C_EINIT = range(10, 32, 2)
# ladrc, after the LESO block
_C_KP, _C_KD = 10, 12
# fntsmc (no LESO)
_F_ALPHA, _F_BETA, _F_K1, _F_K2, _F_OMEGA, _F_M, _F_LP = 0, 2, 4, 6, 8, 10, 12

STATUS = ("ok", "diverged")
N_METRICS = 8  # Σe² (2), max|e| (2), saturated ticks (2), Σ|Δu| (2)


# --- the kernel ------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _sig(x: float, p: float) -> float:
    return math.copysign(abs(x) ** p, x)


@njit(cache=True, nogil=True)
def _leso_update(C: FloatArray, S: FloatArray, y0: float, y1: float, h: float) -> None:
    """`observers.Leso.update` with the held torque S[6:8]. S = [q̂ (2), q̂̇ (2), x̂₃ (2), u (2), …]."""
    for i in range(2):
        y = y0 if i == 0 else y1
        acc = S[4 + i] + C[_C_B0 + i] * S[6 + i]
        dq_pred = S[2 + i] + h * acc
        q_pred = S[i] + h * (S[2 + i] + 0.5 * h * acc)
        innov = y - q_pred
        S[i] = q_pred + C[_C_L1 + i] * innov
        S[2 + i] = dq_pred + C[_C_L2 + i] * innov
        S[4 + i] += C[_C_L3 + i] * innov


@njit(cache=True, nogil=True)
def _saturate(S: FloatArray, u0: float, u1: float, R: FloatArray) -> bool:
    """`Controller._saturate`: NaN → 0, clip to the limits; the result is held in S[6:8].
    Returns whether a NaN came in (the controller's `faulted`)."""
    faulted = u0 != u0 or u1 != u1
    if u0 != u0:
        u0 = 0.0
    if u1 != u1:
        u1 = 0.0
    S[6] = min(max(u0, -R[3]), R[3])
    S[7] = min(max(u1, -R[4]), R[4])
    return faulted


@njit(cache=True, nogil=True)
def _reset(kind: int, C: FloatArray, S: FloatArray, buf: FloatArray, yt: FloatArray, y0: float, y1: float) -> None:
    """`Controller.reset(measured)`: estimates from the measured position, the rest zero (and the
    fractional memory empty); the proposed controller's η̂₁ at its initial value."""
    S[:] = 0.0
    S[0] = y0
    S[1] = y1
    S[12] = y0
    S[13] = y1
    if kind == 0:
        S[8] = C[_C_EINIT]
        S[9] = C[_C_EINIT + 1]
    buf[:, :] = 0.0
    yt[:, :] = 0.0


@njit(cache=True, nogil=True)
def closed_loop(
    kind: int,
    P: FloatArray,
    n_sub: int,
    R: FloatArray,
    delay: int,
    C: FloatArray,
    W: FloatArray,
    G: FloatArray,
    DEC: FloatArray,
    x0: FloatArray,
    qr: FloatArray,
    dqr: FloatArray,
    ddqr: FloatArray,
    tau: FloatArray,
    metrics: FloatArray,
    rec_q: FloatArray,
    rec_y: FloatArray,
    rec_u: FloatArray,
    rec_ua: FloatArray,
    rec_sig: FloatArray,
) -> tuple[int, int]:
    """One closed-loop run, `sim.simulate` step for step. Returns (ticks done, status index).

    `metrics` (N_METRICS,) receives Σe², max|e|, saturated ticks and Σ|Δu| per joint (e = q_r − y,
    radians). The rec_* arrays record every tick when they have n rows, nothing when they have 0.
    """
    n = qr.shape[0]
    rec = rec_q.shape[0] == n
    h = R[0]
    enc = R[1]
    nan = math.nan
    x = x0.copy()
    # controller state: q̂, q̂̇, x̂₃, u_prev, η̂₁, ∫sgn s, q_prev, filtered q̇ (two joints each)
    S = np.zeros(16)
    L = W.shape[2]
    buf = np.zeros((4, 2 * L))
    yt = np.zeros((4, DEC.shape[0]))
    fi = 0
    f = np.empty(4)
    d = np.empty((4, 2))
    ring = np.zeros((max(delay, 1), 2))
    rp = 0
    for m in range(N_METRICS):
        metrics[m] = 0.0
    # reset(measure(x)) at the first tick, and after a NaN torque at the next one (the supervisor's
    # rule: zero torque on that tick, then a fresh start from the measured state)
    restart = True
    u_last0 = 0.0
    u_last1 = 0.0
    sig = np.full(18, nan)
    for k in range(n):
        y0 = quantise(x[0], enc)
        y1 = quantise(x[1], enc)
        if restart:
            _reset(kind, C, S, buf, yt, y0, y1)
            fi = 0
            restart = False
        if kind == 2:  # FNTSMC, `controllers.fntsmc.Fntsmc.step`
            for i in range(2):
                y = y0 if i == 0 else y1
                S[14 + i] += C[_F_LP] * ((y - S[12 + i]) / h - S[14 + i])
                a = C[_F_ALPHA + i]
                b = C[_F_BETA + i]
                k1 = C[_F_K1 + i]
                k2 = C[_F_K2 + i]
                ei = qr[k, i] - y
                dei = dqr[k, i] - S[14 + i]
                si = ei + k1 * _sig(ei, a) + k2 * _sig(dei, b)
                eq = _sig(dei, 2.0 - b) * (1.0 + k1 * a * abs(ei) ** (a - 1.0)) / (k2 * b)
                sgn = (si > 0.0) - (si < 0.0)
                sig[i] = ei
                sig[2 + i] = dei
                sig[4 + i] = y
                sig[6 + i] = S[14 + i]
                sig[10 + i] = si
                f[i] = C[_F_M + i] * (ddqr[k, i] + eq + C[_F_OMEGA + i] * sgn)
            S[12] = y0
            S[13] = y1
            faulted = _saturate(S, f[0], f[1], R)
        else:
            _leso_update(C, S, y0, y1, h)
            e0 = qr[k, 0] - S[0]
            e1 = qr[k, 1] - S[1]
            de0 = dqr[k, 0] - S[2]
            de1 = dqr[k, 1] - S[3]
            nh0 = -C[_C_M] * S[4]
            nh1 = -C[_C_M + 1] * S[5]
            sig[0], sig[1], sig[2], sig[3] = e0, e1, de0, de1
            sig[4], sig[5], sig[6], sig[7], sig[8], sig[9] = S[0], S[1], S[2], S[3], nh0, nh1
            if kind == 1:  # LADRC, `controllers.ladrc.Ladrc.step`
                v0 = C[_C_M] * (C[_C_KP] * e0 + C[_C_KD] * de0 + ddqr[k, 0] - S[4])
                v1 = C[_C_M + 1] * (C[_C_KP + 1] * e1 + C[_C_KD + 1] * de1 + ddqr[k, 1] - S[5])
                faulted = _saturate(S, v0, v1, R)
            else:  # proposed, `controllers.proposed.Proposed.step`
                f[0] = _sig(e0, C[_C_C1])
                f[1] = _sig(e1, C[_C_C1 + 1])
                f[2] = _sig(e0, C[_C_C2])
                f[3] = _sig(e1, C[_C_C2 + 1])
                fi = gl_push(W, G, DEC, buf, yt, fi, f, d)
                v0 = 0.0
                v1 = 0.0
                for i in range(2):
                    a1 = C[_C_A1 + i]
                    a2 = C[_C_A2 + i]
                    si = (de0 if i == 0 else de1) + a1 * d[i, 0] + a2 * d[2 + i, 0]
                    eta = S[8 + i]
                    # eq 16 as a rate: `proposed.eta_rate`
                    if eta >= C[_C_EMAX + i]:
                        rate = -C[_C_TH1 + i]
                    elif eta > C[_C_EMIN + i] and abs(si) < C[_C_DELTA + i]:
                        rate = -C[_C_TH2 + i]
                    else:
                        rate = C[_C_TH1 + i]
                    eta = max(eta + h * rate, 0.0)
                    S[8 + i] = eta
                    eta2 = C[_C_TH3 + i] * eta
                    sgn = (si > 0.0) - (si < 0.0)
                    S[10 + i] += h * sgn
                    phi = ddqr[k, i] + a1 * d[i, 1] + a2 * d[2 + i, 1] + eta * math.copysign(math.sqrt(abs(si)), si)
                    phi += eta2 * S[10 + i]
                    sig[10 + i] = si
                    sig[12 + i] = eta
                    sig[14 + i] = eta2
                    if i == 0:
                        v0 = C[_C_M] * phi + nh0
                    else:
                        v1 = C[_C_M + 1] * phi + nh1
                faulted = _saturate(S, v0, v1, R)
        u0 = S[6]
        u1 = S[7]
        sig[16] = u0
        sig[17] = u1
        if faulted:  # `Supervisor._law`: zero torque, and a restart at the next tick
            u0 = 0.0
            u1 = 0.0
            restart = True
        # rig: commands in flight, then the ESC
        if delay > 0:
            w0 = ring[rp, 0]
            w1 = ring[rp, 1]
            ring[rp, 0] = u0
            ring[rp, 1] = u1
            rp = (rp + 1) % delay
        else:
            w0 = u0
            w1 = u1
        ua0 = motor_torque(w0, R[2], R[6], R[5])
        ua1 = motor_torque(w1, R[2], R[6], R[5])
        if rec:
            for i in range(8):
                rec_q[k, i] = x[i]
            rec_y[k, 0] = y0
            rec_y[k, 1] = y1
            rec_u[k, 0] = u0
            rec_u[k, 1] = u1
            rec_ua[k, 0] = ua0
            rec_ua[k, 1] = ua1
            for j in range(18):
                rec_sig[k, j] = sig[j]
        ea = qr[k, 0] - y0
        eb = qr[k, 1] - y1
        metrics[0] += ea * ea
        metrics[1] += eb * eb
        metrics[2] = max(metrics[2], abs(ea))
        metrics[3] = max(metrics[3], abs(eb))
        if R[3] <= abs(u0) + 1e-12:
            metrics[4] += 1.0
        if R[4] <= abs(u1) + 1e-12:
            metrics[5] += 1.0
        if k > 0:
            metrics[6] += abs(u0 - u_last0)
            metrics[7] += abs(u1 - u_last1)
        u_last0 = u0
        u_last1 = u1
        plant_step(P, x, ua0, ua1, tau[k, 0], tau[k, 1], h, n_sub)
        for i in range(8):
            if not math.isfinite(x[i]):
                return k + 1, 1
    return n, 0


# --- packing the reference objects -----------------------------------------------------------


@dataclass(frozen=True)
class Packed:
    """Everything one run hands to the kernel, taken from the reference objects."""

    kind: int
    P: FloatArray
    n_sub: int
    R: FloatArray
    delay: int
    C: FloatArray
    W: FloatArray
    G: FloatArray
    DEC: FloatArray
    x0: FloatArray


_NO_FRACTIONAL = (np.zeros((4, 2, 1)), np.zeros((4, 2, 1)), np.zeros(1))


def pack(scenario: Scenario, controller: Controller, plant: Plant, x0: Sequence[float]) -> Packed:
    """The kernel's arrays for `controller` on `plant` under `scenario`'s rig effects."""
    P = plant.constants
    lim = controller.torque_limit
    resolutions = [scenario.encoder_resolution, scenario.current_resolution]
    R = np.array([controller.h, *resolutions, lim[0], lim[1], TORQUE_CONSTANT, CURRENT_LIMIT])
    W, G, DEC = _NO_FRACTIONAL
    if isinstance(controller, Fntsmc):
        p = controller.params
        C = np.array([*p.alpha, *p.beta, *p.k1, *p.k2, *p.omega, *p.m_bar, controller.velocity_filter])
    else:
        leso = controller.leso  # type: ignore[attr-defined]
        c = [*leso.m_bar, *leso.b0, *(g for col in leso.gains for g in col)]
        if isinstance(controller, Ladrc):
            c += [g for col in controller.gains for g in col]
        else:
            assert isinstance(controller, Proposed)
            p = controller.params
            c += [*p.a1, *p.a2, *p.c1, *p.c2, *p.eta_min, *p.eta_max, *p.theta1, *p.theta2, *p.theta3]
            c += [*p.delta, *p.eta_init]
            bank = controller.fractional
            W, G, DEC = bank.weights
        C = np.array(c, dtype=float)
    return Packed(
        KINDS[type(controller)],
        P,
        plant.substeps(controller.h),
        R,
        scenario.delay_samples,
        C,
        np.ascontiguousarray(W),
        np.ascontiguousarray(G),
        np.ascontiguousarray(DEC),
        np.asarray(x0, dtype=float),
    )


def run_packed(
    pk: Packed, qr: FloatArray, dqr: FloatArray, ddqr: FloatArray, tau: FloatArray, record: bool
) -> tuple[int, int, FloatArray, tuple[FloatArray, ...]]:
    n = qr.shape[0] if record else 0
    recs = (np.zeros((n, 8)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2 * len(SIGNALS))))
    metrics = np.zeros(N_METRICS)
    done, status = closed_loop(
        pk.kind, pk.P, pk.n_sub, pk.R, pk.delay, pk.C, pk.W, pk.G, pk.DEC, pk.x0, qr, dqr, ddqr, tau, metrics, *recs
    )
    return done, status, metrics, recs


# --- one run with its trace (cdam-sim) -------------------------------------------------------


def _compiled(setup: Setup) -> Plant:
    """The model.py plant of a setup: the kernel integrates model.plant_step, nothing else."""
    if not isinstance(setup.plant, Plant):
        raise TypeError(f"the compiled loop runs model.py's plant, not {type(setup.plant).__name__} (use sim.simulate)")
    return setup.plant


def simulate(
    scenario: Scenario,
    controller: Controller,
    duration: float,
    seed: int = 0,
    plant_params: PlantParams | None = None,
) -> Run:
    """`sim.simulate` on the compiled kernel: the same `Run`, every tick recorded."""
    setup = prepare(scenario, duration, seed, plant_params)
    pk = pack(scenario, controller, _compiled(setup), setup.plant.x)
    start = time.perf_counter()
    done, status, _metrics, (x, y, u, ua, sig) = run_packed(
        pk, setup.q_r, setup.dq_r, setup.ddq_r, setup.tau, record=True
    )
    wall = time.perf_counter() - start
    if status != 0:  # keep what was simulated; the rest of the trace is the state that blew up
        x, y, u, ua, sig = (a[:done] for a in (x, y, u, ua, sig))
    n = len(x)
    return Run(
        scenario.name,
        controller.name,
        setup.t[:n],
        x[:, :2],
        y,
        setup.q_r[:n],
        setup.dq_r[:n],
        setup.ddq_r[:n],
        u,
        ua,
        sig.reshape(n, len(SIGNALS), 2),
        x[:, 4:],
        wall,
    )


# --- batches ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """One closed-loop run: a controller with its parameters on a plant under a scenario."""

    controller: str
    params: Any  # the controller's parameter dataclass, or a mapping of its parameters
    scenario: Scenario
    plant: PlantParams
    seed: int = 0
    duration: float = 20.0
    torque_limit: tuple[float, float] = (1.8, 1.8)


@dataclass(frozen=True)
class RunResult:
    """Figures of one run. `status`: ok | diverged (non-finite plant state) | failed (refused
    before it ran: `reason` names the parameter and the rule). Figures are NaN unless ok."""

    status: str
    reason: str
    rmse_deg: tuple[float, float]
    mae_deg: tuple[float, float]
    saturation_share: tuple[float, float]
    torque_tv: tuple[float, float]  # Σ|Δu| per second [N·m/s]
    ticks: int

    @property
    def ok(self) -> bool:
        return self.status == "ok"


_NAN2 = (math.nan, math.nan)


def _failed(reason: str) -> RunResult:
    return RunResult("failed", reason, _NAN2, _NAN2, _NAN2, _NAN2, 0)


def _figures(metrics: FloatArray, n: int, h: float) -> dict[str, tuple[float, float]]:
    deg = 180.0 / math.pi
    pair = lambda a, b: (float(a), float(b))  # noqa: E731
    return {
        "rmse_deg": pair(deg * math.sqrt(metrics[0] / n), deg * math.sqrt(metrics[1] / n)),
        "mae_deg": pair(deg * metrics[2], deg * metrics[3]),
        "saturation_share": pair(metrics[4] / n, metrics[5] / n),
        "torque_tv": pair(metrics[6] / (h * max(n - 1, 1)), metrics[7] / (h * max(n - 1, 1))),
    }


class _Inputs:
    """References and disturbances, built once per (scenario, duration, seed) and shared."""

    def __init__(self) -> None:
        self._cache: dict[tuple[Any, ...], Setup] = {}

    def get(self, job: Job) -> Setup:
        key = (job.scenario, job.duration, job.seed, job.plant)
        if key not in self._cache:
            self._cache[key] = prepare(job.scenario, job.duration, job.seed, job.plant)
        return self._cache[key]


def _run_job(job: Job, inputs: _Inputs) -> RunResult:
    try:
        ctrl = make_controller(job.controller, job.params, job.scenario.h, job.torque_limit)
        setup = inputs.get(job)
    except (ConfigError, ValueError, TypeError) as exc:
        return _failed(str(exc))
    pk = pack(job.scenario, ctrl, _compiled(setup), setup.plant.x)
    done, status, metrics, _ = run_packed(pk, setup.q_r, setup.dq_r, setup.ddq_r, setup.tau, record=False)
    if status != 0:
        return RunResult(
            STATUS[status],
            f"plant state non-finite at t = {done * job.scenario.h:.3f} s",
            _NAN2,
            _NAN2,
            _NAN2,
            _NAN2,
            done,
        )
    return RunResult("ok", "", ticks=done, **_figures(metrics, done, job.scenario.h))


def workers_default() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def run_jobs(
    jobs: Iterable[Job],
    workers: int | None = None,
    progress: bool | None = None,
    on_result: Callable[[int, RunResult], None] | None = None,
) -> list[RunResult]:
    """Run every job, one per core at a time (the kernel releases the GIL). A job that cannot run
    (bad parameters) or whose plant blows up is reported as such; the others finish.

    `progress`: a tqdm bar (default: when stderr is a terminal).
    """
    from tqdm.auto import tqdm

    jobs = list(jobs)
    inputs = _Inputs()
    # References and disturbances first, in this thread: numpy's RNG and the reference's
    # Python set-up hold the GIL, the kernels need not wait for them.
    for j in jobs:
        try:
            inputs.get(j)
        except (ConfigError, ValueError, TypeError):
            pass  # reported by _run_job
    results: list[RunResult | None] = [None] * len(jobs)
    n_workers = workers or workers_default()
    with (
        ThreadPoolExecutor(max_workers=n_workers) as pool,
        tqdm(total=len(jobs), unit="run", disable=progress is False if progress is not None else None) as bar,
    ):
        futures = {pool.submit(_run_job, j, inputs): i for i, j in enumerate(jobs)}
        for fut in as_completed(futures):
            i = futures[fut]
            results[i] = fut.result()
            if on_result is not None:
                on_result(i, results[i])  # type: ignore[arg-type]
            bar.update(1)
    return [r for r in results if r is not None]


@dataclass(frozen=True)
class Batch:
    """Figures of a product of runs, indexed [parameter set, plant, scenario, seed, joint]."""

    controller: str
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    status: NDArray[np.str_]  # [n, m, s, k]
    reason: NDArray[np.str_]
    rmse_deg: FloatArray  # [n, m, s, k, 2]
    mae_deg: FloatArray
    saturation_share: FloatArray
    torque_tv: FloatArray


def batch(
    controller: str,
    param_sets: Sequence[Any],
    plants: Sequence[PlantParams],
    scenarios: Sequence[Scenario],
    seeds: Sequence[int] = (0,),
    duration: float = 20.0,
    torque_limit: tuple[float, float] = (1.8, 1.8),
    workers: int | None = None,
    progress: bool | None = None,
) -> Batch:
    """N parameter sets × M plant variants × S scenarios × K seeds of one controller."""
    shape = (len(param_sets), len(plants), len(scenarios), len(seeds))
    jobs = [
        Job(controller, p, sc, pl, seed, duration, torque_limit)
        for p in param_sets
        for pl in plants
        for sc in scenarios
        for seed in seeds
    ]
    res = run_jobs(jobs, workers=workers, progress=progress)

    def field(name: str) -> FloatArray:
        return np.array([getattr(r, name) for r in res], dtype=float).reshape(*shape, 2)

    return Batch(
        controller,
        tuple(s.name for s in scenarios),
        tuple(seeds),
        np.array([r.status for r in res]).reshape(shape),
        np.array([r.reason for r in res]).reshape(shape),
        field("rmse_deg"),
        field("mae_deg"),
        field("saturation_share"),
        field("torque_tv"),
    )
