"""``python -m app sim check|snapshot|scenes``: prove the twin works on this machine, save a camera
image (of a drawn scene with ``--seed``), or a contact sheet of drawn scenes."""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from app.cli.output import add_common, emit
from app.config import load_profile
from app.errors import HardwareError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the MuJoCo twin: self-check and snapshots")
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    check = sim_sub.add_parser(
        "check", help="build the twin, move the arm along a short jerk-limited path, grip, render, report"
    )
    add_common(check)
    check.set_defaults(func=run_check)
    snap = sim_sub.add_parser("snapshot", help="save the current wrist-camera image as PNG")
    add_common(snap)
    snap.add_argument("--out", required=True, help="PNG file to write")
    snap.add_argument(
        "--seed", type=int, default=None, help="show drawn scene K of the profile's [randomize] ranges first"
    )
    snap.set_defaults(func=run_snapshot)
    scenes = sim_sub.add_parser(
        "scenes",
        help="contact sheet of drawn scenes K..K+n-1 (from the [randomize] ranges, also when "
        "randomize.per is off), each labelled with its number",
    )
    add_common(scenes)
    scenes.add_argument("--out", required=True, help="PNG file to write")
    scenes.add_argument("--n", type=int, default=16, help="number of scenes (default 16)")
    scenes.add_argument("--seed-base", type=int, default=0, help="first scene number K (default 0)")
    scenes.add_argument("--tile", default="320x240", help="size of one wrist image, WxH (default 320x240)")
    scenes.set_defaults(func=run_scenes)


def run_check(args: argparse.Namespace) -> int:
    from app.cli.sim_check import run_sim_check

    profile = load_profile(args.profile)
    report = run_sim_check(profile)
    lines = [f"sim check on profile {profile.name!r}: {'PASS' if report['ok'] else 'FAIL'}"]
    for name, step in report["steps"].items():
        lines.append(f"  {'ok ' if step['ok'] else 'BAD'} {name:<12} {step['summary']}")
    return emit(args, report, "\n".join(lines))


def run_snapshot(args: argparse.Namespace) -> int:
    from app.sim import build_twin_cell

    profile = load_profile(args.profile)
    t0 = time.perf_counter()
    cell = build_twin_cell(profile)
    try:
        if args.seed is not None:
            cell.show_scene(args.seed)
        frame = cell.camera.latest()
        if frame is None:
            raise HardwareError("the twin camera produced no frame: run `python -m app sim check`")
        image = frame.image
    finally:
        cell.close()
    _write_png(args.out, image)
    result = {
        "ok": True,
        "out": args.out,
        "width_px": image.shape[1],
        "height_px": image.shape[0],
        "scene": args.seed,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    shown = "" if args.seed is None else f" of scene {args.seed}"
    return emit(
        args, result, f"saved {image.shape[1]}x{image.shape[0]} wrist-camera image{shown} to {args.out}"
    )


def _write_png(path: str, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(path, np.ascontiguousarray(rgb[:, :, ::-1])):
        from app.errors import AppError

        raise AppError(f"could not write {path}: check the folder exists and is writable")


def _tile_size(text: str) -> tuple[int, int]:
    from app.errors import AppError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise AppError(f"--tile {text!r} is not WxH: give e.g. 320x240") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise AppError(f"--tile {text!r}: each side must be 16 to 4096 px")
    return w, h


def contact_sheet(images: list[np.ndarray], labels: list[str]) -> np.ndarray:
    """The images in a near-square grid (rows of ceil(sqrt(n))), each labelled in its top-left corner."""
    import cv2

    h, w = images[0].shape[:2]
    cols = int(np.ceil(np.sqrt(len(images))))
    rows = int(np.ceil(len(images) / cols))
    gap = 4
    sheet = np.full((rows * (h + gap) + gap, cols * (w + gap) + gap, 3), 255, dtype=np.uint8)
    scale = max(0.35, h / 480.0)
    for i, (image, label) in enumerate(zip(images, labels, strict=True)):
        tile = np.ascontiguousarray(image).copy()
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        cv2.rectangle(tile, (0, 0), (tw + 6, th + base + 6), (0, 0, 0), thickness=-1)
        cv2.putText(
            tile, label, (3, th + 3), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA
        )
        r, c = divmod(i, cols)
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y : y + h, x : x + w] = tile
    return sheet


def run_scenes(args: argparse.Namespace) -> int:
    from app.errors import AppError
    from app.sim import build_twin_cell

    if not 1 <= args.n <= 256:
        raise AppError(f"--n {args.n}: give 1 to 256 scenes")
    if args.seed_base < 0:
        raise AppError(f"--seed-base {args.seed_base}: scene numbers start at 0")
    profile = load_profile(args.profile)
    size = _tile_size(args.tile)
    t0 = time.perf_counter()
    ks = list(range(args.seed_base, args.seed_base + args.n))
    cell = build_twin_cell(profile, image_size_px=size)
    images = []
    try:
        for k in ks:
            cell.show_scene(k)
            images.append(cell.camera.render_now())
    finally:
        cell.close()
    sheet = contact_sheet(images, [f"scene {k}" for k in ks])
    _write_png(args.out, sheet)
    result = {
        "ok": True,
        "out": args.out,
        "scenes": ks,
        "randomize_per": profile.randomize.per,
        "width_px": sheet.shape[1],
        "height_px": sheet.shape[0],
        "seconds": round(time.perf_counter() - t0, 3),
    }
    return emit(args, result, f"saved a contact sheet of scenes {ks[0]}..{ks[-1]} to {args.out}")
