"""An exponential moving average of the weights (``[train] ema_decay``), scored and saved in their place.

Adam's last steps jitter the weights around the minimum; their running average sits nearer to it, so
the averaged network predicts better than any single step's (bench/RESULTS.md, "Weight averaging").
BatchNorm's running statistics are averaged with the weights, so the averaged network's normalisation
matches its own weights. The decay warms up as min(decay, (1 + k) / (10 + k)) over the optimiser
steps k, so the first epochs are not pinned to the random initial weights. It is computed from the
epoch and batch index, so a resumed run averages exactly as an uninterrupted one.
"""

from __future__ import annotations

import copy

import torch


class WeightAverage:
    """A shadow copy of ``net`` whose tensors follow the training net's as a moving average."""

    def __init__(self, net: torch.nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.net = copy.deepcopy(net).eval()
        for p in self.net.parameters():
            p.requires_grad_(False)
        self._pairs = list(zip(self.net.state_dict().values(), net.state_dict().values(), strict=True))

    def decay_at(self, step: int) -> float:
        return min(self.decay, (1.0 + step) / (10.0 + step))

    @torch.no_grad()
    def update(self, step: int) -> None:
        """Move the average towards the training net's current tensors (``step`` counts from 0)."""
        weight = 1.0 - self.decay_at(step)
        for a, t in self._pairs:
            if a.dtype.is_floating_point:
                a.lerp_(t, weight)
            else:
                a.copy_(t)  # BatchNorm's batch counter
