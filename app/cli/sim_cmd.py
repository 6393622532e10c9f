"""``python -m app sim check|snapshot``: prove the twin works on this machine, or save a camera image."""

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
    snap.set_defaults(func=run_snapshot)


def run_check(args: argparse.Namespace) -> int:
    from app.cli.sim_check import run_sim_check

    profile = load_profile(args.profile)
    report = run_sim_check(profile)
    lines = [f"sim check on profile {profile.name!r}: {'PASS' if report['ok'] else 'FAIL'}"]
    for name, step in report["steps"].items():
        lines.append(f"  {'ok ' if step['ok'] else 'BAD'} {name:<12} {step['summary']}")
    return emit(args, report, "\n".join(lines))


def run_snapshot(args: argparse.Namespace) -> int:
    import cv2

    from app.sim import build_twin_cell

    profile = load_profile(args.profile)
    t0 = time.perf_counter()
    cell = build_twin_cell(profile)
    try:
        frame = cell.camera.latest()
        if frame is None:
            raise HardwareError("the twin camera produced no frame: run `python -m app sim check`")
        image = frame.image
    finally:
        cell.close()
    if not cv2.imwrite(args.out, np.ascontiguousarray(image[:, :, ::-1])):
        from app.errors import AppError

        raise AppError(f"could not write {args.out}: check the folder exists and is writable")
    result = {
        "ok": True,
        "out": args.out,
        "width_px": image.shape[1],
        "height_px": image.shape[0],
        "seconds": round(time.perf_counter() - t0, 3),
    }
    return emit(args, result, f"saved {image.shape[1]}x{image.shape[0]} wrist-camera image to {args.out}")
