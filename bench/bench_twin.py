"""Twin speed: rendered frames/s per image size and the fast clock's real-time factor.

    python bench/bench_twin.py --seconds 5

Frames/s covers the whole camera pipeline (kinematics, scene update, render, read-back, flip).
The real-time factor is simulated seconds per wall second with the arm streaming a slow circle
through servo_tcp (analytic IK each period), with and without the camera streaming at camera.fps.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from app.config import load_profile
from app.sim import build_twin_cell

SIZES = ((640, 480), (128, 128), (64, 64))


def render_fps(profile, size: tuple[int, int], seconds: float) -> float:
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        cell.camera.render_now()  # the first call creates the GL context
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            cell.camera.render_now()
            n += 1
        return n / (time.perf_counter() - start)
    finally:
        cell.close()


def streaming_rtf(profile, size: tuple[int, int], sim_seconds: float, camera: bool) -> tuple[float, int]:
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        cell.camera.set_streaming(camera)
        arm, period = cell.arm, cell.arm.period_s
        centre = arm.read_state().tcp_pose_in_base.copy()
        steps = int(sim_seconds / period)
        seq0 = cell.camera.latest().seq if camera else 0
        start = time.perf_counter()
        for k in range(1, steps + 1):
            angle = 2 * np.pi * 0.5 * k * period
            target = centre.copy()
            target[0] += 0.03 * (np.cos(angle) - 1.0)
            target[1] += 0.03 * np.sin(angle)
            arm.servo_tcp(target)
            arm.wait_period()
        wall = time.perf_counter() - start
        frames = cell.camera.latest().seq - seq0 if camera else 0
        return steps * period / wall, frames
    finally:
        cell.close()


def physics_only_rtf(profile, sim_seconds: float) -> float:
    cell = build_twin_cell(profile, image_size_px=(64, 64))
    try:
        start = time.perf_counter()
        cell.clock.sleep(sim_seconds)
        return sim_seconds / (time.perf_counter() - start)
    finally:
        cell.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="wall s per fps figure, sim s per RTF")
    parser.add_argument("--profile", default="sim")
    args = parser.parse_args()
    profile = load_profile(args.profile)
    if profile.sim.clock != "fast":
        raise SystemExit("bench_twin measures the fast clock: use a profile with [sim] clock = 'fast'")
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for size in SIZES:
        target = 200 if size == (640, 480) else 1000
        fps = render_fps(profile, size, args.seconds)
        print(f"render {size[0]}x{size[1]}: {fps:7.0f} frames/s (target >= {target})")
    print(f"physics only (no arm commands, camera idle): RTF {physics_only_rtf(profile, args.seconds):6.1f}")
    rtf, _ = streaming_rtf(profile, (64, 64), args.seconds, camera=False)
    print(f"arm streaming servo_tcp at 500 Hz, camera idle:      RTF {rtf:6.1f}")
    for size in ((64, 64), (640, 480)):
        rtf, frames = streaming_rtf(profile, size, args.seconds, camera=True)
        print(
            f"arm streaming + camera {size[0]}x{size[1]} at {profile.camera.fps:.0f} fps: RTF {rtf:6.1f} "
            f"({frames} frames)"
        )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
