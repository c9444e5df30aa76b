"""Compiled closed loop: plant (eqs 1–2) + rig effects + LESO + each controller, in one numba
kernel that releases the GIL, and a batch API that runs many of them on every core.

This is a fast path, not a second definition: it composes the functions the scalar loop runs.
Each controller's law and restart (`controllers.*`, compiled with the common signature of
`controllers.base`) are passed in as first-class functions and run on copies of the
controller's own arrays; the plant is `model.plant_step`; the encoders and the ESC are
`rig.quantise` and `rig.motor_torque`. What is left here is the loop, the delay line, the
supervisor's restart rule, recording, metrics and batches. `test/test_kernel.py` checks that the
same inputs give the same torques as `sim.simulate` over whole runs for every controller and
scenario.

Why numba and threads rather than numpy over a batch: a run is a long chain of 1 kHz steps with
branches (cable slack, adaptive-gain band, saturation), two joints wide; a batch axis in numpy
would pay the per-call overhead at every one of ~30 operations per step, while the compiled
kernel costs about as much as its arithmetic (bench/bench_fast.py measures both). The kernel is
`nogil`, so a thread pool runs one run per core. Because the laws come in as function pointers
of one signature, the kernel is compiled once (and cached) for every controller, a registered
one included.

The kernel's arrays (float64), each laid out by a `law_arrays.ArrayLayout`:
    plant      `model.Plant.constants` (`model.PLANT_CONSTANTS`)
    run        RUN_CONSTANTS: h, the torque limits, the ticks holding the start
               (`trajectories.Held`), the guard's constants (`guard.GUARD_CONSTANTS`)
    rig, ring  `rig.rig_constants(scenario.effects)` and its delay line
    consts, state, and w, g, dec, buf, tail   the controller's law arrays (`controllers.base`)
    metrics    METRICS
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit, types
from numpy.typing import NDArray

from cdam_control.config import ConfigError
from cdam_control.controllers import SIGNALS, Controller, make_controller
from cdam_control.controllers.base import (
    ARRAY1D,
    ARRAY2D,
    ARRAY3D,
    FAULTED,
    LAW,
    MEMORY,
    N_SIG,
    Q_R,
    RESET,
    U_SLOT,
    Memory,
)
from cdam_control.guard import GUARD_CONSTANTS, GUARD_STATE, GuardParams, guard_check, trip_kind
from cdam_control.law_arrays import ArrayLayout
from cdam_control.model import Plant, PlantParams, plant_step
from cdam_control.rig import actuate, delay_line, rig_constants, sense
from cdam_control.runs import Run, RunStart, prepare
from cdam_control.scenarios import Scenario
from cdam_control.trajectories import Held

FloatArray = NDArray[np.float64]

STATUS = ("ok", "diverged", "stopped")
RUN_CONSTANTS = ArrayLayout.of(("h", 1), "torque_limit", ("hold_ticks", 1), ("guard", GUARD_CONSTANTS.size))
_H, _LIM, _HOLD, _GUARD = RUN_CONSTANTS.starts
# per joint Σe², max|e|, saturated ticks, Σ|Δu|, max|e| settled in the hold; then the guard's
# trip: its tick + 1 (0: none) and its code
METRICS = ArrayLayout.of(
    "sum_sq_error", "max_error", "saturated", "sum_du", "hold_error", ("trip_tick", 1), ("trip_code", 1)
)  # fmt: skip
_SSE, _MAXE, _SAT, _TV, _HOLDE, _TRIP_TICK, _TRIP_CODE = METRICS.starts
N_METRICS = METRICS.size

_KERNEL = types.UniTuple(types.int64, 2)(
    LAW, RESET, ARRAY1D, types.int64, ARRAY1D, ARRAY1D, ARRAY2D, ARRAY1D, ARRAY1D, MEMORY, ARRAY1D,
    ARRAY3D, ARRAY2D, ARRAY1D, ARRAY2D, ARRAY2D, ARRAY2D, ARRAY2D, ARRAY2D,
)  # fmt: skip


# --- the kernel ------------------------------------------------------------------------------


@njit(_KERNEL, cache=True, nogil=True)
def closed_loop(
    law: Any,
    reset: Any,
    plant: FloatArray,
    n_sub: int,
    run: FloatArray,
    rig: FloatArray,
    ring: FloatArray,
    consts: FloatArray,
    state: FloatArray,
    mem: Memory,
    x0: FloatArray,
    ref: FloatArray,
    tau: FloatArray,
    metrics: FloatArray,
    rec_q: FloatArray,
    rec_y: FloatArray,
    rec_u: FloatArray,
    rec_ua: FloatArray,
    rec_sig: FloatArray,
) -> tuple[int, int]:
    """One closed-loop run, `sim.simulate` step for step.

    The controller's own `law` and `reset` (first-class functions) run on its arrays `consts`,
    `state` and fractional bank `mem`; the rig's `rig.sense` and `rig.actuate` on its constants
    `rig` and delay line `ring`; the plant is `model.plant_step` on `plant`, in `n_sub` substeps
    from `x0`. `state`, `mem`'s window ring and tail filters, and `ring` change in place: pass
    copies. `run` is laid out by RUN_CONSTANTS; `ref` (n, 3, 2) holds the reference sample of each
    tick (`controllers.base`: rows q_r, q̇_r, q̈_r), `tau` (n, 2) the external torques. The guard
    (`guard.guard_check`, the supervisor's) is checked before the law each tick; once it trips,
    the torque is zero to the end.

    `metrics` (METRICS) receives Σe², max|e|, saturated ticks and Σ|Δu| per joint (e = q_r − y,
    radians), and max|e| over the second half of the hold ticks: the hold at the start pose once
    the start's transient is over (a loaded pose sags while an observer learns gravity). The
    rec_* arrays record every tick when they have n rows, nothing when they have 0.

    Returns (ticks done, status index into STATUS: "stopped" when the guard tripped).
    """
    n = ref.shape[0]
    rec = rec_q.shape[0] == n
    h = run[_H]
    lim = run[_LIM : _LIM + 2].copy()
    holding = int(run[_HOLD])
    gc = run[_GUARD:]
    gs = np.zeros(GUARD_STATE)
    tripped = False
    x = x0.copy()
    y = np.empty(2)
    theta = np.empty(2)
    ua = np.empty(2)
    zero = np.zeros(2)
    sig = np.full(N_SIG, np.nan)
    slot = 0
    for m in range(N_METRICS):
        metrics[m] = 0.0
    # reset(measure(x)) at the first tick, and after a NaN torque at the next one (the supervisor's
    # rule: zero torque on that tick, then a fresh start from the measured state)
    restart = True
    u_last0 = 0.0
    u_last1 = 0.0
    for k in range(n):
        sense(rig, x, y, theta)
        if restart:
            reset(consts, state, mem, y, zero, zero)
            sig[U_SLOT] = 0.0  # as Controller.reset
            sig[U_SLOT + 1] = 0.0
            restart = False
        if not tripped:
            code = guard_check(gc, gs, y, ref[k, Q_R, 0], ref[k, Q_R, 1], h)
            if code:  # `Supervisor._law`: zero torque from this tick on, the law restarted
                tripped = True
                metrics[_TRIP_TICK] = k + 1.0
                metrics[_TRIP_CODE] = code
        if tripped:
            u0 = 0.0
            u1 = 0.0
            restart = True
        else:
            flags = law(consts, state, mem, y, theta, ref[k], lim, h, sig)
            u0 = sig[U_SLOT]
            u1 = sig[U_SLOT + 1]
            if flags & FAULTED:  # `Supervisor._law`: zero torque, and a restart at the next tick
                u0 = 0.0
                u1 = 0.0
                restart = True
        slot = actuate(rig, ring, slot, u0, u1, ua)  # commands in flight, then the ESC
        ua0 = ua[0]
        ua1 = ua[1]
        if rec:
            for i in range(8):
                rec_q[k, i] = x[i]
            rec_y[k, 0] = y[0]
            rec_y[k, 1] = y[1]
            rec_u[k, 0] = u0
            rec_u[k, 1] = u1
            rec_ua[k, 0] = ua0
            rec_ua[k, 1] = ua1
            for j in range(N_SIG):
                rec_sig[k, j] = sig[j]
        ea = ref[k, Q_R, 0] - y[0]
        eb = ref[k, Q_R, 1] - y[1]
        metrics[_SSE] += ea * ea
        metrics[_SSE + 1] += eb * eb
        metrics[_MAXE] = max(metrics[_MAXE], abs(ea))
        metrics[_MAXE + 1] = max(metrics[_MAXE + 1], abs(eb))
        if holding // 2 <= k < holding:
            metrics[_HOLDE] = max(metrics[_HOLDE], abs(ea))
            metrics[_HOLDE + 1] = max(metrics[_HOLDE + 1], abs(eb))
        if lim[0] <= abs(u0) + 1e-12:
            metrics[_SAT] += 1.0
        if lim[1] <= abs(u1) + 1e-12:
            metrics[_SAT + 1] += 1.0
        if k > 0:
            metrics[_TV] += abs(u0 - u_last0)
            metrics[_TV + 1] += abs(u1 - u_last1)
        u_last0 = u0
        u_last1 = u1
        plant_step(plant, x, ua0, ua1, tau[k, 0], tau[k, 1], h, n_sub)
        for i in range(8):
            if not math.isfinite(x[i]):
                return k + 1, 1
    return n, 2 if tripped else 0


# --- packing the reference objects -----------------------------------------------------------


@dataclass(frozen=True)
class Packed:
    """Everything one run hands to the kernel, from the controller's, plant's and scenario's own
    public descriptions; `run_packed` runs it on copies of the arrays the kernel changes, so the
    controller's own arrays and the pack stay as they were."""

    law: Any
    reset: Any
    plant: FloatArray
    n_sub: int
    run: FloatArray
    rig: FloatArray
    ring: FloatArray
    consts: FloatArray
    state: FloatArray
    memory: Memory
    x0: FloatArray


def hold_ticks(scenario: Scenario, h: float) -> int:
    """Ticks the scenario's reference holds its start pose (`trajectories.Held`), 0 if none."""
    ref = scenario.reference
    return round(ref.hold / h) if isinstance(ref, Held) else 0


def pack(
    scenario: Scenario, controller: Controller, plant: Plant, x0: Sequence[float], guard: GuardParams | None = None
) -> Packed:
    """The kernel's arrays for `controller` on `plant` under `scenario`'s rig effects, guarded
    by `guard` (default: `GuardParams()`, the node's)."""
    lim = controller.torque_limit
    gc = (guard or GuardParams()).constants
    run = RUN_CONSTANTS.pack(
        {"h": controller.h, "torque_limit": lim, "hold_ticks": hold_ticks(scenario, controller.h), "guard": gc}
    )
    c = controller.compiled()
    w, g, dec, buf, tail = (np.ascontiguousarray(a, dtype=np.float64) for a in c.memory)
    return Packed(
        c.law,
        c.reset,
        plant.constants,
        plant.substeps(controller.h),
        run,
        rig_constants(scenario.effects),
        delay_line(scenario.effects),
        np.ascontiguousarray(c.C, dtype=np.float64),
        c.S,
        (w, g, dec, buf, tail),
        np.asarray(x0, dtype=float),
    )


def run_packed(
    pk: Packed, qr: FloatArray, dqr: FloatArray, ddqr: FloatArray, tau: FloatArray, record: bool
) -> tuple[int, int, FloatArray, tuple[FloatArray, ...]]:
    """Run `pk` on the reference (q_r, q̇_r, q̈_r) and disturbance `tau`, on copies of what the
    kernel changes: (ticks done, status index, metrics, recorded traces if `record`)."""
    n = qr.shape[0] if record else 0
    recs = (np.zeros((n, 8)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, N_SIG)))
    metrics = np.zeros(N_METRICS)
    w, g, dec, buf, tail = pk.memory
    ref = np.stack([qr, dqr, ddqr], axis=1)  # (n, 3, 2): each tick's sample contiguous
    done, status = closed_loop(
        pk.law, pk.reset, pk.plant, pk.n_sub, pk.run, pk.rig, pk.ring.copy(), pk.consts, pk.state.copy(),
        (w, g, dec, buf.copy(), tail.copy()), pk.x0, ref, np.ascontiguousarray(tau), metrics, *recs,
    )  # fmt: skip
    return done, status, metrics, recs


# --- one run with its trace (cdam-sim) -------------------------------------------------------


def trip_reason(metrics: FloatArray, h: float) -> str:
    """Why and when the guard stopped a run, from the kernel's metrics; "" if it did not."""
    if metrics[_TRIP_TICK] == 0.0:
        return ""
    t = (metrics[_TRIP_TICK] - 1.0) * h
    return f"guard tripped at t = {t:.3f} s: {trip_kind(int(metrics[_TRIP_CODE]))}; zero torque from then on"


def _compiled(setup: RunStart) -> Plant:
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
    guard: GuardParams | None = None,
) -> Run:
    """`sim.simulate` on the compiled kernel: the same `Run`, every tick recorded."""
    setup = prepare(scenario, duration, seed, plant_params)
    pk = pack(scenario, controller, _compiled(setup), setup.plant.x, guard)
    start = time.perf_counter()
    done, status, metrics, (x, y, u, ua, sig) = run_packed(
        pk, setup.q_r, setup.dq_r, setup.ddq_r, setup.tau, record=True
    )
    wall = time.perf_counter() - start
    if STATUS[status] == "diverged":  # keep what was simulated; the rest of the trace is the state that blew up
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
        trip_reason(metrics, controller.h),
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
    guard: GuardParams = field(default_factory=GuardParams)


@dataclass(frozen=True)
class RunResult:
    """Figures of one run. `status`: ok | diverged (non-finite plant state) | stopped (the guard
    tripped: the set lost the arm) | failed (refused before it ran: `reason` names the parameter
    and the rule). Figures are NaN unless ok."""

    status: str
    reason: str
    rmse_deg: tuple[float, float]
    mae_deg: tuple[float, float]
    saturation_share: tuple[float, float]
    torque_tv: tuple[float, float]  # Σ|Δu| per second [N·m/s]
    ticks: int
    # the largest |e| in the second half of the hold at the start pose (0 without a hold) [deg]
    hold_deg: tuple[float, float] = (math.nan, math.nan)

    @property
    def ok(self) -> bool:
        """The run finished with the arm held (not diverged, stopped or refused)."""
        return self.status == "ok"


_NAN2 = (math.nan, math.nan)


def _failed(reason: str) -> RunResult:
    return RunResult("failed", reason, _NAN2, _NAN2, _NAN2, _NAN2, 0)


def _figures(metrics: FloatArray, n: int, h: float) -> dict[str, tuple[float, float]]:
    deg = 180.0 / math.pi
    pair = lambda a, b: (float(a), float(b))  # noqa: E731
    m = {name: METRICS.view(metrics, name) for name in METRICS.names}
    ticks = h * max(n - 1, 1)
    return {
        "rmse_deg": pair(*(deg * math.sqrt(v / n) for v in m["sum_sq_error"])),
        "mae_deg": pair(*(deg * m["max_error"])),
        "saturation_share": pair(*(m["saturated"] / n)),
        "torque_tv": pair(*(m["sum_du"] / ticks)),
        "hold_deg": pair(*(deg * m["hold_error"])),
    }


class _Inputs:
    """References and disturbances, built once per (scenario, duration, seed) and shared."""

    def __init__(self) -> None:
        self._cache: dict[tuple[Any, ...], RunStart] = {}

    def get(self, job: Job) -> RunStart:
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
    pk = pack(job.scenario, ctrl, _compiled(setup), setup.plant.x, job.guard)
    done, status, metrics, _ = run_packed(pk, setup.q_r, setup.dq_r, setup.ddq_r, setup.tau, record=False)
    if status != 0:
        return RunResult(
            STATUS[status],
            trip_reason(metrics, job.scenario.h) or f"plant state non-finite at t = {done * job.scenario.h:.3f} s",
            _NAN2,
            _NAN2,
            _NAN2,
            _NAN2,
            done,
        )
    return RunResult("ok", "", ticks=done, **_figures(metrics, done, job.scenario.h))


def workers_default() -> int:
    """The threads a batch uses by default: the CPUs this process may run on."""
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

    def column(name: str) -> FloatArray:
        return np.array([getattr(r, name) for r in res], dtype=float).reshape(*shape, 2)

    return Batch(
        controller,
        tuple(s.name for s in scenarios),
        tuple(seeds),
        np.array([r.status for r in res]).reshape(shape),
        np.array([r.reason for r in res]).reshape(shape),
        column("rmse_deg"),
        column("mae_deg"),
        column("saturation_share"),
        column("torque_tv"),
    )
