"""Soak benchmark: the full simulated stack (`sim_rig`, `controller_node`, `reference_node`,
`bag_recorder_node`) at 1 kHz for --minutes; memory of each process every 10 s, deadline misses
and watchdog trips per minute from /diagnostics. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_soak.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = 160


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    seconds = args.minutes * 60.0
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        cmds = {
            "sim_rig": [py, "-m", "cdam_control.sim_rig"],
            "controller_node": [
                py,
                "-m",
                "cdam_control.controller_node",
                "--ros-args",
                "--params-file",
                str(ROOT / "config" / "controller_retuned.yaml"),  # the real-time profile as shipped
            ],
            "reference_node": [
                py,
                "-m",
                "cdam_control.reference_node",
                "--ros-args",
                "-p",
                f"repetitions:={int(seconds / 2) + 10}",
            ],
            "bag_recorder_node": [py, "-m", "cdam_control.bag_recorder_node", "--ros-args", "-p", f"output_dir:={tmp}"],
        }
        procs = {k: subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for k, c in cmds.items()}
        rclpy.init()
        node = rclpy.create_node("soak_probe")
        per_minute: dict[int, dict[str, float]] = defaultdict(lambda: defaultdict(float))
        t_start = time.monotonic()

        def on_diag(msg: DiagnosticArray) -> None:
            minute = int((time.monotonic() - t_start) // 60)
            for st in msg.status:
                v = {kv.key: kv.value for kv in st.values}
                if st.name == "controller: loop":
                    per_minute[minute]["misses"] += float(v.get("deadline_misses", 0))
                    per_minute[minute]["ticks"] = float(v.get("ticks_total", 0))
                    per_minute[minute]["watchdog_trips"] += float(v.get("watchdog", "ok") != "ok")
                elif st.name == "driver: C610 bus":
                    per_minute[minute]["driver_offline"] += float(v.get("offline", "none") != "none")

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        memory: list[tuple[float, dict[str, float]]] = []
        next_sample = 0.0
        try:
            while (elapsed := time.monotonic() - t_start) < seconds:
                if elapsed >= next_sample:
                    memory.append((elapsed, {k: rss_mb(p.pid) for k, p in procs.items() if p.poll() is None}))
                    next_sample += 10.0
                rclpy.spin_once(node, timeout_sec=0.2)
        finally:
            for p in procs.values():
                p.send_signal(signal.SIGINT)
            for p in procs.values():
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
            node.destroy_node()
            rclpy.shutdown()
        bag_mb = sum(f.stat().st_size for f in Path(tmp).rglob("*") if f.is_file()) / 1e6
    print(f"soak: {args.minutes:g} min, processes exited with {[p.returncode for p in procs.values()]}")
    print(f"{'process':<20} {'RSS at 1 min [MB]':>18} {'at end [MB]':>12} {'growth [MB]':>12}")
    base = next((m for t, m in memory if t >= 60), memory[0][1])
    for k in cmds:
        if k in base and k in memory[-1][1]:
            print(f"{k:<20} {base[k]:18.1f} {memory[-1][1][k]:12.1f} {memory[-1][1][k] - base[k]:12.1f}")
    print(
        f"\n{'minute':>6} {'controller ticks':>17} {'deadline misses':>16} {'watchdog s':>11} {'driver offline s':>17}"
    )
    prev = 0.0
    for minute in sorted(per_minute):
        d = per_minute[minute]
        ticks = d.get("ticks", prev) - prev
        prev = d.get("ticks", prev)
        print(f"{minute:6d} {ticks:17.0f} {d['misses']:16.0f} {d['watchdog_trips']:11.0f} {d['driver_offline']:17.0f}")
    print(f"\nbag recorded: {bag_mb:.0f} MB")


if __name__ == "__main__":
    main()
