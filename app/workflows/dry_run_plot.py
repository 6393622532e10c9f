"""The dry run's figure: the TCP path on the twin from above (x-y) and from the side (x-z), with the
profile's safety box, P0 and the refused setpoints (matplotlib Agg, no display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from app.config.schema import SafetyConfig
from app.workflows.dry_run_report import box_limits, outside_box

MAX_PLOTTED = 20_000  # setpoints drawn; a long batch is thinned evenly


def plot_paths(
    path: Path,
    setpoints: np.ndarray,
    refused: np.ndarray,
    planned: np.ndarray,
    p0: np.ndarray | None,
    safety: SafetyConfig,
    title: str,
) -> Path:
    """Write the two views to ``path`` (PNG) and return it: setpoints sent (line), refused ones (x), the
    poses checked before the run (dots, red outside the box), P0 (star)."""
    lo, hi = box_limits(safety)
    pts = np.asarray(setpoints, dtype=float).reshape(-1, 6)[:, :3]
    pts = pts[:: max(1, len(pts) // MAX_PLOTTED)]
    bad = np.asarray(refused, dtype=float).reshape(-1, 6)[:, :3]
    plan = np.asarray(planned, dtype=float).reshape(-1, 3)
    plan_out = outside_box(plan, safety) if len(plan) else np.zeros(0, dtype=bool)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j), view in zip(axes, ((0, 1), (0, 2)), ("top view (x-y)", "side view (x-z)"), strict=True):
        ax.add_patch(
            plt.Rectangle(
                (lo[i], lo[j]),
                hi[i] - lo[i],
                hi[j] - lo[j],
                fill=False,
                ec="tab:red",
                ls="--",
                label="safety box",
            )
        )
        if len(pts):
            ax.plot(pts[:, i], pts[:, j], lw=0.6, color="tab:blue", label="TCP setpoints")
        if len(plan):
            ax.scatter(plan[~plan_out, i], plan[~plan_out, j], s=6, color="grey", label="planned")
            ax.scatter(plan[plan_out, i], plan[plan_out, j], s=10, color="tab:red", label="planned, outside")
        if len(bad):
            ax.scatter(bad[:, i], bad[:, j], marker="x", color="tab:red", s=30, label="refused")
        if p0 is not None:
            ax.scatter([p0[i]], [p0[j]], marker="*", color="tab:green", s=120, label="P0", zorder=3)
        ax.set_xlabel("xyz"[i] + " (m, base)")
        ax.set_ylabel("xyz"[j] + " (m, base)")
        ax.set_title(view)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
