"""Plots drawn with textual-plotext: the TCP path around P0, and the training loss curves."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from textual_plotext import PlotextPlot

from app.geometry import pose_to_matrix

MAX_PATH_POINTS = 800  # thinned for drawing; the monitor keeps the whole path


class PathPlot(PlotextPlot):
    """The TCP's path so far in P0's tool frame (mm): what a collection or a trial has swept."""

    min_interval_s = 1.0  # plotext draws in Python on the UI thread: a path does not need more

    def on_mount(self) -> None:
        super().on_mount()
        self._drawn_key: tuple[int, int] | None = None
        self._drawn_at = -1e9
        self.show_path(np.zeros((0, 3)), None)

    def show_path(self, xyz_in_base_m: np.ndarray, p0_pose_in_base: Sequence[float] | None) -> None:
        key = (len(xyz_in_base_m), 0 if p0_pose_in_base is None else hash(tuple(p0_pose_in_base)))
        now = time.monotonic()
        if (
            key == getattr(self, "_drawn_key", None)
            or now - getattr(self, "_drawn_at", -1e9) < self.min_interval_s
        ):
            return
        self._drawn_key, self._drawn_at = key, now
        plt = self.plt
        plt.clear_data()
        plt.clear_figure()
        points = np.asarray(xyz_in_base_m, dtype=float).reshape(-1, 3)
        if p0_pose_in_base is not None:
            t_p0 = pose_to_matrix(np.asarray(p0_pose_in_base, dtype=float))
            points = (points - t_p0[:3, 3]) @ t_p0[:3, :3]  # into P0's frame
            plt.scatter([0.0], [0.0], marker="x", color="red", label="P0")
            plt.title("TCP path around P0 (mm, P0 frame)")
        else:
            plt.title("TCP path (mm, base frame)")
        if len(points):
            step = max(1, len(points) // MAX_PATH_POINTS)
            shown = points[::step] * 1000.0
            plt.plot(shown[:, 0].tolist(), shown[:, 1].tolist(), marker="braille", color="cyan")
        self.refresh()


class LossPlot(PlotextPlot):
    """Train and validation loss per epoch, log scale."""

    def on_mount(self) -> None:
        super().on_mount()
        self.show_history([])

    def show_history(self, history: Sequence[Any]) -> None:
        plt = self.plt
        plt.clear_data()
        plt.clear_figure()
        plt.title("loss per epoch (train, validation)")
        rows = [_as_dict(h) for h in history]
        if rows:
            epochs = [r["epoch"] for r in rows]
            plt.plot(epochs, [max(r["train_loss"], 1e-12) for r in rows], label="train", color="cyan")
            plt.plot(epochs, [max(r["val_loss"], 1e-12) for r in rows], label="val", color="orange")
            plt.yscale("log")
            plt.xlabel("epoch")
        self.refresh()


def _as_dict(entry: Any) -> dict[str, Any]:
    return entry if isinstance(entry, dict) else entry.to_dict()
