"""Where an object lies fully inside the wrist camera's view: the paper's trial placement.

The paper places the object "anywhere in the camera's field of view" of the start pose. Here that
region is computed, not hand-set: a placement (x, y, yaw) counts when every corner of the object's box,
grown by a margin, projects inside the image of a pinhole camera with the profile's horizontal field of
view, seen from the camera's pose at the trial's start. Drawing x, y uniformly over the footprint of the
view on the table and keeping only placements inside gives a uniform draw over that region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.schema import Profile
from app.errors import ConfigError
from app.geometry import rot_z

MAX_DRAWS = 2000


@dataclass(frozen=True)
class PinholeView:
    """A camera pose (4x4, MuJoCo's convention: looks along -z, image y up) and its image."""

    camera_in_base: np.ndarray
    hfov_deg: float
    width_px: int
    height_px: int

    @property
    def focal_px(self) -> float:
        return (self.width_px / 2) / float(np.tan(np.radians(self.hfov_deg) / 2))

    def project(self, points_in_base: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates (u right, v down) of (N, 3) points; NaN for points behind the camera."""
        r, t = self.camera_in_base[:3, :3], self.camera_in_base[:3, 3]
        p = (np.asarray(points_in_base, dtype=float) - t) @ r  # rows: points in the camera frame
        depth = -p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.width_px / 2 + self.focal_px * p[:, 0] / depth
            v = self.height_px / 2 - self.focal_px * p[:, 1] / depth
        out = np.stack([u, v], axis=1)
        out[depth <= 1e-6] = np.nan
        return out

    def sees_all(self, points_in_base: np.ndarray) -> bool:
        uv = self.project(points_in_base)
        if not np.all(np.isfinite(uv)):
            return False
        return bool(
            np.all(
                (uv[:, 0] >= 0) & (uv[:, 0] <= self.width_px) & (uv[:, 1] >= 0) & (uv[:, 1] <= self.height_px)
            )
        )

    def footprint_box(self, table_z_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The (x, y) bounding box of where the image corners' rays meet the plane z = ``table_z_m``."""
        r, t = self.camera_in_base[:3, :3], self.camera_in_base[:3, 3]
        half_w, half_h = self.width_px / 2, self.height_px / 2
        hits = []
        for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            ray = r @ np.array([su * half_w / self.focal_px, sv * half_h / self.focal_px, -1.0])
            if ray[2] >= -1e-6:
                raise ConfigError(
                    "the camera's view does not meet the table from the start pose (it looks above the "
                    "horizon): lower the start height or the camera tilt, or place with trials.placement "
                    "= 'near'"
                )
            hits.append(t[:2] + ray[:2] * (table_z_m - t[2]) / ray[2])
        pts = np.array(hits)
        return pts.min(axis=0), pts.max(axis=0)


def object_corners(xy_m: np.ndarray, yaw_rad: float, size_m: np.ndarray, margin_m: float) -> np.ndarray:
    """The 8 corners (base frame) of an upright object's box on the table, grown by ``margin_m``."""
    half = np.asarray(size_m, dtype=float) / 2 + np.array([margin_m, margin_m, 0.0])
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (0, 2)], dtype=float)
    local = signs * np.array([half[0], half[1], half[2]])  # z from the table (0) to the top (2 * half)
    return local @ rot_z(yaw_rad).T + np.array([xy_m[0], xy_m[1], 0.0])


def draw_in_view(
    rng: np.random.Generator, view: PinholeView, size_m: np.ndarray, yaw_rad: float, margin_m: float,
    table_z_m: float = 0.0, keep_clear: KeepClear | None = None,
) -> np.ndarray:  # fmt: skip
    """An (x, y) drawn uniformly over where the object (at ``yaw_rad``) lies fully inside the view and,
    with ``keep_clear``, where the disc it needs (the object and the open fingers) meets no clutter."""
    lo, hi = view.footprint_box(table_z_m)
    for _ in range(MAX_DRAWS):
        xy = rng.uniform(lo, hi)
        if keep_clear is not None and not keep_clear.clear_at(xy):
            continue
        corners = object_corners(xy, yaw_rad, size_m, margin_m)
        corners[:, 2] += table_z_m
        if view.sees_all(corners):
            return xy
    clutter = f" clear of the {len(keep_clear.footprints)} clutter items" if keep_clear else ""
    raise ConfigError(
        f"no place on the table keeps the object ({np.round(np.asarray(size_m) * 1e3).tolist()} mm) fully "
        f"inside the camera's view from the start pose{clutter} after {MAX_DRAWS} draws: raise "
        "trials.start_height_m, lower trials.view_margin_m or the clutter count, or place with "
        "trials.placement = 'near'"
    )


@dataclass(frozen=True)
class KeepClear:
    """Placements whose disc of ``radius_m`` (the object and the open fingers around it) stays ``gap_m``
    clear of every clutter footprint (x, y, radius): a grasp that lands its fingers on a neighbour fails
    for the scene's sake, not vision's."""

    footprints: tuple[tuple[float, float, float], ...]
    radius_m: float
    gap_m: float = 0.005

    def clear_at(self, xy_m: np.ndarray) -> bool:
        for x, y, r in self.footprints:
            if float(np.hypot(xy_m[0] - x, xy_m[1] - y)) < self.radius_m + r + self.gap_m:
                return False
        return True


def camera_in_flange(mount_offset_m: np.ndarray, tilt_deg: float) -> np.ndarray:
    """4x4 pose of the wrist camera in the flange frame, as the twin mounts it (``app/sim/mjcf_arm.py``):
    at ``mount_offset_m``, image x along flange x, looking along the tool axis turned by ``tilt_deg``
    toward it; MuJoCo's camera convention (looks along its -z)."""
    off = np.asarray(mount_offset_m, dtype=float)
    toward = -np.sign(off[1]) if abs(off[1]) > 1e-9 else 1.0
    t = np.radians(tilt_deg)
    view = np.array([0.0, toward * np.sin(t), np.cos(t)])
    x_axis = np.array([1.0, 0.0, 0.0])
    y_axis = np.cross(-view, x_axis)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x_axis, y_axis, -view])
    out[:3, 3] = off
    return out


def view_from_tcp(profile: Profile, tcp_pose_in_base: np.ndarray) -> PinholeView:
    """The camera's view with the TCP at ``tcp_pose_in_base``, from the profile alone (mount, TCP offset,
    field of view): what a trial's start pose sees, before the arm is there."""
    from app.geometry import pose_to_matrix

    flange_tcp = np.eye(4)
    flange_tcp[:3, 3] = profile.arm.tcp_offset_m
    cam = profile.camera
    camera = (
        pose_to_matrix(tcp_pose_in_base)
        @ np.linalg.inv(flange_tcp)
        @ camera_in_flange(np.asarray(cam.mount_offset_m), cam.mount_tilt_deg)
    )
    return PinholeView(camera, cam.hfov_deg, cam.width_px, cam.height_px)
