"""bag_recorder_node and cdam-analyze: live recording, both storage formats, cdam-sim agreement,
shutdown by signal, and refusals."""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState

from cdam_common.node import set_stamp
from cdam_control import bag
from cdam_control.analysis import main as analyze
from cdam_control.bag_recorder_node import BagRecorderNode
from cdam_control.sim import main as sim
from test.rosutil import Loop, process_domain, ros_session, spin_until

JOINTS = ("joint1", "joint2")


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert analyze([*args, "--format", "json"]) == 0
    return json.loads(capsys.readouterr().out)


def synthetic_bag(
    path: Path,
    storage: str,
    offset: tuple[float, float],
    n: int = 500,
    extra_topic: bool = True,
    nan_at: tuple[int, ...] = (),
    no_torque_at: tuple[int, ...] = (),
) -> None:
    """A bag as `ros2 bag record` writes it: Jazzy types, CDR, leading-slash topics."""
    topics = dict(bag.TOPICS)
    with bag.BagWriter(path, topics, storage=storage) as w:
        for k in range(n):
            ns = 1_000_000_000 + k * 1_000_000
            qr = [0.1 * math.sin(k * 1e-3), 0.2]
            q = [qr[0] - offset[0], qr[1] - offset[1]]
            if k in nan_at:
                q[1] = math.nan
            w.write("/joint_states", ns, bag.joint_state(ns, JOINTS[::-1], position=q[::-1]))  # by name
            w.write("/reference_sample", ns, bag.reference_sample(ns, JOINTS, qr, [0.0, 0.0], [0.0, 0.0]))
            if k not in no_torque_at:
                w.write("/torque_command", ns, bag.joint_state(ns, JOINTS, effort=[0.1 * (-1) ** k, 1.8]))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_both_storage_formats(tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_bag(tmp_path / "a", storage, (0.01, -0.02))
    out = run_json(capsys, str(tmp_path / "a"))
    b = out["bags"][0]
    np.testing.assert_allclose(b["rmse_deg"], np.degrees([0.01, 0.02]), rtol=1e-12)
    np.testing.assert_allclose(b["mae_deg"], np.degrees([0.01, 0.02]), rtol=1e-12)
    assert b["ticks"] == 500
    np.testing.assert_allclose(b["torque_tv_per_s"], [200.0, 0.0])  # |Δu| = 0.2 each ms
    assert b["saturation_share"] == [0.0, 1.0]
    assert b["torque_power_above_cutoff"][0] > 0.99  # a Nyquist square wave


def test_non_finite_joint_state_is_left_out_and_json_stays_strict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    synthetic_bag(tmp_path / "a", "mcap", (0.01, -0.02), nan_at=(7, 300))
    assert analyze([str(tmp_path / "a"), "--format", "json"]) == 0
    cap = capsys.readouterr()

    def refuse(name: str) -> float:
        raise ValueError(f"non-standard JSON constant {name}")

    doc = json.loads(cap.out, parse_constant=refuse)  # strict: NaN/Infinity would raise
    b = doc["bags"][0]
    assert b["ticks"] == 498 and b["non_finite_ticks"] == 2
    np.testing.assert_allclose(b["rmse_deg"], np.degrees([0.01, 0.02]), rtol=1e-12)
    assert "a: 2 tick(s) with a non-finite position left out" in cap.err


def test_ticks_whose_torque_the_bag_lacks_are_left_out_of_the_torque_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A recorder that dropped three torque_command messages: the tracking figures keep every
    tick, the torque's are over the ticks that have one (TV over the pairs that both do), never NaN."""
    synthetic_bag(tmp_path / "a", "mcap", (0.01, -0.02), no_torque_at=(10, 11, 250))
    assert analyze([str(tmp_path / "a"), "--format", "json"]) == 0
    cap = capsys.readouterr()
    b = json.loads(cap.out)["bags"][0]
    assert b["ticks"] == 500 and b["ticks_without_torque"] == 3
    np.testing.assert_allclose(b["torque_tv_per_s"], [200.0, 0.0])  # |Δu| = 0.2 each ms, as without the gaps
    assert b["saturation_share"] == [0.0, 1.0]
    assert all(math.isfinite(v) for v in b["torque_power_above_cutoff"])
    assert "a: 3 tick(s) without a torque_command in the bag" in cap.err


def test_window_and_reductions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_bag(tmp_path / "proposed", "mcap", (0.01, 0.01))
    synthetic_bag(tmp_path / "ladrc", "mcap", (0.02, 0.04))
    out = run_json(capsys, str(tmp_path / "proposed"), str(tmp_path / "ladrc"), "--start", "0.1", "--end", "0.2")
    assert out["bags"][0]["ticks"] == 101
    assert out["reductions"][0].startswith(
        "proposed vs ladrc: RMSE of joint 1 decreases 50.0%, RMSE of joint 2 decreases 75.0%"
    )
    assert analyze([str(tmp_path / "proposed"), str(tmp_path / "ladrc"), "--reference", "ladrc"]) == 0
    text = capsys.readouterr().out
    assert "ladrc vs proposed: RMSE of joint 1 increases 100.0%" in text
    for fmt in ("markdown", "csv"):
        assert analyze([str(tmp_path / "proposed"), "--format", fmt]) == 0
        assert "proposed" in capsys.readouterr().out


def test_agrees_with_cdam_sim(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim"
    assert (
        sim(
            [
                "--scenario",
                "experiment",
                "--controller",
                "proposed,ladrc",
                "--duration",
                "0.5",
                "--out",
                str(out),
                "--no-plots",
            ]
        )
        == 0
    )
    capsys.readouterr()
    res = json.loads((out / "results.json").read_text())
    for run in res["runs"]:
        a = run_json(capsys, run["bag"])["bags"][0]
        np.testing.assert_allclose(a["rmse_deg"], run["rmse_deg"], rtol=1e-12)
        np.testing.assert_allclose(a["mae_deg"], run["mae_deg"], rtol=1e-12)
        np.testing.assert_allclose(a["saturation_share"], run["saturation_share"], rtol=1e-12)


def test_records_a_live_closed_loop_and_analyses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with ros_session() as (ctx, executor):
        rec = BagRecorderNode(
            context=ctx,
            parameter_overrides=[Parameter("output_dir", value=str(tmp_path)), Parameter("prefix", value="live")],
        )
        executor.add_node(rec)
        loop = Loop(ctx, executor, "ladrc")
        assert spin_until(executor, lambda: loop.ctrl.count_subscribers("reference_sample") >= 2, 500)
        loop.run(1.0)
        ticks = loop.ctrl.counts["ticks"]

        def all_in() -> bool:
            n = rec.per_topic
            return n["/joint_states"] == loop.plant.steps and n["/reference_sample"] == ticks == n["/torque_command"]

        assert spin_until(executor, all_in, 500), (rec.per_topic, loop.plant.steps, ticks)
        rec.close()
        path = rec.path
    assert path.name.startswith("live_") and (path / "metadata.yaml").is_file()
    with Reader(path) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert (
        counts["/joint_states"] == 1000 and counts["/reference_sample"] == ticks and counts["/torque_command"] == ticks
    )
    assert counts["/controller_state"] > 900 and counts["/reference_trajectory"] >= 1
    got = run_json(capsys, str(path))["bags"][0]
    assert got["ticks"] == ticks
    e = loop.errors_deg(after_s=0.0)  # what the test's own subscriber saw (best effort: maybe one less)
    np.testing.assert_allclose(got["rmse_deg"], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-2)
    assert rec.dropped == 0


def test_recorder_closes_the_bag_on_sigint(tmp_path: Path) -> None:
    domain = process_domain()
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
    cmd = [
        sys.executable,
        "-m",
        "cdam_control.bag_recorder_node",
        "--ros-args",
        "-p",
        f"output_dir:={tmp_path}",
        "-p",
        "topics:=[joint_states]",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("sender", context=ctx)
        pub = node.create_publisher(JointState, "joint_states", 10)
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() == 1, "recorder did not come up"
        time.sleep(1.0)  # the publisher sees the subscription before the subscriber has matched it
        for k in range(300):
            m = JointState()
            set_stamp(m.header.stamp, 1_000_000_000 + k * 1_000_000)
            m.name = list(JOINTS)
            m.position = [0.0, float(k)]
            pub.publish(m)
            time.sleep(0.002)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    (path,) = list(tmp_path.iterdir())
    with Reader(path) as r:
        values = [bag.TYPESTORE.deserialize_cdr(raw, c.msgtype).position[1] for c, _, raw in r.messages()]
    assert values == [float(k) for k in range(300)]
    assert "300 messages, 0 dropped" in out


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"prefix": "../../x"}, "prefix: '../../x' must be a plain name"),
        ({"prefix": ".."}, "prefix: '..' must be a plain name"),
        ({"output_dir": "FILE"}, "is not a directory"),
        ({"queue_size": 0}, "queue_size out of range. Min: 1"),  # it ran unbounded (its descriptor now)
        ({"queue_size": -5}, "queue_size out of range. Min: 1"),
    ],
)
def test_recorder_refuses_paths_it_cannot_use(params: dict[str, Any], message: str, tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("x")
    values = {"output_dir": str(tmp_path / "bags"), **params}
    values = {k: (str(f) if v == "FILE" else v) for k, v in values.items()}
    from rclpy.exceptions import ParameterException

    with ros_session() as (ctx, _), pytest.raises((ValueError, ParameterException), match=message):
        BagRecorderNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    assert not (tmp_path / "x").exists() and not (tmp_path.parent / "x").exists()
    assert not (tmp_path / "bags").exists() or not any((tmp_path / "bags").iterdir())  # no bag begun


def test_recorder_that_cannot_write_stops_and_closes_what_it_has(tmp_path: Path) -> None:
    """A write error (a full disk here): recording stops, the bag is closed with its metadata and
    the messages written so far, and the node asks to exit non-zero."""
    import errno

    with ros_session() as (ctx, executor):
        rec = BagRecorderNode(
            context=ctx,
            parameter_overrides=[
                Parameter("output_dir", value=str(tmp_path)),
                Parameter("topics", value=["joint_states"]),
            ],
        )
        executor.add_node(rec)
        real = rec.writer.write_raw

        def write_raw(topic: str, t: int, raw: bytes) -> None:
            if rec.writer.count >= 5:
                raise OSError(errno.ENOSPC, "No space left on device")
            real(topic, t, raw)

        rec.writer.write_raw = write_raw  # type: ignore[method-assign]
        node = rclpy.create_node("sender", context=ctx)
        executor.add_node(node)
        pub = node.create_publisher(JointState, "joint_states", 10)
        assert spin_until(executor, lambda: pub.get_subscription_count() == 1, 500)
        spin_until(executor, lambda: False, 50)
        for k in range(50):
            m = JointState()
            set_stamp(m.header.stamp, 1_000_000_000 + k * 1_000_000)
            m.name, m.position = list(JOINTS), [0.0, float(k)]
            pub.publish(m)
            spin_until(executor, lambda: False, 2)
        assert spin_until(executor, lambda: rec.exit_code == 1, 500)
        assert "No space left on device" in rec.failure
        rec.on_shutdown()
    assert (rec.path / "metadata.yaml").is_file()
    with Reader(rec.path) as r:
        assert sum(1 for _ in r.messages()) == 5


def test_recorder_stopped_during_start_up_still_closes_its_bag(tmp_path: Path) -> None:
    domain = process_domain()
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
    cmd = [sys.executable, "-m", "cdam_control.bag_recorder_node", "--ros-args", "-p", f"output_dir:={tmp_path}"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not any(tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)  # the bag exists, the node may not have finished starting
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    (path,) = list(tmp_path.iterdir())
    assert (path / "metadata.yaml").is_file(), out
    with Reader(path) as r:
        assert r.message_count == 0


def digest(path: Path) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.rglob("*")) if p.is_file()}


def test_bad_input_one_line_exit_2(tmp_path: Path) -> None:
    synthetic_bag(tmp_path / "good", "mcap", (0.01, 0.01))
    (tmp_path / "plain").mkdir()
    (tmp_path / "file.txt").write_text("hello")
    synthetic_bag(tmp_path / "trunc", "mcap", (0.01, 0.01))
    mcap = next((tmp_path / "trunc").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with bag.BagWriter(tmp_path / "notopic", {"/torque_command": bag.JOINT_STATE}) as w:
        w.write("/torque_command", 1, bag.joint_state(1, JOINTS, effort=[0.0, 0.0]))
    with bag.BagWriter(
        tmp_path / "nooverlap", {"/joint_states": bag.JOINT_STATE, "/reference_sample": bag.JOINT_TRAJECTORY}
    ) as w:
        w.write("/joint_states", 1, bag.joint_state(1, JOINTS, position=[0.0, 0.0]))
        w.write("/reference_sample", 2, bag.reference_sample(2, JOINTS, [0, 0], [0, 0], [0, 0]))
    before = digest(tmp_path)
    cases = [
        ([str(tmp_path / "missing")], "no such file or directory"),
        ([str(tmp_path / "plain")], "not a rosbag2 directory (no metadata.yaml, and not one .mcap file to scan)"),
        ([str(tmp_path / "file.txt")], "not a rosbag2 directory"),
        ([str(tmp_path / "trunc")], "unreadable or truncated bag"),
        ([str(tmp_path / "notopic")], "no 'joint_states' topic"),
        ([str(tmp_path / "nooverlap")], "no 'reference_sample' stamp matches a 'joint_states' stamp"),
        ([str(tmp_path / "good"), "--reference", "other"], "--reference: no bag named 'other'"),
        ([str(tmp_path / "good"), "--start", "5"], "no ticks between --start and --end"),
        ([str(tmp_path / "good"), "--cutoff-hz", "-3"], "--cutoff-hz: a positive frequency"),
        ([str(tmp_path / "good"), "--torque-limit", "0"], "--torque-limit: a positive torque"),
        ([str(tmp_path / "good"), "--torque-limit", "-1"], "--torque-limit: a positive torque"),
        ([str(tmp_path / "good"), str(tmp_path / "sub" / ".." / "good")], "given twice"),
    ]
    for argv, message in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "cdam_control.analysis", *argv], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 2, (argv, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr, (argv, proc.stderr)
        if not any(a.startswith("--") for a in argv) and "missing" not in argv[0]:
            assert Path(argv[0]).name in lines[0]
    assert digest(tmp_path) == before  # input bags are never modified
    assert analyze([str(tmp_path / "good"), "--plot", str(tmp_path / "file.txt")]) == 2


def test_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_bag(tmp_path / "a", "mcap", (0.01, 0.01))
    assert analyze([str(tmp_path / "a"), "--plot", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "comparison.png").stat().st_size > 10_000


@pytest.mark.parametrize("cut", [None, 0.7])
def test_a_bag_never_closed_is_read_by_scanning_its_mcap(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cut: float | None
) -> None:
    """A recorder whose disk filled up (or that was killed) leaves no metadata.yaml, and maybe a
    cut-off MCAP: cdam-analyze reads every complete chunk by scanning, and says so."""
    whole = tmp_path / "whole"
    synthetic_bag(whole, "mcap", (0.01, -0.02), n=9000)
    want = run_json(capsys, str(whole))["bags"][0]
    broken = tmp_path / "broken"
    broken.mkdir()
    mcap = next(whole.glob("*.mcap"))
    data = mcap.read_bytes()
    (broken / mcap.name).write_bytes(data if cut is None else data[: int(cut * len(data))])
    assert analyze([str(broken), "--format", "json"]) == 0
    cap = capsys.readouterr()
    got, err = json.loads(cap.out)["bags"][0], cap.err
    assert "no metadata.yaml" in err
    if cut is None:
        assert {k: v for k, v in got.items() if k not in ("name", "path")} == {
            k: v for k, v in want.items() if k not in ("name", "path")
        }
        assert "(complete)" in err
    else:
        assert 0 < got["ticks"] < want["ticks"]
        assert got["rmse_deg"] == pytest.approx(want["rmse_deg"], rel=1e-6)
