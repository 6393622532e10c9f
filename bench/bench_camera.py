"""Camera grabber frame age and RG6 status round trip, on this machine.

    python bench/bench_camera.py [--seconds 5] [--reads 1000]

1. A 640x480 MJPG video file replayed by OpenCvCamera at 30 fps: the frame age (now - capture stamp) seen by
   a consumer blocked in wait_newer, and by a 100 Hz control loop that samples latest().
2. The RG6 driver against the emulator process on loopback: the round trip of one status-block read
   (FC3, 18 registers) through pymodbus, and the time of a 160 -> 40 mm grip on a 40 mm object.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from app.config.schema import CameraConfig, GripperConfig  # noqa: E402
from app.hw.opencv_camera import OpenCvCamera  # noqa: E402
from app.hw.rg6 import RG6Gripper  # noqa: E402


def percentiles_ms(values_s: list[float]) -> str:
    a = np.asarray(values_s) * 1000.0
    p50, p99 = np.percentile(a, 50), np.percentile(a, 99)
    return f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {a.max():.2f} ms (n={a.size})"


def make_video(path: Path, frames: int = 90) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    rng = np.random.default_rng(0)
    for i in range(frames):
        image = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
        cv2.putText(image, str(i), (50, 240), cv2.FONT_HERSHEY_SIMPLEX, 4, (255, 255, 255), 8)
        writer.write(image)
    writer.release()


def bench_camera(seconds: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "bench.avi"
        make_video(video)
        cfg = CameraConfig(source="file", device=str(video), fps=30.0)
        with OpenCvCamera(cfg, loop=True) as cam:
            ages_wait, seq = [], cam.wait_newer(0, 5.0).seq
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                frame = cam.wait_newer(seq, 2.0)
                ages_wait.append(time.monotonic() - frame.timestamp_s)
                seq = frame.seq
            ages_poll, skipped_start = [], cam.latest().seq
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ages_poll.append(time.monotonic() - cam.latest().timestamp_s)
                time.sleep(0.01)
            delivered = cam.latest().seq - skipped_start
            print(f"camera file source 640x480 MJPG at 30 fps ({cam.health().mode})")
            print(f"  frame age at wait_newer return: {percentiles_ms(ages_wait)}")
            print(f"  frame age seen by a 100 Hz loop via latest(): {percentiles_ms(ages_poll)}")
            print(f"  frames delivered in {seconds:g} s: {delivered} ({delivered / seconds:.1f} fps)")


def bench_rg6(reads: int) -> None:
    command = [sys.executable, "-m", "app.sim.emulators.rg6_main", "--port", "0", "--object-width-mm", "40"]
    proc = subprocess.Popen(
        command, cwd=REPO_ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    try:
        port = json.loads(proc.stdout.readline())["port"]
        gripper = RG6Gripper(GripperConfig(host="127.0.0.1", port=port))
        gripper.connect()
        times = []
        for _ in range(reads):
            t0 = time.perf_counter()
            gripper.read_status()
            times.append(time.perf_counter() - t0)
        print(
            f"RG6 status read round trip (pymodbus FC3 x18 regs, loopback emulator): {percentiles_ms(times)}"
        )
        t0 = time.perf_counter()
        state = gripper.move(30.0, 40.0)
        grip_s = time.perf_counter() - t0
        print(
            f"RG6 grip 160 -> 40 mm object (real-time emulator): {grip_s:.3f} s, "
            f"width {state.width_mm:.1f} mm, grip detected {state.grip_detected}"
        )
        gripper.close()
    finally:
        proc.stdin.close()
        proc.wait(timeout=5)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--reads", type=int, default=1000)
    args = parser.parse_args()
    bench_camera(args.seconds)
    bench_rg6(args.reads)


if __name__ == "__main__":
    main()
