"""The C920-like twin camera (#15): ms per frame of each sensor / lens effect, alone and all together.

    python bench/bench_camera_effects.py --repeats 200

Each effect runs on a rendered twin frame (the home view) through ``CameraEffects.process``: the
figures are the cost on top of rendering. The last lines render whole frames (render + effects)
through the twin camera, the live view's and the collector's frame rate with every effect on.
Timings are the median of ``--repeats`` calls.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from app.config import load_profile
from app.sim import build_twin_cell
from app.sim.camera_effects import CameraEffects, StateHistory, focal_px

SIZES = ((64, 64), (160, 120), (640, 480))  # small renders; the storage size (collection); the live view
# A wrist camera 0.35 m above the table sliding at 0.1 m/s through a 33 ms exposure (C920 indoors)
BLUR_M, BLUR_DEPTH_M = 0.1 * 0.033, 0.35
EFFECTS: dict[str, dict] = {
    "exposure gain 1.3 (locked)": {"exposure_gain": 1.3},
    "auto exposure": {"auto_exposure": True},
    "white balance 4000 K (locked)": {"white_balance_k": 4000.0},
    "auto white balance": {"auto_white_balance": True},
    "motion blur (0.1 m/s, 33 ms)": {"exposure_time_s": 0.033},
    "motion blur, 4x longer": {"exposure_time_s": 0.033},
    "lens distortion k1 -0.1, k2 0.05": {"distortion_k1": -0.1, "distortion_k2": 0.05},
    "read noise 3": {"noise_std": 3.0},
    "read noise 3 + shot noise 0.5": {"noise_std": 3.0, "shot_noise": 0.5},
    "MJPEG quality 80": {"jpeg_quality": 80},
}
ALL = {
    "exposure_gain": 1.3, "auto_exposure": True, "auto_white_balance": True, "white_balance_k": 4000.0,
    "exposure_time_s": 0.033, "distortion_k1": -0.1, "distortion_k2": 0.05, "noise_std": 3.0,
    "shot_noise": 0.5, "jpeg_quality": 80, "sim_latency_s": 0.05,
}  # fmt: skip


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def effect_costs(profile, size: tuple[int, int], repeats: int) -> None:
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        image = cell.camera.render_now()
        fovy = float(cell.physics.model.cam_fovy[cell.physics.idx.camera])
    finally:
        cell.close()
    blur_px = focal_px(size[1], fovy) * BLUR_M / BLUR_DEPTH_M
    print(f"{size[0]}x{size[1]} (blur {blur_px:.1f} px at 0.1 m/s):")
    for name, keys in {**EFFECTS, "all together": ALL}.items():
        effects = CameraEffects(dataclasses.replace(profile.camera, **keys), fovy, 5500.0, seed=0)
        blur = None
        if keys.get("exposure_time_s"):
            blur = np.array([0.0, -blur_px * (4.0 if "longer" in name else 1.0)])
        stamp = [0.0]

        def run(effects=effects, blur=blur, stamp=stamp) -> None:
            stamp[0] += 1 / 30
            effects.process(image, stamp[0], blur)

        print(f"  {name:36s} {median_ms(run, repeats):7.3f} ms")
    rng = np.random.default_rng(0)

    def direct_noise() -> None:  # what the table replaces: float32 normals, scaled, added, clipped
        noisy = image + 3.0 * rng.standard_normal(image.shape, dtype=np.float32)
        np.clip(noisy, 0.0, 255.0, out=noisy).astype(np.uint8)

    print(f"  {'(read noise as float32 normals)':36s} {median_ms(direct_noise, repeats):7.3f} ms")


def whole_frames(profile, size: tuple[int, int], repeats: int, keys: dict) -> float:
    """Frames/s of the twin camera's own render path (kinematics, render, effects), with the base
    joint 0.01 rad further at the exposure's start (a pan: the blur's second camera pose included)."""
    p = dataclasses.replace(profile, camera=dataclasses.replace(profile.camera, **keys))
    cell = build_twin_cell(p, image_size_px=size)
    try:
        camera, physics = cell.camera, cell.physics
        camera.set_streaming(True)
        cell.clock.sleep(0.1)  # fill the state history
        renderer = camera._renderer
        qpos = physics.data.qpos.copy()
        start = qpos.copy()
        start[physics.idx.arm_qpos[0]] -= 0.01  # the camera pans during the exposure
        stamp = [physics.time_s]

        def run() -> None:
            stamp[0] += 1 / 30
            with_blur = start if keys.get("exposure_time_s") else None
            renderer.render(qpos, stamp_s=stamp[0], blur_from=with_blur)

        return 1e3 / median_ms(run, repeats)
    finally:
        cell.close()


def history_push_us(nq: int, repeats: int) -> float:
    history, qpos = StateHistory(nq, 0.2, 0.002), np.zeros(nq)
    t = [0.0]

    def push() -> None:
        t[0] += 0.002
        history.push(t[0], qpos)

    return 1e3 * median_ms(push, repeats * 10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--profile", default="sim")
    args = parser.parse_args()
    profile = load_profile(args.profile)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for size in SIZES:
        effect_costs(profile, size, args.repeats)
    for size in SIZES:
        plain = whole_frames(profile, size, args.repeats, {})
        every = whole_frames(profile, size, args.repeats, ALL)
        print(f"whole frames {size[0]}x{size[1]}: {plain:6.0f} frames/s defaults, {every:6.0f} all effects")
    push_us = history_push_us(30, args.repeats)
    print(f"state history push (latency / exposure on, every control period): {push_us:.1f} us")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
