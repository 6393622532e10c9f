"""The training loss, one definition for the optimiser's steps and for validation scoring."""

from __future__ import annotations

import torch

from app.learn.rotations import rotation_loss


def pose_loss(
    t_pred: torch.Tensor,
    rot_pred: torch.Tensor,
    t_target: torch.Tensor,
    rot_target: torch.Tensor,
    representation: str,
    rot_weight: float,
) -> torch.Tensor:
    """Batch mean of MSE(translation) + ``rot_weight`` * rotation loss (per ``representation``'s head).

    Units are the caller's: training passes normalised translation and a weight rescaled to match.
    """
    loss_t = ((t_pred - t_target) ** 2).mean(dim=1)
    return (loss_t + rot_weight * rotation_loss(rot_pred, rot_target, representation)).mean()
