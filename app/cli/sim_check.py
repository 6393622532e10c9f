"""The twin self-check behind ``sim check``: kinematics, a jerk-limited path, a grip, a rendered frame.

Each step reports ``ok``, a one-line summary and its figures, so an operator sees at once what works.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from app.cell_factory import guard_arm
from app.config.schema import Profile
from app.control.motion import CartesianMotion
from app.geometry import invert, pose_to_matrix, rotation_angle_between
from app.kinematics import forward

FK_TOL_M = 1e-4
FK_TOL_RAD = 1e-3
PATH_SIDE_M = 0.04


def run_sim_check(profile: Profile) -> dict[str, Any]:
    from app.sim import build_twin_cell

    t0 = time.perf_counter()
    cell = build_twin_cell(profile)
    build_s = time.perf_counter() - t0
    steps: dict[str, dict[str, Any]] = {}
    try:
        steps["kinematics"] = _step(lambda: _check_kinematics(cell, profile))
        steps["path"] = _step(lambda: _check_path(cell, profile))
        steps["gripper"] = _step(lambda: _check_gripper(cell, profile))
        steps["camera"] = _step(lambda: _check_camera(cell))
    finally:
        cell.close()
    ok = all(s["ok"] for s in steps.values())
    return {
        "ok": ok,
        "profile": profile.name,
        "clock": profile.sim.clock,
        "object": profile.scene.object,
        "build_s": round(build_s, 3),
        "total_s": round(time.perf_counter() - t0, 3),
        "steps": steps,
    }


def _step(fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    t0 = time.perf_counter()
    try:
        result = fn()
    except Exception as exc:  # a self-check reports every failure instead of stopping at the first
        result = {"ok": False, "summary": f"{type(exc).__name__}: {exc}"}
    result["seconds"] = round(time.perf_counter() - t0, 3)
    return result


def _check_kinematics(cell, profile: Profile) -> dict[str, Any]:
    """The twin's TCP pose (from its simulated joints) against UR's DH forward kinematics."""
    state = cell.arm.read_state()
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = profile.arm.tcp_offset_m
    expected = forward(state.joints_rad) @ t_flange_tcp
    actual = pose_to_matrix(state.tcp_pose_in_base)
    err_m = float(np.linalg.norm(expected[:3, 3] - actual[:3, 3]))
    err_rad = rotation_angle_between(expected[:3, :3], actual[:3, :3])
    ok = err_m <= FK_TOL_M and err_rad <= FK_TOL_RAD
    return {
        "ok": ok,
        "summary": f"TCP vs UR DH: {err_m * 1000:.4f} mm, {err_rad:.5f} rad",
        "error_m": err_m,
        "error_rad": err_rad,
        "tcp_pose_in_base": state.tcp_pose_in_base.tolist(),
    }


def _check_path(cell, profile: Profile) -> dict[str, Any]:
    """A small square in the tool's x-y plane and back, jerk-limited, through the safety gate."""
    safe = guard_arm(cell.arm, profile)
    motion = CartesianMotion(safe, profile.motion)
    start = cell.arm.read_state().tcp_pose_in_base.copy()
    t_base_tcp = pose_to_matrix(start)
    corners = [(PATH_SIDE_M, 0), (PATH_SIDE_M, PATH_SIDE_M), (0, PATH_SIDE_M), (0, 0)]
    worst_m, cycles, t0 = 0.0, 0, time.perf_counter()
    for dx, dy in corners:
        goal_t = t_base_tcp.copy()
        goal_t[:3, 3] = t_base_tcp[:3, :3] @ np.array([dx, dy, 0.0]) + t_base_tcp[:3, 3]
        goal = start.copy()
        goal[:3] = goal_t[:3, 3]
        result = motion.move_to(goal)
        cycles += result.cycles
        worst_m = max(worst_m, float(result.position_error_m))
        if not result.arrived:
            return {"ok": False, "summary": f"did not arrive at corner {dx, dy}: {result}"}
    wall = time.perf_counter() - t0
    sim_s = cycles * cell.arm.period_s
    final = invert(pose_to_matrix(start)) @ pose_to_matrix(cell.arm.read_state().tcp_pose_in_base)
    back_m = float(np.linalg.norm(final[:3, 3]))
    ok = worst_m <= 1e-3 and back_m <= 1e-3
    return {
        "ok": ok,
        "summary": f"{PATH_SIDE_M * 100:.0f} cm square: worst arrival {worst_m * 1000:.3f} mm, "
        f"{cycles} cycles, real-time factor {sim_s / wall:.1f}x",
        "worst_arrival_error_m": worst_m,
        "cycles": cycles,
        "realtime_factor": sim_s / wall,
        "clamps": safe.clamp_count,
        "refusals": safe.refusal_count,
    }


def _check_gripper(cell, profile: Profile) -> dict[str, Any]:
    """Nothing between the fingers: a full close must report no grip, then open again."""
    t0 = cell.clock.now()
    closed = cell.gripper.move(0.0, profile.gripper.grip_force_n)
    close_s = cell.clock.now() - t0
    opened = cell.gripper.move(profile.gripper.open_width_mm, profile.gripper.grip_force_n)
    ok = (
        (not closed.grip_detected)
        and closed.width_mm < 2.0
        and abs(opened.width_mm - profile.gripper.open_width_mm) < 2.0
    )
    return {
        "ok": ok,
        "summary": f"closed to {closed.width_mm:.1f} mm in {close_s:.2f} s (grip "
        f"{'detected' if closed.grip_detected else 'none'}), opened to {opened.width_mm:.1f} mm",
        "closed_width_mm": closed.width_mm,
        "opened_width_mm": opened.width_mm,
        "close_s": close_s,
    }


def _check_camera(cell) -> dict[str, Any]:
    frame = cell.camera.latest()
    t0 = time.perf_counter()
    n = 0
    while n < 30:
        frame = cell.camera.wait_newer(frame.seq, timeout_s=2.0)
        n += 1
    per_frame_ms = (time.perf_counter() - t0) / n * 1000
    std = float(frame.image.std())
    ok = frame.image.shape == (cell.camera.height_px, cell.camera.width_px, 3) and std > 5.0
    return {
        "ok": ok,
        "summary": f"{frame.image.shape[1]}x{frame.image.shape[0]} frames, pixel std {std:.1f}, "
        f"{per_frame_ms:.2f} ms per frame (incl. physics)",
        "pixel_std": std,
        "ms_per_frame": per_frame_ms,
    }
