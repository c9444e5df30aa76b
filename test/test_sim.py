"""cdam-sim end to end: table, results.json, plots, bags; and its refusals."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from cdam_control.bag import TYPESTORE, parse_layout
from cdam_control.controllers import SIGNALS, make_controller
from cdam_control.scenarios import SCENARIOS
from cdam_control.sim import main, simulate
from cdam_control.trajectories import Cycloidal, Sine, Step

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_end_to_end_short_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    rc = main(
        ["--scenario", "sim1,experiment", "--controller", "proposed,ladrc", "--duration", "0.3", "--out", str(out)]
    )
    assert rc == 0
    captured = capsys.readouterr()
    assert "RMSE e1" in captured.out and "proposed vs ladrc" in captured.out
    assert "Traceback" not in captured.err
    res = json.loads((out / "results.json").read_text())
    assert [(r["scenario"], r["controller"]) for r in res["runs"]] == [
        ("sim1", "proposed"),
        ("sim1", "ladrc"),
        ("experiment", "proposed"),
        ("experiment", "ladrc"),
    ]
    assert (out / "sim1.png").stat().st_size > 10_000 and (out / "experiment.png").is_file()
    run = res["runs"][1]
    assert len(run["rmse_deg"]) == 2 and len(run["mae_deg"]) == 2

    # The bag holds the four topics, 300 ticks each, and its errors reproduce the table.
    with Reader(Path(run["bag"])) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        assert topics == {
            "/joint_states": 300,
            "/torque_command": 300,
            "/reference_sample": 300,
            "/motor_states": 300,
            "/controller_state": 300,
        }
        q, qr, stamps_js, stamps_ref = [], [], [], []
        for conn, _, raw in reader.messages():
            msg = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/joint_states":
                assert list(msg.name) == ["joint1", "joint2"]
                q.append(msg.position)
                stamps_js.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            elif conn.topic == "/reference_sample":
                qr.append(msg.points[0].positions)
                stamps_ref.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            elif conn.topic == "/controller_state":
                fields, joints = parse_layout(msg.layout)
                assert fields == list(SIGNALS) and joints == ["joint1", "joint2"]
                assert msg.data.shape == (len(SIGNALS) * 2,)
    assert stamps_js == stamps_ref
    e = np.degrees(np.array(qr) - np.array(q))
    np.testing.assert_allclose(np.sqrt(np.mean(e**2, axis=0)), run["rmse_deg"], rtol=1e-12)
    np.testing.assert_allclose(np.max(np.abs(e), axis=0), run["mae_deg"], rtol=1e-12)


def test_is_deterministic_for_a_seed() -> None:
    def once(seed: int) -> np.ndarray:
        return simulate(SCENARIOS["sim2"], make_controller("ladrc", None, 1e-3, (1.8, 1.8)), 0.2, seed=seed).y

    np.testing.assert_array_equal(once(3), once(3))
    assert not np.array_equal(once(3), once(4))


def test_experiment_quantises_and_delays() -> None:
    run = simulate(SCENARIOS["experiment"], make_controller("ladrc", None, 1e-3, (1.8, 1.8)), 0.05)
    res = SCENARIOS["experiment"].effects.encoder_resolution
    np.testing.assert_allclose(np.round(run.y / res) * res, run.y, atol=1e-12)
    np.testing.assert_allclose(run.u_applied[0], [0.0, 0.0])  # one sample in flight
    current = run.u_applied / 0.18
    np.testing.assert_allclose(np.round(current * 1000), current * 1000, atol=1e-9)  # 1 mA steps


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "sim3"], "--scenario: unknown scenario 'sim3'; accepted: sim1, sim2, experiment"),
        (["--controller", "pid"], "--controller: unknown controller 'pid'; accepted: proposed, ladrc, fntsmc"),
        (["--duration", "0"], "--duration: must be a positive number"),
        (["--duration", "-1"], "--duration: must be a positive number"),
        (["--duration", "nan"], "--duration: must be a positive number"),
        (["--duration", "1e9"], "--duration: 1e+09 s x 12 run(s) needs 3.17e+06 GB for the traces"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv: list[str], message: str, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", *argv, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cdam-sim: error: {message}")
    assert "Traceback" not in proc.stderr


def test_bad_plant_file_exits_2(tmp_path: Path) -> None:
    plant = tmp_path / "plant.yaml"
    plant.write_text("l1: 0.3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", "--plant", str(plant), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing plant parameter(s)" in lines[0] and str(plant) in lines[0]
    plant.write_text("l1: [0.3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", "--plant", str(plant), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "malformed YAML" in proc.stderr and "Traceback" not in proc.stderr


def test_out_that_is_a_file_and_exponent_floats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["--out", str(f), "--duration", "0.05"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"cdam-sim: error: --out: {f} is not a directory"]
    # 3.8e2 is a float to the ROS params parser; the same file means the same to cdam-sim
    text = (
        (CONFIG / "controller_retuned.yaml").read_text().replace("omega_o: [250.0, 380.0]", "omega_o: [2.5e2, 3.8e2]")
    )
    params = tmp_path / "p.yaml"
    params.write_text(text)
    args = ["--params", str(params), "--scenario", "sim1", "--controller", "proposed", "--duration", "0.05"]
    assert main([*args, "--no-bags", "--no-plots", "--out", str(tmp_path / "o")]) == 0


def test_never_overwrites_a_previous_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    args = ["--scenario", "sim1", "--controller", "ladrc", "--duration", "0.05", "--out", str(out)]
    assert main(args) == 0
    before = (out / "results.json").read_bytes()
    assert main(args) == 2
    assert "already holds files" in capsys.readouterr().err
    assert (out / "results.json").read_bytes() == before


def test_references() -> None:
    c = Cycloidal(start=(0.0, 1.0), delta=(1.0, -0.5), period=2.0)
    q, dq, _ddq = c.sample(np.array([0.0, 1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_allclose(q[:, 0], [0.0, 0.5, 1.0, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(q[:, 1], [1.0, 0.75, 0.5, 0.75, 1.0], atol=1e-12)
    np.testing.assert_allclose(dq[[0, 2, 4]], 0.0, atol=1e-12)
    np.testing.assert_allclose(dq[1, 0], 1.0)  # Δq/T·(1 − cos π) = 2Δq/T
    # q̇ and q̈ are the derivatives of q (central differences).
    t = np.linspace(0.1, 5.9, 300)
    for ref in (c, Sine(offset=(0.1, 0.2), amplitude=(0.3, 0.4), period=(1.5, 3.0))):
        d = 1e-6
        _qa, dqa, ddqa = ref.sample(t)
        np.testing.assert_allclose((ref.sample(t + d)[0] - ref.sample(t - d)[0]) / (2 * d), dqa, atol=1e-6)
        np.testing.assert_allclose((ref.sample(t + d)[1] - ref.sample(t - d)[1]) / (2 * d), ddqa, atol=1e-5)
    q, dq, _ = Step(start=(0.0, 0.0), delta=(0.1, 0.2), t_step=0.5).sample(np.array([0.4, 0.6]))
    np.testing.assert_allclose(q, [[0, 0], [0.1, 0.2]])
    with pytest.raises(ValueError, match="period"):
        Cycloidal(start=(0.0, 0.0), delta=(1.0, 1.0), period=0.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("l1: 1.0e10", "plant parameter 'l1' must be at most 5"),
        ("l1: 1.0e300", "plant parameter 'l1' must be at most 5"),
        ("k_s: [1.0e12, 300.0]", "plant parameter 'k_s' must be at most 1e+06"),
    ],
)
def test_a_plant_out_of_any_rig_is_refused(change: str, message: str, tmp_path: Path) -> None:
    """cdam-sim and cdam-tune used to simulate an arm of 1e10 m (and overflow at 1e300 m)."""
    from cdam_control.config import ConfigError
    from cdam_control.model import PlantParams

    key = change.split(":")[0]
    lines = [ln for ln in (CONFIG / "plant.yaml").read_text().splitlines() if not ln.startswith(f"{key}:")]
    plant = tmp_path / "plant.yaml"
    plant.write_text("\n".join([*lines, change]) + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)):
        PlantParams.from_yaml(plant)
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", "--plant", str(plant), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_a_partial_gain_section_is_refused_as_controller_node_refuses_it(tmp_path: Path) -> None:
    """The omega_o lines removed: cdam-sim filled them in from Table 1 and diverged (28 deg / 64 deg)."""
    src = (CONFIG / "controller_tuned.yaml").read_text().splitlines()
    cut = [ln for ln in src if not ln.strip().startswith("omega_o:")]
    assert len(cut) < len(src)
    params = tmp_path / "partial.yaml"
    params.write_text("\n".join(cut) + "\n")
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", "--params", str(params), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "a section given must be complete; missing omega_o" in proc.stderr


def test_the_theta_order_remark_is_only_for_runs_of_the_proposed_controller(tmp_path: Path) -> None:
    def run(controller: str) -> str:
        args = ["--params", "controller.yaml", "--controller", controller, "--scenario", "sim1", "--duration", "0.05"]
        args += ["--no-bags", "--no-plots", "--out", str(tmp_path / controller)]
        proc = subprocess.run(
            [sys.executable, "-m", "cdam_control.sim", *args],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        return proc.stderr

    assert "theta2" in run("proposed") and "theta2" not in run("ladrc")


def test_a_scenario_adds_to_the_plant_files_payload_and_slack(tmp_path: Path) -> None:
    """A plant file's 30 g payload used to be replaced by the scenario's (0 in sim1, identify and
    experiment; 50 g in sim2), and its slack by experiment's."""
    import math

    from cdam_control.model import PlantParams
    from cdam_control.runs import prepare

    base = PlantParams.from_yaml().with_(payload=0.03, slack=(math.radians(0.1), math.radians(0.1)))
    assert prepare(SCENARIOS["sim1"], 0.01, 0, base).plant.params.payload == pytest.approx(0.03)
    assert prepare(SCENARIOS["sim2"], 0.01, 0, base).plant.params.payload == pytest.approx(0.08)
    exp = prepare(SCENARIOS["experiment"], 0.01, 0, base).plant.params
    assert exp.payload == pytest.approx(0.03) and exp.slack == pytest.approx((math.radians(0.35),) * 2)
    lines = [ln for ln in (CONFIG / "plant.yaml").read_text().splitlines() if not ln.startswith(("payload", "slack"))]
    plant = tmp_path / "plant.yaml"
    plant.write_text("\n".join([*lines, "payload: 0.03", "slack: [0.0017, 0.0017]"]) + "\n")
    args = ["--plant", str(plant), "--scenario", "sim2,experiment", "--duration", "0.05", "--no-bags", "--no-plots"]
    proc = subprocess.run(
        [sys.executable, "-m", "cdam_control.sim", *args, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "note: sim2: payload 0.03 kg (plant) + 0.05 kg (scenario)" in proc.stderr
    assert "note: experiment" in proc.stderr and "(plant + scenario)" in proc.stderr


def test_a_held_reference_waits_at_its_first_point() -> None:
    from cdam_control.trajectories import Held

    c = Cycloidal(start=(0.1, -0.2), delta=(0.5, 0.4), period=2.0)
    h = Held(c, hold=3.0)
    t = np.array([0.0, 1.0, 2.999, 3.0, 4.0, 5.5])
    q, dq, ddq = h.sample(t)
    np.testing.assert_allclose(q[:3], [[0.1, -0.2]] * 3)
    assert np.all(dq[:3] == 0.0) and np.all(ddq[:3] == 0.0)
    for a, b in zip(h.sample(t[3:]), c.sample(t[3:] - 3.0), strict=True):
        np.testing.assert_allclose(a, b)
    with pytest.raises(ValueError, match="hold"):
        Held(c, hold=-1.0)


def test_a_scenario_on_a_drawn_rigs_effects() -> None:
    from cdam_control.mujoco_plant import draw_rig

    fx = draw_rig(3).effects
    sc = SCENARIOS["sim2"].with_effects(fx)
    assert sc.effects == fx and sc.payload == SCENARIOS["sim2"].payload and sc.reference == SCENARIOS["sim2"].reference
