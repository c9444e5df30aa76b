"""Loop timing without ROS: a periodic thread with absolute deadlines, and period/latency
statistics that the nodes report on /diagnostics and write to a stats file on shutdown."""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdam_common.schema import param

# The last 2 minutes at 1 kHz, in fixed numpy rings (8 bytes a sample, ~1 MB each): the memory a
# node uses must not grow with run time.
MAX_SAMPLES = 120_000
SWITCH_INTERVAL = 2e-4


# A loop is behind real time over a window where more than LATE_SHARE of its periods came late
# (over 2 periods apart), or one came LATE_LONGEST periods after the one before: longer than the
# controller's state_timeout at 1 kHz.
LATE_SHARE = 0.01
LATE_LONGEST = 20.0


def behind_real_time(ticks: int, misses: int, longest_ms: float, nominal: float) -> str:
    """Why a loop of period `nominal` [s] did not keep real time over a window of `ticks` periods,
    `misses` of them late and the longest `longest_ms`, or '' where it did."""
    if ticks <= 0 or not (misses > LATE_SHARE * ticks or longest_ms > 1e3 * LATE_LONGEST * nominal):
        return ""
    return f"{misses} of the last {ticks} periods came late, the longest after {longest_ms:.0f} ms"


class Ring:
    """The last `n` floats, in a preallocated array."""

    def __init__(self, n: int) -> None:
        self._a = np.empty(n)
        self._i = 0
        self._full = False

    def append(self, v: float) -> None:
        """Add `v`, overwriting the oldest value once the ring is full."""
        self._a[self._i] = v
        self._i += 1
        if self._i == self._a.size:
            self._i = 0
            self._full = True

    def values(self) -> np.ndarray:
        """Oldest first."""
        if not self._full:
            return self._a[: self._i].copy()
        return np.concatenate([self._a[self._i :], self._a[: self._i]])


class LoopStats:
    """Tick periods and latencies [s]. `tick(now)` per loop iteration; `latency(x)` per sample."""

    def __init__(self, nominal: float) -> None:
        self.nominal = nominal
        self.periods = Ring(MAX_SAMPLES)
        self.latencies = Ring(MAX_SAMPLES)
        self.ticks = 0
        self.misses = 0
        self._first: float | None = None
        self._last: float | None = None
        self._window_ticks = 0
        self._window_misses = 0
        self.window_ticks = 0  # ticks in the last window()

    def tick(self, now: float) -> None:
        """Count a period that started at `now` [s] and record its length since the last one."""
        self.ticks += 1
        if self._last is not None:
            p = now - self._last
            self.periods.append(p)
            if p > 2.0 * self.nominal:
                self.misses += 1
        else:
            self._first = now
        self._last = now

    def latency(self, seconds: float) -> None:
        """Record one wake-up latency [s]."""
        self.latencies.append(seconds)

    def summary(self, last: int | None = None) -> dict[str, float]:
        """Figures over all samples kept (or the `last` ones)."""
        p = self.periods.values()
        lat = self.latencies.values()
        if last is not None:
            p, lat = p[-last:], lat[-last:]
        out: dict[str, float] = {"ticks": float(self.ticks)}
        if p.size:
            out.update(
                rate_hz=p.size / float(p.sum()),
                period_p50_ms=1e3 * float(np.median(p)),
                period_p99_ms=1e3 * float(np.percentile(p, 99)),
                period_max_ms=1e3 * float(p.max()),
                misses=float(np.sum(p > 2.0 * self.nominal)),
                misses_per_10k=1e4 * float(np.mean(p > 2.0 * self.nominal)),
            )
        if lat.size:
            out.update(
                latency_p50_ms=1e3 * float(np.median(lat)),
                latency_p99_ms=1e3 * float(np.percentile(lat, 99)),
                latency_max_ms=1e3 * float(lat.max()),
            )
        return out

    def window(self) -> list[tuple[str, str]]:
        """Rate and period figures since the previous call, for a diagnostics message."""
        n = self.window_ticks = self.ticks - self._window_ticks
        self._window_ticks = self.ticks
        s = self.summary(last=max(n, 1)) if n > 1 else {}
        self._window_misses, misses_now = self.misses, self.misses - self._window_misses
        vals = [
            ("ticks_total", str(self.ticks)),
            ("deadline_misses_total", str(self.misses)),
            ("deadline_misses", str(misses_now)),
        ]
        for k in ("rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms", "latency_p50_ms", "latency_p99_ms"):
            if k in s:
                vals.append((k, f"{s[k]:.3f}"))
        return vals

    def write(self, path: str | Path, extra: dict[str, Any] | None = None, last: int | None = None) -> None:
        """Write the summary (over the last `last` periods, all if None) and `extra` to `path` as
        JSON."""
        data = {**self.summary(last), **(extra or {})}
        Path(path).write_text(json.dumps(data, indent=2) + "\n")


@dataclass(frozen=True)
class Realtime:
    """ros2_control's real-time conventions for a loop thread. `thread_priority` 1–99: SCHED_FIFO
    at that priority (0: normal scheduling); `cpu_affinity`: the CPUs the thread may run on (empty:
    all); `lock_memory`: mlockall(MCL_CURRENT | MCL_FUTURE), so that no page fault stalls a period;
    `cpu_dma_latency` ≥ 0: the PM QoS request that cyclictest makes — while the process runs, no
    CPU enters an idle state slower to leave than this many µs (-1: no request). A loop that
    sleeps most of each period otherwise wakes on a CPU that halted and runs its callback several
    times slower (bench/trace_loop.py)."""

    # a node's read-only parameters, declared from the nodes' profile (shared_parameters.REALTIME)
    thread_priority: int = param(
        0, "SCHED_FIFO priority of the loop thread, 1-99 (0: normal scheduling); refused -> warning", lo=0, hi=99
    )
    cpu_affinity: tuple[int, ...] = param(
        (), "CPUs the loop thread may run on (unset or []: all)", any_length=True, element=int
    )
    lock_memory: bool = param(False, "mlockall the process memory (no paging); refused -> warning")
    cpu_dma_latency: int = param(
        -1,
        "PM QoS: no CPU idle state slower to leave than this [us] while running (-1: no request); "
        "system-wide while held; refused -> warning",
        lo=-1,
        hi=2_000_000_000,  # MAX_DMA_LATENCY_US
    )

    def __post_init__(self) -> None:
        if isinstance(self.thread_priority, bool) or not 0 <= self.thread_priority <= 99:
            raise ValueError(
                f"thread_priority: 0 (normal scheduling) or 1 to 99 (SCHED_FIFO), got {self.thread_priority}"
            )
        n = os.cpu_count() or 1
        bad = [c for c in self.cpu_affinity if not 0 <= c < n]
        if bad or len(set(self.cpu_affinity)) != len(self.cpu_affinity):
            raise ValueError(
                f"cpu_affinity: distinct CPUs of 0 to {n - 1} (this machine), got {list(self.cpu_affinity)}"
            )
        if isinstance(self.cpu_dma_latency, bool) or not -1 <= self.cpu_dma_latency <= MAX_DMA_LATENCY_US:
            raise ValueError(
                f"cpu_dma_latency: -1 (no request) or 0 to {MAX_DMA_LATENCY_US} µs, got {self.cpu_dma_latency}"
            )

    def apply_thread(self) -> list[str]:
        """Affinity and priority of the calling thread (a loop thread, or the executor's); returns
        one warning per setting the system refused, which then stays at its default."""
        warnings: list[str] = []
        if self.cpu_affinity:
            try:
                os.sched_setaffinity(0, self.cpu_affinity)
            except OSError as exc:
                warnings.append(f"cpu_affinity {list(self.cpu_affinity)} refused ({exc.strerror}): running on all CPUs")
        if self.thread_priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.thread_priority))
            except (OSError, AttributeError) as exc:
                why = getattr(exc, "strerror", None) or exc
                warnings.append(
                    f"thread_priority {self.thread_priority} (SCHED_FIFO) refused ({why}): normal scheduling. "
                    "Allow it with `ulimit -r 99` / an rtprio entry in /etc/security/limits.conf, or CAP_SYS_NICE"
                )
        return warnings

    def apply_process(self) -> list[str]:
        """What holds for the whole process: the memory lock and the PM QoS request (made once per
        process, by the executable; never by a node built inside a test or another program)."""
        warnings: list[str] = []
        if self.thread_priority:
            # The threads the process runs besides the loop (DDS's receive threads carry the loop's
            # messages) at the same priority, as `chrt -f` would start it; threads made later
            # inherit it from their creator. A refusal is the thread setting's own warning.
            for tid in _threads():
                try:
                    fifo = os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR)
                    if not fifo or os.sched_getparam(tid).sched_priority < self.thread_priority:
                        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(self.thread_priority))
                except (OSError, AttributeError):
                    break
        if self.lock_memory:
            import ctypes
            import ctypes.util

            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            mcl_current, mcl_future = 1, 2
            if libc.mlockall(mcl_current | mcl_future) != 0:
                err = ctypes.get_errno()
                warnings.append(
                    f"lock_memory refused ({os.strerror(err)}): memory may be paged. "
                    "Allow it with `ulimit -l unlimited` / a memlock entry in /etc/security/limits.conf, "
                    "or CAP_IPC_LOCK"
                )
        if self.cpu_dma_latency >= 0:
            w = request_cpu_latency(self.cpu_dma_latency)
            if w:
                warnings.append(w)
        return warnings


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # not Linux
        return []


MAX_DMA_LATENCY_US = 2_000_000_000
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
_latency_requests: dict[tuple[str, int], int] = {}  # (file, µs) -> descriptor: the request lasts while open


def request_cpu_latency(us: int, path: str = CPU_DMA_LATENCY) -> str:
    """Ask the kernel's PM QoS to keep every CPU out of idle states whose exit latency exceeds `us`
    µs, for the life of this process (the file stays open; closing it withdraws the request).
    Returns a warning when refused, else ''. A second request for the same value reuses the first."""
    if (path, us) in _latency_requests:
        return ""
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        return (
            f"cpu_dma_latency {us} refused ({exc.strerror}: {path}): CPUs may enter deep idle states. "
            "It needs write access to that file (root, or a udev rule giving it to a group)"
        )
    os.write(fd, int(us).to_bytes(4, sys.byteorder, signed=True))
    _latency_requests[path, us] = fd
    return ""


def shorten_switch_interval() -> None:
    """A thread waiting for the GIL gets it after at most SWITCH_INTERVAL instead of 5 ms: for a
    loop thread waking for its deadline, and for a helper thread (trajectory parsing) whose
    every numpy call gives the GIL up and must wait to get it back while the loop computes."""
    sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))


def name_os_thread(name: str) -> None:
    """Give the calling thread `name` (at most 15 bytes) where the kernel shows it (top -H,
    /proc/<pid>/task/<tid>/comm): a loop thread is then told from rclpy's and the DDS threads.
    Nothing where the call is not available."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, name.encode()[:15] + b"\0", 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


# A PeriodicLoop makes up at most this many late periods, back to back; further behind, it
# restarts its schedule from now.
MAX_CATCH_UP = 10


class PeriodicLoop:
    """Calls `fn()` every `period` seconds from a thread, on absolute deadlines (no drift): late
    iterations are made up back to back, up to MAX_CATCH_UP periods; beyond that the schedule
    restarts from now."""

    def __init__(
        self, period: float, fn: Callable[[], None], name: str, setup: Callable[[], None] | None = None
    ) -> None:
        self.period = period
        self.fn = fn
        self.setup = setup  # run first in the loop thread (real-time settings apply per thread)
        self.overruns = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start the loop's thread (with the interpreter's switch interval shortened first)."""
        shorten_switch_interval()
        self._thread.start()

    def stop(self) -> None:
        """Ask the loop to end and wait for its thread (up to 2 s; not from the thread itself)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        name_os_thread(self._thread.name)
        if self.setup is not None:
            self.setup()
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.fn()
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -MAX_CATCH_UP * self.period:
                self.overruns += 1
                next_t = time.monotonic()
