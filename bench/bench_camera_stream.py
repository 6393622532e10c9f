"""The emulated wrist camera (MJPEG over HTTP) through OpenCV's FFMPEG backend and OpenCvCamera, here.

    python bench/bench_camera_stream.py [--seconds 5] [--fps 30] [--size 640x480]

1. End-to-end latency: a stream server in its own process (as in the UR emulator) sends frames that carry
   their production instant (time.monotonic(), shared by all processes) as a black/white block code;
   OpenCvCamera (camera.source = "url") grabs them. Figures: grab stamp - production (what the dataset's
   frame timestamp lags the scene by), and the rate.
2. The UR emulator with the twin backend: its rendered wrist camera as OpenCvCamera sees it: rate, and the
   frame age a consumer blocked in wait_newer sees (now - grab stamp, what the doctor reports).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from app.config.schema import CameraConfig  # noqa: E402
from app.hw.opencv_camera import OpenCvCamera  # noqa: E402

BITS = 48  # microseconds of time.monotonic(): 8.9 years
GRID = (6, 8)  # rows, columns of code blocks


def encode_time(t_s: float, size: tuple[int, int]) -> np.ndarray:
    width, height = size
    image = np.zeros((height, width, 3), np.uint8)
    value = int(t_s * 1e6)
    bh, bw = height // GRID[0], width // GRID[1]
    for bit in range(BITS):
        if value >> bit & 1:
            r, c = divmod(bit, GRID[1])
            image[r * bh : (r + 1) * bh, c * bw : (c + 1) * bw] = 255
    return image


def decode_time(image: np.ndarray) -> float:
    height, width = image.shape[:2]
    bh, bw = height // GRID[0], width // GRID[1]
    value = 0
    for bit in range(BITS):
        r, c = divmod(bit, GRID[1])
        block = image[r * bh + bh // 4 : (r + 1) * bh - bh // 4, c * bw + bw // 4 : (c + 1) * bw - bw // 4]
        value |= int(block.mean() > 127) << bit
    return value / 1e6


def _serve(address: str, port: int, fps: float, size: tuple[int, int], ready) -> None:
    from app.sim.emulators.camera_stream import MjpegStreamServer

    server = MjpegStreamServer(address, port, fps, lambda: encode_time(time.monotonic(), size)).start()
    ready.send(server.url)
    ready.recv()  # until the parent says stop (or dies)
    server.close()


def summary_ms(values_s: list[float]) -> str:
    a = np.asarray(values_s) * 1e3
    p50, p99 = np.percentile(a, 50), np.percentile(a, 99)
    return f"p50 {p50:.1f} ms, p99 {p99:.1f} ms, max {a.max():.1f} ms (n={a.size})"


def read_frames(url: str, fps: float, size: tuple[int, int], seconds: float, decode: bool) -> dict:
    cfg = CameraConfig(source="url", device=url, width_px=size[0], height_px=size[1], fps=fps)
    latency, ages, seqs = [], [], []
    with OpenCvCamera(cfg) as camera:
        frame = camera.wait_newer(0, 5.0)
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            frame = camera.wait_newer(frame.seq, 2.0)
            ages.append(time.monotonic() - frame.timestamp_s)
            seqs.append((frame.seq, frame.timestamp_s))
            if decode:
                latency.append(frame.timestamp_s - decode_time(frame.image))
        mode = camera.health().mode
    rate = (seqs[-1][0] - seqs[0][0]) / (seqs[-1][1] - seqs[0][1])
    return {"mode": mode, "rate": rate, "ages": ages, "latency": latency}


def bench_latency(args: argparse.Namespace, size: tuple[int, int]) -> None:
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve, args=("127.0.0.61", 8081, args.fps, size, child), daemon=True)
    proc.start()
    url = parent.recv()
    try:
        result = read_frames(url, args.fps, size, args.seconds, decode=True)
    finally:
        parent.send("stop")
        proc.join(5)
    rate = result["rate"]
    print(f"1. coded stream {result['mode']} at {args.fps:g} fps: {rate:.2f} fps over {args.seconds:g} s")
    print(f"   grab stamp - production (latency): {summary_ms(result['latency'])}")
    print(f"   frame age in wait_newer: {summary_ms(result['ages'])}")


def bench_twin_emulator(args: argparse.Namespace, size: tuple[int, int]) -> None:
    from app.sim.emulators.ur_launch import UREmulatorProcess

    extra = ("--camera-fps", str(args.fps), "--camera-size", f"{size[0]}x{size[1]}")
    with UREmulatorProcess("127.0.0.62", backend="twin", extra_args=extra) as emulator:
        result = read_frames(emulator.camera_url, args.fps, size, args.seconds, decode=False)
        late = emulator.state()
    print(f"2. UR emulator twin camera {result['mode']}: {result['rate']:.2f} fps over {args.seconds:g} s")
    print(f"   frame age in wait_newer: {summary_ms(result['ages'])}")
    print(f"   emulator controller cycles late: {late['late_cycles']} (max {late['max_late_ms']:.1f} ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--size", default="640x480")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    bench_latency(args, size)
    bench_twin_emulator(args, size)


if __name__ == "__main__":
    main()
