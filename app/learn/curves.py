"""The loss-curve PNG (matplotlib's Agg backend: no display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_loss_curve(history: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """Train/val loss (log scale) and the learning rate per epoch."""
    epochs = [h["epoch"] for h in history]
    fig, (ax_loss, ax_lr) = plt.subplots(
        2, 1, figsize=(6, 5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    try:
        ax_loss.plot(epochs, [h["train_loss"] for h in history], label="train")
        ax_loss.plot(epochs, [h["val_loss"] for h in history], label="validation")
        best = min(history, key=lambda h: h["val_loss"], default=None)
        if best is not None:
            ax_loss.axvline(best["epoch"], color="grey", linestyle=":", label=f"best (epoch {best['epoch']})")
        ax_loss.set_yscale("log")
        ax_loss.set_ylabel("loss (m² + w·rot)")
        ax_loss.legend()
        ax_loss.set_title(title or "training")
        ax_lr.plot(epochs, [h["lr"] for h in history], color="tab:green")
        ax_lr.set_yscale("log")
        ax_lr.set_ylabel("lr")
        ax_lr.set_xlabel("epoch")
        fig.tight_layout()
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.png")
        fig.savefig(tmp, dpi=90)
        tmp.replace(path)
    finally:
        plt.close(fig)
    return path
