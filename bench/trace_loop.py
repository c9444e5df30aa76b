"""Trace of the closed loop over DDS and the virtual CAN bus: where a slow period's time goes.

    .venv/bin/python bench/trace_loop.py [--seconds 20] [--config design] [--perf]

Runs the processes of `bench/bench_loop.py` (sim_rig, controller_node, reference_node), each
started through this file, which wraps the callbacks of interest with timestamps (entry, exit,
stamp of the joint state concerned, thread) and the garbage collector's start/stop, and writes them
when the process ends. Joined on the joint state's stamp, every sample's path is cut into

    plant:   stamp -> joint_states published (sim_rig)
    deliver: published -> controller callback entered (DDS, wake-ups, executor)
    compute: controller callback entered -> left (law, three publishes)
    return:  left -> driver callback entered (DDS, wake-ups, executor of sim_rig)
    send:    driver callback entered -> CAN frame sent

and the slowest 1 % are listed with what else ran in the receiving process meanwhile. With
`--perf`, `perf sched record` runs over the same window and the scheduling delay (woken ->
running) of every thread is printed. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib
import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


# --- inside a traced process --------------------------------------------------------------
def _install(out: Path) -> None:
    import numpy as np

    # kind, entry, exit, stamp, native thread id, thread CPU time spent: preallocated, so that the
    # trace adds nothing for the garbage collector to walk
    kinds: list[str] = []
    buf = np.zeros((400_000, 6), dtype=np.int64)
    n = [0]

    def record(kind: str, t0: int, t1: int, stamp: int, cpu: int) -> None:
        if kind not in kinds:
            kinds.append(kind)
        i = n[0]
        if i < len(buf):
            buf[i] = (kinds.index(kind), t0, t1, stamp, threading.get_native_id(), cpu)
            n[0] = i + 1

    def wrap(cls: type, meth: str, kind: str, stamp_of) -> None:  # type: ignore[no-untyped-def]
        orig = getattr(cls, meth)

        def traced(self, *a):  # type: ignore[no-untyped-def]
            c0, t0 = time.thread_time_ns(), time.time_ns()
            r = orig(self, *a)
            record(kind, t0, time.time_ns(), stamp_of(self, a), time.thread_time_ns() - c0)
            return r

        setattr(cls, meth, traced)

    from cdam_common.node import stamp_ns

    def msg_stamp(_self, a):  # type: ignore[no-untyped-def]
        if a and isinstance(a[0], bytes) and len(a[0]) >= 12:  # a raw subscription's payload
            sec, nsec = struct.unpack_from("<iI", a[0], 4)
            return sec * 1_000_000_000 + nsec
        return stamp_ns(a[0].header.stamp) if a and hasattr(a[0], "header") else 0

    def none(_self, _a):  # type: ignore[no-untyped-def]
        return 0

    from cdam_control.controller_node import ControllerNode
    from cdam_control.plant_sim_node import PlantSimNode
    from cdam_driver.driver_node import DriverNode

    wrap(ControllerNode, "_on_joint_states", "ctrl_js", msg_stamp)
    wrap(ControllerNode, "_on_timer", "ctrl_timer", none)
    wrap(ControllerNode, "_on_watchdog", "ctrl_watchdog", none)
    wrap(ControllerNode, "_on_diagnostics", "ctrl_diag", none)
    wrap(ControllerNode, "_on_trajectory", "ctrl_traj", none)
    wrap(PlantSimNode, "_on_period", "plant_period", none)
    wrap(PlantSimNode, "publish_state", "plant", lambda _self, a: int(a[0]))
    wrap(DriverNode, "_on_torque", "drv_torque", msg_stamp)
    wrap(DriverNode, "cycle", "drv_cycle", none)
    wrap(DriverNode, "_on_diagnostics", "drv_diag", none)

    from rclpy.publisher import Publisher

    from cdam_control.supervisor import Supervisor

    wrap(Supervisor, "on_joint_state", "sup_js", none)
    topics: dict[int, str] = {}
    pub = Publisher.publish

    def publish(self, msg):  # type: ignore[no-untyped-def]
        c0, t0 = time.thread_time_ns(), time.time_ns()
        pub(self, msg)
        kind = topics.get(id(self))
        if kind is None:
            kind = topics[id(self)] = "pub" + self.topic_name
        record(kind, t0, time.time_ns(), 0, time.thread_time_ns() - c0)

    Publisher.publish = publish  # type: ignore[method-assign]
    gc_start: dict[int, int] = {}

    def on_gc(phase: str, info: dict) -> None:
        tid = threading.get_native_id()
        if phase == "start":
            gc_start[tid] = time.time_ns()
        elif tid in gc_start:
            record(f"gc{info['generation']}", gc_start.pop(tid), time.time_ns(), 0, 0)

    gc.callbacks.append(on_gc)

    if os.environ.get("TRACE_GARBAGE"):
        gc.set_debug(gc.DEBUG_SAVEALL)

    def dump() -> None:
        if os.environ.get("TRACE_OBJECTS"):  # what the garbage collector has to walk besides the frozen
            from collections import Counter

            objs = gc.get_objects()
            types = Counter(type(o).__qualname__ for o in objs)
            with open(out.with_suffix(".objects"), "w") as f:
                print(f"{len(objs)} objects, {gc.get_freeze_count()} frozen {types.most_common(25)}", file=f)
                for o in objs[:: max(1, len(objs) // 60)]:
                    print(type(o).__qualname__, repr(o)[:300], file=f)
        if os.environ.get("TRACE_GARBAGE"):
            from collections import Counter

            gc.collect()
            types = Counter(type(o).__qualname__ for o in gc.garbage)
            with open(out.with_suffix(".garbage"), "w") as f:
                print(f"{len(gc.garbage)} objects {types.most_common(25)}", file=f)
                for o in gc.garbage[:: max(1, len(gc.garbage) // 30)]:
                    print(repr(o)[:300], file=f)
        names = {t.native_id: t.name for t in threading.enumerate()}
        rec = [(kinds[int(r[0])], *map(int, r[1:])) for r in buf[: n[0]]]
        out.write_text(json.dumps({"pid": os.getpid(), "records": rec, "threads": names}))

    atexit.register(dump)


def traced_main(out: str, module: str, argv: list[str]) -> None:
    _install(Path(out))
    # the module's own main, so that the classes patched above are the ones it builds
    sys.exit(importlib.import_module(module).main([module, *argv]))


# --- the run ------------------------------------------------------------------------------
def run(seconds: float, warmup: float, config: str, perf: bool, tmp: Path) -> tuple[dict, str]:
    from bench_loop import CONFIGS, loop_env, node_commands, stop

    nodes, _ = node_commands(CONFIGS[config], config, seconds, warmup, "proposed", tmp)
    nodes.pop("bag_recorder_node", None)
    py, me = sys.executable, str(Path(__file__))
    procs = {
        k: subprocess.Popen(
            [py, me, "--wrap", str(tmp / f"{k}.json"), mod, *args],
            env=loop_env(CONFIGS[config], 171),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k, (mod, args) in nodes.items()
    }
    sched = ""
    try:
        time.sleep(warmup)
        t0 = time.time_ns()
        if perf:
            data = tmp / "perf.data"
            subprocess.run(
                ["perf", "sched", "record", "-o", str(data), "--", "sleep", str(seconds)],
                capture_output=True,
                check=False,
            )
            res = subprocess.run(
                ["perf", "sched", "latency", "-i", str(data), "--sort", "max"],
                capture_output=True,
                text=True,
                check=False,
            )
            sched = res.stdout
        else:
            time.sleep(seconds)
        t1 = time.time_ns()
    finally:
        stop(procs)
    traces = {k: json.loads((tmp / f"{k}.json").read_text()) for k in nodes}
    for tr in traces.values():
        tr["records"] = [r for r in tr["records"] if t0 <= r[1] <= t1]
    return traces, sched


def analyse(traces: dict, top: int) -> None:
    import numpy as np

    rig, ctrl = traces["sim_rig"]["records"], traces["controller_node"]["records"]
    # the sample's stamp -> joint_states published; the period began before the stamp was taken
    plant = {r[3]: r for r in rig if r[0] == "plant"}
    c_js = {r[3]: r for r in ctrl if r[0] == "ctrl_js"}
    drv = {r[3]: r for r in rig if r[0] == "drv_torque" and r[3]}
    rows = []
    for s, p in plant.items():
        c, d = c_js.get(s), drv.get(s)
        if c is None or d is None:
            continue
        rows.append((s, p[2] - s, c[1] - p[2], c[2] - c[1], d[1] - c[2], d[2] - d[1], c[5]))
    if not rows:
        print("no complete sample path in the trace")
        return
    a = np.array(rows, dtype=np.int64)
    seg = ["plant", "deliver", "compute", "return", "send"]
    cpu = a[:, 6]
    a = a[:, :6]
    total = a[:, 1:].sum(axis=1)
    print(f"{len(a)} samples joined (of {len(plant)} plant periods); times in ms")
    print(f"{'segment':<10}{'p50':>9}{'p90':>9}{'p99':>9}{'max':>9}")
    for i, name in enumerate([*seg, "total"]):
        v = (a[:, i + 1] if name != "total" else total) * 1e-6
        print(
            f"{name:<10}{np.percentile(v, 50):9.3f}{np.percentile(v, 90):9.3f}{np.percentile(v, 99):9.3f}{v.max():9.3f}"
        )
    print(
        f"{'(compute: thread CPU)':<10}{np.percentile(cpu, 50) * 1e-6:9.3f}{np.percentile(cpu, 90) * 1e-6:9.3f}"
        f"{np.percentile(cpu, 99) * 1e-6:9.3f}{cpu.max() * 1e-6:9.3f}"
    )
    worst = np.argsort(total)[::-1][: max(1, len(a) // 100)]
    dominant = np.argmax(a[worst, 1:], axis=1)
    print("\nslowest 1 %: dominant segment")
    for i, name in enumerate(seg):
        print(f"  {name:<10}{int(np.sum(dominant == i)):6d}")
    for kind in sorted({r[0] for r in rig + ctrl}):
        if kind.startswith("gc"):
            src = [r for r in rig + ctrl if r[0] == kind]
            dur = np.array([r[2] - r[1] for r in src]) * 1e-6
            print(f"{kind}: {len(src)} collections, p50 {np.median(dur):.3f} ms, max {dur.max():.3f} ms")
    for who, tr in traces.items():
        by: dict[str, list] = {}
        for r in tr["records"]:
            by.setdefault(r[0], []).append(r)
        for kind, rs in sorted(by.items()):
            w = np.array([r[2] - r[1] for r in rs]) * 1e-3
            c = np.array([r[5] for r in rs]) * 1e-3
            print(
                f"  {who:<11}{kind:<26}{len(rs):7d}  wall p50 {np.median(w):7.1f} p99 {np.percentile(w, 99):8.1f} us"
                f"  cpu p50 {np.median(c):7.1f} p99 {np.percentile(c, 99):8.1f} us"
            )
    names = {**traces["sim_rig"]["threads"], **traces["controller_node"]["threads"]}

    def during(records: list, lo: int, hi: int) -> str:
        hits = [r for r in records if r[2] > lo and r[1] < hi]
        return ", ".join(f"{r[0]}@{names.get(str(r[4]), r[4])} {(r[2] - r[1]) * 1e-3:.0f}us" for r in hits[:6])

    print(f"\nthe {top} slowest samples (segments in ms; what ran in the receiving process meanwhile)")
    for k in worst[:top]:
        s = int(a[k, 0])
        p, c, d = plant[s], c_js[s], drv[s]
        parts = " ".join(f"{n} {a[k, i + 1] * 1e-6:.2f}" for i, n in enumerate(seg))
        i = int(np.argmax(a[k, 1:]))
        if seg[i] == "deliver":
            ctx = during(ctrl, p[2], c[1])
        elif seg[i] == "return":
            ctx = during(rig, c[2], d[1])
        else:
            ctx = during(rig if seg[i] in ("plant", "send") else ctrl, p[1] if i == 0 else c[1], d[2])
        print(f"  {parts} | {ctx}")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--wrap":
        traced_main(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--config", default="design")
    ap.add_argument("--perf", action="store_true", help="also record the scheduler (perf sched)")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--keep", default=None, help="keep the raw traces in this directory")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(args.keep) if args.keep else Path(t)
        tmp.mkdir(parents=True, exist_ok=True)
        traces, sched = run(args.seconds, args.warmup, args.config, args.perf, tmp)
    print(f"closed loop, {args.config}, {args.seconds:g} s traced, {os.cpu_count()} cores")
    analyse(traces, args.top)
    if sched:
        print("\nperf sched latency (woken -> running), worst threads:")
        print("\n".join(sched.splitlines()[:30]))


if __name__ == "__main__":
    main()
