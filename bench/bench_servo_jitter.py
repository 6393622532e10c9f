"""Period jitter of a 500 Hz servo loop (arm.servo_tcp + arm.wait_period) on the real-time twin.

Streams a slow circle (2 cm radius) for ``--seconds`` with the camera streaming in its own thread and
prints p50/p99/max of |period - 2 ms| measured on the wall clock between wait_period returns.

    python bench/bench_servo_jitter.py --seconds 30
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from app.config import load_profile
from app.sim import build_twin_cell


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--profile", default="sim")
    parser.add_argument("--no-camera", action="store_true", help="do not stream the camera")
    args = parser.parse_args()

    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    profile = load_profile(args.profile)
    profile = dataclasses.replace(profile, sim=dataclasses.replace(profile.sim, clock="realtime"))
    cell = build_twin_cell(profile)
    try:
        cell.camera.set_streaming(not args.no_camera)
        period = cell.arm.period_s
        centre = cell.arm.read_state().tcp_pose_in_base.copy()
        n = int(args.seconds / period)
        stamps = np.empty(n + 1)
        cell.arm.wait_period()
        stamps[0] = time.perf_counter()
        for k in range(1, n + 1):
            angle = 2 * np.pi * 0.25 * k * period  # a quarter turn per second: 0.03 m/s
            target = centre.copy()
            target[0] += 0.02 * (np.cos(angle) - 1.0)
            target[1] += 0.02 * np.sin(angle)
            cell.arm.servo_tcp(target)
            cell.arm.wait_period()
            stamps[k] = time.perf_counter()
        frames = cell.camera.latest().seq
        overruns = cell.clock.overruns
    finally:
        cell.close()
    error_ms = np.abs(np.diff(stamps) - period) * 1e3
    print(
        f"servo loop {n} periods of {period * 1e3:.1f} ms over {args.seconds:.0f} s "
        f"(camera {'off' if args.no_camera else 'streaming'}, {frames} frames)"
    )
    print(
        f"period error ms: p50 {np.percentile(error_ms, 50):.3f}  p99 {np.percentile(error_ms, 99):.3f}  "
        f"max {error_ms.max():.3f}  (target p99 <= 0.5)"
    )
    print(f"periods late by more than 1 ms: {int(np.sum(error_ms > 1.0))}; stepper resyncs: {overruns}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
