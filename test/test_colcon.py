"""`colcon build` of the package installs what `ros2 run cdam_control <exe>` needs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name("colcon")


@pytest.mark.skipif(not COLCON.exists() and shutil.which("colcon") is None, reason="colcon is not installed")
def test_colcon_build_installs_executables(tmp_path: Path) -> None:
    src = tmp_path / "src" / "cdam_control"
    ignore = shutil.ignore_patterns(
        ".venv", ".git", "build", "install", "log", "out", "__pycache__", "*.egg-info", ".*_cache"
    )
    shutil.copytree(ROOT, src, ignore=ignore)
    colcon = str(COLCON if COLCON.exists() else shutil.which("colcon"))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    proc = subprocess.run(
        [
            colcon,
            "build",
            "--base-paths",
            str(tmp_path / "src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
            "--event-handlers",
            "console_direct-",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    prefix = tmp_path / "install" / "cdam_control"
    exe = prefix / "lib" / "cdam_control" / "cdam-sim"
    assert exe.is_file() and os.access(exe, os.X_OK)
    # every executable the README runs with `ros2 run cdam_control <exe>`, and every console script
    readme = re.findall(r"ros2 run cdam_control ([\w-]+)", (ROOT / "README.md").read_text())
    scripts = re.findall(r'"([\w-]+) = cdam_', (ROOT / "setup.py").read_text())
    assert {"bag_recorder_node", "controller_node", "driver_node"} <= set(readme)
    for name in sorted(set(readme) | set(scripts)):
        exe_n = prefix / "lib" / "cdam_control" / name
        assert exe_n.is_file() and os.access(exe_n, os.X_OK), name
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "cdam_control").is_file()
    assert (prefix / "share" / "cdam_control" / "package.xml").is_file()
    for name in ("controller.yaml", "controller_retuned.yaml", "plant.yaml"):
        assert (prefix / "share" / "cdam_control" / "config" / name).is_file()
    # The installed executable runs from the install space, finding its config through ament.
    run_env = {**env, "AMENT_PREFIX_PATH": str(prefix), "PYTHONPATH": ""}
    site = next((prefix / "lib").glob("python3*/site-packages"))
    run_env["PYTHONPATH"] = str(site)
    out = subprocess.run(
        [
            sys.executable,
            str(exe),
            "--scenario",
            "sim1",
            "--controller",
            "ladrc",
            "--duration",
            "0.05",
            "--no-bags",
            "--no-plots",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=run_env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert "sim1" in out.stdout
