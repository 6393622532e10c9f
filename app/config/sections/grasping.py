"""[teach], [controller], [trials]: P0, coarse-to-fine grasping and the grasp trials, the sections the
trained models are used under (app/workflows/p0_store.py, app/control/grasping, app/control/trials).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.config.fields import choice, num, text


@dataclass(frozen=True)
class TeachConfig:
    """[teach]: P0, the pre-grasp pose (app/workflows/p0_store.py)."""

    pregrasp_height_m: float = num(0.12, 0.01, 0.5, "--from-object: TCP this far above the object origin")
    grasp_depth_m: float = num(0.12, 0.0, 0.5, "descend this far below P0 before closing")
    yaw_offset_deg: float = num(0.0, -180.0, 180.0, "--from-object: tool yaw relative to the object's")


@dataclass(frozen=True)
class ControllerConfig:
    """[controller]: coarse-to-fine grasping (app/control/grasping/controller.py)."""

    coarse_family: str = choice("cone", ("cone", "cone-rot"), "model family of the coarse approach")
    refine_family: str = choice("planar", ("planar", "planar-rot"), "model family of the refinement")
    safety_height_m: float = num(
        0.12, 0.0, 2.0, "visual servoing keeps the TCP above this base height (paper: 0.16 m); below P0"
    )
    coarse_dz_tolerance_m: float = num(0.008, 0.0005, 0.1, "coarse ends when the predicted |dz| is below")
    coarse_timeout_s: float = num(15.0, 0.1, 600.0, "coarse approach time limit (cell clock)")
    coarse_speed_mps: float = num(0.06, 0.001, 1.0, "TCP speed cap of the coarse servo")
    refine_tolerance_m: float = num(0.002, 1e-4, 0.05, "refinement ends when |dx, dy| stays below")
    refine_tolerance_deg: float = num(2.0, 0.01, 45.0, "... and |dyaw| (planar-rot) stays below")
    refine_consecutive: int = num(3, 1, 1000, "for this many consecutive frames")
    refine_timeout_s: float = num(8.0, 0.1, 600.0, "refinement time limit (cell clock)")
    refine_speed_mps: float = num(0.03, 0.001, 1.0, "TCP speed cap of the refinement servo")
    refine_on_limit: str = choice("fail", ("fail", "grasp"), "at the refinement limit: fail or grasp")
    rot_speed_radps: float = num(0.5, 0.01, 3.14, "tool rotation speed cap while servoing")
    fusion: bool = field(default=False, metadata={"doc": "Kalman-fuse predictions (constant target)"})
    stale_timeout_s: float = num(1.0, 0.01, 60.0, "stale camera frames pause the servo this long, then stop")
    label_margin_fraction: float = num(0.25, 0.0, 10.0, "sanity check: label range widened by this share")
    label_margin_m: float = num(0.005, 0.0, 1.0, "... and by at least this per axis")
    label_margin_deg: float = num(15.0, 0.0, 180.0, "... and the rotation range by this")
    box_half_side_m: float = num(0.08, 0.005, 1.0, "servo targets stay within this of P0 in x and y")
    box_above_p0_m: float = num(0.2, 0.01, 2.0, "... and at most this far above P0")
    descend_speed_mps: float = num(0.05, 0.001, 0.5, "grasp descent, lift and release speed cap")
    lift_m: float = num(0.08, 0.0, 0.5, "lift after closing, before verifying")
    close_width_mm: float = num(0.0, 0.0, 160.0, "close toward this width; the grip stops on the object")
    hold_s: float = num(0.5, 0.0, 30.0, "success: the object stays held this long after the lift")
    success_lift_m: float = num(0.05, 0.0, 0.5, "twin success: object raised at least this")
    finger_tolerance_m: float = num(0.02, 0.001, 0.2, "twin success: object centre near the TCP axis")
    grip_width_tolerance_mm: float = num(10.0, 0.1, 160.0, "gripper success: width near the object's")
    verifier: str = choice("auto", ("auto", "twin", "gripper"), "auto: twin ground truth on the twin")
    inference_threads: int = num(1, 0, 64, "torch threads while servoing (batch of one); 0 = leave as is")


@dataclass(frozen=True)
class TrialsConfig:
    """[trials]: grasp trials (app/control/trials/runner.py); the paper's protocol."""

    start_height_m: float = num(0.12, 0.0, 0.5, "each trial starts this far above P0")
    start_offset_m: float = num(0.02, 0.0, 0.3, "random start offset up to +- this in x and y")
    object_offset_m: float = num(0.02, 0.0, 0.3, "twin: random object offset from its taught place, +- x, y")
    yaw_range_deg: float = num(0.0, 0.0, 180.0, "twin: random object yaw within +- this (--yaw-range)")
    placement: str = choice(
        "near",
        ("near", "view"),
        "twin: near: object within +- object_offset_m of its taught place; view: uniform over where it "
        "lies fully inside the camera's view from the start pose (the paper's protocol)",
    )
    view_margin_m: float = num(0.005, 0.0, 0.1, "view placement: the object keeps this far inside the view")
    accuracy_mm: float = num(5.0, 0.1, 100.0, "accurate: TCP within this of the true pre-grasp pose at close")
    accuracy_deg: float = num(5.0, 0.1, 180.0, "... and within this of its yaw")
    object_width_mm: float = num(0.0, 0.0, 160.0, "gripper verifier: expected grip width (0 = any grip)")
    transit_speed_mps: float = num(0.15, 0.001, 1.0, "moves between trials (start, return)")
    seed: int = num(0, 0, 2**31 - 1)
    log_dir: str = text("trials", "default folder of trial logs and batch summaries")
