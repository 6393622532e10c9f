"""Colour temperature as RGB: the lights' tint and the camera's white balance use the same curve.

A light of temperature ``K`` seen by a camera balanced for ``K_wb`` appears with the channel ratio
``temperature_rgb(K) / temperature_rgb(K_wb)``: equal temperatures give neutral grey, a warmer light
(lower K) than the balance gives an orange cast, as a locked webcam shows under tungsten light.
"""

from __future__ import annotations

import numpy as np

NEUTRAL_K = 6600.0  # the curve's white point: R = G = B


def temperature_rgb(kelvin: float) -> np.ndarray:
    """Linear RGB of a black body at ``kelvin`` (1000-40000 K), scaled so the largest channel is 1.

    A smooth fit of the Planckian locus in sRGB (after Tanner Helland's published fit), good to a few
    percent between 2000 and 12000 K: enough for a tint, not for colorimetry.
    """
    t = float(np.clip(kelvin, 1000.0, 40000.0)) / 100.0
    if t <= 66.0:
        r = 255.0
        g = 99.4708025861 * np.log(t) - 161.1195681661
        b = 0.0 if t <= 19.0 else 138.5177312231 * np.log(t - 10.0) - 305.0447927307
    else:
        r = 329.698727446 * (t - 60.0) ** -0.1332047592
        g = 288.1221695283 * (t - 60.0) ** -0.0755148492
        b = 255.0
    rgb = np.clip(np.array([r, g, b], dtype=float), 1.0, 255.0) / 255.0
    return rgb / rgb.max()


def balance_gains(light_k: float, balance_k: float) -> np.ndarray:
    """Per-channel gains (mean 1) of a light at ``light_k`` seen through a white balance for ``balance_k``."""
    ratio = temperature_rgb(light_k) / temperature_rgb(balance_k)
    return ratio / ratio.mean()
