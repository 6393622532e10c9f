"""MJPEG compression (step 6 of the pipeline), as the C920 streams over USB: an encode and decode."""

from __future__ import annotations

import cv2
import numpy as np


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode as the C920's MJPEG (4:2:2 chroma where OpenCV offers it) and decode again, RGB."""
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422]
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode a twin frame")
    rgb = hasattr(cv2, "IMREAD_COLOR_RGB")
    decoded = cv2.imdecode(data, cv2.IMREAD_COLOR_RGB if rgb else cv2.IMREAD_COLOR)
    if decoded is None:
        raise RuntimeError("OpenCV could not decode the JPEG it had just encoded")
    return np.asarray(decoded) if rgb else np.asarray(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB))
