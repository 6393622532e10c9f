"""Shared set-up for the collection tests: a small-family twin profile and a taught P0."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from app.cli import main

REPO = Path(__file__).resolve().parents[1]

# Small families so a test collects a few hundred samples in seconds; everything else is the twin's
# default profile (fast clock).
SMALL_PROFILE = """
name = "collect-test"
kind = "sim"
description = "twin with small collection families (tests)"

[sim]
clock = "{clock}"

[collect]
{collect_top}

[scene]
object = "cube"

[camera]
width_px = 160
height_px = 120

[collect.planar]
side_m = 0.03
rows = 3
speed_mps = 0.05
samples = 120

[collect.planar_rot]
side_m = 0.03
rows = 2
speed_mps = 0.05
rot_speed_radps = 0.6
yaw_range_deg = 20.0
yaw_sweep_m = 0.025
samples = 120

[collect.cone]
side_m = 0.03
grid = 2
heights = 2
height_min_m = 0.01
height_max_m = 0.03
speed_mps = 0.06
samples = 120

[collect.cone_rot]
side_m = 0.03
grid = 2
heights = 2
height_min_m = 0.01
height_max_m = 0.03
speed_mps = 0.06
rot_speed_radps = 0.6
yaw_range_deg = 20.0
yaw_steps = 3
samples = 120
"""


def write_profile(
    folder: Path, clock: str = "fast", collect_top: str = "", name: str = "collect_test"
) -> Path:
    """The small-family profile; ``collect_top``: extra lines for its [collect] table."""
    path = folder / f"{name}.toml"
    path.write_text(SMALL_PROFILE.format(clock=clock, collect_top=collect_top))
    return path


def teach(profile_path: Path, data_root: Path, obj: str = "cube") -> dict:
    """Teach P0 from the twin's object pose through the CLI (in-process); returns the CLI's JSON."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["teach", "--profile", str(profile_path), "--object", obj, "--from-object",
                     "--data-root", str(data_root), "--json"])  # fmt: skip
    assert code == 0, out.getvalue()
    return json.loads(out.getvalue().strip().splitlines()[-1])


def collect_argv(profile_path: Path, data_root: Path, family: str, samples: int, out: Path) -> list[str]:
    return ["collect", "--profile", str(profile_path), "--object", "cube", "--family", family, "--samples",
            str(samples), "--out", str(out), "--data-root", str(data_root), "--json"]  # fmt: skip


def start_cli(argv: list[str]) -> subprocess.Popen:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "app", *argv],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def label_lines(dataset_dir: Path) -> int:
    try:
        return (dataset_dir / "labels.jsonl").read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def wait_for_lines(proc: subprocess.Popen, dataset_dir: Path, at_least: int, timeout_s: float = 60.0) -> int:
    """Poll until the dataset lists ``at_least`` samples (or the process ends); returns the count."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        count = label_lines(dataset_dir)
        if count >= at_least or proc.poll() is not None:
            return count
        time.sleep(0.005)
    raise AssertionError(f"no {at_least} samples within {timeout_s} s in {dataset_dir}")


def last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])
