"""The `sim check` and `sim snapshot` commands, run as an operator would (a subprocess)."""

import json
import subprocess
import sys
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]


def run_app(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_sim_check_json_passes_and_exit_code_agrees():
    proc = run_app("sim", "check", "--json")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["ok"] is True, proc.stdout + proc.stderr
    assert proc.returncode == 0
    steps = result["steps"]
    assert set(steps) == {"kinematics", "path", "gripper", "camera"}
    assert steps["kinematics"]["error_m"] <= 1e-4
    assert steps["path"]["worst_arrival_error_m"] <= 1e-3
    assert steps["gripper"]["closed_width_mm"] < 2.0
    assert steps["camera"]["pixel_std"] > 5.0


def test_sim_check_bad_profile_fails_with_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[motion]\nmax_speed_mps = 9.0\n")
    proc = run_app("sim", "check", "--profile", str(bad), "--json")
    assert proc.returncode == 2
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["ok"] is False and "motion.max_speed_mps" in result["error"]
    assert "motion.max_speed_mps" in proc.stderr


def test_snapshot_writes_a_png_of_the_scene(tmp_path):
    out = tmp_path / "frame.png"
    proc = run_app("sim", "snapshot", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    image = cv2.imread(str(out))
    assert image is not None and image.shape == (480, 640, 3)
    assert image.std() > 5.0  # not a constant image


def test_help_on_every_command():
    proc = run_app("--help")
    assert proc.returncode == 0 and "sim" in proc.stdout
    assert run_app("sim", "check", "--help").returncode == 0
