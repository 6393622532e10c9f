"""The twin side of a trial: placing the object anew and the ground truth the errors are measured on.

``TwinScene.of(cell.truth, p0, profile)`` is None on a real cell (no ground truth): there the operator
places the object and the true P0 is unknown. On the twin the true P0 of a placement is the taught P0
carried along with the object: ``T_true = T_obj_new @ inv(T_obj_taught) @ T_p0``.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.grasping.view import KeepClear, PinholeView, draw_in_view
from app.control.p0 import P0
from app.control.scenes import scene_index
from app.geometry import invert, matrix_to_pose, pose_to_matrix, rot_z, yaw_of
from app.hw.contracts import GroundTruth

log = logging.getLogger(__name__)

FINGER_PAD_M = 0.015  # an open finger reaches this far beyond half the opening (the pad and its bar)


class TwinScene:
    def __init__(
        self, truth: GroundTruth, taught_object_pose_in_base: np.ndarray, p0: P0, profile: Profile
    ) -> None:
        self.cell = truth
        self.taught_object = np.asarray(taught_object_pose_in_base, dtype=float)
        self.p0 = p0
        self.profile = profile

    @classmethod
    def of(cls, truth: GroundTruth | None, p0: P0, profile: Profile) -> TwinScene | None:
        """The scene of a cell's ground truth (``cell.truth``); None on the real cell (no truth)."""
        if truth is None:
            return None
        cell = truth
        taught = p0.extra.get("object_pose_in_base") if isinstance(p0.extra, dict) else None
        if taught is None:
            # P0 taught by hand on the twin: the object stood where the profile puts it
            t = np.eye(4)
            t[:3, :3] = rot_z(np.radians(profile.scene.object_yaw_deg))
            t[:3, 3] = [*profile.scene.object_xy_m, float(cell.object_pose_in_base()[2])]
            taught = matrix_to_pose(t)
            log.info("P0 records no object pose: the profile's object place is taken as the taught one")
        return cls(cell, np.asarray(taught, dtype=float), p0, profile)

    def place(self, rng: np.random.Generator, offset_m: float, yaw_range_deg: float) -> dict[str, Any]:
        """Stand the object anew (``trials.placement``): near its taught place (within +- ``offset_m``),
        or anywhere it lies fully inside the camera's view from where the arm is now (the trial's start
        pose: the paper's protocol); turned by up to +- ``yaw_range_deg``. Returns what the log records."""
        where = self.profile.trials.placement
        taught = pose_to_matrix(self.taught_object)
        if where == "view":
            yaw_range = np.radians(yaw_range_deg)
            dyaw = float(rng.uniform(-yaw_range, yaw_range)) if yaw_range > 0 else 0.0
            yaw = yaw_of(taught[:3, :3]) + dyaw
            xy = draw_in_view(
                rng, self.start_view(), self.cell.object_size_m, yaw, self.profile.trials.view_margin_m,
                keep_clear=self.keep_clear(),
            )  # fmt: skip
            offset = xy - taught[:3, 3][:2]
        else:
            offset = rng.uniform(-offset_m, offset_m, size=2) if offset_m > 0 else np.zeros(2)
            yaw_range = np.radians(yaw_range_deg)
            dyaw = float(rng.uniform(-yaw_range, yaw_range)) if yaw_range > 0 else 0.0
            yaw = yaw_of(taught[:3, :3]) + dyaw
        self.cell.place_object(taught[:3, 3][:2] + offset, yaw)
        return self.placement_record(offset, dyaw, where)

    def keep_clear(self) -> KeepClear | None:
        """The clutter the placement keeps the object and the open fingers clear of (None: none shown).

        The disc is the object's (any yaw) or the open fingers' (half the opening plus a pad), whichever
        is wider. A scene drawn per trial is drawn around the placed object and keeps clear by itself."""
        if self.profile.randomize.per == "trial":
            return None
        footprints = self.cell.clutter_footprints()
        if not footprints:
            return None
        size = np.asarray(self.cell.object_size_m, dtype=float)
        g = self.profile.gripper
        opening_m = (
            (float(np.max(size[:2])) + g.open_margin_mm / 1e3)
            if g.open_margin_mm > 0
            else g.open_width_mm / 1e3
        )
        radius = max(float(np.hypot(size[0], size[1])) / 2, opening_m / 2 + FINGER_PAD_M)
        return KeepClear(tuple(footprints), radius)

    def show_trial_scene(self, seed: int, index: int) -> int | None:
        """With ``randomize.per = "trial"``: draw trial ``index``'s scene from (``randomize.seed``, batch
        ``seed``, ``index``) around the placed object and show it; returns the scene index (None: off)."""
        if self.profile.randomize.per != "trial":
            return None
        k = scene_index(seed, index)
        self.cell.show_scene(k)
        return k

    def start_view(self) -> PinholeView:
        """The camera's view from where the arm stands now, with the profile's field of view."""
        cam = self.profile.camera
        return PinholeView(self.cell.camera_pose_in_base(), cam.hfov_deg, cam.width_px, cam.height_px)

    def placement_record(
        self, offset_xy_m: np.ndarray, dyaw_rad: float, where: str = "near"
    ) -> dict[str, Any]:
        placed = np.asarray(self.cell.object_pose_in_base(), dtype=float)
        return {
            "placement": where,
            "object_pose_in_base": placed.tolist(),
            "taught_object_pose_in_base": self.taught_object.tolist(),
            "offset_xy_m": np.asarray(offset_xy_m, dtype=float).tolist(),
            "yaw_offset_rad": float(dyaw_rad),
            "true_p0_pose_in_base": self.true_p0(placed).tolist(),
        }

    def true_p0(self, object_pose_in_base: np.ndarray) -> np.ndarray:
        t = pose_to_matrix(object_pose_in_base) @ invert(pose_to_matrix(self.taught_object)) @ self.p0_matrix
        return matrix_to_pose(t)

    @property
    def p0_matrix(self) -> np.ndarray:
        return pose_to_matrix(self.p0.pose)


def stage_errors(stage: dict[str, Any], true_p0_pose_in_base: np.ndarray | None) -> dict[str, float | None]:
    """Planar (x, y) and height error (m) and yaw error about the tool axis (rad, signed) of the TCP at a
    stage's end against the true P0; None if unknown."""
    pose = stage.get("final_tcp_pose_in_base") or []
    if true_p0_pose_in_base is None or len(pose) != 6:
        return {"planar_error_m": None, "height_error_m": None, "yaw_error_rad": None}
    truth = np.asarray(true_p0_pose_in_base, dtype=float)
    tcp = np.asarray(pose, dtype=float)
    r_truth, r_tcp = pose_to_matrix(truth)[:3, :3], pose_to_matrix(tcp)[:3, :3]
    return {
        "planar_error_m": float(np.hypot(*(tcp[:2] - truth[:2]))),
        "height_error_m": float(tcp[2] - truth[2]),
        "yaw_error_rad": float(yaw_of(r_truth.T @ r_tcp)),
    }


def close_accuracy(
    grasp_stage: dict[str, Any] | None, true_p0_pose_in_base: np.ndarray | None, tolerance_mm: float,
    tolerance_deg: float, yaw_symmetry_deg: float = 360.0,
) -> dict[str, Any] | None:  # fmt: skip
    """The paper's accuracy: as the gripper closes, is the TCP within ``tolerance_mm`` (planar, x and y)
    and ``tolerance_deg`` (yaw about the tool axis) of the true pre-grasp pose of the placed object?

    Planar, because the descent, not vision, sets the height. The yaw error is taken modulo the
    object's grasp symmetry (``yaw_symmetry_deg``: a cube closed 90 deg off is held as at 0; 0 = round,
    any yaw); the raw error is kept beside it. None when unknown: no ground truth (the real cell) or the
    gripper never closed."""
    close = (grasp_stage or {}).get("close_tcp_pose_in_base")
    if true_p0_pose_in_base is None or close is None or len(close) != 6:
        return None
    truth = np.asarray(true_p0_pose_in_base, dtype=float)
    tcp = np.asarray(close, dtype=float)
    position_mm = 1e3 * float(np.hypot(*(tcp[:2] - truth[:2])))
    r_truth, r_tcp = pose_to_matrix(truth)[:3, :3], pose_to_matrix(tcp)[:3, :3]
    raw_deg = float(np.degrees(yaw_of(r_truth.T @ r_tcp)))
    yaw_deg = symmetric_yaw_error_deg(raw_deg, yaw_symmetry_deg)
    return {
        "accurate": position_mm <= tolerance_mm and yaw_deg <= tolerance_deg,
        "position_error_mm": position_mm,
        "yaw_error_deg": yaw_deg,
        "yaw_error_raw_deg": abs(raw_deg),
        "yaw_symmetry_deg": float(yaw_symmetry_deg),
        "tolerance_mm": tolerance_mm,
        "tolerance_deg": tolerance_deg,
    }


def symmetric_yaw_error_deg(error_deg: float, symmetry_deg: float) -> float:
    """|error| to the nearest turn the grasp cannot tell apart (multiples of ``symmetry_deg``; 0: any)."""
    if symmetry_deg <= 0:
        return 0.0
    wrapped = (float(error_deg) + symmetry_deg / 2) % symmetry_deg - symmetry_deg / 2
    return abs(wrapped)
