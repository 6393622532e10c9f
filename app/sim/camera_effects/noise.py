"""Sensor noise (step 5 of the pipeline): shot and read noise through a look-up table, one fresh random
byte per value, fresh every frame.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np

_QUANTILES = np.array([NormalDist().inv_cdf((u + 0.5) / 256.0) for u in range(256)])
UNIT_NORMAL_256 = _QUANTILES / _QUANTILES.std()  # 256 equiprobable N(0, 1) levels, unit variance


def noise_table(read_std: float, shot_gain: float) -> np.ndarray:
    """65,536-entry uint8 table indexed by level * 256 + u: the noisy output of a pixel at ``level``
    for a uniform random byte ``u``, level + sqrt(read^2 + shot_gain * level) * z_u, rounded, clipped.
    z_u are 256 equiprobable standard-normal levels: a Gaussian to within 1/256 in probability (tails
    end at 2.9 sigma), drawn from one random byte per value, far cheaper than a float normal."""
    levels = np.arange(256, dtype=np.float64)[:, None]
    std = np.sqrt(read_std**2 + shot_gain * levels)
    return np.clip(np.rint(levels + std * UNIT_NORMAL_256[None, :]), 0, 255).astype(np.uint8).ravel()


def add_noise(image: np.ndarray, table: np.ndarray, random_bytes: np.ndarray) -> np.ndarray:
    """``image`` through ``noise_table`` with one fresh random byte per value (``image.size`` bytes)."""
    pair = np.empty((*image.shape, 2), dtype=np.uint8)
    pair[..., 0] = random_bytes.reshape(image.shape)
    pair[..., 1] = image
    return np.take(table, pair.view("<u2")[..., 0])
