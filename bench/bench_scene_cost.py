"""What the realistic twin scene (#15) costs per frame, and one ``show_scene`` call.

    python bench/bench_scene_cost.py [--frames 40] [--json]

Milliseconds per wrist frame (``render_now``: kinematics, scene update, render, read-back, the camera
pipeline) at 64x64, the size collection stores and renders, and at the camera's 640x480, for the
default scene and each realism feature on top of it, then all of them together. The arm stands at home
(the object in the middle of the view). Each figure is the median of ``--frames`` renders, the fastest
of ``--repeats`` rounds over all cases (the machine is shared: the fastest round is the cost itself).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.config import load_profile
from app.sim import build_twin_cell

SIZES = ((64, 64), (640, 480))
ALL = {"shadows": True, "table_texture": "wood", "clutter_count": 4, "light_count": 3, "object_label": True}
CASES: list[tuple[str, dict, dict]] = [  # name, [scene] changes, model tweaks (fill shadows, table quads)
    ("default", {}, {}),
    ("+ shadows, 256 map", {"shadows": True, "shadow_size_px": 256}, {}),
    ("+ shadows, 512 map", {"shadows": True, "shadow_size_px": 512}, {}),
    ("+ shadows, 1024 map", {"shadows": True, "shadow_size_px": 1024}, {}),
    ("+ shadows, 2048 map", {"shadows": True, "shadow_size_px": 2048}, {}),
    ("+ textured table (wood)", {"table_texture": "wood"}, {}),
    ("+ clutter 4", {"clutter_count": 4}, {}),
    ("+ 3 lights", {"light_count": 3}, {}),
    ("+ 3 lights, shadows 512 (key light)", {"light_count": 3, "shadows": True, "shadow_size_px": 512}, {}),
    (
        "+ 3 lights, shadows 512 (all three)",
        {"light_count": 3, "shadows": True, "shadow_size_px": 512},
        {"fills": 1},
    ),
    ("+ shadows 512, boxes in 16x16 quads", {"shadows": True, "shadow_size_px": 512}, {"numquads": 16}),
    ("everything, shadows 512", {**ALL, "shadow_size_px": 512}, {}),
    ("everything, shadows 1024", {**ALL, "shadow_size_px": 1024}, {}),
]


def frame_ms(profile, size: tuple[int, int], frames: int, tweaks: dict) -> float:
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        model = cell.physics.model
        if tweaks.get("fills"):
            model.light_castshadow[:] = 1
        if "numquads" in tweaks:  # read when a renderer is made: before the first frame
            model.vis.quality.numquads = tweaks["numquads"]
        for _ in range(3):  # the first call creates the GL context and uploads the textures
            cell.camera.render_now()
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            cell.camera.render_now()
            times.append(time.perf_counter() - t0)
        return 1000.0 * statistics.median(times)
    finally:
        cell.close()


def show_scene_ms(profile, size: tuple[int, int], scenes: int) -> tuple[float, float]:
    """Median time of ``show_scene(k)`` alone, and of it plus the next frame (the texture re-upload)."""
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        cell.camera.render_now()
        alone, with_frame = [], []
        for k in range(scenes):
            t0 = time.perf_counter()
            cell.show_scene(k)
            t1 = time.perf_counter()
            cell.camera.render_now()
            t2 = time.perf_counter()
            alone.append(t1 - t0)
            with_frame.append(t2 - t0)
        return 1000.0 * statistics.median(alone), 1000.0 * statistics.median(with_frame)
    finally:
        cell.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3, help="rounds over all cases; the fastest counts")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    base = load_profile("sim")
    best: dict[str, list[float]] = {}
    for _ in range(args.repeats):  # rounds, not back-to-back repeats: a busy spell hits every case alike
        for name, changes, tweaks in CASES:
            profile = base.with_overrides({"scene": changes}, "bench_scene_cost") if changes else base
            ms = [frame_ms(profile, size, args.frames, tweaks) for size in SIZES]
            best[name] = [min(a, b) for a, b in zip(best.get(name, ms), ms, strict=True)]
    rows = [{"case": n, "ms_64x64": round(v[0], 2), "ms_640x480": round(v[1], 2)} for n, v in best.items()]
    print("| scene | ms/frame 64x64 | ms/frame 640x480 |\n|---|---|---|")
    for row in rows:
        print(f"| {row['case']} | {row['ms_64x64']:.2f} | {row['ms_640x480']:.2f} |")
    scenes = {}
    for size in SIZES:
        alone, with_frame = min(show_scene_ms(base, size, args.scenes) for _ in range(args.repeats))
        scenes[f"{size[0]}x{size[1]}"] = {
            "show_scene_ms": round(alone, 2),
            "with_next_frame_ms": round(with_frame, 2),
        }
        print(f"show_scene at {size[0]}x{size[1]}: {alone:.2f} ms, with the next frame {with_frame:.2f} ms")
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"machine: {os.cpu_count()} CPU cores, no GPU (software EGL, Mesa llvmpipe); load {load}")
    if args.json:
        print(json.dumps({"rows": rows, "show_scene": scenes}))


if __name__ == "__main__":
    main()
