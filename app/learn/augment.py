"""Optional training-time augmentation on resized [0, 1] image batches (before normalisation).

Each is off at 0. Colour jitter and noise leave the geometry alone. A shift moves the image without
changing its label, so it teaches tolerance to small camera-mount errors at the cost of some label
noise (a shift looks like a translation): keep it to a pixel or two.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def augment_batch(
    images: torch.Tensor,
    generator: torch.Generator,
    colour: float = 0.0,
    noise_std: float = 0.0,
    shift_px: int = 0,
) -> torch.Tensor:
    """Return an augmented copy of ``images`` (B, 3, S, S) in [0, 1]; random draws from ``generator``."""
    if colour <= 0 and noise_std <= 0 and shift_px <= 0:
        return images
    x = images.clone()
    b = x.shape[0]

    def uniform(*shape: int, lo: float, hi: float) -> torch.Tensor:
        r = torch.rand(*shape, generator=generator, device=generator.device)
        return (lo + (hi - lo) * r).to(x.device)

    if colour > 0:
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        contrast = uniform(b, 1, 1, 1, lo=1 - colour, hi=1 + colour)
        gain = uniform(b, 3, 1, 1, lo=1 - colour, hi=1 + colour)
        brightness = uniform(b, 1, 1, 1, lo=-colour / 2, hi=colour / 2)
        x = ((x - mean) * contrast + mean) * gain + brightness
    if noise_std > 0:
        noise = torch.randn(x.shape, generator=generator, device=generator.device).to(x.device)
        x = x + noise * noise_std
    if shift_px > 0:
        x = _shift(x, generator, shift_px)
    return x.clamp_(0.0, 1.0)


def _shift(x: torch.Tensor, generator: torch.Generator, shift_px: int) -> torch.Tensor:
    """Per-sample integer shift, borders filled by replicating the edge pixels."""
    size = x.shape[-1]
    padded = F.pad(x, (shift_px,) * 4, mode="replicate")
    offsets = torch.randint(
        0, 2 * shift_px + 1, (x.shape[0], 2), generator=generator, device=generator.device
    )
    out = torch.empty_like(x)
    for i, (dy, dx) in enumerate(offsets.tolist()):
        out[i] = padded[i, :, dy : dy + size, dx : dx + size]
    return out
