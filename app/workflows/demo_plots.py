"""Convergence figures (paper Fig. 4): where the TCP ended after each stage, relative to the true P0.

``stage_offsets_mm(records)`` reads trial records (:class:`~app.control.trials.TrialRecord`) and returns, per
stage, the TCP position at the stage's end minus the true P0 of that trial's placement (base frame, mm);
``stage_end_offsets_mm`` does the same for (true P0, stages) pairs (a controller's stage records).
``convergence_stats`` gives centroids, smallest enclosing circles (XY) and spheres (XYZ);
``plot_convergence`` draws the XY and XZ scatter with those circles (matplotlib Agg, no display).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from app.control.trials import TrialRecord

log = logging.getLogger(__name__)

STAGES = ("coarse", "refine")
_EPS = 1e-9


class StageEnd(Protocol):
    """Where a stage ended: a trial record's stage or the controller's StageRecord."""

    name: str
    final_tcp_pose_in_base: list[float]


def stage_offsets_mm(records: Sequence[TrialRecord]) -> dict[str, np.ndarray]:
    """Per stage, an (n, 3) array: final TCP position minus the true P0 (mm, base frame)."""
    return stage_end_offsets_mm((r.true_p0_pose_in_base, r.stages) for r in records)


def stage_end_offsets_mm(
    trials: Iterable[tuple[Sequence[float] | None, Sequence[StageEnd]]],
) -> dict[str, np.ndarray]:
    """:func:`stage_offsets_mm` of (true P0 pose or None, the trial's stages) pairs."""
    out: dict[str, list[np.ndarray]] = {s: [] for s in STAGES}
    for truth, stages in trials:
        if truth is None:
            continue
        for stage in stages:
            pose = stage.final_tcp_pose_in_base
            if stage.name in out and len(pose) == 6:
                out[stage.name].append((np.asarray(pose[:3]) - np.asarray(truth[:3])) * 1e3)
    return {s: np.array(v, dtype=float).reshape(-1, 3) for s, v in out.items()}


def _ball_through(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The smallest ball whose boundary holds all of ``points`` (1 to d + 1 points in d dimensions)."""
    if len(points) == 1:
        return points[0].copy(), 0.0
    base = points[0]
    a = points[1:] - base  # centre c = base + a^T x with (a a^T) x = |a|^2 / 2: on the points' affine hull
    gram = a @ a.T
    if abs(np.linalg.det(gram)) < _EPS * max(1.0, float(np.trace(gram))) ** len(a):
        return None  # degenerate (collinear / coplanar): a smaller subset gives the ball
    x = np.linalg.solve(gram, 0.5 * np.sum(a * a, axis=1))
    centre = base + a.T @ x
    return centre, float(np.linalg.norm(centre - base))


def _ball_of(boundary: list[np.ndarray]) -> tuple[np.ndarray, float]:
    if not boundary:
        return np.zeros(0), -1.0  # empty: every point lies outside
    ball = _ball_through(np.array(boundary))
    if ball is None:  # degenerate support (collinear / coplanar points): the widest pair spans it
        pairs = [(a, b) for i, a in enumerate(boundary) for b in boundary[i + 1 :]]
        a, b = max(pairs, key=lambda ab: float(np.linalg.norm(ab[0] - ab[1])))
        ball = (a + b) / 2.0, float(np.linalg.norm(a - b)) / 2.0
    return ball


def _welzl(pts: np.ndarray, boundary: list[np.ndarray], dim: int) -> tuple[np.ndarray, float]:
    centre, radius = _ball_of(boundary)
    if len(boundary) == dim + 1:
        return centre, radius
    for i in range(len(pts)):
        if radius < 0 or np.linalg.norm(pts[i] - centre) > radius + 1e-9:
            centre, radius = _welzl(pts[:i], [*boundary, pts[i]], dim)
    return centre, radius


def min_enclosing_ball(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest circle (2-D) or sphere (3-D) holding every point (Welzl: expected linear time)."""
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return np.full(pts.shape[1] if pts.ndim == 2 else 2, np.nan), float("nan")
    order = np.random.default_rng(0).permutation(len(pts))  # the shuffle makes it linear on average
    centre, radius = _welzl(pts[order], [], pts.shape[1])
    return centre, max(radius, 0.0)


def convergence_stats(offsets_mm: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per stage: points, centroid, XY enclosing-circle radius, 3-D enclosing-sphere radius, mean height."""
    stats: dict[str, Any] = {}
    for stage, pts in offsets_mm.items():
        if len(pts) == 0:
            stats[stage] = {"n": 0}
            continue
        centre_xy, r_xy = min_enclosing_ball(pts[:, :2])
        centre_xyz, r_xyz = min_enclosing_ball(pts)
        stats[stage] = {
            "n": len(pts),
            "centroid_mm": pts.mean(axis=0).round(3).tolist(),
            "circle_xy_centre_mm": centre_xy.round(3).tolist(),
            "circle_xy_radius_mm": round(r_xy, 3),
            "sphere_centre_mm": centre_xyz.round(3).tolist(),
            "sphere_radius_mm": round(r_xyz, 3),
            "mean_height_mm": round(float(pts[:, 2].mean()), 3),
            "mean_planar_error_mm": round(float(np.hypot(pts[:, 0], pts[:, 1]).mean()), 3),
        }
    return stats


def plot_convergence(offsets_mm: dict[str, np.ndarray], path: Path, title: str = "") -> dict[str, Any]:
    """XY and XZ scatter of the stage end points with centroids and enclosing circles; returns the stats."""
    stats = convergence_stats(offsets_mm)
    colours = {"coarse": "tab:orange", "refine": "tab:blue"}
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2))
    try:
        for ax, (i, j, label) in zip(axes, ((0, 1, "y"), (0, 2, "z")), strict=True):
            for stage, pts in offsets_mm.items():
                if len(pts) == 0:
                    continue
                c = colours.get(stage, "grey")
                ax.scatter(pts[:, i], pts[:, j], s=18, color=c, label=f"after {stage} (n={len(pts)})")
                centre, radius = min_enclosing_ball(pts[:, [i, j]])
                circle = plt.Circle(
                    (float(centre[0]), float(centre[1])), radius, fill=False, color=c, linestyle="--"
                )
                ax.add_patch(circle)
                mean = pts[:, [i, j]].mean(axis=0)
                ax.plot(*mean, marker="x", color=c, markersize=9)
            ax.plot(0, 0, marker="+", color="black", markersize=12, label="true P0")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("x - P0 (mm)")
            ax.set_ylabel(f"{label} - P0 (mm)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, loc="best")
        radii = ", ".join(
            f"{s} r={stats[s]['circle_xy_radius_mm']:.1f} mm" for s in stats if stats[s].get("n")
        )
        fig.suptitle((title + "\n" if title else "") + f"XY enclosing circles: {radii}", fontsize=9)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.png")
        fig.savefig(tmp, dpi=80)
        tmp.replace(path)
    finally:
        plt.close(fig)
    log.info("convergence plot written to %s", path)
    return stats
