"""Benchmark: the closed loop over DDS and the virtual CAN bus, as a user runs it — `sim_rig`,
`controller_node` and `reference_node` as three processes — in this package's design and in the
naive rclpy pattern, one after the other in the same run. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_loop.py [--seconds 30] [--warmup 5] [--controller proposed]

design: rclpy's EventsExecutor in every process; plant_sim on a loop thread with absolute
        deadlines and the driver's cycle right after each period on it (sim_rig's default);
        the driver sending each command frame as the command arrives; the controller ticking
        on each joint_states message; the nodes' real-time profile as shipped (SCHED_FIFO 50,
        memory locked, PM QoS 0: nothing given on the command line);
naive:  the default SingleThreadedExecutor and `create_timer(0.001)` for every loop; the driver
        sending only from its timer; the controller ticking on its own timer; no real-time profile.
Both run the same simulated rig (plant, in-process CAN bus) and the same node code otherwise.
+rec adds bag_recorder_node recording all topics (a fourth process); +load runs a CPU hog on
every core (stress-ng --cpu N, or busy Python loops); -nort: the design with the real-time
profile off; -nopm: the profile without the PM QoS request.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = {
    "plant_loop": "thread",
    "driver_loop": "lockstep",
    "send_on_command": True,
    "trigger": "joint_states",
    "executor": "events",
    "realtime": "shipped",  # the nodes' defaults: SCHED_FIFO 50, memory locked, PM QoS 0
    "recorder": False,
    "load": False,
}
NAIVE = {
    "plant_loop": "timer",
    "driver_loop": "timer",
    "send_on_command": False,
    "trigger": "timer",
    "executor": "single",
    "realtime": "off",
    "recorder": False,
    "load": False,
}
PAIR = {**DESIGN, "driver_loop": "thread"}  # the driver on its own loop thread, as driver_node on a rig
MANAGER = {**DESIGN, "driver_loop": "timer", "manager": True}  # control_manager's nodes in sim_rig's process
CONFIGS = {
    "design": DESIGN,
    "pair": PAIR,
    "manager": MANAGER,
    "pair+load": {**PAIR, "load": True},
    "manager+load": {**MANAGER, "load": True},
    "naive": NAIVE,
    "design-nort": {**DESIGN, "realtime": "off"},  # the design without the real-time profile
    "design-nopm": {**DESIGN, "realtime": "nopm"},  # the profile without the PM QoS request
    "design+rec": {**DESIGN, "recorder": True},
    "naive+rec": {**NAIVE, "recorder": True},
    "design+load": {**DESIGN, "load": True},
    "naive+load": {**NAIVE, "load": True},
    "design-nort+load": {**DESIGN, "realtime": "off", "load": True},
    "design+rec+load": {**DESIGN, "recorder": True, "load": True},
    "naive+rec+load": {**NAIVE, "recorder": True, "load": True},
}
# What each "realtime" setting gives the controller, driver and plant_sim (none: the shipped defaults).
REALTIME = {
    "shipped": {},
    "off": {"thread_priority": 0, "lock_memory": False, "cpu_dma_latency": -1},
    "nopm": {"cpu_dma_latency": -1},
}
if os.environ.get("BENCH_CONFIGS"):  # e.g. '{"x": {...}}' to try other combinations
    CONFIGS = json.loads(os.environ["BENCH_CONFIGS"])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu_seconds(pid: int, name: str) -> float:
    """CPU seconds of the threads of `pid` whose kernel name is `name` (timing.name_os_thread)."""
    total = 0.0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            if (task / "comm").read_text().strip() != name:
                continue
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def loop_env(cfg: dict, domain: int) -> dict[str, str]:
    return {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain),
        "CDAM_EXECUTOR": cfg["executor"],
    }


def node_commands(
    cfg: dict, name: str, seconds: float, warmup: float, controller: str, tmp: Path
) -> tuple[dict[str, tuple[str, list[str]]], dict[str, Path]]:
    """(module, arguments) of each node process of configuration `cfg`, and the stats files
    they write on shutdown."""
    stats = {k: tmp / f"{name}-{k}.json" for k in ("plant", "driver", "controller", "observer")}
    rt = REALTIME[cfg["realtime"]]
    rt_lines = "".join(f"    {k}: {str(v).lower()}\n" for k, v in rt.items())
    rig_params = tmp / f"{name}-rig.yaml"
    rig_params.write_text(
        f"plant_sim:\n  ros__parameters:\n    loop: {cfg['plant_loop']}\n    stats_file: {stats['plant']}\n"
        f"    stats_seconds: {seconds}\n{rt_lines}"
        f"driver:\n  ros__parameters:\n"
        f"    send_on_command: {str(cfg['send_on_command']).lower()}\n{rt_lines}"
        f"    stats_file: {stats['driver']}\n    stats_seconds: {seconds}\n"
    )
    controller_params = [
        "--params-file",
        str(ROOT / "config" / "controller_retuned.yaml"),
        *("-p", f"controller:={controller}", "-p", f"trigger:={cfg['trigger']}"),
        *("-p", f"stats_file:={stats['controller']}", "-p", f"stats_seconds:={seconds}"),
        *(a for k, v in rt.items() for a in ("-p", f"{k}:={str(v).lower()}")),
    ]
    if cfg.get("manager"):  # the controller's parameters named for its node, as in sim_rig
        manager = [a if a.startswith("-") or a.endswith(".yaml") else f"controller:{a}" for a in controller_params]
        rig = ["--manager", "--ros-args", "--params-file", str(rig_params), *manager]
        cmds = {"sim_rig": ("cdam_control.sim_rig", rig)}
    else:
        cmds = {
            "sim_rig": (
                "cdam_control.sim_rig",
                ["--driver-loop", cfg["driver_loop"], "--ros-args", "--params-file", str(rig_params)],
            )
        }
    if not cfg.get("manager"):
        cmds["controller_node"] = ("cdam_control.controller_node", ["--ros-args", *controller_params])
    cmds |= {
        "reference_node": (
            "cdam_control.reference_node",
            ["--ros-args", "-p", f"repetitions:={int((warmup + seconds) / 2) + 5}"],
        ),
    }
    if cfg.get("recorder"):
        cmds["bag_recorder_node"] = (
            "cdam_control.bag_recorder_node",
            ["--ros-args", "-p", f"output_dir:={tmp / (name + '-bags')}"],
        )
    return cmds, stats


def start_hogs() -> list[subprocess.Popen]:
    """Work on every core beside the loop, as a rig computer's cameras and planners would make:
    `stress-ng --cpu N` (Debian's stress-ng) where installed, else N pure-Python busy loops."""
    n = os.cpu_count() or 1
    if shutil.which("stress-ng"):
        return [subprocess.Popen(["stress-ng", "--cpu", str(n), "--quiet"], stdout=subprocess.DEVNULL)]
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop(procs: dict[str, subprocess.Popen]) -> None:
    """SIGINT to every process still running, SIGKILL after 20 s; what did not end well is said."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for k, p in procs.items():
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            print(f"{k} did not stop on SIGINT within 20 s: killed", file=sys.stderr)
        if p.returncode not in (0, None):
            err = p.stderr.read() if p.stderr else ""
            print(f"{k} exited with {p.returncode}: {err[-500:]}", file=sys.stderr)


def run_config(name: str, cfg: dict, seconds: float, warmup: float, controller: str, domain: int, tmp: Path) -> dict:
    env = loop_env(cfg, domain)
    nodes, stats = node_commands(cfg, name, seconds, warmup, controller, tmp)
    py = sys.executable
    cmds = {k: [py, "-m", mod, *args] for k, (mod, args) in nodes.items()}
    cmds["observer"] = [py, str(Path(__file__)), "--observe", str(stats["observer"]), "--warmup", str(warmup)]
    hogs = start_hogs() if cfg.get("load") else []
    procs = {
        k: subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for k, c in cmds.items()
    }
    try:
        time.sleep(warmup)
        for k, p in procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"{k} exited early: {p.stderr.read() if p.stderr else ''}")
        rig = procs["sim_rig"].pid
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
        plant0 = thread_cpu_seconds(rig, "plant-loop")
        t0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - t0
        cpu = {k: 100.0 * (cpu_seconds(p.pid) - cpu0[k]) / wall for k, p in procs.items()}
        # sim_rig's plant thread plays the rig; the rest of the process is the driver (the
        # manager: the driver and the controller) with the DDS threads they share with the plant
        cpu["sim_rig: plant-loop thread"] = 100.0 * (thread_cpu_seconds(rig, "plant-loop") - plant0) / wall
        cpu["sim_rig: the rest"] = cpu["sim_rig"] - cpu["sim_rig: plant-loop thread"]
    finally:
        stop(procs)
        for h in hogs:
            h.kill()
            h.wait()
    out = {"cpu_percent": cpu}
    if os.environ.get("BENCH_DEBUG"):
        for k, path in stats.items():
            print(k, path.read_text() if path.exists() else "missing", file=sys.stderr)
        for k, p in procs.items():
            print(k, (p.stderr.read() if p.stderr else "")[-1500:], file=sys.stderr)
    for k, path in stats.items():
        out[k] = json.loads(path.read_text()) if path.exists() else {}
    return out


def observe(path: Path, warmup: float) -> None:
    """A third process: torque_command as any other node sees it — rate, and the time from the
    stamp (the joint state it was computed from) to its arrival here. Written on SIGINT."""
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from cdam_common.node import SENSOR_QOS, make_executor, stamp_ns

    rclpy.init()
    node = Node("bench_observer")
    arrivals: list[int] = []
    delays: list[int] = []
    start = time.time_ns() + int(warmup * 1e9)

    def on_torque(msg: JointState) -> None:
        now = time.time_ns()
        if now >= start:
            arrivals.append(now)
            delays.append(now - stamp_ns(msg.header.stamp))

    node.create_subscription(JointState, "torque_command", on_torque, SENSOR_QOS)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    ex = make_executor()
    ex.add_node(node)
    while not stop:
        ex.spin_once(timeout_sec=0.05)
    a, d = np.array(arrivals), np.array(delays) * 1e-6
    gaps = np.diff(a) * 1e-6 if a.size > 1 else np.zeros(1)
    span = (a[-1] - a[0]) * 1e-9 if a.size > 1 else 1.0
    out = {
        "rate_hz": float((a.size - 1) / span) if a.size > 1 else 0.0,
        "latency_p50_ms": float(np.percentile(d, 50)) if d.size else None,
        "latency_p99_ms": float(np.percentile(d, 99)) if d.size else None,
        "gaps_over_2ms_per_10k": float(1e4 * np.sum(gaps > 2.0) / max(gaps.size, 1)),
    }
    path.write_text(json.dumps(out))
    rclpy.shutdown()


def fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="which of: %(default)s")
    ap.add_argument("--observe", default=None, help=argparse.SUPPRESS)  # the third-process view
    args = ap.parse_args()
    if args.observe:
        observe(Path(args.observe), args.warmup)
        return
    configs = {k: CONFIGS[k] for k in args.configs.split(",")}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, cfg) in enumerate(configs.items()):
            print(
                f"running {name} for {args.seconds:g} s (+{args.warmup:g} s warm-up) ...", file=sys.stderr, flush=True
            )
            results[name] = run_config(name, cfg, args.seconds, args.warmup, args.controller, 150 + i, Path(tmp))
    rows = [
        ("controller ticks/s", "controller", "rate_hz", ".1f"),
        ("controller period p50 [ms]", "controller", "period_p50_ms", ".3f"),
        ("controller period p99 [ms]", "controller", "period_p99_ms", ".3f"),
        ("controller period max [ms]", "controller", "period_max_ms", ".2f"),
        ("deadline misses (>2 ms) /10k", "controller", "misses_per_10k", ".1f"),
        ("joint_states stamp -> torque published p50 [ms]", "controller", "latency_p50_ms", ".3f"),
        ("joint_states stamp -> torque published p99 [ms]", "controller", "latency_p99_ms", ".3f"),
        ("joint_states stamp -> CAN frame p50 [ms]", "driver", "latency_p50_ms", ".3f"),
        ("joint_states stamp -> CAN frame p99 [ms]", "driver", "latency_p99_ms", ".3f"),
        ("plant_sim periods/s", "plant", "rate_hz", ".1f"),
        ("plant_sim period p99 [ms]", "plant", "period_p99_ms", ".3f"),
        ("driver cycles/s", "driver", "rate_hz", ".1f"),
        ("third process: torque_command/s", "observer", "rate_hz", ".1f"),
        ("third process: stamp -> arrival p50 [ms]", "observer", "latency_p50_ms", ".3f"),
        ("third process: stamp -> arrival p99 [ms]", "observer", "latency_p99_ms", ".3f"),
        ("third process: gaps > 2 ms /10k", "observer", "gaps_over_2ms_per_10k", ".1f"),
    ]
    names = list(configs)
    print(f"closed loop, {args.controller}, {args.seconds:g} s measured, {os.cpu_count()} cores")
    width = {n: max(14, len(n) + 2) for n in names}
    print(f"{'figure':<50}" + "".join(f"{n:>{width[n]}}" for n in names))
    for label, who, key, spec in rows:
        print(f"{label:<50}" + "".join(f"{fmt(results[n][who].get(key), spec):>{width[n]}}" for n in names))
    for proc in (
        "sim_rig",
        "sim_rig: plant-loop thread",
        "sim_rig: the rest",
        "controller_node",
        "reference_node",
        "bag_recorder_node",
    ):
        cpu = "".join(f"{fmt(results[n]['cpu_percent'].get(proc), '.1f'):>{width[n]}}" for n in names)
        print(f"{'CPU % ' + proc:<50}" + cpu)
    if "design" in results and "naive" in results:
        d, v = results["design"]["controller"].get("rate_hz"), results["naive"]["controller"].get("rate_hz")
        if d and v:
            print(f"\ntick rate design/naive: {d / v:.3f}")


if __name__ == "__main__":
    main()
