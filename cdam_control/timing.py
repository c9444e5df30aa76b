"""Loop timing without ROS: a periodic thread with absolute deadlines, and period/latency
statistics that the nodes report on /diagnostics and write to a stats file on shutdown."""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

# The last 2 minutes at 1 kHz, in fixed numpy rings (8 bytes a sample, ~1 MB each): the memory a
# node uses must not grow with run time.
MAX_SAMPLES = 120_000
SWITCH_INTERVAL = 2e-4


class Ring:
    """The last `n` floats, in a preallocated array."""

    def __init__(self, n: int) -> None:
        self._a = np.empty(n)
        self._i = 0
        self._full = False

    def append(self, v: float) -> None:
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

    def tick(self, now: float) -> None:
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
        n = self.ticks - self._window_ticks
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
        data = {**self.summary(last), **(extra or {})}
        Path(path).write_text(json.dumps(data, indent=2) + "\n")


def shorten_switch_interval() -> None:
    """A thread waiting for the GIL gets it after at most SWITCH_INTERVAL instead of 5 ms: for a
    loop thread waking for its deadline, and for a helper thread (trajectory parsing) whose
    every numpy call gives the GIL up and must wait to get it back while the loop computes."""
    sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))


class PeriodicLoop:
    """Calls `fn()` every `period` seconds from a thread, on absolute deadlines (no drift); a
    late iteration is not made up by a burst: after 10 missed periods the schedule restarts."""

    def __init__(self, period: float, fn: Callable[[], None], name: str) -> None:
        self.period = period
        self.fn = fn
        self.overruns = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        shorten_switch_interval()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.fn()
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -10 * self.period:
                self.overruns += 1
                next_t = time.monotonic()
