"""Trajectory families around P0 as pure geometry: straight capture segments between waypoints.

Every waypoint is an *offset* from P0 ``[dx, dy, dz, dyaw]``: a translation along the base axes (m) and an
in-plane rotation about the tool z axis (rad). With the tool pointing down the base x-y plane is the
tool's image plane, so "height fixed" means dz = 0 exactly. Each straight piece between two waypoints
is one *segment* (its id is stored with every sample); the collector captures frames continuously
while the arm runs a segment and moves without capturing to a segment's start when it is not there.

- planar (2-DOF): a zig-zag over the square of side ``side_m`` centred on P0.
- planar-rot (3-DOF): the same zig-zag with the yaw a triangle wave of the path length (its period
  is not a multiple of the row length, and each pass starts the wave at another phase, so yaw does not
  follow position).
- cone (3-DOF): start poses on a grid over the square at several heights above P0, each followed by a
  straight approach to P0 (Johns 2021: straight lines toward the bottleneck); only approaches capture.
- cone-rot (4-DOF): the cone with an evenly spread yaw at each start pose.

A pass over the family gives its natural dataset size; when more samples are asked for, pass ``p``
repeats the pattern shifted (planar: transposed and offset rows; cone: jittered grid) to fill in gaps.
Everything is a pure function of (family, parameters, seed), so a resumed run replans the same path.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from app.errors import ConfigError, PlanningError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z, yaw_of


class Family(StrEnum):
    """A trajectory family; its value is the name profiles, datasets, model folders and the CLI use."""

    PLANAR = "planar"
    PLANAR_ROT = "planar-rot"
    CONE = "cone"
    CONE_ROT = "cone-rot"

    @classmethod
    def parse(cls, name: str) -> Family:
        """The family of a name as typed (a profile, the command line); ConfigError naming the choices."""
        try:
            return cls(name)
        except ValueError:
            raise ConfigError(
                f"unknown trajectory family {name!r}: choose one of {', '.join(FAMILIES)}"
            ) from None

    @property
    def has_yaw(self) -> bool:
        """The -rot families: the labels (and the model) carry a yaw about the tool axis."""
        return self in (Family.PLANAR_ROT, Family.CONE_ROT)

    @property
    def is_cone(self) -> bool:
        """Cone families start above P0 and approach it; planar ones stay at P0's height."""
        return self in (Family.CONE, Family.CONE_ROT)

    @property
    def field(self) -> str:
        """The ``[collect.<field>]`` section (and ``family_train.<field>``) of the family."""
        return self.value.replace("-", "_")


FAMILIES = tuple(f.value for f in Family)  # ("planar", "planar-rot", "cone", "cone-rot")
FAMILY_FIELDS = {f.value: f.field for f in Family}
_ON_BOUNDARY = 1e-9


@dataclass(frozen=True)
class Segment:
    """One straight capture piece: offsets from P0 ``[dx, dy, dz, dyaw]`` (m, m, m, rad)."""

    segment_id: int  # unique within the run, increasing along the path
    start: np.ndarray
    end: np.ndarray
    speed_mps: float  # translation speed cap while capturing
    rot_speed_radps: float  # rotation speed cap while capturing

    def length_m(self) -> float:
        return float(np.linalg.norm(self.end[:3] - self.start[:3]))

    def point(self, fraction: float) -> np.ndarray:
        return self.start + (self.end - self.start) * float(fraction)


@dataclass(frozen=True)
class Region:
    """Where a family's poses lie, as offsets from P0: |dx|, |dy| <= half_side, dz in [z_min, z_max]."""

    half_side_m: float
    z_min_m: float
    z_max_m: float
    yaw_max_rad: float

    def contains(self, offset: np.ndarray, tol: float = 1e-6) -> bool:
        dx, dy, dz, dyaw = (float(v) for v in offset)
        return (
            abs(dx) <= self.half_side_m + tol
            and abs(dy) <= self.half_side_m + tol
            and self.z_min_m - tol <= dz <= self.z_max_m + tol
            and abs(dyaw) <= self.yaw_max_rad + tol
        )

    def corners(self) -> list[np.ndarray]:
        h = self.half_side_m
        return [
            np.array([sx * h, sy * h, z, 0.0])
            for sx in (-1, 1)
            for sy in (-1, 1)
            for z in (self.z_min_m, self.z_max_m)
        ]


def family_config(collect_cfg: Any, family: str) -> Any:
    """The ``[collect.<family>]`` section for a family name as typed on the command line."""
    return getattr(collect_cfg, Family.parse(family).field)


def family_params(cfg: Any) -> dict[str, Any]:
    """The family's parameters as plain JSON values (stored in the dataset's meta)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(cfg).items()}


def region_of(family: str, cfg: Any) -> Region:
    fam = Family.parse(family)
    half = cfg.side_m / 2.0
    yaw = np.radians(getattr(cfg, "yaw_range_deg", 0.0)) if fam.has_yaw else 0.0
    if fam.is_cone:
        return Region(half, 0.0, cfg.height_max_m, float(yaw))
    return Region(half, 0.0, 0.0, float(yaw))


def offset_to_pose(p0_pose_in_base: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The TCP pose at an offset from P0: translation along base axes, yaw about the tool z axis."""
    t = pose_to_matrix(np.asarray(p0_pose_in_base, dtype=float))
    out = np.eye(4)
    out[:3, :3] = t[:3, :3] @ rot_z(float(offset[3]))
    out[:3, 3] = t[:3, 3] + np.asarray(offset[:3], dtype=float)
    return matrix_to_pose(out)


def pose_to_offset(p0_pose_in_base: np.ndarray, pose_in_base: np.ndarray) -> np.ndarray:
    """Inverse of :func:`offset_to_pose` (the yaw is that of the rotation relative to P0's tool frame)."""
    t0, t = pose_to_matrix(p0_pose_in_base), pose_to_matrix(pose_in_base)
    return np.concatenate([t[:3, 3] - t0[:3, 3], [yaw_of(t0[:3, :3].T @ t[:3, :3])]])


# ---- waypoint patterns (one pass) --------------------------------------------------------------


def _van_der_corput(n: int) -> float:
    out, denom = 0.0, 1.0
    while n:
        denom *= 2.0
        n, bit = divmod(n, 2)
        out += bit / denom
    return out


def zigzag_waypoints(side_m: float, rows: int, pass_index: int = 0) -> np.ndarray:
    """Corners of a boustrophedon over the square (N, 2): rows along x on even passes, along y on odd.

    Later passes shift the rows by a van der Corput fraction of the row spacing, inside the square.
    """
    half, spacing = side_m / 2.0, side_m / (rows - 1)
    shift = _van_der_corput(pass_index // 2) * spacing
    lines = [-half + shift + k * spacing for k in range(rows) if -half + shift + k * spacing <= half + 1e-12]
    points = []
    for k, across in enumerate(lines):
        along = (-half, half) if k % 2 == 0 else (half, -half)
        for a in along:
            points.append((a, across) if pass_index % 2 == 0 else (across, a))
    return np.array(points, dtype=float)


def _add_yaw_wave(xy: np.ndarray, yaw_max_rad: float, sweep_m: float, phase: float = 0.0) -> np.ndarray:
    """Insert breakpoints along the polyline so the yaw is a triangle wave of the path length.

    ``phase`` (0..1, a share of the wave's period of two sweeps) shifts where the wave starts, so passes
    that retrace the same rows meet each place at other yaws (position x yaw is covered, not one curve).
    """
    s0 = 2.0 * sweep_m * (phase % 1.0)  # path length already "travelled" by the wave at the start
    out = [np.array([*xy[0], 0.0, 0.0])]
    s_total = 0.0
    next_break = sweep_m - (s0 % sweep_m)  # the wave turns where (s + s0) is a multiple of sweep_m
    for a, b in itertools.pairwise(xy):
        length = float(np.linalg.norm(b - a))
        s_piece_end = s_total + length
        while next_break < s_piece_end - 1e-9:
            if next_break > s_total + 1e-9:
                p = a + (b - a) * (next_break - s_total) / length
                out.append(np.array([*p, 0.0, 0.0]))
            next_break += sweep_m
        out.append(np.array([*b, 0.0, 0.0]))
        s_total = s_piece_end
    points = np.array(out)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1))])
    wave = ((s + s0) / sweep_m) % 2.0  # 0..1 rising, 1..2 falling
    rising = np.where(wave <= 1.0, wave, 2.0 - wave)
    points[:, 3] = yaw_max_rad * (2.0 * rising - 1.0)
    return points


def cone_starts(cfg: Any, pass_index: int, seed: int, with_yaw: bool) -> np.ndarray:
    """Start poses (N, 4) of one cone pass: grid x heights, in a seeded order; pass 0 is the exact grid."""
    rng = np.random.default_rng([seed, pass_index, 7])
    half = cfg.side_m / 2.0
    grid = np.linspace(-half, half, cfg.grid) if cfg.grid > 1 else np.zeros(1)
    heights = (
        np.linspace(cfg.height_min_m, cfg.height_max_m, cfg.heights)
        if cfg.heights > 1
        else np.array([cfg.height_max_m])
    )
    starts = np.array([[x, y, z, 0.0] for z in heights for x in grid for y in grid], dtype=float)
    if pass_index > 0:  # jitter inside the region so repeated passes fill in between the grid
        spacing = cfg.side_m / max(cfg.grid - 1, 1)
        starts[:, :2] += rng.uniform(-spacing / 2, spacing / 2, size=(len(starts), 2))
        starts[:, :2] = np.clip(starts[:, :2], -half, half)
        starts[:, 2] = rng.uniform(cfg.height_min_m, cfg.height_max_m, size=len(starts))
    if with_yaw:
        starts[:, 3] = _stratified_yaws(np.radians(cfg.yaw_range_deg), cfg.yaw_steps, len(starts), rng)
    return starts[rng.permutation(len(starts))]


def _stratified_yaws(yaw_max: float, strata: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` start yaws uniform over +- ``yaw_max``: one draw per equal stratum in turn, shuffled.

    Uniform, not a few fixed levels: fixed levels put 2 of 5 starts on the range's edges, where a
    regressor is weakest (it cannot answer beyond the range it learned), and leave the yaws between
    the levels unseen at the top of the cone. The strata keep each pass even across the range.
    """
    width = 2.0 * yaw_max / strata
    stratum = np.resize(np.arange(strata), n)
    return rng.permutation(-yaw_max + width * (stratum + rng.uniform(0.0, 1.0, size=n)))


# ---- segments ----------------------------------------------------------------------------------


def pass_segments(family: str, cfg: Any, pass_index: int, seed: int, first_id: int) -> list[Segment]:
    """The capture segments of one pass over the family, ids from ``first_id``."""
    fam = Family.parse(family)
    rot_speed = float(getattr(cfg, "rot_speed_radps", 0.5))
    if not fam.is_cone:
        xy = zigzag_waypoints(cfg.side_m, cfg.rows, pass_index)
        if not fam.has_yaw:
            points = np.column_stack([xy, np.zeros(len(xy)), np.zeros(len(xy))])
        else:
            yaw_max = float(np.radians(cfg.yaw_range_deg))
            points = _add_yaw_wave(xy, yaw_max, cfg.yaw_sweep_m, _van_der_corput(pass_index + 1))
        pieces = list(itertools.pairwise(points))
    else:
        starts = cone_starts(cfg, pass_index, seed, with_yaw=fam.has_yaw)
        pieces = [(s, np.zeros(4)) for s in starts]
    return [
        Segment(first_id + i, a.copy(), b.copy(), float(cfg.speed_mps), rot_speed)
        for i, (a, b) in enumerate(pieces)
    ]


def segments_per_pass(family: str, cfg: Any, seed: int) -> int:
    return len(pass_segments(family, cfg, 0, seed, 0))


def iter_segments(family: str, cfg: Any, seed: int, from_id: int = 0) -> Iterator[Segment]:
    """Segments of the run from ``from_id`` on, pass after pass, without end (the caller stops)."""
    family_config_check(family, cfg)
    segment_id = 0
    pass_index = 0
    while True:
        segments = pass_segments(family, cfg, pass_index, seed, segment_id)
        for seg in segments:
            if seg.segment_id >= from_id:
                yield seg
        segment_id += len(segments)
        pass_index += 1


def family_config_check(family: str, cfg: Any) -> None:
    fam = Family.parse(family)
    if fam.is_cone and cfg.height_min_m > cfg.height_max_m:
        raise ConfigError(
            f"collect.{fam.field}: height_min_m = {cfg.height_min_m} is above height_max_m = "
            f"{cfg.height_max_m}; set height_min_m <= height_max_m"
        )


def check_region_in_workspace(p0_pose_in_base: np.ndarray, region: Region, safety_cfg: Any) -> None:
    """Refuse (PlanningError) a family whose region leaves the safety box or goes below the floor."""
    lo = np.array(safety_cfg.workspace_min_m, dtype=float)
    hi = np.array(safety_cfg.workspace_max_m, dtype=float)
    lo[2] = max(lo[2], safety_cfg.min_tcp_height_m)
    for corner in region.corners():
        p = offset_to_pose(p0_pose_in_base, corner)[:3]
        if np.any(p < lo - _ON_BOUNDARY) or np.any(p > hi + _ON_BOUNDARY):
            raise PlanningError(
                f"the trajectory region reaches {np.round(p, 4).tolist()} m, outside the safety box "
                f"{lo.round(4).tolist()} .. {hi.round(4).tolist()} m: shrink the family's side_m or "
                f"height_max_m in [collect], teach P0 further inside, or widen [safety]"
            )
